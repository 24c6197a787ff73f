"""MJaya vs classic Jaya vs random search vs scipy differential evolution, same objective/budget.

    python bench/optimizers.py [--budget 100] [--runs 10] [--quick] [--surrogate] [--json]

Every optimizer minimizes the same J(eta) (eq 15, balancebot_tuner.objective, DFLC on a
shortened case1 that still contains the t = 2 s impulse, M fixed noise seeds) inside the same
Table 1 box, with the same number of candidate evaluations, for ``--runs`` optimizer seeds. A
budget wrapper counts evaluations, records best-J-so-far after each one and stops an optimizer
exactly at the budget. Outputs: a table of final best J (mean +- std over the runs), the mean
best-J-vs-evaluations curves (PNG) and, with --json, one JSON object.

* mjaya: eq (16), p_second_worst = 0.3, Rao's greedy rule, linear eta (the tuner's default).
* mjaya-log: the same in log10(eta) (documented option).
* mjaya-nogreedy: MJaya replacing the population every iteration (no greedy rule).
* jaya: classic Jaya (always the worst candidate), greedy.
* random: uniform random search in the box, in batches of P.
* de: scipy.optimize.differential_evolution (best1bin, popsize 4 x dim, vectorized/deferred
  updating so batches go through the same parallel engine, polish off, Latin-hypercube init).
mealpy is not installed in this environment, so its Jaya is not benchmarked.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from balancebot_sim.scenario import load_scenario
from balancebot_tuner.evaluation import EvaluationEngine, surrogate_runner
from balancebot_tuner.mjaya import Bounds, MJaya, MJayaConfig, run_optimizer
from scipy.optimize import differential_evolution

OPTIMIZERS = ('mjaya', 'mjaya-log', 'mjaya-nogreedy', 'jaya', 'random', 'de')


class BudgetExhaustedError(Exception):
    """Raised by the wrapper once the evaluation budget is used up."""


class Budgeted:
    """Counts evaluations of a batch objective, records best-so-far, stops at the budget."""

    def __init__(self, evaluate_batch, budget: int) -> None:
        self.evaluate_batch = evaluate_batch
        self.budget = budget
        self.trace: list[float] = []
        self.best = float('inf')

    def __call__(self, cand: np.ndarray) -> np.ndarray:
        left = self.budget - len(self.trace)
        if left <= 0:
            raise BudgetExhaustedError
        costs = np.asarray(self.evaluate_batch(cand[:left]), dtype=float)
        for j in costs:
            self.best = min(self.best, float(j))
            self.trace.append(self.best)
        if cand.shape[0] > left:
            raise BudgetExhaustedError
        return costs


def run_one(name: str, objective: Budgeted, bounds: Bounds, population: int, seed: int) -> None:
    """Run optimizer ``name`` until the budget wrapper stops it."""
    lower, upper = bounds.arrays()
    rng = np.random.default_rng(seed)
    try:
        if name in ('mjaya', 'mjaya-log', 'mjaya-nogreedy', 'jaya'):
            iterations = -(-objective.budget // population)
            config = MJayaConfig(population=population, iterations=iterations,
                                 classic=name == 'jaya', log_space=name == 'mjaya-log',
                                 greedy=name != 'mjaya-nogreedy')
            run_optimizer(MJaya(bounds, config, rng), objective)
        elif name == 'random':
            while True:
                objective(lower + rng.random((population, bounds.dim)) * (upper - lower))
        elif name == 'de':
            def vec(x: np.ndarray) -> np.ndarray:          # scipy passes (dim, S)
                return objective(np.atleast_2d(x.T))

            differential_evolution(vec, list(zip(lower, upper, strict=True)), popsize=4,
                                   maxiter=10**6, tol=0.0, atol=0.0, polish=False, rng=rng,
                                   init='latinhypercube', vectorized=True,
                                   updating='deferred')
        else:
            msg = f'unknown optimizer {name!r}; choose from {", ".join(OPTIMIZERS)}'
            raise ValueError(msg)
    except BudgetExhaustedError:
        pass
    if len(objective.trace) < objective.budget:            # DE converged early: hold its best
        objective.trace += [objective.best] * (objective.budget - len(objective.trace))


def main() -> int:
    """Run the benchmark."""
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--budget', type=int, default=100, help='candidate evaluations per run')
    p.add_argument('--runs', type=int, default=10, help='optimizer seeds')
    p.add_argument('--population', type=int, default=10)
    p.add_argument('--seeds', type=int, default=2, help='noise seeds M per candidate')
    p.add_argument('--duration', type=float, default=3.0, help='episode length, s (>= 2.02)')
    p.add_argument('--controller', default='dflc')
    p.add_argument('--workers', type=int, default=None)
    p.add_argument('--optimizers', nargs='+', default=list(OPTIMIZERS), choices=OPTIMIZERS)
    p.add_argument('--surrogate', action='store_true',
                   help='analytic stand-in objective instead of episodes (seconds)')
    p.add_argument('--quick', action='store_true', help='budget 30, 3 runs, 1 seed, 2.5 s')
    p.add_argument('--out', type=Path, default=Path('results/bench_optimizers'))
    p.add_argument('--json', action='store_true')
    args = p.parse_args()
    if args.quick:
        args.budget, args.runs, args.seeds, args.duration = 30, 3, 1, 2.5
        args.population = min(args.population, 6)
    scenario = load_scenario('case1', overrides={'duration_s': args.duration})
    bounds = Bounds()
    runner = surrogate_runner if args.surrogate else None
    traces: dict[str, np.ndarray] = {}
    seconds: dict[str, float] = {}
    t_all = time.perf_counter()
    with EvaluationEngine([scenario], list(range(100, 100 + args.seeds)),
                          controller=args.controller, workers=args.workers,
                          runner=runner) as engine:
        for name in args.optimizers:
            t0 = time.perf_counter()
            rows = []
            for run in range(args.runs):
                engine.cache.clear()      # no free re-use of another optimizer's episodes
                objective = Budgeted(engine.evaluate_batch, args.budget)
                run_one(name, objective, bounds, args.population, seed=run)
                rows.append(objective.trace[:args.budget])
            traces[name] = np.array(rows)
            seconds[name] = time.perf_counter() - t0
    final = {n: traces[n][:, -1] for n in traces}
    table = {n: {'mean': float(v.mean()), 'std': float(v.std(ddof=1)) if v.size > 1 else 0.0,
                 'min': float(v.min()), 'max': float(v.max()), 'seconds': seconds[n]}
             for n, v in final.items()}
    ranking = sorted(table, key=lambda n: table[n]['mean'])

    args.out.mkdir(parents=True, exist_ok=True)
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    evals = np.arange(1, args.budget + 1)
    for name, tr in traces.items():
        m, s = tr.mean(axis=0), tr.std(axis=0)
        ax.plot(evals, m, label=f'{name} ({table[name]["mean"]:.4g})')
        ax.fill_between(evals, m - s, m + s, alpha=0.15)
    ax.set_xlabel('candidate evaluations')
    ax.set_ylabel(f'best J so far (mean +- std, {args.runs} runs)')
    what = 'surrogate' if args.surrogate else f'{args.controller}, case1 {args.duration:g} s'
    ax.set_title(f'optimizers on {what}, M={args.seeds}')
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    plot = args.out / 'best_j_vs_evaluations.png'
    fig.savefig(plot, dpi=110)
    plt.close(fig)

    summary = {'budget': args.budget, 'runs': args.runs, 'population': args.population,
               'seeds': args.seeds, 'duration_s': args.duration, 'controller': args.controller,
               'surrogate': args.surrogate, 'table': table, 'ranking': ranking,
               'plot': str(plot), 'seconds': time.perf_counter() - t_all,
               'mealpy': 'not installed: skipped'}
    (args.out / 'summary.json').write_text(json.dumps(summary, indent=1))
    if args.json:
        print(json.dumps(summary))
    else:
        print(f'final best J after {args.budget} evaluations ({args.runs} runs, {what}, '
              f'M={args.seeds}); mealpy not installed: skipped')
        print('| optimizer | mean | std | min | max | seconds |')
        print('|---|---|---|---|---|---|')
        for n in ranking:
            t = table[n]
            print(f'| {n} | {t["mean"]:.4f} | {t["std"]:.4f} | {t["min"]:.4f} | '
                  f'{t["max"]:.4f} | {t["seconds"]:.0f} |')
        print(f'plot: {plot}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
