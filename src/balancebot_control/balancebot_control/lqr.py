"""Discrete LQR designed on the ZOH model of the linearized plant (classical baseline).

The plant is linearized at the upright equilibrium (``dynamics.linearize``, eq 3) and discretized
with a zero-order hold at the scenario's sample time (``dynamics.discretize_zoh``, eq 17). The gain
minimizes ``sum_k s_k^T Q s_k + R u_k^2`` on that model::

    P = solve_discrete_are(Ad, Bd, Q, R)
    K = (R + Bd^T P Bd)^-1 Bd^T P Ad          u_k = -K (s_k - s_ref)

with ``s_ref = [x_ref, x_dot_ref, theta_ref, 0]`` (``x_dot_ref`` = ``Reference.x_dot_mps``, 0
unless the robot is driven: docs/metrics.md, "Driving"). The command is clipped to the
scenario's torque limit (the actuator would clip it anyway; clipping here makes the commanded and
applied torques agree).

Default weights: the output of the fair tuning procedure (``python -m balancebot_tuner.fair``,
docs/tuning.md: the same MJaya search, objective, training set and budget as every other
controller), read from ``data/fair_defaults.yaml`` (:func:`fair_defaults`), which records the
command, budget, training set, date and commit that produced them. The hand-set weights used
before (Bryson-style) were ``Q = diag(100, 4, 365, 1)``, ``R = 1``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from balancebot_control.interfaces import ControllerError, Observation, Reference

FAIR_DEFAULTS_FILE = Path(__file__).resolve().parent / 'data' / 'fair_defaults.yaml'
LQR_WEIGHT_NAMES = ('q_x', 'q_x_dot', 'q_theta', 'q_theta_dot', 'r')


def fair_defaults(controller: str, path: Path | str = FAIR_DEFAULTS_FILE) -> dict[str, float]:
    """Tuned values of ``controller`` in the fair-tuning defaults file (``controllers.<name>``).

    Raises :class:`ControllerError` naming the file when it or the section is missing.
    """
    import yaml

    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text(encoding='utf-8'))
        values = data['controllers'][controller]['values']
        return {str(k): float(v) for k, v in values.items()}
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
        msg = (f'{p}: no fair-tuned defaults for {controller!r} ({exc}); regenerate with '
               'python -m balancebot_tuner.fair (docs/tuning.md)')
        raise ControllerError(msg) from None


_LQR = fair_defaults('lqr')
DEFAULT_Q: tuple[float, float, float, float] = (
    _LQR['q_x'], _LQR['q_x_dot'], _LQR['q_theta'], _LQR['q_theta_dot'])
DEFAULT_R: float = _LQR['r']


def dlqr(Ad: ArrayLike, Bd: ArrayLike, Q: ArrayLike,
         R: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Discrete LQR: ``(K, P)`` with ``K = (R + B^T P B)^-1 B^T P A`` and ``P`` from the DARE."""
    Ad = np.asarray(Ad, dtype=float)
    Bd = np.asarray(Bd, dtype=float)
    Q = np.asarray(Q, dtype=float)
    R = np.atleast_2d(np.asarray(R, dtype=float))
    P = scipy.linalg.solve_discrete_are(Ad, Bd, Q, R)
    K = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
    return K, P


@functools.lru_cache(maxsize=64)
def _cached_gain(plant: Any, sample_time_s: float, q: tuple[float, ...],
                 r: float) -> tuple[float, ...]:
    """The DARE solution is cached: episodes rebuild the controller, the design stays the same."""
    from balancebot_sim.dynamics import discretize_zoh, linearize

    A, B = linearize(plant)
    Ad, Bd = discretize_zoh(A, B, sample_time_s)
    try:
        K, _ = dlqr(Ad, Bd, np.diag(q), r)
    except (np.linalg.LinAlgError, ValueError) as exc:
        msg = f'lqr design failed for q={q}, r={r}: {exc}'
        raise ControllerError(msg) from None
    return tuple(float(v) for v in K.ravel())


def design_lqr(scenario: Any, q: Sequence[float] = DEFAULT_Q,
               r: float = DEFAULT_R) -> NDArray[np.float64]:
    """Gain row ``K`` (4,) for ``scenario.plant`` at ``scenario.sample_time_s`` (module doc)."""
    q_arr = np.asarray(q, dtype=float)
    if q_arr.shape != (4,) or not np.all(np.isfinite(q_arr)) or np.any(q_arr < 0.0):
        msg = f'lqr option q must be 4 finite values >= 0 (x, x_dot, theta, theta_dot), got {q!r}'
        raise ControllerError(msg)
    r = float(r)
    if not math.isfinite(r) or r <= 0.0:
        msg = f'lqr option r must be finite and > 0, got {r!r}'
        raise ControllerError(msg)
    key = tuple(float(v) for v in q_arr)
    return np.array(_cached_gain(scenario.plant, float(scenario.sample_time_s), key, r))


class LQRController:
    """State feedback ``u = -K (s - s_ref)`` on the estimated state, clipped to the limit."""

    name = 'lqr'

    def __init__(self, gain: ArrayLike, torque_limit_nm: float | None) -> None:
        k = np.asarray(gain, dtype=float).ravel()
        if k.shape != (4,) or not np.all(np.isfinite(k)):
            msg = f'lqr option gain must be 4 finite values, got {gain!r}'
            raise ControllerError(msg)
        if torque_limit_nm is not None and not float(torque_limit_nm) > 0.0:
            msg = f'lqr torque_limit_nm must be > 0 or None, got {torque_limit_nm!r}'
            raise ControllerError(msg)
        self.gain = k
        self._k = tuple(float(v) for v in k)
        self.torque_limit_nm = None if torque_limit_nm is None else float(torque_limit_nm)

    def reset(self, rng: np.random.Generator | None = None) -> None:
        """Stateless: nothing to restore (``rng`` unused)."""
        del rng

    def compute(self, obs: Observation, ref: Reference) -> float:
        """Torque command, N*m."""
        k0, k1, k2, k3 = self._k
        u = -(k0 * (obs.x_m - ref.x_m) + k1 * (obs.x_dot_mps - ref.x_dot_mps)
              + k2 * (obs.theta_rad - ref.theta_rad) + k3 * obs.theta_dot_radps)
        lim = self.torque_limit_nm
        if lim is not None:
            u = min(max(u, -lim), lim)
        return u


def make_lqr_controller(scenario: Any, q: Sequence[float] = DEFAULT_Q, r: float = DEFAULT_R,
                        gain: Sequence[float] | None = None,
                        saturate: bool = True) -> LQRController:
    """Registry factory: LQR for ``scenario`` (``gain`` overrides the design; see module doc)."""
    k = design_lqr(scenario, q, r) if gain is None else np.asarray(gain, dtype=float)
    limit = scenario.actuator.torque_limit_nm if saturate else None
    return LQRController(k, limit)
