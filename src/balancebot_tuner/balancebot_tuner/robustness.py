"""Robustness of a controller: Monte Carlo over a plant family, and its region of attraction.

Every controller is DESIGNED from the nominal scenario (its LQR gains, fuzzy prior and limits
come from ``scenario``) and RUN on a perturbed true plant: mismatch changes only the simulated
plant, actuator and sensors (``EpisodeJob(design, ..., plant_scenario=true)``). Episodes run on
the batched engine by default (``--engine``, ``--executor process|dask``: executors.py).

Plant family (docs/robustness.md; every range overridable with ``--range NAME=LO:HI``):

============== ============================== ========= ==========================
name            scenario key                   kind      default range
============== ============================== ========= ==========================
body_mass       plant.body_mass_kg             relative  x [0.65, 1.35]
com_distance    plant.com_distance_m           relative  x [0.70, 1.30]
wheel_radius    plant.wheel_radius_m           relative  x [0.90, 1.10]
dead_zone       actuator.dead_zone_nm          absolute  [0, 0.15] N*m
torque_limit    actuator.torque_limit_nm       relative  x [0.75, 1.00]
sensor_noise    noise.sensor_std               relative  x [1.0, 2.0]
gyro_bias       sensors.gyro_bias_dps          absolute  [-2, 2] deg/s
command_delay   actuator.command_delay_steps   samples   {0, 1}
============== ============================== ========= ==========================

Draw ``i`` of family seed ``s`` uses ``default_rng(SeedSequence([FAMILY_STREAM, s, i]))``: the
draws depend only on the seed and the index, never on the controller or the order of the runs.
The region of attraction is found by bisection on the initial tilt (and, separately, the
initial tilt rate) of a disturbance-free episode, the recovery test being "did not fall and the
tilt stayed inside ``band_deg`` over the last second" for every ROA seed. The bisections of all
controllers advance in lockstep, so each round is one batch of episodes.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import sys
from collections.abc import Callable, Generator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from balancebot_node_helpers.cli import ArgumentParser

from balancebot_tuner import cli
from balancebot_tuner.batch_episode import EpisodeJob
from balancebot_tuner.executors import add_executor_arguments, map_episodes, open_executor

PROG = 'balancebot_tuner.robustness'
#: First word of every family draw's SeedSequence (keeps these streams apart from episode seeds).
FAMILY_STREAM = 0x0B0B


class RobustnessError(ValueError):
    """A robustness setting is invalid; the message names it."""


@dataclass(frozen=True)
class Perturbation:
    """One axis of the plant family.

    name : short name (CLI, report); key : dotted scenario key; lo, hi : range; relative : the
    drawn value multiplies the nominal one; integer : drawn as an integer in ``[lo, hi]``
    (inclusive); unit : for the report.
    """

    name: str
    key: str
    lo: float
    hi: float
    relative: bool = False
    integer: bool = False
    unit: str = ''

    def check(self) -> None:
        """Raise :class:`RobustnessError` for a non-finite or empty range."""
        if not (math.isfinite(self.lo) and math.isfinite(self.hi) and self.lo <= self.hi):
            msg = (f'perturbation {self.name!r}: range [{self.lo}, {self.hi}] '
                   'is not a finite lo <= hi')
            raise RobustnessError(msg)
        if self.relative and self.lo <= 0.0:
            msg = f'perturbation {self.name!r}: a relative range must be > 0, got {self.lo}'
            raise RobustnessError(msg)


DEFAULT_FAMILY: tuple[Perturbation, ...] = (
    Perturbation('body_mass', 'plant.body_mass_kg', 0.65, 1.35, relative=True, unit='x'),
    Perturbation('com_distance', 'plant.com_distance_m', 0.70, 1.30, relative=True, unit='x'),
    Perturbation('wheel_radius', 'plant.wheel_radius_m', 0.90, 1.10, relative=True, unit='x'),
    Perturbation('dead_zone', 'actuator.dead_zone_nm', 0.0, 0.15, unit='N*m'),
    Perturbation('torque_limit', 'actuator.torque_limit_nm', 0.75, 1.0, relative=True, unit='x'),
    Perturbation('sensor_noise', 'noise.sensor_std', 1.0, 2.0, relative=True, unit='x'),
    Perturbation('gyro_bias', 'sensors.gyro_bias_dps', -2.0, 2.0, unit='deg/s'),
    Perturbation('command_delay', 'actuator.command_delay_steps', 0, 1, integer=True,
                 unit='samples'),
)


def family_with(ranges: Mapping[str, tuple[float, float]],
                family: Sequence[Perturbation] = DEFAULT_FAMILY) -> tuple[Perturbation, ...]:
    """``family`` with the ranges of ``ranges`` (name -> (lo, hi)) replaced; names checked."""
    names = {p.name for p in family}
    unknown = sorted(set(ranges) - names)
    if unknown:
        msg = f'unknown perturbation(s) {unknown}; known: {sorted(names)}'
        raise RobustnessError(msg)
    out = tuple(dataclasses.replace(p, lo=float(ranges[p.name][0]), hi=float(ranges[p.name][1]))
                if p.name in ranges else p for p in family)
    for p in out:
        p.check()
    return out


def draw_family(family: Sequence[Perturbation], seed: int, index: int) -> dict[str, float]:
    """Draw ``index`` of family seed ``seed``: perturbation name -> value (deterministic)."""
    rng = np.random.default_rng(np.random.SeedSequence([FAMILY_STREAM, int(seed), int(index)]))
    draw: dict[str, float] = {}
    for p in family:
        if p.integer:
            draw[p.name] = float(rng.integers(int(p.lo), int(p.hi) + 1))
        else:
            draw[p.name] = float(rng.uniform(p.lo, p.hi))
    return draw


def _get(scenario: Any, dotted: str) -> Any:
    obj = scenario
    for part in dotted.split('.'):
        obj = getattr(obj, part)
    return obj


def perturbed_scenario(scenario: Any, family: Sequence[Perturbation],
                       draw: Mapping[str, float]) -> Any:
    """The true-plant scenario of ``draw`` (the design ``scenario`` is left as it is)."""
    from balancebot_sim.scenario import apply_overrides

    overrides: dict[str, Any] = {}
    for p in family:
        value = draw[p.name]
        if p.integer:
            overrides[p.key] = int(value)
        elif p.relative:
            nominal = _get(scenario, p.key)
            overrides[p.key] = (0.0 if nominal is None else float(nominal)) * value
        else:
            overrides[p.key] = value
    return apply_overrides(scenario, overrides)


def robust_metrics(traj: Any) -> dict[str, Any]:
    """Tilt RMSE, x RMS, effort, fall and the last second's largest tilt of one trajectory."""
    from balancebot_tuner.metrics import episode_metrics

    m = episode_metrics(traj)
    t = np.asarray(traj.t_s)
    tail = t >= t[-1] - 1.0
    return {'tilt_rmse_deg': m['tilt_rmse_deg'], 'x_rms_m': m['x_rms_m'],
            'effort_integral_nms': m['effort_integral_nms'], 'fell': bool(m['fell']),
            'tail_max_abs_tilt_deg': float(np.degrees(np.max(np.abs(
                np.asarray(traj.state)[tail, 2]))))}


Runner = Callable[[Sequence[EpisodeJob]], list[dict[str, Any]]]


def make_runner(engine: str = 'batch', executor: Any = None, workers: int = 1) -> Runner:
    """Jobs -> :func:`robust_metrics` rows, in order (executors.map_episodes)."""
    return functools.partial(_run_jobs, engine, executor, workers)


def _run_jobs(engine: str, executor: Any, workers: int,
              jobs: Sequence[EpisodeJob]) -> list[dict[str, Any]]:
    return map_episodes(jobs, robust_metrics, engine=engine, executor=executor,
                        workers=workers)


def monte_carlo(controllers: Sequence[str], scenario: Any, family: Sequence[Perturbation], *,
                draws: int, family_seed: int, episode_seed_start: int,
                runner: Runner, options: Mapping[str, Mapping[str, Any]] | None = None,
                ) -> dict[str, Any]:
    """``draws`` plant draws, the same for every controller; per-draw metrics and aggregates."""
    draw_list = [draw_family(family, family_seed, i) for i in range(draws)]
    plants = [perturbed_scenario(scenario, family, d) for d in draw_list]
    jobs = [EpisodeJob(scenario, name, episode_seed_start + i,
                       dict((options or {}).get(name, {})), plant)
            for name in controllers for i, plant in enumerate(plants)]
    rows = runner(jobs)
    out: dict[str, Any] = {'draws': draw_list, 'controllers': {}}
    for c, name in enumerate(controllers):
        mine = rows[c * draws:(c + 1) * draws]
        out['controllers'][name] = {'episodes': mine, 'summary': summarize(mine)}
    return out


def summarize(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Fall rate; mean/std/worst tilt RMSE, x RMS, effort over the episodes that did not fall."""
    kept = [r for r in rows if not r['fell']]
    out: dict[str, Any] = {'episodes': len(rows), 'falls': len(rows) - len(kept),
                           'fall_rate': (len(rows) - len(kept)) / max(len(rows), 1)}
    for key in ('tilt_rmse_deg', 'x_rms_m', 'effort_integral_nms'):
        vals = np.array([r[key] for r in kept], dtype=float)
        out[key] = ({'mean': float(vals.mean()), 'std': float(vals.std()),
                     'worst': float(vals.max())} if vals.size else
                    {'mean': None, 'std': None, 'worst': None})
    return out


def recovers(rows: Sequence[Mapping[str, Any]], band_deg: float) -> bool:
    """True when no episode fell and every one ended inside ``band_deg`` (its last second)."""
    return all(not r['fell'] and r['tail_max_abs_tilt_deg'] <= band_deg for r in rows)


Bisection = Generator[float, bool, tuple[float, float | None]]


def bisection(lo: float, hi: float, tol: float) -> Bisection:
    """Bisection for the largest value in ``[lo, hi]`` that passes a monotone test.

    A generator: it yields the value to test and is sent the outcome; it returns ``(good,
    bad)`` with ``bad - good <= tol`` (``bad`` None when ``hi`` passes). ``lo`` failing raises.
    """
    if not (tol > 0.0 and lo < hi):
        msg = f'bisection needs lo < hi and tol > 0, got lo={lo}, hi={hi}, tol={tol}'
        raise RobustnessError(msg)
    if not (yield lo):
        msg = f'no region of attraction: the controller does not recover even from {lo}'
        raise RobustnessError(msg)
    if (yield hi):
        return hi, None
    good, bad = lo, hi
    while bad - good > tol:
        mid = 0.5 * (good + bad)
        if (yield mid):
            good = mid
        else:
            bad = mid
    return good, bad


def run_lockstep(searches: Sequence[Bisection],
                 test: Callable[[list[tuple[int, float]]], list[bool]],
                 ) -> list[tuple[float, float | None]]:
    """Advance every bisection together: each round ``test([(search, value), ...])`` once."""
    results: dict[int, tuple[float, float | None]] = {}
    pending = {i: next(g) for i, g in enumerate(searches)}
    while pending:
        queries = sorted(pending.items())
        outcomes = test(queries)
        pending = {}
        for (i, _), ok in zip(queries, outcomes, strict=True):
            try:
                pending[i] = searches[i].send(bool(ok))
            except StopIteration as stop:
                results[i] = stop.value
    return [results[i] for i in range(len(searches))]


def bisect_limit(ok: Callable[[float], bool], lo: float, hi: float, tol: float,
                 ) -> tuple[float, float | None]:
    """Largest value in ``[lo, hi]`` for which ``ok`` holds (one :func:`bisection`)."""
    return run_lockstep([bisection(lo, hi, tol)], lambda q: [ok(v) for _, v in q])[0]


@dataclass(frozen=True)
class RoaSettings:
    """Region-of-attraction search (disturbance-free episodes of ``duration_s``)."""

    seeds: tuple[int, ...] = (0, 1)
    duration_s: float = 5.0
    band_deg: float = 3.0
    tilt_max_deg: float = 44.0
    rate_max_dps: float = 400.0
    tilt_tol_deg: float = 0.5
    rate_tol_dps: float = 5.0


def regions_of_attraction(controllers: Sequence[str], scenario: Any, settings: RoaSettings,
                          runner: Runner) -> dict[str, dict[str, Any]]:
    """Per controller: largest initial tilt (deg, zero rate) and tilt rate (deg/s, zero tilt)."""
    from balancebot_sim.scenario import apply_overrides

    quiet = apply_overrides(dataclasses.replace(scenario, disturbances=()),
                            {'duration_s': settings.duration_s})
    # search 2c: tilt of controller c; 2c + 1: its tilt rate
    searches = []
    for _ in controllers:
        searches.append(bisection(0.0, settings.tilt_max_deg, settings.tilt_tol_deg))
        searches.append(bisection(0.0, settings.rate_max_dps, settings.rate_tol_dps))

    def test(queries: list[tuple[int, float]]) -> list[bool]:
        jobs = []
        for i, value in queries:
            theta, rate = (value, 0.0) if i % 2 == 0 else (0.0, value)
            start = apply_overrides(quiet, {'initial_state.theta_deg': theta,
                                            'initial_state.theta_dot_dps': rate})
            jobs += [EpisodeJob(start, controllers[i // 2], s) for s in settings.seeds]
        rows = runner(jobs)
        n = len(settings.seeds)
        return [recovers(rows[q * n:(q + 1) * n], settings.band_deg)
                for q in range(len(queries))]

    found = run_lockstep(searches, test)
    return {name: {'tilt_deg': found[2 * c][0], 'tilt_fail_deg': found[2 * c][1],
                   'rate_dps': found[2 * c + 1][0], 'rate_fail_dps': found[2 * c + 1][1]}
            for c, name in enumerate(controllers)}


def mass_com_grid(controllers: Sequence[str], scenario: Any, *, factors: Sequence[float],
                  seed: int, runner: Runner) -> dict[str, Any]:
    """Tilt RMSE (NaN where it fell) over body mass x CoM distance factors, per controller."""
    from balancebot_sim.scenario import apply_overrides

    plants = [[apply_overrides(scenario, {
        'plant.body_mass_kg': scenario.plant.body_mass_kg * fm,
        'plant.com_distance_m': scenario.plant.com_distance_m * fc}) for fc in factors]
        for fm in factors]
    flat = [p for row in plants for p in row]
    rows = runner([EpisodeJob(scenario, name, seed, None, p)
                   for name in controllers for p in flat])
    out: dict[str, Any] = {'factors': list(factors), 'controllers': {}}
    for c, name in enumerate(controllers):
        mine = rows[c * len(flat):(c + 1) * len(flat)]
        grid = np.array([math.nan if r['fell'] else r['tilt_rmse_deg'] for r in mine])
        out['controllers'][name] = grid.reshape(len(factors), len(factors)).tolist()
    return out


def write_report(result: Mapping[str, Any], out_dir: Path) -> Path:
    """robustness.md (tables) next to robustness.json and the figures."""
    lines = ['# Robustness', '',
             f"Scenario `{result['scenario']}`, {result['draws']} plant draws (family seed "
             f"{result['family_seed']}, episode seeds from {result['episode_seed_start']}); "
             'every controller designed on the nominal scenario. Tilt RMSE, x RMS and effort '
             'over the episodes that did not fall.', '',
             '| controller | falls | tilt RMSE deg mean (worst) | x RMS m mean | effort N*m*s '
             'mean | ROA tilt deg | ROA rate deg/s |', '|---|---|---|---|---|---|---|']
    for name, res in result['monte_carlo']['controllers'].items():
        s = res['summary']
        roa = result['roa'].get(name, {})

        def fmt(entry: Mapping[str, Any], key: str = 'mean') -> str:
            value = entry[key]
            return '-' if value is None else f'{value:.3g}'

        lines.append(
            f"| {name} | {s['falls']}/{s['episodes']} | {fmt(s['tilt_rmse_deg'])} "
            f"({fmt(s['tilt_rmse_deg'], 'worst')}) | {fmt(s['x_rms_m'])} | "
            f"{fmt(s['effort_integral_nms'])} | {roa.get('tilt_deg', '-'):.3g} | "
            f"{roa.get('rate_dps', '-'):.3g} |")
    lines += ['', 'Family (name, scenario key, range):', '']
    lines += [f"- `{p['name']}` {p['key']}: [{p['lo']:g}, {p['hi']:g}] {p['unit']}"
              + (' (relative)' if p['relative'] else '') for p in result['family']]
    lines += ['', 'Figures: ' + ', '.join(f'`{f}`' for f in result.get('figures', []))]
    path = out_dir / 'robustness.md'
    path.write_text('\n'.join(lines) + '\n', encoding='utf-8')
    return path


def plot_figures(result: Mapping[str, Any], out_dir: Path) -> list[str]:
    """Fall rate / RMSE against each perturbation, the mass x CoM heat map, ROA bars (PNG)."""
    import matplotlib.pyplot as plt

    names = list(result['monte_carlo']['controllers'])
    draws = result['monte_carlo']['draws']
    family = [p for p in result['family'] if p['hi'] > p['lo']]
    files = []
    fig, axes = plt.subplots(2, len(family), figsize=(3.0 * len(family), 5.5), squeeze=False)
    for j, p in enumerate(family):
        values = np.array([d[p['name']] for d in draws])
        edges = np.linspace(p['lo'], p['hi'], 5)
        centres = 0.5 * (edges[1:] + edges[:-1])
        bins = np.clip(np.digitize(values, edges[1:-1]), 0, len(centres) - 1)
        for name in names:
            rows = result['monte_carlo']['controllers'][name]['episodes']
            fell = np.array([r['fell'] for r in rows])
            rmse = np.array([math.nan if r['fell'] else r['tilt_rmse_deg'] for r in rows])
            rate = [fell[bins == b].mean() if np.any(bins == b) else math.nan
                    for b in range(len(centres))]
            axes[0, j].plot(centres, rate, marker='o', label=name)
            axes[1, j].plot(values, rmse, '.', label=name)
        axes[0, j].set_title(f"{p['name']} [{p['unit']}]", fontsize=9)
        axes[1, j].set_xlabel(p['name'], fontsize=8)
    axes[0, 0].set_ylabel('fall rate')
    axes[1, 0].set_ylabel('tilt RMSE, deg')
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / 'perturbations.png', dpi=110)
    plt.close(fig)
    files.append('perturbations.png')

    grid = result['grid']
    factors = grid['factors']
    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 3.2), squeeze=False)
    finite = [v for n in names for row in grid['controllers'][n] for v in row
              if v is not None and math.isfinite(v)]
    vmax = max(finite) if finite else 1.0
    for j, name in enumerate(names):
        data = np.array(grid['controllers'][name], dtype=float)
        ax = axes[0, j]
        image = ax.imshow(data, origin='lower', vmin=0.0, vmax=vmax, cmap='viridis')
        for (a, b), v in np.ndenumerate(data):
            fell = not math.isfinite(v)
            ax.text(b, a, 'fell' if fell else f'{v:.1f}', ha='center', va='center',
                    fontsize=7, color='red' if fell else 'w')
        ax.set_xticks(range(len(factors)), [f'{f:g}' for f in factors], fontsize=7)
        ax.set_yticks(range(len(factors)), [f'{f:g}' for f in factors], fontsize=7)
        ax.set_xlabel('CoM distance x')
        ax.set_title(name, fontsize=9)
    axes[0, 0].set_ylabel('body mass x')
    fig.colorbar(image, ax=axes.ravel().tolist(), label='tilt RMSE, deg')
    fig.savefig(out_dir / 'mass_com_rmse.png', dpi=110)
    plt.close(fig)
    files.append('mass_com_rmse.png')

    fig, axes = plt.subplots(1, 2, figsize=(8, 3))
    roa = result['roa']
    axes[0].bar(names, [roa[n]['tilt_deg'] for n in names])
    axes[0].set_ylabel('largest initial tilt, deg')
    axes[1].bar(names, [roa[n]['rate_dps'] for n in names])
    axes[1].set_ylabel('largest initial tilt rate, deg/s')
    for ax in axes:
        ax.tick_params(axis='x', labelrotation=30, labelsize=8)
    fig.tight_layout()
    fig.savefig(out_dir / 'roa.png', dpi=110)
    plt.close(fig)
    files.append('roa.png')
    return files


def parse_ranges(pairs: Sequence[str]) -> dict[str, tuple[float, float]]:
    """``['body_mass=0.7:1.3', ...]`` -> {name: (lo, hi)}."""
    out: dict[str, tuple[float, float]] = {}
    for pair in pairs:
        name, sep, rest = pair.partition('=')
        lo, sep2, hi = rest.partition(':')
        try:
            if not (sep and sep2):
                raise ValueError
            out[name.strip()] = (float(lo), float(hi))
        except ValueError:
            msg = f'--range {pair!r} must look like NAME=LO:HI'
            raise RobustnessError(msg) from None
    return out


def build_parser() -> argparse.ArgumentParser:
    """Argument parser of the robustness CLI."""
    parser = ArgumentParser(
        prog=PROG, description='Monte Carlo over a plant family and the region of attraction '
        'of each controller (docs/robustness.md).')
    parser.add_argument('--controllers', nargs='+', required=True, metavar='NAME')
    parser.add_argument('--scenario', default='case1', metavar='NAME|PATH')
    parser.add_argument('--seeds', type=int, default=20, metavar='N',
                        help='plant draws (one episode seed each; default 20)')
    parser.add_argument('--family-seed', type=int, default=1000,
                        help='seed of the plant draws (default 1000; tuning uses others)')
    parser.add_argument('--seed-start', type=int, default=1000,
                        help='first episode (noise) seed (default 1000)')
    parser.add_argument('--range', dest='ranges', action='append', default=[],
                        metavar='NAME=LO:HI', help='override a family range (repeatable)')
    parser.add_argument('--grid', type=float, nargs='+', default=[0.65, 0.8, 1.0, 1.2, 1.35],
                        metavar='F', help='mass x CoM factors of the heat map')
    parser.add_argument('--roa-seeds', type=int, default=2, metavar='N')
    add_executor_arguments(parser, default_workers=None)
    parser.add_argument('--out', type=Path, required=True, metavar='DIR')
    parser.add_argument('--no-plots', action='store_true')
    cli.add_output_arguments(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point; returns the exit code."""
    args = build_parser().parse_args(argv)

    def body() -> int:
        cli.check_controllers(args.controllers)
        if args.seeds < 1 or args.roa_seeds < 1:
            msg = f'--seeds and --roa-seeds must be >= 1, got {args.seeds}, {args.roa_seeds}'
            raise RobustnessError(msg)
        scenario = cli.load_scenario_arg(args.scenario)
        family = family_with(parse_ranges(args.ranges))
        args.out.mkdir(parents=True, exist_ok=True)
        result: dict[str, Any] = {
            'scenario': scenario.name, 'draws': args.seeds, 'family_seed': args.family_seed,
            'episode_seed_start': args.seed_start,
            'family': [dataclasses.asdict(p) for p in family]}
        workers = args.workers or 1
        with open_executor(args.executor, args.workers, args.scheduler) as executor:
            runner = make_runner(args.engine, executor, workers)
            result['monte_carlo'] = monte_carlo(
                args.controllers, scenario, family, draws=args.seeds,
                family_seed=args.family_seed, episode_seed_start=args.seed_start,
                runner=runner)
            roa = RoaSettings(seeds=tuple(range(args.seed_start,
                                                args.seed_start + args.roa_seeds)))
            result['roa'] = regions_of_attraction(args.controllers, scenario, roa, runner)
            result['grid'] = mass_com_grid(args.controllers, scenario, factors=args.grid,
                                           seed=args.seed_start, runner=runner)
        result['figures'] = [] if args.no_plots else plot_figures(result, args.out)
        (args.out / 'robustness.json').write_text(cli.dump_json(result), encoding='utf-8')
        cli.print_result(result, write_report(result, args.out), args.json)
        return 0

    try:
        return cli.run_main(PROG, body)
    except RobustnessError as exc:
        print(f'{PROG}: error: {exc}', file=sys.stderr)
        return cli.EXIT_USAGE


if __name__ == '__main__':
    sys.exit(main())
