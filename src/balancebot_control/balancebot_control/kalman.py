"""Tilt Kalman filter with state [angle, gyro bias] (TKJ Electronics KalmanFilter structure).

Paper Section 3.2 step 1 ("noise filtering and bias compensation ... using a Kalman filter"); the
paper gives no filter details, so the structure and default tuning are those of the widely used
TKJ Electronics ``Kalman.cpp`` (Lauszus, 2012) for the MPU6050:

predict (gyro as input)::

    rate  = gyro - bias
    angle = angle + dt * rate
    P00  += dt * (dt * P11 - P01 - P10 + Q_angle)
    P01  -= dt * P11;  P10 -= dt * P11
    P11  += Q_bias * dt

correct (accelerometer angle as measurement)::

    S = P00 + R_measure;  K = [P00, P10] / S;  y = accel_angle - angle
    angle += K0 y;  bias += K1 y;  P -= K [P00, P01]

Units: rad, rad/s, s. TKJ tuned ``Q_angle = 0.001, Q_bias = 0.003, R_measure = 0.03`` for degrees;
the Kalman gain depends only on the ratios Q/R, so the same numbers in rad^2 give the same gain
(the covariance getter then reports P in the same scaled units; see docs/estimation.md).
No ROS in here: the imu_filter node and :mod:`balancebot_control.estimation` wrap this class.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray


class KalmanError(ValueError):
    """A Kalman filter parameter or input is invalid (the message names it)."""


def _check_positive(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        msg = f'Kalman parameter {name} must be finite and > 0, got {value!r}'
        raise KalmanError(msg)
    return value


class TiltKalmanFilter:
    """Two-state [angle, gyro bias] Kalman filter, one scalar axis (TKJ structure, module doc).

    Parameters
    ----------
    q_angle : process noise variance of the angle per second (TKJ ``Q_angle``), rad^2/s.
    q_bias : process noise variance of the gyro bias per second (TKJ ``Q_bias``), rad^2/s^3.
    r_measure : variance of the accelerometer angle measurement (TKJ ``R_measure``), rad^2.
    angle0, bias0 : initial estimate, rad and rad/s (TKJ: 0, 0; :meth:`set_angle` overrides).
    p0 : initial covariance diagonal [P00, P11] (TKJ: 0, 0, i.e. trust the initial estimate).

    """

    def __init__(self, q_angle: float = 0.001, q_bias: float = 0.003, r_measure: float = 0.03,
                 *, angle0: float = 0.0, bias0: float = 0.0,
                 p0: tuple[float, float] = (0.0, 0.0)) -> None:
        self.q_angle = _check_positive('q_angle', q_angle)
        self.q_bias = _check_positive('q_bias', q_bias)
        self.r_measure = _check_positive('r_measure', r_measure)
        p00, p11 = (float(v) for v in p0)
        if not (math.isfinite(p00) and math.isfinite(p11)) or p00 < 0.0 or p11 < 0.0:
            msg = f'Kalman parameter p0 must be two finite values >= 0, got {p0!r}'
            raise KalmanError(msg)
        self._init = (float(angle0), float(bias0), p00, p11)
        self.reset()

    def reset(self, angle: float | None = None, bias: float | None = None) -> None:
        """Restore the initial estimate and covariance (optionally a new angle/bias)."""
        angle0, bias0, p00, p11 = self._init
        self._angle = angle0 if angle is None else float(angle)
        self._bias = bias0 if bias is None else float(bias)
        self._rate = 0.0
        self._p00, self._p01, self._p10, self._p11 = p00, 0.0, 0.0, p11

    def set_angle(self, angle_rad: float) -> None:
        """Set the angle estimate (TKJ ``setAngle``, e.g. to the first accelerometer angle)."""
        angle_rad = float(angle_rad)
        if not math.isfinite(angle_rad):
            msg = f'Kalman set_angle needs a finite angle, got {angle_rad!r}'
            raise KalmanError(msg)
        self._angle = angle_rad

    def update(self, accel_angle_rad: float, gyro_rate_radps: float,
               dt: float) -> tuple[float, float, float]:
        """One predict + correct step; returns ``(angle rad, bias-corrected rate rad/s, bias)``.

        Raises :class:`KalmanError` (state untouched) if ``dt <= 0`` or any input is not finite.
        """
        z = float(accel_angle_rad)
        gyro = float(gyro_rate_radps)
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0.0):
            msg = f'Kalman update needs dt > 0 and finite, got dt={dt!r}'
            raise KalmanError(msg)
        if not (math.isfinite(z) and math.isfinite(gyro)):
            msg = (f'Kalman update needs finite inputs, got accel_angle_rad={z!r}, '
                   f'gyro_rate_radps={gyro!r}')
            raise KalmanError(msg)
        # Predict (TKJ: rate = newRate - bias; angle += dt * rate).
        rate = gyro - self._bias
        angle = self._angle + dt * rate
        p11 = self._p11
        p00 = self._p00 + dt * (dt * p11 - self._p01 - self._p10 + self.q_angle)
        p01 = self._p01 - dt * p11
        p10 = self._p10 - dt * p11
        p11 = p11 + self.q_bias * dt
        # Correct with the accelerometer angle.
        s = p00 + self.r_measure
        k0 = p00 / s
        k1 = p10 / s
        y = z - angle
        self._angle = angle + k0 * y
        self._bias = self._bias + k1 * y
        self._p00 = p00 - k0 * p00
        self._p01 = p01 - k0 * p01
        self._p10 = p10 - k1 * p00
        self._p11 = p11 - k1 * p01
        # TKJ returns the rate computed with the bias before the correction.
        self._rate = rate
        return self._angle, self._rate, self._bias

    @property
    def initial(self) -> tuple[float, float, float, float]:
        """Initial estimate and covariance diagonal ``(angle0, bias0, P00, P11)`` (reset)."""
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
        """Error covariance ``P`` (2x2 copy, [angle, bias])."""
        return np.array([[self._p00, self._p01], [self._p10, self._p11]])
