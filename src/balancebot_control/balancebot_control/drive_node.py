"""ROS 2 ``drive`` node: ``cmd_vel`` -> moving reference ``drive/reference`` + ``yaw_torque_cmd``.

Per sensor sample (``joint_states``; ``imu/data_raw`` when ``yaw_rate_source`` is ``gyro``; the
output carries the sample's stamp) the node takes the newest ``cmd_vel`` (geometry_msgs/Twist:
``linear.x`` m/s, ``angular.z`` rad/s, positive turns left), or ``(0, 0)`` when none came for
``cmd_vel_timeout_s`` (0.5 s on the node clock: the robot stands still), shapes it with
:class:`balancebot_control.drive.VelocityShaper` over the sample period (speed, acceleration, yaw
rate and yaw acceleration limits; ``x_ref`` starts at the scenario's ``x_ref_m``, the first
sample of an episode gets that standing reference, as in the core runner) and runs the
yaw-rate PI (:class:`balancebot_control.drive.YawRateController`) on the measured yaw rate: from
the encoders, ``r (w_R - w_L) / D`` (the body pitch rate cancels in the difference), or from the
gyro's z axis (the body-frame rate: ``cos(theta)`` of the yaw rate, 1.5 % low at 10 deg of tilt).

Outputs (reliable, depth 10; layout in :mod:`balancebot_control.drive_ros`): ``drive/reference``
(nav_msgs/Odometry: x_ref, v_ref, yaw-rate reference), followed by the branch and classical
nodes, and ``yaw_torque_cmd`` (WrenchStamped torque.z = ``dtau``), which the fusion (or the
classical node) puts into ``wheel_torque_cmd`` within the headroom the total torque leaves.

``play_scenario: true`` plays the scenario's ``drive`` profile (``Scenario.drive_command_at`` of
the sample time on the plant's grid, ``sample_grid_s`` > 0; of the time since the episode's first
sample with wall-clock stamps, ``sample_grid_s`` 0, as on the robot) instead of ``cmd_vel``. A
``cmd_vel`` that is not finite or beyond the bounds of a command (2 m/s, 360 deg/s) is dropped
with a throttled warning and counted; one within them is clipped to the limits by the shaper.
The same stamp arriving again (the lockstep plant re-sending) is answered with the same
messages; an older stamp (the plant restarted its episode) restarts the shaper and the yaw loop,
as ``~/reset`` does.

``/diagnostics`` (1 s): WARN when commands were dropped in the last period, else OK; values: the
counts, whether ``cmd_vel`` is stale, the command and reference in effect, the yaw torque.
"""

from __future__ import annotations

import math
from typing import Any

from balancebot_node_helpers.node_main import trigger_callback
from balancebot_node_helpers.parameters import NumericParametersMixin
from geometry_msgs.msg import Twist, WrenchStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import Trigger

from balancebot_control.drive import (
    MAX_ACCEL_BOUND_MPS2,
    MAX_SPEED_BOUND_MPS,
    MAX_YAW_ACCEL_BOUND_DPS2,
    MAX_YAW_RATE_BOUND_DPS,
    DriveError,
    DriveLimits,
    DriveReference,
    VelocityShaper,
    YawRateController,
    yaw_rate_from_wheels,
)
from balancebot_control.drive_ros import (
    DriveRosError,
    make_drive_reference,
    make_yaw_wrench,
    twist_command,
)
from balancebot_control.ros_conversions import (
    command_qos,
    descriptor,
    float_descriptor,
    grid_seconds,
    joint_arrays,
    load_node_scenario,
    run_node,
    stamp_key,
)
from balancebot_node_helpers import diagnostics

YAW_RATE_SOURCES = ('encoders', 'gyro')
LIMIT_NAMES = ('max_speed_mps', 'max_accel_mps2', 'max_yaw_rate_dps', 'max_yaw_accel_dps2')
YAW_NAMES = ('yaw_kp_nms_per_rad', 'yaw_ki_nm_per_rad', 'yaw_torque_limit_nm')


class DriveNode(NumericParametersMixin, Node):
    """cmd_vel (or the scenario's profile) -> drive/reference + yaw_torque_cmd (module doc)."""

    def __init__(self, node_name: str = 'drive', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.declare_parameter('scenario', 'case1', descriptor(
            'Scenario name or file: wheel radius and base, sample time, x_ref_m (where x_ref '
            'starts), torque limit, and the drive profile play_scenario plays.', read_only=True))
        self.declare_parameter('play_scenario', False, descriptor(
            "Play the scenario's drive profile by sample time instead of cmd_vel.",
            read_only=True))
        self.declare_parameter('yaw_rate_source', 'encoders', descriptor(
            'Measured yaw rate: encoders (r (w_R - w_L) / D from joint_states) or gyro (z axis '
            'of imu/data_raw); its stream is the sample clock.', read_only=True))
        self.declare_parameter('sample_grid_s', 0.0, float_descriptor(
            'When > 0 stamps are sample times k*grid (simulated plant) and dt is a whole number '
            'of grid periods (exactly Ts per sample, as the core runner); 0 takes stamps as '
            'they are.', 0.0, 1.0,
            read_only=True))
        self.declare_parameter('cmd_vel_timeout_s', 0.5, float_descriptor(
            'No cmd_vel for this long (node clock) -> command (0, 0): stand still, s.',
            0.01, 10.0))
        defaults = DriveLimits()
        self.declare_parameter('max_speed_mps', defaults.max_speed_mps, float_descriptor(
            '|forward speed reference| limit, m/s.', 1e-3, MAX_SPEED_BOUND_MPS))
        self.declare_parameter('max_accel_mps2', defaults.max_accel_mps2, float_descriptor(
            '|d v_ref / dt| limit, m/s^2 (a steady acceleration a needs a lean of atan(a/g): '
            '2.9 deg at 0.5).', 1e-3, MAX_ACCEL_BOUND_MPS2))
        self.declare_parameter('max_yaw_rate_dps', defaults.max_yaw_rate_dps, float_descriptor(
            '|yaw-rate reference| limit, deg/s.', 1e-3, MAX_YAW_RATE_BOUND_DPS))
        self.declare_parameter('max_yaw_accel_dps2', defaults.max_yaw_accel_dps2,
                               float_descriptor('|yaw-rate reference change| limit, deg/s^2.',
                                                1e-3, MAX_YAW_ACCEL_BOUND_DPS2))
        yaw = YawRateController()
        self.declare_parameter('yaw_kp_nms_per_rad', yaw.kp, float_descriptor(
            'Yaw-rate PI proportional gain, N*m per rad/s of yaw-rate error (drive.py: '
            'wn 10 rad/s, zeta 0.7 with ki).', 0.0, 10.0))
        self.declare_parameter('yaw_ki_nm_per_rad', yaw.ki, float_descriptor(
            'Yaw-rate PI integral gain, N*m per rad of integrated yaw-rate error; removes the '
            'steady error of wheel damping and the dead zone.', 0.0, 100.0))
        self._scenario = load_node_scenario(str(self.get_parameter('scenario').value), -1)
        self.declare_parameter('yaw_torque_limit_nm',
                               float(self._scenario.actuator.torque_limit_nm), float_descriptor(
            '|dtau| limit of the yaw loop, N*m (the fusion also limits it to the headroom the '
            'total torque leaves).', 1e-6, 100.0))
        source = str(self.get_parameter('yaw_rate_source').value)
        if source not in YAW_RATE_SOURCES:
            msg = f'yaw_rate_source must be one of {YAW_RATE_SOURCES}, got {source!r}'
            raise ValueError(msg)
        self.yaw_rate_source = source
        self.play = bool(self.get_parameter('play_scenario').value)
        if self.play and not tuple(getattr(self._scenario, 'drive', ()) or ()):
            msg = (f'play_scenario: scenario {self._scenario.name!r} has no drive profile '
                   '(a `drive:` list of commands)')
            raise ValueError(msg)
        self._grid = float(self.get_parameter('sample_grid_s').value)
        plant = self._scenario.plant
        self._radius = float(plant.wheel_radius_m)
        self._base = float(plant.wheel_base_m)
        self.shaper = VelocityShaper(self._limits({}), float(self._scenario.x_ref_m))
        self.yaw = self._yaw_controller({})
        self.add_on_set_parameters_callback(self._on_set_parameters)
        # State of the episode.
        self._last_key: int | None = None
        self._last_t: float | None = None
        self._key0: int | None = None
        self._answer: tuple[WrenchStamped, Odometry] | None = None
        self.yaw_torque_nm = 0.0
        self.command = (0.0, 0.0)
        # cmd_vel: the newest valid one and its arrival (node clock, ns).
        self._cmd: tuple[float, float] | None = None
        self._cmd_time_ns = 0
        self.cmd_received = 0
        self.cmd_dropped = 0
        self.cmd_timeouts = 0
        self._cmd_was_fresh = False
        self.samples = 0
        self._reported_dropped = 0
        self._ref_pub = self.create_publisher(Odometry, 'drive/reference', command_qos())
        self._yaw_pub = self.create_publisher(WrenchStamped, 'yaw_torque_cmd', command_qos())
        self._cmd_sub = self.create_subscription(Twist, 'cmd_vel', self._on_cmd_vel,
                                                 command_qos())
        if source == 'encoders':
            self._sample_sub = self.create_subscription(JointState, 'joint_states',
                                                        self._on_joints, qos_profile_sensor_data)
        else:
            self._sample_sub = self.create_subscription(Imu, 'imu/data_raw', self._on_gyro,
                                                        qos_profile_sensor_data)
        self.diagnostics = diagnostics.Diagnostics(self, 'drive', update=self.diagnostic_status)
        self._reset_srv = self.create_service(
            Trigger, '~/reset',
            trigger_callback(self.restart, 'drive reset: standing at the scenario x_ref_m'))

    # -- parameters -----------------------------------------------------------------------------

    def _limits(self, values: dict[str, Any]) -> DriveLimits:
        return DriveLimits(**{k: float(values.get(k, self.get_parameter(k).value))
                              for k in LIMIT_NAMES})

    def _yaw_controller(self, values: dict[str, Any]) -> YawRateController:
        kp, ki, limit = (float(values.get(k, self.get_parameter(k).value)) for k in YAW_NAMES)
        return YawRateController(kp, ki, limit)

    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        values = {p.name: p.value for p in params}
        try:
            limits = self._limits(values) if any(k in values for k in LIMIT_NAMES) else None
            probe = self._yaw_controller(values) if any(k in values for k in YAW_NAMES) \
                else None
        except (DriveError, TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if limits is not None and limits != self.shaper.limits:
            ref = self.shaper.reference
            if ref.x_dot_mps != 0.0 or ref.yaw_rate_radps != 0.0:
                return SetParametersResult(
                    successful=False,
                    reason='drive limits change only while standing (v_ref and the yaw-rate '
                           f'reference 0; now {ref.x_dot_mps:.3f} m/s, '
                           f'{ref.yaw_rate_radps:.3f} rad/s)')
            self.shaper = VelocityShaper(limits, ref.x_m)
        if probe is not None:
            # Gains and limit apply from the next sample on; the integral is kept.
            self.yaw.kp, self.yaw.ki = probe.kp, probe.ki
            self.yaw.torque_limit_nm = probe.torque_limit_nm
        return SetParametersResult(successful=True)

    # -- inputs ---------------------------------------------------------------------------------

    def _warn(self, text: str) -> None:
        self.get_logger().warning(text, throttle_duration_sec=1.0)

    def _now_ns(self) -> int:
        return int(self.get_clock().now().nanoseconds)

    def _on_cmd_vel(self, msg: Twist) -> None:
        try:
            cmd = twist_command(msg)
        except DriveRosError as exc:
            self.cmd_dropped += 1
            self._warn(f'{exc}: dropped ({self.cmd_dropped} so far)')
            return
        self._cmd = cmd
        self._cmd_time_ns = self._now_ns()
        self.cmd_received += 1

    def cmd_vel_fresh(self) -> bool:
        """True when a valid cmd_vel arrived within ``cmd_vel_timeout_s`` (node clock).

        A command "from the future" (the clock stepped back: NTP, a restarted /clock) is stale:
        the robot stands still until the next cmd_vel, it never drives on a frozen age.
        """
        if self._cmd is None:
            return False
        timeout = float(self.get_parameter('cmd_vel_timeout_s').value)
        age_s = (self._now_ns() - self._cmd_time_ns) * 1e-9
        return 0.0 <= age_s <= timeout

    def _command(self, t_s: float) -> tuple[float, float]:
        if self.play:
            return self._scenario.drive_command_at(t_s)
        fresh = self.cmd_vel_fresh()
        if self._cmd_was_fresh and not fresh:
            self.cmd_timeouts += 1
            self.get_logger().info('no cmd_vel for cmd_vel_timeout_s: standing still')
        self._cmd_was_fresh = fresh
        return self._cmd if fresh and self._cmd is not None else (0.0, 0.0)

    def _on_joints(self, msg: JointState) -> None:
        try:
            _, rates = joint_arrays(msg)
            yaw_rate = yaw_rate_from_wheels(float(rates[0]), float(rates[1]), self._radius,
                                            self._base)
        except (ValueError, DriveError) as exc:
            self._warn(f'joint_states skipped: {exc}')
            return
        self._on_sample(stamp_key(msg.header), yaw_rate)

    def _on_gyro(self, msg: Imu) -> None:
        yaw_rate = float(msg.angular_velocity.z)
        if not math.isfinite(yaw_rate):
            self._warn(f'imu/data_raw skipped: non-finite gyro z {yaw_rate!r}')
            return
        self._on_sample(stamp_key(msg.header), yaw_rate)

    # -- per sample -----------------------------------------------------------------------------

    def restart(self) -> None:
        """Stand still at the scenario's x_ref_m, zero yaw integral, no sample and no cmd_vel."""
        self.shaper.reset(float(self._scenario.x_ref_m))
        self._cmd = None                    # a new episode drives on a new cmd_vel only
        self.yaw.reset()
        self._last_key = None
        self._last_t = None
        self._key0 = None
        self._answer = None
        self.yaw_torque_nm = 0.0

    def _on_sample(self, key: int, yaw_rate: float) -> None:
        if self._last_key is not None:
            if key == self._last_key and self._answer is not None:
                for out, pub in zip(self._answer, (self._yaw_pub, self._ref_pub), strict=True):
                    pub.publish(out)
                return
            if key < self._last_key:
                self.restart()              # the plant restarted its episode
        t = grid_seconds(key, self._grid)
        first = self._last_t is None or self._last_key is None
        if first:
            dt = float(self._scenario.sample_time_s)
        elif self._grid > 0.0:
            # On the plant's grid: a whole number of periods (exactly Ts for one, as the core).
            dt = round((key - self._last_key) / (self._grid * 1e9)) * self._grid
        else:
            dt = t - self._last_t
        if not dt > 0.0:
            self._warn(f'sample stamped {t:.6f} s skipped: dt {dt!r} <= 0')
            return
        if first or self._key0 is None:
            self._key0 = key
        # On the plant's sample grid (simulation, board stamps) the profile plays by sample time;
        # wall-clock stamps (grid 0: ROS time on the robot) play it from the first sample.
        self.command = self._command(t if self._grid > 0.0 else (key - self._key0) * 1e-9)
        try:
            # The episode's first sample gets the standing reference (as the core runner's
            # k = 0); every later one advances the shaper by its period.
            ref = self.shaper.reference if first else self.shaper.update(
                self.command[0], self.command[1], dt)
            dtau = self.yaw.step(ref.yaw_rate_radps, yaw_rate, dt)
        except DriveError as exc:
            self._warn(f'sample stamped {t:.6f} s skipped: {exc}')
            return
        self._last_key, self._last_t = key, t
        self.yaw_torque_nm = dtau
        self.samples += 1
        self._answer = (make_yaw_wrench(key, dtau), make_drive_reference(key, ref))
        # The yaw torque first: the reference is what the controllers wait for.
        self._yaw_pub.publish(self._answer[0])
        self._ref_pub.publish(self._answer[1])

    @property
    def reference(self) -> DriveReference:
        """The reference of the last sample (the reset one before any)."""
        return self.shaper.reference

    def diagnostic_status(self) -> tuple[str, str, dict[str, Any]]:
        """(level, message, values) of ``/diagnostics`` (see module docstring)."""
        new_dropped = self.cmd_dropped - self._reported_dropped
        self._reported_dropped = self.cmd_dropped
        ref = self.reference
        fresh = self.cmd_vel_fresh()
        values = {'source': 'scenario' if self.play else 'cmd_vel',
                  'yaw_rate_source': self.yaw_rate_source, 'samples': self.samples,
                  'cmd_vel_received': self.cmd_received, 'cmd_vel_dropped': self.cmd_dropped,
                  'cmd_vel_timeouts': self.cmd_timeouts,
                  'cmd_vel_stale': not fresh and not self.play,
                  'command': {'speed_mps': self.command[0],
                              'yaw_rate_radps': self.command[1]},
                  'reference': {'x_m': ref.x_m, 'x_dot_mps': ref.x_dot_mps,
                                'yaw_rate_radps': ref.yaw_rate_radps},
                  'yaw_torque_nm': self.yaw_torque_nm}
        if new_dropped:
            return (diagnostics.WARN, f'{new_dropped} invalid cmd_vel dropped in the last period',
                    values)
        if self.play:
            return diagnostics.OK, 'playing the scenario drive profile', values
        if not fresh:
            return diagnostics.OK, 'no fresh cmd_vel: standing still', values
        return diagnostics.OK, 'driving from cmd_vel', values


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run balancebot_control drive``."""
    run_node(DriveNode, args)


if __name__ == '__main__':
    main()
