"""ROS 2 ``wheel_estimator`` node: estimated ``joint_states`` for a robot without wheel encoders.

Thin adapter over :class:`balancebot_control.wheel_estimator.WheelMomentumEstimator` (the core the
episode runner uses when the scenario has ``sensors.encoders: false``). Inputs: the filtered
``imu/data`` (pitch and bias-corrected pitch rate, from ``imu_filter``) and the final command
``wheel_torque_cmd`` (geometry_msgs/WrenchStamped, torque.y, N*m, stamped with the sample it
answers). Output: ``joint_states`` with the plant's joint names and the wheel angle/rate relative
to the body, ``x / r - theta`` and ``x_dot / r - theta_dot``, stamped like the IMU sample, so the
branch, classical and fusion nodes (tilt-corrected odometry ``x = r (phi + theta)``) read the
estimate back unchanged.

Sample k is answered once the command stamped with sample k-1 arrived (``wait_for_command``, the
lockstep plant's timeline); a newer IMU sample arriving first releases it with the newest command
known (counted as ``late_commands``). With ``wait_for_command`` false every sample is answered at
once with the newest command (hardware on the wall clock). The newest stamp arriving again (the
plant re-sending) is answered from the cache; a stamp going back (episode restart) resets the
estimate, as does ``~/reset``. Non-finite inputs are dropped with a throttled warning.
``/diagnostics`` (1 s): WARN when inputs were dropped or commands were late in the last period.
"""

from __future__ import annotations

import math
from typing import Any

from balancebot_node_helpers.node_main import trigger_callback
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import Trigger

from balancebot_control.ros_conversions import (
    BASE_FRAME,
    WHEEL_JOINTS,
    command_qos,
    descriptor,
    float_descriptor,
    grid_seconds,
    imu_pitch,
    int_descriptor,
    load_node_scenario,
    run_node,
    set_stamp,
    stamp_key,
)
from balancebot_control.wheel_estimator import WheelMomentumEstimator, from_scenario
from balancebot_node_helpers import diagnostics

COMMAND_HISTORY = 64


class WheelEstimatorNode(Node):
    """IMU tilt + commanded torque -> estimated wheel joint states (module docstring)."""

    def __init__(self, node_name: str = 'wheel_estimator', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.declare_parameter('scenario', 'case1', descriptor(
            'Scenario name or YAML path: plant masses, wheel radius, actuator model, command '
            'delay and initial x, x_dot of the estimate.', read_only=True))
        self.declare_parameter('seed', -1, int_descriptor(
            'Episode seed (-1: the scenario file seed); the estimate does not depend on it.',
            -1, 2**31 - 1, read_only=True))
        self.declare_parameter('sample_grid_s', 0.0, float_descriptor(
            'When > 0 stamps are sample times k*grid (simulated plant): dt is computed on the '
            'float k*grid, as the core runner does; 0 takes stamps as they are, s.', 0.0, 1.0,
            read_only=True))
        self.declare_parameter('wait_for_command', True, descriptor(
            'Answer sample k only once the command stamped k-1 arrived (lockstep); false: at '
            'once with the newest command (wall-clock hardware).', read_only=True))
        scenario = load_node_scenario(str(self.get_parameter('scenario').value),
                                      int(self.get_parameter('seed').value))
        self.core: WheelMomentumEstimator = from_scenario(scenario)
        self._grid = float(self.get_parameter('sample_grid_s').value)
        self._wait = bool(self.get_parameter('wait_for_command').value)
        self._pub = self.create_publisher(JointState, 'joint_states', qos_profile_sensor_data)
        self._imu_sub = self.create_subscription(Imu, 'imu/data', self._on_imu,
                                                 qos_profile_sensor_data)
        self._cmd_sub = self.create_subscription(WrenchStamped, 'wheel_torque_cmd',
                                                 self._on_command, command_qos())
        self._reset_srv = self.create_service(
            Trigger, '~/reset', trigger_callback(self.reset, 'wheel estimate reset'))
        self.estimated = 0
        self.dropped = 0
        self.late_commands = 0
        self._reported = (0, 0)
        self.reset()
        self.diagnostics = diagnostics.Diagnostics(self, 'wheel estimator',
                                                   update=self.diagnostic_status)

    def reset(self) -> None:
        """Forget the estimate and the buffered inputs: the next sample starts again."""
        self.core.reset()
        self._commands: dict[int, float] = {}
        self._newest_cmd: tuple[int, float] | None = None
        self._pending: tuple[int, float, float] | None = None
        self._last_ns: int | None = None
        self._last_out: JointState | None = None

    def diagnostic_status(self) -> tuple[str, str, dict[str, Any]]:
        """(level, message, values) of ``/diagnostics`` (module docstring)."""
        new_drop = self.dropped - self._reported[0]
        new_late = self.late_commands - self._reported[1]
        self._reported = (self.dropped, self.late_commands)
        values = {'estimated': self.estimated, 'dropped': self.dropped,
                  'late_commands': self.late_commands, 'x_m': self.core.x_m,
                  'x_dot_mps': self.core.x_dot_mps}
        if new_drop or new_late:
            return (diagnostics.WARN, f'{new_drop} input(s) dropped, {new_late} late '
                    'command(s) in the last period', values)
        return diagnostics.OK, 'estimating', values

    def _drop(self, why: str) -> None:
        self.dropped += 1
        self.get_logger().warning(f'input dropped: {why}', throttle_duration_sec=1.0)

    # -- inputs -----------------------------------------------------------------------------------

    def _on_command(self, msg: WrenchStamped) -> None:
        torque = float(msg.wrench.torque.y)
        if not math.isfinite(torque):
            self._drop(f'non-finite wheel_torque_cmd {torque!r}')
            return
        key = stamp_key(msg.header)
        self._commands[key] = torque
        if len(self._commands) > COMMAND_HISTORY:
            del self._commands[min(self._commands)]
        if self._newest_cmd is None or key >= self._newest_cmd[0]:
            self._newest_cmd = (key, torque)
        pending = self._pending
        if pending is not None and self._last_ns is not None and key == self._last_ns:
            self._pending = None
            self._estimate(*pending, torque)

    def _on_imu(self, msg: Imu) -> None:
        key = stamp_key(msg.header)
        theta, theta_dot = imu_pitch(msg)
        if not (math.isfinite(theta) and math.isfinite(theta_dot)):
            self._drop(f'non-finite imu/data pitch {theta!r} or rate {theta_dot!r}')
            return
        if self._pending is not None and key == self._pending[0]:
            return                                  # re-sent while waiting: still waiting
        if key == self._last_ns and self._pending is None and self._last_out is not None:
            self._pub.publish(self._last_out)       # re-sent sample: cached answer
            return
        if self._last_ns is not None and key < self._last_ns:
            self.get_logger().info(f'imu/data stamp went back to {key * 1e-9:.3f} s (episode '
                                   'restarted): wheel estimate reset')
            self.reset()
        if self._pending is not None:               # a newer sample: release the waiting one
            self.late_commands += 1
            waiting = self._pending
            self._pending = None
            self._estimate(*waiting, self._newest_torque())
        if self._last_ns is None:
            self._estimate(key, theta, theta_dot, None)
            return
        torque = self._commands.get(self._last_ns)
        if torque is None and self._wait:
            self._pending = (key, theta, theta_dot)
            return
        if torque is None:
            torque = self._newest_torque()
        self._estimate(key, theta, theta_dot, torque)

    def _newest_torque(self) -> float:
        return 0.0 if self._newest_cmd is None else self._newest_cmd[1]

    def _estimate(self, key: int, theta: float, theta_dot: float, torque: float | None) -> None:
        t_s = grid_seconds(key, self._grid)
        self.core.update(t_s, theta, theta_dot, torque)
        self._last_ns = key
        angle, rate = self.core.wheel_readings()
        out = JointState()
        set_stamp(out.header, key)
        out.header.frame_id = BASE_FRAME
        out.name = list(WHEEL_JOINTS)
        out.position = [angle, angle]
        out.velocity = [rate, rate]
        self.estimated += 1
        self._last_out = out
        self._pub.publish(out)


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run balancebot_control wheel_estimator``."""
    run_node(WheelEstimatorNode, args)


if __name__ == '__main__':
    main()
