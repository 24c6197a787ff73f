"""Cascaded PID balancing controller (classical baseline).

Outer loop (position/velocity -> tilt set point, rad)::

    e_x      = x - x_ref
    e_v      = x_dot - x_dot_ref    (x_dot_ref = Reference.x_dot_mps, 0 unless driven)
    theta_sp = theta_ref - clip(kp_x e_x + ki_x I_x + kd_x e_v, -theta_sp_max, theta_sp_max)

Inner loop (tilt -> torque, N*m)::

    e_th = theta - theta_sp
    u    = clip(kp_theta e_th + ki_theta I_th + kd_theta theta_dot, -u_max, u_max)

Signs (docs/architecture.md): a forward lean (theta > 0) needs a forward torque, so all gains are
positive. To return from ``x > 0`` the robot must first lean back, so the outer loop asks for a
negative tilt (the non-minimum-phase wheel response). Derivatives act on the measured rates (no
derivative kick). Anti-windup: conditional integration (an integrator is frozen while its loop's
output is saturated in the direction its error pushes) plus a hard clamp of each integral term.
The default gains kp_theta, kd_theta, kp_x, kd_x are the output of the fair tuning procedure
(``python -m balancebot_tuner.fair``, docs/tuning.md), read from ``data/fair_defaults.yaml``;
the integral gains are not searched and stay 0. The hand-tuned gains used before were
kp_theta 16, kd_theta 1.6, kp_x 0.35, kd_x 0.40.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from balancebot_control.interfaces import ControllerError, Observation, Reference
from balancebot_control.lqr import fair_defaults

_PID = fair_defaults('pid')
DEFAULT_GAINS: dict[str, float] = {
    'kp_theta': _PID['kp_theta'],   # N*m/rad
    'ki_theta': 0.0,                # N*m/(rad*s)
    'kd_theta': _PID['kd_theta'],   # N*m*s/rad
    'kp_x': _PID['kp_x'],           # rad/m
    'ki_x': 0.0,                    # rad/(m*s)
    'kd_x': _PID['kd_x'],           # rad*s/m
}


class PIDController:
    """Cascaded PID (module doc). ``torque_limit_nm`` clips the command (None: no clip)."""

    name = 'pid'

    def __init__(self, gains: dict[str, float], *, theta_sp_max_rad: float,
                 torque_limit_nm: float | None, integral_limit_nm: float,
                 sample_time_s: float) -> None:
        unknown = sorted(set(gains) - set(DEFAULT_GAINS))
        if unknown:
            msg = (f'unknown pid option {unknown[0]!r}; options: {", ".join(DEFAULT_GAINS)}, '
                   'theta_sp_max_deg, integral_limit_nm, saturate')
            raise ControllerError(msg)
        values = {**DEFAULT_GAINS, **gains, 'theta_sp_max_rad': theta_sp_max_rad,
                  'integral_limit_nm': integral_limit_nm, 'sample_time_s': sample_time_s}
        checked: dict[str, float] = {}
        for key, raw in values.items():
            try:
                value = float(raw)
            except (TypeError, ValueError):
                value = math.nan
            if not math.isfinite(value) or value < 0.0:
                msg = f'pid option {key} must be finite and >= 0, got {raw!r}'
                raise ControllerError(msg)
            checked[key] = value
        if not checked['sample_time_s'] > 0.0:
            msg = f'pid sample_time_s must be > 0, got {sample_time_s!r}'
            raise ControllerError(msg)
        if torque_limit_nm is not None and not float(torque_limit_nm) > 0.0:
            msg = f'pid torque_limit_nm must be > 0 or None, got {torque_limit_nm!r}'
            raise ControllerError(msg)
        self.kp_theta = checked['kp_theta']
        self.ki_theta = checked['ki_theta']
        self.kd_theta = checked['kd_theta']
        self.kp_x = checked['kp_x']
        self.ki_x = checked['ki_x']
        self.kd_x = checked['kd_x']
        self.theta_sp_max_rad = checked['theta_sp_max_rad']
        self.torque_limit_nm = None if torque_limit_nm is None else float(torque_limit_nm)
        self.integral_limit_nm = checked['integral_limit_nm']
        self.sample_time_s = checked['sample_time_s']
        self.reset()

    def reset(self, rng: np.random.Generator | None = None) -> None:
        """Zero the integrators (``rng`` unused)."""
        del rng
        self._i_theta = 0.0   # integral of e_th, rad*s
        self._i_x = 0.0       # integral of e_x, m*s
        self._last_t: float | None = None
        self._theta_sp = 0.0

    def _dt(self, t: float) -> float:
        dt = self.sample_time_s if self._last_t is None else t - self._last_t
        self._last_t = t
        return dt if dt > 0.0 else self.sample_time_s

    def compute(self, obs: Observation, ref: Reference) -> float:
        """Torque command, N*m."""
        dt = self._dt(obs.t_s)
        # Outer loop: position/velocity -> tilt set point.
        e_x = obs.x_m - ref.x_m
        outer = (self.kp_x * e_x + self.ki_x * self._i_x
                 + self.kd_x * (obs.x_dot_mps - ref.x_dot_mps))
        lim_sp = self.theta_sp_max_rad
        outer_sat = min(max(outer, -lim_sp), lim_sp)
        if self.ki_x > 0.0 and not (outer != outer_sat and e_x * outer > 0.0):
            self._i_x += e_x * dt
            i_lim = lim_sp / self.ki_x
            self._i_x = min(max(self._i_x, -i_lim), i_lim)
        theta_sp = ref.theta_rad - outer_sat
        self._theta_sp = theta_sp
        # Inner loop: tilt -> torque.
        e_th = obs.theta_rad - theta_sp
        u = (self.kp_theta * e_th + self.ki_theta * self._i_theta
             + self.kd_theta * obs.theta_dot_radps)
        lim = self.torque_limit_nm
        u_sat = u if lim is None else min(max(u, -lim), lim)
        if self.ki_theta > 0.0 and not (u != u_sat and e_th * u > 0.0):
            self._i_theta += e_th * dt
            i_lim = self.integral_limit_nm / self.ki_theta
            self._i_theta = min(max(self._i_theta, -i_lim), i_lim)
        return u_sat

    def telemetry(self) -> dict[str, float]:
        """Tilt set point (rad) and the two integral states."""
        return {'theta_sp_rad': self._theta_sp, 'i_theta_rads': self._i_theta,
                'i_x_ms': self._i_x}


def make_pid_controller(scenario: Any, *, theta_sp_max_deg: float = 10.0,
                        integral_limit_nm: float = 0.5, saturate: bool = True,
                        **gains: float) -> PIDController:
    """Registry factory: cascaded PID; ``gains`` override :data:`DEFAULT_GAINS`."""
    limit = scenario.actuator.torque_limit_nm if saturate else None
    return PIDController(dict(gains), theta_sp_max_rad=math.radians(float(theta_sp_max_deg)),
                         torque_limit_nm=limit, integral_limit_nm=integral_limit_nm,
                         sample_time_s=scenario.sample_time_s)
