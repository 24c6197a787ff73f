"""Compute time of one control step of every controller, all in this one process.

``python bench/controllers.py --json`` prints ``{controller: microseconds_per_step, ...,
"batch_us_per_row_step": {controller: {"1": us, "100": us, "1000": us}}}``. The first keys are
the mean wall time of the scalar ``controller.compute(obs, ref)`` (for the fuzzy controllers:
both branches with their adaptation, plus the fusion) over a fixed, seeded sequence of realistic
observations; the controllers take turns within every repeat (round robin) and the best repeat
counts, so a load spike hits all of them alike. ``batch_us_per_row_step`` is the batched
controller (:func:`balancebot_control.batch_control.make_batch_controller`) at B rows: wall time
of one ``compute`` over B rows divided by B, i.e. microseconds per episode-step (``--batch``
sets the B values, ``--batch`` with no value skips it). Without ``--json`` it also prints the
ratios against T1FNN and LQR and the numpy reference path of the fuzzy learners;
``--profile NAME`` shows where the time goes.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import math
import pstats
import sys
import time

import numpy as np

DEFAULT = ('dflc', 'dflc-literal', 'mjaya-dflc', 't1fnn', 'fcmac', 'lqr', 'pid')


def observations(n: int, seed: int = 0) -> list:
    """Seeded observations around upright (tilt ~3 deg, rates ~30 deg/s, x ~5 cm)."""
    from balancebot_control.interfaces import Observation

    rng = np.random.default_rng(seed)
    scale = np.array([0.05, 0.2, math.radians(3.0), math.radians(30.0)])
    vals = rng.normal(0.0, 1.0, (n, 4)) * scale
    return [Observation(0.01 * k, *map(float, v)) for k, v in enumerate(vals)]


def time_controller(ctrl, obs, repeat: int) -> float:
    """Best-of-``repeat`` mean microseconds per ``compute`` call over ``obs``."""
    return min(_time_once(ctrl, obs) for _ in range(repeat))


def _time_once(ctrl, obs) -> float:
    from balancebot_control.interfaces import Reference

    ref = Reference()
    compute = ctrl.compute
    ctrl.reset(np.random.default_rng(0))
    t0 = time.perf_counter_ns()
    for o in obs:
        compute(o, ref)
    return (time.perf_counter_ns() - t0) * 1e-3 / len(obs)


def round_robin(ctrls: dict, obs, repeat: int) -> dict[str, float]:
    """Best-of-``repeat`` microseconds per step of every controller, taking turns per repeat."""
    best = dict.fromkeys(ctrls, math.inf)
    for _ in range(repeat):
        for name, ctrl in ctrls.items():
            best[name] = min(best[name], _time_once(ctrl, obs))
    return best


def batch_inputs(steps: int, rows: int, seed: int = 0) -> np.ndarray:
    """Seeded observations (steps, rows, 4) of the same distribution as :func:`observations`."""
    rng = np.random.default_rng(seed)
    scale = np.array([0.05, 0.2, math.radians(3.0), math.radians(30.0)])
    return rng.normal(0.0, 1.0, (steps, rows, 4)) * scale


def time_batch(ctrl, sizes: list[int], steps: int, repeat: int) -> dict[str, float] | None:
    """Microseconds per row-step of the batched ``ctrl`` at each B (None: no batched version).

    The rows are copies of ``ctrl`` after ``reset(default_rng(0))``; a fresh batch per repeat.
    """
    from balancebot_control.batch_control import make_batch_controller

    ctrl.reset(np.random.default_rng(0))
    if make_batch_controller([ctrl]) is None:
        return None
    out = {}
    for rows in sizes:
        obs = batch_inputs(steps, rows)
        t = np.arange(steps) * 0.01
        zero = np.zeros(rows)
        best = math.inf
        for _ in range(repeat):
            batch = make_batch_controller([ctrl] * rows)
            t0 = time.perf_counter_ns()
            for k in range(steps):
                batch.compute(np.full(rows, t[k]), obs[k], zero, zero)
            best = min(best, (time.perf_counter_ns() - t0) * 1e-3 / (steps * rows))
        out[str(rows)] = round(best, 3)
    return out


class _NumpyPath:
    """The same fuzzy controller stepping through the numpy reference path (for comparison)."""

    def __init__(self, ctrl) -> None:
        self.ctrl = ctrl
        self.name = ctrl.name + '-numpy'

    def reset(self, rng=None) -> None:
        self.ctrl.reset(rng)

    def compute(self, obs, ref) -> float:
        c = self.ctrl
        us = []
        for br, inputs, r in ((c.tilt, (obs.theta_rad, obs.theta_dot_radps), ref.theta_rad),
                              (c.wheel, (obs.x_m, obs.x_dot_mps), ref.x_m)):
            z = br.normalizer.normalize(inputs)
            scale = br.output_sensitivity * br.error(list(inputs), r) * br.output_gain
            y = br.learner.gradient_step(z, br._eta_flat * scale)
            us.append(min(max(br.output_gain * y, -br.u_max), br.u_max))
        return c.fusion.fuse(us[0], us[1], obs.theta_rad)


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--json', action='store_true', help='print only {controller: us_per_step}')
    p.add_argument('--controllers', nargs='+', default=list(DEFAULT))
    p.add_argument('--steps', type=int, default=2000)
    p.add_argument('--repeat', type=int, default=5)
    p.add_argument('--scenario', default='case1')
    p.add_argument('--profile', default=None, metavar='NAME', help='cProfile one controller')
    p.add_argument('--batch', type=int, nargs='*', default=[1, 100, 1000], metavar='B',
                   help='batch sizes of the batched per-row cost (none: skip it)')
    p.add_argument('--batch-steps', type=int, default=200,
                   help='batched compute calls per repeat and batch size')
    args = p.parse_args(argv)

    from balancebot_control.registry import make_controller
    from balancebot_sim.scenario import load_scenario

    sc = load_scenario(args.scenario)
    obs = observations(args.steps)
    if args.profile:
        ctrl = make_controller(args.profile, sc)
        time_controller(ctrl, obs, 1)
        prof = cProfile.Profile()
        prof.enable()
        time_controller(ctrl, obs, 1)
        prof.disable()
        pstats.Stats(prof).sort_stats('tottime').print_stats(12)
        return 0
    ctrls = {name: make_controller(name, sc) for name in dict.fromkeys(args.controllers)}
    results: dict[str, object] = {
        name: round(us, 2) for name, us in round_robin(ctrls, obs, args.repeat).items()}
    batched = {}
    if args.batch:
        for name, ctrl in ctrls.items():
            per_row = time_batch(ctrl, args.batch, args.batch_steps, args.repeat)
            if per_row is not None:
                batched[name] = per_row
        results['batch_us_per_row_step'] = batched
    if args.json:
        print(json.dumps(results))
        return 0
    ref, lqr = results.get('t1fnn'), results.get('lqr')
    for name in ctrls:
        us = results[name]
        ratio = f'  ({us / ref:.2f} x T1FNN)' if ref else ''
        ratio += f'  ({us / lqr:.1f} x LQR)' if lqr else ''
        print(f'{name:14s} {us:8.2f} us/step{ratio}')
    if batched:
        print('batched, us per episode-step (one compute over B rows / B):')
        print(f'{"":14s} ' + ' '.join(f'{"B=" + b:>9s}' for b in map(str, args.batch)))
        for name, per_row in batched.items():
            print(f'{name:14s} ' + ' '.join(f'{v:9.3f}' for v in per_row.values())
                  + f'   scalar/batched at B={args.batch[-1]}: '
                  f'{results[name] / per_row[str(args.batch[-1])]:.0f} x')
    print('numpy reference path of the same learners (not used at run time):')
    for name in ('dflc', 't1fnn', 'fcmac'):
        if name in ctrls:
            us = time_controller(_NumpyPath(ctrls[name]), obs, args.repeat)
            print(f'{name + "-numpy":14s} {us:8.2f} us/step')
    return 0


if __name__ == '__main__':
    sys.exit(main())
