"""Live view core: the graph's topics, the URDF and the transforms over the Foxglove WebSocket.

No rclpy here (``live_view_node.py`` is the thin ROS adapter). A :class:`LiveView` owns one
``foxglove-sdk`` WebSocket server (subprotocol ``foxglove.sdk.v1``, the renamed
``foxglove.websocket.v1``; the old name is refused) on its own ``foxglove.Context``, bound to
``host`` (127.0.0.1 by default) and ``port`` (0: a free port), and:

* creates the channels of the topics of known type (:data:`KNOWN_TYPES`) before its server
  starts, so that no client can be connected while they appear: foxglove-sdk 0.30.3 refuses
  ("attempted to subscribe to unknown channel") or silently never serves some subscriptions to
  channels created while a client is connected (measured: 1 to 5 of 6 channels added 0-50 ms
  apart, the client subscribing at each advertisement), so only topics of other types
  are added when they appear;
* forwards ROS topics unchanged: each topic is a channel named by its absolute ROS name
  (``/imu/data``), message encoding ``cdr`` (the serialized ROS 2 message as rclpy delivers it),
  schema name the ROS type (``sensor_msgs/msg/Imu``), schema encoding ``ros2msg``, schema data the
  full message definition from the rosbags Jazzy typestore (what an MCAP bag of the same topic
  carries), so Foxglove decodes them as it decodes a ROS 2 bag;
* re-sends the last message of latched topics (``/robot_description``, the plant's episode
  status) to every client that subscribes later (transient-local has no Foxglove equivalent);
* publishes ``/tf`` (schema ``foxglove.FrameTransforms``, protobuf): ``odom -> base_link`` from
  each ``odom`` pose and ``base_link -> link`` for every URDF joint (wheels at their
  ``joint_states`` angles), so Foxglove's 3D panel can place the URDF model without tf2;
* publishes ``/live_view/state`` (JSON): tilt and tilt rate in degrees, x and speed from
  ``odom``, the total wheel torque from ``wheel_torque_cmd``, for the plots of the layout and
  for ``share/balancebot_bringup/web/live_plot.html``, a browser page that plots it without the
  Foxglove app (:func:`live_plot_url`).
"""

from __future__ import annotations

import json
import math
import threading
from collections.abc import Iterable
from pathlib import Path
from typing import Any

#: Topics forwarded by default (relative names resolve in the node's namespace).
DEFAULT_TOPICS = ('imu/data', 'imu/data_raw', 'joint_states', 'wheel_torque_cmd', 'u_theta',
                  'u_x', 'odom', 'plant/ground_truth', 'plant/applied_torque',
                  'plant/episode_status', 'robot_description', '/diagnostics')
#: Types of the default topics: their channels are advertised at start, before any client.
KNOWN_TYPES = {
    'imu/data': 'sensor_msgs/msg/Imu', 'imu/data_raw': 'sensor_msgs/msg/Imu',
    'joint_states': 'sensor_msgs/msg/JointState',
    'wheel_torque_cmd': 'geometry_msgs/msg/WrenchStamped',
    'u_theta': 'geometry_msgs/msg/WrenchStamped', 'u_x': 'geometry_msgs/msg/WrenchStamped',
    'plant/applied_torque': 'geometry_msgs/msg/WrenchStamped',
    'odom': 'nav_msgs/msg/Odometry', 'plant/ground_truth': 'nav_msgs/msg/Odometry',
    'plant/episode_status': 'std_msgs/msg/String', 'robot_description': 'std_msgs/msg/String',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
}
#: Topics whose last message goes to late subscribers (ROS transient local).
LATCHED_TOPICS = ('robot_description', 'plant/episode_status')
TF_TOPIC = '/tf'
STATE_TOPIC = '/live_view/state'
STATE_SCHEMA = {
    'type': 'object', 'title': 'balancebot live state',
    'properties': {name: {'type': 'number', 'description': text} for name, text in (
        ('t_s', 'stamp of the newest sample, s'),
        ('theta_deg', 'tilt (imu/data), deg, + = top forward'),
        ('theta_dot_dps', 'tilt rate (imu/data), deg/s'),
        ('x_m', 'forward position (odom), m'),
        ('speed_mps', 'forward speed of the axle (odom), m/s'),
        ('torque_nm', 'total wheel torque command (wheel_torque_cmd torque.y), N*m'))},
}


class LiveViewError(RuntimeError):
    """The server cannot start or a topic cannot be served (the message says why)."""


LIVE_PLOT_PAGE = 'live_plot.html'


def live_plot_path() -> Path:
    """The browser page plotting ``/live_view/state`` (installed share, else the source tree)."""
    from balancebot_node_helpers.share import share_path

    return share_path('balancebot_bringup', f'web/{LIVE_PLOT_PAGE}', Path.is_file)


def live_plot_url(host: str, port: int) -> str:
    """``file://`` address of the live plot page connected to ``ws://host:port``."""
    from urllib.parse import quote

    return f'{live_plot_path().as_uri()}?ws={quote(f"ws://{host}:{int(port)}", safe="")}'


def ros2msg_schema(typename: str) -> tuple[str, bytes]:
    """``(schema name, ros2msg definition)`` of a ROS 2 type from the rosbags Jazzy typestore."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    if typename not in store.types:
        msg = f'type {typename} is unknown to the rosbags Jazzy typestore'
        raise LiveViewError(msg)
    text, _ = store.generate_msgdef(typename, ros_version=2)
    return typename, text.encode('utf-8')


def urdf_transforms(joints: Iterable[Any], positions: dict[str, float]) -> list[tuple[
        str, str, tuple[float, float, float], tuple[float, float, float, float]]]:
    """``(parent, child, translation, quaternion)`` of every URDF joint at ``positions`` (rad)."""
    from balancebot_description.urdf_model import joint_transform

    out = []
    for joint in joints:
        xyz, q = joint_transform(joint, float(positions.get(joint.name, 0.0)))
        out.append((joint.parent, joint.child, xyz, q))
    return out


class LiveView:
    """One Foxglove WebSocket server and its channels (see module docstring)."""

    def __init__(self, *, host: str = '127.0.0.1', port: int = 8765, urdf: str = '',
                 topics: Iterable[tuple[str, str, bool]] = (),
                 name: str = 'balancebot live view') -> None:
        """Create the channels (``topics``: (absolute topic, ROS type, latched)), then serve."""
        import foxglove
        from balancebot_description.urdf_model import parse_joints
        from foxglove.channels import FrameTransformsChannel

        self._foxglove = foxglove
        self.context = foxglove.Context()
        self.joints = parse_joints(urdf) if urdf else []
        self._lock = threading.Lock()
        self._channels: dict[str, Any] = {}
        self._latched: dict[str, bytes] = {}
        self.counts: dict[str, int] = {}
        self.state: dict[str, float] = {}
        self._tf = FrameTransformsChannel(TF_TOPIC, context=self.context)
        self._state = foxglove.Channel(STATE_TOPIC, schema=STATE_SCHEMA, context=self.context)
        # Every channel known now exists before the server accepts a client (module doc).
        for topic, typename, latched in topics:
            self.add_topic(topic, typename, latched=latched)
        try:
            self.server = foxglove.start_server(
                name=name, host=host, port=int(port), context=self.context,
                server_listener=_listener(self))
        except Exception as exc:
            msg = f'live view: cannot serve on {host}:{port}: {exc}'
            raise LiveViewError(msg) from None
        self.host = host

    @property
    def port(self) -> int:
        """The bound port (the free one chosen when 0 was asked)."""
        return int(self.server.port)

    def topics(self) -> list[str]:
        """Topics with a channel (forwarded ROS topics)."""
        return sorted(self._channels)

    def add_topic(self, topic: str, typename: str, *, latched: bool = False) -> None:
        """Advertise ``topic`` (absolute ROS name) carrying CDR messages of ``typename``."""
        if topic in self._channels:
            return
        name, data = ros2msg_schema(typename)
        schema = self._foxglove.Schema(name=name, encoding='ros2msg', data=data)
        channel = self._foxglove.Channel(topic, schema=schema, message_encoding='cdr',
                                         context=self.context,
                                         metadata={'latched': 'true' if latched else 'false'})
        with self._lock:
            self._channels[topic] = channel
            if latched:
                self._latched.setdefault(topic, b'')
            self.counts[topic] = 0

    def log(self, topic: str, data: bytes, stamp_ns: int | None = None) -> None:
        """Forward one serialized message (``stamp_ns``: its header stamp, else now)."""
        channel = self._channels.get(topic)
        if channel is None:
            return
        with self._lock:
            if topic in self._latched:
                self._latched[topic] = bytes(data)
            self.counts[topic] += 1
        channel.log(bytes(data), log_time=stamp_ns)

    def resend_latched(self, topic: str) -> None:
        """Log the last message of a latched topic again (a client just subscribed)."""
        with self._lock:
            data = self._latched.get(topic)
            channel = self._channels.get(topic)
        if data and channel is not None:
            channel.log(data)

    def joint_states(self, stamp_ns: int, positions: dict[str, float]) -> None:
        """``/tf`` for every URDF joint at the given joint positions (base_link -> links)."""
        if self.joints:
            self._log_transforms(stamp_ns, urdf_transforms(self.joints, positions))

    def odometry(self, stamp_ns: int, frame: str, child: str, *,
                 position: tuple[float, float, float],
                 orientation: tuple[float, float, float, float], speed_mps: float) -> None:
        """``/tf`` ``frame -> child`` from an ``odom`` pose; x and speed into the state."""
        self._log_transforms(stamp_ns, [(frame, child, position, orientation)])
        self.update_state(stamp_ns, x_m=position[0], speed_mps=speed_mps)

    def update_state(self, stamp_ns: int, **values: float) -> None:
        """Merge ``values`` into ``/live_view/state`` and publish it."""
        with self._lock:
            self.state.update({k: float(v) for k, v in values.items() if math.isfinite(v)})
            self.state['t_s'] = stamp_ns * 1e-9
            payload = dict(self.state)
        self._state.log(json.dumps(payload))

    def _log_transforms(self, stamp_ns: int, items: list[Any]) -> None:
        from foxglove.messages import (
            FrameTransform,
            FrameTransforms,
            Quaternion,
            Timestamp,
            Vector3,
        )

        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        stamp = Timestamp(sec=sec, nsec=nsec)
        transforms = [FrameTransform(timestamp=stamp, parent_frame_id=parent,
                                     child_frame_id=child,
                                     translation=Vector3(x=t[0], y=t[1], z=t[2]),
                                     rotation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))
                      for parent, child, t, q in items]
        self._tf.log(FrameTransforms(transforms=transforms))

    def stop(self) -> None:
        """Stop the server (clients are disconnected)."""
        self.server.stop()


def _listener(view: LiveView) -> Any:
    """A foxglove ServerListener that re-sends latched topics to a client that subscribes.

    It subclasses ``foxglove.websocket.ServerListener`` (the server calls every callback of the
    protocol, e.g. ``on_unsubscribe`` when a client leaves; the base class has them all).
    """
    from foxglove.websocket import ServerListener

    class _Listener(ServerListener):
        def on_subscribe(self, client: Any, channel: Any) -> None:
            del client
            view.resend_latched(channel.topic)

    return _Listener()

