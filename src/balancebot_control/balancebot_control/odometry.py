"""Estimated odometry of the robot: pose in ``odom``, twist in ``base_link``, covariances (no ROS).

The forward position and speed are exactly the controllers' (:class:`~.estimation.WheelOdometry`,
tilt-corrected: ``x = r mean(phi_rel + theta)``, ``x_dot = r (mean(phi_rel_dot) + theta_dot)``),
fed by the ``joint_states`` wheel angles/velocities and the ``imu/data`` tilt. ``base_link`` is
the axle centre and tilts with the body, so the pose of ``base_link`` in ``odom`` is

* position ``(X, Y, r)`` (the axle is one wheel radius above flat ground),
* orientation ``q = q_z(yaw) * q_y(theta)`` (yaw about the world z, then the tilt about body y),

and its twist, expressed in ``base_link`` (REP-105), is the axle velocity ``(v, 0, 0)`` in
``odom`` rotated into the tilted frame: ``linear = (v cos theta, 0, v sin theta)``,
``angular = (-yaw_rate sin theta, theta_dot, yaw_rate cos theta)``, with ``v = x_dot``.

Yaw (``yaw_mode``):

* ``'planar'`` (default, the paper's planar model, the plant today): ``yaw = 0``, ``X = x``,
  ``Y = 0``. Yaw and Y are then assumptions, not measurements: their variances are
  :data:`UNOBSERVED_VARIANCE`.
* ``'differential'`` (the plant with its yaw degree of freedom and the robot; the odometry
  node's default): ``yaw = r (phi_rel_R - phi_rel_L) / D`` (the body tilt is the same for both
  wheels and cancels; the wheel-angle difference, so the heading does not drift by integrating
  rates), ``yaw_rate = r (phi_dot_R - phi_dot_L) / D``
  (:func:`balancebot_control.drive.yaw_rate_from_wheels`); the position integrates the
  tilt-corrected forward increments ``dx`` along the mid-step heading. Until the heading first
  differs from 0, ``(X, Y) = (x, 0)`` exactly: with equal wheels it is the planar odometry bit
  for bit (only the y/yaw variances differ: measured, not assumed).

Covariances (row-major 6x6, order x y z roll pitch yaw; REP-103 axes), first-order:

* encoders: each wheel angle has ``sigma_phi`` (quantization, ``2 pi / counts / sqrt(12)``),
  each wheel rate ``sigma_phi_dot`` (one count per sample over ``sqrt(12)``); independent wheels,
  so the mean has half the variance;
* tilt: ``var(theta)`` and ``var(theta_dot)`` from the ``imu/data`` covariances (the filter's P);
* slip: ``var(x)`` grows by ``slip_variance_per_m`` per metre travelled (wheel odometry drifts);
* pose: ``var(x) = r^2 (sigma_phi^2 / 2 + var(theta)) + slip * s``, ``cov(x, theta) =
  r var(theta)``, ``var(pitch) = var(theta)``; z and roll are fixed by the flat-ground contact
  (:data:`CONSTRAINED_VARIANCE`); differential yaw: ``var(yaw) = 2 (r / D)^2 sigma_phi^2 +
  slip * s / D^2`` and ``var(Y) = slip * s + s^2 var(yaw)`` (heading error over the path);
* twist: ``var(x_dot) = r^2 (sigma_phi_dot^2 / 2 + var(theta_dot))`` split into the body x and z
  components by ``cos^2``/``sin^2`` of the tilt; lateral speed and roll rate constrained (no
  side slip); ``var(angular y) = var(theta_dot)``; yaw rate unobserved in planar mode, else
  ``2 (r / D)^2 sigma_phi_dot^2``.

Units: SI (m, rad, s). ``s`` is the path length travelled since the last reset.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from balancebot_control.drive import yaw_rate_from_wheels
from balancebot_control.estimation import EstimationError, WheelOdometry

YAW_MODES = ('planar', 'differential')
#: Variance of a quantity the estimator assumes but does not measure ("unknown").
UNOBSERVED_VARIANCE = 1.0e6
#: Variance of a quantity fixed by the flat-ground contact (z = r, roll = 0, no side slip).
CONSTRAINED_VARIANCE = 1.0e-9


class OdometryError(ValueError):
    """An odometry option or sample is invalid (the message names it)."""


@dataclass(frozen=True)
class OdometryNoise:
    """Encoder and slip noise of the wheel odometry (module doc, "Covariances").

    wheel_angle_std_rad : std of one wheel angle, rad.
    wheel_velocity_std_radps : std of one wheel rate, rad/s.
    slip_variance_per_m : growth of var(x) per metre travelled, m^2/m.
    """

    wheel_angle_std_rad: float = 0.0
    wheel_velocity_std_radps: float = 0.0
    slip_variance_per_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ('wheel_angle_std_rad', 'wheel_velocity_std_radps', 'slip_variance_per_m'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                msg = f'odometry noise {name} must be finite and >= 0, got {value!r}'
                raise OdometryError(msg)

    @classmethod
    def from_encoder(cls, counts_per_rev: int, sample_time_s: float,
                     slip_variance_per_m: float = 0.0) -> OdometryNoise:
        """Quantization noise of a ``counts_per_rev`` encoder, rates differenced over Ts."""
        if counts_per_rev <= 0 or not sample_time_s > 0.0:
            msg = (f'odometry encoder needs counts_per_rev > 0 and sample_time_s > 0, got '
                   f'{counts_per_rev!r}, {sample_time_s!r}')
            raise OdometryError(msg)
        step = 2.0 * math.pi / counts_per_rev
        return cls(step / math.sqrt(12.0), step / sample_time_s / math.sqrt(12.0),
                   slip_variance_per_m)


@dataclass(frozen=True)
class OdometryEstimate:
    """One odometry sample: pose of base_link in odom, twist in base_link, covariances."""

    x_m: float
    y_m: float
    z_m: float
    yaw_rad: float
    pitch_rad: float
    forward_speed_mps: float
    pitch_rate_radps: float
    yaw_rate_radps: float
    distance_m: float
    pose_covariance: NDArray[np.float64]
    twist_covariance: NDArray[np.float64]

    @property
    def position(self) -> tuple[float, float, float]:
        """``(X, Y, z)`` of base_link in odom, m."""
        return self.x_m, self.y_m, self.z_m

    @property
    def orientation(self) -> tuple[float, float, float, float]:
        """``q_z(yaw) * q_y(pitch)`` as ``(x, y, z, w)``."""
        sp, cp = math.sin(0.5 * self.pitch_rad), math.cos(0.5 * self.pitch_rad)
        sy, cy = math.sin(0.5 * self.yaw_rad), math.cos(0.5 * self.yaw_rad)
        return -sy * sp, cy * sp, sy * cp, cy * cp

    @property
    def linear_velocity(self) -> tuple[float, float, float]:
        """Axle velocity in base_link, m/s."""
        v, th = self.forward_speed_mps, self.pitch_rad
        return v * math.cos(th), 0.0, v * math.sin(th)

    @property
    def angular_velocity(self) -> tuple[float, float, float]:
        """Body angular velocity in base_link, rad/s."""
        th = self.pitch_rad
        return (-self.yaw_rate_radps * math.sin(th), self.pitch_rate_radps,
                self.yaw_rate_radps * math.cos(th))


class RobotOdometry:
    """Wheel + tilt odometry of base_link (module doc).

    Parameters
    ----------
    wheel_radius_m, wheel_base_m : r and D (plant parameters), m.
    x0_m, origin : passed to :class:`~.estimation.WheelOdometry` (``'encoder'`` or ``'start'``).
    noise : :class:`OdometryNoise`.
    yaw_mode : ``'planar'`` or ``'differential'``.

    """

    def __init__(self, wheel_radius_m: float, wheel_base_m: float, *, x0_m: float = 0.0,
                 origin: str = 'encoder', noise: OdometryNoise | None = None,
                 yaw_mode: str = 'planar') -> None:
        if yaw_mode not in YAW_MODES:
            msg = f'odometry yaw_mode must be one of {", ".join(YAW_MODES)}, got {yaw_mode!r}'
            raise OdometryError(msg)
        if yaw_mode == 'differential' and not (math.isfinite(wheel_base_m)
                                               and wheel_base_m > 0.0):
            msg = f'odometry wheel_base_m must be finite and > 0, got {wheel_base_m!r}'
            raise OdometryError(msg)
        try:
            self.wheel = WheelOdometry(wheel_radius_m, x0_m, origin)
        except EstimationError as exc:
            raise OdometryError(str(exc)) from None
        self.wheel_radius_m = float(wheel_radius_m)
        self.wheel_base_m = float(wheel_base_m)
        self.noise = noise or OdometryNoise()
        self.yaw_mode = yaw_mode
        self.reset()

    def reset(self) -> None:
        """Restart at the origin (the next sample defines it, as WheelOdometry does)."""
        self.wheel.reset()
        self._x_prev: float | None = None
        self._yaw_prev = 0.0
        self._yaw_offset = 0.0
        self._pos = [0.0, 0.0]
        self._turned = False
        self.distance_m = 0.0

    def update(self, wheel_angle_rad: Sequence[float], wheel_velocity_radps: Sequence[float],
               theta_rad: float, theta_dot_radps: float, *, theta_var: float = 0.0,
               theta_dot_var: float = 0.0) -> OdometryEstimate:
        """One sample: relative wheel angles/rates (left, right), the tilt and its variances."""
        values = (*wheel_angle_rad, *wheel_velocity_radps, theta_rad, theta_dot_radps,
                  theta_var, theta_dot_var)
        if len(wheel_angle_rad) != 2 or len(wheel_velocity_radps) != 2:
            msg = 'odometry needs two wheel angles and two wheel rates (left, right)'
            raise OdometryError(msg)
        if not all(math.isfinite(float(v)) for v in values):
            msg = f'odometry sample is not finite: {tuple(float(v) for v in values)!r}'
            raise OdometryError(msg)
        x, x_dot = self.wheel.update(wheel_angle_rad, wheel_velocity_radps, theta_rad,
                                     theta_dot_radps)
        r, d = self.wheel_radius_m, self.wheel_base_m
        first = self._x_prev is None
        dx = 0.0 if self._x_prev is None else x - self._x_prev
        self._x_prev = x
        self.distance_m += abs(dx)
        if self.yaw_mode == 'planar':
            yaw = yaw_rate = 0.0
            self._pos = [x, 0.0]
        else:
            yaw = r * (float(wheel_angle_rad[1]) - float(wheel_angle_rad[0])) / d
            yaw_rate = yaw_rate_from_wheels(float(wheel_velocity_radps[0]),
                                            float(wheel_velocity_radps[1]), r, d)
            if first:
                # Origin 'start': the first sample is heading 0 (encoders zeroed anywhere).
                self._yaw_offset = yaw if self.wheel.origin == 'start' else 0.0
            yaw -= self._yaw_offset
            self._turned = self._turned or yaw != 0.0 or self._yaw_prev != 0.0
            if first or not self._turned:
                self._pos = [x, 0.0]      # on the x axis at the WheelOdometry x until it turns
            else:
                mid = 0.5 * (yaw + self._yaw_prev)
                self._pos[0] += dx * math.cos(mid)
                self._pos[1] += dx * math.sin(mid)
        self._yaw_prev = yaw
        pose_cov, twist_cov = self._covariances(theta_rad, max(float(theta_var), 0.0),
                                                max(float(theta_dot_var), 0.0))
        return OdometryEstimate(self._pos[0], self._pos[1], r, yaw, float(theta_rad), x_dot,
                                float(theta_dot_radps), yaw_rate, self.distance_m,
                                pose_cov, twist_cov)

    def _covariances(self, theta: float, theta_var: float,
                     theta_dot_var: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        r, d = self.wheel_radius_m, self.wheel_base_m
        n = self.noise
        s = self.distance_m
        sa2, sv2 = n.wheel_angle_std_rad**2, n.wheel_velocity_std_radps**2
        slip = n.slip_variance_per_m * s
        pose = np.zeros((6, 6))
        pose[0, 0] = r * r * (0.5 * sa2 + theta_var) + slip
        pose[0, 4] = pose[4, 0] = r * theta_var
        pose[2, 2] = pose[3, 3] = CONSTRAINED_VARIANCE
        pose[4, 4] = theta_var
        twist = np.zeros((6, 6))
        v_var = r * r * (0.5 * sv2 + theta_dot_var)
        c, sn = math.cos(theta), math.sin(theta)
        twist[0, 0] = c * c * v_var
        twist[2, 2] = sn * sn * v_var
        twist[0, 2] = twist[2, 0] = c * sn * v_var
        twist[1, 1] = twist[3, 3] = CONSTRAINED_VARIANCE
        twist[4, 4] = theta_dot_var
        if self.yaw_mode == 'planar':
            pose[1, 1] = pose[5, 5] = UNOBSERVED_VARIANCE
            twist[5, 5] = UNOBSERVED_VARIANCE
        else:
            yaw_var = 2.0 * (r / d) ** 2 * sa2 + n.slip_variance_per_m * s / (d * d)
            pose[5, 5] = yaw_var
            pose[1, 1] = slip + s * s * yaw_var
            twist[5, 5] = 2.0 * (r / d) ** 2 * sv2
        return pose, twist
