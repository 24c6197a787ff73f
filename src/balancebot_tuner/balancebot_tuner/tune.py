"""``tune`` CLI: Modified-Jaya tuning of the DFLC learning rates on simulated episodes.

    python -m balancebot_tuner.tune --scenario case1 --population 20 --iterations 50 \
        --seeds 5 --out DIR [--workers N] [--engine batch|scalar] \
        [--executor process|dask [--scheduler ADDRESS]] [--json]

Writes into DIR: ``best_eta.yaml`` (ROS 2 parameters file for ``tilt_dflc`` and ``wheel_dflc``,
usable with ``--params-file``), ``history.json`` / ``history.csv`` (best and mean J per iteration,
every candidate's eta and J), ``convergence.png``, ``eta_trajectory.png``, ``checkpoint.json``
(optimizer state, atomically rewritten after every iteration) and ``episodes.jsonl`` (every
finished episode). Restarted with the same ``--out`` and settings, it resumes from the checkpoint
and re-uses every journaled episode. ``--json`` prints one JSON object at the end. The engine and
executor (balancebot_tuner.executors) do not change any J, so a run may be resumed with others.
"""

from __future__ import annotations

import argparse
import csv
import importlib
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from balancebot_node_helpers.cli import ArgumentParser

from balancebot_tuner.checkpoint import (
    CheckpointError,
    EpisodeJournal,
    code_fingerprint,
    read_json,
    require_same_code,
    write_json_atomic,
)
from balancebot_tuner.evaluation import EvaluationEngine
from balancebot_tuner.executors import add_executor_arguments, cluster_workers, open_executor
from balancebot_tuner.mjaya import (
    DEFAULT_LIPSCHITZ,
    ETA_LOWER,
    ETA_NAMES,
    ETA_UPPER,
    Bounds,
    IterationRecord,
    MJaya,
    MJayaConfig,
)
from balancebot_tuner.objective import ObjectiveWeights

CHECKPOINT_VERSION = 1
BRANCH_NODES = ('tilt_dflc', 'wheel_dflc')


class TuneError(ValueError):
    """A CLI option or an existing output directory is inconsistent; the message names it."""


# ------------------------------------------------------------------------------- outputs
def params_yaml(eta: Sequence[float], header: Sequence[str] = ()) -> str:
    """ROS 2 parameters YAML giving both branch nodes the same learning rates."""
    lines = [f'# {h}' for h in header]
    for node in BRANCH_NODES:
        lines += [f'{node}:', '  ros__parameters:']
        lines += [f'    {name}: {yaml_float(v)}' for name, v in zip(ETA_NAMES, eta, strict=True)]
    return '\n'.join(lines) + '\n'


def yaml_float(value: float) -> str:
    """``repr`` of a float that YAML 1.1 (PyYAML) also reads as a float, not a string.

    ``repr(1e-05)`` is ``'1e-05'``, which PyYAML's resolver takes for a string (YAML 1.1 floats
    need a dot); ``'1.0e-05'`` reads back as the same float everywhere.
    """
    text = repr(float(value))
    mantissa, sep, exponent = text.partition('e')
    if sep and '.' not in mantissa:
        text = f'{mantissa}.0e{exponent}'
    return text


def write_params_file(path: str | Path, eta: Sequence[float], header: Sequence[str] = ()) -> None:
    """Write :func:`params_yaml` to ``path`` (atomic replace)."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f'.{target.name}.tmp')
    tmp.write_text(params_yaml(eta, header), encoding='utf-8')
    tmp.replace(target)


def write_history(out: Path, history: list[IterationRecord], extra: dict[str, Any]) -> None:
    """history.json (everything) and history.csv (one row per evaluated candidate)."""
    write_json_atomic(out / 'history.json',
                      {**extra, 'iterations': [r.to_dict() for r in history]})
    tmp = out / '.history.csv.tmp'
    with tmp.open('w', newline='', encoding='utf-8') as fh:
        writer = csv.writer(fh)
        writer.writerow(['iteration', 'candidate', *ETA_NAMES, 'j', 'best_j', 'mean_j',
                         'best_ever_j', 'evaluations'])
        for r in history:
            for i, (eta, j) in enumerate(zip(r.candidates, r.costs, strict=True)):
                writer.writerow([r.iteration, i, *(repr(v) for v in eta), repr(j),
                                 repr(r.best_j), repr(r.mean_j), repr(r.best_ever_j),
                                 r.evaluations])
    tmp.replace(out / 'history.csv')


def plot_history(out: Path, history: list[IterationRecord], j_default: float | None,
                 title: str) -> list[Path]:
    """convergence.png (best/mean J per iteration) and eta_trajectory.png (Figs 10/15 style)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    it = np.array([r.iteration for r in history])
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.plot(it, [r.best_ever_j for r in history], 'o-', label='best J (so far)')
    ax.plot(it, [r.mean_j for r in history], 's--', label='population mean J')
    if j_default is not None:
        ax.axhline(j_default, color='k', ls=':', label=f'default eta, J = {j_default:.4g}')
    ax.set_xlabel('iteration')
    ax.set_ylabel('J (eq 15)')
    ax.set_yscale('log')
    ax.set_title(f'MJaya convergence, {title}')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend()
    fig.tight_layout()
    conv = out / 'convergence.png'
    fig.savefig(conv, dpi=110)
    plt.close(fig)

    labels = (r'$\eta_w$', r'$\eta_c$', r'$\eta_\sigma$')
    fig, axes = plt.subplots(3, 1, figsize=(6.4, 6.4), sharex=True)
    best = np.array([r.best_ever_eta for r in history])
    for j, ax in enumerate(axes):
        for r in history:
            vals = np.array(r.candidates)[:, j]
            ax.plot(np.full(vals.size, r.iteration), vals, '.', color='0.7', ms=3)
        ax.plot(it, best[:, j], 'o-', color='C0', label='best candidate')
        ax.set_yscale('log')
        ax.set_ylabel(labels[j])
        ax.grid(True, which='both', alpha=0.3)
    axes[0].legend(loc='upper right')
    axes[0].set_title(f'learning-rate trajectories (grey: all candidates), {title}')
    axes[-1].set_xlabel('iteration')
    fig.tight_layout()
    traj = out / 'eta_trajectory.png'
    fig.savefig(traj, dpi=110)
    plt.close(fig)
    return [conv, traj]


# ---------------------------------------------------------------------------------- CLI
def _parse_pairs(items: Sequence[str], option: str) -> dict[str, str]:
    out = {}
    for item in items:
        key, sep, value = item.partition('=')
        if not sep:
            msg = f'{option}: expected KEY=VALUE, got {item!r}'
            raise TuneError(msg)
        out[key.strip()] = value.strip()
    return out


def build_weights(items: Sequence[str]) -> ObjectiveWeights:
    """ObjectiveWeights from ``--weight KEY=VALUE`` items."""
    fields = ObjectiveWeights().as_dict()
    kwargs: dict[str, Any] = {}
    for key, value in _parse_pairs(items, '--weight').items():
        if key not in fields:
            msg = f'--weight: unknown key {key!r}; choose from {", ".join(fields)}'
            raise TuneError(msg)
        if key == 'effort':
            kwargs[key] = value
        elif key == 'disturbance_time_s' and value.lower() in ('none', ''):
            kwargs[key] = None
        else:
            try:
                kwargs[key] = float(value)
            except ValueError:
                msg = f'--weight {key}: not a number: {value!r}'
                raise TuneError(msg) from None
    return ObjectiveWeights(**kwargs)


def build_bounds(lower: Sequence[float] | None, upper: Sequence[float] | None) -> Bounds:
    """Bounds from ``--eta-lower`` / ``--eta-upper`` (Table 1 defaults)."""
    return Bounds(lower=tuple(lower) if lower else ETA_LOWER,
                  upper=tuple(upper) if upper else ETA_UPPER)


def load_runner(spec: str | None) -> Callable[..., Any] | None:
    """``module:function`` -> callable (None: balancebot_tuner.episode.run_episode)."""
    if not spec:
        return None
    module_name, sep, func = spec.partition(':')
    if not sep:
        msg = f'--runner: expected module:function, got {spec!r}'
        raise TuneError(msg)
    return getattr(importlib.import_module(module_name), func)


def make_parser() -> argparse.ArgumentParser:
    """Argument parser of the tune CLI."""
    p = ArgumentParser(prog='python -m balancebot_tuner.tune', description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--scenario', nargs='+', default=['case1'],
                   help='scenario name(s) or YAML path(s); J is averaged over all')
    p.add_argument('--controller', default='dflc', help='registry name (default dflc)')
    p.add_argument('--population', type=int, default=20, help='P')
    p.add_argument('--iterations', type=int, default=50, help='K (incl. the initial population)')
    p.add_argument('--seeds', type=int, default=5, help='M noise seeds per candidate')
    p.add_argument('--seed-base', type=int, default=1000,
                   help='episode seeds are seed_base .. seed_base + M - 1')
    p.add_argument('--validation-seeds', type=int, default=0,
                   help='also evaluate best and default eta on this many held-out seeds '
                        '(seed_base + 10000 ...), not used by the search')
    p.add_argument('--optimizer-seed', type=int, default=0, help='seed of the MJaya generator')
    p.add_argument('--p-second-worst', type=float, default=MJayaConfig().p_second_worst)
    p.add_argument('--no-greedy', action='store_true',
                   help="replace the population every iteration instead of Rao's greedy rule")
    p.add_argument('--classic', action='store_true', help='classic Jaya (always the worst)')
    p.add_argument('--log-space', action='store_true', help='search log10(eta)')
    p.add_argument('--lipschitz', type=float, default=DEFAULT_LIPSCHITZ,
                   help='L_J of eq (23): max(eta) < 2 / L_J')
    p.add_argument('--eta-lower', type=float, nargs=3, metavar=('W', 'C', 'SIGMA'))
    p.add_argument('--eta-upper', type=float, nargs=3, metavar=('W', 'C', 'SIGMA'))
    p.add_argument('--weight', action='append', default=[], metavar='KEY=VALUE',
                   help=f'objective weight, keys: {", ".join(ObjectiveWeights().as_dict())}')
    p.add_argument('--controller-option', action='append', default=[], metavar='KEY=VALUE',
                   help='extra controller option (float if it parses, else string)')
    p.add_argument('--workers', type=int, default=None, help='processes (default: cpu count)')
    add_executor_arguments(p, workers=False)
    p.add_argument('--runner', default=None,
                   help='episode runner module:function (default balancebot_tuner.episode:'
                        'run_episode; tests plug a stand-in here)')
    p.add_argument('--out', required=True, type=Path, help='output / checkpoint directory')
    p.add_argument('--params-copy', type=Path, default=None, metavar='PATH',
                   help='also write the params file here (e.g. the shipped '
                        'src/balancebot_control/balancebot_control/data/tuned_eta.yaml)')
    p.add_argument('--fresh', action='store_true', help='discard an existing checkpoint in --out')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    p.add_argument('--no-plots', action='store_true', help='skip the PNG plots')
    p.add_argument('--json', action='store_true', help='print one JSON summary object at the end')
    return p


def _controller_options(items: Sequence[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in _parse_pairs(items, '--controller-option').items():
        try:
            out[key] = float(value)
        except ValueError:
            out[key] = value
    return out


def default_eta(controller: str, scenario: Any) -> dict[str, float] | None:
    """The learning rates a controller uses without eta options (None if it does not say)."""
    from balancebot_control.registry import make_controller
    try:
        ctrl = make_controller(controller, scenario)
    except (ValueError, TypeError):
        return None
    eta = getattr(getattr(ctrl, 'tilt', None), 'eta', None)
    if not isinstance(eta, dict) or set(eta) != set(ETA_NAMES):
        return None
    return {k: float(eta[k]) for k in ETA_NAMES}


def _load_scenarios(names: Sequence[str]) -> list[Any]:
    from balancebot_sim.scenario import load_scenario
    return [load_scenario(n) for n in names]


def run(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Run (or resume) a tuning run; returns the summary printed by ``--json``."""
    return run_args(make_parser().parse_args(argv))


def run_args(args: argparse.Namespace) -> dict[str, Any]:
    """:func:`run` with parsed arguments."""
    with open_executor(args.executor, args.workers, args.scheduler) as executor:
        return _run_args(args, executor)


def _run_args(args: argparse.Namespace, executor: Any) -> dict[str, Any]:
    t_start = time.perf_counter()
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    bounds = build_bounds(args.eta_lower, args.eta_upper)
    weights = build_weights(args.weight)
    config = MJayaConfig(population=args.population, iterations=args.iterations,
                         p_second_worst=args.p_second_worst, greedy=not args.no_greedy,
                         classic=args.classic, lipschitz=args.lipschitz,
                         log_space=args.log_space)
    if args.seeds < 1:
        msg = f'--seeds must be >= 1, got {args.seeds}'
        raise TuneError(msg)
    seeds = list(range(args.seed_base, args.seed_base + args.seeds))
    ctrl_options = _controller_options(args.controller_option)
    run_config = {
        'version': CHECKPOINT_VERSION, 'scenarios': list(args.scenario),
        'controller': args.controller, 'controller_options': ctrl_options, 'seeds': seeds,
        'optimizer_seed': args.optimizer_seed, 'mjaya': dict(config.__dict__),
        'bounds': {'lower': list(bounds.lower), 'upper': list(bounds.upper)},
        'weights': weights.as_dict(), 'runner': args.runner,
    }
    ckpt_path = out / 'checkpoint.json'
    journal = EpisodeJournal(out / 'episodes.jsonl')
    if args.fresh:
        ckpt_path.unlink(missing_ok=True)
        journal.path.unlink(missing_ok=True)
    optimizer = MJaya(bounds, config, np.random.default_rng(args.optimizer_seed))
    fingerprint = code_fingerprint()
    elapsed_before = 0.0
    resumed = False
    if ckpt_path.exists():
        ckpt = read_json(ckpt_path)
        if ckpt.get('config') != json.loads(json.dumps(run_config)):
            msg = (f'{ckpt_path}: checkpoint belongs to a run with different settings; use the '
                   f'same options, another --out, or --fresh')
            raise CheckpointError(msg)
        optimizer.load_state_dict(ckpt['optimizer'])
        elapsed_before = float(ckpt.get('seconds', 0.0))
        resumed = True
        require_same_code(ckpt, ckpt_path, fingerprint, 'use --fresh or another --out')
    cache = journal.load()
    n_journaled = len(cache)

    scenarios = _load_scenarios(args.scenario)
    workers = cluster_workers(executor, args.workers or 1)
    engine = EvaluationEngine(scenarios, seeds, controller=args.controller, weights=weights,
                              controller_options=ctrl_options, workers=workers,
                              executor=executor, engine=args.engine,
                              runner=load_runner(args.runner), cache=cache)
    per_candidate = len(scenarios) * len(seeds)
    total_episodes = (config.population * config.iterations + 1) * per_candidate
    bar = None
    if not args.no_progress:
        from tqdm import tqdm
        bar = tqdm(total=total_episodes, unit='ep', desc='mjaya', file=sys.stderr,
                   dynamic_ncols=True)
        bar.update(min(n_journaled, total_episodes))

    def on_result(results: list[tuple[str, float]]) -> None:
        journal.append(results)
        if bar is not None:
            bar.update(len(results))

    engine.on_result = on_result
    title = f'{args.controller} on {"+".join(args.scenario)}, P={config.population}'
    try:
        j_default = engine.evaluate_default()

        def checkpoint(opt: MJaya, record: IterationRecord) -> None:
            seconds = elapsed_before + time.perf_counter() - t_start
            write_json_atomic(ckpt_path, {'config': run_config, 'optimizer': opt.state_dict(),
                                          'seconds': seconds, 'j_default': j_default,
                                          'code_fingerprint': fingerprint})
            write_history(out, opt.history, {'config': run_config, 'j_default': j_default})
            if bar is not None:
                bar.set_postfix(best_J=f'{record.best_ever_j:.4g}',
                                evals_s=f'{opt.evaluations / max(seconds, 1e-9):.2f}')

        while not optimizer.done:
            cand = optimizer.ask()
            record = optimizer.tell(engine.evaluate_batch(cand))
            checkpoint(optimizer, record)
    finally:
        engine.close()
        if bar is not None:
            bar.close()

    result = optimizer.result()
    validation: dict[str, Any] = {}
    if args.validation_seeds > 0:
        v0 = args.seed_base + 10000
        vseeds = list(range(v0, v0 + args.validation_seeds))
        with EvaluationEngine(scenarios, vseeds, controller=args.controller, weights=weights,
                              controller_options=ctrl_options, workers=workers,
                              executor=executor, engine=args.engine,
                              runner=engine.runner, cache=cache,
                              on_result=journal.append) as veng:
            validation = {'validation_seeds': [vseeds[0], vseeds[-1]],
                          'j_best_validation': float(veng.evaluate_batch(
                              result.best_eta[None, :])[0]),
                          'j_default_validation': veng.evaluate_default()}
    seconds = elapsed_before + time.perf_counter() - t_start
    eta_best = dict(zip(ETA_NAMES, result.best_eta.tolist(), strict=True))
    params_file = out / 'best_eta.yaml'
    header = [f'MJaya-tuned learning rates: J_best = {result.best_j:.6g} '
              f'(default eta: J = {j_default:.6g}), {result.evaluations} evaluations',
              f'controller {args.controller}, scenarios {" ".join(args.scenario)}, '
              f'seeds {seeds[0]}..{seeds[-1]}, P={config.population}, K={config.iterations}, '
              f'optimizer seed {args.optimizer_seed}, code fingerprint {fingerprint}']
    write_params_file(params_file, result.best_eta, header)
    if args.params_copy is not None:
        write_params_file(args.params_copy, result.best_eta, header)
    write_history(out, optimizer.history, {'config': run_config, 'j_default': j_default})
    if not args.no_plots:
        plot_history(out, optimizer.history, j_default, title)
    summary = {
        'j_best': result.best_j, 'j_default': j_default, 'eta_best': eta_best,
        'evaluations': result.evaluations, 'episodes': result.evaluations * per_candidate,
        'episodes_run_this_process': engine.episodes_run, 'resumed': resumed,
        'seconds': seconds, 'params_file': str(params_file), 'code_fingerprint': fingerprint,
        'eta_default': (default_eta(args.controller, scenarios[0]) if args.runner is None
                        else None),
        **validation,
    }
    write_json_atomic(out / 'summary.json', summary)
    return summary


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point."""
    args = make_parser().parse_args(argv)
    try:
        summary = run_args(args)
    except (TuneError, CheckpointError, ValueError) as exc:
        print(f'tune: error: {exc}', file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(summary, allow_nan=False))
    else:
        print(f'J_best = {summary["j_best"]:.6g} (default eta: {summary["j_default"]:.6g}); '
              f'eta_best = {summary["eta_best"]}; {summary["evaluations"]} evaluations in '
              f'{summary["seconds"]:.1f} s; params file {summary["params_file"]}')
    return 0 if math.isfinite(summary['j_best']) else 1


if __name__ == '__main__':
    sys.exit(main())
