"""ROS 2 ``imu_filter`` node: ``imu/data_raw`` -> ``imu/data`` (pitch Kalman filter).

Thin adapter over :class:`balancebot_control.estimation.TiltEstimator` (the same core the episode
runner uses). The output keeps the input stamp; orientation is the pitch-only quaternion, the
angular velocity's y component is bias-corrected, covariances carry the filter's P (roll/yaw
unobserved). dt comes from header stamps (``constant_dt`` > 0 forces a constant one).
Non-finite samples, and samples older than ``max_age_s`` against the node clock, are skipped with
a throttled warning; a stamp going backwards (the plant restarted its episode) resets the filter;
the newest stamp arriving again (the lockstep plant re-sending) is answered with the cached
output. A wall-clock watchdog warns when input stops. ``/diagnostics`` (1 s): WARN when samples
were skipped in the last period (counts per reason: non-finite, stale, rejected by the filter) or
input stopped, else OK. The output's angular-velocity covariance is the input's (gyro noise) with
the y row and column replaced by the filter's rate variance P11.
"""

from __future__ import annotations

import math
import time
from typing import Any

from balancebot_node_helpers.node_main import trigger_callback
from balancebot_node_helpers.parameters import NumericParametersMixin
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu
from std_srvs.srv import Trigger

from balancebot_control.estimation import EstimationError, TiltEstimator
from balancebot_control.ros_conversions import (
    all_finite,
    descriptor,
    fill_filtered_imu,
    float_descriptor,
    grid_seconds,
    imu_arrays,
    run_node,
    stamp_key,
    steady_clock,
)
from balancebot_node_helpers import diagnostics

KALMAN_PARAMS = ('q_angle', 'q_bias', 'r_measure')


class ImuFilterNode(NumericParametersMixin, Node):
    """Raw MPU6050 stream -> filtered pitch and pitch rate (see module docstring)."""

    def __init__(self, node_name: str = 'imu_filter', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.declare_parameter('filter', 'kalman', descriptor(
            'Tilt filter: kalman (TKJ angle + gyro-bias filter) or complementary.',
            read_only=True))
        self.declare_parameter('init_from_accel', True, descriptor(
            'Initialize the angle from the first accelerometer angle.', read_only=True))
        self.declare_parameter('q_angle', 0.001, float_descriptor(
            'Kalman process noise of the angle, rad^2/s: larger trusts the accelerometer more.',
            1e-9, 1e3))
        self.declare_parameter('q_bias', 0.003, float_descriptor(
            'Kalman process noise of the gyro bias, rad^2/s^3: larger lets the bias move faster.',
            1e-9, 1e3))
        self.declare_parameter('r_measure', 0.03, float_descriptor(
            'Kalman accelerometer-angle measurement variance, rad^2: larger smooths more.',
            1e-9, 1e3))
        self.declare_parameter('constant_dt', 0.0, float_descriptor(
            'Filter step in s; 0 takes dt from consecutive header stamps.', 0.0, 1.0))
        self.declare_parameter('sample_grid_s', 0.0, float_descriptor(
            'When > 0 stamps are sample times k*grid (simulated plant): the filter uses the '
            'float k*grid the simulator used, so dt matches the core runner bit for bit; 0 takes '
            'stamps as they are (hardware).', 0.0, 1.0, read_only=True))
        self.declare_parameter('max_age_s', 0.0, float_descriptor(
            'Skip samples whose stamp is older than the node clock minus this, s (stale input '
            'from a source stamping with ROS time, e.g. the serial bridge); 0 disables.',
            0.0, 60.0))
        self.declare_parameter('input_timeout_s', 1.0, float_descriptor(
            'Wall-clock watchdog: warn when no imu/data_raw arrived for this long, s.',
            0.01, 60.0))
        self._estimator = self._make_estimator()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._pub = self.create_publisher(Imu, 'imu/data', qos_profile_sensor_data)
        self._sub = self.create_subscription(Imu, 'imu/data_raw', self._on_imu,
                                             qos_profile_sensor_data)
        self._reset_srv = self.create_service(
            Trigger, '~/reset', trigger_callback(self.reset, 'tilt filter reset'))
        self._last_ns: int | None = None
        self._last_out: Imu | None = None
        self._last_input = time.monotonic()
        self._watchdog_armed = False
        self._input_lost = False
        self.skipped = 0
        self.skip_counts = {'non_finite': 0, 'stale': 0, 'rejected': 0}
        self.filtered = 0
        self._reported_skips = 0
        self.diagnostics = diagnostics.Diagnostics(self, 'tilt filter',
                                                   update=self.diagnostic_status)
        period = 0.5 * float(self.get_parameter('input_timeout_s').value)
        self._watchdog = self.create_timer(period, self._on_watchdog, clock=steady_clock())

    def _make_estimator(self) -> TiltEstimator:
        name = str(self.get_parameter('filter').value)
        options: dict[str, Any] = {}
        if name == 'kalman':
            options = {p: float(self.get_parameter(p).value) for p in KALMAN_PARAMS}
        try:
            return TiltEstimator(filter=name,
                                 init_from_accel=bool(self.get_parameter('init_from_accel').value),
                                 **options)
        except EstimationError as exc:
            msg = f'imu_filter: {exc}'
            raise ValueError(msg) from None

    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        for p in params:
            if p.name in KALMAN_PARAMS:
                value = float(p.value)
                if not (math.isfinite(value) and value > 0.0):
                    return SetParametersResult(
                        successful=False, reason=f'{p.name} must be finite and > 0, got {value!r}')
        for p in params:
            if p.name in KALMAN_PARAMS and self._estimator.filter_name == 'kalman':
                setattr(self._estimator.filter, p.name, float(p.value))
        return SetParametersResult(successful=True)

    def reset(self) -> None:
        """Forget the filter state: the next sample initializes it."""
        self._estimator.reset()
        self._last_ns = None
        self._last_out = None

    def _skip(self, kind: str, why: str) -> None:
        self.skipped += 1
        self.skip_counts[kind] += 1
        self.get_logger().warning(f'imu/data_raw sample skipped: {why}',
                                  throttle_duration_sec=1.0)

    def diagnostic_status(self) -> tuple[str, str, dict[str, Any]]:
        """(level, message, values) of ``/diagnostics`` (see module docstring)."""
        new = self.skipped - self._reported_skips
        self._reported_skips = self.skipped
        values = {'filtered': self.filtered, 'skipped': self.skipped,
                  **{f'skipped_{k}': v for k, v in self.skip_counts.items()},
                  'input_lost': self._input_lost,
                  'last_stamp_s': None if self._last_ns is None else self._last_ns * 1e-9}
        if self._input_lost:
            timeout = float(self.get_parameter('input_timeout_s').value)
            return diagnostics.WARN, f'no imu/data_raw for more than {timeout} s', values
        if new:
            return diagnostics.WARN, f'{new} sample(s) skipped in the last period', values
        return diagnostics.OK, 'filtering', values

    def _on_imu(self, msg: Imu) -> None:
        self._last_input = time.monotonic()
        self._watchdog_armed = True
        t_ns = stamp_key(msg.header)
        if self._last_ns is not None and t_ns == self._last_ns:
            if self._last_out is not None:
                self._pub.publish(self._last_out)
            return
        if self._last_ns is not None and t_ns < self._last_ns:
            self.get_logger().info(
                f'imu/data_raw stamp went back to {t_ns * 1e-9:.3f} s (source restarted): '
                'filter reset')
            self.reset()
        max_age = float(self.get_parameter('max_age_s').value)
        if max_age > 0.0:
            age = (self.get_clock().now().nanoseconds - t_ns) * 1e-9
            if age > max_age:
                self._skip('stale', f'stale sample ({age:.3f} s old > max_age_s {max_age} s)')
                return
        accel, gyro = imu_arrays(msg)
        if not all_finite(accel, gyro):
            self._skip('non_finite', 'non-finite accelerometer or gyro value')
            return
        dt = None
        if self._last_ns is not None:
            constant = float(self.get_parameter('constant_dt').value)
            grid = float(self.get_parameter('sample_grid_s').value)
            dt = constant if constant > 0.0 else (grid_seconds(t_ns, grid)
                                                  - grid_seconds(self._last_ns, grid))
        try:
            theta, rate, _bias = self._estimator.update(accel, gyro, dt)
        except EstimationError as exc:
            self._skip('rejected', str(exc))
            return
        self._last_ns = t_ns
        out = Imu()
        out.header = msg.header
        out.angular_velocity = msg.angular_velocity
        out.linear_acceleration = msg.linear_acceleration
        out.linear_acceleration_covariance = msg.linear_acceleration_covariance
        p = getattr(self._estimator.filter, 'covariance', None)
        angle_var = float(p[0, 0]) if p is not None else 0.0
        rate_var = float(p[1, 1]) if p is not None else 0.0
        fill_filtered_imu(out, theta, rate, angle_var, rate_var,
                          gyro_covariance=msg.angular_velocity_covariance)
        self.filtered += 1
        self._last_out = out
        self._pub.publish(out)

    def _on_watchdog(self) -> None:
        timeout = float(self.get_parameter('input_timeout_s').value)
        self._input_lost = (self._watchdog_armed
                            and time.monotonic() - self._last_input > timeout)
        if self._input_lost:
            self.get_logger().warning(f'no imu/data_raw for more than {timeout} s',
                                      throttle_duration_sec=5.0)


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run balancebot_control imu_filter``."""
    run_node(ImuFilterNode, args)


if __name__ == '__main__':
    main()
