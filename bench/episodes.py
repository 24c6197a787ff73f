"""Episode throughput of the tuner's evaluation engine: where the time goes, serial vs batched.

    python bench/episodes.py [--controller dflc] [--episodes 20] [--batch-episodes 1000]
                             [--workers 2] [--quick] [--json]

Measures, in this process and on the same episodes (case1, seeds 0..n-1, random etas in the
Table 1 box):
* a cProfile of one episode, own time grouped by module (plant, sensors, estimator, controller,
  runner, numpy), and the share spent recording controller telemetry, which J does not need;
* episodes/s of ``run_episode`` by name (records telemetry) vs the engine's telemetry-free path;
* episodes/s of the engine serial (in-process) and with a process pool of ``--workers``
  processes, the ratio to the serial baseline, and whether the costs are bit-identical;
* the batched engine (balancebot_tuner.batch_episode): ``max_abs_diff`` between its
  trajectories and the scalar runner's on the serial episodes (state, estimate, torques), and
  ``batched_episodes_per_s`` of ``--batch-episodes`` episodes (10 s case1 by default) through the
  evaluation engine with ``engine='batch'`` and ``--workers`` processes (one big batch each),
  against ``serial_episodes_per_s`` (the scalar engine in one process, the issue-12 baseline),
  their ratio, the time for 1000 episodes at that rate, and the peak resident memory of the
  parent and of the worker processes. The same throughputs per CPU second (``*_per_cpu_s``: this
  process's CPU time for the serial pass, the exited workers' for the batched one, warm-up
  included) are less sensitive to other jobs on the machine; their ratio is per core.
Wall-clock numbers depend on the machine's load (2 shared cores here); ratios are taken within
the same run.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import resource
import time
from collections import defaultdict

import numpy as np
from balancebot_control.registry import make_controller
from balancebot_sim.scenario import load_scenario
from balancebot_tuner.batch_episode import EpisodeJob, run_batch
from balancebot_tuner.episode import run_episode
from balancebot_tuner.evaluation import EvaluationEngine
from balancebot_tuner.mjaya import Bounds
from balancebot_tuner.objective import _NoTelemetry, episode_cost, eta_options

FIELDS = ('state', 'estimate', 'torque_cmd_nm', 'torque_applied_nm', 'final_state')

GROUPS = (('balancebot_sim/dynamics', 'plant (dynamics, RK4)'),
          ('balancebot_sim/sensors', 'sensors'),
          ('balancebot_sim/actuator', 'actuator'),
          ('balancebot_sim/', 'simulator (other)'),
          ('balancebot_control/estimation', 'estimator'),
          ('balancebot_control/kalman', 'estimator'),
          ('balancebot_control/complementary', 'estimator'),
          ('balancebot_control/', 'controller'),
          ('balancebot_tuner/', 'runner + objective'),
          ('numpy', 'numpy internals'))


def _group(filename: str) -> str:
    for key, name in GROUPS:
        if key in filename:
            return name
    return 'python/builtins'


def profile_episode(scenario, controller: str, eta: list[float],
                    recorded: bool = True) -> dict[str, object]:
    """Own-time shares by module of one episode (run_episode by name, or the engine's path)."""
    prof = cProfile.Profile()
    prof.enable()
    if recorded:
        run_episode(scenario, controller, seed=0, controller_options=eta_options(eta))
    else:
        episode_cost(scenario, controller, 0, eta)
    prof.disable()
    stats = pstats.Stats(prof).stats  # type: ignore[attr-defined]
    by_group: dict[str, float] = defaultdict(float)
    telemetry = 0.0
    total = 0.0
    for (filename, _line, func), (_cc, _nc, tt, ct, _callers) in stats.items():
        by_group[_group(filename)] += tt
        total += tt
        if func in ('telemetry', 'get_parameters') and 'balancebot_control' in filename:
            telemetry = max(telemetry, ct)
    shares = {k: round(v / total, 3) for k, v in sorted(by_group.items(), key=lambda x: -x[1])}
    return {'profiled_seconds': round(total, 4), 'share_by_module': shares,
            'telemetry_share': round(telemetry / total, 3)}


def _peak_rss_mb(who: int) -> float:
    """Peak resident set size of this process or of its (waited-for) children, MB."""
    return resource.getrusage(who).ru_maxrss / 1024.0


def batched_pass(scenario, controller: str, cand: np.ndarray, seeds: list[int], *,
                 n_serial: int, n_batch: int, workers: int) -> dict[str, object]:
    """Serial scalar engine vs batched engine, in this run (module doc)."""
    jobs = [EpisodeJob(scenario, controller, seed, eta_options(eta))
            for eta in cand for seed in seeds]
    serial_jobs = jobs[:n_serial]
    t0 = time.perf_counter()
    c0 = time.process_time()
    scalar = []
    for job in serial_jobs:        # the scalar engine's path (episode_cost: no telemetry)
        ctrl = _NoTelemetry(make_controller(controller, job.scenario, **job.controller_options))
        scalar.append(run_episode(job.scenario, ctrl, seed=job.seed))
    t_serial = time.perf_counter() - t0
    cpu_serial = time.process_time() - c0
    batched = run_batch(serial_jobs)
    diff = 0.0
    for a, b in zip(scalar, batched, strict=True):
        if len(a) != len(b) or a.fallen != b.fallen:
            diff = float('inf')
            break
        for name in FIELDS:
            diff = max(diff, float(np.max(np.abs(getattr(a, name) - getattr(b, name)))))
    lower, upper = Bounds().arrays()
    n_cand = -(-n_batch // len(seeds))            # distinct candidates: no episode is cached
    big = lower + np.random.default_rng(1).random((n_cand, 3)) * (upper - lower)
    children0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    with EvaluationEngine([scenario], seeds, controller=controller, workers=workers,
                          engine='batch') as eng:
        eng.evaluate_episodes(big[:1])                        # pool start-up, worker warm-up
        eng.cache.clear()
        t0 = time.perf_counter()
        eng.evaluate_episodes(big)
        t_batch = time.perf_counter() - t0
        n_done = eng.episodes_run - len(seeds)
    children1 = resource.getrusage(resource.RUSAGE_CHILDREN)   # the pool's workers, exited
    cpu_batch = (children1.ru_utime + children1.ru_stime
                 - children0.ru_utime - children0.ru_stime)
    serial_eps = len(serial_jobs) / t_serial
    batched_eps = n_done / t_batch
    serial_cpu_eps = len(serial_jobs) / cpu_serial
    batched_cpu_eps = eng.episodes_run / cpu_batch if cpu_batch > 0 else float('nan')
    return {'serial_episodes_per_s': round(serial_eps, 3),
            'batched_episodes_per_s': round(batched_eps, 3),
            'batched_vs_serial_ratio': round(batched_eps / serial_eps, 2),
            'serial_episodes_per_cpu_s': round(serial_cpu_eps, 3),
            'batched_episodes_per_cpu_s': round(batched_cpu_eps, 3),
            'batched_vs_serial_ratio_cpu': round(batched_cpu_eps / serial_cpu_eps, 2),
            'max_abs_diff': diff, 'batched_episodes': n_done,
            'batched_wall_s': round(t_batch, 3),
            'seconds_per_1000_episodes_batched': round(1000.0 / batched_eps, 2),
            'peak_rss_mb_parent': round(_peak_rss_mb(resource.RUSAGE_SELF), 1),
            'peak_rss_mb_workers': round(_peak_rss_mb(resource.RUSAGE_CHILDREN), 1)}


def main() -> int:
    """Run the benchmark."""
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--controller', default='dflc')
    p.add_argument('--scenario', default='case1')
    p.add_argument('--episodes', type=int, default=20)
    p.add_argument('--workers', type=int, default=os.cpu_count() or 1)
    p.add_argument('--batch-episodes', type=int, default=1000,
                   help='episodes of the batched throughput pass (default 1000)')
    p.add_argument('--quick', action='store_true',
                   help='6 episodes, 200 batched episodes')
    p.add_argument('--json', action='store_true', help='print one JSON object')
    args = p.parse_args()
    n = 6 if args.quick else args.episodes
    n_batch = 200 if args.quick else args.batch_episodes
    scenario = load_scenario(args.scenario)
    lower, upper = Bounds().arrays()
    rng = np.random.default_rng(0)
    n_cand = max(1, n // 2)
    cand = lower + rng.random((n_cand, 3)) * (upper - lower)
    seeds = [0, 1]
    n_eps = n_cand * len(seeds)

    episode_cost(scenario, args.controller, 0, cand[0])          # warm-up (imports, caches)
    prof = profile_episode(scenario, args.controller, cand[0].tolist())
    prof_free = profile_episode(scenario, args.controller, cand[0].tolist(), recorded=False)

    t0 = time.perf_counter()
    for eta in cand:
        for seed in seeds:
            run_episode(scenario, args.controller, seed=seed,
                        controller_options=eta_options(eta))
    t_recorded = time.perf_counter() - t0

    with EvaluationEngine([scenario], seeds, controller=args.controller, workers=1,
                          engine='scalar') as eng:
        t0 = time.perf_counter()
        serial = eng.evaluate_episodes(cand)
        t_serial = time.perf_counter() - t0
    with EvaluationEngine([scenario], seeds, controller=args.controller,
                          workers=args.workers, engine='scalar') as eng:
        t0 = time.perf_counter()
        parallel = eng.evaluate_episodes(cand)
        t_parallel_cold = time.perf_counter() - t0             # includes pool start-up
        eng.cache.clear()
        t0 = time.perf_counter()
        parallel_warm = eng.evaluate_episodes(cand)
        t_parallel = time.perf_counter() - t0

    batch = batched_pass(scenario, args.controller, cand, seeds, n_serial=n_eps,
                         n_batch=n_batch, workers=args.workers)
    out = {
        'controller': args.controller, 'scenario': args.scenario, 'episodes': n_eps,
        'steps_per_episode': scenario.steps, 'workers': args.workers,
        'cpu_count': os.cpu_count(), 'profile_recorded': prof,
        'profile_engine': prof_free,
        'eps_per_s_run_episode_recorded': round(n_eps / t_recorded, 3),
        'eps_per_s_serial': round(n_eps / t_serial, 3),
        'eps_per_s_parallel': round(n_eps / t_parallel, 3),
        'eps_per_s_parallel_incl_pool_start': round(n_eps / t_parallel_cold, 3),
        'ratio_telemetry_free_vs_recorded': round(t_recorded / t_serial, 3),
        'ratio_parallel_vs_serial': round(t_serial / t_parallel, 3),
        'bit_identical_serial_parallel': bool(np.array_equal(serial, parallel)
                                              and np.array_equal(serial, parallel_warm)),
        **batch,
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(f'{args.controller} on {args.scenario}: {n_eps} episodes x {scenario.steps} steps')
        print(f'  profile (own time, one recorded episode): {prof["share_by_module"]}')
        print(f'  telemetry recording share: {prof["telemetry_share"]:.1%}')
        print(f'  profile (engine path, no telemetry): {prof_free["share_by_module"]}')
        print(f'  run_episode (records telemetry): {out["eps_per_s_run_episode_recorded"]} ep/s')
        print(f'  engine serial (telemetry-free):  {out["eps_per_s_serial"]} ep/s '
              f'(x{out["ratio_telemetry_free_vs_recorded"]})')
        print(f'  engine {args.workers} workers: {out["eps_per_s_parallel"]} ep/s '
              f'(x{out["ratio_parallel_vs_serial"]} vs serial; '
              f'{out["eps_per_s_parallel_incl_pool_start"]} ep/s incl. pool start)')
        print(f'  bit-identical serial vs parallel: {out["bit_identical_serial_parallel"]}')
        print(f'  batched engine: {out["batched_episodes_per_s"]} ep/s over '
              f'{out["batched_episodes"]} episodes with {args.workers} workers vs serial scalar '
              f'{out["serial_episodes_per_s"]} ep/s: x{out["batched_vs_serial_ratio"]}; '
              f'{out["seconds_per_1000_episodes_batched"]} s per 1000 episodes; max abs diff '
              f'{out["max_abs_diff"]:.3g}; peak RSS parent {out["peak_rss_mb_parent"]} MB, '
              f'workers {out["peak_rss_mb_workers"]} MB')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
