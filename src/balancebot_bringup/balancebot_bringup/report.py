"""Bag (or core run) -> metrics table (balancebot_tuner.metrics) + figures (tuner plots).

:func:`trajectory_from_bag` rebuilds a :class:`balancebot_tuner.episode.Trajectory` from a graph
bag: true state from ``/plant/ground_truth`` (row k = sample k), commands from
``/wheel_torque_cmd`` and applied torques from ``/plant/applied_torque`` matched by stamp, the
estimate from ``/imu/data`` + ``/joint_states`` (tilt-corrected odometry), the scenario and the
outcome from the final ``/plant/episode_status``. Rows follow the episode runner's convention
(N = steps rows, or up to the fall sample), so the same metrics apply to graph and core runs.

A drive scenario's bag (issue #13) also fills the drive arrays (:func:`drive_arrays`): the
commanded profile from the scenario, the shaped reference from ``/drive/reference``, the true yaw
and yaw rate from ``/plant/ground_truth``, ``dtau`` from ``torque.z`` of ``/wheel_torque_cmd`` and
``/plant/applied_torque``, the world path from ``/plant/ground_truth_pose`` (when recorded; else
rebuilt from the true sagittal steps along the true heading). The table then gains the velocity
and yaw-rate RMSE, and the figures the commanded vs actual speed and yaw rate and the top-down
path.

``report BAG [BAG ...] --out DIR`` writes DIR/report.md, DIR/summary.json and PNG figures;
``report --core SCENARIO --controller NAME`` does the same for a core episode (no ROS). Errors (a
missing or unreadable bag, an unknown scenario or controller): one line on stderr, exit code 2.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from balancebot_node_helpers import cli


class ReportError(ValueError):
    """A bag lacks what the report needs (the message names the topic)."""


def _key(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _pitch(q: Any) -> float:
    from balancebot_control.ros_conversions import quaternion_to_pitch

    return quaternion_to_pitch(q.x, q.y, q.z, q.w)


def final_status(messages: Mapping[str, list[tuple[int, Any]]]) -> dict[str, Any]:
    """The last episode status in the bag (a dict; {} when absent)."""
    status: dict[str, Any] = {}
    for _, msg in messages.get('/plant/episode_status', []):
        try:
            status = json.loads(msg.data)
        except ValueError:
            continue
    return status


def scenario_of(status: Mapping[str, Any]) -> Any:
    """The scenario the plant ran, rebuilt from its status (source, seed, overrides)."""
    from balancebot_sim.scenario import load_scenario

    source = status.get('scenario_source') or status.get('scenario')
    if not source:
        msg = 'bag has no /plant/episode_status with a scenario: cannot rebuild the scenario'
        raise ReportError(msg)
    overrides: dict[str, Any] = {}
    if status.get('seed') is not None:
        overrides['seed'] = int(status['seed'])
    if status.get('duration_s') is not None:
        overrides['duration_s'] = float(status['duration_s'])
    if status.get('initial_tilt_deg') is not None:
        overrides['initial_state'] = {'theta_deg': float(status['initial_tilt_deg'])}
    return load_scenario(str(source), overrides)


def _planar_path(x: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """World (x, y) from the sagittal positions and the heading (mid-step yaw), m."""
    xy = np.zeros((x.size, 2))
    if x.size > 1:
        dx = np.diff(x)
        mid = yaw[:-1] + 0.5 * np.diff(np.unwrap(yaw))
        xy[1:, 0] = np.cumsum(dx * np.cos(mid))
        xy[1:, 1] = np.cumsum(dx * np.sin(mid))
    return xy + np.array([x[0], 0.0]) if x.size else xy


def drive_arrays(msgs: Mapping[str, list[tuple[int, Any]]], scenario: Any,
                 keys: Sequence[int], state: np.ndarray) -> dict[str, np.ndarray]:
    """The Trajectory's drive arrays for rows stamped ``keys`` (ns; module doc); NaN if absent."""
    from balancebot_sim.plant_node import odometry_yaw

    n = len(keys)
    t = np.array([k * 1e-9 for k in keys])
    cmd = np.array([scenario.drive_command_at(float(v)) for v in t]).reshape(n, 2)
    refs = {_key(m.header): (m.pose.pose.position.x, m.twist.twist.linear.x,
                             m.twist.twist.angular.z) for _, m in msgs.get('/drive/reference', [])}
    yaw = {_key(m.header): odometry_yaw(m) for _, m in msgs.get('/plant/ground_truth', [])}
    dtau = {_key(m.header): m.wrench.torque.z for _, m in msgs.get('/wheel_torque_cmd', [])}
    applied = {_key(m.header): m.wrench.torque.z
               for _, m in msgs.get('/plant/applied_torque', [])}
    pose = {_key(m.header): (m.pose.position.x, m.pose.position.y)
            for _, m in msgs.get('/plant/ground_truth_pose', [])}
    nan3 = (math.nan,) * 3
    yaw_rows = np.array([yaw.get(k, (math.nan, math.nan)) for k in keys], dtype=float)
    yaw_rows = yaw_rows.reshape(n, 2)
    if pose:
        xy = np.array([pose.get(k, (math.nan, math.nan)) for k in keys], dtype=float)
    else:
        xy = _planar_path(state[:, 0], yaw_rows[:, 0])
    return {'drive_cmd': cmd,
            'drive_ref': np.array([refs.get(k, nan3) for k in keys], dtype=float).reshape(n, 3),
            'yaw_rad': yaw_rows[:, 0].copy(), 'yaw_rate_radps': yaw_rows[:, 1].copy(),
            'yaw_rate_meas_radps': np.full(n, math.nan),
            'yaw_torque_cmd_nm': np.array([dtau.get(k, math.nan) for k in keys], dtype=float),
            'yaw_torque_applied_nm': np.array([applied.get(k, math.nan) for k in keys],
                                              dtype=float),
            'position_xy_m': xy.reshape(n, 2)}


def trajectory_from_bag(path: Path | str, controller_name: str = 'graph') -> Any:
    """Rebuild the episode's Trajectory from a graph bag (see module docstring)."""
    from balancebot_control.estimation import WheelOdometry
    from balancebot_control.ros_conversions import joint_arrays
    from balancebot_sim.plant_node import odometry_state
    from balancebot_tuner.episode import Trajectory, scenario_drives

    from balancebot_bringup.recorder import read_bag

    msgs = read_bag(path)
    status = final_status(msgs)
    scenario = scenario_of(status)
    truth: dict[int, tuple[float, float, float, float]] = {}
    for _, m in msgs.get('/plant/ground_truth', []):
        truth[_key(m.header)] = odometry_state(m)   # twist in base_link (exact inverse)
    if not truth:
        msg = f'bag {path} has no /plant/ground_truth messages'
        raise ReportError(msg)
    cmd = {_key(m.header): m.wrench.torque.y for _, m in msgs.get('/wheel_torque_cmd', [])}
    applied = {_key(m.header): m.wrench.torque.y
               for _, m in msgs.get('/plant/applied_torque', [])}
    imu = {_key(m.header): (_pitch(m.orientation), m.angular_velocity.y)
           for _, m in msgs.get('/imu/data', [])}
    joints = {}
    for _, m in msgs.get('/joint_states', []):
        try:
            joints[_key(m.header)] = joint_arrays(m)
        except ValueError:
            continue
    keys = sorted(truth)
    ts_ns = round(float(scenario.sample_time_s) * 1e9)
    gaps = [k for k in range(len(keys)) if abs(keys[k] - k * ts_ns) > ts_ns // 2]
    if gaps:
        k = gaps[0]
        msg = (f'bag {path}: /plant/ground_truth is not contiguous from t = 0 (row {k} stamped '
               f'{keys[k] * 1e-9:.3f} s); the recorder missed samples')
        raise ReportError(msg)
    fallen = bool(status.get('fallen', False))
    steps = int(status.get('steps') or scenario.steps)
    rows = min(len(keys), len(keys) if fallen else steps)
    keys_used = keys[:rows]
    odo = WheelOdometry(scenario.plant.wheel_radius_m, scenario.initial_state.x_m)
    est = np.full((rows, 4), np.nan)
    for i, k in enumerate(keys_used):
        if k in imu and k in joints:
            th, thd = imu[k]
            x, xd = odo.update(joints[k][0], joints[k][1], th, thd)
            est[i] = (x, xd, th, thd)
    t = np.array([k * 1e-9 for k in keys_used])
    state = np.array([truth[k] for k in keys_used], dtype=float)
    u_cmd = np.array([cmd.get(k, math.nan) for k in keys_used], dtype=float)
    u_app = np.array([applied.get(k, math.nan) for k in keys_used], dtype=float)
    if fallen and rows:
        u_cmd[-1] = u_app[-1] = 0.0
    final_state = np.array(truth[keys[-1]], dtype=float)
    drive = drive_arrays(msgs, scenario, keys_used, state) if scenario_drives(scenario) else {}
    return Trajectory(
        scenario=scenario, controller_name=controller_name, seed=int(scenario.seed), t_s=t,
        state=state, estimate=est, torque_cmd_nm=u_cmd, torque_applied_nm=u_app, fallen=fallen,
        fall_time_s=status.get('fall_time_s') if fallen else None,
        controller_time_us=np.full(rows, math.nan), final_state=final_state, **drive)


def _fmt(v: Any) -> str:
    if v is None:
        return '-'
    if isinstance(v, bool):
        return 'yes' if v else 'no'
    if isinstance(v, float):
        return f'{v:.4g}'
    return str(v)


TABLE_METRICS = ('tilt_rmse_deg', 'max_abs_tilt_deg', 'settling_time_s', 'overshoot_deg',
                 'peak_after_impulse_deg', 'recovery_time_s', 'effort_integral_nms', 'u_rms_nm',
                 'saturation_fraction', 'final_drift_m', 'x_rms_m', 'fell', 'fall_time_s')
#: Leading columns when a case drove (balancebot_tuner.metrics.DRIVE_METRIC_NAMES).
DRIVE_TABLE_METRICS = ('velocity_rmse_mps', 'yaw_rate_rmse_dps')


def metrics_table(rows: Mapping[str, Mapping[str, Any]]) -> str:
    """Markdown table: one row per case, the main metrics as columns (+ drive ones if any)."""
    drive = tuple(k for k in DRIVE_TABLE_METRICS if any(k in m for m in rows.values()))
    columns = (*drive, *TABLE_METRICS)
    head = '| case | ' + ' | '.join(columns) + ' |'
    sep = '|' + '---|' * (len(columns) + 1)
    lines = [head, sep]
    for case, m in rows.items():
        lines.append(f'| {case} | ' + ' | '.join(_fmt(m.get(k)) for k in columns) + ' |')
    return '\n'.join(lines)


def figures(trajs: Mapping[str, Any], out: Path, prefix: str) -> list[Path]:
    """Tilt, control and wheel-displacement figures of one case (overlay of ``trajs``).

    Driven trajectories add commanded vs actual speed and yaw rate and the top-down path.
    """
    from balancebot_tuner.plots import plot_overlay, plot_path

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    quantities = ['tilt', 'control', 'wheel_displacement']
    drives = all(getattr(t, 'drives', False) for t in trajs.values())
    if drives:
        quantities += ['speed', 'yaw_rate']
    for quantity in quantities:
        paths.append(plot_overlay(trajs, quantity, out / f'{prefix}_{quantity}.png',
                                  title=f'{prefix}: {quantity}'))
    if drives:
        paths.append(plot_path(trajs, out / f'{prefix}_path.png', title=f'{prefix}: path'))
    return paths


def write_report(cases: Mapping[str, Mapping[str, Any]], out: Path, title: str,
                 notes: Sequence[str] = ()) -> Path:
    """Markdown report: notes, metrics table, figures per case (``cases[c]['figures']``)."""
    lines = [f'# {title}', '']
    for note in notes:
        lines += [f'> {note}', '']
    lines += ['## Metrics (true state; docs/metrics.md)', '',
              metrics_table({c: v['metrics'] for c, v in cases.items()}), '']
    for case, v in cases.items():
        lines += [f'## {case}', '']
        for key in ('bag', 'episode', 'graph_vs_core'):
            if v.get(key) is not None:
                lines.append(f'- {key}: `{v[key]}`')
        lines.append('')
        for fig in v.get('figures', []):
            rel = Path(fig).relative_to(out) if Path(fig).is_relative_to(out) else Path(fig)
            lines += [f'![{case} {Path(fig).stem}]({rel.as_posix()})', '']
    path = out / 'report.md'
    path.write_text('\n'.join(lines))
    return path


def main(argv: Sequence[str] | None = None) -> int:
    """``report``: bags (or a core run) -> report.md, summary.json, figures; 2 on an error."""
    from balancebot_bringup.runners import cli_errors

    ap = cli.ArgumentParser(prog='report',
                            description='Metrics table and figures from graph bags.')
    ap.add_argument('bags', nargs='*', help='rosbag2 directories recorded from the graph')
    ap.add_argument('--core', default=None, help='scenario of a core episode instead of bags')
    ap.add_argument('--controller', default='lqr', help='controller of the core episode')
    ap.add_argument('--seed', type=int, default=None)
    ap.add_argument('--out', default='results/report')
    args = ap.parse_args(argv)
    if not args.bags and not args.core:
        ap.error('give bags or --core SCENARIO')

    def body() -> int:
        from balancebot_tuner.episode import EpisodeError
        from balancebot_tuner.metrics import MetricsError
        from rosbags.rosbag2 import ReaderError

        try:
            return _report(args)
        except (EpisodeError, MetricsError, ReaderError) as exc:
            raise ReportError(str(exc)) from exc

    return cli.run_cli('report', body, (ReportError, *cli_errors()))


def _report(args: Any) -> int:
    """Cases from the bags / the core run, then report.md and summary.json under ``--out``."""
    from balancebot_tuner.metrics import episode_metrics

    cases: dict[str, dict[str, Any]] = {}
    out = Path(args.out)
    for bag in args.bags:   # every bag exists before anything runs or is written
        if not Path(bag).is_dir():
            msg = f'bag {bag!r} is not a rosbag2 directory'
            raise ReportError(msg)
    out.mkdir(parents=True, exist_ok=True)
    if args.core:
        from balancebot_sim.scenario import load_scenario
        from balancebot_tuner.episode import run_episode

        traj = run_episode(load_scenario(args.core), args.controller, seed=args.seed)
        cases[args.core] = {'metrics': episode_metrics(traj),
                            'figures': figures({args.controller: traj}, out, args.core)}
    for bag in args.bags:
        traj = trajectory_from_bag(bag)
        name = Path(bag).name
        cases[name] = {'metrics': episode_metrics(traj), 'bag': str(bag),
                       'figures': figures({name: traj}, out, name)}
    path = write_report(cases, out, 'balancebot report')
    (out / 'summary.json').write_text(json.dumps(
        {c: {k: (v[k] if k != 'figures' else [str(f) for f in v[k]]) for k in v}
         for c, v in cases.items()}, indent=2, default=str))
    print(f'report: {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
