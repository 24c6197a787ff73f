"""Evaluate one controller on one scenario over N noise seeds (core runner, no ROS).

Usage::

    python -m balancebot_tuner.evaluate --controller lqr --scenario case1 --seeds 20 --json

``--json`` prints ONE JSON object::

    {"controller": "lqr", "scenario": "case1", "seeds": 20, "seed_list": [0, ...],
     "fell": 0, "fall_seeds": [], "band_deg": 2.0, "hold_s": 0.5, "options": {},
     "tilt_rmse_deg": {"mean": ..., "std": ..., "worst": ..., "n": 20}, ... (every metric of
     balancebot_tuner.metrics), "step_time_us": <mean controller compute per step, us>,
     "step_time_p99_us": ..., "episode_wall_s": ...}

Without ``--json`` a readable table. Errors (unknown controller or scenario, bad option) print
``evaluate: error: ...`` and exit with code 2. Metric definitions: docs/metrics.md.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from balancebot_tuner import cli
from balancebot_tuner.episode import run_episode
from balancebot_tuner.metrics import (
    DEFAULT_BAND_DEG,
    DEFAULT_HOLD_S,
    METRIC_NAMES,
    aggregate,
    episode_metrics,
)

PROG = 'evaluate'


def evaluate(controller: str, scenario: Any, seeds: Sequence[int],
             options: Mapping[str, Any] | None = None, *, band_deg: float = DEFAULT_BAND_DEG,
             hold_s: float = DEFAULT_HOLD_S,
             estimator_options: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Run ``controller`` on ``scenario`` for each seed; the JSON-ready summary (module doc)."""
    opts = dict(options or {})
    cli.build_controller(controller, scenario, opts)  # fail early with a clear message
    per_episode = []
    times: list[np.ndarray] = []
    fall_seeds = []
    t0 = time.perf_counter()
    for seed in seeds:
        traj = run_episode(scenario, controller, seed=seed, controller_options=opts,
                           estimator_options=dict(estimator_options or {}))
        m = episode_metrics(traj, band_deg=band_deg, hold_s=hold_s)
        per_episode.append(m)
        if m['fell']:
            fall_seeds.append(int(seed))
        times.append(traj.controller_time_us[np.isfinite(traj.controller_time_us)])
    wall = time.perf_counter() - t0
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
    }
    for key in METRIC_NAMES:
        out[key] = agg[key]
    out['step_time_us'] = float(all_times.mean()) if all_times.size else None
    out['step_time_p99_us'] = float(np.percentile(all_times, 99)) if all_times.size else None
    out['episode_wall_s'] = wall / max(len(seeds), 1)
    return out


def format_summary(result: Mapping[str, Any]) -> str:
    """Readable table of an :func:`evaluate` result."""
    head = (f"controller {result['controller']}  scenario {result['scenario']}  "
            f"seeds {result['seeds']}  fell {result['fell']}"
            + (f" (seeds {result['fall_seeds']})" if result['fall_seeds'] else '')
            + f"  band {result['band_deg']:g} deg")
    rows = []
    for key in METRIC_NAMES:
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
    parser = argparse.ArgumentParser(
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
        result = evaluate(args.controller, scenario, seeds, options, band_deg=args.band_deg,
                          hold_s=args.hold_s, estimator_options=est)
        print(cli.dump_json(result) if args.json else format_summary(result))
        return 0

    return cli.run_main(PROG, body)


if __name__ == '__main__':
    sys.exit(main())
