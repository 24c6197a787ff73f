"""Batched state estimator: B :class:`~.estimation.StateEstimator` rows as ``(B,)`` arrays.

Row ``b`` reproduces the scalar ``estimators[b]`` given to :class:`BatchStateEstimator`
(Kalman or complementary tilt filter with gyro-bias estimate, tilt-corrected wheel odometry),
with the same operations in the same order (tested to 1e-9 in test_batch_estimation.py). The
scalar objects only provide the parameters (filter noise, initial estimate, wheel radius,
odometry origin); they are not modified. Not supported (the caller runs such episodes with the
scalar estimator): ``accel_compensation``, and a batch mixing Kalman and complementary rows.

Rows without encoders (scenario ``sensors.encoders`` false) replace the odometry by the
x-momentum estimate of :class:`~.wheel_estimator.WheelMomentumEstimator` (same expressions, same
order; the DC-motor actuator rows call the scalar actuator model row by row), read through the
odometry as virtual encoder readings like the scalar estimator's. They need the
command of the period that ended at the sample: ``torque_nm`` of :meth:`update`, else the
sample's ``torque_cmd_nm`` (set by balancebot_sim.batch.BatchSimulator.step).

Input: the pitch-plane sensor channels of a :class:`balancebot_sim.batch.BatchSample`
(``t_s``, ``accel_x``, ``accel_z``, ``gyro_y``, ``wheel_angle_rad``, ``wheel_velocity_rad_s``;
both wheels read the same in the planar model, so their mean is the single channel; NaN in the
rows without encoders). Output: the observations ``(B, 4) [x, x_dot, theta, theta_dot]`` (m,
m/s, rad, rad/s). No ROS.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from balancebot_control.complementary import ComplementaryFilter
from balancebot_control.estimation import EstimationError, StateEstimator
from balancebot_control.kalman import TiltKalmanFilter

Array = NDArray[np.float64]


class BatchEstimationError(EstimationError):
    """Estimators that cannot be batched, bad shapes or non-finite samples (names them)."""


def batchable(estimator: StateEstimator) -> bool:
    """True when :class:`BatchStateEstimator` reproduces ``estimator`` (module doc)."""
    return (not estimator.accel_compensation
            and isinstance(estimator.tilt.filter, TiltKalmanFilter | ComplementaryFilter))


class BatchStateEstimator:
    """Tilt filter + wheel odometry of B rows (module doc); :meth:`reset` before the first use."""

    def __init__(self, estimators: Sequence[StateEstimator]) -> None:
        if not estimators:
            msg = 'BatchStateEstimator needs at least one estimator'
            raise BatchEstimationError(msg)
        for i, e in enumerate(estimators):
            if not batchable(e):
                msg = (f'estimator {i} cannot be batched (accel_compensation='
                       f'{e.accel_compensation!r}, filter {type(e.tilt.filter).__name__})')
                raise BatchEstimationError(msg)
        kinds = {type(e.tilt.filter) for e in estimators}
        if len(kinds) > 1:
            msg = f'a batch mixes tilt filters {sorted(k.__name__ for k in kinds)}'
            raise BatchEstimationError(msg)
        self.kalman = kinds.pop() is TiltKalmanFilter
        rows: dict[str, list[float]] = {k: [] for k in (
            'ts', 'r', 'x0', 'start', 'accel_init', 'angle0', 'bias0', 'p00', 'p11',
            'q_angle', 'q_bias', 'r_measure', 'tau', 'bias_gain',
            'free', 'wa', 'wb', 'wr', 'wdx', 'wx0', 'wv0', 'lim', 'dz', 'motor', 'delay')}
        self._actuators: list[Any] = []
        for e in estimators:
            f: Any = e.tilt.filter
            w: Any = e.wheels
            rows['free'].append(float(w is not None))
            for key, name in (('wa', 'a'), ('wb', 'b'), ('wr', 'r'), ('wdx', 'damping'),
                              ('wx0', 'x0_m'), ('wv0', 'x_dot0_mps'), ('delay', 'delay_steps')):
                rows[key].append(float(getattr(w, name)) if w is not None
                                 else float(key in {'wa', 'wr'}))   # unused: 1 avoids 0 / 0
            act = w.actuator.params if w is not None else None
            rows['lim'].append(act.torque_limit_nm if act is not None else 0.0)
            rows['dz'].append(act.dead_zone_nm if act is not None else 0.0)
            rows['motor'].append(float(act is not None and act.motor_model))
            self._actuators.append(w.actuator if w is not None else None)
            rows['ts'].append(e.sample_time_s)
            rows['r'].append(e.odometry.wheel_radius_m)
            rows['x0'].append(e.odometry.x0_m)
            rows['start'].append(float(e.odometry.origin == 'start'))
            rows['accel_init'].append(float(e.tilt.init_from_accel))
            if self.kalman:
                angle0, bias0, p00, p11 = f.initial
                params = (f.q_angle, f.q_bias, f.r_measure, 0.0, 0.0)
            else:
                (angle0, bias0), p00, p11 = f.initial, 0.0, 0.0
                params = (0.0, 0.0, 0.0, f.tau_s, f.bias_gain)
            for key, v in zip(('angle0', 'bias0', 'p00', 'p11', 'q_angle', 'q_bias',
                               'r_measure', 'tau', 'bias_gain'),
                              (angle0, bias0, p00, p11, *params), strict=True):
                rows[key].append(v)
        self._p = {k: np.array(v, dtype=float) for k, v in rows.items()}
        self._any_start = bool(self._p['start'].any())
        self._any_gain = bool((self._p['bias_gain'] > 0.0).any())
        self._any_free = bool(self._p['free'].any())
        self.reset()

    @property
    def size(self) -> int:
        """Number of rows B."""
        return int(self._p['ts'].shape[0])

    def reset(self) -> None:
        """Forget everything: the next sample initializes every row."""
        p = self._p
        n = self.size
        self._started = False
        self.angle = p['angle0'].copy()
        self.bias = p['bias0'].copy()
        self.rate = np.zeros(n)
        self._p00, self._p01 = p['p00'].copy(), np.zeros(n)
        self._p10, self._p11 = np.zeros(n), p['p11'].copy()
        self._last_t = np.zeros(n)
        self._offset = np.zeros(n)
        self._origin_set = False
        # Encoder-less rows (WheelMomentumEstimator): position, speed, momentum, last rate and
        # the command history (row j = issued j + 1 periods ago).
        self._wx, self._wv = p['wx0'].copy(), p['wv0'].copy()
        self._wp, self._wtd = np.zeros(n), np.zeros(n)
        self._hist = np.zeros((int(p['delay'].max()) if n else 0, n))

    @property
    def gyro_bias_radps(self) -> Array:
        """Current gyro pitch-rate bias estimates (B,), rad/s."""
        return self.bias

    def update(self, sample: Any, torque_nm: Array | None = None) -> Array:
        """Fuse one batch of samples; returns the observations (B, 4) (module doc).

        ``torque_nm`` (B,): the commands of the period that ended at this sample, used by the
        rows without encoders (None: the sample's ``torque_cmd_nm``, else 0).
        """
        ax, az, gyro = sample.accel_x, sample.accel_z, sample.gyro_y
        angle_w, vel_w = sample.wheel_angle_rad, sample.wheel_velocity_rad_s
        t = sample.t_s
        p = self._p
        if self._any_free:
            free = p['free'] > 0.0
            angle_w = np.where(free, 0.0, angle_w)
            vel_w = np.where(free, 0.0, vel_w)
            if torque_nm is None:
                torque_nm = getattr(sample, 'torque_cmd_nm', None)
            cmd = np.zeros(self.size) if torque_nm is None else \
                np.asarray(torque_nm, dtype=float)
            if cmd.shape != (self.size,) or not np.isfinite(cmd).all():
                msg = f'torque_nm must be {self.size} finite commands, got {cmd!r}'
                raise BatchEstimationError(msg)
        if not np.isfinite(ax + az + gyro + angle_w + vel_w + t).all():
            bad = int(np.flatnonzero(~np.isfinite(ax + az + gyro + angle_w + vel_w + t))[0])
            msg = (f'sensor sample of row {bad} is not finite: t_s={t[bad]!r}, accel '
                   f'x={ax[bad]!r}, z={az[bad]!r}, gyro y={gyro[bad]!r}, wheel angle='
                   f'{angle_w[bad]!r}, velocity={vel_w[bad]!r}')
            raise BatchEstimationError(msg)
        z = np.arctan2(-ax, az)
        first = not self._started
        dt = p['ts']
        if first:
            self._started = True
            self.angle = np.where(p['accel_init'] > 0.0, z, p['angle0'])
            self.bias = p['bias0'].copy()
            self.rate = gyro - self.bias
        else:
            dt = t - self._last_t
            dt = np.where(dt > 0.0, dt, p['ts'])
            if self.kalman:
                self._kalman(z, gyro, dt)
            else:
                self._complementary(z, gyro, dt)
        self._last_t = t
        theta, theta_dot = self.angle, self.rate
        if self._any_free:
            self._wheels(first, dt, cmd, theta, theta_dot)
            wr = p['wr']
            angle_w = np.where(free, self._wx / wr - theta, angle_w)
            vel_w = np.where(free, self._wv / wr - theta_dot, vel_w)
        r = p['r']
        x = r * (angle_w + theta)
        if self._any_start:
            if not self._origin_set:
                self._offset = np.where(p['start'] > 0.0, p['x0'] - x, 0.0)
                self._origin_set = True
            x = x + self._offset
        obs = np.empty((self.size, 4))
        obs[:, 0] = x
        obs[:, 1] = r * (vel_w + theta_dot)
        obs[:, 2] = theta
        obs[:, 3] = theta_dot
        return obs

    def _wheels(self, first: bool, dt: Array, cmd: Array, theta: Array,
                theta_dot: Array) -> None:
        """WheelMomentumEstimator.update per row (same expressions, same order)."""
        p = self._p
        a, b, r = p['wa'], p['wb'], p['wr']
        if first:
            self._wtd = theta_dot
            self._wp = a * self._wv + b * np.cos(theta) * theta_dot
            return
        if self._hist.shape[0]:
            delay = p['delay'].astype(np.intp)
            past = self._hist[np.maximum(delay - 1, 0), np.arange(self.size)]
            self._hist[1:] = self._hist[:-1].copy()
            self._hist[0] = cmd
            cmd = np.where(delay > 0, past, cmd)
        v = self._wv
        w_rel = v / r - self._wtd
        lim, dz = p['lim'], p['dz']
        tau = np.minimum(np.maximum(cmd, -lim), lim)
        tau = np.where(tau > dz, tau - dz, np.where(tau < -dz, tau + dz, 0.0))
        for i in np.flatnonzero(p['motor'] > 0.0).tolist():
            tau[i] = self._actuators[i].applied_torque(float(cmd[i]), float(w_rel[i]))
        self._wp = self._wp + dt * (tau / r - p['wdx'] * v)
        v_new = (self._wp - b * np.cos(theta) * theta_dot) / a
        self._wx = self._wx + 0.5 * dt * (v + v_new)
        self._wv = v_new
        self._wtd = theta_dot

    def _kalman(self, z: Array, gyro: Array, dt: Array) -> None:
        """TiltKalmanFilter.update per row (same expressions, same order)."""
        p = self._p
        rate = gyro - self.bias
        angle = self.angle + dt * rate
        p11 = self._p11
        p00 = self._p00 + dt * (dt * p11 - self._p01 - self._p10 + p['q_angle'])
        p01 = self._p01 - dt * p11
        p10 = self._p10 - dt * p11
        p11 = p11 + p['q_bias'] * dt
        s = p00 + p['r_measure']
        k0 = p00 / s
        k1 = p10 / s
        y = z - angle
        self.angle = angle + k0 * y
        self.bias = self.bias + k1 * y
        self._p00 = p00 - k0 * p00
        self._p01 = p01 - k0 * p01
        self._p10 = p10 - k1 * p00
        self._p11 = p11 - k1 * p01
        self.rate = rate

    def _complementary(self, z: Array, gyro: Array, dt: Array) -> None:
        """ComplementaryFilter.update per row."""
        p = self._p
        rate = gyro - self.bias
        tau = p['tau']
        alpha = tau / (tau + dt)
        angle = alpha * (self.angle + dt * rate) + (1.0 - alpha) * z
        if self._any_gain:
            gain = p['bias_gain']
            self.bias = np.where(gain > 0.0, self.bias - gain * (z - angle) * dt, self.bias)
        self.angle = angle
        self.rate = rate

    def keep(self, index: NDArray[np.intp] | Sequence[int]) -> None:
        """Keep only rows ``index`` (in that order)."""
        idx = np.asarray(index, dtype=np.intp)
        if idx.ndim != 1 or (idx.size and (idx.min() < 0 or idx.max() >= self.size)):
            msg = f'keep() rows must be a 1-D index into [0, {self.size}), got {index!r}'
            raise BatchEstimationError(msg)
        self._p = {k: v[idx] for k, v in self._p.items()}
        for name in ('angle', 'bias', 'rate', '_p00', '_p01', '_p10', '_p11', '_last_t',
                     '_offset', '_wx', '_wv', '_wp', '_wtd'):
            setattr(self, name, getattr(self, name)[idx])
        self._hist = self._hist[:, idx]
        self._actuators = [self._actuators[i] for i in idx.tolist()]
