"""Fair tuning: ONE MJaya search, ONE objective, ONE training set and budget for every controller.

    python -m balancebot_tuner.fair --controllers lqr pid mjaya-dflc --population 20 \
        --iterations 30 --seeds 2 --draws 5 --out DIR [--write-defaults PATH] \
        [--params-copy PATH] [--workers N] [--executor process|dask [--scheduler ADDR]] [--json]

Every controller is tuned by the same :class:`balancebot_tuner.mjaya.MJaya` engine (same
population P, iterations K, optimizer seed, ``p_second_worst``, greedy rule, search in log10 of
the variables) on the same objective and training set; only the search space differs
(:data:`SPACES`, boxes documented in docs/tuning.md):

=========== ============================================ ===================================
controller   variables                                    box (searched in log10)
=========== ============================================ ===================================
lqr          Q = diag(q_x, q_x_dot, q_theta, q_theta_dot), every q in [1e-4, 1e5];
             R = r                                        r in [0.1, 10]
pid          kp_theta, kd_theta, kp_x, kd_x (ki = 0)      [1, 100], [0.05, 10], [0.01, 5],
                                                          [0.01, 5]
fuzzy        eta_w, eta_c, eta_sigma (what ``tuner``      Table 1: [1e-4, 1e-2], [1e-4, 5e-3],
             tunes through its service call)              [1e-5, 1e-3]
=========== ============================================ ===================================

Objective (the robust version of eq 15): the mean of J (``ObjectiveWeights()`` defaults,
q_theta 1/rad, q_x 0.2/m, r_u 0.01/(N*m), q_d 1/rad; falls penalised as in objective.py) over
the training set: scenarios (default case1, case2) x noise seeds (default 2000, 2001) x plants
(the nominal plant and ``--draws`` (default 5) draws of the robustness family,
balancebot_tuner.robustness, family seed 2000): 24 episodes per candidate by default. Every
controller is DESIGNED from the nominal scenario and RUN on the drawn plant (model mismatch, as
in robustness.py).

Held-out evaluation (never seen by the search; disjointness checked and written out): the
nominal plant on episode seeds 100-107 per scenario, and ``--eval-draws`` draws of family seed
1000 (the robustness CLI's default) per scenario, episode seeds 100-107 in turn. For every
controller: tilt RMSE, x RMS, effort (integral of abs(u) dt), fall rate and J, for the tuned
values and for the reference values (lqr/pid: the shipped defaults at run time; fuzzy: the
default learning rates of data/default_eta.yaml).

Writes into ``--out``: ``results.json``, ``results.md``, ``defaults.yaml`` (the defaults of this
run, the format of balancebot_control/data/fair_defaults.yaml) and, per fuzzy controller,
``tuned_eta_<name>.yaml`` (ROS 2 parameters file, tune.write_params_file). ``--write-defaults
PATH`` merges the tuned sections into PATH (refused when PATH holds sections tuned under another
protocol: budget, objective, training or evaluation set); ``--params-copy PATH`` also writes the
``mjaya-dflc`` learning rates there (the shipped data/tuned_eta.yaml).
"""

from __future__ import annotations

import argparse
import datetime
import functools
import json
import math
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from balancebot_node_helpers.cli import ArgumentParser

from balancebot_tuner import cli
from balancebot_tuner.batch_episode import EpisodeJob
from balancebot_tuner.executors import (
    add_executor_arguments,
    cluster_workers,
    map_episodes,
    open_executor,
)
from balancebot_tuner.mjaya import (
    DEFAULT_LIPSCHITZ,
    ETA_LOWER,
    ETA_NAMES,
    ETA_UPPER,
    Bounds,
    MJaya,
    MJayaConfig,
)
from balancebot_tuner.objective import ObjectiveWeights, trajectory_cost

PROG = 'balancebot_tuner.fair'
FORMAT_VERSION = 1
#: Training plant draws: robustness family seed (the evaluation uses EVAL_FAMILY_SEED).
TRAIN_FAMILY_SEED = 2000
TRAIN_SEED_START = 2000
#: Held-out evaluation: episode seeds 100-107 and the robustness CLI's default family seed.
EVAL_SEEDS = tuple(range(100, 108))
EVAL_FAMILY_SEED = 1000
#: L_J of eq (23) for spaces that are not learning rates: the step-size cap does not apply.
NO_STEP_CAP = 1e-12
FUZZY = ('dflc', 'mjaya-dflc', 't1fnn', 'fcmac')
LQR_NAMES = ('q_x', 'q_x_dot', 'q_theta', 'q_theta_dot', 'r')
PID_NAMES = ('kp_theta', 'kd_theta', 'kp_x', 'kd_x')


class FairError(ValueError):
    """A fair-tuning option or a defaults file is inconsistent; the message names it."""


@dataclass(frozen=True)
class SearchSpace:
    """Variables of one controller: names, box (natural units), how they become options."""

    kind: str                      # 'lqr' | 'pid' | 'eta'
    names: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]

    def bounds(self) -> Bounds:
        """MJaya box bounds."""
        return Bounds(lower=self.lower, upper=self.upper, names=self.names)

    def lipschitz(self) -> float:
        """L_J of eq (23): the learning-rate cap applies to eta only."""
        return DEFAULT_LIPSCHITZ if self.kind == 'eta' else NO_STEP_CAP

    def options(self, x: Sequence[float]) -> dict[str, Any]:
        """Controller options (registry factory keywords) of the vector ``x``."""
        v = dict(zip(self.names, (float(a) for a in x), strict=True))
        if self.kind == 'lqr':
            return {'q': [v['q_x'], v['q_x_dot'], v['q_theta'], v['q_theta_dot']], 'r': v['r']}
        return v


SPACES: dict[str, SearchSpace] = {
    'lqr': SearchSpace('lqr', LQR_NAMES, (1e-4, 1e-4, 1e-4, 1e-4, 0.1),
                       (1e5, 1e5, 1e5, 1e5, 10.0)),
    'pid': SearchSpace('pid', PID_NAMES, (1.0, 0.05, 0.01, 0.01), (100.0, 10.0, 5.0, 5.0)),
    **{name: SearchSpace('eta', ETA_NAMES, ETA_LOWER, ETA_UPPER) for name in FUZZY},
}


def reference_values(controller: str, scenario: Any) -> dict[str, float]:
    """Values the tuned ones are compared with (lqr/pid: shipped defaults; fuzzy: default eta)."""
    if controller == 'lqr':
        from balancebot_control.lqr import DEFAULT_Q, DEFAULT_R
        return dict(zip(LQR_NAMES, (*DEFAULT_Q, DEFAULT_R), strict=True))
    if controller == 'pid':
        from balancebot_control.pid import DEFAULT_GAINS
        return {k: float(DEFAULT_GAINS[k]) for k in PID_NAMES}
    from balancebot_tuner.tune import default_eta
    eta = default_eta('dflc' if controller == 'mjaya-dflc' else controller, scenario)
    if eta is None:
        msg = f'{controller}: no default learning rates found'
        raise FairError(msg)
    return eta


# ------------------------------------------------------------------------ episode sets
@dataclass(frozen=True)
class EpisodeSet:
    """Scenarios x (seed, plant) pairs; every controller sees exactly these episodes."""

    scenarios: tuple[str, ...]
    seeds: tuple[int, ...]
    family_seed: int
    draws: int
    include_nominal: bool
    cross: bool          # training: every seed on every plant; evaluation: draw i -> seed i % n

    def describe(self) -> dict[str, Any]:
        """Plain dict for the outputs and the fairness checks."""
        return {'scenarios': list(self.scenarios), 'seeds': list(self.seeds),
                'family_seed': self.family_seed, 'draws': self.draws,
                'include_nominal': self.include_nominal, 'cross': self.cross,
                'episodes_per_candidate': len(self.cells())}

    def cells(self) -> list[tuple[int, int | None, int]]:
        """(scenario index, draw index or None = nominal, seed) of every episode."""
        plants: list[int | None] = ([None] if self.include_nominal else []) + list(
            range(self.draws))
        out = []
        for s in range(len(self.scenarios)):
            for p_i, draw in enumerate(plants):
                if self.cross:
                    out += [(s, draw, seed) for seed in self.seeds]
                else:
                    out.append((s, draw, self.seeds[p_i % len(self.seeds)]))
        return out


class Jobs:
    """The EpisodeJobs of an :class:`EpisodeSet` for any controller and options."""

    def __init__(self, episodes: EpisodeSet) -> None:
        from balancebot_sim.scenario import load_scenario

        from balancebot_tuner.robustness import DEFAULT_FAMILY, draw_family, perturbed_scenario

        self.episodes = episodes
        self.designs = [load_scenario(n) for n in episodes.scenarios]
        self.draws = [draw_family(DEFAULT_FAMILY, episodes.family_seed, i)
                      for i in range(episodes.draws)]
        self.plants = [[perturbed_scenario(d, DEFAULT_FAMILY, dr) for dr in self.draws]
                       for d in self.designs]
        self.cells = episodes.cells()

    def jobs(self, controller: str, options: Mapping[str, Any]) -> list[EpisodeJob]:
        """One job per cell, the controller designed from the nominal scenario."""
        return [EpisodeJob(self.designs[s], controller, seed, dict(options),
                           None if draw is None else self.plants[s][draw])
                for s, draw, seed in self.cells]


def _train_cost(weights: ObjectiveWeights, traj: Any) -> float:
    """Worker side: J of one training episode."""
    return trajectory_cost(traj, weights)


def _eval_row(weights: ObjectiveWeights, traj: Any) -> dict[str, Any]:
    """Worker side: tilt RMSE, x RMS, effort, fall and J of one evaluation episode."""
    from balancebot_tuner.robustness import robust_metrics

    row = robust_metrics(traj)
    row.pop('tail_max_abs_tilt_deg', None)
    row['j'] = trajectory_cost(traj, weights)
    return row


Runner = Callable[[Sequence[EpisodeJob], Callable[[Any], Any]], list[Any]]


def summarize_rows(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Means over a block: J and fall rate over all episodes, RMSE/x RMS/effort over non-falls."""
    kept = [r for r in rows if not r['fell']]

    def mean(key: str) -> float | None:
        return float(np.mean([r[key] for r in kept])) if kept else None

    return {'episodes': len(rows), 'falls': len(rows) - len(kept),
            'fall_rate': (len(rows) - len(kept)) / max(len(rows), 1),
            'tilt_rmse_deg': mean('tilt_rmse_deg'), 'x_rms_m': mean('x_rms_m'),
            'effort_nms': mean('effort_integral_nms'),
            'j': float(np.mean([r['j'] for r in rows]))}


def evaluate_values(controller: str, options: Mapping[str, Any], nominal: Jobs, draws: Jobs,
                    *, run: Runner, weights: ObjectiveWeights) -> dict[str, Any]:
    """Held-out blocks ``nominal/<scenario>``, ``draws/<scenario>`` and ``draws/all``."""
    reduce = functools.partial(_eval_row, weights)
    out: dict[str, Any] = {}
    for label, jobs in (('nominal', nominal), ('draws', draws)):
        rows = run(jobs.jobs(controller, options), reduce)
        for s, name in enumerate(jobs.episodes.scenarios):
            out[f'{label}/{name}'] = summarize_rows(
                [r for r, (si, _d, _seed) in zip(rows, jobs.cells, strict=True) if si == s])
        if label == 'draws':
            out['draws/all'] = summarize_rows(rows)
    return out


# ----------------------------------------------------------------------------- search
def tune_controller(controller: str, config: MJayaConfig, optimizer_seed: int, training: Jobs,
                    *, run: Runner, weights: ObjectiveWeights,
                    progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """MJaya over the controller's space on the training set; best values and history."""
    space = SPACES[controller]
    cfg = MJayaConfig(**{**config.__dict__, 'lipschitz': space.lipschitz()})
    opt = MJaya(space.bounds(), cfg, np.random.default_rng(optimizer_seed))
    reduce = functools.partial(_train_cost, weights)
    n = len(training.cells)
    while not opt.done:
        cand = opt.ask()
        jobs = [j for x in cand for j in training.jobs(controller, space.options(x))]
        costs = np.asarray(run(jobs, reduce), dtype=float).reshape(len(cand), n)
        record = opt.tell(costs.mean(axis=1))
        if progress is not None:
            progress(f'{controller}: iteration {record.iteration + 1}/{cfg.iterations}, '
                     f'best J {record.best_ever_j:.6g}, mean J {record.mean_j:.6g}')
    res = opt.result()
    return {'values': dict(zip(space.names, res.best_eta.tolist(), strict=True)),
            'j_train': res.best_j, 'evaluations': res.evaluations,
            'history': [{'iteration': r.iteration, 'best_ever_j': r.best_ever_j,
                         'mean_j': r.mean_j} for r in res.history]}


def train_cost(controller: str, values: Mapping[str, float], training: Jobs, run: Runner,
               weights: ObjectiveWeights) -> float:
    """Training-set J of given values (the reference values' J, same set as the search)."""
    space = SPACES[controller]
    x = [values[k] for k in space.names]
    costs = run(training.jobs(controller, space.options(x)),
                functools.partial(_train_cost, weights))
    return float(np.mean(costs))


# ----------------------------------------------------------------------------- protocol
def protocol(config: MJayaConfig, optimizer_seed: int, weights: ObjectiveWeights,
             training: EpisodeSet, evaluation: dict[str, Any]) -> dict[str, Any]:
    """What must be equal for every controller of a fair comparison (checked on merge)."""
    mj = {k: v for k, v in config.__dict__.items() if k != 'lipschitz'}
    return {'format': FORMAT_VERSION,
            'mjaya': {**mj, 'optimizer_seed': optimizer_seed,
                      'evaluations_per_controller': config.population * config.iterations},
            'objective': weights.as_dict(), 'training': training.describe(),
            'evaluation': evaluation}


def check_fairness(result: Mapping[str, Any]) -> list[str]:
    """Problems of a results/defaults dict (empty list: fair). Used by the CLI and the tests."""
    problems = []
    proto = result['protocol']
    train, ev = proto['training'], proto['evaluation']
    overlap = set(train['seeds']) & set(ev['seeds'])
    if overlap:
        problems.append(f'training seeds overlap evaluation seeds: {sorted(overlap)}')
    if train['draws'] and ev['draws'] and train['family_seed'] == ev['family_seed']:
        problems.append(f"training and evaluation draw the same family seed "
                        f"{train['family_seed']}")
    for name, section in result['controllers'].items():
        if section.get('protocol_digest') != protocol_digest(proto):
            problems.append(f'{name}: tuned under another protocol')
    return problems


def protocol_digest(proto: Mapping[str, Any]) -> str:
    """Short content hash of a protocol dict (canonical JSON)."""
    import hashlib
    text = json.dumps(proto, sort_keys=True, separators=(',', ':'))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def git_commit() -> str:
    """HEAD of the checkout this module lives in ('unknown' outside git)."""
    try:
        out = subprocess.run(['git', 'rev-parse', 'HEAD'], cwd=Path(__file__).parent,
                             capture_output=True, text=True, check=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return 'unknown'
    return out.stdout.strip()


# ------------------------------------------------------------------------------ outputs
DEFAULTS_HEADER = """\
# Controller defaults produced by the fair tuning procedure (python -m balancebot_tuner.fair,
# docs/tuning.md). lqr.DEFAULT_Q / DEFAULT_R and pid.DEFAULT_GAINS are read from this file;
# the mjaya-dflc learning rates are also written to tuned_eta.yaml (tested equal).
# protocol: the budget, objective, training and evaluation set shared by every section.
"""


def defaults_document(result: Mapping[str, Any]) -> dict[str, Any]:
    """The defaults-file content of a run: protocol + one section per controller."""
    return {'protocol': result['protocol'],
            'controllers': {name: {k: sec[k] for k in
                                   ('values', 'space', 'j_train', 'protocol_digest', 'command',
                                    'date', 'git_commit')}
                            for name, sec in result['controllers'].items()}}


def write_yaml(path: Path, doc: Mapping[str, Any]) -> None:
    """Atomic write of a defaults document (floats round-trip exactly through PyYAML)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f'.{path.name}.tmp')
    tmp.write_text(DEFAULTS_HEADER + yaml.safe_dump(json.loads(json.dumps(doc)),
                                                    sort_keys=False, width=100))
    tmp.replace(path)


def merge_defaults(path: Path, doc: Mapping[str, Any]) -> dict[str, Any]:
    """``doc``'s sections merged into the defaults file at ``path`` (same protocol only)."""
    merged = {'protocol': doc['protocol'], 'controllers': {}}
    if path.is_file():
        old = yaml.safe_load(path.read_text()) or {}
        if old.get('controllers') and old.get('protocol') != doc['protocol']:
            kept = sorted(set(old['controllers']) - set(doc['controllers']))
            if kept:
                msg = (f'{path}: its sections {kept} were tuned under another protocol '
                       '(budget, objective, training or evaluation set); re-tune them with the '
                       'same options or delete the file')
                raise FairError(msg)
        else:
            merged['controllers'].update(old.get('controllers') or {})
    merged['controllers'].update(doc['controllers'])
    write_yaml(path, merged)
    return merged


def _fmt(v: float | None, digits: int) -> str:
    return 'n/a' if v is None else f'{v:.{digits}f}'


def render_markdown(result: Mapping[str, Any]) -> str:
    """results.md: the held-out table of every controller, tuned and reference values."""
    proto = result['protocol']
    tr, ev, mj = proto['training'], proto['evaluation'], proto['mjaya']
    lines = ['# Fair tuning: held-out evaluation', '', f"Command: `{result['command']}`", '',
             f"Budget: P = {mj['population']} x K = {mj['iterations']} = "
             f"{mj['evaluations_per_controller']} candidates per controller, "
             f"{tr['episodes_per_candidate']} training episodes each "
             f"(scenarios {', '.join(tr['scenarios'])}; seeds {tr['seeds']}; nominal plant "
             f"{'and ' if tr['include_nominal'] else 'not included, '}{tr['draws']} draws of "
             f"family seed {tr['family_seed']}); optimizer seed {mj['optimizer_seed']}; "
             f"objective weights {proto['objective']}.", '',
             f"Held out: nominal plant on seeds {ev['seeds'][0]}-{ev['seeds'][-1]}; "
             f"{ev['draws']} draws of family seed {ev['family_seed']} per scenario. RMSE, "
             'x RMS and effort (integral of abs(u) dt) are means over the episodes that did '
             'not fall; J (eq 15, falls penalised) over all.', '',
             '| controller | values | block | tilt RMSE (deg) | x RMS (m) | effort (N*m*s) '
             '| fall rate | J |', '|---|---|---|---|---|---|---|---|']
    for name, sec in result['controllers'].items():
        for which in ('tuned', 'reference'):
            for block, s in sec['evaluation'][which].items():
                lines.append(f"| {name} | {which} | {block} | {_fmt(s['tilt_rmse_deg'], 3)} | "
                             f"{_fmt(s['x_rms_m'], 3)} | {_fmt(s['effort_nms'], 2)} | "
                             f"{s['falls']}/{s['episodes']} | {s['j']:.2f} |")
    lines += ['', '## Tuned values', '']
    for name, sec in result['controllers'].items():
        gain = sec['j_heldout_draws_gain']
        lines.append(f"- {name}: {sec['values']}; training J {sec['j_train']:.4f} "
                     f"(reference {sec['j_train_reference']:.4f}); held-out draws J tuned "
                     f"{sec['evaluation']['tuned']['draws/all']['j']:.4f} vs reference "
                     f"{sec['evaluation']['reference']['draws/all']['j']:.4f} "
                     f"({100 * gain:+.1f} %)")
    lines += ['', 'Fairness: ' + ('; '.join(result['fairness_problems'])
                                  if result['fairness_problems'] else
                                  'one protocol for every controller, training seeds and draws '
                                  'disjoint from the held-out ones.'), '']
    return '\n'.join(lines)


# ---------------------------------------------------------------------------------- run
def make_parser() -> argparse.ArgumentParser:
    """Argument parser of the fair CLI."""
    p = ArgumentParser(prog=f'python -m {PROG}', description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--controllers', nargs='+', default=['lqr', 'pid', 'mjaya-dflc'],
                   choices=sorted(SPACES), metavar='NAME')
    p.add_argument('--scenarios', nargs='+', default=['case1', 'case2'])
    p.add_argument('--population', type=int, default=20, help='P (every controller)')
    p.add_argument('--iterations', type=int, default=30, help='K (every controller)')
    p.add_argument('--optimizer-seed', type=int, default=0)
    p.add_argument('--seeds', type=int, default=2, help='training noise seeds per plant')
    p.add_argument('--seed-start', type=int, default=TRAIN_SEED_START)
    p.add_argument('--draws', type=int, default=5, help='training plant draws (+ nominal)')
    p.add_argument('--family-seed', type=int, default=TRAIN_FAMILY_SEED)
    p.add_argument('--no-nominal', action='store_true',
                   help='train on the drawn plants only (default: nominal plant too)')
    p.add_argument('--eval-seeds', type=int, default=len(EVAL_SEEDS),
                   help=f'held-out seeds {EVAL_SEEDS[0]}.. (default {len(EVAL_SEEDS)})')
    p.add_argument('--eval-draws', type=int, default=16, help='held-out plant draws')
    p.add_argument('--workers', type=int, default=1)
    add_executor_arguments(p, workers=False)
    p.add_argument('--out', type=Path, required=True)
    p.add_argument('--write-defaults', type=Path, default=None, metavar='PATH',
                   help='merge the tuned values into this defaults file (e.g. '
                   'src/balancebot_control/balancebot_control/data/fair_defaults.yaml)')
    p.add_argument('--params-copy', type=Path, default=None, metavar='PATH',
                   help='also write the mjaya-dflc learning rates here (data/tuned_eta.yaml)')
    p.add_argument('--quiet', action='store_true', help='no progress lines on stderr')
    cli.add_output_arguments(p)
    return p


def _check_args(args: argparse.Namespace) -> None:
    for key in ('seeds', 'eval_seeds'):
        if getattr(args, key) < 1:
            msg = f"--{key.replace('_', '-')} must be >= 1, got {getattr(args, key)}"
            raise FairError(msg)
    for key in ('draws', 'eval_draws'):
        if getattr(args, key) < 0:
            msg = f"--{key.replace('_', '-')} must be >= 0, got {getattr(args, key)}"
            raise FairError(msg)
    if args.no_nominal and args.draws == 0:
        msg = '--no-nominal needs --draws >= 1 (no training plant left)'
        raise FairError(msg)
    if args.eval_seeds > len(EVAL_SEEDS):
        msg = f'--eval-seeds: at most {len(EVAL_SEEDS)} (seeds {EVAL_SEEDS[0]}-{EVAL_SEEDS[-1]})'
        raise FairError(msg)


def run(args: argparse.Namespace, command: str) -> dict[str, Any]:
    """Tune every controller, evaluate held out, write the outputs; returns results.json."""
    _check_args(args)
    t0 = time.perf_counter()
    weights = ObjectiveWeights()
    config = MJayaConfig(population=args.population, iterations=args.iterations,
                         log_space=True)
    training_set = EpisodeSet(tuple(args.scenarios),
                              tuple(range(args.seed_start, args.seed_start + args.seeds)),
                              args.family_seed, args.draws, not args.no_nominal, cross=True)
    eval_seeds = EVAL_SEEDS[:args.eval_seeds]
    nominal_set = EpisodeSet(tuple(args.scenarios), eval_seeds, EVAL_FAMILY_SEED, 0, True,
                             cross=True)
    draws_set = EpisodeSet(tuple(args.scenarios), eval_seeds, EVAL_FAMILY_SEED,
                           args.eval_draws, False, cross=False)
    evaluation = {'seeds': list(eval_seeds), 'family_seed': EVAL_FAMILY_SEED,
                  'draws': args.eval_draws}
    proto = protocol(config, args.optimizer_seed, weights, training_set, evaluation)
    digest = protocol_digest(proto)
    training, nominal, draws = Jobs(training_set), Jobs(nominal_set), Jobs(draws_set)
    progress = None if args.quiet else (lambda m: print(f'{PROG}: {m}', file=sys.stderr))
    date = datetime.datetime.now(datetime.UTC).strftime('%Y-%m-%dT%H:%M:%SZ')
    commit = git_commit()
    controllers: dict[str, Any] = {}
    with open_executor(args.executor, args.workers, args.scheduler) as executor:
        workers = cluster_workers(executor, args.workers)

        def runner(jobs: Sequence[EpisodeJob], reduce: Callable[[Any], Any]) -> list[Any]:
            return map_episodes(jobs, reduce, engine=args.engine, executor=executor,
                                workers=workers)

        for name in args.controllers:
            space = SPACES[name]
            t_c = time.perf_counter()
            tuned = tune_controller(name, config, args.optimizer_seed, training, run=runner,
                                    weights=weights, progress=progress)
            ref = reference_values(name, training.designs[0])
            ev = {'tuned': evaluate_values(name, space.options(
                      [tuned['values'][k] for k in space.names]), nominal, draws, run=runner,
                      weights=weights),
                  'reference': evaluate_values(name, space.options(
                      [ref[k] for k in space.names]), nominal, draws, run=runner,
                      weights=weights)}
            j_ref_draws = ev['reference']['draws/all']['j']
            controllers[name] = {
                **tuned, 'space': {'names': list(space.names), 'lower': list(space.lower),
                                   'upper': list(space.upper), 'search': 'log10'},
                'reference_values': ref,
                'j_train_reference': train_cost(name, ref, training, runner, weights),
                'evaluation': ev,
                'j_heldout_draws_gain': 1.0 - ev['tuned']['draws/all']['j'] / j_ref_draws,
                'protocol_digest': digest, 'command': command, 'date': date,
                'git_commit': commit, 'seconds': time.perf_counter() - t_c}
    result = {'command': command, 'protocol': proto, 'controllers': controllers,
              'seconds': time.perf_counter() - t0}
    result['fairness_problems'] = check_fairness(result)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    (out / 'results.json').write_text(json.dumps(result, indent=1, allow_nan=False))
    (out / 'results.md').write_text(render_markdown(result))
    doc = defaults_document(result)
    write_yaml(out / 'defaults.yaml', doc)
    from balancebot_tuner.tune import write_params_file
    for name, sec in controllers.items():
        if SPACES[name].kind != 'eta':
            continue
        eta = [sec['values'][k] for k in ETA_NAMES]
        header = [f'Fair tuning ({PROG}), controller {name}: training J {sec["j_train"]:.6g} '
                  f'(default eta {sec["j_train_reference"]:.6g}), protocol {digest}',
                  f'command: {command}', f'date {date}, git commit {commit}']
        write_params_file(out / f'tuned_eta_{name}.yaml', eta, header)
        if name == 'mjaya-dflc' and args.params_copy is not None:
            write_params_file(args.params_copy, eta, header)
    if args.write_defaults is not None:
        merge_defaults(args.write_defaults, doc)
    return result


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point; returns the exit code."""
    args = make_parser().parse_args(argv)
    command = f'python -m {PROG} ' + ' '.join(sys.argv[1:] if argv is None else list(argv))

    def body() -> int:
        try:
            result = run(args, command)
        except FairError as exc:
            raise cli.CliError(str(exc)) from None
        if args.json:
            print(cli.dump_json(result))
        else:
            for name, sec in result['controllers'].items():
                t = sec['evaluation']['tuned']
                print(f"{name:11s} {sec['values']}  train J {sec['j_train']:.4g} "
                      f"(ref {sec['j_train_reference']:.4g}); held-out draws J "
                      f"{t['draws/all']['j']:.4g} ({100 * sec['j_heldout_draws_gain']:+.1f} % vs "
                      'reference)')
            print(f"wrote {args.out / 'results.md'}")
        return 0 if not result['fairness_problems'] and all(
            math.isfinite(s['j_train']) for s in result['controllers'].values()) else 1

    return cli.run_main(PROG, body)


if __name__ == '__main__':
    sys.exit(main())
