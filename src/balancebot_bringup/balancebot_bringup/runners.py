"""Runners of the graph description (:mod:`balancebot_bringup.graph`): one process or many.

* :class:`OneProcessRunner`: every node object in one executor on a private ``Context``
  (Python "composition"); extra nodes (probes, a recorder) join the same executor.
* :class:`MultiProcessRunner`: each node its own process, started from
  ``install/<pkg>/lib/<pkg>/<exe> --ros-args -r __node:=<name> --params-file <file>``, stopped
  with SIGINT (then SIGTERM/SIGKILL if it hangs); :meth:`MultiProcessRunner.dead` reports nodes
  that exited on their own. Each node process gets SIGTERM when the runner dies (Linux parent
  death signal, util-linux ``setpriv --pdeathsig``, :meth:`MultiProcessRunner.death_prefix`),
  so a killed runner leaves no node behind (and no bridge driving motors). ``executor=`` is
  passed to every node process as ``BALANCEBOT_EXECUTOR``.

Executor (``executor=`` of both runners and :func:`run_graph`, ``--executor`` of the CLI):
``events`` (rclpy's experimental ``EventsExecutor``, the default) or ``single``
(``SingleThreadedExecutor``, which rebuilds its wait set of every entity before each callback);
``None`` takes ``$BALANCEBOT_EXECUTOR`` (:func:`balancebot_node_helpers.node_main.executor_kind`).
Figures of both in docs/realtime.md (``bench/graph.py``).
* :func:`run_graph`: start a runner, optionally record a bag, wait for the plant's episode
  status (finished/fallen) or a timeout, stop; the ``run_graph`` console script wraps it and exits
  nonzero when a node died or the episode did not finish.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import yaml
from balancebot_node_helpers.node_main import (
    EXECUTOR_ENV,
    EXECUTORS,
    ExecutorChoiceError,
    executor_kind,
    spin_slice,
    spin_until,
)
from balancebot_node_helpers.node_main import make_executor as _make_executor

from balancebot_bringup.graph import (
    CONTROLLERS,
    MODES,
    SOURCES,
    GraphConfig,
    GraphError,
    NodeSpec,
    build_graph,
    config_from_settings,
    graph_note,
)
from balancebot_node_helpers import cli

SOURCE_NODES = ('plant', 'serial_bridge')
RESET_NODES = ('imu_filter', 'tilt_dflc', 'wheel_dflc', 'fusion', 'classical',
               'wheel_estimator', 'drive')


def wait_for_nodes(node: Any, executor: Any, names: Sequence[str], timeout_s: float,
                   dead: Callable[[], dict[str, int]] | None = None) -> bool:
    """Spin until every node in ``names`` is up (or a process died / timeout).

    A node counts as up when its ``~/reset`` service exists (the balancebot nodes create it last
    in their constructors, after their publishers and subscriptions) or, for nodes without one,
    when its name is discovered.
    """
    end = time.monotonic() + timeout_s
    wanted = set(names)
    while time.monotonic() < end:
        found = set(node.get_node_names())
        services = {name for name, _ in node.get_service_names_and_types()}
        if all(n in found and (f'/{n}/reset' in services or n not in RESET_NODES)
               for n in wanted):
            return True
        if dead is not None and dead():
            return False
        executor.spin_once(timeout_sec=0.05)
    return False


class RunnerError(RuntimeError):
    """A runner could not start, a node died, or an episode did not finish."""


def ros_parameters(values: dict[str, Any]) -> list[Any]:
    """``{name: value}`` -> ``rclpy.parameter.Parameter`` list (parameter_overrides)."""
    from rclpy.parameter import Parameter

    return [Parameter(k, value=v) for k, v in values.items()]


def remap_args(spec: NodeSpec) -> list[str]:
    """``--ros-args -r from:=to ...`` for the spec's remappings (empty when none)."""
    if not spec.remappings:
        return []
    args = ['--ros-args']
    for src, dst in spec.remappings:
        args += ['-r', f'{src}:={dst}']
    return args


def make_executor(context: Any, kind: str | None = None) -> Any:
    """An ``events`` or ``single`` executor on ``context`` (None: ``$BALANCEBOT_EXECUTOR``)."""
    try:
        return _make_executor(context, kind)
    except ExecutorChoiceError as exc:
        raise RunnerError(str(exc)) from None


class OneProcessRunner:
    """All nodes of the graph in one executor (see module docstring)."""

    def __init__(self, specs: Sequence[NodeSpec], domain_id: int | None = None,
                 executor: str | None = None) -> None:
        self.specs = list(specs)
        self.domain_id = domain_id
        self.executor_kind = executor
        self.context: Any = None
        self.executor: Any = None
        self.nodes: dict[str, Any] = {}

    def start(self, context: Any = None, executor: Any = None) -> OneProcessRunner:
        """Create the nodes (and a context + executor unless given: then the caller owns them)."""
        import rclpy
        from rclpy.context import Context

        self._owned = context is None
        if context is None:
            context = Context()
            kwargs = {} if self.domain_id is None else {'domain_id': self.domain_id}
            rclpy.init(context=context, **kwargs)
        self.context = context
        self.executor = executor or make_executor(context, self.executor_kind)
        # The plant starts its episode in its constructor: create it last so that the other
        # nodes are already subscribed.
        ordered = sorted(self.specs, key=lambda s: s.name in ('plant', 'serial_bridge'))
        try:
            for spec in ordered:
                node = spec.node_class()(spec.name, context=self.context,
                                         parameter_overrides=ros_parameters(spec.parameters),
                                         cli_args=remap_args(spec) or None,
                                         **spec.factory_kwargs)
                self.nodes[spec.name] = node
                self.executor.add_node(node)
        except Exception:
            self.stop()
            raise
        return self

    def add_node(self, node: Any) -> None:
        """Spin an extra node (created with ``context=runner.context``) in the same executor."""
        self.executor.add_node(node)

    def spin_once(self, timeout_s: float = 0.05) -> None:
        """Process at most one ready callback."""
        self.executor.spin_once(timeout_sec=timeout_s)

    def spin_until(self, done: Callable[[], bool], timeout_s: float) -> bool:
        """Spin until ``done()`` or the wall-clock timeout; returns ``done()``."""
        return spin_until(self.executor, done, timeout_s)

    def dead(self) -> dict[str, int]:
        """Nodes are objects here: none can die on its own."""
        return {}

    def stop(self) -> dict[str, int]:
        """Destroy the nodes and shut the (owned) context down; returns {} (no processes)."""
        import rclpy

        owned = getattr(self, '_owned', True)
        for node in self.nodes.values():
            if self.executor is not None:
                self.executor.remove_node(node)
            node.destroy_node()
        self.nodes.clear()
        if owned:
            if self.executor is not None:
                self.executor.shutdown(timeout_sec=1.0)
            if self.context is not None:
                rclpy.try_shutdown(context=self.context)
        self.executor = None
        self.context = None
        return {}

    def __enter__(self) -> OneProcessRunner:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def executable_path(package: str, executable: str) -> Path:
    """``<prefix>/lib/<package>/<executable>`` of the installed package."""
    try:
        from ament_index_python.packages import get_package_prefix

        prefix = Path(get_package_prefix(package))
    except Exception as exc:
        msg = (f'package {package!r} is not installed in the overlay ({exc}); run '
               '`make setup` and `source tools/ros_env.sh`')
        raise RunnerError(msg) from None
    path = prefix / 'lib' / package / executable
    if not path.is_file():
        msg = f'executable {path} missing: run `make setup` (console_scripts of {package})'
        raise RunnerError(msg)
    return path


class MultiProcessRunner:
    """Each node its own process (see module docstring)."""

    def __init__(self, specs: Sequence[NodeSpec], log_dir: Path | str | None = None,
                 env: dict[str, str] | None = None, executor: str | None = None,
                 rt_priority: int | None = None) -> None:
        if rt_priority is not None and not 1 <= int(rt_priority) <= 99:
            msg = f'rt_priority must be a SCHED_FIFO priority 1..99, got {rt_priority!r}'
            raise RunnerError(msg)
        self.rt_priority = None if rt_priority is None else int(rt_priority)
        self.specs = list(specs)
        self._tmp = tempfile.TemporaryDirectory(prefix='balancebot-graph-')
        self.log_dir = Path(log_dir) if log_dir is not None else Path(self._tmp.name)
        self.env = dict(os.environ if env is None else env)
        if executor is not None or EXECUTOR_ENV in self.env:
            source = 'executor' if executor is not None else EXECUTOR_ENV
            value = executor if executor is not None else self.env[EXECUTOR_ENV]
            if value not in EXECUTORS:
                msg = f'{source} must be one of {EXECUTORS}, got {value!r}'
                raise RunnerError(msg)
            self.env[EXECUTOR_ENV] = value
        self.executor_kind = self.env.get(EXECUTOR_ENV, executor_kind(None))
        if self.rt_priority is not None:
            # OpenBLAS worker threads (scipy, in the branch nodes) busy-wait for work; on
            # SCHED_FIFO they inherit the priority and nothing can preempt them: two branch
            # processes at 95 % CPU starved the whole machine (load 55). No BLAS threads then.
            self.env.setdefault('OPENBLAS_NUM_THREADS', '1')
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self._logs: dict[str, Any] = {}
        self.returncodes: dict[str, int] = {}

    def command(self, spec: NodeSpec) -> list[str]:
        """Command line of one node (parameters through a generated params file)."""
        params_file = Path(self._tmp.name) / f'{spec.name}.params.yaml'
        params_file.write_text(yaml.safe_dump({'/**': {'ros__parameters': spec.parameters}}))
        exe = str(executable_path(spec.package, spec.executable))
        cmd = [*self.rt_prefix(), *self.death_prefix(), exe, '--ros-args',
               '-r', f'__node:={spec.name}', '--params-file', str(params_file)]
        for src, dst in spec.remappings:
            cmd += ['-r', f'{src}:={dst}']
        return cmd

    def start(self, wait_ready: Callable[[list[str]], bool] | None = None,
              ) -> MultiProcessRunner:
        """Start every node; the plant/bridge last, after ``wait_ready(names)`` of the others."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        ordered = sorted(self.specs, key=lambda s: s.name in SOURCE_NODES)
        try:
            for spec in ordered:
                if spec.name in SOURCE_NODES and wait_ready is not None:
                    wait_ready([s.name for s in ordered if s.name not in SOURCE_NODES])
                cmd = self.command(spec)
                log = (self.log_dir / f'{spec.name}.log').open('wb')
                self._logs[spec.name] = log
                self.procs[spec.name] = subprocess.Popen(
                    cmd, stdout=log, stderr=subprocess.STDOUT, env=self.env,
                    start_new_session=True)
        except Exception:
            self.stop()
            raise
        return self

    def dead(self) -> dict[str, int]:
        """Nodes whose process has exited (name -> return code)."""
        return {name: p.returncode for name, p in self.procs.items() if p.poll() is not None}

    def rt_prefix(self) -> list[str]:
        """``chrt -f -R <rt_priority>`` (the node's main thread on SCHED_FIFO), or [].

        SCHED_FIFO is what a robot's control processes run at. ``-R`` (SCHED_RESET_ON_FORK):
        every thread and process the node creates (Fast DDS's, OpenBLAS's, the bridge's link
        process) runs on normal scheduling. Without it a Fast DDS ``dds.asyn`` thread of
        wheel_dflc and of fusion busy-looped at FIFO after a fusion SIGSTOP/SIGCONT and held
        both cores for 20 min (fault bench, 2026-12-18), as OpenBLAS threads had before. The
        callbacks run on the main thread (EventsExecutor). A node fails to start (a dead node,
        its log says why) when the scheduler refuses (no CAP_SYS_NICE or RLIMIT_RTPRIO).
        """
        if self.rt_priority is None:
            return []
        chrt = shutil.which('chrt')
        if chrt is None:
            msg = 'rt_priority needs chrt (util-linux) on PATH'
            raise RunnerError(msg)
        return [chrt, '-f', '-R', str(self.rt_priority)]

    @staticmethod
    def death_prefix() -> list[str]:
        """``setpriv --pdeathsig TERM``: the node gets SIGTERM when the runner process dies.

        Without it a runner killed by SIGKILL (a CI timeout, an OOM kill) leaves its node processes
        running on the domain. The signal survives the ``exec`` of the node (and of ``chrt``).
        Empty when ``setpriv`` is missing (not Linux/util-linux): then nothing changes.
        """
        setpriv = shutil.which('setpriv')
        return [] if setpriv is None else [setpriv, '--pdeathsig', 'TERM']

    def signal_node(self, name: str, sig: int = signal.SIGKILL) -> None:
        """Send ``sig`` to one node's process (tests: kill the fusion)."""
        self.procs[name].send_signal(sig)

    def log(self, name: str) -> str:
        """The captured stdout/stderr of one node so far."""
        path = self.log_dir / f'{name}.log'
        return path.read_text(errors='replace') if path.is_file() else ''

    def stop(self, timeout_s: float = 10.0) -> dict[str, int]:
        """SIGINT every node, wait, escalate; returns name -> return code."""
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        end = time.monotonic() + timeout_s
        for name, p in self.procs.items():
            try:
                p.wait(timeout=max(0.1, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.terminate()
                try:
                    p.wait(timeout=2.0)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
            self.returncodes[name] = p.returncode
        for log in self._logs.values():
            log.close()
        self._logs.clear()
        return dict(self.returncodes)

    def __enter__(self) -> MultiProcessRunner:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def start_held_plant(node: Any, executor: Any, recorder: Any, timeout_s: float,
                     dead: Callable[[], dict[str, int]], *,
                     started: Callable[[], bool] | None = None) -> None:
    """Call ``plant/reset`` once ``recorder`` matched the plant's and every known publisher.

    The plant was started with ``autostart: false``; raises :class:`RunnerError` when the reset
    service does not answer (and ``started()``, e.g. the plant's status, does not show the
    episode running) or a node died.
    """
    from std_srvs.srv import Trigger

    client = node.create_client(Trigger, 'plant/reset')
    spin_until(executor, client.service_is_ready, timeout_s)
    # After the timeout the episode starts anyway (the bag may then miss its first samples).
    plant_topics = [t for t in ('imu/data_raw', 'joint_states', '/clock')
                    if node.resolve_topic_name(t) in recorder.subscriptions]
    spin_until(executor, lambda: recorder.matched(plant_topics) or bool(dead()), timeout_s)
    if dead():
        msg = f'node(s) died before the episode started: {dead()}'
        raise RunnerError(msg)
    future = client.call_async(Trigger.Request())
    # Not sent twice (a second reset would restart the recorded episode): a lost answer (Fast
    # DDS drops one whose reader is not matched within 100 ms) counts as success once the
    # plant's latched status shows the episode running.
    spin_until(executor, lambda: future.done() or bool(started and started()), timeout_s)
    answered = future.done() and future.result().success
    if not answered and not (started and started()):
        msg = 'plant/reset did not start the recorded episode'
        raise RunnerError(msg)
    if not future.done():
        client.remove_pending_request(future)
    node.destroy_client(client)


class EpisodeMonitor:
    """A small node following the plant's latched ``plant/episode_status`` (JSON)."""

    def __init__(self, context: Any, name: str = 'graph_monitor') -> None:
        from balancebot_control.ros_conversions import latched_qos
        from rclpy.node import Node
        from std_msgs.msg import String

        self.node = Node(name, context=context)
        self.status: dict[str, Any] = {}
        self.history: list[dict[str, Any]] = []
        self.node.create_subscription(String, 'plant/episode_status', self._on_status,
                                      latched_qos())

    def _on_status(self, msg: Any) -> None:
        try:
            self.status = json.loads(msg.data)
        except ValueError:
            return
        self.history.append(self.status)

    def finished(self) -> bool:
        """True once an episode reached ``finished`` or ``fallen``."""
        return self.status.get('state') in ('finished', 'fallen')

    def running(self) -> bool:
        """True once an episode started (``running``, or already over)."""
        return self.status.get('state') in ('running', 'finished', 'fallen')


def run_graph(config: GraphConfig, *, runner: str = 'multi', executor: str | None = None,
              bag: Path | str | None = None,
              timeout_s: float = 300.0, log_dir: Path | str | None = None,
              duration_s: float | None = None,
              extra_nodes: Sequence[NodeSpec] = (),
              rt_priority: int | None = None) -> dict[str, Any]:
    """Run one episode of the graph (optionally recorded); returns status, bag, note, timing.

    ``rt_priority`` (multi-process, mode realtime only): every node process on SCHED_FIFO at
    that priority (:meth:`MultiProcessRunner.rt_prefix`, with ``OPENBLAS_NUM_THREADS=1``).
    Refused in lockstep (a flat-out graph that nothing can preempt; docs/realtime.md).

    Waits for the plant's final status (source sim) or ``duration_s`` of wall time (serial).
    ``executor`` (``events``/``single``; None: ``$BALANCEBOT_EXECUTOR``, else ``events``) spins
    this process and every node (each node process with ``runner='multi'``). Raises
    :class:`RunnerError` when a node died.
    """
    import rclpy
    from rclpy.context import Context

    from balancebot_bringup.graph import recorded_topics
    from balancebot_bringup.recorder import BagRecorder

    one = runner == 'one'
    if rt_priority is not None and (one or config.mode != 'realtime'):
        msg = (f'rt_priority {rt_priority} is for the multi-process realtime graph only '
               f'(runner {runner!r}, mode {config.mode!r})')
        raise RunnerError(msg)
    # Recording a multi-process sim graph: the plant waits for ~/reset until the recorder's
    # subscriptions matched every publisher (best-effort sensor samples published before that are
    # lost to the bag: the first 183 of 1001 in one measured run), see start_held_plant.
    hold = (bag is not None and not one and config.source == 'sim'
            and config.overrides.get('plant', {}).get('autostart', True) is not False)
    if hold:
        overrides = {k: dict(v) for k, v in config.overrides.items()}
        overrides.setdefault('plant', {})['autostart'] = False
        config = dataclasses.replace(config, overrides=overrides)
    specs = build_graph(config, extra_nodes)
    note = graph_note(config)
    graph: Any = (OneProcessRunner(specs, executor=executor) if one
                  else MultiProcessRunner(specs, log_dir=log_dir, executor=executor,
                                          rt_priority=rt_priority))
    context = Context()
    rclpy.init(context=context)
    spin = make_executor(context, executor)
    recorder = None
    monitor = None
    codes: dict[str, int] = {}
    died: dict[str, int] = {}
    wall = 0.0
    t0 = time.perf_counter()
    try:
        # Monitor and recorder first, so that they see the plant's sample 0.
        monitor = EpisodeMonitor(context)
        spin.add_node(monitor.node)
        if bag is not None:
            recorder = BagRecorder(bag, recorded_topics(config), context=context)
            spin.add_node(recorder.node)
        if one:
            graph.start(context, spin)
        else:
            graph.start(wait_ready=lambda names: wait_for_nodes(
                monitor.node, spin, names, 60.0, graph.dead))
            if hold:
                start_held_plant(monitor.node, spin, recorder, 60.0, graph.dead,
                                 started=monitor.running)
        t_start = time.perf_counter()
        end = time.monotonic() + (duration_s if duration_s is not None else timeout_s)
        while time.monotonic() < end:
            # EventsExecutor: every callback of the slice, then the checks (not one per call).
            spin_slice(spin, 0.05)
            if config.source == 'sim' and duration_s is None and monitor.finished():
                break
            died = graph.dead()
            if died:
                break
        wall = time.perf_counter() - t_start
        # Drain what is still in flight (the last commands, status) before stopping.
        drain_end = time.monotonic() + 0.3
        while time.monotonic() < drain_end:
            spin.spin_once(timeout_sec=0.02)
    finally:
        codes = graph.stop()
        if recorder is not None:
            recorder.close()
        for node in [m.node for m in (monitor,) if m is not None]:
            node.destroy_node()
        if recorder is not None:
            recorder.node.destroy_node()
        spin.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=context)
    result = {
        'status': monitor.status, 'note': note, 'bag': None if bag is None else str(bag),
        'wall_s': wall, 'total_wall_s': time.perf_counter() - t0, 'returncodes': codes,
        'died': died, 'runner': runner, 'executor': executor_kind(executor), 'config': {
            'source': config.source, 'mode': config.mode, 'controller': config.controller,
            'scenario': config.scenario, 'seed': config.seed},
        'recorded': None if recorder is None else dict(recorder.counts),
    }
    if died:
        logs = {n: graph.log(n)[-2000:] for n in died} if not one else {}
        msg = f'node(s) died: {died}; logs: {logs}'
        raise RunnerError(msg)
    return result


def build_parser() -> argparse.ArgumentParser:
    """CLI of ``run_graph`` / ``python -m balancebot_bringup.runners``."""
    ap = cli.ArgumentParser(prog='run_graph',
                            description='Run the balancebot graph (one episode).')
    ap.add_argument('--runner', choices=('one', 'multi'), default='multi',
                    help='one process (one executor) or one process per node')
    ap.add_argument('--executor', choices=EXECUTORS, default=None,
                    help='events (rclpy EventsExecutor) or single (SingleThreadedExecutor) in '
                         'every process; default: $BALANCEBOT_EXECUTOR, else events')
    ap.add_argument('--controller', choices=CONTROLLERS, default=None)
    ap.add_argument('--scenario', default=None, help='scenario name or YAML path')
    ap.add_argument('--mode', choices=MODES, default=None,
                    help="default: bringup.yaml's (realtime with --source serial)")
    ap.add_argument('--source', choices=SOURCES, default=None)
    ap.add_argument('--seed', type=int, default=None)
    ap.add_argument('--port', default=None, help='serial port (source serial)')
    ap.add_argument('--record', default=None, help='write a rosbag2 here')
    ap.add_argument('--duration', type=float, default=None,
                    help='wall-clock run time, s (default: until the episode ends)')
    ap.add_argument('--episode-duration', type=float, default=None,
                    help="simulated episode length, s (default: the scenario's; e.g. 600 to "
                         'drive with teleop_keyboard)')
    ap.add_argument('--timeout', type=float, default=600.0)
    ap.add_argument('--log-dir', default=None, help='multi-process node logs')
    ap.add_argument('--live-view', action='store_true', default=None,
                    help='also serve the graph over Foxglove WebSocket on 127.0.0.1 '
                         '(live_view node; adds the odometry and robot_description nodes)')
    ap.add_argument('--live-view-port', type=int, default=None,
                    help='live view TCP port (default: bringup.yaml, 8765)')
    ap.add_argument('--drive', action='store_true', default=None,
                    help='add the drive node (cmd_vel -> moving reference + yaw torque; drive '
                         'with teleop_keyboard); automatic for a scenario with a drive '
                         'profile (--scenario drive), which it plays')
    return ap


def cli_mode(mode: str | None, source: str | None) -> str | None:
    """``--mode`` as given; without it the serial source runs ``realtime`` (its only mode)."""
    return 'realtime' if mode is None and source == 'serial' else mode


def cli_errors() -> tuple[type[BaseException], ...]:
    """Error classes the bringup CLIs report as one line + exit code 2 (bad input, no start)."""
    from balancebot_control.interfaces import ControllerError
    from balancebot_sim.scenario import ScenarioError

    return GraphError, RunnerError, ScenarioError, ControllerError


def main(argv: Sequence[str] | None = None) -> int:
    """``run_graph``: exit 0 when the episode finished cleanly, 1 otherwise; 2 on an error."""
    args = build_parser().parse_args(argv)
    mode = cli_mode(args.mode, args.source)

    def body() -> int:
        config = config_from_settings(controller=args.controller, scenario=args.scenario,
                                      mode=mode, source=args.source, seed=args.seed,
                                      port=args.port, live_view=args.live_view,
                                      live_view_port=args.live_view_port, drive=args.drive,
                                      duration_s=args.episode_duration)
        result = run_graph(config, runner=args.runner, executor=args.executor, bag=args.record,
                           timeout_s=args.timeout, log_dir=args.log_dir,
                           duration_s=args.duration)
        return _exit_code(config, result, args.duration)

    return cli.run_cli('run_graph', body, cli_errors())


def _exit_code(config: GraphConfig, result: dict[str, Any], duration_s: float | None) -> int:
    """Print the result; 0 when every node stopped cleanly and a sim episode ended, else 1."""
    print(json.dumps(result, indent=2, default=str))
    bad = [n for n, c in result['returncodes'].items() if c not in (0, -signal.SIGINT)]
    state = result['status'].get('state')
    if bad or (config.source == 'sim' and duration_s is None
               and state not in ('finished', 'fallen')):
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
