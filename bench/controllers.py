"""Compute time of one control step of every controller, all in this one process.

``python bench/controllers.py --json`` prints ``{controller: microseconds_per_step}``: the mean
wall time of ``controller.compute(obs, ref)`` (for the fuzzy controllers: both branches with
their adaptation, plus the fusion) over a fixed, seeded sequence of realistic observations,
best of ``--repeat`` runs. Without ``--json`` it also prints the ratios against T1FNN and the
numpy reference path of the fuzzy learners; ``--profile NAME`` shows where the time goes.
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
    from balancebot_control.interfaces import Reference

    ref = Reference()
    compute = ctrl.compute
    best = math.inf
    for _ in range(repeat):
        ctrl.reset(np.random.default_rng(0))
        t0 = time.perf_counter_ns()
        for o in obs:
            compute(o, ref)
        best = min(best, (time.perf_counter_ns() - t0) * 1e-3 / len(obs))
    return best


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
    results: dict[str, float] = {}
    ctrls = {}
    for name in args.controllers:
        ctrls[name] = make_controller(name, sc)
        results[name] = round(time_controller(ctrls[name], obs, args.repeat), 2)
    if args.json:
        print(json.dumps(results))
        return 0
    ref = results.get('t1fnn')
    for name, us in results.items():
        ratio = f'  ({us / ref:.2f} x T1FNN)' if ref else ''
        print(f'{name:14s} {us:8.2f} us/step{ratio}')
    print('numpy reference path of the same learners (not used at run time):')
    for name in ('dflc', 't1fnn', 'fcmac'):
        if name in ctrls:
            us = time_controller(_NumpyPath(ctrls[name]), obs, args.repeat)
            print(f'{name + "-numpy":14s} {us:8.2f} us/step')
    return 0


if __name__ == '__main__':
    sys.exit(main())
