"""Tune the learning rates through the multi-process graph with one service call (pip-only).

    python -m balancebot_bringup.tune_service --population 4 --iterations 3 [--seeds 0] \
        [--scenario case1] [--duration 0] [--out DIR] [--fresh]
    python -m balancebot_bringup.tune_service --attach [--set NAME=VALUE ...] [--cancel]

What a ROS user does with ``ros2 run``/``ros2 launch`` and ``ros2 service call /tuner/tune
std_srvs/srv/Trigger``: starts the graph of :mod:`balancebot_bringup.graph` (controller dflc,
lockstep, plant without autostart) plus the ``balancebot_tuner tuner`` node, each in its own
process (:class:`balancebot_bringup.runners.MultiProcessRunner`); calls ``/tuner/tune`` from a
client node, follows the latched ``/tuner/status`` until the run ends, stops the graph and prints
one JSON object: ``j_best``, ``eta_best``, ``evaluations``, ``seconds``, ``params_file`` (plus
``j_default``, ``episodes``, ``episodes_per_s``, ``state``). Exit 0 when the run finished.
The default ``--out`` is ``results/tune_service/<settings>``: the same settings resume their
checkpoint (instant when finished), other settings get their own folder.

``--attach`` starts nothing: it talks to a tuner already running in the graph (the pip-only
``ros2 param set /tuner NAME VALUE`` is ``--set NAME=VALUE``, values parsed as YAML, and
``ros2 service call /tuner/tune std_srvs/srv/Trigger`` is ``--attach`` itself; ``--cancel``
calls ``/tuner/cancel``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from balancebot_node_helpers.node_main import make_executor, spin_until

from balancebot_bringup.graph import (
    GraphConfig,
    NodeSpec,
    build_graph,
    load_package_parameters,
    tuner_graph_config,
)
from balancebot_bringup.runners import (
    MultiProcessRunner,
    RunnerError,
    cli_errors,
    wait_for_nodes,
)
from balancebot_node_helpers import cli

TERMINAL = ('finished', 'failed', 'cancelled')
LATCHED_DEPTH = 1


class _Client:
    """A client node in a private context: service calls and the tuner status (spin_once loop)."""

    def __init__(self, name: str = 'tune_service_client', executor: str | None = None) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.node import Node
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import String

        self.context = Context()
        rclpy.init(context=self.context)
        self.executor = make_executor(self.context, executor)
        self.node = Node(name, context=self.context)
        self.executor.add_node(self.node)
        self.status: dict[str, Any] = {}
        latched = QoSProfile(depth=LATCHED_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.node.create_subscription(String, 'tuner/status', self._on_status, latched)

    def _on_status(self, msg: Any) -> None:
        with contextlib.suppress(ValueError):
            self.status = json.loads(msg.data)

    def spin_until(self, done: Any, timeout_s: float) -> bool:
        """spin_once(0.05) until ``done()`` or the timeout."""
        return spin_until(self.executor, done, timeout_s)

    def call(self, srv_type: Any, name: str, request: Any, timeout_s: float = 30.0) -> Any:
        """One service call (no spin_until_future_complete)."""
        client = self.node.create_client(srv_type, name)
        if not self.spin_until(client.service_is_ready, timeout_s):
            msg = f'service {name} not available after {timeout_s} s'
            raise RunnerError(msg)
        future = client.call_async(request)
        if not self.spin_until(future.done, timeout_s):
            msg = f'service {name} did not answer within {timeout_s} s'
            raise RunnerError(msg)
        return future.result()

    def set_parameters(self, node: str, values: dict[str, Any]) -> None:
        """``ros2 param set`` for several parameters of ``node``; raises naming a rejection."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        request = SetParameters.Request(
            parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
        resp = self.call(SetParameters, f'{node}/set_parameters', request)
        for name, result in zip(values, resp.results, strict=True):
            if not result.successful:
                msg = f'{node}: parameter {name} = {values[name]!r} rejected: {result.reason}'
                raise RunnerError(msg)

    def close(self) -> None:
        """Destroy the node and shut the context down."""
        import rclpy

        self.node.destroy_node()
        self.executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=self.context)


def default_out(population: int, iterations: int, seeds: Sequence[int], scenario: str,
                duration_s: float) -> Path:
    """``results/tune_service/<scenario>-p<P>-k<K>-s<seeds>[-d<duration>]-<code fingerprint>``.

    The same settings with the same simulator/controller code resume; changed code starts anew.
    """
    from balancebot_tuner.checkpoint import code_fingerprint

    tag = f'{Path(scenario).stem}-p{population}-k{iterations}-s{"_".join(map(str, seeds))}'
    if duration_s > 0.0:
        tag += f'-d{duration_s:g}'
    return Path('results') / 'tune_service' / f'{tag}-{code_fingerprint()}'


def tuner_spec(**overrides: Any) -> NodeSpec:
    """The tuner node spec: balancebot_tuner's config/tuner.yaml with ``overrides`` on top."""
    params = dict(load_package_parameters('balancebot_tuner').get('tuner', {}))
    params.update({k: v for k, v in overrides.items() if v is not None})
    return NodeSpec('tuner', 'balancebot_tuner', 'tuner', 'balancebot_tuner.tuner_node:TunerNode',
                    params)


def _follow(client: _Client, timeout_s: float, dead: Any = None) -> dict[str, int]:
    """Spin until the tuner status is terminal (progress lines on stderr); dead nodes if any."""
    end = time.monotonic() + timeout_s
    last_iteration = None
    while time.monotonic() < end:
        client.executor.spin_once(timeout_sec=0.05)
        status = client.status
        if status.get('iteration') != last_iteration and status.get('best_j') is not None:
            last_iteration = status.get('iteration')
            print(f'tune_service: iteration {last_iteration}/{status.get("iterations")}, '
                  f'best J {status.get("best_j"):.6g}, {status.get("evaluations")} '
                  'evaluations', file=sys.stderr)
        if status.get('state') in TERMINAL:
            return {}
        died = dead() if dead is not None else {}
        if died:
            return died
    return {}


def _start_run(client: _Client) -> None:
    from std_srvs.srv import Trigger

    answer = client.call(Trigger, 'tuner/tune', Trigger.Request())
    if not answer.success:
        msg = f'/tuner/tune refused: {answer.message}'
        raise RunnerError(msg)
    client.status = {}
    print(f'tune_service: {answer.message}', file=sys.stderr)


def tune_through_graph(*, population: int, iterations: int, seeds: Sequence[int] = (0,),
                       scenario: str = 'case1', duration_s: float = 0.0,
                       out: Path | str | None = None, fresh: bool = False,
                       optimizer_seed: int = 0, timeout_s: float = 3600.0,
                       log_dir: Path | str | None = None,
                       extra_parameters: dict[str, Any] | None = None,
                       executor: str | None = None) -> dict[str, Any]:
    """Start graph + tuner, call ``/tuner/tune``, wait for the end; returns the final status.

    ``executor`` (``events``/``single``; None: ``$BALANCEBOT_EXECUTOR``, else ``events``) spins
    every node process and this client.
    """
    seeds = [int(s) for s in seeds]
    if out is None:
        out = default_out(population, iterations, seeds, scenario, duration_s)
    tuner = tuner_spec(population=population, iterations=iterations, seeds=seeds,
                       scenario=scenario, duration_s=float(duration_s),
                       output_dir=str(Path(out).resolve()), fresh=fresh,
                       optimizer_seed=optimizer_seed, **(extra_parameters or {}))
    config = tuner_graph_config(GraphConfig(controller='dflc', scenario=scenario, seed=seeds[0],
                                            duration_s=float(duration_s)))
    graph = MultiProcessRunner(build_graph(config, [tuner]), log_dir=log_dir, executor=executor)
    client = _Client(executor=executor)
    t0 = time.perf_counter()
    died: dict[str, int] = {}
    try:
        graph.start(wait_ready=lambda names: wait_for_nodes(client.node, client.executor, names,
                                                            60.0, graph.dead))
        names = [s.name for s in graph.specs]
        if not wait_for_nodes(client.node, client.executor, names, 60.0, graph.dead):
            dead = graph.dead()
            last = {n: graph.log(n).strip().splitlines()[-1:] for n in dead}
            msg = f'graph nodes did not come up: dead {dead}; last log lines: {last}'
            raise RunnerError(msg)
        _start_run(client)
        died = _follow(client, timeout_s, graph.dead)
    finally:
        graph.stop()
        result = dict(client.status)
        client.close()
    result['wall_s'] = time.perf_counter() - t0
    if died:
        logs = {n: graph.log(n)[-2000:] for n in died}
        msg = f'node(s) died during the run: {died}; logs: {logs}'
        raise RunnerError(msg)
    return result


def attach(sets: dict[str, Any], *, cancel: bool = False,
           timeout_s: float = 3600.0) -> dict[str, Any]:
    """Talk to a running tuner: set its parameters, then cancel, or tune and wait for the end."""
    from std_srvs.srv import Trigger

    client = _Client('tune_service_attach')
    try:
        if sets:
            client.set_parameters('tuner', sets)
            print(f'tune_service: set {sets}', file=sys.stderr)
        if cancel:
            answer = client.call(Trigger, 'tuner/cancel', Trigger.Request())
            print(f'tune_service: {answer.message}', file=sys.stderr)
            client.spin_until(lambda: client.status.get('state') in TERMINAL, 30.0)
            return dict(client.status)
        _start_run(client)
        _follow(client, timeout_s)
        return dict(client.status)
    finally:
        client.close()


def _parse_sets(items: Sequence[str]) -> dict[str, Any]:
    import yaml

    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition('=')
        if not sep or not key:
            msg = f'--set: expected NAME=VALUE, got {item!r}'
            raise cli.CliError(msg)
        out[key.strip()] = yaml.safe_load(value)
    return out


def build_parser() -> argparse.ArgumentParser:
    """CLI of ``python -m balancebot_bringup.tune_service``."""
    ap = cli.ArgumentParser(prog='tune_service', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--population', type=int, default=4, help='P')
    ap.add_argument('--iterations', type=int, default=3, help='K')
    ap.add_argument('--seeds', type=int, nargs='+', default=[0], help='episode seeds')
    ap.add_argument('--optimizer-seed', type=int, default=0)
    ap.add_argument('--scenario', default='case1')
    ap.add_argument('--duration', type=float, default=0.0,
                    help="episode duration, s of sim time (0: the scenario's)")
    ap.add_argument('--out', default=None,
                    help='tuner output_dir (default results/tune_service/<settings>)')
    ap.add_argument('--fresh', action='store_true', help='discard a checkpoint in --out')
    ap.add_argument('--timeout', type=float, default=3600.0, help='wall-clock limit, s')
    ap.add_argument('--log-dir', default=None, help='node logs (default: a temp folder)')
    ap.add_argument('--attach', action='store_true',
                    help='start nothing: use the tuner of an already running graph')
    ap.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                    help='with --attach: set a tuner parameter first (ros2 param set)')
    ap.add_argument('--cancel', action='store_true', help='with --attach: call /tuner/cancel')
    return ap


def _check_arguments(args: Any) -> None:
    """The tuning settings, the scenario and the timeout hold (before any node starts)."""
    from balancebot_sim.scenario import load_scenario
    from balancebot_tuner.graph_evaluation import TuneSettings

    if not args.timeout > 0.0:
        msg = f'--timeout must be > 0 s, got {args.timeout!r}'
        raise cli.CliError(msg)
    if (args.set or args.cancel) and not args.attach:
        msg = '--set and --cancel need --attach (a running tuner)'
        raise cli.CliError(msg)
    if not args.attach:
        TuneSettings(population=args.population, iterations=args.iterations,
                     seeds=tuple(args.seeds), optimizer_seed=args.optimizer_seed,
                     scenario=args.scenario, duration_s=args.duration).check()
        load_scenario(args.scenario)


def main(argv: Sequence[str] | None = None) -> int:
    """Run; print one JSON object; 0 when the tuning run finished, 2 on an error."""
    from balancebot_tuner.graph_evaluation import TuneSettingsError

    args = build_parser().parse_args(argv)

    def body() -> int:
        _check_arguments(args)
        if args.attach:
            status = attach(_parse_sets(args.set), cancel=args.cancel, timeout_s=args.timeout)
        else:
            status = tune_through_graph(
                population=args.population, iterations=args.iterations, seeds=args.seeds,
                scenario=args.scenario, duration_s=args.duration, out=args.out,
                fresh=args.fresh, optimizer_seed=args.optimizer_seed, timeout_s=args.timeout,
                log_dir=args.log_dir)
        return _print_result(args, status)

    return cli.run_cli('tune_service', body, (TuneSettingsError, *cli_errors()))


def _print_result(args: Any, status: dict[str, Any]) -> int:
    """Print the run's JSON summary; 0 when it ended as asked (finished, or cancelled)."""
    summary = status.get('summary') or {}
    out = {
        'j_best': summary.get('j_best', status.get('best_j')),
        'eta_best': summary.get('eta_best', status.get('best_eta')),
        'evaluations': summary.get('evaluations', status.get('evaluations')),
        'seconds': summary.get('seconds', status.get('seconds')),
        'params_file': summary.get('params_file'),
        'j_default': summary.get('j_default', status.get('j_default')),
        'episodes': summary.get('episodes'),
        'episodes_per_s': summary.get('episodes_per_s'),
        'state': status.get('state'),
        'message': status.get('message'),
    }
    print(json.dumps(out))
    if args.cancel:
        return 0 if status.get('state') == 'cancelled' else 1
    return 0 if status.get('state') == 'finished' else 1


if __name__ == '__main__':
    sys.exit(main())
