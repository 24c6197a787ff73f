"""rosbag2 recorder with ``rosbags`` (no rosbag2 install needed): the ``record`` CLI and API.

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
    'plant/ground_truth_pose': 'geometry_msgs/msg/PoseStamped',
    'cmd_vel': 'geometry_msgs/msg/Twist',
    'drive/reference': 'nav_msgs/msg/Odometry',
    'yaw_torque_cmd': 'geometry_msgs/msg/WrenchStamped',
    'plant/applied_torque': 'geometry_msgs/msg/WrenchStamped',
    'plant/episode_status': 'std_msgs/msg/String',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
}
SENSOR_TOPICS = ('imu/data_raw', 'imu/data', 'joint_states')
LATCHED_TOPICS = ('plant/episode_status',)
# transient local, depth 1000 (the plant's TRUTH_QOS)
HISTORY_TOPICS = ('plant/ground_truth', 'plant/ground_truth_pose', 'plant/applied_torque')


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


def ros_message_type(msgtype: str) -> Any:
    """``pkg/msg/Name`` -> the rclpy message class (ImportError/AttributeError when absent)."""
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
    """Record ``topics`` (or every topic, ``all_topics``) into a rosbag2 at ``path``.

    Topic names are resolved by the recorder node (``--ros-args -r __ns:=/bot`` records
    ``/bot/imu/data_raw``). A topic's type comes from :data:`TOPIC_TYPES` (the graph's topics, so
    they are subscribed before their publishers exist) or from the ROS graph once a publisher is
    discovered (:meth:`poll`, called periodically by the ``record`` CLI): any type the rosbags
    Jazzy typestore knows and rclpy can import. Topics of other types are skipped with a reason
    in :attr:`skipped`.
    """

    def __init__(self, path: Path | str, topics: Sequence[str] = (), *, context: Any = None,
                 storage: str = 'mcap', timestamps: str = 'header',
                 node_name: str = 'bag_recorder', all_topics: bool = False,
                 cli_args: Sequence[str] | None = None) -> None:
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
        if not topics and not all_topics:
            msg = 'recorder: no topics to record (name some or use -a)'
            raise RecorderError(msg)
        self.timestamps = timestamps
        self.all_topics = all_topics
        self.plugin = storage_plugin(storage)
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self.node = Node(node_name, context=context,
                         cli_args=None if cli_args is None else list(cli_args))
        self.counts: dict[str, int] = {}
        self.skipped: dict[str, str] = {}
        self.subscriptions: dict[str, Any] = {}   # resolved name -> rclpy subscription
        self._last_ns = 0
        self._connections: dict[str, Any] = {}
        self._pending: dict[str, str] = {}       # resolved name -> requested name (type unknown)
        self._closed = False
        known: list[tuple[str, str, str]] = []
        for topic in topics:
            name = self.node.resolve_topic_name(topic)
            msgtype = TOPIC_TYPES.get(topic) or TOPIC_TYPES.get(name)
            if msgtype is None:
                self._pending[name] = topic
            else:
                known.append((topic, name, msgtype))
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.writer = Writer(self.path, version=9, storage_plugin=self.plugin)
        self.writer.open()
        try:
            for topic, name, msgtype in known:
                self._subscribe(name, msgtype, _sub_qos(topic), _bag_qos(topic))
        except Exception:
            self.close()
            self.node.destroy_node()
            raise

    def _subscribe(self, name: str, msgtype: str, sub_qos: Any, bag_qos: Any) -> bool:
        if msgtype not in self.typestore.types:
            self.skipped[name] = f'type {msgtype} unknown to the rosbags Jazzy typestore'
            return False
        try:
            ros_type = ros_message_type(msgtype)
        except (ImportError, AttributeError, ValueError):
            self.skipped[name] = f'type {msgtype} not importable in Python here'
            return False
        conn = self.writer.add_connection(name, msgtype, typestore=self.typestore,
                                          offered_qos_profiles=[bag_qos])
        self._connections[name] = conn
        self.counts[name] = 0
        stamped = is_stamped(self.typestore, msgtype)
        self.subscriptions[name] = self.node.create_subscription(
            ros_type, name, lambda data, n=name, s=stamped: self._on_message(n, s, data),
            sub_qos, raw=True)
        return True

    def matched(self, required: Sequence[str] = ()) -> bool:
        """True when the subscriptions matched their publishers.

        Every subscription of a topic in ``required`` (names as given to the recorder) must have
        a publisher; every other one must have matched each publisher the ROS graph knows of.
        """
        wanted = {self.node.resolve_topic_name(t) for t in required}
        for name, sub in self.subscriptions.items():
            known = self.node.count_publishers(name)
            if name in wanted and known == 0:
                return False
            if sub.get_publisher_count() < known:
                return False
        return True

    def poll(self) -> list[str]:
        """Subscribe newly discovered topics (``all_topics``, or named ones of unknown type)."""
        added = []
        for name, types in self.node.get_topic_names_and_types():
            if name in self._connections or name in self.skipped:
                continue
            if not (self.all_topics or name in self._pending):
                continue
            if len(types) != 1:
                self.skipped[name] = f'several types {types}'
                continue
            infos = self.node.get_publishers_info_by_topic(name)
            if not infos:
                continue
            sub_qos, bag_qos = _discovered_qos(infos)
            if self._subscribe(name, types[0], sub_qos, bag_qos):
                self._pending.pop(name, None)
                added.append(name)
        return added

    @property
    def pending(self) -> list[str]:
        """Named topics still waiting for a publisher (their type is not known yet)."""
        return sorted(self._pending)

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


def is_stamped(typestore: Any, msgtype: str) -> bool:
    """True when the CDR bytes 4..12 of ``msgtype`` are a time: a leading Header or Clock."""
    try:
        first = typestore.fielddefs[msgtype][1][0]
    except (KeyError, IndexError):
        return False
    return first[1][1] in ('std_msgs/msg/Header', 'builtin_interfaces/msg/Time')


def _discovered_qos(infos: Sequence[Any]) -> tuple[Any, Any]:
    """Subscription and bag QoS compatible with every discovered publisher of a topic."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    best_effort = any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos)
    latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    sub = QoSProfile(depth=1000,
                     reliability=(ReliabilityPolicy.BEST_EFFORT if best_effort
                                  else ReliabilityPolicy.RELIABLE),
                     durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                 else DurabilityPolicy.VOLATILE))
    zero = QosTime(0, 0)
    bag = Qos(QosHistory.KEEP_LAST, 10,
              QosReliability.BEST_EFFORT if best_effort else QosReliability.RELIABLE,
              QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
              zero, zero, QosLiveliness.AUTOMATIC, zero, False)
    return sub, bag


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


def build_parser() -> argparse.ArgumentParser:
    """CLI of ``record`` (the options of ``ros2 bag record`` it supports)."""
    from balancebot_node_helpers import cli

    ap = cli.ArgumentParser(
        prog='record', description='Record topics to a rosbag2 (pip-only ros2 bag record). '
        'Without topics and -a: the graph topics. --ros-args (remaps, __ns) apply to the '
        'recorder node: relative topic names resolve in its namespace.')
    ap.add_argument('topics', nargs='*', help='topics to record')
    ap.add_argument('--topics', dest='more_topics', nargs='+', default=[],
                    help='more topics (as ros2 bag record --topics)')
    ap.add_argument('-a', '--all', action='store_true',
                    help='record every topic (discovered while recording)')
    ap.add_argument('-o', '--output', default=None,
                    help='bag directory (must not exist; default rosbag2_<date>-<time>)')
    ap.add_argument('-s', '--storage', choices=('mcap', 'sqlite3'), default='mcap')
    ap.add_argument('--timestamps', choices=('header', 'receive'), default='header',
                    help='bag time: header stamps (default) or receive time')
    ap.add_argument('--duration', type=float, default=None, help='stop after this many s')
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """``record``: record topics until Ctrl-C (or ``--duration`` s); exit 2 on bad arguments."""
    import rclpy
    from balancebot_node_helpers.node_main import is_shutdown_race
    from rclpy.executors import ExternalShutdownException
    from rclpy.utilities import remove_ros_args

    from balancebot_bringup.graph import GRAPH_TOPICS
    from balancebot_node_helpers import cli

    full = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(remove_ros_args(['record', *full])[1:])
    topics = [*args.topics, *args.more_topics]
    if not topics and not args.all:
        topics = list(GRAPH_TOPICS)
    output = args.output or time.strftime('rosbag2_%Y_%m_%d-%H_%M_%S')
    if args.duration is not None and not args.duration > 0.0:
        return cli.fail('record', f'--duration must be > 0, got {args.duration}')
    rclpy.init(args=['record', *full])
    rec = None
    try:
        try:
            rec = BagRecorder(output, topics, storage=args.storage, timestamps=args.timestamps,
                              all_topics=args.all)
        except (RecorderError, OSError) as exc:
            return cli.fail('record', exc)
        end = None if args.duration is None else time.monotonic() + args.duration
        next_poll = 0.0
        while end is None or time.monotonic() < end:
            if time.monotonic() >= next_poll:
                rec.poll()
                next_poll = time.monotonic() + 0.5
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
        print(f'wrote {output}: {rec.counts}')
        if rec.pending:
            print(f'record: never saw a publisher of {rec.pending} (type unknown, not recorded)',
                  file=sys.stderr)
        for name, why in sorted(rec.skipped.items()):
            print(f'record: skipped {name}: {why}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
