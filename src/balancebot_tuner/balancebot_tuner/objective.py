"""Tuning objective J(eta) of eq (15): weighted absolute tracking errors, effort, post-disturbance.

    J = sum_{k=0}^{N-1} q_theta |e_theta,k| + q_x |e_x,k| + r_u |u_k| + q_d |e_theta,k| 1[k >= k_d]

Units (SI, as everywhere in the project): e_theta in rad, e_x in m, u in N*m; J is a plain sum over
the N = scenario.steps control periods (not multiplied by Ts), so it is dimensionless with weights
in 1/rad, 1/m, 1/(N*m). Errors follow eq (18): e = ref - true state (the simulator's true state,
not the estimate). u_k is the controller's command (before the actuator saturation) by default.

Falls: the episode stops at the fall; every missing sample k in [n_valid, N) costs the per-sample
maximum ``fall_sample_cost`` (tilt error at the fall limit, x error ``fall_x_m``, full torque,
and the q_d term), plus a fixed ``fall_offset``. The penalty is finite and grows linearly with the
time left; non-finite samples count as a fall at the first one, so J is never NaN or inf.

:func:`evaluate_candidate` averages J over M noise seeds (and optionally several scenarios).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from balancebot_tuner.mjaya import ETA_NAMES


class ObjectiveError(ValueError):
    """An objective weight or trajectory array is invalid; the message names it."""


@dataclass(frozen=True)
class ObjectiveWeights:
    """Weights of eq (15) (per sample; 1/rad, 1/m, 1/(N*m), 1/rad) and the fall penalty.

    disturbance_time_s : start of the post-disturbance term (k_d = round(t / Ts)); None uses the
        scenario's first disturbance, and no q_d term when it has none.
    fall_x_m : x error (m) charged per missing sample after a fall.
    fall_offset : fixed cost added to any fall.
    effort : 'command' (controller output) or 'applied' (after the actuator model).
    """

    q_theta: float = 1.0
    q_x: float = 0.2
    r_u: float = 0.01
    q_d: float = 1.0
    disturbance_time_s: float | None = None
    fall_x_m: float = 1.0
    fall_offset: float = 100.0
    effort: str = 'command'

    def __post_init__(self) -> None:
        """Validate the weights."""
        for key in ('q_theta', 'q_x', 'r_u', 'q_d', 'fall_x_m', 'fall_offset'):
            value = getattr(self, key)
            if not (math.isfinite(value) and value >= 0.0):
                msg = f'objective weight {key} must be finite and >= 0, got {value}'
                raise ObjectiveError(msg)
        if self.effort not in ('command', 'applied'):
            msg = f"objective effort must be 'command' or 'applied', got {self.effort!r}"
            raise ObjectiveError(msg)
        if self.disturbance_time_s is not None and not self.disturbance_time_s >= 0.0:
            msg = f'objective disturbance_time_s must be >= 0, got {self.disturbance_time_s}'
            raise ObjectiveError(msg)

    def as_dict(self) -> dict[str, Any]:
        """Plain dict (for checkpoints and reports)."""
        return dict(self.__dict__)


@dataclass(frozen=True)
class EpisodeSpec:
    """What J needs to know about the episode besides the arrays."""

    steps: int
    sample_time_s: float
    x_ref_m: float = 0.0
    theta_ref_rad: float = 0.0
    disturbance_time_s: float | None = None
    fall_limit_rad: float = math.radians(45.0)
    torque_limit_nm: float = 2.0

    @classmethod
    def from_scenario(cls, scenario: Any) -> EpisodeSpec:
        """Read the fields from a balancebot_sim Scenario."""
        dist = sorted(d.t_s for d in scenario.disturbances)
        return cls(steps=int(scenario.steps), sample_time_s=float(scenario.sample_time_s),
                   x_ref_m=float(scenario.x_ref_m),
                   theta_ref_rad=math.radians(float(scenario.theta_ref_deg)),
                   disturbance_time_s=dist[0] if dist else None,
                   fall_limit_rad=math.radians(float(scenario.fall_limit_deg)),
                   torque_limit_nm=float(scenario.actuator.torque_limit_nm))


def fall_sample_cost(spec: EpisodeSpec, weights: ObjectiveWeights) -> float:
    """Cost charged per sample lost to a fall (the per-sample maximum, post-disturbance incl.)."""
    return (weights.q_theta * spec.fall_limit_rad + weights.q_x * weights.fall_x_m
            + weights.r_u * spec.torque_limit_nm + weights.q_d * spec.fall_limit_rad)


def cost_from_arrays(state: ArrayLike, torque_nm: ArrayLike, spec: EpisodeSpec,
                     weights: ObjectiveWeights | None = None) -> float:
    """J of eq (15) from the true states (n, 4) and torques (n,) of one episode (see module doc).

    Samples beyond ``spec.steps`` are ignored; fewer than ``spec.steps`` valid samples (fall,
    or non-finite values) are charged :func:`fall_sample_cost` each plus ``fall_offset``.
    """
    w = weights if weights is not None else ObjectiveWeights()
    s = np.asarray(state, dtype=float)
    u = np.asarray(torque_nm, dtype=float).reshape(-1)
    if s.ndim != 2 or s.shape[1] != 4:
        msg = f'state: expected shape (n, 4) [x, x_dot, theta, theta_dot], got {s.shape}'
        raise ObjectiveError(msg)
    n = min(s.shape[0], u.shape[0], spec.steps)
    s, u = s[:n], u[:n]
    bad = ~(np.all(np.isfinite(s), axis=1) & np.isfinite(u))
    if bad.any():
        n = int(np.argmax(bad))
        s, u = s[:n], u[:n]
    e_theta = np.abs(spec.theta_ref_rad - s[:, 2])
    e_x = np.abs(spec.x_ref_m - s[:, 0])
    t_d = w.disturbance_time_s if w.disturbance_time_s is not None else spec.disturbance_time_s
    k_d = spec.steps if t_d is None else round(t_d / spec.sample_time_s)
    j = float(w.q_theta * e_theta.sum() + w.q_x * e_x.sum() + w.r_u * np.abs(u).sum()
              + w.q_d * e_theta[k_d:].sum())
    missing = spec.steps - n
    if missing > 0:
        j += w.fall_offset + missing * fall_sample_cost(spec, w)
    return j


def trajectory_cost(traj: Any, weights: ObjectiveWeights | None = None,
                    spec: EpisodeSpec | None = None) -> float:
    """J of eq (15) for a balancebot_tuner.episode Trajectory (uses ``traj.scenario``)."""
    w = weights if weights is not None else ObjectiveWeights()
    sp = spec if spec is not None else EpisodeSpec.from_scenario(traj.scenario)
    torque = np.asarray(traj.torque_cmd_nm if w.effort == 'command'
                        else traj.torque_applied_nm, dtype=float).reshape(-1)
    state = np.asarray(traj.state, dtype=float)
    fallen = bool(traj.fallen)
    fall_time = getattr(traj, 'fall_time_s', None)
    if fallen and fall_time is not None and math.isfinite(fall_time):
        # Keep samples 0..k_fall (the first sample beyond the limit) even if the runner went on.
        n_keep = math.floor(float(fall_time) / sp.sample_time_s + 1e-9) + 1
        state, torque = state[:n_keep], torque[:n_keep]
    j = cost_from_arrays(state, torque, sp, w)
    if fallen and min(state.shape[0], torque.shape[0]) >= sp.steps:
        j += w.fall_offset  # fell on the very last sample: still a fall
    return j


def eta_options(eta: ArrayLike) -> dict[str, float]:
    """Controller options {eta_w, eta_c, eta_sigma} from a (3,) vector."""
    arr = np.asarray(eta, dtype=float).reshape(-1)
    if arr.shape != (len(ETA_NAMES),):
        msg = f'eta: expected {len(ETA_NAMES)} values {ETA_NAMES}, got shape {arr.shape}'
        raise ObjectiveError(msg)
    return {name: float(v) for name, v in zip(ETA_NAMES, arr, strict=True)}


class _NoTelemetry:
    """Controller proxy without ``telemetry()``: the runner then skips recording it.

    Recording the learning parameters every step costs ~30 % of a DFLC episode (bench/episodes.py)
    and J does not use them; compute/reset are the wrapped controller's own bound methods, so the
    trajectory is bit-identical (tested).
    """

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.name = inner.name
        self.compute = inner.compute
        self.reset = inner.reset


def episode_cost(scenario: Any, controller: str, seed: int, eta: ArrayLike | None, *,
                 weights: ObjectiveWeights | None = None,
                 controller_options: dict[str, Any] | None = None,
                 runner: Callable[..., Any] | None = None,
                 plant_scenario: Any | None = None) -> float:
    """Run one episode (``balancebot_tuner.episode.run_episode`` by default) and return its J.

    ``eta=None`` keeps the controller's own default learning rates. With the default runner the
    controller is built here exactly as the runner would (registry, scenario with ``seed``) and
    run without telemetry recording; ``plant_scenario`` is the true plant simulated (default
    runner only; None: ``scenario``).
    """
    options = dict(controller_options or {})
    if eta is not None:
        options.update(eta_options(eta))
    if runner is None:
        import dataclasses

        from balancebot_control.registry import make_controller

        from balancebot_tuner.episode import run_episode

        seeded = dataclasses.replace(scenario, seed=int(seed))
        ctrl = _NoTelemetry(make_controller(controller, seeded, **options))
        traj = run_episode(seeded, ctrl, seed=int(seed), plant_scenario=plant_scenario)
    else:
        if plant_scenario is not None:
            msg = 'episode_cost: plant_scenario needs the default runner'
            raise ObjectiveError(msg)
        traj = runner(scenario, controller, seed=int(seed), controller_options=options)
    return trajectory_cost(traj, weights)


def evaluate_candidate(eta: ArrayLike | None, scenarios: Sequence[Any], seeds: Sequence[int],
                       *, controller: str = 'dflc', weights: ObjectiveWeights | None = None,
                       controller_options: dict[str, Any] | None = None,
                       runner: Callable[..., Any] | None = None
                       ) -> tuple[float, NDArray[np.float64]]:
    """Mean J over scenarios x seeds (serial) and the per-episode costs (S, M)."""
    if not scenarios or not seeds:
        msg = (f'evaluate_candidate: need >= 1 scenario and seed, got {len(scenarios)} '
               f'scenarios, {len(seeds)} seeds')
        raise ObjectiveError(msg)
    costs = np.array([[episode_cost(sc, controller, seed, eta, weights=weights,
                                    controller_options=controller_options, runner=runner)
                       for seed in seeds] for sc in scenarios])
    return float(costs.mean()), costs
