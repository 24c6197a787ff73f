"""``play``: publish a rosbag2's topics with rclpy and ``rosbags`` (pip-only ``ros2 bag play``).

The stored CDR bytes are published as they are (``publish(bytes)``: stamps and values exactly as
recorded) on the bag's topic names (``--ros-args -r /imu/data_raw:=/bot/imu/data_raw`` remaps),
paced by the bag time (``--rate`` scales it; ``--rate 0``: as fast as possible). ``--clock``
publishes ``/clock`` = the bag time of every new timestamp before its messages (what
``ros2 bag play --clock`` does), so nodes with ``use_sim_time`` run on the recording's time.

``--lockstep TOPIC`` (e.g. ``wheel_torque_cmd``) replaces the pacing by a handshake: before the
messages of a new header stamp are published, the player waits until ``TOPIC`` carried the
previous stamp, re-publishing that stamp's messages every ``RESEND_S`` while it waits (as the
lockstep plant does: the nodes answer a repeated stamp from their caches) and giving up after
``--answer-timeout`` s: a lockstep bag replayed into the controllers-only graph then loses no
best-effort sample however loaded the machine is or however late its nodes matched.

Default topics: every topic of the bag except ``/clock`` (use ``--clock``); docs/ros-interface.md
lists the selections for each bringup.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from balancebot_bringup.recorder import (
    RecorderError,
    absolute,
    cdr_stamp_ns,
    is_stamped,
    ros_message_type,
)

#: Bag topics never played unless named: the clock is re-published from the bag time instead.
NOT_BY_DEFAULT = ('/clock',)
#: --lockstep: re-publish the unanswered stamp's messages after this long, s (the plant's 0.25).
RESEND_S = 0.25
#: After every subscriber matched (seen from our side), wait this long before the first message.
MATCH_SETTLE_S = 0.5


class PlayError(RuntimeError):
    """The bag cannot be played (the message names the bag, topic or option)."""


def _pub_qos(conn: Any) -> Any:
    """Reliable (matches reliable and best-effort readers); transient local if recorded so."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    latched = False
    profiles = getattr(getattr(conn, 'ext', None), 'offered_qos_profiles', None) or []
    for qos in profiles:
        latched = latched or getattr(getattr(qos, 'durability', None), 'name', '') \
            == 'TRANSIENT_LOCAL'
    return QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                  else DurabilityPolicy.VOLATILE))


class BagPlayer:
    """Publishers for a bag's chosen topics on a node of ``context`` (see module docstring)."""

    def __init__(self, path: Path | str, topics: Sequence[str] | None = None, *,
                 context: Any = None, clock: bool = False, node_name: str = 'bag_player',
                 lockstep: str | None = None, cli_args: Sequence[str] | None = None) -> None:
        from rclpy.node import Node
        from rosbags.rosbag2 import Reader
        from rosbags.typesys import Stores, get_typestore

        self.path = Path(path)
        if not (self.path / 'metadata.yaml').is_file():
            msg = f'{self.path} is not a rosbag2 directory (no metadata.yaml)'
            raise PlayError(msg)
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self.reader = Reader(self.path)
        self.reader.open()
        by_topic = {c.topic: c for c in self.reader.connections}
        if topics is None:
            wanted = [t for t in by_topic if t not in NOT_BY_DEFAULT]
        else:
            wanted = [absolute(t) for t in topics]
            missing = [t for t in wanted if t not in by_topic]
            if missing:
                self.reader.close()
                msg = f'bag {self.path} has no topic(s) {missing} (it has {sorted(by_topic)})'
                raise PlayError(msg)
        self.connections = [by_topic[t] for t in wanted]
        self.node = Node(node_name, context=context,
                         cli_args=None if cli_args is None else list(cli_args))
        self._pubs: dict[int, Any] = {}
        self._stamped: dict[int, bool] = {}
        try:
            for conn in self.connections:
                try:
                    ros_type = ros_message_type(conn.msgtype)
                except (ImportError, AttributeError, ValueError):
                    msg = f'topic {conn.topic}: type {conn.msgtype} is not importable here'
                    raise PlayError(msg) from None
                self._pubs[conn.id] = self.node.create_publisher(ros_type, conn.topic,
                                                                 _pub_qos(conn))
                self._stamped[conn.id] = is_stamped(self.typestore, conn.msgtype)
        except Exception:
            self.close()
            raise
        self._clock_pub = None
        if clock:
            from rosgraph_msgs.msg import Clock

            self._clock_pub = self.node.create_publisher(Clock, '/clock', 10)
        self.answered: set[int] = set()
        self.lockstep = lockstep
        self._answer_sub = None
        if lockstep is not None:
            from geometry_msgs.msg import WrenchStamped
            from rclpy.qos import QoSProfile, ReliabilityPolicy

            self._answer_sub = self.node.create_subscription(
                WrenchStamped, lockstep,
                lambda m: self.answered.add(m.header.stamp.sec * 1_000_000_000
                                            + m.header.stamp.nanosec),
                QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        self.counts: dict[str, int] = {c.topic: 0 for c in self.connections}
        self.timeouts = 0
        self.resends = 0

    def wait_for_subscribers(self, spin: Callable[[float], None], timeout_s: float) -> bool:
        """Spin until every publisher (and the ``lockstep`` answer subscription) is matched.

        Then ``MATCH_SETTLE_S`` more: matching is per side, and a subscriber that our publisher
        already counts may not have matched it yet (a best-effort message is then lost; CI
        once missed the first 13 samples). Returns False when the timeout came first.
        """
        end = time.monotonic() + timeout_s

        def matched() -> bool:
            return (all(p.get_subscription_count() > 0 for p in self._pubs.values())
                    and (self._answer_sub is None or self._answer_sub.get_publisher_count() > 0))

        while time.monotonic() < end:
            if matched():
                settle = time.monotonic() + MATCH_SETTLE_S
                while time.monotonic() < settle:
                    spin(0.05)
                return True
            spin(0.05)
        return matched()

    def _publish_clock(self, t_ns: int) -> None:
        from rosgraph_msgs.msg import Clock

        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(int(t_ns), 1_000_000_000)
        self._clock_pub.publish(msg)

    def _wait_answer(self, stamp: int, group: list[tuple[int, bytes]],
                     spin: Callable[[float], None], timeout_s: float) -> None:
        """Wait for the answer to ``stamp``, re-publishing ``group`` every RESEND_S."""
        now = time.monotonic()
        end, resend = now + timeout_s, now + RESEND_S
        while stamp not in self.answered:
            now = time.monotonic()
            if now > end:
                self.timeouts += 1
                return
            if now > resend:
                self.resends += 1
                for conn_id, data in group:
                    self._pubs[conn_id].publish(data)
                resend = now + RESEND_S
            spin(0.01)

    def play(self, spin: Callable[[float], None], *, rate: float = 1.0,
             answer_timeout_s: float = 2.0, start_s: float = 0.0) -> dict[str, int]:
        """Publish every message in bag-time order; ``spin(timeout)`` runs between messages.

        Returns the number of messages published per topic.
        """
        if not rate >= 0.0:
            msg = f'play rate must be >= 0, got {rate!r}'
            raise PlayError(msg)
        t0_bag: int | None = None
        t0_wall = time.monotonic()
        last_clock: int | None = None
        last_stamp: int | None = None
        group: list[tuple[int, bytes]] = []      # the messages stamped last_stamp
        start_ns = round(start_s * 1e9)
        for conn, t_ns, data in self.reader.messages(connections=self.connections):
            if t0_bag is None:
                t0_bag = t_ns
            if t_ns - t0_bag < start_ns:
                continue
            stamp = cdr_stamp_ns(data) if self._stamped[conn.id] else None
            if self.lockstep is not None:
                if stamp is not None and last_stamp is not None and stamp != last_stamp:
                    self._wait_answer(last_stamp, group, spin, answer_timeout_s)
                    group = []
            elif rate > 0.0:
                target = t0_wall + (t_ns - t0_bag - start_ns) * 1e-9 / rate
                while (wait := target - time.monotonic()) > 0.0:
                    spin(min(wait, 0.05))
            if self._clock_pub is not None and t_ns != last_clock:
                self._publish_clock(t_ns)
                last_clock = t_ns
            self._pubs[conn.id].publish(data)
            self.counts[conn.topic] += 1
            if stamp is not None:
                last_stamp = stamp
                group.append((conn.id, data))
            spin(0.0)
        if self.lockstep is not None and last_stamp is not None:
            self._wait_answer(last_stamp, group, spin, answer_timeout_s)
        return dict(self.counts)

    def close(self) -> None:
        """Close the bag and destroy the node."""
        self.reader.close()
        node = getattr(self, 'node', None)
        if node is not None:
            node.destroy_node()
            self.node = None


def build_parser() -> argparse.ArgumentParser:
    """CLI of ``play`` (the options of ``ros2 bag play`` it supports, plus ``--lockstep``)."""
    from balancebot_node_helpers import cli

    ap = cli.ArgumentParser(
        prog='play', description='Publish the topics of a rosbag2 (pip-only ros2 bag play).')
    ap.add_argument('bag', help='bag directory')
    ap.add_argument('--topics', nargs='+', default=None,
                    help='topics to play (default: every topic but /clock)')
    ap.add_argument('-r', '--rate', type=float, default=1.0,
                    help='bag time per wall time (0: as fast as possible)')
    ap.add_argument('--clock', action='store_true', help='publish /clock from the bag time')
    ap.add_argument('--start-offset', type=float, default=0.0, help='skip the first s of bag')
    ap.add_argument('--delay', type=float, default=2.0,
                    help='wait up to this long (s) for subscribers before playing')
    ap.add_argument('--lockstep', default=None, metavar='TOPIC',
                    help='wait for TOPIC (WrenchStamped) to carry each stamp before the next')
    ap.add_argument('--answer-timeout', type=float, default=2.0,
                    help='--lockstep: give up waiting for an answer after this long, s')
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """``play``: exit 0 after the bag was played, 2 on bad arguments or an unreadable bag."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.utilities import remove_ros_args

    from balancebot_node_helpers import cli

    full = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(remove_ros_args(['play', *full])[1:])
    if not args.rate >= 0.0 or args.delay < 0.0 or args.answer_timeout <= 0.0:
        return cli.fail('play', f'--rate ({args.rate}) and --delay ({args.delay}) must be >= 0 '
                        f'and --answer-timeout ({args.answer_timeout}) > 0')
    rclpy.init(args=['play', *full])
    player = None
    executor = SingleThreadedExecutor()
    try:
        try:
            player = BagPlayer(args.bag, args.topics, clock=args.clock, lockstep=args.lockstep)
        except (PlayError, RecorderError, OSError) as exc:
            return cli.fail('play', exc)
        executor.add_node(player.node)

        def spin(timeout_s: float) -> None:
            executor.spin_once(timeout_sec=timeout_s)

        player.wait_for_subscribers(spin, args.delay)
        counts = player.play(spin, rate=args.rate, answer_timeout_s=args.answer_timeout,
                             start_s=args.start_offset)
        extra = (f' ({player.resends} resends, {player.timeouts} answer timeouts)'
                 if player.resends or player.timeouts else '')
        print(f'played {args.bag}: {counts}{extra}')
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if player is not None:
            player.close()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
