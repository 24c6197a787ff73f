"""Complementary tilt filter with the same interface as :class:`~.kalman.TiltKalmanFilter`.

For comparison with the Kalman filter (docs/estimation.md). The gyro is integrated and high-passed,
the accelerometer angle low-passed, with the crossover time constant ``tau_s``::

    alpha = tau / (tau + dt)
    angle = alpha * (angle + dt * (gyro - bias)) + (1 - alpha) * accel_angle

Optionally (``bias_gain > 0``) an integral term estimates the gyro bias from the same innovation
(the PI / Mahony form): ``bias -= bias_gain * (accel_angle - angle) * dt``. Units: rad, rad/s, s.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray


class ComplementaryError(ValueError):
    """A complementary filter parameter or input is invalid (the message names it)."""


class ComplementaryFilter:
    """First-order complementary filter for one tilt axis (see module docstring).

    Parameters
    ----------
    tau_s : crossover time constant, s (0.49 s gives the classic alpha = 0.98 at 100 Hz).
    bias_gain : integral gain of the bias estimator, 1/s^2 (0 = bias held at ``bias0``).
    angle0, bias0 : initial angle (rad) and gyro bias (rad/s).

    """

    def __init__(self, tau_s: float = 0.49, bias_gain: float = 0.0, angle0: float = 0.0,
                 bias0: float = 0.0) -> None:
        tau_s = float(tau_s)
        if not math.isfinite(tau_s) or tau_s <= 0.0:
            msg = f'complementary parameter tau_s must be finite and > 0, got {tau_s!r}'
            raise ComplementaryError(msg)
        bias_gain = float(bias_gain)
        if not math.isfinite(bias_gain) or bias_gain < 0.0:
            msg = f'complementary parameter bias_gain must be finite and >= 0, got {bias_gain!r}'
            raise ComplementaryError(msg)
        self.tau_s = tau_s
        self.bias_gain = bias_gain
        self._init = (float(angle0), float(bias0))
        self.reset()

    def reset(self, angle: float | None = None, bias: float | None = None) -> None:
        """Restore the initial estimate (optionally a new angle/bias)."""
        self._angle = self._init[0] if angle is None else float(angle)
        self._bias = self._init[1] if bias is None else float(bias)
        self._rate = 0.0

    def set_angle(self, angle_rad: float) -> None:
        """Set the angle estimate (e.g. to the first accelerometer angle)."""
        angle_rad = float(angle_rad)
        if not math.isfinite(angle_rad):
            msg = f'complementary set_angle needs a finite angle, got {angle_rad!r}'
            raise ComplementaryError(msg)
        self._angle = angle_rad

    def update(self, accel_angle_rad: float, gyro_rate_radps: float,
               dt: float) -> tuple[float, float, float]:
        """One step; returns ``(angle rad, bias-corrected rate rad/s, bias rad/s)``.

        Raises :class:`ComplementaryError` (state untouched) if ``dt <= 0`` or an input is
        not finite.
        """
        z = float(accel_angle_rad)
        gyro = float(gyro_rate_radps)
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0.0):
            msg = f'complementary update needs dt > 0 and finite, got dt={dt!r}'
            raise ComplementaryError(msg)
        if not (math.isfinite(z) and math.isfinite(gyro)):
            msg = (f'complementary update needs finite inputs, got accel_angle_rad={z!r}, '
                   f'gyro_rate_radps={gyro!r}')
            raise ComplementaryError(msg)
        rate = gyro - self._bias
        alpha = self.tau_s / (self.tau_s + dt)
        angle = alpha * (self._angle + dt * rate) + (1.0 - alpha) * z
        if self.bias_gain > 0.0:
            self._bias -= self.bias_gain * (z - angle) * dt
        self._angle = angle
        self._rate = rate
        return self._angle, self._rate, self._bias

    @property
    def initial(self) -> tuple[float, float]:
        """Initial estimate ``(angle0 rad, bias0 rad/s)`` restored by :meth:`reset`."""
        return self._init

    @property
    def angle(self) -> float:
        """Current angle estimate, rad."""
        return self._angle

    @property
    def rate(self) -> float:
        """Bias-corrected rate of the last update, rad/s."""
        return self._rate

    @property
    def bias(self) -> float:
        """Current gyro bias estimate, rad/s."""
        return self._bias

    @property
    def covariance(self) -> NDArray[np.float64]:
        """No covariance is propagated: NaN 2x2 (same getter as the Kalman filter)."""
        return np.full((2, 2), np.nan)
