"""State estimation: MPU6050 + wheel encoders -> :class:`~.interfaces.Observation` (no ROS).

Two independent pieces, so the ROS ``imu_filter`` node can use the tilt part alone:

* :class:`TiltEstimator` - pitch from the accelerometer (:func:`accel_pitch_rad`) fused with the
  gyro pitch rate by a :class:`~.kalman.TiltKalmanFilter` (default) or a
  :class:`~.complementary.ComplementaryFilter`. Paper Section 3.2 step 1.
* :class:`WheelOdometry` - "tilt-corrected" wheel odometry. The encoders measure the wheel angle
  RELATIVE TO THE BODY (the motors are on the body), so the wheel's absolute rotation about +y is
  ``phi = phi_rel + theta`` and ``x = r * mean(phi_rel + theta)``, ``x_dot = r * (mean(phi_rel_dot)
  + theta_dot)``. Origin (option ``odometry_origin``): ``'encoder'`` (default) takes the encoder
  zero as x = 0 at theta = 0, which is how the simulator references its encoders (sensors.py);
  ``'start'`` shifts the first sample to the scenario's ``initial_state.x_m`` (a real robot whose
  encoders are zeroed at power-on wherever it stands).

:class:`StateEstimator` combines them per :class:`SensorSample` (balancebot_sim.simulator).
Without encoders (scenario ``sensors.encoders`` false, the paper's prototype) the odometry is
fed by :class:`~.wheel_estimator.WheelMomentumEstimator`: x and x_dot from the tilt estimate and
the commanded torque (docs/encoderless.md), handed to the odometry as virtual encoder readings
(the ROS graph's ``wheel_estimator`` node publishes the same); it needs the command passed to
:meth:`update`.
Optionally (``accel_compensation``) it removes the IMU's predicted linear acceleration from the
accelerometer, using the last command, the actuator model and the plant model
(docs/estimation.md, "Accelerometer compensation").
Accelerometer tilt, REP-103 body axes (x forward, z up): the accelerometer measures the specific
force ``f = a - g``; at rest and pitched by theta about +y it reads ``(-g sin theta, 0, g cos
theta)``, hence ``theta = atan2(-a_x, a_z)``. Units: SI (rad, rad/s, m, m/s, s).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Protocol

from balancebot_control.complementary import ComplementaryError, ComplementaryFilter
from balancebot_control.interfaces import Observation
from balancebot_control.kalman import KalmanError, TiltKalmanFilter
from balancebot_control.wheel_estimator import WheelEstimatorError, WheelMomentumEstimator

FILTERS = ('kalman', 'complementary')
PITCH_AXIS = 1  # gyro index of the rate about body +y


class EstimationError(ValueError):
    """An estimator option or a sensor sample is invalid (the message names it)."""


class TiltFilter(Protocol):
    """What :class:`TiltEstimator` needs from a filter (Kalman and complementary both fit)."""

    @property
    def angle(self) -> float:
        """Angle estimate, rad."""
        ...

    @property
    def bias(self) -> float:
        """Gyro bias estimate, rad/s."""
        ...

    def reset(self, angle: float | None = None, bias: float | None = None) -> None:
        """Restore the initial estimate."""
        ...

    def set_angle(self, angle_rad: float) -> None:
        """Set the angle estimate, rad."""
        ...

    def update(self, accel_angle_rad: float, gyro_rate_radps: float,
               dt: float) -> tuple[float, float, float]:
        """One step -> (angle rad, rate rad/s, bias rad/s)."""
        ...


def accel_pitch_rad(accel_x: float, accel_z: float) -> float:
    """Pitch about +y from the specific force (body x forward, z up): ``atan2(-a_x, a_z)``, rad."""
    return math.atan2(-accel_x, accel_z)


def make_tilt_filter(filter: str = 'kalman', **options: Any) -> TiltFilter:
    """Build a tilt filter by name.

    ``kalman`` options: q_angle, q_bias, r_measure, angle0, bias0, p0; ``complementary``:
    tau_s, bias_gain, angle0, bias0.
    """
    try:
        if filter == 'kalman':
            return TiltKalmanFilter(**options)
        if filter == 'complementary':
            return ComplementaryFilter(**options)
    except TypeError as exc:
        msg = f'estimator option for filter {filter!r} is invalid: {exc}'
        raise EstimationError(msg) from None
    except (KalmanError, ComplementaryError) as exc:
        raise EstimationError(str(exc)) from None
    msg = f'estimator option filter must be one of {", ".join(FILTERS)}, got {filter!r}'
    raise EstimationError(msg)


class TiltEstimator:
    """Pitch and bias-corrected pitch rate from raw accelerometer/gyro vectors (see module doc).

    Parameters
    ----------
    filter : ``'kalman'`` or ``'complementary'``.
    init_from_accel : on the first sample set the angle to the accelerometer angle (TKJ example
        code does this with ``setAngle``); otherwise start from the filter's ``angle0``.
    **filter_options : passed to the filter class.

    """

    def __init__(self, filter: str = 'kalman', init_from_accel: bool = True,
                 **filter_options: Any) -> None:
        self.filter_name = filter
        self.filter: TiltFilter = make_tilt_filter(filter, **filter_options)
        self.init_from_accel = bool(init_from_accel)
        self.reset()

    def reset(self) -> None:
        """Forget everything: the next sample initializes the filter."""
        self.filter.reset()
        self._started = False
        self.angle = 0.0
        self.rate = 0.0
        self.bias = 0.0

    def update(self, accel: Sequence[float], gyro: Sequence[float], dt: float | None,
               dynamic_accel: tuple[float, float] | None = None) -> tuple[float, float, float]:
        """Fuse one IMU sample; returns ``(theta rad, theta_dot rad/s, gyro bias rad/s)``.

        ``accel`` (m/s^2) and ``gyro`` (rad/s) are body-frame 3-vectors. ``dt`` is the time since
        the previous sample (s); on the first sample after :meth:`reset` it is ignored.
        ``dynamic_accel`` = predicted (x, z) body-frame linear acceleration of the IMU, m/s^2,
        subtracted from the specific force before the tilt is computed (None: nothing removed).
        Raises :class:`EstimationError` (state untouched) for non-finite values or ``dt <= 0``.
        """
        ax, az = float(accel[0]), float(accel[2])
        if dynamic_accel is not None:
            ax -= dynamic_accel[0]
            az -= dynamic_accel[1]
        gyro_pitch = float(gyro[PITCH_AXIS])
        if not (math.isfinite(ax) and math.isfinite(az) and math.isfinite(gyro_pitch)):
            msg = f'IMU sample is not finite: accel={tuple(accel)!r}, gyro={tuple(gyro)!r}'
            raise EstimationError(msg)
        z = accel_pitch_rad(ax, az)
        if not self._started:
            if self.init_from_accel:
                self.filter.set_angle(z)
            self._started = True
            self.angle = self._first(gyro_pitch)
            return self.angle, self.rate, self.bias
        if dt is None:
            msg = 'IMU update needs dt (s) after the first sample, got None'
            raise EstimationError(msg)
        try:
            self.angle, self.rate, self.bias = self.filter.update(z, gyro_pitch, dt)
        except (KalmanError, ComplementaryError) as exc:
            raise EstimationError(str(exc)) from None
        return self.angle, self.rate, self.bias

    def _first(self, gyro_pitch: float) -> float:
        """First sample: no integration step; angle from the filter, rate = gyro - bias."""
        angle = float(self.filter.angle)
        self.bias = float(self.filter.bias)
        self.rate = gyro_pitch - self.bias
        return angle


ODOMETRY_ORIGINS = ('encoder', 'start')
COMPENSATIONS = ('torque', 'model')


class WheelOdometry:
    """Tilt-corrected wheel odometry (module doc): ``x = r mean(phi_rel) + r theta + offset``.

    ``x0_m`` is used only with ``origin='start'`` (the first sample is placed at ``x0_m``).
    """

    def __init__(self, wheel_radius_m: float, x0_m: float = 0.0,
                 origin: str = 'encoder') -> None:
        if not (math.isfinite(wheel_radius_m) and wheel_radius_m > 0.0):
            msg = f'odometry wheel_radius_m must be finite and > 0, got {wheel_radius_m!r}'
            raise EstimationError(msg)
        if origin not in ODOMETRY_ORIGINS:
            msg = (f'estimator option odometry_origin must be one of '
                   f'{", ".join(ODOMETRY_ORIGINS)}, got {origin!r}')
            raise EstimationError(msg)
        self.wheel_radius_m = float(wheel_radius_m)
        self.x0_m = float(x0_m)
        self.origin = origin
        self.reset()

    def reset(self) -> None:
        """Restart; with ``origin='start'`` the next sample defines the origin."""
        self._offset: float | None = 0.0 if self.origin == 'encoder' else None

    def update(self, wheel_angle_rad: Sequence[float], wheel_velocity_radps: Sequence[float],
               theta_rad: float, theta_dot_radps: float) -> tuple[float, float]:
        """Return ``(x m, x_dot m/s)`` from the relative wheel angles/velocities and the tilt."""
        r = self.wheel_radius_m
        phi = 0.5 * (float(wheel_angle_rad[0]) + float(wheel_angle_rad[1]))
        phi_dot = 0.5 * (float(wheel_velocity_radps[0]) + float(wheel_velocity_radps[1]))
        x_raw = r * (phi + theta_rad)
        if self._offset is None:
            self._offset = self.x0_m - x_raw
        return x_raw + self._offset, r * (phi_dot + theta_dot_radps)


class StateEstimator:
    """SensorSample -> Observation: :class:`TiltEstimator` + :class:`WheelOdometry`.

    Parameters
    ----------
    scenario : a balancebot_sim Scenario (wheel radius, sample time, initial x).
    odometry_origin : ``'encoder'`` or ``'start'`` (module doc).
    accel_compensation : remove a predicted linear acceleration of the IMU from the
        accelerometer before computing the tilt (docs/estimation.md): ``False`` (default, the
        TKJ baseline); ``'model'`` (or ``True``): the full model prediction (gravity + torque
        through the actuator model); ``'torque'``: only the part caused by the torque (immune
        to steady unmodelled loads, measured slightly worse). Needs the command passed to
        :meth:`update`.
    **options : ``filter``, ``init_from_accel`` and the filter's options (see
        :class:`TiltEstimator`). ``dt`` comes from consecutive sample stamps; if a stamp does not
        advance, the nominal ``scenario.sample_time_s`` is used instead.

    """

    def __init__(self, scenario: Any, odometry_origin: str = 'encoder',
                 accel_compensation: bool | str = False, **options: Any) -> None:
        self.scenario = scenario
        self.sample_time_s = float(scenario.sample_time_s)
        if accel_compensation is True:
            accel_compensation = 'model'
        if accel_compensation not in (False, *COMPENSATIONS):
            msg = (f'estimator option accel_compensation must be false, true or one of '
                   f'{", ".join(COMPENSATIONS)}, got {accel_compensation!r}')
            raise EstimationError(msg)
        self.accel_compensation: str | bool = accel_compensation
        self._plant = scenario.plant
        sensors = getattr(scenario, 'sensors', None)
        self._imu_height_m = float(getattr(sensors, 'imu_height_m', 0.0))
        self._actuator: Any = None
        if self.accel_compensation:
            from balancebot_sim.actuator import Actuator

            self._actuator = Actuator(scenario.actuator)
        self._prev_wheel_speed = 0.0
        self.tilt = TiltEstimator(**options)
        self.odometry = WheelOdometry(scenario.plant.wheel_radius_m,
                                      scenario.initial_state.x_m, odometry_origin)
        # No encoders: x, x_dot from the tilt and the commanded torque (module doc).
        self.encoders = bool(getattr(sensors, 'encoders', True))
        self.wheels: WheelMomentumEstimator | None = None
        if not self.encoders:
            init = scenario.initial_state
            self.wheels = WheelMomentumEstimator(scenario.plant, scenario.actuator,
                                                 self.sample_time_s, init.x_m, init.x_dot_mps)
        self._last_t: float | None = None
        self._last_obs: Observation | None = None

    def reset(self) -> None:
        """Restart both parts (call with every ``Simulator.reset``)."""
        self.tilt.reset()
        self.odometry.reset()
        if self.wheels is not None:
            self.wheels.reset()
        self._last_t = None
        self._last_obs: Observation | None = None
        self._prev_wheel_speed = 0.0

    def _imu_accel(self, x_dot: float, theta: float, theta_dot: float, torque_nm: float,
                   full: bool = False) -> tuple[float, float]:
        """Predicted IMU linear acceleration (x, z body axes), m/s^2 (sensors.py model).

        ``'model'`` (or ``full``): the full model at this state and torque; ``'torque'``: only
        the part the torque causes, ``accel(s, u) - accel(s, 0)`` (linear in u).
        """
        from balancebot_sim.dynamics import accelerations

        # The torque the actuator model applies for this command at the wheel speed (relative to
        # the body) measured by the encoders at the start of the period (saturation, dead zone,
        # back-EMF of the DC-motor model).
        u = self._actuator.applied_torque(float(torque_nm), self._prev_wheel_speed)
        s = (0.0, x_dot, theta, theta_dot)
        x_dd, th_dd = accelerations(self._plant, s, u)
        h = self._imu_height_m
        sin_t, cos_t = math.sin(theta), math.cos(theta)
        if self.accel_compensation == 'torque' and not full:
            x_d0, th_d0 = accelerations(self._plant, s, 0.0)
            x_dd -= x_d0
            th_dd -= th_d0
            return x_dd * cos_t + h * th_dd, x_dd * sin_t
        return x_dd * cos_t + h * th_dd, x_dd * sin_t - h * theta_dot * theta_dot

    def _dynamic_accel(self, sample: Any, dt: float | None,
                       torque_nm: float) -> tuple[float, float]:
        """Predicted IMU linear acceleration at this sample (prior state, last torque)."""
        prev = self._last_obs
        theta_dot = float(sample.gyro_radps[PITCH_AXIS]) - self.tilt.bias
        if prev is not None and dt is not None:
            return self._imu_accel(prev.x_dot_mps, prev.theta_rad + dt * theta_dot, theta_dot,
                                   torque_nm)
        # First sample (just released, nothing commanded yet): no prior, so solve
        # tilt = accel tilt after the full-model compensation by fixed point, in both modes.
        ax, az = float(sample.accel_mps2[0]), float(sample.accel_mps2[2])
        if self.wheels is None:
            x_dot = self.odometry.wheel_radius_m * (
                0.5 * (float(sample.wheel_velocity_rad_s[0])
                       + float(sample.wheel_velocity_rad_s[1])) + theta_dot)
        else:
            x_dot = self.wheels.x_dot0_mps
        theta = accel_pitch_rad(ax, az)
        dyn = (0.0, 0.0)
        for _ in range(8):
            dyn = self._imu_accel(x_dot, theta, theta_dot, torque_nm, full=True)
            theta = accel_pitch_rad(ax - dyn[0], az - dyn[1])
        return dyn

    def update(self, sample: Any, torque_nm: float | None = None) -> Observation:
        """Fuse one :class:`SensorSample` and return the estimated state.

        ``torque_nm``: the wheel torque commanded over the period that ended at this sample
        (used with ``accel_compensation``, where None skips the compensation, and without
        encoders, where None means nothing commanded yet, 0).
        """
        t = float(sample.t_s)
        wheels = (*sample.wheel_angle_rad, *sample.wheel_velocity_rad_s) if self.encoders else ()
        if torque_nm is not None and not math.isfinite(float(torque_nm)):
            msg = f'torque command is not finite: {torque_nm!r}'
            raise EstimationError(msg)
        if not (math.isfinite(t) and all(math.isfinite(float(v)) for v in wheels)):
            msg = (f'sensor sample is not finite: t_s={sample.t_s!r}, wheel_angle_rad='
                   f'{tuple(sample.wheel_angle_rad)!r}, wheel_velocity_rad_s='
                   f'{tuple(sample.wheel_velocity_rad_s)!r}')
            raise EstimationError(msg)
        dt = None
        if self._last_t is not None:
            dt = t - self._last_t
            if not dt > 0.0:
                dt = self.sample_time_s
        dyn = None
        if self.accel_compensation and (torque_nm is not None or self._last_obs is None):
            # Before the first command nothing has been applied: torque 0.
            dyn = self._dynamic_accel(sample, dt, 0.0 if torque_nm is None else torque_nm)
        theta, theta_dot, _ = self.tilt.update(sample.accel_mps2, sample.gyro_radps, dt, dyn)
        self._last_t = t
        angles, rates = sample.wheel_angle_rad, sample.wheel_velocity_rad_s
        if self.wheels is not None:
            try:
                self.wheels.update(t, theta, theta_dot, torque_nm)
            except WheelEstimatorError as exc:  # pragma: no cover - inputs checked above
                raise EstimationError(str(exc)) from None
            phi, phi_dot = self.wheels.wheel_readings()
            angles, rates = (phi, phi), (phi_dot, phi_dot)
        x, x_dot = self.odometry.update(angles, rates, theta, theta_dot)
        self._prev_wheel_speed = 0.5 * (float(rates[0]) + float(rates[1]))
        obs = Observation(t, x, x_dot, theta, theta_dot)
        self._last_obs = obs
        return obs

    @property
    def gyro_bias_radps(self) -> float:
        """Current gyro pitch-rate bias estimate, rad/s."""
        return self.tilt.bias
