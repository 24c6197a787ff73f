"""Reproduction of the paper's Tables 3-4: fuzzy controllers vs baselines over many seeds.

``python -m balancebot_tuner.compare --scenarios case1 case2 --seeds 20 --out results/comparison``
runs every controller (default: dflc, t1fnn, fcmac, lqr, pid, and mjaya-dflc when
``balancebot_control/data/tuned_eta.yaml`` exists) on every scenario for seeds ``0..S-1`` with the
episode runner, computes :func:`balancebot_tuner.metrics.episode_metrics`, aggregates them (mean,
std, worst over seeds), measures the compute time per control step of every controller in this
one process, and writes ``comparison.json``, ``comparison.md`` and the figures (Figs 6-9 / 11-14
style, one seed, all controllers overlaid, plus the DFLC learning parameters) and the Pareto
view ``<scenario>_pareto.png``: tilt RMSE against x RMS (marker size: effort) and against effort,
every controller a point, with the LQR front swept over a grid of its weights (q_theta, q_x, R;
:data:`PARETO_GRID`, same seeds; ``--no-pareto`` skips it). ``--engine``,
``--executor``, ``--scheduler`` (balancebot_tuner.executors) choose how the episodes run; the
tables do not depend on them.

A drive scenario (``--scenarios drive``, issue #13) adds the velocity and yaw-rate RMSE columns
(true vs commanded, 1 s after each command left out), its x RMS is the tracking error
``x - x_ref(t)`` against the moving reference, its figures add commanded vs actual speed and yaw
rate and the top-down path, and its episodes run on the scalar engine (docs/metrics.md,
"Driving").
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from concurrent.futures import Executor
from pathlib import Path
from typing import Any

import numpy as np
from balancebot_node_helpers.cli import ArgumentParser

from balancebot_tuner.executors import (
    add_executor_arguments,
    cluster_workers,
    engine_for,
    map_episodes,
    open_executor,
)
from balancebot_tuner.metrics import DEFAULT_BAND_DEG, DEFAULT_HOLD_S, DRIVE_SETTLE_S

#: Paper Table 3 (RMSE, compute time) and Table 4 (settling, overshoot, peak after impulse).
PAPER = {
    't1fnn': {'compute_us': 13.0,
              'case1': {'tilt_rmse_deg': 0.9221, 'settling_time_s': 0.55, 'overshoot_deg': 0.35,
                        'peak_after_impulse_deg': 1.10},
              'case2': {'tilt_rmse_deg': 1.7599, 'settling_time_s': 0.75, 'overshoot_deg': 0.25,
                        'peak_after_impulse_deg': 1.45}},
    'fcmac': {'compute_us': 17.0,
              'case1': {'tilt_rmse_deg': 0.8525, 'settling_time_s': 0.35, 'overshoot_deg': 0.12,
                        'peak_after_impulse_deg': 0.85},
              'case2': {'tilt_rmse_deg': 1.7238, 'settling_time_s': 0.55, 'overshoot_deg': 0.18,
                        'peak_after_impulse_deg': 0.95}},
    'mjaya-dflc': {'compute_us': 21.0,
                   'case1': {'tilt_rmse_deg': 0.8391, 'settling_time_s': 0.25,
                             'overshoot_deg': 0.10, 'peak_after_impulse_deg': 0.20},
                   'case2': {'tilt_rmse_deg': 1.6969, 'settling_time_s': 0.38,
                             'overshoot_deg': 0.10, 'peak_after_impulse_deg': 0.35}},
}
#: Our controller -> the paper row it is compared with.
PAPER_ROW = {'t1fnn': 't1fnn', 'fcmac': 'fcmac', 'dflc': 'mjaya-dflc', 'mjaya-dflc': 'mjaya-dflc'}
DEFAULT_CONTROLLERS = ('dflc', 't1fnn', 'fcmac', 'lqr', 'pid')
TABLE_METRICS = (
    ('tilt_rmse_deg', 'RMSE (deg)', 3),
    ('settling_time_s', 'T_s (s)', 2),
    ('overshoot_deg', 'overshoot (deg)', 2),
    ('peak_after_impulse_deg', 'peak after impulse (deg)', 2),
    ('recovery_time_s', 'recovery (s)', 2),
    ('effort_integral_nms', 'effort: integral of abs(u) dt (N*m*s)', 2),
    ('u_max_nm', 'max abs u (N*m)', 2),
    ('final_drift_m', 'final drift abs x (m)', 2),
    ('x_rms_m', 'x RMS (m)', 2),
)
#: Extra leading columns of a drive scenario's table.
DRIVE_TABLE_METRICS = (
    ('velocity_rmse_mps', 'velocity RMSE (m/s)', 3),
    ('yaw_rate_rmse_dps', 'yaw-rate RMSE (deg/s)', 2),
)
#: The issue #13 goal for a drive scenario: no fall and a velocity RMSE at most this, m/s.
DRIVE_GOAL_VELOCITY_RMSE_MPS = 0.1


#: LQR weights swept for the Pareto front (q_x_dot, q_theta_dot stay at lqr.DEFAULT_Q's).
PARETO_GRID = {'q_theta': (100.0, 300.0, 1e3, 3e3, 1e4, 1e5), 'q_x': (1.0, 10.0, 100.0),
               'r': (0.3, 3.0)}
PARETO_AXES = ('tilt_rmse_deg', 'x_rms_m', 'effort_integral_nms')


class CompareError(ValueError):
    """Invalid compare option; the message names it."""


def default_controllers() -> list[str]:
    """The default list, with ``mjaya-dflc`` when the tuned learning rates exist."""
    from balancebot_control.learning import TUNED_ETA_FILE

    names = list(DEFAULT_CONTROLLERS)
    if TUNED_ETA_FILE.is_file():
        names.insert(1, 'mjaya-dflc')
    return names


def _scenario(name: str, duration_s: float | None) -> Any:
    from balancebot_sim.scenario import load_scenario

    return load_scenario(name, None if duration_s is None else {'duration_s': duration_s})


def _drives(name: str, duration_s: float | None) -> bool:
    from balancebot_tuner.episode import scenario_drives

    return scenario_drives(_scenario(name, duration_s))


def table_metrics(drives: bool) -> tuple[tuple[str, str, int], ...]:
    """Columns of a scenario's table: the drive metrics first for a drive scenario."""
    return (*DRIVE_TABLE_METRICS, *TABLE_METRICS) if drives else TABLE_METRICS


def _episode_row(traj: Any) -> dict[str, Any]:
    """Worker side: metrics dict (+ compute time, us/step, None with the batch engine)."""
    from balancebot_tuner.metrics import episode_metrics

    metrics = episode_metrics(traj)
    us = traj.controller_time_us[np.isfinite(traj.controller_time_us)]
    metrics['compute_us_per_step'] = float(np.mean(us)) if us.size else None
    return metrics


def timing_pass(controllers: Sequence[str], scenario_name: str, seed: int,
                duration: float | None) -> tuple[dict[str, Any], dict[str, float]]:
    """Run one episode per controller in THIS process: trajectories + median us/step."""
    from balancebot_tuner.episode import run_episode

    trajs: dict[str, Any] = {}
    timing: dict[str, float] = {}
    sc = _scenario(scenario_name, duration)
    for name in controllers:
        run_episode(sc, name, seed=seed)                  # warm-up (prior fit cache, imports)
        traj = run_episode(sc, name, seed=seed)
        trajs[name] = traj
        us = traj.controller_time_us[np.isfinite(traj.controller_time_us)]
        timing[name] = float(np.median(us)) if us.size else math.nan
    return trajs, timing


def _fmt(agg: dict[str, Any] | None, digits: int) -> str:
    if not agg or agg.get('n', 0) == 0 or agg.get('mean') is None:
        return 'n/a'
    return f"{agg['mean']:.{digits}f} ± {agg['std']:.{digits}f} ({agg['worst']:.{digits}f})"


def _paper(controller: str, scenario: str, key: str) -> str:
    row = PAPER.get(PAPER_ROW.get(controller, ''), {})
    value = row.get(scenario, {}).get(key) if key != 'compute_us' else row.get('compute_us')
    return '-' if value is None else f'{value:g}'


def render_markdown(result: dict[str, Any]) -> str:
    """comparison.md from the result dict written to comparison.json."""
    lines = ['# Reproduction of Tables 3-4 (balancebot)', '',
             f"Command: `{result['command']}`", '',
             f"Seeds {_seed_range(result)} per scenario; cells are **mean ± std (worst)** over "
             'the episodes where the metric is defined (worst = max; falls end an episode). '
             "Paper values (Tables 3-4) are in brackets; the paper's MJaya-DFLC row is set "
             'beside our dflc and mjaya-dflc. Metrics: docs/metrics.md (true state, '
             f'{DEFAULT_BAND_DEG:g} deg settling band held {DEFAULT_HOLD_S:g} s). Compute time: '
             'median us per control step of `compute` (both '
             'branches, adaptation and fusion), all controllers measured in one process '
             f"({result['timing_scenario']}, seed {result['plot_seed']}).", '']
    driving = set(result.get('drive_scenarios', ()))
    for sc in result['scenarios']:
        columns = table_metrics(sc in driving)
        lines += [f'## {sc}', '']
        if sc in driving:
            lines += [f'Driven: velocity and yaw-rate RMSE of the true state against the '
                      f'commanded profile, the first {DRIVE_SETTLE_S:g} s after each command '
                      'left out; x RMS and final drift against the moving (shaped) x_ref(t) '
                      '(docs/metrics.md, "Driving").', '']
        header = ['controller', 'falls'] + [label for _, label, _ in columns]
        header += ['compute (us/step)']
        lines.append('| ' + ' | '.join(header) + ' |')
        lines.append('|' + '---|' * len(header))
        for name in result['controllers']:
            agg = result['aggregate'][sc][name]
            cells = [name, f"{agg['fell']}/{agg['episodes']}"]
            for key, _, digits in columns:
                paper = _paper(name, sc, key)
                cell = _fmt(agg.get(key), digits)
                cells.append(cell + ('' if paper == '-' else f' [{paper}]'))
            us = result['compute_us'].get(name)
            paper_us = _paper(name, sc, 'compute_us')
            cells.append(f'{us:.1f}' + ('' if paper_us == '-' else f' [{paper_us}]'))
            lines.append('| ' + ' | '.join(cells) + ' |')
        lines.append('')
    lines += ['## Compute time ratios (same process)', '']
    ref = result['compute_us'].get('t1fnn')
    for name, us in result['compute_us'].items():
        ratio = f' = {us / ref:.2f} x T1FNN' if ref else ''
        lines.append(f'- {name}: {us:.1f} us/step{ratio}')
    lines += ['', 'Paper (Table 3): T1FNN 13 us, FCMAC 17 us, MJaya-DFLC 21 us (1.6 x T1FNN).', '']
    if result.get('pareto'):
        lines += pareto_markdown(result['pareto'], result['scenarios'])
    for sc in result['scenarios']:
        if sc in driving:
            lines += drive_goal_lines(result, sc)
    lines += ['## Where and why our numbers disagree with the paper', '']
    lines += disagreement_notes(result)
    lines += ['', '## Figures', '']
    for fig in result['figures']:
        lines.append(f'- [{fig}]({fig})')
    lines.append('')
    return '\n'.join(lines)


def drive_goal_lines(result: dict[str, Any], scenario: str) -> list[str]:
    """Which controllers meet the issue #13 goal on a drive scenario (computed from the table)."""
    goal = DRIVE_GOAL_VELOCITY_RMSE_MPS
    lines = [f'## {scenario}: the driving goal (no fall, velocity RMSE <= {goal:g} m/s)', '']
    for name in result['controllers']:
        agg = result['aggregate'][scenario][name]
        v = agg.get('velocity_rmse_mps') or {}
        worst, mean = v.get('worst'), v.get('mean')
        ok = agg['fell'] == 0 and worst is not None and worst <= goal
        lines.append(
            f"- {name}: {'meets it' if ok else 'does NOT meet it'} (falls "
            f"{agg['fell']}/{agg['episodes']}, velocity RMSE mean "
            f"{'n/a' if mean is None else f'{mean:.3f}'}, worst "
            f"{'n/a' if worst is None else f'{worst:.3f}'} m/s).")
    lines.append('')
    return lines


def pareto_markdown(pareto: dict[str, Any], scenarios: Sequence[str]) -> list[str]:
    """Controllers against the LQR weight sweep: the dominating weighting with the lowest RMSE."""
    lines = ['## Against the LQR weight sweep (Pareto view)', '',
             f"LQR grid: q_theta {pareto['grid']['q_theta']}, q_x {pareto['grid']['q_x']}, "
             f"R {pareto['grid']['r']} (q_x_dot, q_theta_dot of lqr.DEFAULT_Q), same seeds. A "
             'weighting dominates a controller when its tilt RMSE, x RMS and effort are all '
             'no larger (means over the episodes that did not fall; a weighting with a fall '
             'dominates nothing).', '',
             '| scenario | controller | tilt RMSE (deg) | x RMS (m) | effort (N*m*s) | '
             'dominating LQR weightings | lowest-RMSE one: q, R -> RMSE, x RMS, effort | '
             'RMSE excess |', '|---|---|---|---|---|---|---|---|']
    for sc in scenarios:
        for name, p in pareto[sc]['points'].items():
            d = pareto[sc]['dominance'][name]
            b = d['best']
            best = ('-' if b is None else
                    f"q={[float(f'{v:.3g}') for v in b['q']]}, R={b['r']:g} -> "
                    f"{b['tilt_rmse_deg']:.3f}, {b['x_rms_m']:.3f}, "
                    f"{b['effort_integral_nms']:.2f}")
            excess = '-' if d['rmse_excess'] is None else f"{100 * d['rmse_excess']:.1f} %"
            cells = [sc, name, *(('n/a' if p[k] is None else f'{p[k]:.3f}')
                                 for k in PARETO_AXES), str(d['dominated_by']), best, excess]
            lines.append('| ' + ' | '.join(cells) + ' |')
    lines.append('')
    return lines


def disagreement_notes(result: dict[str, Any]) -> list[str]:
    """Plain statements comparing our aggregates with the paper's values (computed, not canned)."""
    notes = []
    for sc in result['scenarios']:
        for name in result['controllers']:
            paper_row = PAPER.get(PAPER_ROW.get(name, ''), {}).get(sc)
            if not paper_row:
                continue
            agg = result['aggregate'][sc][name]
            ours = agg.get('tilt_rmse_deg', {}).get('mean')
            peak = agg.get('peak_after_impulse_deg', {}).get('mean')
            if ours is None:
                continue
            notes.append(
                f"- {sc}/{name}: RMSE {ours:.3f} deg vs paper {paper_row['tilt_rmse_deg']:g} "
                f"({ours / paper_row['tilt_rmse_deg']:.1f} x); peak after impulse "
                f"{'n/a' if peak is None else f'{peak:.2f}'} deg vs paper "
                f"{paper_row['peak_after_impulse_deg']:g}; falls {agg['fell']}/{agg['episodes']}.")
    for sc in result['scenarios']:
        if sc in result.get('drive_scenarios', ()):
            continue   # a moving x_ref: drift is tracking, see the drive section
        drift = {c: result['aggregate'][sc][c].get('final_drift_m', {}).get('mean')
                 for c in result['controllers']}
        fuzzy = {c: v for c, v in drift.items() if c in PAPER_ROW and v is not None}
        if fuzzy:
            xrms = {c: result['aggregate'][sc][c].get('x_rms_m', {}).get('mean')
                    for c in result['controllers']}
            measured = (f'- {sc}: final wheel drift (mean) '
                        + ', '.join(f'{c} {v:.2f} m' for c, v in drift.items() if v is not None)
                        + '; x RMS (mean) '
                        + ', '.join(f'{c} {v:.2f} m' for c, v in xrms.items() if v is not None)
                        + '.')
            if max(fuzzy.values()) > 0.3:
                why = (' Some fuzzy controllers roll away: the online adaptation of the tilt '
                       "branch's centres/spreads (12)-(14) learns a torque offset that the "
                       'saturated wheel branch cannot overcome (docs/dflc.md, "Adaptation versus '
                       'position").')
            else:
                why = (' The drift of the fuzzy controllers is bounded by the position loop '
                       'through theta_ref (docs/dflc.md, a deviation from the paper); without it '
                       'they roll away by metres. Their x RMS stays several times the LQR/PID '
                       "one: the wheel branch's share of the torque (1 - alpha) saturates a few "
                       'centimetres from x_ref.')
            notes.append(measured + why)
    kick_sc = result.get('kick_scenario', result['scenarios'][0])
    lqr = result['aggregate'][kick_sc].get('lqr')
    kick = result.get('impulse_kick')
    if lqr and kick:
        notes.append(
            f"- Even the LQR (model-based, full state) has a {kick_sc} RMSE of "
            f"{lqr['tilt_rmse_deg']['mean']:.3f} deg and a peak after the impulse of "
            f"{_fmt(lqr.get('peak_after_impulse_deg'), 2)} deg. The {kick['torque_nm']:g} N*m x "
            f"{kick['duration_s']:g} s body impulse changes the tilt rate by "
            f"{kick['dtheta_dot_dps']:.0f} deg/s within {kick['duration_s']:g} s (plant model, "
            'zero motor torque), i.e. up to '
            f"{kick['dtheta_dot_dps'] * 0.01:.1f} deg of tilt per 10 ms control period, and "
            'no sampled controller sees it before the next sample. Even an ideal bang-bang '
            'controller with perfect, '
            f"noise-free state and the full {kick['torque_limit_nm']:g} N*m from the next "
            'sample on reaches a peak of '
            f"{kick['min_peak_deg']:.2f} deg from upright rest (compare.minimum_impulse_peak_deg)"
            ", before adding the ~1 deg noise floor of the tilt under the paper's noise levels. "
            "Table 4's peaks of 0.2-0.35 deg (MJaya-DFLC) are therefore not reachable on this "
            "plant and the paper's absolute values cannot be reproduced; only the ranking can "
            'be examined.')
    notes.append(
        "- The paper's RMSE over 10 s with process noise 0.05 and sensor noise 0.03 is "
        'dominated by the noise floor and the impulse; our noise injection (docs/model.md) '
        "may differ from the paper's unstated one, which shifts every RMSE.")
    notes.append(
        '- The DFLC here is the working variant (LQR prior projected on the fuzzy basis; '
        'docs/dflc.md); the paper-literal variant (w(0) in +-1e-3) falls within '
        "half a second (docs/dflc.md), so none of the paper's fuzzy numbers could come from "
        'the literal configuration on this plant. T1FNN and FCMAC get the same prior and '
        'conditions (docs/baselines.md).')
    notes.append(
        '- Compute time: the paper reports the DFLC 1.6 x slower than T1FNN although it '
        'evaluates 3 rules instead of 9; in Python the per-step cost is dominated by the '
        'interpreter, not by the rule count (see bench/controllers.py and docs/dflc.md).')
    return notes


def impulse_kick(scenario: Any) -> dict[str, float] | None:
    """Tilt-rate change caused by the scenario's first body-torque pulse (linearized model).

    ``dtheta_dot = a / (a c - b^2) * torque * duration`` is the body-torque input of the
    linearized tilt dynamics (docs/model.md); the largest tilt deceleration the motor can apply
    is ``(a + b / r) / (a c - b^2) * torque_limit``.
    """
    pulses = [d for d in scenario.disturbances if getattr(d, 'torque_nm', 0.0)]
    if not pulses:
        return None
    d = pulses[0]
    p = scenario.plant
    a, b, c = p.translating_mass, p.coupling, p.body_inertia_axle
    det = a * c - b * b
    limit = float(scenario.actuator.torque_limit_nm)
    return {'torque_nm': float(d.torque_nm), 'duration_s': float(d.duration_s),
            'dtheta_dot_dps': math.degrees(a / det * d.torque_nm * d.duration_s),
            'torque_limit_nm': limit,
            'max_decel_dps2': math.degrees((a + b / p.wheel_radius_m) / det * limit),
            'min_peak_deg': minimum_impulse_peak_deg(scenario, d)}


def minimum_impulse_peak_deg(scenario: Any, pulse: Any) -> float:
    """Smallest tilt excursion any sampled controller could achieve after ``pulse``.

    Nonlinear plant from upright rest, the pulse starting at t = 0; the controller can only act
    from the next sample (t = Ts, having seen the kick) and then applies the full torque
    against it (bang-bang, perfect state knowledge, no noise) until the tilt rate is reversed.
    Returns the peak |theta| in degrees: a lower bound for ``peak_after_impulse``.
    """
    from balancebot_sim.dynamics import rk4_step

    ts = float(scenario.sample_time_s)
    limit = float(scenario.actuator.torque_limit_nm)
    sign = math.copysign(1.0, pulse.torque_nm)
    h = ts / 20.0
    state = np.zeros(4)
    peak = 0.0
    t = 0.0
    while t < 1.0:
        tau = pulse.torque_nm if t < pulse.duration_s - 1e-12 else 0.0
        u = sign * limit if t >= ts - 1e-12 else 0.0
        state = rk4_step(state, u, scenario.plant, h, 1, body_torque=tau)
        t += h
        peak = max(peak, abs(state[2]))
        if t >= pulse.duration_s and sign * state[3] <= 0.0:
            break
    return math.degrees(peak)


def pareto_weights() -> list[dict[str, Any]]:
    """LQR options of every grid point of :data:`PARETO_GRID` (q, r)."""
    from balancebot_control.lqr import DEFAULT_Q

    return [{'q': [q_x, DEFAULT_Q[1], q_th, DEFAULT_Q[3]], 'r': r}
            for q_th in PARETO_GRID['q_theta'] for q_x in PARETO_GRID['q_x']
            for r in PARETO_GRID['r']]


def _means(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    kept = [r for r in rows if not r['fell']]
    out: dict[str, Any] = {k: (float(np.mean([r[k] for r in kept])) if kept else None)
                           for k in PARETO_AXES}
    out['falls'] = len(rows) - len(kept)
    return out


def dominates(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """``a`` is no worse than ``b`` on every axis of :data:`PARETO_AXES` and better on one."""
    if a['falls'] or any(a[k] is None or b[k] is None for k in PARETO_AXES):
        return False
    no_worse = all(a[k] <= b[k] for k in PARETO_AXES)
    return no_worse and any(a[k] < b[k] for k in PARETO_AXES)


def pareto_summary(front: Sequence[dict[str, Any]],
                   points: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Per controller: the LQR weighting with the lowest tilt RMSE among those dominating it."""
    out = {}
    for name, p in points.items():
        dom = [f for f in front if dominates(f, p)]
        best = min(dom, key=lambda f: f['tilt_rmse_deg']) if dom else None
        out[name] = {'dominated_by': len(dom), 'best': best,
                     'rmse_excess': (None if best is None else
                                     p['tilt_rmse_deg'] / best['tilt_rmse_deg'] - 1.0)}
    return out


def _seed_range(result: dict[str, Any]) -> str:
    start = int(result.get('seed_start', 0))
    return f"{start}..{start + result['seeds'] - 1}"


def run_pareto(scenarios: Sequence[str], seeds: int, duration: float | None,
               per_episode: dict[str, dict[str, list]], *, engine: str,
               executor: Executor | None, workers: int, seed_start: int = 0) -> dict[str, Any]:
    """LQR grid on the same scenarios and seeds; front, controller points, dominance."""
    from balancebot_tuner.batch_episode import EpisodeJob

    grid = pareto_weights()
    cells = [(s, g, seed) for s in scenarios for g in range(len(grid))
             for seed in range(seed_start, seed_start + seeds)]
    jobs = [EpisodeJob(_scenario(s, duration), 'lqr', seed, grid[g]) for s, g, seed in cells]
    rows = map_episodes(jobs, _episode_row, engine=engine, executor=executor, workers=workers)
    out: dict[str, Any] = {'grid': PARETO_GRID}
    for s in scenarios:
        front = []
        for g, opts in enumerate(grid):
            mine = [r for r, (sc, gi, _) in zip(rows, cells, strict=True) if sc == s and gi == g]
            front.append({'q': opts['q'], 'r': opts['r'], **_means(mine)})
        points = {c: _means(per_episode[s][c]) for c in per_episode[s]}
        out[s] = {'front': front, 'points': points,
                  'dominance': pareto_summary(front, points)}
    return out


def run_compare(controllers: Sequence[str], scenarios: Sequence[str], seeds: int, out: Path, *,
                workers: int = 2, plot_seed: int = 0, duration: float | None = None,
                command: str = '', engine: str = 'batch',
                executor: Executor | None = None, pareto: bool = True,
                seed_start: int = 0) -> dict[str, Any]:
    """Run everything, write comparison.json/.md and figures into ``out``; return the result.

    Seeds ``seed_start .. seed_start + seeds - 1`` per scenario (held-out comparisons start
    past every seed a tuning used, e.g. 100).

    ``engine`` / ``executor`` (balancebot_tuner.executors): how the episodes run; None builds a
    process pool of ``workers`` (none with 1). The compute times come from the timing pass.
    ``pareto``: also sweep the LQR weights (:func:`run_pareto`) and draw the Pareto figures.
    """
    from balancebot_tuner.batch_episode import EpisodeJob
    from balancebot_tuner.metrics import aggregate
    from balancebot_tuner.plots import plot_learning, plot_overlay, plot_pareto, plot_path

    if seeds < 1:
        msg = f'compare --seeds must be >= 1, got {seeds}'
        raise CompareError(msg)
    if seed_start < 0:
        msg = f'compare --seed-start must be >= 0, got {seed_start}'
        raise CompareError(msg)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(c, s, seed, duration)
            for s in scenarios for c in controllers
            for seed in range(seed_start, seed_start + seeds)]
    from balancebot_control.registry import make_controller
    descriptions = {}
    for c in controllers:   # builds (and caches) the fuzzy priors once, before the pool forks
        for sc in scenarios:
            ctl = make_controller(c, _scenario(sc, duration))
        descriptions[c] = getattr(ctl, 'description', '')
    t0 = time.perf_counter()
    episode_jobs = [EpisodeJob(_scenario(s, duration), c, seed) for c, s, seed, _ in jobs]
    with contextlib.ExitStack() as stack:
        if executor is None:
            executor = stack.enter_context(open_executor('process', workers))
        rows = map_episodes(episode_jobs, _episode_row, engine=engine, executor=executor,
                            workers=workers)
        per_episode: dict[str, dict[str, list]] = {s: {c: [] for c in controllers}
                                                   for s in scenarios}
        for (c, s, _seed, _), metrics in zip(jobs, rows, strict=True):
            per_episode[s][c].append(metrics)
        front = (run_pareto(scenarios, seeds, duration, per_episode, engine=engine,
                            executor=executor, workers=workers, seed_start=seed_start)
                 if pareto else None)
    wall = time.perf_counter() - t0
    agg = {s: {c: aggregate(per_episode[s][c]) for c in controllers} for s in scenarios}

    figures: list[str] = []
    if front is not None:
        for sc in scenarios:
            name = f'{sc}_pareto.png'
            plot_pareto(front[sc]['front'], front[sc]['points'], out / name,
                        f'{sc}, seeds {seed_start}..{seed_start + seeds - 1}: controllers '
                        'and the LQR weight sweep')
            figures.append(name)
    compute_us: dict[str, float] = {}
    for i, sc in enumerate(scenarios):
        trajs, timing = timing_pass(controllers, sc, plot_seed, duration)
        if i == 0:
            compute_us = timing
        quantities = ['tilt', 'control', 'tilt_error', 'wheel_displacement']
        if _drives(sc, duration):
            quantities += ['speed', 'yaw_rate']
            name = f'{sc}_path.png'
            plot_path(trajs, out / name, f'{sc}, seed {plot_seed}: top-down path')
            figures.append(name)
        for quantity in quantities:
            name = f'{sc}_{quantity}.png'
            plot_overlay(trajs, quantity, out / name, f'{sc}, seed {plot_seed}: {quantity}')
            figures.append(name)
        for c in controllers:
            if c in ('dflc', 'mjaya-dflc', 'dflc-literal') and trajs[c].telemetry:
                name = f'{sc}_{c}_learning.png'
                plot_learning(trajs[c], out / name, f'{sc}, seed {plot_seed}: {c} parameters')
                figures.append(name)
    driving = [s for s in scenarios if _drives(s, duration)]
    kick_sc = next((s for s in scenarios if s not in driving), scenarios[0])
    result = {
        'impulse_kick': impulse_kick(_scenario(kick_sc, duration)), 'kick_scenario': kick_sc,
        'command': command, 'controllers': list(controllers), 'scenarios': list(scenarios),
        'seeds': seeds, 'seed_start': seed_start, 'plot_seed': plot_seed,
        'timing_scenario': scenarios[0],
        'drive_scenarios': driving,
        'duration_override_s': duration, 'wall_time_s': wall, 'workers': workers,
        'engine': engine,
        'aggregate': agg, 'episodes': per_episode, 'compute_us': compute_us,
        'paper': PAPER, 'paper_row': PAPER_ROW, 'descriptions': descriptions,
        'figures': figures, 'pareto': front,
    }
    (out / 'comparison.json').write_text(json.dumps(result, indent=1, default=float))
    (out / 'comparison.md').write_text(render_markdown(result))
    return result


def build_parser() -> argparse.ArgumentParser:
    """CLI options (module docstring)."""
    p = ArgumentParser(prog='python -m balancebot_tuner.compare', description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--scenarios', nargs='+', default=['case1', 'case2'])
    p.add_argument('--controllers', nargs='+', default=None,
                   help='registry names (default: dflc [mjaya-dflc] t1fnn fcmac lqr pid)')
    p.add_argument('--seeds', type=int, default=20, help='S seeds per scenario')
    p.add_argument('--seed-start', type=int, default=0,
                   help='first seed (held-out comparisons: past every tuning seed, e.g. 100)')
    p.add_argument('--out', type=Path, default=Path('results/comparison'))
    p.add_argument('--workers', type=int, default=min(2, os.cpu_count() or 1))
    add_executor_arguments(p, workers=False)
    p.add_argument('--plot-seed', type=int, default=0)
    p.add_argument('--no-pareto', action='store_true',
                   help='skip the LQR weight sweep and the Pareto figures')
    p.add_argument('--duration', type=float, default=None,
                   help="override the scenarios' duration_s (tests)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    args = build_parser().parse_args(argv)
    from balancebot_control.registry import controller_names

    controllers = args.controllers or default_controllers()
    unknown = [c for c in controllers if c not in controller_names()]
    if unknown:
        print(f'compare: unknown controller(s) {unknown}; known: {controller_names()}',
              file=sys.stderr)
        return 2
    command = 'python -m balancebot_tuner.compare ' + ' '.join(
        sys.argv[1:] if argv is None else list(argv))
    try:
        engine = engine_for(args.engine, args.engine_explicit,
                            [_scenario(s, args.duration) for s in args.scenarios],
                            'compare')
        with open_executor(args.executor, args.workers, args.scheduler) as executor:
            result = run_compare(controllers, args.scenarios, args.seeds, args.out,
                                 workers=cluster_workers(executor, args.workers),
                                 plot_seed=args.plot_seed, duration=args.duration,
                                 command=command, engine=engine, executor=executor,
                                 pareto=not args.no_pareto, seed_start=args.seed_start)
    except (CompareError, ValueError) as exc:
        print(f'compare: {exc}', file=sys.stderr)
        return 2
    for sc in result['scenarios']:
        for c in result['controllers']:
            a = result['aggregate'][sc][c]
            drive = ''
            if sc in result['drive_scenarios']:
                drive = (f"v RMSE {_fmt(a.get('velocity_rmse_mps'), 3)} m/s  yaw-rate RMSE "
                         f"{_fmt(a.get('yaw_rate_rmse_dps'), 2)} deg/s  ")
            print(f"{sc:6s} {c:11s} falls {a['fell']}/{a['episodes']}  {drive}RMSE "
                  f"{_fmt(a.get('tilt_rmse_deg'), 3)} deg  x RMS {_fmt(a.get('x_rms_m'), 3)} m  "
                  f"effort {_fmt(a.get('effort_integral_nms'), 2)} N*m*s  compute "
                  f"{result['compute_us'].get(c, math.nan):.1f} us")
    print(f'wrote {args.out / "comparison.md"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
