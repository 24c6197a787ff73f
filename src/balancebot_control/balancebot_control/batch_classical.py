"""Batched classical baselines: B :class:`~.lqr.LQRController` / :class:`~.pid.PIDController` rows.

Row ``b`` reproduces the scalar controller it was copied from (gains, torque limit, and for the
PID its integrators and last sample time), with the scalar ``compute``'s operations in the same
order (tested in test_batch_control*.py). A missing torque limit (``saturate=False``) is
``inf`` here, which clips nothing, as the scalar path's None.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from balancebot_control.batch_control import RowBatch, clip
from balancebot_control.lqr import LQRController
from balancebot_control.pid import PIDController

Array = NDArray[np.float64]


def _limit(value: float | None) -> float:
    return math.inf if value is None else float(value)


def _integrate(state: Array, increment: Array, wound_up: Array, *, ki: Array,
               limit: Array) -> Array:
    """Conditional integration of ``increment`` (error * dt) into ``state``.

    Frozen where ``ki == 0`` or ``wound_up`` (the loop output saturated in the direction the
    error pushes); clamped at ``+-limit / ki`` (as PIDController.compute).
    """
    active = (ki > 0.0) & ~wound_up
    if not active.any():
        return state
    i_lim = limit / np.where(ki > 0.0, ki, 1.0)
    return np.where(active, clip(state + increment, -i_lim, i_lim), state)


class BatchLQR(RowBatch):
    """``u = clip(-K (s - s_ref), +-limit)`` per row (see :mod:`balancebot_control.lqr`)."""

    name = 'lqr'

    def __init__(self, controllers: Sequence[LQRController]) -> None:
        self.gain = np.array([c._k for c in controllers], dtype=float).T.copy()     # (4, B)
        self.limit = np.array([_limit(c.torque_limit_nm) for c in controllers])
        self._row_arrays = ('limit', 'gain')

    def compute(self, t_s: Array, obs: Array, x_ref: Array, theta_ref: Array) -> Array:
        """Torques (B,), N*m; ``t_s`` unused."""
        _, o, x_ref, theta_ref = self._check_inputs(t_s, obs, x_ref, theta_ref)
        k0, k1, k2, k3 = self.gain
        u = -(k0 * (o[:, 0] - x_ref) + k1 * o[:, 1] + k2 * (o[:, 2] - theta_ref)
              + k3 * o[:, 3])
        return clip(u, -self.limit, self.limit)


class BatchPID(RowBatch):
    """Cascaded PID per row with conditional integration (see :mod:`balancebot_control.pid`)."""

    name = 'pid'

    def __init__(self, controllers: Sequence[PIDController]) -> None:
        def rows(attr: str) -> Array:
            return np.array([float(getattr(c, attr)) for c in controllers])

        for attr in ('kp_theta', 'ki_theta', 'kd_theta', 'kp_x', 'ki_x', 'kd_x',
                     'theta_sp_max_rad', 'integral_limit_nm', 'sample_time_s'):
            setattr(self, attr, rows(attr))
        self.torque_limit = np.array([_limit(c.torque_limit_nm) for c in controllers])
        self.i_theta = rows('_i_theta')
        self.i_x = rows('_i_x')
        self.theta_sp = rows('_theta_sp')
        self.last_t = np.array([math.nan if c._last_t is None else float(c._last_t)
                                for c in controllers])
        # integral clamps (only used where the gain is > 0, as in the scalar path)
        self._row_arrays = ('kp_theta', 'ki_theta', 'kd_theta', 'kp_x', 'ki_x', 'kd_x',
                            'theta_sp_max_rad', 'integral_limit_nm', 'sample_time_s',
                            'torque_limit', 'i_theta', 'i_x', 'theta_sp', 'last_t')

    def compute(self, t_s: Array, obs: Array, x_ref: Array, theta_ref: Array) -> Array:
        """Torques (B,), N*m; ``t_s`` (B,) sets each row's integration step."""
        t, o, x_ref, theta_ref = self._check_inputs(t_s, obs, x_ref, theta_ref)
        ts = self.sample_time_s
        dt = np.where(np.isnan(self.last_t), ts, t - self.last_t)
        dt = np.where(dt > 0.0, dt, ts)
        self.last_t = t.copy()
        # outer loop: position/velocity -> tilt set point
        e_x = o[:, 0] - x_ref
        outer = self.kp_x * e_x + self.ki_x * self.i_x + self.kd_x * o[:, 1]
        lim_sp = self.theta_sp_max_rad
        outer_sat = clip(outer, -lim_sp, lim_sp)
        self.i_x = _integrate(self.i_x, e_x * dt, (outer != outer_sat) & (e_x * outer > 0.0),
                              ki=self.ki_x, limit=lim_sp)
        theta_sp = theta_ref - outer_sat
        self.theta_sp = theta_sp
        # inner loop: tilt -> torque
        e_th = o[:, 2] - theta_sp
        u = self.kp_theta * e_th + self.ki_theta * self.i_theta + self.kd_theta * o[:, 3]
        u_sat = clip(u, -self.torque_limit, self.torque_limit)
        self.i_theta = _integrate(self.i_theta, e_th * dt, (u != u_sat) & (e_th * u > 0.0),
                                  ki=self.ki_theta, limit=self.integral_limit_nm)
        return u_sat

    def telemetry(self) -> dict[str, Array]:
        """``PIDController.telemetry`` keys -> (B,) values (copies)."""
        return {'theta_sp_rad': self.theta_sp.copy(), 'i_theta_rads': self.i_theta.copy(),
                'i_x_ms': self.i_x.copy()}
