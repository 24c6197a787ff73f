"""Measured step response of the yaw-rate loop (the evidence for its default gains; no ROS).

``python -m balancebot_tuner.yaw_step --controller lqr --seeds 5`` runs the drive scenario's
plant standing still (no push, no forward speed) with one yaw-rate command at t = 1 s, on the
closed loop the runner uses (balance controller + :class:`~balancebot_control.drive.\
YawRateController` on the encoder yaw rate, ``Simulator.step(u, dtau)``). Two references:
``step`` (the yaw acceleration limit at its bound of 3600 deg/s^2, i.e. a step within two
samples: the loop's own response) and ``shaped`` (the default :class:`~balancebot_control.drive.\
DriveLimits`, what the drive scenario asks). Printed per case (mean over seeds, worst in
brackets): 10-90 % rise time, overshoot (% of the step), 5 % settling time, the mean error over
the last second and the largest ``|dtau|``. ``--set actuator.dead_zone_nm=0.05`` shows the
dead zone's effect; ``--kp``/``--ki`` other gains. Definitions: docs/metrics.md, "Driving".
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np
from balancebot_control.drive import (
    DEFAULT_YAW_KI_NM_PER_RAD,
    DEFAULT_YAW_KP_NMS_PER_RAD,
    MAX_YAW_ACCEL_BOUND_DPS2,
    DriveLimits,
)
from balancebot_node_helpers.cli import ArgumentParser

from balancebot_tuner import cli
from balancebot_tuner.episode import run_episode

PROG = 'yaw_step'
STEP_T_S = 1.0
DURATION_S = 3.0


def step_scenario(base: Any, yaw_rate_dps: float) -> Any:
    """``base`` standing still, no disturbance, one yaw-rate command at :data:`STEP_T_S`."""
    from balancebot_sim.scenario import DriveCommand

    return dataclasses.replace(
        base, duration_s=DURATION_S, disturbances=(),
        drive=(DriveCommand(0.0), DriveCommand(STEP_T_S, 0.0, float(yaw_rate_dps))))


def step_figures(t: np.ndarray, w: np.ndarray, target: float) -> dict[str, float]:
    """Rise time 10-90 % (s), overshoot (% of target), 5 % settling (s), final error (deg/s).

    ``t`` (s) and ``w`` (deg/s) from the step on; NaN where the response never gets there.
    """
    rel = t - STEP_T_S
    after = rel >= 0.0
    r, y = rel[after], w[after]

    def first(level: float) -> float:
        idx = np.flatnonzero(y >= level * target)
        return float(r[idx[0]]) if idx.size else math.nan

    outside = np.abs(y - target) > 0.05 * abs(target)
    idx = np.flatnonzero(outside)
    settle = 0.0 if idx.size == 0 else (float(r[idx[-1] + 1]) if idx[-1] + 1 < r.size
                                        else math.nan)
    last = r >= r[-1] - 1.0
    return {'rise_s': first(0.9) - first(0.1),
            'overshoot_pct': max(0.0, 100.0 * (float(np.max(y)) - target) / target),
            'settling_s': settle,
            'final_error_dps': float(np.mean(y[last]) - target)}


def measure(scenario: Any, controller: str, seeds: Sequence[int], yaw_rate_dps: float, *,
            kp: float, ki: float) -> dict[str, dict[str, list[float]]]:
    """Figures of every seed for the ``step`` and ``shaped`` references (module doc)."""
    sc = step_scenario(scenario, yaw_rate_dps)
    cases = {'step': DriveLimits(max_yaw_accel_dps2=MAX_YAW_ACCEL_BOUND_DPS2),
             'shaped': DriveLimits()}
    out: dict[str, dict[str, list[float]]] = {}
    for case, limits in cases.items():
        rows: dict[str, list[float]] = {}
        for seed in seeds:
            tr = run_episode(sc, controller, seed=int(seed),
                             drive_options={'limits': limits, 'kp_nms_per_rad': kp,
                                            'ki_nm_per_rad': ki})
            if tr.fallen:
                msg = f'{controller} fell in the yaw step (seed {seed}); no figures'
                raise cli.CliError(msg)
            fig = step_figures(tr.t_s, np.degrees(tr.yaw_rate_radps), yaw_rate_dps)
            fig['max_dtau_nm'] = float(np.max(np.abs(tr.yaw_torque_cmd_nm)))
            for key, value in fig.items():
                rows.setdefault(key, []).append(value)
        out[case] = rows
    return out


def format_result(result: dict[str, dict[str, list[float]]]) -> str:
    """Table: case, then mean [worst] of each figure."""
    keys = ('rise_s', 'overshoot_pct', 'settling_s', 'final_error_dps', 'max_dtau_nm')
    rows = []
    for case, figs in result.items():
        cells: list[Any] = [case]
        for key in keys:
            vals = np.asarray(figs[key], dtype=float)
            worst = vals[np.argmax(np.abs(np.nan_to_num(vals, nan=np.inf)))]
            cells.append(f'{np.mean(vals):.4g} [{worst:.4g}]')
        rows.append(cells)
    return cli.format_table(['reference', *keys], rows)


def build_parser() -> argparse.ArgumentParser:
    """Argument parser of the yaw_step CLI."""
    parser = ArgumentParser(prog=PROG, description='Step response of the yaw-rate loop.')
    parser.add_argument('--controller', default='lqr', help='balance controller (default lqr)')
    parser.add_argument('--scenario', default='drive', help='plant (default: drive)')
    parser.add_argument('--set', dest='overrides', action='append', default=[],
                        metavar='KEY=VALUE', help='scenario override (repeatable)')
    parser.add_argument('--seeds', type=int, default=5)
    parser.add_argument('--seed-start', type=int, default=0)
    parser.add_argument('--yaw-rate-dps', type=float, default=45.0)
    parser.add_argument('--kp', type=float, default=DEFAULT_YAW_KP_NMS_PER_RAD,
                        help='yaw PI kp, N*m*s/rad')
    parser.add_argument('--ki', type=float, default=DEFAULT_YAW_KI_NM_PER_RAD,
                        help='yaw PI ki, N*m/rad')
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point; returns the exit code."""
    args = build_parser().parse_args(argv)

    def body() -> int:
        if not (math.isfinite(args.yaw_rate_dps) and args.yaw_rate_dps > 0.0):
            msg = f'--yaw-rate-dps must be > 0, got {args.yaw_rate_dps!r}'
            raise cli.CliError(msg)
        overrides = cli.parse_options(args.overrides, 'scenario override')
        scenario = cli.load_scenario_arg(args.scenario, overrides)
        seeds = cli.seed_list(args.seeds, args.seed_start, scenario.seed)
        result = measure(scenario, args.controller, seeds, args.yaw_rate_dps, kp=args.kp,
                         ki=args.ki)
        print(f'{PROG}: {args.controller} on {scenario.name}, {args.yaw_rate_dps:g} deg/s at '
              f't = {STEP_T_S:g} s, kp {args.kp:g} N*m*s/rad, ki {args.ki:g} N*m/rad, seeds '
              f'{seeds[0]}..{seeds[-1]}; mean [worst]')
        print(format_result(result))
        return 0

    return cli.run_main(PROG, body)


if __name__ == '__main__':
    sys.exit(main())
