r"""MPU6050 (accelerometer + gyro) and wheel-encoder models, sampled every Ts (docs/model.md).

Body frame (REP-103): x forward, y left, z up when upright; the body pitch is ``theta`` about +y.
The body axes expressed in the world frame are ``e_x = (cos t, 0, -sin t)`` and
``e_z = (sin t, 0, cos t)``.

Accelerometer: specific force ``f = a_P - g_vec`` (``g_vec = (0, 0, -g)``) at the mount point
``P = (x + h sin t, h cos t)`` on the body, in body axes:

.. math::
    f_x = \ddot x \cos\theta + h\ddot\theta - g\sin\theta, \qquad
    f_z = \ddot x \sin\theta - h\dot\theta^2 + g\cos\theta, \qquad f_y = 0

so at rest it reads ``(-g sin t, 0, g cos t)`` and the tilt is ``atan2(-f_x, f_z)``.
Gyro: ``(0, theta_dot, 0)`` + constant bias + white noise. Both are quantized to int16 counts at
the full-scale ranges (LSB per g / per deg/s from the MPU-6000/6050 datasheet) and saturate.

Encoders: the wheel angle RELATIVE TO THE BODY, ``phi_rel = x / r - theta`` (the motors are on the
body), referenced so that ``phi_rel = 0`` at ``x = 0, theta = 0``; counts = floor(phi_rel cpr /
2 pi); velocity = finite difference of the quantized angle over Ts. Both wheels read the same
while the yaw is 0 (left, right), with forward rotation positive on both.

Yaw ``psi`` (about the world +z, positive = turning left; docs/model.md, "Yaw"): the wheels split
by the yaw before quantization, ``left = phi_rel - psi D / (2 r)``, ``right = phi_rel + psi D /
(2 r)``; the gyro reads the body angular velocity ``(-psi_dot sin t, theta_dot, psi_dot cos t)``;
the accelerometer adds the turn's kinematics at the mount point, body y
``x_dot psi_dot + 2 h psi_dot theta_dot cos t + h psi_ddot sin t`` (centripetal, Coriolis,
tangential) and ``-psi_dot^2 h sin t`` along the heading (body x: ``cos t`` of it, body z:
``sin t``). With ``psi = psi_dot = psi_ddot = 0`` none of these terms is evaluated, so the
planar samples are bit-identical.
Without encoders (``sensors.encoders`` false, the paper's prototype) the wheel angles and
velocities are NaN (no measurement) and the counts 0; the IMU channels are unchanged and the
random draws are the same (the encoders draw none).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from balancebot_sim.dynamics import PlantParams
from balancebot_sim.scenario import NoiseParams, SensorParams

STANDARD_GRAVITY = 9.80665  # m/s^2; the MPU6050 LSB/g scale refers to standard gravity
ACCEL_LSB_PER_G = {2: 16384.0, 4: 8192.0, 8: 4096.0, 16: 2048.0}
GYRO_LSB_PER_DPS = {250: 131.0, 500: 65.5, 1000: 32.8, 2000: 16.4}
INT16_MIN, INT16_MAX = -32768, 32767
N_SAMPLE_NORMALS = 6  # gyro x, y, z then accel x, y, z
N_RESET_NORMALS = 3  # gyro bias x, y, z (only when the bias is drawn)


class SensorError(ValueError):
    """Invalid sensor-model input (wrong number of normals)."""


@dataclass(frozen=True)
class SensorSample:
    """What the robot's sensors report at time ``t_s`` (SI units, REP-103 body axes).

    accel_mps2 : MPU6050 accelerometer (x fwd, y left, z up in the body frame), specific force;
        upright at rest it reads ``(0, 0, +g)``; tilted by theta at rest ``(-g sin, 0, g cos)``.
    gyro_radps : MPU6050 gyro (pitch rate is index 1, about +y), bias and noise included.
    accel_raw, gyro_raw : the same as int16 counts at the configured full-scale ranges.
    wheel_angle_rad : encoder angles (left, right) of the wheels RELATIVE TO THE BODY, quantized
        (``x / r - theta -+ psi D / (2 r)``, zero at x = 0, theta = 0, psi = 0).
    wheel_velocity_rad_s : encoder-derived velocities (finite difference over Ts; 0 at sample 0).
    encoder_counts : raw encoder counts (left, right).
    """

    t_s: float
    accel_mps2: NDArray[np.float64]
    gyro_radps: NDArray[np.float64]
    accel_raw: NDArray[np.int16]
    gyro_raw: NDArray[np.int16]
    wheel_angle_rad: NDArray[np.float64]
    wheel_velocity_rad_s: NDArray[np.float64]
    encoder_counts: NDArray[np.int64]


def specific_force_body(theta: float, theta_dot: float, x_ddot: float, theta_ddot: float, *,
                        height_m: float, gravity_mps2: float) -> tuple[float, float, float]:
    """Accelerometer specific force in body axes (x, y, z), m/s^2 (formula in module doc)."""
    s = math.sin(theta)
    c = math.cos(theta)
    fx = x_ddot * c + height_m * theta_ddot - gravity_mps2 * s
    fz = x_ddot * s - height_m * theta_dot * theta_dot + gravity_mps2 * c
    return fx, 0.0, fz


def quantize_int16(value: float, lsb_per_unit: float) -> int:
    """Round ``value * lsb_per_unit`` to the nearest count and saturate at the int16 limits."""
    raw = round(value * lsb_per_unit)
    return INT16_MIN if raw < INT16_MIN else min(raw, INT16_MAX)


def encoder_counts(phi_rel_rad: float, counts_per_rev: int) -> int:
    """Encoder count for a relative wheel angle (floor: the count changes at each edge)."""
    return math.floor(phi_rel_rad * counts_per_rev / (2.0 * math.pi))


class SensorModel:
    """MPU6050 + two wheel encoders. Randomness only through normals passed in by the caller.

    :meth:`reset` takes :attr:`n_reset_normals` normals (the gyro bias draw, 0 when configured),
    :meth:`measure` takes :data:`N_SAMPLE_NORMALS` normals.
    """

    def __init__(self, sensors: SensorParams, noise: NoiseParams, plant: PlantParams,
                 sample_time_s: float) -> None:
        self.params = sensors
        self.noise = noise
        self.plant = plant
        self.sample_time_s = float(sample_time_s)
        self.accel_lsb_per_mps2 = ACCEL_LSB_PER_G[sensors.accel_range_g] / STANDARD_GRAVITY
        self.gyro_lsb_per_radps = GYRO_LSB_PER_DPS[sensors.gyro_range_dps] * 180.0 / math.pi
        self.counts_to_rad = 2.0 * math.pi / sensors.encoder_counts_per_rev
        self.gyro_std_radps = noise.sensor_std
        self.accel_std_mps2 = noise.sensor_std * plant.gravity_mps2
        self.gyro_bias_radps = (0.0, 0.0, 0.0)
        self._prev_angle: tuple[float, float] | None = None  # (left, right)

    @property
    def n_reset_normals(self) -> int:
        """Normals :meth:`reset` needs: 3 when the gyro bias is drawn, else 0."""
        return N_RESET_NORMALS if self.params.gyro_bias_dps is None else 0

    def reset(self, normals: Sequence[float] = ()) -> None:
        """Set the gyro bias (configured on y, or N(0, gyro_bias_std_dps) per axis)."""
        if len(normals) != self.n_reset_normals:
            msg = f'sensor reset needs {self.n_reset_normals} normals, got {len(normals)}'
            raise SensorError(msg)
        if self.params.gyro_bias_dps is None:
            std = math.radians(self.params.gyro_bias_std_dps)
            self.gyro_bias_radps = tuple(std * float(z) for z in normals)
        else:
            self.gyro_bias_radps = (0.0, math.radians(self.params.gyro_bias_dps), 0.0)
        self._prev_angle = None

    def measure(self, t_s: float, state: Sequence[float], x_ddot: float, theta_ddot: float,
                normals: Sequence[float], *, yaw_rad: float = 0.0, yaw_rate_radps: float = 0.0,
                yaw_accel_radps2: float = 0.0) -> SensorSample:
        """Sample the sensors at ``t_s`` for the true ``state`` and accelerations (SensorSample).

        ``normals``: 6 standard normals (gyro x, y, z, accel x, y, z) scaled here by
        ``noise.sensor_std`` (rad/s) and ``noise.sensor_std * g`` (m/s^2). ``yaw_*``: the true
        yaw, its rate and acceleration (module doc; all 0 in the planar model).
        """
        if len(normals) != N_SAMPLE_NORMALS:
            msg = f'sensor measure needs {N_SAMPLE_NORMALS} normals, got {len(normals)}'
            raise SensorError(msg)
        x, x_dot, theta, theta_dot = (float(v) for v in state)
        p = self.params
        plant = self.plant
        fx, fy, fz = specific_force_body(theta, theta_dot, x_ddot, theta_ddot,
                                         height_m=p.imu_height_m,
                                         gravity_mps2=plant.gravity_mps2)
        wx = wz = 0.0
        turning = yaw_rate_radps != 0.0 or yaw_accel_radps2 != 0.0
        if turning:
            fx, fy, fz, wx, wz = _add_yaw_kinematics(
                (fx, fy, fz), theta, x_dot, theta_dot, float(yaw_rate_radps),
                float(yaw_accel_radps2), p.imu_height_m)
        sa = self.accel_std_mps2
        sg = self.gyro_std_radps
        b = self.gyro_bias_radps
        accel = (fx + sa * normals[3], fy + sa * normals[4], fz + sa * normals[5])
        if turning:
            gyro = (wx + b[0] + sg * normals[0], theta_dot + b[1] + sg * normals[1],
                    wz + b[2] + sg * normals[2])
        else:
            gyro = (b[0] + sg * normals[0], theta_dot + b[1] + sg * normals[1],
                    b[2] + sg * normals[2])
        ka = self.accel_lsb_per_mps2
        kg = self.gyro_lsb_per_radps
        accel_raw = [quantize_int16(v, ka) for v in accel]
        gyro_raw = [quantize_int16(v, kg) for v in gyro]
        phi_rel = x / plant.wheel_radius_m - theta
        cpr = p.encoder_counts_per_rev
        if p.quantize:
            accel_out = [r / ka for r in accel_raw]
            gyro_out = [r / kg for r in gyro_raw]
        else:
            accel_out, gyro_out = list(accel), list(gyro)
        if yaw_rad == 0.0:  # both wheels read the same (the planar model, bit for bit)
            count = encoder_counts(phi_rel, cpr)
            angle = count * self.counts_to_rad if p.quantize else phi_rel
            counts = (count, count)
            angles = (angle, angle)
        else:
            split = float(yaw_rad) * plant.yaw_torque_gain
            phis = (phi_rel - split, phi_rel + split)
            counts = (encoder_counts(phis[0], cpr), encoder_counts(phis[1], cpr))
            angles = (counts[0] * self.counts_to_rad, counts[1] * self.counts_to_rad) \
                if p.quantize else phis
        prev = self._prev_angle
        if prev is None:
            velocities = (0.0, 0.0)
        elif prev[0] == prev[1] and angles[0] == angles[1]:
            v = (angles[0] - prev[0]) / self.sample_time_s
            velocities = (v, v)
        else:
            velocities = ((angles[0] - prev[0]) / self.sample_time_s,
                          (angles[1] - prev[1]) / self.sample_time_s)
        self._prev_angle = angles
        if not p.encoders:
            angles = velocities = (math.nan, math.nan)
            counts = (0, 0)
        return SensorSample(
            t_s=float(t_s),
            accel_mps2=np.array(accel_out),
            gyro_radps=np.array(gyro_out),
            accel_raw=np.array(accel_raw, dtype=np.int16),
            gyro_raw=np.array(gyro_raw, dtype=np.int16),
            wheel_angle_rad=np.array(angles),
            wheel_velocity_rad_s=np.array(velocities),
            encoder_counts=np.array(counts, dtype=np.int64),
        )


def _add_yaw_kinematics(f: tuple[float, float, float], theta: float, x_dot: float,  # noqa: PLR0917
                        theta_dot: float, yaw_rate: float, yaw_accel: float,
                        height_m: float) -> tuple[float, float, float, float, float]:
    """Specific force (x, y, z) with the turn's terms added, and the gyro's (x, z) yaw parts."""
    s = math.sin(theta)
    c = math.cos(theta)
    lateral = x_dot * yaw_rate + height_m * (2.0 * yaw_rate * theta_dot * c + yaw_accel * s)
    inward = -yaw_rate * yaw_rate * height_m * s  # along the heading
    return (f[0] + inward * c, f[1] + lateral, f[2] + inward * s, -yaw_rate * s, yaw_rate * c)
