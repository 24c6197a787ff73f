"""Tuner node speed: episodes/s of MJaya through the multi-process graph vs the offline tuner.

    python bench/tuner_graph.py [--population 4] [--iterations 3] [--duration 2.0] [--json]
                                [--executors events single]

In one process and one run (so that the ratios hold on a loaded machine):
* graph: ``balancebot_bringup.tune_service`` (plant, imu_filter, tilt_dflc, wheel_dflc, fusion and
  the tuner node, one process each, lockstep), tuning started by ``/tuner/tune``; episodes/s from
  the tuner's own count, plus the per-episode split service rounds (SetParameters + ~/reset,
  ~1 ms each) vs stepping the lockstep graph; once per executor of ``--executors`` (every node
  process and the tuner on rclpy's ``EventsExecutor``, then on ``SingleThreadedExecutor``, the
  old path) with the events/single ratio; the target of issue 12 is >= 4 episodes/s of 2 s
  episodes on ``events``; J_best of every graph run must equal the offline one;
* offline: the same settings through the same loop/engine/objective on the episode runner
  (``run_tuning(runner=None)``: J_best must be identical; its rate includes first-call imports
  and checkpoint writes), then the engine alone on the same candidates, warmed up, serial
  (``workers=1``) and with a process pool (``--workers``);
* the service-call pattern: rclpy ``spin_until_future_complete`` vs ``spin_once(0.05)`` loop,
  ms per Trigger round trip (in-process server and client), on each executor.
* ``load_1min`` before and after (``os.getloadavg()``; 2 cores here).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from balancebot_bringup.tune_service import tune_through_graph
from balancebot_tuner.evaluation import EvaluationEngine
from balancebot_tuner.graph_evaluation import TuneSettings, run_tuning


def service_patterns(calls: int, executor: str = 'single') -> dict[str, float]:
    """Milliseconds per Trigger call: spin_until_future_complete vs a spin_once(0.05) loop."""
    import rclpy
    from balancebot_node_helpers.node_main import make_executor
    from rclpy.context import Context
    from rclpy.node import Node
    from std_srvs.srv import Trigger

    ctx = Context()
    rclpy.init(context=ctx)
    ex = make_executor(ctx, executor)
    server = Node('bench_server', context=ctx)
    client_node = Node('bench_client', context=ctx)

    def answer(req, resp):
        resp.success = True
        return resp

    server.create_service(Trigger, 'bench_trigger', answer)
    client = client_node.create_client(Trigger, 'bench_trigger')
    ex.add_node(server)
    ex.add_node(client_node)
    try:
        ready_by = time.monotonic() + 30.0
        while not client.service_is_ready():
            if time.monotonic() > ready_by:
                msg = 'bench_trigger service not ready within 30 s'
                raise RuntimeError(msg)
            ex.spin_once(timeout_sec=0.05)
        out = {}
        for label in ('spin_until_future_complete', 'spin_once_loop'):
            t0 = time.perf_counter()
            lost = 0
            for _ in range(calls):
                fut = client.call_async(Trigger.Request())
                if label == 'spin_once_loop':
                    give_up = time.monotonic() + 10.0
                    while not fut.done() and time.monotonic() < give_up:
                        ex.spin_once(timeout_sec=0.05)
                else:   # with a timeout: see balancebot_node_helpers.node_main.spin_forever
                    rclpy.spin_until_future_complete(client_node, fut, executor=ex,
                                                     timeout_sec=10.0)
                if not fut.done():      # a lost answer (Fast DDS): counted, not averaged in
                    client.remove_pending_request(fut)
                    lost += 1
            if lost:
                msg = f'{label}: {lost} of {calls} calls got no answer within 10 s'
                raise RuntimeError(msg)
            out[f'{label}_ms'] = 1e3 * (time.perf_counter() - t0) / calls
        return out
    finally:
        ex.shutdown(timeout_sec=1.0)
        server.destroy_node()
        client_node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def graph_tuning(args: argparse.Namespace, out: Path, executor: str) -> dict[str, Any]:
    """One tuning run through the graph on ``executor``; episodes/s and the tuner's split."""
    t0 = time.perf_counter()
    status = tune_through_graph(population=args.population, iterations=args.iterations,
                                seeds=[args.seed], duration_s=args.duration, out=out, fresh=True,
                                executor=executor)
    total = time.perf_counter() - t0
    if status.get('state') != 'finished':
        msg = f'graph run on {executor} did not finish: {status.get("message")}'
        raise RuntimeError(msg)
    s = status['summary']
    eps = s['episodes_run_this_process'] / s['seconds']
    return {'episodes_per_s': eps, 'steps_per_s': eps * round(args.duration / 0.01),
            'service_s_per_episode': s.get('service_s_per_episode'),
            'graph_s_per_episode': s.get('graph_s_per_episode'),
            'service_ms_per_round': s.get('service_ms_per_round'),
            'total_wall_s_incl_startup': total, 'j_best': s['j_best']}


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark, print a table or one JSON object."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--population', type=int, default=4)
    ap.add_argument('--iterations', type=int, default=3)
    ap.add_argument('--duration', type=float, default=2.0, help='episode duration, s of sim')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--workers', type=int, default=2, help='offline process-pool workers')
    ap.add_argument('--calls', type=int, default=100, help='service-pattern round trips')
    ap.add_argument('--executors', nargs='+', choices=('events', 'single'),
                    default=['events', 'single'])
    ap.add_argument('--json', action='store_true')
    args = ap.parse_args(argv)
    load_before = os.getloadavg()[0]

    with tempfile.TemporaryDirectory(prefix='bench-tuner-graph-') as tmp:
        graph = {ex: graph_tuning(args, Path(tmp) / f'graph-{ex}', ex) for ex in args.executors}
        settings = TuneSettings(population=args.population, iterations=args.iterations,
                                seeds=(args.seed,), duration_s=args.duration,
                                output_dir=str(Path(tmp) / 'offline'), fresh=True).check()
        t0 = time.perf_counter()
        off = run_tuning(settings, None, controller='dflc')
        off_s = time.perf_counter() - t0
        offline_eps = off['episodes_run_this_process'] / off_s

        hist = json.loads((Path(tmp) / 'offline' / 'history.json').read_text())
        cands = np.array([c for r in hist['iterations'] for c in r['candidates']])
        rates = {}
        for workers in (1, args.workers):
            with EvaluationEngine([settings.load_scenario()], [args.seed], controller='dflc',
                                  workers=workers) as eng:
                eng.evaluate_batch(cands[:max(workers, 1)])      # warm up (imports, pool)
                eng.cache.clear()
                t0 = time.perf_counter()
                eng.evaluate_batch(cands)
                rates[workers] = len(cands) / (time.perf_counter() - t0)
        ser_eps, par_eps = rates[1], rates[args.workers]
    first = args.executors[0]
    graph_eps = graph[first]['episodes_per_s']
    result: dict[str, Any] = {
        'population': args.population, 'iterations': args.iterations,
        'duration_s': args.duration, 'steps_per_episode': round(args.duration / 0.01),
        'load_1min_before': load_before,
        'executor': first,
        'graph_episodes_per_s': graph_eps,
        'graph_steps_per_s': graph[first]['steps_per_s'],
        'graph_service_s_per_episode': graph[first]['service_s_per_episode'],
        'graph_s_per_episode': graph[first]['graph_s_per_episode'],
        'graph_service_ms_per_round': graph[first]['service_ms_per_round'],
        'graph_total_wall_s_incl_startup': graph[first]['total_wall_s_incl_startup'],
        **{f'graph_{ex}_{k}': v for ex, r in graph.items() for k, v in r.items()},
        'offline_run_tuning_episodes_per_s': offline_eps,
        'offline_serial_episodes_per_s': ser_eps,
        f'offline_parallel_{args.workers}_episodes_per_s': par_eps,
        'ratio_graph_to_offline_serial': graph_eps / ser_eps,
        'ratio_graph_to_offline_parallel': graph_eps / par_eps,
        'j_best_graph': graph[first]['j_best'], 'j_best_offline': off['j_best'],
        'j_best_identical': all(abs(off['j_best'] - r['j_best']) <= 1e-12 * abs(off['j_best'])
                                for r in graph.values()),
    }
    if 'events' in graph and 'single' in graph:
        result['ratio_graph_events_to_single'] = (graph['events']['episodes_per_s']
                                                  / graph['single']['episodes_per_s'])
    if 'events' in graph:
        result['target_episodes_per_s_min'] = 4.0
        result['target_met'] = graph['events']['episodes_per_s'] >= 4.0 and args.duration == 2.0
    for ex in args.executors:
        result.update({f'{k}_{ex}': v for k, v in service_patterns(args.calls, ex).items()})
    result['load_1min_after'] = os.getloadavg()[0]
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f'{k:40s} {v:.4g}' if isinstance(v, float) else f'{k:40s} {v}')
    return 0 if result['j_best_identical'] else 1


if __name__ == '__main__':
    sys.exit(main())
