"""Batched episode runner: many episodes stepped together, same trajectories as ``run_episode``.

:func:`run_batch` takes a list of :class:`EpisodeJob` (design scenario, true plant scenario,
controller name and options, seed; any mix) and returns one
:class:`~balancebot_tuner.episode.Trajectory` per job, in order, equal row by row to
``run_episode(job.scenario, job.controller, job.seed, job.controller_options,
job.estimator_options, plant_scenario=job.plant_scenario)`` to floating-point rounding (tested to
1e-9 for every registry controller, with falls, mixed scenarios and mismatch).

How: the jobs are grouped by controller name (and tilt filter type) and cut into batches of
at most ``max_batch`` episodes; a batch runs :class:`balancebot_sim.batch.BatchSimulator`
(true plants), :class:`balancebot_control.batch_estimation.BatchStateEstimator` and the
controllers as ``(B,)`` arrays through the common timeline of the scalar runner. The
controllers are built and reset exactly as the scalar runner builds them (registry, DESIGN
scenario with the seed, ``controller_rng(seed)``) and handed to
``balancebot_control.batch_control.make_batch_controller``; a type without a batched
implementation runs through :class:`LoopBatchController` (each scalar ``compute`` in turn, so
still exact). Episodes that fall or reach their horizon are finalized (fall row kept, exactly as
the scalar runner) and dropped from the batch (compaction). Jobs whose estimator cannot be
batched (``accel_compensation``) and jobs whose scenario drives (a ``drive`` profile: the batched
plant has no yaw) run through ``run_episode``.

Not recorded (the scalar runner records them): ``controller_time_us`` (NaN: per-step compute
time is measured by the scalar path, the figure compared with the paper), controller telemetry
and sensor measurements.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from balancebot_control.batch_estimation import BatchStateEstimator, batchable
from balancebot_control.estimation import StateEstimator
from balancebot_control.interfaces import Controller, Observation, Reference
from balancebot_control.registry import make_controller
from balancebot_sim.batch import BatchSimulator
from numpy.typing import NDArray

from balancebot_tuner.episode import (
    EpisodeError,
    Trajectory,
    _check_seed,
    controller_rng,
    run_episode,
    scenario_drives,
    with_seed,
)

DEFAULT_MAX_BATCH = 512


@dataclass(frozen=True)
class EpisodeJob:
    """One episode: DESIGN ``scenario`` (controller, estimator, set points), TRUE plant.

    ``plant_scenario`` None simulates ``scenario`` itself; ``seed`` None uses
    ``scenario.seed`` (episode.py module doc for both).
    """

    scenario: Any
    controller: str
    seed: int | None = None
    controller_options: Mapping[str, Any] | None = None
    plant_scenario: Any | None = None
    estimator_options: Mapping[str, Any] | None = None


def as_job(job: EpisodeJob | Sequence[Any]) -> EpisodeJob:
    """An :class:`EpisodeJob`, or a tuple ``(design, true, controller, options, seed)``."""
    if isinstance(job, EpisodeJob):
        return job
    if isinstance(job, Sequence) and len(job) == 5:
        design, true, controller, options, seed = job
        return EpisodeJob(design, controller, seed, options, true)
    msg = ('episode job must be an EpisodeJob or a tuple (design scenario, true scenario, '
           f'controller, controller_options, seed), got {job!r}')
    raise EpisodeError(msg)


class LoopBatchController:
    """The BatchController protocol over scalar controllers (their own ``compute`` per row)."""

    def __init__(self, controllers: Sequence[Controller]) -> None:
        self.controllers = list(controllers)
        self.name = str(getattr(self.controllers[0], 'name', 'controller'))

    @property
    def size(self) -> int:
        """Number of rows."""
        return len(self.controllers)

    def compute(self, t_s: NDArray[np.float64], obs: NDArray[np.float64],
                x_ref: NDArray[np.float64], theta_ref: NDArray[np.float64],
                ) -> NDArray[np.float64]:
        """Each row's scalar ``compute(Observation, Reference)``, N*m (B,)."""
        rows = zip(self.controllers, t_s.tolist(), obs.tolist(), x_ref.tolist(),
                   theta_ref.tolist(), strict=True)
        return np.array([float(c.compute(Observation(t, *o), Reference(xr, tr)))
                         for c, t, o, xr, tr in rows])

    def keep(self, index: NDArray[np.intp]) -> None:
        """Keep only rows ``index`` (in that order)."""
        self.controllers = [self.controllers[i] for i in np.asarray(index).tolist()]


@dataclass
class _Prepared:
    """A job with its design/true scenarios (seeded), controller and estimator built."""

    index: int
    design: Any
    plant: Any
    seed: int
    controller: Controller
    estimator: StateEstimator


def _prepare(i: int, job: EpisodeJob) -> _Prepared:
    seed = _check_seed(job.scenario.seed if job.seed is None else job.seed)
    design = with_seed(job.scenario, seed)
    plant = design if job.plant_scenario is None else with_seed(job.plant_scenario, seed)
    ctrl = make_controller(job.controller, design, **dict(job.controller_options or {}))
    ctrl.reset(controller_rng(seed))
    estimator = StateEstimator(design, **dict(job.estimator_options or {}))
    return _Prepared(i, design, plant, seed, ctrl, estimator)


def _batch_controller(controllers: Sequence[Controller]) -> Any:
    try:
        from balancebot_control.batch_control import make_batch_controller
    except ImportError:  # pragma: no cover - batch_control not in this checkout
        return LoopBatchController(controllers)
    batch = make_batch_controller(controllers)
    return LoopBatchController(controllers) if batch is None else batch


def _run_group(group: Sequence[_Prepared]) -> list[Trajectory]:
    """One batch through the scalar runner's timeline (episode.py); trajectories in order."""
    n_rows = len(group)
    sim = BatchSimulator([g.plant for g in group], [g.seed for g in group])
    est = BatchStateEstimator([g.estimator for g in group])
    ctrl = _batch_controller([g.controller for g in group])
    x_ref = np.array([g.design.x_ref_m for g in group])
    theta_ref = np.array([math.radians(g.design.theta_ref_deg) for g in group])
    ts = np.array([g.plant.sample_time_s for g in group])
    n_max = int(sim.steps.max()) + 1
    rec_x, rec_v, rec_th, rec_w, rec_bias, u_cmd, u_app = (
        np.zeros((n_max, n_rows)) for _ in range(7))
    rec_est = np.zeros((n_max, n_rows, 4))
    finished: list[tuple[int, int, bool, float, tuple[float, ...]]] = []
    pos = np.arange(n_rows)
    whole = True                                    # no row dropped yet: plain slices
    live = slice(None)
    sample = sim.sample
    next_end = int(sim.steps.min())
    n = 0
    while True:
        obs = est.update(sample)
        where = live if whole else pos
        rec_x[n, where] = sim.x
        rec_v[n, where] = sim.x_dot
        rec_th[n, where] = sim.theta
        rec_w[n, where] = sim.theta_dot
        rec_est[n, where] = obs
        rec_bias[n, where] = est.bias
        fallen = sim.fallen
        if n >= next_end or fallen.any():
            done = fallen | (sim.steps <= n)
            for b in np.flatnonzero(done).tolist():
                finished.append((int(pos[b]), n + 1 if fallen[b] else n, bool(fallen[b]),
                                 float(sim.fall_time_s[b]),
                                 (sim.x[b], sim.x_dot[b], sim.theta[b], sim.theta_dot[b])))
            keep = np.flatnonzero(~done)
            if keep.size == 0:
                break
            sim.keep(keep)
            est.keep(keep)
            ctrl.keep(keep)
            pos, x_ref, theta_ref = pos[keep], x_ref[keep], theta_ref[keep]
            obs = obs[keep]
            sample = sim.sample
            next_end = int(sim.steps.min())
            whole = False
        u = np.asarray(ctrl.compute(sample.t_s, obs, x_ref, theta_ref), dtype=float)
        if not np.isfinite(u).all():
            b = int(np.flatnonzero(~np.isfinite(u))[0])
            msg = (f'controller {ctrl.name!r} returned a non-finite torque {u[b]!r} at '
                   f't={sample.t_s[b]:.3f} s (seed {group[int(pos[b])].seed})')
            raise EpisodeError(msg)
        where = live if whole else pos
        u_cmd[n, where] = u
        sample = sim.step(u)
        u_app[n, where] = sim.applied_torque_nm
        n += 1
    return _trajectories(group, finished, ts, (rec_x, rec_v, rec_th, rec_w), rec_est, rec_bias,
                         u_cmd, u_app)


def _trajectories(group: Sequence[_Prepared],  # noqa: PLR0917
                  finished: Sequence[tuple[int, int, bool, float, tuple[float, ...]]],
                  ts: NDArray[np.float64], rec_state: tuple[NDArray[np.float64], ...],
                  rec_est: NDArray[np.float64], rec_bias: NDArray[np.float64],
                  u_cmd: NDArray[np.float64], u_app: NDArray[np.float64]) -> list[Trajectory]:
    """Trajectories of a finished batch from its time-major records (chunk order)."""
    state = np.ascontiguousarray(np.stack(rec_state, axis=-1).transpose(1, 0, 2))
    est = np.ascontiguousarray(rec_est.transpose(1, 0, 2))
    bias, cmd, app = (np.ascontiguousarray(a.T) for a in (rec_bias, u_cmd, u_app))
    out: list[Trajectory | None] = [None] * len(group)
    for p, rows, fallen, fall_time, final in finished:
        g = group[p]
        out[p] = Trajectory(
            scenario=g.plant,
            controller_name=str(getattr(g.controller, 'name', type(g.controller).__name__)),
            seed=g.seed, t_s=np.arange(rows) * ts[p], state=state[p, :rows].copy(),
            estimate=est[p, :rows].copy(), torque_cmd_nm=cmd[p, :rows].copy(),
            torque_applied_nm=app[p, :rows].copy(), fallen=fallen,
            fall_time_s=fall_time if fallen else None,
            controller_time_us=np.full(rows, math.nan), final_state=np.array(final),
            gyro_bias_est_radps=bias[p, :rows].copy(), design_scenario=g.design)
    return [t for t in out if t is not None]


def run_batch(jobs: Sequence[EpisodeJob | Sequence[Any]], *,
              max_batch: int = DEFAULT_MAX_BATCH) -> list[Trajectory]:
    """Run every job (module doc); trajectories in the order of ``jobs``."""
    if max_batch < 1:
        msg = f'max_batch must be >= 1, got {max_batch!r}'
        raise EpisodeError(msg)
    parsed = [as_job(j) for j in jobs]
    results: list[Trajectory | None] = [None] * len(parsed)
    groups: dict[tuple[str, str], list[_Prepared]] = {}
    for i, job in enumerate(parsed):
        if not isinstance(job.controller, str):
            msg = f'episode job {i}: controller must be a registry name, got {job.controller!r}'
            raise EpisodeError(msg)
        # Drive scenarios (no yaw in the batched plant) and unbatchable estimators: scalar.
        drives = scenario_drives(job.scenario) or scenario_drives(job.plant_scenario)
        prepared = None if drives else _prepare(i, job)
        if prepared is None or not batchable(prepared.estimator):
            results[i] = run_episode(job.scenario, job.controller, job.seed,
                                     dict(job.controller_options or {}),
                                     dict(job.estimator_options or {}),
                                     plant_scenario=job.plant_scenario)
            continue
        key = (job.controller, type(prepared.estimator.tilt.filter).__name__)
        groups.setdefault(key, []).append(prepared)
    for group in groups.values():
        for start in range(0, len(group), max_batch):
            chunk = group[start:start + max_batch]
            for prep, traj in zip(chunk, _run_group(chunk), strict=True):
                results[prep.index] = traj
    return [r for r in results if r is not None]
