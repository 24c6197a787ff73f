"""``make demo``: the multi-process graph per scenario, recorded, then a report.

``python -m balancebot_bringup.demo --controller mjaya-dflc --scenarios case1 case2 --mode lockstep
--out results/demo`` runs, for each scenario, the MULTI-PROCESS graph (every node its own process,
:class:`balancebot_bringup.runners.MultiProcessRunner`) for one episode, records a rosbag2 of the
graph topics (out/bags/<scenario>_<controller>), rebuilds the trajectory from the bag, computes the
metrics (balancebot_tuner.metrics), draws the figures and writes out/report.md and
out/summary.json (metrics per case, bag paths, real-time factor, graph-vs-core check). In lockstep
mode the same episode is also run by the core runner (balancebot_tuner.episode.run_episode) and the
largest state difference is reported: the graph must reproduce it.

``--live-view`` adds the robot description, the estimated odometry and the live view to every
case's graph (balancebot_bringup.graph, ``live_view``): open ``ws://127.0.0.1:8765``
(``--live-view-port``) in Foxglove with balancebot_description's ``config/foxglove_layout.json``
while the cases run (``--mode realtime`` shows them at real speed; lockstep runs as fast as the
graph can). The extra nodes only listen: the metrics are those of the run without them.

Controller fallbacks are stated in the report: ``mjaya-dflc`` without a tuned learning-rate file
runs the DFLC default rates; if a fuzzy graph cannot run, LQR runs instead. Bad arguments (an
unknown scenario, a negative timeout, an unwritable ``--out``) are checked before any graph
starts: one line on stderr, exit code 2; a failed case: exit code 1.
"""

from __future__ import annotations

import json
import shutil
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from balancebot_bringup.graph import CONTROLLERS, MODES, config_from_settings
from balancebot_node_helpers import cli


def _core_difference(traj: Any, controller: str) -> dict[str, Any]:
    """Run the same episode with the core runner; max |state| and |u| differences."""
    from balancebot_tuner.episode import run_episode

    core = run_episode(traj.scenario, controller, seed=int(traj.scenario.seed))
    n = min(len(core), len(traj))
    return {
        'rows_graph': len(traj), 'rows_core': len(core),
        'max_abs_state_diff': float(np.max(np.abs(core.state[:n] - traj.state[:n]))),
        'max_abs_cmd_diff': float(np.nanmax(np.abs(core.torque_cmd_nm[:n]
                                                   - traj.torque_cmd_nm[:n]))),
    }, core


def run_case(controller: str, scenario: str, mode: str, out: Path, *, seed: int | None,
             timeout_s: float, runner: str = 'multi', live_view: bool = False,
             live_view_port: int = 8765) -> dict[str, Any]:
    """One scenario: graph run + bag + metrics + figures (see module docstring)."""
    from balancebot_tuner.metrics import episode_metrics

    from balancebot_bringup.report import figures, trajectory_from_bag
    from balancebot_bringup.runners import run_graph

    config = config_from_settings(controller=controller, scenario=scenario, mode=mode,
                                  seed=seed, source='sim', live_view=live_view or None,
                                  live_view_port=live_view_port if live_view else None)
    bag = out / 'bags' / f'{Path(scenario).stem}_{controller}'
    if bag.exists():
        shutil.rmtree(bag)
    result = run_graph(config, runner=runner, bag=bag, timeout_s=timeout_s,
                       log_dir=out / 'logs' / f'{Path(scenario).stem}_{controller}')
    status = result['status']
    if status.get('state') not in ('finished', 'fallen'):
        msg = f'{scenario}: the episode did not finish within {timeout_s} s (status {status})'
        raise RuntimeError(msg)
    traj = trajectory_from_bag(bag, controller_name=f'{controller} (graph)')
    metrics = episode_metrics(traj)
    trajs = {f'{controller} (graph)': traj}
    check = None
    if mode == 'lockstep':
        from balancebot_bringup.graph import resolve_controller

        check, core = _core_difference(traj, resolve_controller(controller)[0])
        trajs[f'{controller} (core runner)'] = core
    case = Path(scenario).stem
    figs = figures(trajs, out / 'figures', case)
    wall = status.get('wall_s') or result['wall_s']
    sim_t = float(traj.t_s[-1]) if len(traj) else 0.0
    return {
        'bag': str(bag), 'metrics': metrics, 'figures': [str(f) for f in figs],
        'episode': {k: status.get(k) for k in ('state', 'k', 't_s', 'fallen', 'fall_time_s',
                                                'seed', 'resends', 'command_timeouts')},
        'wall_s': wall, 'real_time_factor': sim_t / wall if wall else None,
        'latency_ms': status.get('latency_ms'), 'graph_vs_core': check,
        'recorded': result.get('recorded'), 'note': result.get('note'),
    }


def _check_arguments(args: Any) -> None:
    """Every scenario loads, the graph settings hold, ``--timeout`` > 0 (before any run)."""
    from balancebot_sim.scenario import load_scenario

    if not args.timeout > 0.0:
        msg = f'--timeout must be > 0 s, got {args.timeout!r}'
        raise cli.CliError(msg)
    if not 0 <= args.live_view_port <= 65535:
        msg = f'--live-view-port must be 0..65535, got {args.live_view_port!r}'
        raise cli.CliError(msg)
    for scenario in args.scenarios:
        load_scenario(scenario)
        config_from_settings(controller=args.controller, scenario=scenario, mode=args.mode,
                             seed=args.seed, source='sim')


def main(argv: Sequence[str] | None = None) -> int:
    """Run the demo (exit 1 when a case failed, 2 on a bad argument)."""
    from balancebot_bringup.runners import cli_errors

    ap = cli.ArgumentParser(prog='demo', description='Multi-process graph demo: bags + report.')
    ap.add_argument('--controller', choices=CONTROLLERS, default='mjaya-dflc')
    ap.add_argument('--scenarios', nargs='+', default=['case1', 'case2'])
    ap.add_argument('--mode', choices=MODES, default='lockstep')
    ap.add_argument('--seed', type=int, default=None)
    ap.add_argument('--runner', choices=('multi', 'one'), default='multi')
    ap.add_argument('--timeout', type=float, default=600.0, help='per case, s')
    ap.add_argument('--out', default='results/demo')
    ap.add_argument('--live-view', action='store_true',
                    help='serve every case live to Foxglove (ws://127.0.0.1:PORT): robot '
                         'description, estimated odometry and the live_view node join the graph')
    ap.add_argument('--live-view-port', type=int, default=8765,
                    help='TCP port of the live view on 127.0.0.1 (default 8765)')
    args = ap.parse_args(argv)

    def body() -> int:
        _check_arguments(args)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        return _run(args, out)

    return cli.run_cli('demo', body, cli_errors())


def _run(args: Any, out: Path) -> int:
    """The demo proper (arguments checked): every case, the report and the summary."""
    from balancebot_bringup.graph import graph_note
    from balancebot_bringup.report import write_report

    controller = args.controller
    notes = []
    note = graph_note(config_from_settings(controller=controller, source='sim'))
    if note:
        notes.append(note)
    cases: dict[str, Any] = {}
    failed: dict[str, str] = {}
    t0 = time.perf_counter()
    view = {'live_view': args.live_view, 'live_view_port': args.live_view_port}
    if args.live_view:
        print(f'demo: live view on ws://127.0.0.1:{args.live_view_port} (Foxglove: Open '
              'connection -> Foxglove WebSocket; layout: balancebot_description '
              'config/foxglove_layout.json)', flush=True)
    for scenario in args.scenarios:
        print(f'demo: {scenario} with {controller} ({args.mode}, {args.runner}-process graph)',
              flush=True)
        try:
            cases[Path(scenario).stem] = run_case(controller, scenario, args.mode, out,
                                                  seed=args.seed, timeout_s=args.timeout,
                                                  runner=args.runner, **view)
        except Exception as exc:
            if controller in ('lqr', 'pid'):
                failed[scenario] = str(exc)
                continue
            notes.append(f'{scenario}: {controller} graph failed ({exc}); LQR ran instead')
            try:
                cases[Path(scenario).stem] = run_case('lqr', scenario, args.mode, out,
                                                      seed=args.seed, timeout_s=args.timeout,
                                                      runner=args.runner, **view)
            except Exception as exc2:
                failed[scenario] = str(exc2)
    for case, v in cases.items():
        chk = v.get('graph_vs_core')
        if chk is not None:
            v['graph_vs_core_text'] = (f"max |state diff| {chk['max_abs_state_diff']:.3g}, "
                                       f"max |u diff| {chk['max_abs_cmd_diff']:.3g} N*m")
        del case
    title = f'balancebot demo: {controller}, {args.mode} multi-process graph'
    notes.append(f'Graph: {args.runner}-process, mode {args.mode}; bags under {out / "bags"}; '
                 'metrics from the bags (true state from /plant/ground_truth).')
    report_cases = {c: {**v, 'graph_vs_core': v.get('graph_vs_core_text')}
                    for c, v in cases.items()}
    report = write_report(report_cases, out, title, notes)
    summary = {
        'controller': controller, 'mode': args.mode, 'runner': args.runner,
        'notes': notes, 'cases': cases, 'failed': failed,
        'total_wall_s': time.perf_counter() - t0,
    }
    summary_path = out / 'summary.json'
    summary_path.write_text(json.dumps(summary, indent=2, default=str))
    for c, v in cases.items():
        m = v['metrics']
        print(f"demo: {c}: tilt RMSE {m['tilt_rmse_deg']:.3f} deg, fell {m['fell']}, "
              f"RTF {v['real_time_factor']:.2f}, bag {v['bag']}")
    for n in notes:
        print(f'demo: note: {n}')
    print(f'demo: report {report}\ndemo: summary {summary_path}')
    if failed:
        print(f'demo: FAILED cases: {failed}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
