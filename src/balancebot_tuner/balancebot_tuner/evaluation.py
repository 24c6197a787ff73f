"""Parallel evaluation engine: candidates x scenarios x seeds through any futures Executor.

Every episode is a pure function of (scenario, controller, eta, seed): the noise seeds are the
same fixed list for every candidate (common random numbers), so J(eta) is deterministic and the
costs do not depend on the number of workers, the executor, or the completion order (results are
placed by index and averaged in a fixed order). The default executor is a
``ProcessPoolExecutor``; any ``Executor`` can be passed instead, e.g.
``dask.distributed.Client(...).get_executor()``.

Episodes are grouped into chunks (one task per chunk) so that pickling and scheduling cost little
next to the episode itself. With ``engine='batch'`` (default with the default runner) a chunk runs
as one :func:`balancebot_tuner.batch_episode.run_batch` call (its episodes stepped together as
arrays; the same J to 1e-9 as ``engine='scalar'``, tested). ``plant_scenarios`` (one per
scenario) makes the simulated plant differ from the design scenario the controller is built
from (model mismatch, episode.py).

Finished episodes can be reported through ``on_result`` (the tune CLI journals them to disk)
and looked up in ``cache`` (resume without re-running them).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from types import SimpleNamespace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from balancebot_tuner.objective import (
    ObjectiveWeights,
    episode_cost,
    eta_options,
    trajectory_cost,
)


class EvaluationError(ValueError):
    """An engine setting is invalid or an episode failed; the message names it."""


Task = tuple[str, tuple[float, ...] | None, int, int]   # (key, eta or None, scenario idx, seed)
ENGINES = ('batch', 'scalar')
BATCH_CHUNK = 512  # in-process batch engine: episodes per run_batch call (journal granularity)
ResultCallback = Callable[[list[tuple[str, float]]], None]


def episode_key(eta: ArrayLike | None, scenario_index: int, seed: int) -> str:
    """Content key of one episode: exact eta (float hex), scenario index and seed."""
    if eta is None:
        tag = 'default'
    else:
        tag = ','.join(float(v).hex() for v in np.asarray(eta, dtype=float).reshape(-1))
    return f'{tag}|s{scenario_index}|seed{int(seed)}'


def _run_chunk(context: tuple[Any, ...], tasks: list[Task]) -> list[tuple[str, float]]:
    """Worker entry point (module level so process pools can pickle it).

    context = (scenarios, controller, weights, controller_options, runner, engine,
    plant_scenarios).
    """
    scenarios, controller, weights, controller_options, runner, engine, plants = context
    if runner is None and engine == 'batch':
        from balancebot_tuner.batch_episode import EpisodeJob, run_batch

        jobs = []
        for _key, eta, s_idx, seed in tasks:
            options = dict(controller_options)
            if eta is not None:
                options.update(eta_options(eta))
            jobs.append(EpisodeJob(scenarios[s_idx], controller, seed, options,
                                   None if plants is None else plants[s_idx]))
        trajs = run_batch(jobs)
        return [(task[0], trajectory_cost(traj, weights))
                for task, traj in zip(tasks, trajs, strict=True)]
    out = []
    for key, eta, s_idx, seed in tasks:
        j = episode_cost(scenarios[s_idx], controller, seed, eta, weights=weights,
                         controller_options=controller_options, runner=runner,
                         plant_scenario=None if plants is None else plants[s_idx])
        out.append((key, j))
    return out


class EvaluationEngine:
    """Evaluate batches of candidates; ``evaluate_batch`` is the MJaya ``EvaluateBatch`` callable.

    scenarios : Scenario objects (loaded once here, shipped to the workers with each chunk).
    seeds : the M episode seeds used for every candidate.
    executor : an Executor to use (not shut down by :meth:`close`); None builds a
        ProcessPoolExecutor with ``workers`` processes (default ``os.cpu_count()``), or runs
        in-process without a pool when ``workers == 1``.
    chunks_per_worker : tasks per batch = workers * chunks_per_worker (load balance vs overhead;
        default 1 with the batch engine, whose batches gain from size, else 2).
    runner : episode runner (picklable, module level); default
        balancebot_tuner.episode.run_episode (through ``engine``).
    engine : 'batch' (default) or 'scalar' (module doc); ignored with a custom ``runner``.
    plant_scenarios : true plant per scenario (None: each scenario is its own plant).
    """

    def __init__(self, scenarios: Sequence[Any], seeds: Sequence[int], *,
                 controller: str = 'dflc',
                 weights: ObjectiveWeights | None = None,
                 controller_options: dict[str, Any] | None = None,
                 executor: Executor | None = None, workers: int | None = None,
                 chunks_per_worker: int | None = None,
                 runner: Callable[..., Any] | None = None,
                 cache: dict[str, float] | None = None,
                 on_result: ResultCallback | None = None, engine: str = 'batch',
                 plant_scenarios: Sequence[Any] | None = None) -> None:
        """Configure the engine (see class docstring)."""
        if not scenarios:
            msg = 'scenarios: need at least one scenario'
            raise EvaluationError(msg)
        if not seeds:
            msg = 'seeds: need at least one seed'
            raise EvaluationError(msg)
        if workers is not None and workers < 1:
            msg = f'workers must be >= 1, got {workers}'
            raise EvaluationError(msg)
        if engine not in ENGINES:
            msg = f'engine must be one of {", ".join(ENGINES)}, got {engine!r}'
            raise EvaluationError(msg)
        if chunks_per_worker is None:
            chunks_per_worker = 1 if engine == 'batch' and runner is None else 2
        if chunks_per_worker < 1:
            msg = f'chunks_per_worker must be >= 1, got {chunks_per_worker}'
            raise EvaluationError(msg)
        if plant_scenarios is not None and len(plant_scenarios) != len(scenarios):
            msg = (f'plant_scenarios: need one per scenario ({len(scenarios)}), got '
                   f'{len(plant_scenarios)}')
            raise EvaluationError(msg)
        self.scenarios = tuple(scenarios)
        self.seeds = tuple(int(s) for s in seeds)
        self.controller = controller
        self.weights = weights if weights is not None else ObjectiveWeights()
        self.controller_options = dict(controller_options or {})
        self.workers = workers if workers is not None else (os.cpu_count() or 1)
        self.chunks_per_worker = chunks_per_worker
        self.runner = runner
        self.engine = engine
        self.plant_scenarios = None if plant_scenarios is None else tuple(plant_scenarios)
        self.cache: dict[str, float] = cache if cache is not None else {}
        self.on_result = on_result
        self._executor = executor
        self._owns_executor = False
        self.episodes_run = 0
        self.cache_hits = 0

    # ------------------------------------------------------------------------ executor
    def _get_executor(self) -> Executor | None:
        if self._executor is None and self.workers > 1:
            self._executor = ProcessPoolExecutor(max_workers=self.workers)
            self._owns_executor = True
        return self._executor

    def close(self) -> None:
        """Shut down the executor if the engine created it."""
        if self._owns_executor and self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None
            self._owns_executor = False

    def __enter__(self) -> EvaluationEngine:
        """Context manager: closes the owned executor on exit."""
        return self

    def __exit__(self, *exc: object) -> None:
        """Close the owned executor."""
        self.close()

    # ---------------------------------------------------------------------- evaluation
    def _tasks(self, etas: list[tuple[float, ...] | None]) -> tuple[list[list[str]], list[Task]]:
        keys: list[list[str]] = []
        todo: dict[str, Task] = {}
        for eta in etas:
            row = []
            for s_idx in range(len(self.scenarios)):
                for seed in self.seeds:
                    key = episode_key(eta, s_idx, seed)
                    row.append(key)
                    if key not in self.cache and key not in todo:
                        todo[key] = (key, eta, s_idx, seed)
            keys.append(row)
        return keys, list(todo.values())

    def _run(self, tasks: list[Task]) -> None:
        if not tasks:
            return
        context = (self.scenarios, self.controller, self.weights, self.controller_options,
                   self.runner, self.engine, self.plant_scenarios)
        executor = self._get_executor()
        if executor is None:
            step = BATCH_CHUNK if self.engine == 'batch' and self.runner is None else 1
            for i in range(0, len(tasks), step):
                self._store(_run_chunk(context, tasks[i:i + step]))
            return
        n_chunks = max(1, min(len(tasks), self.workers * self.chunks_per_worker))
        chunks = [tasks[i::n_chunks] for i in range(n_chunks)]
        futures: list[Future[list[tuple[str, float]]]] = [
            executor.submit(_run_chunk, context, chunk) for chunk in chunks]
        try:
            for fut in as_completed(futures):
                self._store(fut.result())
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise

    def _store(self, results: list[tuple[str, float]]) -> None:
        for key, j in results:
            if not np.isfinite(j):
                msg = f'episode {key}: objective returned non-finite J = {j}'
                raise EvaluationError(msg)
            self.cache[key] = float(j)
        self.episodes_run += len(results)
        if self.on_result is not None:
            self.on_result(results)

    def evaluate_episodes(self, etas: ArrayLike | None) -> NDArray[np.float64]:
        """Per-episode costs (P, S, M) for candidates (P, 3); ``None`` = controller default eta."""
        if etas is None:
            rows: list[tuple[float, ...] | None] = [None]
        else:
            arr = np.asarray(etas, dtype=float)
            if arr.ndim != 2:
                msg = f'etas: expected shape (P, dim), got {arr.shape}'
                raise EvaluationError(msg)
            rows = [tuple(float(v) for v in row) for row in arr]
        keys, tasks = self._tasks(rows)
        n_cached = sum(len(r) for r in keys) - len(tasks)
        self.cache_hits += n_cached
        self._run(tasks)
        costs = np.array([[self.cache[k] for k in row] for row in keys], dtype=float)
        return costs.reshape(len(rows), len(self.scenarios), len(self.seeds))

    def evaluate_batch(self, etas: ArrayLike) -> NDArray[np.float64]:
        """Mean J over scenarios x seeds for each candidate (P,) (the MJaya evaluate callable)."""
        costs = self.evaluate_episodes(etas)
        return costs.reshape(costs.shape[0], -1).mean(axis=1)

    def evaluate_default(self) -> float:
        """Mean J of the controller's shipped default learning rates on the same seeds."""
        return float(self.evaluate_episodes(None).mean())


# Optimum of the surrogate below (inside the Table 1 box).
SURROGATE_OPTIMUM: tuple[float, float, float] = (2e-3, 5e-4, 1e-4)


def surrogate_runner(scenario: Any, controller: Any, seed: int | None = None,
                     controller_options: dict[str, Any] | None = None) -> SimpleNamespace:
    """Cheap deterministic stand-in for ``run_episode`` (tests, benchmarks of the optimizers).

    Not a simulation: the tilt decays as ``theta0 exp(-a t)`` plus seeded white noise, with a
    rate ``a`` that peaks at eta = :data:`SURROGATE_OPTIMUM` (log-distance d); far from it
    (d^2 > 3) the "robot" falls at ``t = duration / d^2``. ``surrogate_delay_s`` in the options
    sleeps that long (to test kill/resume). Returns a Trajectory-like namespace.
    """
    opts = dict(controller_options or {})
    delay = float(opts.pop('surrogate_delay_s', 0.0))
    eta = np.array([opts.get(k, v) for k, v in
                    zip(('eta_w', 'eta_c', 'eta_sigma'), SURROGATE_OPTIMUM, strict=True)])
    d2 = float(np.sum(np.log10(eta / np.asarray(SURROGATE_OPTIMUM)) ** 2))
    rate = 0.5 + 8.0 * math.exp(-d2)
    n = int(scenario.steps) + 1
    t = np.arange(n) * float(scenario.sample_time_s)
    rng = np.random.default_rng(seed)
    theta = math.radians(float(scenario.initial_state.theta_deg)) * np.exp(-rate * t)
    theta = theta + 0.002 * rng.standard_normal(n)
    fallen = d2 > 3.0
    fall_time = float(scenario.duration_s) / d2 if fallen else None
    if fall_time is not None:
        keep = int(fall_time / float(scenario.sample_time_s)) + 1
        t, theta = t[:keep], theta[:keep]
    state = np.zeros((t.size, 4))
    state[:, 2] = theta
    torque = -5.0 * theta
    if delay > 0.0:
        time.sleep(delay)
    return SimpleNamespace(scenario=scenario, controller_name=str(controller), seed=seed, t_s=t,
                           state=state, torque_cmd_nm=torque, torque_applied_nm=torque,
                           fallen=fallen, fall_time_s=fall_time)
