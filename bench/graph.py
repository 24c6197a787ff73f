"""Graph benchmark: lockstep real-time factor (one process, multi-process), real-time latency.

Each figure is measured in the same run as the core episode runner's speed (same scenario,
controller, duration), so the ROS overhead is read against the machine's current load:

* core: ``balancebot_tuner.episode.run_episode`` wall time -> real-time factor (sim s / wall s);
* lockstep one-process (SingleThreadedExecutor; also rclpy's EventsExecutor) / multi-process:
  the plant's episode wall time (first command to the end) -> real-time factor;
* realtime multi-process (and one-process): sample-to-command latency measured by the plant (wall
  clock from publishing sample k to receiving the command stamped k), p50/p99/max in ms.

``python bench/graph.py [--json] [--controller dflc] [--scenario case1] [--duration 5]``.
Needs the colcon overlay (``make setup``; ``source tools/ros_env.sh``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any


def core_speed(controller: str, scenario: str, duration_s: float) -> dict[str, Any]:
    """Core runner wall time and real-time factor for one episode."""
    from balancebot_sim.scenario import load_scenario
    from balancebot_tuner.episode import run_episode

    sc = load_scenario(scenario, {'duration_s': duration_s})
    run_episode(sc, controller)  # warm-up (LQR prior fit, imports)
    t0 = time.perf_counter()
    traj = run_episode(sc, controller)
    wall = time.perf_counter() - t0
    sim = len(traj) * sc.sample_time_s
    return {'wall_s': wall, 'sim_s': sim, 'real_time_factor': sim / wall}


def graph_run(controller: str, scenario: str, duration_s: float, mode: str,
              runner: str, *, executor: str = 'single') -> dict[str, Any]:
    """One graph episode; RTF from the plant's own wall time, latency stats from its status."""
    from balancebot_bringup.graph import GraphConfig
    from balancebot_bringup.runners import run_graph

    result = run_graph(GraphConfig(controller=controller, scenario=scenario, mode=mode,
                                   duration_s=duration_s), runner=runner, executor=executor,
                       timeout_s=600.0)
    status = result['status']
    wall = status.get('wall_s')
    sim = float(status.get('t_s') or 0.0)
    return {
        'state': status.get('state'), 'sim_s': sim, 'wall_s': wall,
        'real_time_factor': sim / wall if wall else None,
        'latency_ms': status.get('latency_ms'), 'resends': status.get('resends'),
        'command_timeouts': status.get('command_timeouts'),
        'startup_and_stop_wall_s': result['total_wall_s'],
    }


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print a table (or JSON)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--json', action='store_true', help='print one JSON object')
    ap.add_argument('--controller', default='dflc')
    ap.add_argument('--scenario', default='case1')
    ap.add_argument('--duration', type=float, default=5.0, help='episode length, s')
    args = ap.parse_args(argv)
    out: dict[str, Any] = {'controller': args.controller, 'scenario': args.scenario,
                           'duration_s': args.duration}
    out['core'] = core_speed(args.controller, args.scenario, args.duration)
    out['lockstep_one_process'] = graph_run(args.controller, args.scenario, args.duration,
                                            'lockstep', 'one')
    out['lockstep_one_process_events'] = graph_run(
        args.controller, args.scenario, args.duration, 'lockstep', 'one', executor='events')
    out['lockstep_multi_process'] = graph_run(args.controller, args.scenario, args.duration,
                                              'lockstep', 'multi')
    out['realtime_multi_process'] = graph_run(args.controller, args.scenario, args.duration,
                                              'realtime', 'multi')
    out['realtime_one_process'] = graph_run(args.controller, args.scenario, args.duration,
                                            'realtime', 'one')
    out['core_after'] = core_speed(args.controller, args.scenario, args.duration)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f'graph benchmark: {args.controller} on {args.scenario}, {args.duration} s episodes')
    for key in ('core', 'lockstep_one_process', 'lockstep_one_process_events',
                'lockstep_multi_process',
                'realtime_multi_process', 'realtime_one_process', 'core_after'):
        r = out[key]
        rtf = r.get('real_time_factor')
        line = f'  {key:28s} RTF {rtf:8.2f}' if rtf else f'  {key:28s} RTF      -'
        lat = r.get('latency_ms')
        if lat and lat.get('p50') is not None:
            line += (f"   latency p50 {lat['p50']:.2f} ms  p99 {lat['p99']:.2f} ms  "
                     f"max {lat['max']:.2f} ms (n={lat['n']})")
        print(line)
    return 0


if __name__ == '__main__':
    sys.exit(main())
