"""Episode throughput of the tuner's evaluation engine: where the time goes, serial vs parallel.

    python bench/episodes.py [--controller dflc] [--episodes 20] [--workers 2] [--quick] [--json]

Measures, in this process and on the same episodes (case1, seeds 0..n-1, random etas in the
Table 1 box):
* a cProfile of one episode, own time grouped by module (plant, sensors, estimator, controller,
  runner, numpy), and the share spent recording controller telemetry, which J does not need;
* episodes/s of ``run_episode`` by name (records telemetry) vs the engine's telemetry-free path;
* episodes/s of the engine serial (in-process) and with a process pool of ``--workers``
  processes, the ratio to the serial baseline, and whether the costs are bit-identical.
Wall-clock numbers depend on the machine's load (2 shared cores here); ratios are taken within
the same run.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import time
from collections import defaultdict

import numpy as np
from balancebot_sim.scenario import load_scenario
from balancebot_tuner.episode import run_episode
from balancebot_tuner.evaluation import EvaluationEngine
from balancebot_tuner.mjaya import Bounds
from balancebot_tuner.objective import episode_cost, eta_options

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


def main() -> int:
    """Run the benchmark."""
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--controller', default='dflc')
    p.add_argument('--scenario', default='case1')
    p.add_argument('--episodes', type=int, default=20)
    p.add_argument('--workers', type=int, default=os.cpu_count() or 1)
    p.add_argument('--quick', action='store_true', help='6 episodes')
    p.add_argument('--json', action='store_true', help='print one JSON object')
    args = p.parse_args()
    n = 6 if args.quick else args.episodes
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

    with EvaluationEngine([scenario], seeds, controller=args.controller, workers=1) as eng:
        t0 = time.perf_counter()
        serial = eng.evaluate_episodes(cand)
        t_serial = time.perf_counter() - t0
    with EvaluationEngine([scenario], seeds, controller=args.controller,
                          workers=args.workers) as eng:
        t0 = time.perf_counter()
        parallel = eng.evaluate_episodes(cand)
        t_parallel_cold = time.perf_counter() - t0             # includes pool start-up
        eng.cache.clear()
        t0 = time.perf_counter()
        parallel_warm = eng.evaluate_episodes(cand)
        t_parallel = time.perf_counter() - t0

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
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
