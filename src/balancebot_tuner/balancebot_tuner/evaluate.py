"""Evaluate one controller on one scenario over N noise seeds (core runner, no ROS).

Usage::

    python -m balancebot_tuner.evaluate --controller lqr --scenario case1 --seeds 20 --json

``--json`` prints ONE JSON object::

    {"controller": "lqr", "scenario": "case1", "seeds": 20, "seed_list": [0, ...],
     "fell": 0, "fall_seeds": [], "band_deg": 2.0, "hold_s": 0.5, "options": {},
     "tilt_rmse_deg": {"mean": ..., "std": ..., "worst": ..., "n": 20}, ... (every metric of
     balancebot_tuner.metrics; with a drive scenario also velocity_rmse_mps and
     yaw_rate_rmse_dps), "step_time_us": <mean controller compute per step, us>,
     "step_time_p99_us": ..., "episode_wall_s": ...}

Without ``--json`` a readable table. Errors (unknown controller or scenario, bad option) print
``evaluate: error: ...`` and exit with code 2. Metric definitions: docs/metrics.md.

``--mismatch KEY=VALUE`` (repeatable, the dotted keys of ``--set`` under ``plant``, ``actuator``,
``sensors`` and ``noise``) changes only the simulated plant: the controller and the estimator are
built from the un-perturbed scenario (design model vs true plant, balancebot_tuner.episode).
``--engine batch|scalar`` and ``--executor process|dask`` / ``--workers`` / ``--scheduler``
choose how the episodes run (balancebot_tuner.executors; identical metrics). The per-step
compute time is always measured on scalar episodes in this process (with the batch engine on
one extra episode, the first seed): it is the figure compared with the paper. A drive scenario
runs on the scalar engine (with a note; ``--engine batch`` is then an error).
"""

from __future__ import annotations

import argparse
import functools
import math
import sys
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import Executor
from typing import Any

import numpy as np
from balancebot_node_helpers.cli import ArgumentParser

from balancebot_tuner import cli
from balancebot_tuner.batch_episode import EpisodeJob
from balancebot_tuner.episode import run_episode, scenario_drives
from balancebot_tuner.executors import (
    add_executor_arguments,
    engine_for,
    map_episodes,
    open_executor,
)
from balancebot_tuner.metrics import (
    DEFAULT_BAND_DEG,
    DEFAULT_HOLD_S,
    DRIVE_METRIC_NAMES,
    METRIC_NAMES,
    aggregate,
    episode_metrics,
)

PROG = 'evaluate'
MISMATCH_BLOCKS = ('plant', 'actuator', 'sensors', 'noise')


def mismatch_scenario(scenario: Any, mismatch: Mapping[str, Any] | None) -> Any:
    """The true plant: ``scenario`` with the ``mismatch`` overrides (plant/actuator/sensors/noise).

    Any other key raises :class:`~balancebot_tuner.cli.CliError` naming it.
    """
    if not mismatch:
        return scenario
    from balancebot_sim.scenario import apply_overrides

    for key in mismatch:
        if str(key).split('.')[0] not in MISMATCH_BLOCKS:
            msg = (f'--mismatch {key!r}: only keys under {", ".join(MISMATCH_BLOCKS)} describe '
                   'the true plant (use --set to change the scenario itself)')
            raise cli.CliError(msg)
    return apply_overrides(scenario, dict(mismatch))


def _episode_summary(band_deg: float, hold_s: float, traj: Any) -> tuple[dict[str, Any], Any]:
    """Worker side: metrics and finite compute times of one trajectory."""
    m = episode_metrics(traj, band_deg=band_deg, hold_s=hold_s)
    return m, traj.controller_time_us[np.isfinite(traj.controller_time_us)]


def evaluate(controller: str, scenario: Any, seeds: Sequence[int],
             options: Mapping[str, Any] | None = None, *, band_deg: float = DEFAULT_BAND_DEG,
             hold_s: float = DEFAULT_HOLD_S,
             estimator_options: Mapping[str, Any] | None = None,
             mismatch: Mapping[str, Any] | None = None, engine: str = 'batch',
             executor: Executor | None = None, workers: int = 1) -> dict[str, Any]:
    """Run ``controller`` on ``scenario`` for each seed; the JSON-ready summary (module doc).

    ``mismatch``: overrides of the TRUE plant only (:func:`mismatch_scenario`); ``engine``,
    ``executor``, ``workers``: how the episodes run (balancebot_tuner.executors).
    """
    opts = dict(options or {})
    est_opts = dict(estimator_options or {})
    cli.build_controller(controller, scenario, opts)  # fail early with a clear message
    plant = mismatch_scenario(scenario, mismatch)
    jobs = [EpisodeJob(scenario, controller, int(seed), opts,
                       None if plant is scenario else plant, est_opts) for seed in seeds]
    t0 = time.perf_counter()
    rows = map_episodes(jobs, functools.partial(_episode_summary, band_deg, hold_s),
                        engine=engine, executor=executor, workers=workers)
    wall = time.perf_counter() - t0
    per_episode = [m for m, _ in rows]
    fall_seeds = [int(seed) for seed, m in zip(seeds, per_episode, strict=True) if m['fell']]
    times = [t for _, t in rows if t.size]
    if not times and seeds:
        timing = run_episode(scenario, controller, int(seeds[0]), opts, est_opts,
                             plant_scenario=None if plant is scenario else plant)
        times = [timing.controller_time_us[np.isfinite(timing.controller_time_us)]]
    agg = aggregate(per_episode)
    all_times = np.concatenate(times) if times else np.zeros(0)
    out: dict[str, Any] = {
        'controller': controller,
        'scenario': scenario.name,
        'seeds': len(seeds),
        'seed_list': [int(s) for s in seeds],
        'fell': agg['fell'],
        'fall_seeds': fall_seeds,
        'band_deg': float(band_deg),
        'hold_s': float(hold_s),
        'options': opts,
        'mismatch': dict(mismatch or {}),
        'engine': engine,
    }
    names = (*METRIC_NAMES, *DRIVE_METRIC_NAMES) if scenario_drives(scenario) else METRIC_NAMES
    for key in names:
        out[key] = agg.get(key, {'mean': None, 'std': None, 'worst': None, 'n': 0})
    out['step_time_us'] = float(all_times.mean()) if all_times.size else None
    out['step_time_p99_us'] = float(np.percentile(all_times, 99)) if all_times.size else None
    out['episode_wall_s'] = wall / max(len(seeds), 1)
    return out


def format_summary(result: Mapping[str, Any]) -> str:
    """Readable table of an :func:`evaluate` result."""
    head = (f"controller {result['controller']}  scenario {result['scenario']}  "
            f"seeds {result['seeds']}  fell {result['fell']}"
            + (f" (seeds {result['fall_seeds']})" if result['fall_seeds'] else '')
            + f"  band {result['band_deg']:g} deg"
            + (f"  mismatch {result['mismatch']}" if result.get('mismatch') else ''))
    rows = []
    first = ('tilt_rmse_deg', 'x_rms_m', 'effort_integral_nms')   # RMSE with drift and effort
    drive = tuple(k for k in DRIVE_METRIC_NAMES if k in result)
    for key in (*drive, *first, *(k for k in METRIC_NAMES if k not in first)):
        m = result[key]
        rows.append([key, m['mean'], m['std'], m['worst'], m['n']])
    table = cli.format_table(['metric', 'mean', 'std', 'worst', 'n'], rows)
    step = result['step_time_us']
    tail = (f"controller compute per step: mean {cli.format_value(step)} us, "
            f"p99 {cli.format_value(result['step_time_p99_us'])} us; "
            f"wall {result['episode_wall_s']:.3f} s per episode")
    return '\n'.join([head, table, tail])


def build_parser() -> argparse.ArgumentParser:
    """Argument parser of the evaluate CLI."""
    parser = ArgumentParser(
        prog=PROG, description='Run a controller on a scenario over N seeds and report metrics '
        '(docs/metrics.md).')
    cli.add_controller_arguments(parser)
    cli.add_scenario_arguments(parser)
    parser.add_argument('--band-deg', type=float, default=DEFAULT_BAND_DEG,
                        help=f'settling/recovery band, deg (default: {DEFAULT_BAND_DEG:g})')
    parser.add_argument('--hold-s', type=float, default=DEFAULT_HOLD_S,
                        help='dwell time inside the band for settling/recovery, s '
                        f'(default: {DEFAULT_HOLD_S:g})')
    parser.add_argument('--estimator', dest='estimator_options', action='append', default=[],
                        metavar='KEY=VALUE', help='state estimator option (repeatable)')
    parser.add_argument('--mismatch', action='append', default=[], metavar='KEY=VALUE',
                        help='true-plant override (dotted key under plant/actuator/sensors/'
                        'noise, e.g. plant.body_mass_kg=0.36); the controller keeps the '
                        'design scenario (repeatable)')
    add_executor_arguments(parser, default_workers=1)
    cli.add_output_arguments(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)

    def body() -> int:
        if not (math.isfinite(args.band_deg) and args.band_deg > 0.0):
            msg = f'--band-deg must be > 0, got {args.band_deg!r}'
            raise cli.CliError(msg)
        if not (math.isfinite(args.hold_s) and args.hold_s >= 0.0):
            msg = f'--hold-s must be >= 0, got {args.hold_s!r}'
            raise cli.CliError(msg)
        overrides = cli.parse_options(args.overrides, 'scenario override')
        scenario = cli.load_scenario_arg(args.scenario, overrides)
        seeds = cli.seed_list(args.seeds, args.seed_start, scenario.seed)
        options = cli.parse_options(args.options, 'controller option')
        est = cli.parse_options(args.estimator_options, 'estimator option')
        mismatch = cli.parse_options(args.mismatch, 'mismatch')
        engine = engine_for(args.engine, args.engine_explicit, [scenario], PROG)
        with open_executor(args.executor, args.workers, args.scheduler) as executor:
            result = evaluate(args.controller, scenario, seeds, options, band_deg=args.band_deg,
                              hold_s=args.hold_s, estimator_options=est, mismatch=mismatch,
                              engine=engine, executor=executor,
                              workers=args.workers or 1)
        print(cli.dump_json(result) if args.json else format_summary(result))
        return 0

    return cli.run_main(PROG, body)


if __name__ == '__main__':
    sys.exit(main())
