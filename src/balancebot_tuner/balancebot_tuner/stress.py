"""Stress cases the tuning never saw (issue 10 item 6): named, fixed, every controller alike.

``python -m balancebot_tuner.stress --controllers lqr pid dflc mjaya-dflc --seeds 5 --out DIR``

Each :class:`StressCase` changes one thing of a paper scenario (case1 and case2 by default),
either in the **true plant only** (body mass, CoM distance, dead zone, sensor noise: the
controllers keep their nominal design, as ``evaluate --mismatch`` does) or in the **episode**
(initial tilt and rate, when and in which direction the 3 N*m / 0.02 s impulse comes; these are
conditions, not model errors, so design and plant both see them). :data:`STRESS_CASES` lists
the issue's families at their extremes: body mass x0.65 / x1.35, CoM distance x0.7 / x1.3 and
the four corners of both, initial tilt +-15 deg with +-50 deg/s of either sign, +-3 N*m
impulses at 0, 0.3, 1, 2 and 5 s (+3 at 2 s is case1's and case2's own impulse, i.e.
``nominal``), a 0.15 N*m dead zone, the sensor noise doubled. Episode seeds start at 3000
(tuning uses 0-4, 2000-2001 and 11000+; the robustness family 1000+).

Output: ``stress.md`` (falls per case and controller, the tilt RMSE / x RMS / effort of the
episodes that stayed up beside them) and ``stress.json``; ``--json`` prints the JSON.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from balancebot_sim.scenario import apply_overrides

from balancebot_tuner import cli
from balancebot_tuner.batch_episode import EpisodeJob
from balancebot_tuner.executors import add_executor_arguments, open_executor
from balancebot_tuner.robustness import make_runner, summarize

PROG = 'balancebot_tuner.stress'

DEFAULT_SCENARIOS = ('case1', 'case2')
DEFAULT_SEED_START = 3000
IMPULSE_NM = 3.0
IMPULSE_S = 0.02


class StressError(cli.CliError):
    """An unknown stress case, controller option or bad argument."""


@dataclass(frozen=True)
class StressCase:
    """One stress condition.

    ``plant_factors``: true-plant keys scaled by a factor of the design value (mismatch);
    ``plant_values``: true-plant keys set to a value (mismatch); ``episode``: overrides of the
    episode itself (initial state, disturbances), seen by design and plant alike.
    """

    name: str
    description: str
    plant_factors: Mapping[str, float] = field(default_factory=dict)
    plant_values: Mapping[str, float] = field(default_factory=dict)
    episode: Mapping[str, Any] = field(default_factory=dict)

    def scenarios(self, base: Any) -> tuple[Any, Any]:
        """``(design, true plant)`` scenarios of this case on ``base``."""
        design = apply_overrides(base, dict(self.episode))
        plant_over: dict[str, Any] = dict(self.plant_values)
        for key, factor in self.plant_factors.items():
            section, name = key.split('.', 1)
            plant_over[key] = float(getattr(getattr(design, section), name)) * factor
        return design, apply_overrides(design, plant_over)


def _impulse(t_s: float, sign: float) -> dict[str, Any]:
    return {'disturbances': [{'t_s': t_s, 'duration_s': IMPULSE_S,
                              'torque_nm': sign * IMPULSE_NM}]}


def _cases() -> tuple[StressCase, ...]:
    out = [StressCase('nominal', 'the paper scenario as it is')]
    for f in (0.65, 1.35):
        out.append(StressCase(f'mass_x{f:g}', f'body mass x{f:g}',
                              plant_factors={'plant.body_mass_kg': f}))
    for f in (0.7, 1.3):
        out.append(StressCase(f'com_x{f:g}', f'CoM distance x{f:g}',
                              plant_factors={'plant.com_distance_m': f}))
    for fm in (0.65, 1.35):
        for fc in (0.7, 1.3):
            out.append(StressCase(f'mass_x{fm:g}_com_x{fc:g}', f'body mass x{fm:g}, CoM x{fc:g}',
                                  plant_factors={'plant.body_mass_kg': fm,
                                                 'plant.com_distance_m': fc}))
    for tilt in (15.0, -15.0):
        for rate in (50.0, -50.0):
            out.append(StressCase(
                f'start_{tilt:+g}deg_{rate:+g}dps',
                f'released from {tilt:+g} deg at {rate:+g} deg/s',
                episode={'initial_state.theta_deg': tilt, 'initial_state.theta_dot_dps': rate}))
    for t_s in (0.0, 0.3, 1.0, 2.0, 5.0):
        for sign in (1.0, -1.0):
            if t_s == 2.0 and sign > 0.0:
                continue           # case1's and case2's own impulse: the 'nominal' case
            out.append(StressCase(
                f'impulse_{sign * IMPULSE_NM:+g}nm_at_{t_s:g}s',
                f'{sign * IMPULSE_NM:+g} N*m for {IMPULSE_S:g} s at t = {t_s:g} s',
                episode=_impulse(t_s, sign)))
    out.append(StressCase('dead_zone_0.15', 'actuator dead zone 0.15 N*m',
                          plant_values={'actuator.dead_zone_nm': 0.15}))
    out.append(StressCase('sensor_noise_x2', 'sensor noise std doubled',
                          plant_factors={'noise.sensor_std': 2.0}))
    return tuple(out)


#: The fixed list (module doc); names are stable, so reports can be compared across versions.
STRESS_CASES: tuple[StressCase, ...] = _cases()


def stress_cases(names: Sequence[str] | None = None) -> tuple[StressCase, ...]:
    """The cases called ``names`` (all when None), in :data:`STRESS_CASES` order."""
    if not names:
        return STRESS_CASES
    known = {c.name: c for c in STRESS_CASES}
    unknown = [n for n in names if n not in known]
    if len(set(names)) != len(names):
        msg = f'stress cases named twice: {sorted(n for n in set(names) if names.count(n) > 1)}'
        raise StressError(msg)
    if unknown:
        msg = f'unknown stress case(s) {unknown}; known: {", ".join(known)}'
        raise StressError(msg)
    return tuple(c for c in STRESS_CASES if c.name in set(names))


def stress_jobs(controllers: Sequence[str], cases: Sequence[StressCase],
                scenarios: Sequence[Any], seeds: Sequence[int],
                estimator_options: Mapping[str, Any] | None = None) -> list[EpisodeJob]:
    """Every (controller, case, scenario, seed) as a job, in that nesting order."""
    jobs = []
    est = dict(estimator_options) if estimator_options else None
    for name in controllers:
        for case in cases:
            for base in scenarios:
                design, plant = case.scenarios(base)
                jobs.extend(EpisodeJob(design, name, seed, {}, plant, est) for seed in seeds)
    return jobs


def run_stress(controllers: Sequence[str], cases: Sequence[StressCase],
               scenarios: Sequence[Any], seeds: Sequence[int], runner: Any, *,
               estimator_options: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Rows of :func:`balancebot_tuner.robustness.robust_metrics` and a summary per cell."""
    jobs = stress_jobs(controllers, cases, scenarios, seeds, estimator_options)
    rows = runner(jobs)
    if len(rows) != len(jobs):
        msg = f'the runner returned {len(rows)} rows for {len(jobs)} episodes'
        raise StressError(msg)
    per = len(scenarios) * len(seeds)
    out: dict[str, Any] = {'scenarios': [s.name for s in scenarios], 'seeds': list(seeds),
                           'estimator_options': dict(estimator_options or {}),
                           'cases': [{'name': c.name, 'description': c.description}
                                     for c in cases], 'controllers': {}}
    i = 0
    for name in controllers:
        cells = {}
        for case in cases:
            mine = rows[i:i + per]
            i += per
            cells[case.name] = {'summary': summarize(mine), 'episodes': mine}
        falls = sum(cell['summary']['falls'] for cell in cells.values())
        out['controllers'][name] = {'cases': cells, 'falls': falls,
                                    'episodes': per * len(cases),
                                    'cases_with_falls': [c for c, cell in cells.items()
                                                         if cell['summary']['falls']]}
    return out


def _fmt(summary: Mapping[str, Any]) -> str:
    n, falls = summary['episodes'], summary['falls']
    if falls == n:
        return f'**{falls}/{n}**'
    rmse = summary['tilt_rmse_deg']['mean']
    x = summary['x_rms_m']['mean']
    u = summary['effort_integral_nms']['mean']
    head = f'**{falls}/{n}**' if falls else f'{falls}/{n}'
    return f'{head} {rmse:.2f}° {x:.2f} m {u:.2f}'


def write_report(result: Mapping[str, Any], out_dir: Path) -> Path:
    """``stress.md`` and ``stress.json`` in ``out_dir``; returns the markdown path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / 'stress.json').write_text(cli.dump_json(result), encoding='utf-8')
    names = list(result['controllers'])
    lines = ['# Stress cases (balancebot_tuner.stress)', '',
             f'Scenarios {", ".join(result["scenarios"])}; episode seeds '
             f'{result["seeds"][0]}..{result["seeds"][-1]}; estimator options '
             f'{result["estimator_options"] or "none (the default TKJ filter)"}. Each cell: '
             'falls / episodes, then the mean tilt RMSE, x RMS and effort (integral of |u| dt, '
             'N·m·s) of the episodes that stayed up.', '',
             '| case | ' + ' | '.join(names) + ' |', '|---|' + '---|' * len(names)]
    for case in result['cases']:
        cells = [_fmt(result['controllers'][n]['cases'][case['name']]['summary'])
                 for n in names]
        lines.append(f'| {case["description"]} | ' + ' | '.join(cells) + ' |')
    lines.append('| **all cases: falls** | ' + ' | '.join(
        f'{result["controllers"][n]["falls"]}/{result["controllers"][n]["episodes"]}'
        for n in names) + ' |')
    path = out_dir / 'stress.md'
    path.write_text('\n'.join(lines) + '\n', encoding='utf-8')
    return path


def build_parser() -> argparse.ArgumentParser:
    """Argument parser of the stress CLI (module doc)."""
    parser = argparse.ArgumentParser(prog=PROG, description='Fixed stress cases the tuning '
                                     'never saw, every controller alike (docs/robustness.md).')
    parser.add_argument('--controllers', nargs='+', required=True, metavar='NAME')
    parser.add_argument('--scenarios', nargs='+', default=list(DEFAULT_SCENARIOS),
                        metavar='NAME|PATH')
    parser.add_argument('--cases', nargs='+', default=None, metavar='CASE',
                        help='stress case names (default: all of STRESS_CASES)')
    parser.add_argument('--seeds', type=int, default=5, metavar='N',
                        help='episode seeds per case and scenario (default 5)')
    parser.add_argument('--seed-start', type=int, default=DEFAULT_SEED_START,
                        help=f'first episode seed (default {DEFAULT_SEED_START})')
    parser.add_argument('--estimator', action='append', default=[], metavar='KEY=VALUE',
                        help='state estimator option for every episode (repeatable)')
    add_executor_arguments(parser, default_workers=None)
    parser.add_argument('--out', type=Path, required=True, metavar='DIR')
    cli.add_output_arguments(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point; returns the exit code (falls are results, not errors)."""
    args = build_parser().parse_args(argv)

    def body() -> int:
        cli.check_controllers(args.controllers)
        if args.seeds < 1:
            msg = f'--seeds must be >= 1, got {args.seeds}'
            raise StressError(msg)
        cases = stress_cases(args.cases)
        scenarios = [cli.load_scenario_arg(name) for name in args.scenarios]
        seeds = list(range(args.seed_start, args.seed_start + args.seeds))
        with open_executor(args.executor, args.workers, args.scheduler) as executor:
            result = run_stress(args.controllers, cases, scenarios, seeds,
                                make_runner(args.engine, executor, args.workers or 1),
                                estimator_options=cli.parse_options(args.estimator,
                                                                    'estimator option'))
        cli.print_result(result, write_report(result, args.out), args.json)
        return 0

    return cli.run_main(PROG, body)


if __name__ == '__main__':
    sys.exit(main())
