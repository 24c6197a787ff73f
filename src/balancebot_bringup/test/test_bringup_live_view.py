"""live_view with real rclpy and a WebSocket client on loopback (Foxglove WebSocket protocol).

The node serves a private ROS graph (probe publishers and the description publisher) on a free
port of 127.0.0.1; a ``websockets`` client with subprotocol ``foxglove.sdk.v1`` (what
foxglove-sdk 0.30 servers accept: the ``foxglove.websocket.v1`` protocol under its new name; the
old name is refused with HTTP 400, tested) checks the
advertised channels and schema names, subscribes, and decodes what arrives: the forwarded CDR
messages (deserialized back with rclpy), the latched URDF, the JSON state and the transforms.
"""

from __future__ import annotations

import json
import math
import struct
import threading
import time

import pytest
from balancebot_bringup.live_view_node import LiveViewNode
from balancebot_bringup.testing import Probe, ros_context, spin_until
from balancebot_control.ros_conversions import (
    command_qos,
    fill_filtered_imu,
    latched_qos,
    make_wrench,
    set_stamp,
)
from balancebot_description.description_node import DescriptionPublisher
from balancebot_description.urdf_model import read_urdf
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String
from websockets.sync.client import connect

from balancebot_node_helpers import node_main

pytestmark = pytest.mark.ros
SUBPROTOCOL = 'foxglove.sdk.v1'
OLD_SUBPROTOCOL = 'foxglove.websocket.v1'
MESSAGE_DATA = 0x01


class Spinner:
    """Spin the executor in a thread while the test talks WebSocket in the main thread."""

    def __init__(self, executor):
        self._ex = executor
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.is_set():
            node_main.spin_slice(self._ex, 0.05)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(timeout=5.0)


class Client:
    """Minimal Foxglove WebSocket client: channels by topic, messages by topic."""

    def __init__(self, port, subprotocol=SUBPROTOCOL):
        self._connection = connect(f'ws://127.0.0.1:{port}', subprotocols=[subprotocol],
                                   open_timeout=10)
        self.ws = self._connection.__enter__()
        self.channels = {}
        self.subscriptions = {}
        self.messages = {}
        self.server_info = None

    def pump(self, until, timeout_s=15.0):
        end = time.monotonic() + timeout_s
        while not until():
            left = end - time.monotonic()
            if left <= 0:
                return False
            try:
                frame = self.ws.recv(timeout=min(left, 0.2))
            except TimeoutError:
                continue
            if isinstance(frame, str):
                op = json.loads(frame)
                if op['op'] == 'serverInfo':
                    self.server_info = op
                elif op['op'] == 'advertise':
                    for ch in op['channels']:
                        self.channels[ch['topic']] = ch
            elif frame[0] == MESSAGE_DATA:
                sub, _t = struct.unpack_from('<IQ', frame, 1)
                topic = self.subscriptions[sub]
                self.messages.setdefault(topic, []).append(bytes(frame[13:]))
        return True

    def close(self):
        self._connection.__exit__(None, None, None)

    def subscribe(self, topics):
        subs = []
        for i, topic in enumerate(topics, start=len(self.subscriptions) + 1):
            self.subscriptions[i] = topic
            subs.append({'id': i, 'channelId': self.channels[topic]['id']})
        self.ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))


def _imu(t_ns, theta, rate):
    msg = Imu()
    set_stamp(msg.header, t_ns)
    msg.header.frame_id = 'imu_link'
    fill_filtered_imu(msg, theta, rate, 1e-6, 1e-4)
    return msg


def _joints(t_ns, angle):
    msg = JointState()
    set_stamp(msg.header, t_ns)
    msg.name = ['left_wheel_joint', 'right_wheel_joint']
    msg.position = [angle, angle]
    msg.velocity = [0.0, 0.0]
    return msg


def _odom(t_ns, x, speed):
    msg = Odometry()
    set_stamp(msg.header, t_ns)
    msg.header.frame_id, msg.child_frame_id = 'odom', 'base_link'
    msg.pose.pose.position.x, msg.pose.pose.position.z = x, 0.04
    msg.pose.pose.orientation.w = 1.0
    msg.twist.twist.linear.x = speed
    return msg


EXPECTED = {
    '/imu/data': 'sensor_msgs/msg/Imu',
    '/joint_states': 'sensor_msgs/msg/JointState',
    '/odom': 'nav_msgs/msg/Odometry',
    '/wheel_torque_cmd': 'geometry_msgs/msg/WrenchStamped',
    '/robot_description': 'std_msgs/msg/String',
}


def test_channels_schemas_and_messages_over_the_websocket():
    with ros_context() as (ctx, ex):
        probe = Probe(ctx)
        ex.add_node(probe.node)
        pubs = {
            '/imu/data': probe.publisher(Imu, 'imu/data'),
            '/joint_states': probe.publisher(JointState, 'joint_states'),
            '/odom': probe.publisher(Odometry, 'odom', command_qos()),
            '/wheel_torque_cmd': probe.publisher(type(make_wrench(0, 0.0)), 'wheel_torque_cmd',
                                                 command_qos()),
        }
        description = DescriptionPublisher(context=ctx)
        ex.add_node(description)
        view = LiveViewNode(context=ctx, parameter_overrides=[
            Parameter('port', value=0), Parameter('discovery_period_s', value=0.1)])
        ex.add_node(view)
        port = view.view.port
        assert port > 0
        assert spin_until(ex, lambda: set(EXPECTED) <= set(view._subs) | {'/robot_description'}
                          and '/robot_description' in view._subs)
        with Spinner(ex):
            client = Client(port)
            try:
                wanted = {*EXPECTED, '/tf', '/live_view/state'}
                assert client.pump(lambda: wanted <= set(client.channels)), client.channels
                assert client.ws.subprotocol == SUBPROTOCOL
                assert client.server_info is not None
                for topic, typename in EXPECTED.items():
                    ch = client.channels[topic]
                    assert (ch['schemaName'], ch['encoding'], ch['schemaEncoding']) == (
                        typename, 'cdr', 'ros2msg'), topic
                    assert ch['schema'].strip()
                imu_def = client.channels['/imu/data']['schema']
                assert 'geometry_msgs/Quaternion orientation' in imu_def
                assert 'MSG: std_msgs/Header' in imu_def
                assert client.channels['/tf']['schemaName'] == 'foxglove.FrameTransforms'
                assert client.channels['/tf']['encoding'] == 'protobuf'
                assert client.channels['/live_view/state']['encoding'] == 'json'
                client.subscribe(sorted(wanted))
                # The URDF is latched: it arrives without being published again.
                assert client.pump(lambda: '/robot_description' in client.messages)
                urdf = deserialize_message(client.messages['/robot_description'][0], String)
                assert urdf.data == read_urdf()
                time.sleep(0.3)
                for k in range(1, 4):
                    t = k * 10_000_000
                    pubs['/imu/data'].publish(_imu(t, math.radians(2.0 * k), 0.1))
                    pubs['/joint_states'].publish(_joints(t, 0.5 * k))
                    pubs['/odom'].publish(_odom(t, 0.01 * k, 0.2))
                    pubs['/wheel_torque_cmd'].publish(make_wrench(t, 0.25 * k))
                    time.sleep(0.05)
                assert client.pump(lambda: all(len(client.messages.get(t, [])) >= 3
                                               for t in ('/imu/data', '/joint_states',
                                                         '/odom', '/wheel_torque_cmd'))), {
                    t: len(v) for t, v in client.messages.items()}
                imu = deserialize_message(client.messages['/imu/data'][-1], Imu)
                assert 2.0 * math.atan2(imu.orientation.y, imu.orientation.w) == \
                    pytest.approx(math.radians(6.0), abs=1e-12)
                odom = deserialize_message(client.messages['/odom'][-1], Odometry)
                assert odom.pose.pose.position.x == pytest.approx(0.03)
                assert client.pump(lambda: any(
                    json.loads(m).get('torque_nm') == 0.75
                    for m in client.messages.get('/live_view/state', [])))
                state = [json.loads(m) for m in client.messages['/live_view/state']]
                assert any(s.get('theta_deg') == pytest.approx(6.0) for s in state)
                assert any(s.get('speed_mps') == pytest.approx(0.2) for s in state)
                # Transforms: protobuf FrameTransforms with the URDF's links and odom.
                assert client.pump(lambda: len(client.messages.get('/tf', [])) >= 2)
                blob = b''.join(client.messages['/tf'])
                for frame in (b'base_link', b'left_wheel_link', b'right_wheel_link',
                              b'imu_link', b'body_link', b'odom'):
                    assert frame in blob, frame
            finally:
                client.close()
        assert view.view.counts['/imu/data'] >= 3


def test_latched_status_reaches_a_late_client_and_bad_setups_fail(caplog):
    with ros_context() as (ctx, ex):
        probe = Probe(ctx)
        ex.add_node(probe.node)
        status = probe.publisher(String, 'plant/episode_status', latched_qos())
        status.publish(String(data='{"state": "running"}'))
        view = LiveViewNode(context=ctx, parameter_overrides=[
            Parameter('port', value=0), Parameter('discovery_period_s', value=0.1)])
        ex.add_node(view)
        assert spin_until(ex, lambda: view.view.counts.get('/plant/episode_status', 0) >= 1)
        with Spinner(ex):
            # The pre-SDK subprotocol name is refused by this server (foxglove-sdk 0.30).
            from websockets.exceptions import InvalidStatus

            with pytest.raises(InvalidStatus, match='400'):
                Client(view.view.port, OLD_SUBPROTOCOL)
            client = Client(view.view.port)
            try:
                assert client.pump(lambda: '/plant/episode_status' in client.channels)
                client.subscribe(['/plant/episode_status'])
                # Published before the client existed: the re-send on subscribe delivers it.
                assert client.pump(lambda: '/plant/episode_status' in client.messages)
                got = deserialize_message(client.messages['/plant/episode_status'][0], String)
                assert json.loads(got.data) == {'state': 'running'}
            finally:
                client.close()
            # The client left: the server's unsubscribe callbacks ran without an error.
            time.sleep(0.5)
        failed = [r.getMessage() for r in caplog.records if 'Callback failed' in r.getMessage()]
        assert failed == []
        with pytest.raises(ValueError, match='cannot read URDF'):
            LiveViewNode('live_view_bad', context=ctx, parameter_overrides=[
                Parameter('port', value=0), Parameter('urdf_path', value='/nonexistent.urdf')])
        # The port is taken: a second server on it fails with a clear message.
        with pytest.raises(ValueError, match=f'cannot serve on 127.0.0.1:{view.view.port}'):
            LiveViewNode('live_view_twice', context=ctx, parameter_overrides=[
                Parameter('port', value=view.view.port)])


def test_a_client_connected_before_the_graph_gets_every_topic():
    """A client connected before the topics exist receives them (channels advertised at start).

    Channels added while a client is connected were refused or never served by foxglove-sdk
    0.30.3 (seen in a demo run).
    """
    with ros_context() as (ctx, ex):
        view = LiveViewNode(context=ctx, parameter_overrides=[
            Parameter('port', value=0), Parameter('discovery_period_s', value=0.05)])
        ex.add_node(view)
        probe = Probe(ctx)
        ex.add_node(probe.node)
        with Spinner(ex):
            client = Client(view.view.port)
            try:
                assert client.pump(lambda: {'/imu/data', '/imu/data_raw', '/joint_states',
                                            '/odom'} <= set(client.channels))
                client.subscribe(sorted(client.channels))
                pubs = [probe.publisher(Imu, 'imu/data'), probe.publisher(Imu, 'imu/data_raw')]
                joints = probe.publisher(JointState, 'joint_states')
                assert client.pump(lambda: {'/imu/data', '/imu/data_raw',
                                            '/joint_states'} <= set(view._subs), timeout_s=10)
                time.sleep(0.3)
                for k in range(5):
                    for pub in pubs:
                        pub.publish(_imu(k * 10_000_000, 0.01 * k, 0.0))
                    joints.publish(_joints(k * 10_000_000, 0.1 * k))
                    time.sleep(0.02)
                topics = ('/imu/data', '/imu/data_raw', '/joint_states')
                assert client.pump(lambda: all(len(client.messages.get(t, [])) >= 5
                                               for t in topics)), {
                    t: len(v) for t, v in client.messages.items()}
            finally:
                client.close()


def test_live_view_core_imports_without_rclpy():
    import subprocess
    import sys

    code = "import sys; sys.modules['rclpy'] = None; import balancebot_bringup.live_view"
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            check=False, timeout=60)
    assert result.returncode == 0, result.stderr


def test_unknown_type_is_refused_with_a_reason():
    from balancebot_bringup.live_view import LiveViewError, ros2msg_schema

    assert ros2msg_schema('sensor_msgs/msg/Imu')[0] == 'sensor_msgs/msg/Imu'
    with pytest.raises(LiveViewError, match='no_pkg/msg/Nothing'):
        ros2msg_schema('no_pkg/msg/Nothing')
    assert qos_profile_sensor_data is not None


def _layout_topics(node, found):
    """Topic names a Foxglove layout refers to (message paths, topic fields, 3D topics)."""
    if isinstance(node, dict):
        for key, value in node.items():
            if key in ('value', 'topicPath', 'topicToRender', 'topic') and isinstance(value, str):
                found.add(value)
            elif key == 'topics' and isinstance(value, dict):
                found.update(value)
            else:
                _layout_topics(value, found)
    elif isinstance(node, list):
        for item in node:
            _layout_topics(item, found)
    return found


def test_foxglove_layout_uses_only_what_the_live_view_serves():
    from balancebot_bringup.live_view import DEFAULT_TOPICS, STATE_SCHEMA, STATE_TOPIC, TF_TOPIC
    from balancebot_description.urdf_model import share_dir

    layout = json.loads((share_dir() / 'config' / 'foxglove_layout.json').read_text())

    def panels(tree):
        if isinstance(tree, str):
            return {tree}
        return panels(tree['first']) | panels(tree['second'])

    assert panels(layout['layout']) == set(layout['configById'])   # every panel is placed
    refs = _layout_topics(layout['configById'], set())
    served = {('/' + t).replace('//', '/') for t in DEFAULT_TOPICS} | {TF_TOPIC, STATE_TOPIC}
    topics = {r.split('.')[0] for r in refs}
    assert topics and topics <= served, topics - served
    fields = {r.split('.', 1)[1] for r in refs if r.startswith(STATE_TOPIC + '.')}
    assert fields and fields <= set(STATE_SCHEMA['properties'])
