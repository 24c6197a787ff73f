"""``teleop_keyboard`` node and executable: keys -> ``cmd_vel`` (keys: :mod:`.teleop_keyboard`).

Publishes geometry_msgs/Twist on ``cmd_vel`` (reliable, depth 10, as teleop_twist_keyboard) at
``rate_hz``; parameters: the start speeds, their maxima, the hold time of a key. See the module
docstring of :mod:`balancebot_bringup.teleop_keyboard` for the keys, the hold and the exit rules.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from typing import Any

from balancebot_control.ros_conversions import command_qos, float_descriptor
from geometry_msgs.msg import Twist
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node

from balancebot_bringup.teleop_keyboard import (
    QUIT_KEYS,
    SPEED_KEYS,
    KeyReader,
    TeleopError,
    TeleopLimits,
    TeleopState,
    apply_key,
    command_at,
    key_map_text,
)


class TeleopKeyboard(Node):
    """Publishes the keys' ``cmd_vel`` (see module docstring); keys come via :meth:`key`."""

    def __init__(self, node_name: str = 'teleop_keyboard', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.declare_parameter('speed_mps', 0.3, float_descriptor(
            'Forward speed of the motion keys at start, m/s.', 0.0, 2.0))
        self.declare_parameter('turn_dps', 45.0, float_descriptor(
            'Turn rate of the motion keys at start, deg/s.', 0.0, 360.0))
        self.declare_parameter('max_speed_mps', 0.5, float_descriptor(
            'Highest forward speed q/w can reach, m/s.', 1e-3, 2.0))
        self.declare_parameter('max_turn_dps', 90.0, float_descriptor(
            'Highest turn rate q/e can reach, deg/s.', 1e-3, 360.0))
        self.declare_parameter('key_timeout_s', 0.5, float_descriptor(
            'A motion key holds this long; zero twist after it, s.', 0.01, 10.0))
        self.declare_parameter('rate_hz', 10.0, float_descriptor(
            'Publishing rate of cmd_vel, Hz.', 0.1, 100.0, read_only=True))
        self.limits = self._limits({})
        self.state = TeleopState(
            speed_mps=min(float(self.get_parameter('speed_mps').value),
                          self.limits.max_speed_mps),
            turn_radps=min(math.radians(float(self.get_parameter('turn_dps').value)),
                           self.limits.max_turn_radps))
        self.rate_hz = float(self.get_parameter('rate_hz').value)
        self.published = 0
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._pub = self.create_publisher(Twist, 'cmd_vel', command_qos())

    def _limits(self, values: dict[str, Any]) -> TeleopLimits:
        def get(name: str) -> float:
            return float(values.get(name, self.get_parameter(name).value))

        return TeleopLimits(get('max_speed_mps'), math.radians(get('max_turn_dps')),
                            get('key_timeout_s'))

    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        values = {p.name: p.value for p in params}
        try:
            limits = self._limits(values)
        except (TeleopError, TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.limits = limits
        state = self.state
        if 'speed_mps' in values:
            state = dataclasses.replace(state, speed_mps=float(values['speed_mps']))
        if 'turn_dps' in values:
            state = dataclasses.replace(state, turn_radps=math.radians(float(values['turn_dps'])))
        self.state = dataclasses.replace(
            state, speed_mps=min(state.speed_mps, limits.max_speed_mps),
            turn_radps=min(state.turn_radps, limits.max_turn_radps))
        return SetParametersResult(successful=True)

    def key(self, key: str, now_s: float) -> None:
        """Apply one key (speed changes are echoed on stderr)."""
        self.state = apply_key(self.state, key, now_s, self.limits)
        if key in SPEED_KEYS:
            sys.stderr.write(f'speed {self.state.speed_mps:.2f} m/s, turn '
                             f'{math.degrees(self.state.turn_radps):.1f} deg/s\n')
            sys.stderr.flush()

    def publish_at(self, now_s: float) -> tuple[float, float]:
        """Publish the command at ``now_s``; returns it."""
        vx, wz = command_at(self.state, now_s, self.limits)
        self.publish_twist(vx, wz)
        return vx, wz

    def publish_twist(self, vx: float, wz: float) -> None:
        """Publish one ``cmd_vel``."""
        msg = Twist()
        msg.linear.x = float(vx)
        msg.angular.z = float(wz)
        self._pub.publish(msg)
        self.published += 1


def run(node: Any, reader: KeyReader, executor: Any, clock: Any = time.monotonic) -> None:
    """Read keys and publish at the node's rate until a quit key or the end of piped input."""
    period = 1.0 / node.rate_hz
    next_tick = clock()
    while True:
        now = clock()
        if now >= next_tick:
            node.publish_at(now)
            next_tick += period
            if next_tick < now:          # a long stall: do not publish a burst to catch up
                next_tick = now + period
            executor.spin_once(timeout_sec=0.0)
            if reader.eof:
                return
        if not node.context.ok():
            return
        key = reader.read(next_tick - clock())
        if key is None:
            continue
        if key in QUIT_KEYS:
            return
        node.key(key, clock())


def build_parser() -> Any:
    """``teleop_keyboard --help``: what it does and the keys (ROS arguments pass through)."""
    import argparse

    return argparse.ArgumentParser(
        prog='teleop_keyboard', formatter_class=argparse.RawDescriptionHelpFormatter,
        description='Keyboard teleop: keys -> cmd_vel (geometry_msgs/Twist) for the drive node. '
                    'Parameters through --ros-args -p NAME:=VALUE (speed_mps, turn_dps, '
                    'max_speed_mps, max_turn_dps, key_timeout_s, rate_hz).',
        epilog=key_map_text(TeleopState(), TeleopLimits(), 10.0))


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run balancebot_bringup teleop_keyboard``."""
    import signal

    import rclpy
    from rclpy.utilities import remove_ros_args

    argv = sys.argv if args is None else ['teleop_keyboard', *args]
    build_parser().parse_args(remove_ros_args(args=argv)[1:])   # --help exits here
    from balancebot_node_helpers.node_main import make_executor
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    def interrupt(signum: int, frame: Any) -> None:
        del signum, frame
        raise KeyboardInterrupt

    # Our own handlers: rclpy's would shut the context down before the zero twist is sent.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, interrupt)
    signal.signal(signal.SIGTERM, interrupt)
    node = None
    executor = None
    reader = None
    try:
        node = TeleopKeyboard()
        executor = make_executor()
        executor.add_node(node)
        sys.stderr.write(key_map_text(node.state, node.limits, node.rate_hz))
        sys.stderr.flush()
        reader = KeyReader(sys.stdin.fileno())
        run(node, reader, executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if reader is not None:
            reader.close()
        if node is not None:
            if rclpy.ok():
                # Stop the robot: a zero twist, sent a few times (reliable; cheap insurance).
                for _ in range(3):
                    node.publish_twist(0.0, 0.0)
                    time.sleep(0.02)
            if executor is not None:
                executor.remove_node(node)
                executor.shutdown(timeout_sec=1.0)
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
