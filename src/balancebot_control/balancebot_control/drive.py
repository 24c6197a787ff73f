r"""Driving: cmd_vel -> shaped forward/yaw references, and the yaw-rate loop (no ROS).

Conventions (docs/metrics.md, "Driving"; REP-103): the total wheel torque ``tau = tau_R + tau_L``
is the sagittal command every controller computes; the yaw command is the differential
``dtau = tau_R - tau_L`` (N*m), so ``tau_R = (tau + dtau)/2`` and ``tau_L = (tau - dtau)/2``.
Positive ``dtau`` turns left (counter-clockwise seen from above), i.e. a positive yaw rate.

Velocity shaping (:class:`VelocityShaper`). A balancing robot accelerates by leaning: a steady
forward acceleration ``a`` needs the body to lean by about ``atan(a / g)``, so the forward speed
reference is limited to ``max_speed_mps`` and its rate of change to ``max_accel_mps2``; the
default 0.5 m/s^2 implies a lean of ``atan(0.5 / 9.8) = 2.9 deg`` (:attr:`DriveLimits.lean_rad`),
small beside the 8-15 deg released-from-tilt recoveries the controllers are tuned for. The
position reference ``x_ref`` integrates the shaped speed (trapezoidal, exact for the piecewise
linear speed the shaper produces), so the wheel branch tracks a moving set point and its velocity
term tracks ``x_dot_ref`` (never a jump of the position error). The yaw-rate reference is limited
likewise by ``max_yaw_rate_dps`` and ``max_yaw_accel_dps2``.

Yaw loop (:class:`YawRateController`). Each wheel's ground force ``tau_w / r`` acts on the lever
``D/2`` about the vertical axis, so the yaw moment is ``dtau D / (2 r)``, and the yaw is
(neglecting centrifugal/gyroscopic coupling)

.. math:: I_\psi \ddot\psi = \frac{D}{2r} d\tau - c_\psi \dot\psi

with ``D/(2r) = 0.14 / 0.08 = 1.75`` and ``I_psi = 5.34e-3 kg m^2`` for the Table 2 geometry
(chassis, wheels on the axle ends, the wheels' spin; the simulator's
``PlantParams.yaw_inertia_total``), i.e. ``b = 1.75 / I_psi = 328 rad/s^2 per N*m``. A PI on the
yaw-rate error, ``dtau = kp e + ki integral(e)``, closes the loop ``s^2 + b kp s + b ki = 0``
(damping neglected); the defaults ``kp = 0.1 N*m*s/rad`` and ``ki = 0.25 N*m/rad`` put its poles
at -30 and -2.7 rad/s, the slow one nearly cancelled by the PI zero at ``ki/kp = 2.5 rad/s``, so
the response is a 33 ms first-order rise with a small slow tail (``b kp Ts = 0.33`` at 100 Hz,
far from the discrete stability bound). The integrator removes the steady error from the yaw
damping and from the actuator dead zone (the scenario's ``dead_zone_nm`` is for the pair: each
wheel has half of it, so a small ``dtau`` at a near-zero total torque is eaten until the integral
grows past it). Anti-windup by conditional integration: the integral does not grow while the
output is saturated in the direction of the error.

Measured (``python -m balancebot_tuner.yaw_step --seeds 2``: the drive plant standing, LQR
balancing, 45 deg/s commanded at t = 1 s; docs/metrics.md, "Driving"): a raw step rises 10-90 %
in 0.04 s, overshoots 8.9 % and settles within 5 % in 0.35 s; through the default shaper
(180 deg/s^2) 8.2 % and 0.6 s; with ``actuator.dead_zone_nm = 0.05`` 12.8 % and 1.3 s. The first
choice, kp = 0.04 and ki = 0.3 (``wn = 10 rad/s``, ``zeta = 0.66`` on paper), overshot 25 % (42 %
with the dead zone): the PI zero sat next to the poles.

Torque headroom (:func:`limit_yaw_torque`): each wheel can give ``torque_limit / 2``; the total
keeps priority (balance first), so ``|dtau| <= torque_limit - |tau|`` and 0 when the total itself
is at the limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

GRAVITY_MPS2 = 9.8
#: Upper bounds accepted for the limits (the scenario's drive commands are bounded by 2 m/s and
#: 360 deg/s; an acceleration above 2 m/s^2 would ask for more than 11.5 deg of lean).
MAX_SPEED_BOUND_MPS = 2.0
MAX_ACCEL_BOUND_MPS2 = 2.0
MAX_YAW_RATE_BOUND_DPS = 360.0
MAX_YAW_ACCEL_BOUND_DPS2 = 3600.0

#: Default yaw-rate PI gains (module doc): kp in N*m per rad/s, ki in N*m per rad.
DEFAULT_YAW_KP_NMS_PER_RAD = 0.1
DEFAULT_YAW_KI_NM_PER_RAD = 0.25
#: Default |dtau| limit: the pair's torque limit (2 x 1.0 N*m), N*m.
DEFAULT_YAW_TORQUE_LIMIT_NM = 2.0


class DriveError(ValueError):
    """Invalid drive input (a non-finite or out-of-range limit, command, gain or time step)."""


def _finite(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        msg = f'drive {name} must be a number, got {value!r}'
        raise DriveError(msg) from None
    if not math.isfinite(v):
        msg = f'drive {name} must be finite, got {value!r}'
        raise DriveError(msg)
    return v


def _in_range(name: str, value: float, high: float, unit: str, *, zero_ok: bool = False) -> float:
    v = _finite(name, value)
    if not ((v >= 0.0 if zero_ok else v > 0.0) and v <= high):
        low = '>= 0' if zero_ok else '> 0'
        msg = f'drive {name} must be {low} and <= {high:g} {unit}, got {value!r}'
        raise DriveError(msg)
    return v


def _dt(dt_s: float) -> float:
    dt = _finite('dt_s', dt_s)
    if dt <= 0.0:
        msg = f'drive dt_s must be > 0 s, got {dt_s!r}'
        raise DriveError(msg)
    return dt


@dataclass(frozen=True)
class DriveLimits:
    """Limits of the shaped reference (SI units except the yaw ones, given in degrees).

    max_speed_mps : |forward speed reference|, m/s, in (0, 2].
    max_accel_mps2 : |rate of change of the speed reference|, m/s^2, in (0, 2]; the lean it implies
        is :attr:`lean_rad` = atan(max_accel / g) (2.9 deg at the default 0.5).
    max_yaw_rate_dps : |yaw-rate reference|, deg/s, in (0, 360].
    max_yaw_accel_dps2 : |rate of change of the yaw-rate reference|, deg/s^2, in (0, 3600].
    """

    max_speed_mps: float = 0.5
    max_accel_mps2: float = 0.5
    max_yaw_rate_dps: float = 90.0
    max_yaw_accel_dps2: float = 180.0

    def __post_init__(self) -> None:
        _in_range('max_speed_mps', self.max_speed_mps, MAX_SPEED_BOUND_MPS, 'm/s')
        _in_range('max_accel_mps2', self.max_accel_mps2, MAX_ACCEL_BOUND_MPS2, 'm/s^2')
        _in_range('max_yaw_rate_dps', self.max_yaw_rate_dps, MAX_YAW_RATE_BOUND_DPS, 'deg/s')
        _in_range('max_yaw_accel_dps2', self.max_yaw_accel_dps2, MAX_YAW_ACCEL_BOUND_DPS2,
                  'deg/s^2')

    @property
    def lean_rad(self) -> float:
        """Steady lean a full-rate acceleration asks for, ``atan(max_accel / g)``, rad."""
        return math.atan(self.max_accel_mps2 / GRAVITY_MPS2)


@dataclass(frozen=True)
class DriveReference:
    """Shaped reference at one sample: x_ref (m), forward speed (m/s), yaw rate (rad/s)."""

    x_m: float
    x_dot_mps: float
    yaw_rate_radps: float


def _toward(current: float, target: float, max_step: float) -> float:
    if target > current + max_step:
        return current + max_step
    if target < current - max_step:
        return current - max_step
    return target


class VelocityShaper:
    """cmd (speed, yaw rate) -> rate- and acceleration-limited :class:`DriveReference`.

    Each :meth:`update` clips the command to the limits, moves the speed reference toward it by at
    most ``max_accel * dt`` and the yaw-rate reference by at most ``max_yaw_accel * dt``, and
    integrates ``x_ref`` with the mean of the old and new speed references over ``dt``. Commands
    beyond the limits are clipped (that is the shaper's job); non-finite ones raise
    :class:`DriveError`.
    """

    def __init__(self, limits: DriveLimits | None = None, x_ref0_m: float = 0.0) -> None:
        if limits is None:
            limits = DriveLimits()
        if not isinstance(limits, DriveLimits):
            msg = f'drive limits must be a DriveLimits, got {type(limits).__name__}'
            raise DriveError(msg)
        self.limits = limits
        self._v_max = limits.max_speed_mps
        self._a_max = limits.max_accel_mps2
        self._w_max = math.radians(limits.max_yaw_rate_dps)
        self._wd_max = math.radians(limits.max_yaw_accel_dps2)
        self.reset(x_ref0_m)

    def reset(self, x_ref0_m: float = 0.0) -> None:
        """Standing still at ``x_ref0_m`` (m): zero speed and yaw-rate references."""
        self._x = _finite('x_ref0_m', x_ref0_m)
        self._v = 0.0
        self._w = 0.0

    @property
    def reference(self) -> DriveReference:
        """The current reference (the last :meth:`update`'s, or the reset one)."""
        return DriveReference(self._x, self._v, self._w)

    def update(self, speed_cmd_mps: float, yaw_rate_cmd_radps: float,
               dt_s: float) -> DriveReference:
        """Advance the reference by ``dt_s`` toward the command; returns the new reference."""
        v_cmd = _finite('speed_cmd_mps', speed_cmd_mps)
        w_cmd = _finite('yaw_rate_cmd_radps', yaw_rate_cmd_radps)
        dt = _dt(dt_s)
        v_cmd = min(max(v_cmd, -self._v_max), self._v_max)
        w_cmd = min(max(w_cmd, -self._w_max), self._w_max)
        v_old = self._v
        self._v = _toward(v_old, v_cmd, self._a_max * dt)
        self._w = _toward(self._w, w_cmd, self._wd_max * dt)
        self._x += 0.5 * (v_old + self._v) * dt
        return DriveReference(self._x, self._v, self._w)


class YawRateController:
    """PI on the yaw-rate error -> differential torque ``dtau`` (N*m), ``|dtau| <= limit``.

    ``dtau = kp e + ki I``, ``e = ref - measured`` (rad/s), ``I`` the integral of ``e`` (rad).
    Anti-windup by conditional integration: a step whose output would be saturated in the
    direction of ``e`` keeps the old integral. Defaults and their derivation: module doc.
    """

    def __init__(self, kp_nms_per_rad: float = DEFAULT_YAW_KP_NMS_PER_RAD,
                 ki_nm_per_rad: float = DEFAULT_YAW_KI_NM_PER_RAD,
                 torque_limit_nm: float = DEFAULT_YAW_TORQUE_LIMIT_NM) -> None:
        self.kp = _in_range('kp_nms_per_rad', kp_nms_per_rad, math.inf, 'N*m*s/rad',
                            zero_ok=True)
        self.ki = _in_range('ki_nm_per_rad', ki_nm_per_rad, math.inf, 'N*m/rad', zero_ok=True)
        self.torque_limit_nm = _in_range('torque_limit_nm', torque_limit_nm, math.inf, 'N*m')
        self._integral = 0.0

    def reset(self) -> None:
        """Zero the integral."""
        self._integral = 0.0

    @property
    def integral_rad(self) -> float:
        """The integral of the yaw-rate error, rad."""
        return self._integral

    def step(self, yaw_rate_ref_radps: float, yaw_rate_radps: float, dt_s: float,
             torque_limit_nm: float | None = None) -> float:
        """One sample: the differential torque ``dtau``, N*m.

        ``torque_limit_nm`` (optional, >= 0) replaces the constructor's limit for this step,
        e.g. the headroom :func:`limit_yaw_torque` leaves beside the total, so the anti-windup
        sees the limit really applied.
        """
        e = _finite('yaw_rate_ref_radps', yaw_rate_ref_radps) - _finite(
            'yaw_rate_radps', yaw_rate_radps)
        dt = _dt(dt_s)
        lim = self.torque_limit_nm
        if torque_limit_nm is not None:
            lim = min(lim, _in_range('step torque_limit_nm', torque_limit_nm, math.inf, 'N*m',
                                     zero_ok=True))
        candidate = self._integral + e * dt
        u = self.kp * e + self.ki * candidate
        if u > lim:
            if e <= 0.0:
                self._integral = candidate
            return lim
        if u < -lim:
            if e >= 0.0:
                self._integral = candidate
            return -lim
        self._integral = candidate
        return u


def yaw_rate_from_wheels(left_radps: float, right_radps: float, wheel_radius_m: float,
                         wheel_base_m: float) -> float:
    """Yaw rate ``r (w_R - w_L) / D`` (rad/s) from the wheel speeds relative to the body (rad/s).

    The body's pitch rate is common to both wheels and cancels in the difference.
    """
    left = _finite('left_radps', left_radps)
    right = _finite('right_radps', right_radps)
    r = _in_range('wheel_radius_m', wheel_radius_m, math.inf, 'm')
    d = _in_range('wheel_base_m', wheel_base_m, math.inf, 'm')
    return r * (right - left) / d


def limit_yaw_torque(total_torque_nm: float, yaw_torque_nm: float,
                     torque_limit_nm: float) -> float:
    """Clamp ``dtau`` to the headroom the total leaves, so each wheel ``|tau_w| <= limit / 2``.

    ``|(tau +- dtau) / 2| <= limit / 2`` gives ``|dtau| <= limit - |tau|`` (0 when the total is at
    or beyond the limit): the total, which balances the robot, keeps priority. N*m throughout.
    """
    tau = _finite('total_torque_nm', total_torque_nm)
    dtau = _finite('yaw_torque_nm', yaw_torque_nm)
    lim = _in_range('torque_limit_nm', torque_limit_nm, math.inf, 'N*m')
    headroom = max(0.0, lim - abs(tau))
    return min(max(dtau, -headroom), headroom)
