"""ROS 2 ``live_view`` node: the running graph in Foxglove, without a ROS install of Foxglove's.

Thin adapter over :class:`balancebot_bringup.live_view.LiveView` (foxglove-sdk WebSocket server,
``ws://127.0.0.1:8765`` by default; open it in Foxglove with "Open connection" -> "Foxglove
WebSocket"). Every ``discovery_period_s`` the node looks up the graph's topics and subscribes the
ones listed in ``topics`` that exist (a missing one, e.g. ``plant/ground_truth`` on the real robot,
is picked up if it appears later) with their advertised type, raw (serialized CDR, forwarded as
is): sensor-data QoS (best effort: matches every publisher), transient local for
``latched_topics``. The channels of the default topics are advertised at start (their types
are known; foxglove-sdk mishandles channels created while a client is connected, live_view.py).
The URDF is served on ``/robot_description`` from the start (the file of
``urdf_path``, the installed one by default); a ``robot_description`` topic in the graph replaces
it. ``joint_states`` and ``odom`` also feed the ``/tf`` channel (URDF joints and ``odom ->
base_link``) and, with ``imu/data`` and ``wheel_torque_cmd``, the ``/live_view/state`` channel,
at ``derived_rate_hz`` from the newest message of each (forwarding itself does not decode).
Nothing is published into the ROS graph.
"""

from __future__ import annotations

import importlib
from typing import Any

from balancebot_control.ros_conversions import (
    float_descriptor,
    int_descriptor,
    latched_qos,
    quaternion_to_pitch,
    stamp_key,
)
from balancebot_description.urdf_model import UrdfError, read_urdf
from balancebot_node_helpers.node_main import run_node
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import String

from balancebot_bringup.live_view import (
    DEFAULT_TOPICS,
    KNOWN_TYPES,
    LATCHED_TOPICS,
    LiveView,
    LiveViewError,
    live_plot_url,
)

DEG = 57.29577951308232


def message_class(typename: str) -> Any:
    """``'sensor_msgs/msg/Imu'`` -> the rclpy message class."""
    package, kind, name = typename.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


class LiveViewNode(Node):
    """Forward the graph to Foxglove (see module docstring)."""

    def __init__(self, node_name: str = 'live_view', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.declare_parameter('host', '127.0.0.1', ParameterDescriptor(
            description='Address the WebSocket server binds to (loopback by default; only '
                        'change it on a trusted network).', read_only=True))
        self.declare_parameter('port', 8765, int_descriptor(
            'TCP port of the WebSocket server (0: any free port, logged).', 0, 65535,
            read_only=True))
        self.declare_parameter('topics', list(DEFAULT_TOPICS), ParameterDescriptor(
            description='ROS topics to forward when they exist (relative names resolve in the '
                        "node's namespace).", read_only=True))
        self.declare_parameter('latched_topics', list(LATCHED_TOPICS), ParameterDescriptor(
            description='Topics subscribed transient local; their last message is re-sent to '
                        'each Foxglove client that subscribes.', read_only=True))
        self.declare_parameter('urdf_path', '', ParameterDescriptor(
            description="URDF served on /robot_description until the graph publishes one; '' "
                        'takes the installed balancebot_description URDF.', read_only=True))
        self.declare_parameter('discovery_period_s', 1.0, float_descriptor(
            'How often the graph is searched for the listed topics, s.', 0.05, 60.0))
        self.declare_parameter('derived_rate_hz', 30.0, float_descriptor(
            'Rate of /tf and /live_view/state, Hz: the newest joint_states, odom, imu/data and '
            'wheel_torque_cmd are decoded at this rate, not per message (CPU left to the '
            'control loop).', 1.0, 1000.0))
        try:
            urdf = read_urdf(str(self.get_parameter('urdf_path').value) or None)
        except UrdfError as exc:
            msg = f'live_view: {exc}'
            raise ValueError(msg) from None
        self._wanted = {self.resolve_topic_name(t): t
                        for t in self.get_parameter('topics').value}
        self._latched = {self.resolve_topic_name(t)
                         for t in self.get_parameter('latched_topics').value}
        self._names = {self.resolve_topic_name(t): t for t in
                       ('imu/data', 'joint_states', 'odom', 'wheel_torque_cmd')}
        host = str(self.get_parameter('host').value)
        # Channels of known type are created before the server starts (see live_view.py).
        description = self.resolve_topic_name('robot_description')
        self._types = {topic: KNOWN_TYPES[name] for topic, name in self._wanted.items()
                       if name in KNOWN_TYPES}
        self._types[description] = 'std_msgs/msg/String'
        try:
            self.view = LiveView(host=host, port=int(self.get_parameter('port').value),
                                 urdf=urdf, topics=[(t, ty, t in self._latched or
                                                     t == description)
                                                    for t, ty in self._types.items()])
        except LiveViewError as exc:
            raise ValueError(str(exc)) from None
        self.view.log(description, serialize_message(String(data=urdf)))
        self._subs: dict[str, Any] = {}
        self.skipped: dict[str, str] = {}
        self._discover()
        period = float(self.get_parameter('discovery_period_s').value)
        self._timer = self.create_timer(period, self._discover)
        self._latest: dict[str, tuple[Any, bytes]] = {}
        self._derived_timer = self.create_timer(
            1.0 / float(self.get_parameter('derived_rate_hz').value), self._on_derived)
        self.get_logger().info(f'live view on ws://{host}:{self.view.port} (Foxglove: Open '
                               'connection -> Foxglove WebSocket; in a browser: '
                               f'{live_plot_url(host, self.view.port)})')

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic not in self._wanted or topic in self._subs or topic in self.skipped:
                continue
            typename = types[0]
            try:
                expected = self._types.get(topic)
                if expected is not None and expected != typename:
                    msg = f'type {typename} in the graph, the channel carries {expected}'
                    raise LiveViewError(msg)
                cls = message_class(typename)
                self.view.add_topic(topic, typename, latched=topic in self._latched)
            except (LiveViewError, ImportError, AttributeError, ValueError) as exc:
                self.skipped[topic] = str(exc)
                self.get_logger().warning(f'live view: {topic} not served: {exc}')
                continue
            qos = latched_qos() if topic in self._latched else qos_profile_sensor_data
            self._subs[topic] = self.create_subscription(
                cls, topic, lambda data, t=topic, c=cls: self._on_raw(t, c, data), qos,
                raw=True)

    def _on_raw(self, topic: str, cls: Any, data: bytes) -> None:
        role = self._names.get(topic)
        if role is not None:
            self._latest[role] = (cls, data)   # decoded by _on_derived
        self.view.log(topic, data)

    def _on_derived(self) -> None:
        latest, self._latest = self._latest, {}
        for role, (cls, data) in latest.items():
            try:
                msg = deserialize_message(data, cls)
                self._derive(role, msg, stamp_key(msg.header))
            except Exception as exc:   # a callback never throws: warn and go on
                self.get_logger().warning(f'live view: {role}: {exc}',
                                          throttle_duration_sec=5.0)

    def _derive(self, role: str, msg: Any, stamp: int) -> None:
        if role == 'joint_states':
            self.view.joint_states(stamp, dict(zip(msg.name, msg.position, strict=False)))
        elif role == 'odom':
            p, o = msg.pose.pose.position, msg.pose.pose.orientation
            self.view.odometry(stamp, msg.header.frame_id or 'odom',
                               msg.child_frame_id or 'base_link', position=(p.x, p.y, p.z),
                               orientation=(o.x, o.y, o.z, o.w),
                               speed_mps=msg.twist.twist.linear.x)
        elif role == 'imu/data':
            o = msg.orientation
            self.view.update_state(stamp, theta_deg=DEG * quaternion_to_pitch(o.x, o.y, o.z, o.w),
                                   theta_dot_dps=DEG * msg.angular_velocity.y)
        elif role == 'wheel_torque_cmd':
            self.view.update_state(stamp, torque_nm=msg.wrench.torque.y)

    def destroy_node(self) -> None:
        """Stop the WebSocket server, then destroy the node."""
        self.view.stop()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run balancebot_bringup live_view``."""
    run_node(LiveViewNode, args)


if __name__ == '__main__':
    main()
