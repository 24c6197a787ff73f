"""Graph benchmark: lockstep real-time factor, real-time latency; EventsExecutor vs the old path.

Every graph figure is measured twice in the same run: on rclpy's ``EventsExecutor`` (``events``,
what every node process and runner uses now) and on ``SingleThreadedExecutor`` (``single``, the
old path, ``BALANCEBOT_EXECUTOR=single``), and next to the core episode runner's speed (same
scenario, controller, duration), so the ratios hold on a loaded machine:

* core: ``balancebot_tuner.episode.run_episode`` wall time -> real-time factor (sim s / wall s);
* lockstep one-process / multi-process: the plant's episode wall time (first command to the
  end) -> real-time factor;
* realtime multi-process / one-process: sample-to-command latency measured by the plant (wall
  clock from publishing sample k to receiving the command stamped k), p50/p99/max in ms, plus
  the episode outcome (finished/fallen), command timeouts and whether the plant kept to the wall
  clock (k periods took at least (k - 1) Ts). A real-time fall is reported here, never accepted
  by a test (the real-time e2e test moved here).
* ``--rt-priority N``: realtime multi-process once more with every node process on SCHED_FIFO
  (``run_graph(rt_priority=N)``, ``chrt -f N``): what a robot runs its control processes at;
* pingpong: round trip of a std_msgs/Header to an echo node in another process (one hop each
  way, both on the same executor), p50/p99/max: the floor under the four-hop real-time chain;
* ``ratios``: events over single per run, and each lockstep RTF over the core runner's RTF of
  the same run (the share of the machine left after the graph overhead: less load-dependent);
* ``load_1min``: ``os.getloadavg()`` before and after (2 cores here: above 2 the graph shares
  them), and the issue targets (p99 <= 2 ms real time multi-process, RTF >= 8 lockstep
  multi-process, >= 20 one process) with met / not met.

``python bench/graph.py [--json] [--controller dflc] [--scenario case1] [--duration 5]
[--executors events single]``. Needs the colcon overlay (``make setup``; ``source
tools/ros_env.sh``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any

RUNS = (('lockstep', 'one'), ('lockstep', 'multi'), ('realtime', 'multi'), ('realtime', 'one'))
TARGETS = {   # issue 11 item 1 / issue 12 item 3
    'realtime_multi_p99_ms_max': 2.0,
    'lockstep_multi_rtf_min': 8.0,
    'lockstep_one_rtf_min': 20.0,
}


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
              runner: str, *, executor: str = 'events',
              rt_priority: int | None = None) -> dict[str, Any]:
    """One graph episode; RTF from the plant's own wall time, latency stats from its status."""
    from balancebot_bringup.graph import GraphConfig
    from balancebot_bringup.runners import run_graph

    result = run_graph(GraphConfig(controller=controller, scenario=scenario, mode=mode,
                                   duration_s=duration_s), runner=runner, executor=executor,
                       timeout_s=600.0, rt_priority=rt_priority)
    status = result['status']
    wall = status.get('wall_s')
    sim = float(status.get('t_s') or 0.0)
    k = int(status.get('k') or 0)
    out = {
        'executor': executor, 'state': status.get('state'), 'k': k, 'sim_s': sim,
        'wall_s': wall, 'real_time_factor': sim / wall if wall else None,
        'latency_ms': status.get('latency_ms'), 'resends': status.get('resends'),
        'command_timeouts': status.get('command_timeouts'),
        'startup_and_stop_wall_s': result['total_wall_s'],
    }
    if mode == 'realtime':
        ts = 0.01
        out['paced_by_wall_clock'] = bool(wall is not None and wall >= ts * (k - 1) - 1e-3)
    return out


def _echo_node() -> Any:
    """``bench_echo``: answers every ``bench_ping`` (std_msgs/Header) on ``bench_pong``."""
    from rclpy.node import Node
    from std_msgs.msg import Header

    node = Node('bench_echo')
    pub = node.create_publisher(Header, 'bench_pong', 10)
    node.create_subscription(Header, 'bench_ping', pub.publish, 10)
    return node


def pingpong(executor: str, rounds: int = 500, period_s: float = 0.005) -> dict[str, Any]:
    """Round trip to an echo node in another process (one hop each way), both on ``executor``.

    The floor under the graph's sample->command latency: the real-time chain is four such
    hops (plant -> imu_filter -> branches -> fusion -> plant) plus the nodes' own work.
    """
    import subprocess

    import numpy as np
    import rclpy
    from balancebot_node_helpers.node_main import EXECUTOR_ENV, make_executor, spin_until
    from rclpy.context import Context
    from rclpy.node import Node
    from std_msgs.msg import Header

    env = dict(os.environ, **{EXECUTOR_ENV: executor})
    echo = subprocess.Popen([sys.executable, __file__, '--echo'], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ctx = Context()
    rclpy.init(context=ctx)
    ex = make_executor(ctx, executor)
    node = Node('bench_ping', context=ctx)
    got: dict[int, float] = {}
    node.create_subscription(Header, 'bench_pong',
                             lambda m: got.setdefault(int(m.frame_id), time.perf_counter()), 10)
    pub = node.create_publisher(Header, 'bench_ping', 10)
    ex.add_node(node)
    sent: dict[int, float] = {}
    try:
        # Matched both ways: keep pinging until an answer comes back, then measure.
        spin_until(ex, lambda: bool(got) or not pub.publish(Header(frame_id='-1')), 60.0,
                   period_s=0.05)
        for i in range(rounds):
            sent[i] = time.perf_counter()
            pub.publish(Header(frame_id=str(i)))
            spin_until(ex, lambda i=i: i in got, 1.0, period_s=period_s)
            end = sent[i] + period_s
            while time.perf_counter() < end:
                ex.spin_once(timeout_sec=max(0.0, end - time.perf_counter()))
    finally:
        echo.terminate()
        echo.wait(10.0)
        ex.remove_node(node)
        node.destroy_node()
        ex.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=ctx)
    rtt = np.array([1e3 * (got[i] - sent[i]) for i in sent if i in got])
    return {'executor': executor, 'rounds': rounds, 'answered': int(rtt.size),
            'rtt_ms': {q: float(np.percentile(rtt, p)) for q, p in
                       (('p50', 50), ('p99', 99), ('max', 100))} if rtt.size else None}


def _ratio(a: float | None, b: float | None) -> float | None:
    return a / b if a and b else None


def compare(out: dict[str, Any], executors: list[str]) -> dict[str, Any]:
    """Events-over-single ratios of every run (RTF: higher is better; latency: single / events)."""
    if 'events' not in executors or 'single' not in executors:
        return {}
    ratios: dict[str, Any] = {}
    for mode, runner in RUNS:
        ev, st = out[f'{mode}_{runner}']['events'], out[f'{mode}_{runner}']['single']
        if mode == 'lockstep':
            ratios[f'{mode}_{runner}_rtf_events_over_single'] = _ratio(
                ev['real_time_factor'], st['real_time_factor'])
        else:
            for q in ('p50', 'p99'):
                ratios[f'{mode}_{runner}_latency_{q}_single_over_events'] = _ratio(
                    (st['latency_ms'] or {}).get(q), (ev['latency_ms'] or {}).get(q))
    return ratios


def targets(out: dict[str, Any]) -> dict[str, Any]:
    """The issue targets on the events runs: value and met."""
    ev = {key: out[key].get('events') for key in out if isinstance(out[key], dict)
          and 'events' in out[key]}
    p99 = ((ev.get('realtime_multi') or {}).get('latency_ms') or {}).get('p99')
    rtf_m = (ev.get('lockstep_multi') or {}).get('real_time_factor')
    rtf_o = (ev.get('lockstep_one') or {}).get('real_time_factor')
    return {
        'realtime_multi_p99_ms': {'value': p99, 'target_max': TARGETS['realtime_multi_p99_ms_max'],
                                  'met': p99 is not None
                                  and p99 <= TARGETS['realtime_multi_p99_ms_max']},
        'lockstep_multi_rtf': {'value': rtf_m, 'target_min': TARGETS['lockstep_multi_rtf_min'],
                               'met': rtf_m is not None
                               and rtf_m >= TARGETS['lockstep_multi_rtf_min']},
        'lockstep_one_rtf': {'value': rtf_o, 'target_min': TARGETS['lockstep_one_rtf_min'],
                             'met': rtf_o is not None
                             and rtf_o >= TARGETS['lockstep_one_rtf_min']},
    }


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print a table (or JSON)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--json', action='store_true', help='print one JSON object')
    ap.add_argument('--controller', default='dflc')
    ap.add_argument('--scenario', default='case1')
    ap.add_argument('--duration', type=float, default=5.0, help='episode length, s')
    ap.add_argument('--executors', nargs='+', choices=('events', 'single'),
                    default=['events', 'single'])
    ap.add_argument('--rt-priority', type=int, default=None,
                    help='also run realtime multi-process with every node process on '
                         'SCHED_FIFO at this priority (realtime_multi_fifo; needs chrt and '
                         'CAP_SYS_NICE)')
    ap.add_argument('--echo', action='store_true', help=argparse.SUPPRESS)   # pingpong's peer
    args = ap.parse_args(argv)
    if args.echo:
        from balancebot_node_helpers.node_main import run_node

        run_node(_echo_node, [])
        return 0
    out: dict[str, Any] = {'controller': args.controller, 'scenario': args.scenario,
                           'duration_s': args.duration, 'cpus': os.cpu_count(),
                           'load_1min_before': os.getloadavg()[0]}
    out['core'] = core_speed(args.controller, args.scenario, args.duration)
    for mode, runner in RUNS:
        out[f'{mode}_{runner}'] = {
            ex: graph_run(args.controller, args.scenario, args.duration, mode, runner,
                          executor=ex) for ex in args.executors}
    if args.rt_priority is not None:
        out['realtime_multi_fifo'] = {
            ex: {**graph_run(args.controller, args.scenario, args.duration, 'realtime', 'multi',
                             executor=ex, rt_priority=args.rt_priority),
                 'rt_priority': args.rt_priority} for ex in args.executors}
    out['pingpong_two_processes'] = {ex: pingpong(ex) for ex in args.executors}
    out['core_after'] = core_speed(args.controller, args.scenario, args.duration)
    out['load_1min_after'] = os.getloadavg()[0]
    out['ratios'] = compare(out, args.executors)
    # Load-independent reading: the lockstep graph's RTF as a fraction of the core runner's in
    # the same run (mean of before/after), i.e. how much of the machine the graph overhead eats.
    core = 0.5 * (out['core']['real_time_factor'] + out['core_after']['real_time_factor'])
    for runner in ('one', 'multi'):
        for ex, r in out[f'lockstep_{runner}'].items():
            out['ratios'][f'lockstep_{runner}_{ex}_rtf_over_core'] = _ratio(
                r['real_time_factor'], core)
    out['targets'] = targets(out)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f'graph benchmark: {args.controller} on {args.scenario}, {args.duration} s episodes, '
          f"load {out['load_1min_before']:.2f} -> {out['load_1min_after']:.2f} "
          f"on {out['cpus']} cpus")
    fifo = ('realtime_multi_fifo',) if 'realtime_multi_fifo' in out else ()
    for key in ('core', *(f'{m}_{r}' for m, r in RUNS), *fifo, 'core_after'):
        rows = out[key] if 'real_time_factor' not in out[key] else {'': out[key]}
        for ex, r in rows.items():
            rtf = r.get('real_time_factor')
            name = f'{key} [{ex}]' if ex else key
            line = f'  {name:28s} RTF {rtf:8.2f}' if rtf else f'  {name:28s} RTF      -'
            lat = r.get('latency_ms')
            if lat and lat.get('p50') is not None and key.startswith('realtime'):
                line += (f"   latency p50 {lat['p50']:.2f} ms  p99 {lat['p99']:.2f} ms  "
                         f"max {lat['max']:.2f} ms (n={lat['n']}) {r['state']}, "
                         f"{r['command_timeouts']} timeouts")
            print(line)
    for ex, r in out['pingpong_two_processes'].items():
        if r['rtt_ms']:
            print(f"  pingpong two processes [{ex}]   round trip p50 {r['rtt_ms']['p50']:.2f} ms"
                  f"  p99 {r['rtt_ms']['p99']:.2f} ms  max {r['rtt_ms']['max']:.2f} ms "
                  f"({r['answered']}/{r['rounds']})")
    for name, value in out['ratios'].items():
        print(f'  {name:52s} {value:.2f}' if value else f'  {name:52s} -')
    for name, t in out['targets'].items():
        bound = f"<= {t['target_max']}" if 'target_max' in t else f">= {t['target_min']}"
        value = t['value']
        shown = f'{value:.2f}' if value is not None else '-'
        print(f"  target {name:24s} {shown:>8s} ({bound}): {'met' if t['met'] else 'NOT met'}")
    return 0


if __name__ == '__main__':
    sys.exit(main())
