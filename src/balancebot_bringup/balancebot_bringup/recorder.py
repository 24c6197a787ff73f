"""rosbag2 recorder of the graph topics with ``rosbags`` (no rosbag2 install needed).

Subscriptions are ``raw=True``: the CDR bytes go straight into the bag (no deserialization), with
each connection's message definition and type hash taken from the rosbags Jazzy typestore, so
``ros2 bag info`` / ``ros2 bag play`` on a full install can read the bag. Storage: mcap when the
installed rosbags supports it, else sqlite3. Bag timestamps are the messages' header stamps (the
sample time; ``/clock`` its own time; un-stamped messages the newest stamp seen) so a lockstep
bag plays back at the simulated rate; ``timestamps='receive'`` uses the receive time instead.
QoS per topic matches the publisher (sensor streams best-effort, status latched), depth 1000.

:func:`read_bag` reads a bag back (topic -> list of (timestamp_ns, message)) with rosbags.
"""

from __future__ import annotations

import argparse
import struct
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

TOPIC_TYPES: dict[str, str] = {
    '/clock': 'rosgraph_msgs/msg/Clock',
    'imu/data_raw': 'sensor_msgs/msg/Imu',
    'imu/data': 'sensor_msgs/msg/Imu',
    'joint_states': 'sensor_msgs/msg/JointState',
    'u_theta': 'geometry_msgs/msg/WrenchStamped',
    'u_x': 'geometry_msgs/msg/WrenchStamped',
    'wheel_torque_cmd': 'geometry_msgs/msg/WrenchStamped',
    'plant/ground_truth': 'nav_msgs/msg/Odometry',
    'plant/applied_torque': 'geometry_msgs/msg/WrenchStamped',
    'plant/episode_status': 'std_msgs/msg/String',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
}
SENSOR_TOPICS = ('imu/data_raw', 'imu/data', 'joint_states')
LATCHED_TOPICS = ('plant/episode_status',)
HISTORY_TOPICS = ('plant/ground_truth', 'plant/applied_torque')  # transient local, depth 1000
UNSTAMPED = ('std_msgs/msg/String', 'diagnostic_msgs/msg/DiagnosticArray')


class RecorderError(RuntimeError):
    """The bag cannot be written or read (the message names the path/topic)."""


def absolute(topic: str) -> str:
    """Relative graph topic -> the absolute name stored in the bag (root namespace)."""
    return topic if topic.startswith('/') else '/' + topic


def storage_plugin(preferred: str = 'mcap') -> Any:
    """Rosbags StoragePlugin for ``preferred`` (mcap falls back to sqlite3 when unsupported)."""
    from rosbags.rosbag2 import StoragePlugin

    if preferred == 'mcap' and hasattr(StoragePlugin, 'MCAP'):
        return StoragePlugin.MCAP
    return StoragePlugin.SQLITE3


def _ros_type(msgtype: str) -> Any:
    pkg, kind, name = msgtype.split('/')
    module = __import__(f'{pkg}.{kind}', fromlist=[name])
    return getattr(module, name)


def _bag_qos(topic: str) -> Any:
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    zero = QosTime(0, 0)
    best_effort = topic in SENSOR_TOPICS
    latched = topic in LATCHED_TOPICS
    history = topic in HISTORY_TOPICS
    return Qos(QosHistory.KEEP_LAST, 1 if latched else 100 if history else 10,
               QosReliability.BEST_EFFORT if best_effort else QosReliability.RELIABLE,
               QosDurability.TRANSIENT_LOCAL if latched or history else QosDurability.VOLATILE,
               zero, zero, QosLiveliness.AUTOMATIC, zero, False)


def _sub_qos(topic: str) -> Any:
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    if topic in LATCHED_TOPICS or topic in HISTORY_TOPICS:
        return QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
    reliability = (ReliabilityPolicy.BEST_EFFORT if topic in SENSOR_TOPICS or topic == '/clock'
                   else ReliabilityPolicy.RELIABLE)
    return QoSProfile(depth=1000, reliability=reliability)


def cdr_stamp_ns(data: bytes) -> int | None:
    """Header stamp (or Clock time) of a little-endian CDR message: bytes 4..12."""
    if len(data) < 12 or data[1] != 1:  # encapsulation CDR_LE = 0x0001
        return None
    sec, nanosec = struct.unpack_from('<iI', data, 4)
    return sec * 1_000_000_000 + nanosec


class BagRecorder:
    """Record ``topics`` into a rosbag2 at ``path`` from a node on ``context``."""

    def __init__(self, path: Path | str, topics: Sequence[str], *, context: Any = None,
                 storage: str = 'mcap', timestamps: str = 'header',
                 node_name: str = 'bag_recorder') -> None:
        from rclpy.node import Node
        from rosbags.rosbag2 import Writer
        from rosbags.typesys import Stores, get_typestore

        self.path = Path(path)
        if self.path.exists():
            msg = f'bag {self.path} already exists (rosbag2 will not overwrite it)'
            raise RecorderError(msg)
        if timestamps not in ('header', 'receive'):
            msg = f'recorder timestamps must be header or receive, got {timestamps!r}'
            raise RecorderError(msg)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.timestamps = timestamps
        self.plugin = storage_plugin(storage)
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self.writer = Writer(self.path, version=9, storage_plugin=self.plugin)
        self.writer.open()
        self.node = Node(node_name, context=context)
        self.counts: dict[str, int] = {}
        self._last_ns = 0
        self._connections: dict[str, Any] = {}
        self._closed = False
        for topic in topics:
            msgtype = TOPIC_TYPES.get(topic)
            if msgtype is None:
                msg = f'recorder: no message type known for topic {topic!r}'
                raise RecorderError(msg)
            name = absolute(topic)
            conn = self.writer.add_connection(name, msgtype, typestore=self.typestore,
                                              offered_qos_profiles=[_bag_qos(topic)])
            self._connections[name] = conn
            self.counts[name] = 0
            stamped = msgtype not in UNSTAMPED
            self.node.create_subscription(
                _ros_type(msgtype), topic,
                lambda data, n=name, s=stamped: self._on_message(n, s, data),
                _sub_qos(topic), raw=True)

    def _on_message(self, name: str, stamped: bool, data: bytes) -> None:
        if self._closed:
            return
        if self.timestamps == 'receive':
            t_ns = time.time_ns()
        else:
            stamp = cdr_stamp_ns(data) if stamped else None
            t_ns = self._last_ns if stamp is None else stamp
            self._last_ns = max(self._last_ns, t_ns)
        self.writer.write(self._connections[name], t_ns, data)
        self.counts[name] += 1

    def close(self) -> None:
        """Finish the bag (writes metadata.yaml)."""
        if not self._closed:
            self._closed = True
            self.writer.close()


def read_bag(path: Path | str, topics: Sequence[str] | None = None,
             ) -> dict[str, list[tuple[int, Any]]]:
    """Deserialize a bag with rosbags: absolute topic -> [(timestamp_ns, message), ...]."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    p = Path(path)
    if not (p / 'metadata.yaml').is_file():
        msg = f'{p} is not a rosbag2 directory (no metadata.yaml)'
        raise RecorderError(msg)
    out: dict[str, list[tuple[int, Any]]] = {}
    wanted = None if topics is None else {absolute(t) for t in topics}
    with AnyReader([p], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
        for c in conns:
            out.setdefault(c.topic, [])
        for conn, t_ns, raw in reader.messages(connections=conns):
            out[conn.topic].append((t_ns, reader.deserialize(raw, conn.msgtype)))
    return out


def bag_summary(path: Path | str) -> dict[str, Any]:
    """Storage, duration and message count per topic (what ``ros2 bag info`` prints)."""
    import yaml
    from rosbags.rosbag2 import Reader

    meta = yaml.safe_load((Path(path) / 'metadata.yaml').read_text())
    meta = meta['rosbag2_bagfile_information']
    with Reader(Path(path)) as reader:
        return {
            'storage': meta['storage_identifier'],
            'duration_s': reader.duration * 1e-9,
            'messages': reader.message_count,
            'topics': {c.topic: {'type': c.msgtype, 'count': c.msgcount}
                       for c in reader.connections},
        }


def main(argv: Sequence[str] | None = None) -> int:
    """``record``: record the graph topics until Ctrl-C (or ``--duration`` s)."""
    import rclpy
    from balancebot_node_helpers.node_main import is_shutdown_race
    from rclpy.executors import ExternalShutdownException

    from balancebot_bringup.graph import GRAPH_TOPICS

    ap = argparse.ArgumentParser(description='Record the balancebot graph topics to rosbag2.')
    ap.add_argument('bag', help='output bag directory (must not exist)')
    ap.add_argument('--topics', nargs='*', default=list(GRAPH_TOPICS))
    ap.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap')
    ap.add_argument('--timestamps', choices=('header', 'receive'), default='header')
    ap.add_argument('--duration', type=float, default=None, help='stop after this many s')
    args = ap.parse_args(argv)
    rclpy.init()
    rec = None
    try:
        rec = BagRecorder(args.bag, args.topics, storage=args.storage,
                          timestamps=args.timestamps)
        end = None if args.duration is None else time.monotonic() + args.duration
        while end is None or time.monotonic() < end:
            rclpy.spin_once(rec.node, timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:
        if not is_shutdown_race(exc):
            raise
    finally:
        if rec is not None:
            rec.close()
            rec.node.destroy_node()
        rclpy.try_shutdown()
    if rec is not None:
        print(f'wrote {args.bag}: {rec.counts}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
