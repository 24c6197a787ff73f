"""Hardware-in-the-loop without hardware: the graph with serial_bridge against a simulated board.

``hil --scenario case1`` (``ros2 run balancebot_bringup hil``, ``python -m
balancebot_bringup.hil``, ``make hil SCENARIO=case1``):

1. starts :class:`balancebot_bridge.sim_board.SimBoard` (the plant core behind the serial
   protocol) on a pseudo-terminal, in ``--mode lockstep`` (default: each step waits for the
   graph's answer, the board time is the graph's /clock, results independent of the CPU load) or
   ``--mode realtime`` (100 Hz on the wall clock, as the robot; late answers hold the PWM),
2. starts the node graph of :mod:`balancebot_bringup.graph` with ``source: serial`` and the pty as
   ``port`` through its multi-process runner (one process per node, as on the robot),
3. arms the board explicitly (``serial_bridge/arm``, std_srvs/SetBool: the board boots disarmed
   and ignores PWM until then; nothing arms it implicitly),
4. runs one episode: the board holds the robot at its initial state until the graph answers
   (``RELEASE_AFTER_ANSWERS`` samples) and the bridge's /diagnostics shows its endpoints matched
   with all the graph's (+ ``MATCH_SETTLE_S``: Fast DDS stalled the bridge's publish calls for
   ~0.3 s while matching, and real-time runs fell when that came after the release), then the
   controller nodes are reset through ``~/reset``
   and the robot is released (the learning branches adapted on the held samples, dozens to
   hundreds depending on start-up: a wound-up tilt branch answered the first moving sample with
   1.8 N*m where the fresh one gives -0.05 and made real-time runs fall); ``scenario.steps``
   periods; stops the graph (the bridge sends PWM 0 on shutdown),
5. prints ONE JSON object: the same fields as ``python -m balancebot_tuner.evaluate --json``
   (metrics from the board's true states, one seed) plus ``link`` (the bridge's /diagnostics:
   frames, CRC errors, dropped/duplicated seq, round-trip and control latency p50/p99; the
   status and frame rate of the last snapshot while the board streamed as ``*_during_episode``) and
   ``board`` (what the simulated board counted and injected, including the on-board hold mode:
   ``hold_entries``, ``hold_handbacks``, ``hold_timeouts``, ``hold_periods``, arms/disarms).

``run_hil(on_tick=...)`` calls a function every spin of the runner's loop after the release with
the seconds since the release and a :class:`HilContext` (board, graph runner, ``arm()``); the
fault bench (``bench/hil_faults.py``) injects its faults through it.

Options inject link faults (``--flip``, ``--drop``, ``--garbage``) to watch the loop cope. It
lives in bringup (it drives the graph, the runners and the tuner's metrics); the driver package
``balancebot_bridge`` provides only the simulated board. Errors (a bad scenario, a graph that does
not start or complete): one line on stderr, exit code 2; a fall: exit code 1.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any

from balancebot_bridge.sim_board import LinkFaults, SimBoard

from balancebot_node_helpers import cli

PROG = 'hil'
RELEASE_AFTER_ANSWERS = 20    # samples the graph answered before the controllers are reset
#: After the bridge reported its endpoints matched with every one the monitor sees, wait this
#: long before the release (a publish call stalls ~0.3 s while Fast DDS matches a subscriber).
MATCH_SETTLE_S = 0.5
#: (bridge /diagnostics key, topic, 'sub' | 'pub': what the monitor counts on the graph)
MATCH_KEYS = (('imu_subscribers', 'imu/data_raw', 'sub'),
              ('joint_state_subscribers', 'joint_states', 'sub'),
              ('command_publishers', 'wheel_torque_cmd', 'pub'))
#: ~/reset before release, in this order. ``drive`` first: while the board holds the robot the
#: drive node plays its profile from its first sample, so without the reset its x_ref ran ahead
#: of the held robot and its yaw integrator wound up against a robot that could not turn (the
#: HIL drive test failed on a machine where the graph's start-up took 5.3 s); first, so that the
#: freshly reset controllers never adapt against its stale reference.
RESET_NODES = ('drive', 'tilt_dflc', 'wheel_dflc', 'classical', 'fusion')
#: One service attempt waits at most this long for its answer, then the (idempotent) request is
#: sent again: Fast DDS drops a response when the client's response reader is not matched on the
#: server side within 100 ms (rmw_fastrtps#467), and a lost answer must not wait out the run.
SERVICE_ATTEMPT_S = 3.0


class HilError(RuntimeError):
    """The HIL run could not start or did not complete (the message says why)."""


class HilContext:
    """What an ``on_tick`` hook may use: the board, the graph runner, ``arm()``, a free dict."""

    def __init__(self, board: SimBoard, graph: Any, arm: Any) -> None:
        self.board = board
        self.graph = graph
        self.arm = arm        # arm(timeout_s=5.0) -> bool: serial_bridge/arm true until accepted
        self.notes: dict[str, Any] = {}


def _call_idempotent(executor: Any, client: Any, request: Any, *, end: float,
                     dead: Any = lambda: {}, attempt_s: float = SERVICE_ATTEMPT_S) -> Any:
    """The response to ``request``, sent again every ``attempt_s`` unanswered; None at ``end``.

    Only for requests that may be served twice (arm, reset before the release).
    """
    while time.monotonic() < end and not dead():
        if not client.service_is_ready():
            executor.spin_once(timeout_sec=0.02)
            continue
        future = client.call_async(request)
        give_up = min(end, time.monotonic() + attempt_s)
        while not future.done() and time.monotonic() < give_up:
            executor.spin_once(timeout_sec=0.02)
        if future.done():
            return future.result()
        client.remove_pending_request(future)   # lost on the way: ask again
    return None


def _arm_bridge(node: Any, executor: Any, *, end: float, dead: Any = lambda: {}) -> bool:
    """Call ``serial_bridge/arm`` (SetBool true) until it succeeds or ``end``; True when armed."""
    from std_srvs.srv import SetBool

    client = node.create_client(SetBool, 'serial_bridge/arm')
    try:
        while time.monotonic() < end and not dead():
            result = _call_idempotent(executor, client, SetBool.Request(data=True), end=end,
                                      dead=dead)
            if result is not None and result.success:
                return True
            pause = time.monotonic() + 0.1
            while time.monotonic() < pause:
                executor.spin_once(timeout_sec=0.02)
    finally:
        node.destroy_client(client)
    return False


def _diagnostics_listener(context: Any, port: str) -> tuple[Any, dict[str, str]]:
    """A node keeping the last /diagnostics status of THIS run's bridge (hardware_id = port).

    /diagnostics is one global topic: another bridge on the same ROS domain (a concurrent run)
    must not be taken for ours.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node

    node = Node('hil_monitor', context=context)
    latest: dict[str, str] = {}
    snapshots = [0]   # /diagnostics snapshots of the bridge received so far

    def on_diag(msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.startswith('serial_bridge') and status.hardware_id == port:
                latest.clear()
                latest.update({kv.key: kv.value for kv in status.values})
                latest['_level'] = str(int.from_bytes(status.level, 'little')
                                       if isinstance(status.level, bytes) else status.level)
                latest['_message'] = status.message
                latest['_snapshot'] = str(int(snapshots[0]) + 1)
                snapshots[0] += 1

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    return node, latest


def _bridge_matched(node: Any, latest: dict[str, str]) -> bool:
    """The bridge's last /diagnostics shows its endpoints matched with all the graph has."""
    for key, topic, kind in MATCH_KEYS:
        on_graph = (node.count_subscribers(topic) if kind == 'sub'
                    else node.count_publishers(topic))
        try:
            matched = int(latest.get(key, '0'))
        except ValueError:
            return False
        if on_graph < 1 or matched < on_graph:
            return False
    return True


def _reset_then_release(board: SimBoard, node: Any, executor: Any, names: list[str], *,
                        end: float, dead: Any, latest: dict[str, str] | None = None) -> None:
    """Once the graph answers the held robot: ``~/reset`` every node in ``names``, release.

    With ``latest`` (the bridge's /diagnostics values) the release also waits until the bridge
    reports its publishers and command subscription matched with every endpoint the monitor
    sees on the graph, plus ``MATCH_SETTLE_S``.
    """
    from std_srvs.srv import Trigger

    matched_since: float | None = None
    settled = latest is None
    while time.monotonic() < end and not board.done.is_set() and not dead():
        if latest is not None and _bridge_matched(node, latest):
            matched_since = matched_since if matched_since is not None else time.monotonic()
        else:
            matched_since = None
        settled = latest is None or (matched_since is not None
                                     and time.monotonic() - matched_since >= MATCH_SETTLE_S)
        if board.answers >= RELEASE_AFTER_ANSWERS and settled:
            break
        executor.spin_once(timeout_sec=0.02)
    if board.answers < RELEASE_AFTER_ANSWERS or dead():
        return   # timeout or a dead node: reported by the caller
    if not settled:
        counts = {key: (latest or {}).get(key) for key, _topic, _kind in MATCH_KEYS}
        msg = f'the bridge never reported its DDS endpoints matched before the timeout: {counts}'
        raise HilError(msg)
    clients = [node.create_client(Trigger, f'{name}/reset') for name in names]
    try:
        for name, client in zip(names, clients, strict=True):
            result = _call_idempotent(executor, client, Trigger.Request(), end=end, dead=dead)
            if result is None or not result.success:
                msg = f'{name}/reset before the release failed or timed out'
                raise HilError(msg)
    finally:
        for client in clients:
            node.destroy_client(client)
    # Released once the fresh controllers answered the held robot (the motors then get their
    # answer to the initial state, as in the core episode's first period).
    answered = board.answers
    while board.answers == answered and time.monotonic() < end and not dead():
        executor.spin_once(timeout_sec=0.005)
    board.release()


def _number(value: str) -> Any:
    try:
        f = float(value)
    except ValueError:
        return value
    if math.isnan(f):
        return None
    return int(f) if f.is_integer() and 'e' not in value and '.' not in value else f


def run_hil(scenario_name: str = 'case1', controller: str = 'mjaya-dflc', seed: int | None = None,
            *, runner: str = 'multi', tx_faults: LinkFaults | None = None,
            rx_faults: LinkFaults | None = None, timeout_s: float = 120.0,
            log_dir: str | None = None, fault_seed: int = 0,
            bridge_overrides: dict[str, Any] | None = None, mode: str = 'realtime',
            scenario_overrides: dict[str, Any] | None = None,
            lockstep_timeout_s: float = 0.25, on_tick: Any = None,
            rt_priority: int | None = None) -> dict[str, Any]:
    """Run one HIL episode; returns the JSON-ready result (module docstring).

    ``rt_priority`` (real time, multi-process runner): every node process and the simulated
    board's thread on SCHED_FIFO at that priority (``MultiProcessRunner(rt_priority=...)``).
    """
    import dataclasses

    import numpy as np
    import rclpy
    from balancebot_sim.scenario import load_scenario
    from balancebot_tuner.episode import Trajectory, scenario_drives
    from balancebot_tuner.metrics import (
        DEFAULT_BAND_DEG,
        DEFAULT_HOLD_S,
        DRIVE_METRIC_NAMES,
        METRIC_NAMES,
        aggregate,
        drive_metrics,
        episode_metrics,
    )
    from rclpy.context import Context

    from balancebot_bringup.graph import CONTROLLERS, GraphConfig, build_graph, graph_note
    from balancebot_bringup.runners import (
        MultiProcessRunner,
        OneProcessRunner,
        make_executor,
        wait_for_nodes,
    )

    scenario = load_scenario(scenario_name, scenario_overrides)
    if seed is not None and seed >= 0:
        scenario = dataclasses.replace(scenario, seed=int(seed))
    if mode not in ('realtime', 'lockstep'):
        msg = f'hil mode must be realtime or lockstep, got {mode!r}'
        raise HilError(msg)
    if controller not in CONTROLLERS:   # before the board opens its pty
        msg = f'hil controller must be one of {CONTROLLERS}, got {controller!r}'
        raise HilError(msg)
    if rt_priority is not None and (mode != 'realtime' or runner == 'one'):
        msg = (f'rt_priority is for --mode realtime with the multi-process runner, got '
               f'{mode}/{runner}')
        raise HilError(msg)
    board = SimBoard(scenario, mode=mode, tx_faults=tx_faults, rx_faults=rx_faults,
                     rng=np.random.default_rng(fault_seed), lockstep_timeout_s=lockstep_timeout_s,
                     release_after=2**62,   # released below, after the controller reset
                     rt_priority=rt_priority)
    bridge = {'port': board.port, 'reset_wait_s': 0.5,
              'accel_range_g': scenario.sensors.accel_range_g,
              'gyro_range_dps': scenario.sensors.gyro_range_dps,
              'encoder_counts_per_rev': scenario.sensors.encoder_counts_per_rev,
              'fall_limit_deg': float(scenario.fall_limit_deg),
              **(bridge_overrides or {})}
    overrides: dict[str, dict[str, Any]] = {'serial_bridge': bridge}
    if mode == 'lockstep':
        # The board steps once the answer arrived: time is the board's. The bridge stamps with
        # it and publishes it on /clock; the other nodes run on that clock (use_sim_time).
        bridge.update(stamp_source='board', publish_clock=True)
        sim_time = {'use_sim_time': True}
        overrides.update({name: dict(sim_time) for name in (
            'imu_filter', 'classical', 'tilt_dflc', 'wheel_dflc')})
        overrides['fusion'] = {**sim_time, 'stale_timeout_s': 2.0}
    config = GraphConfig(source='serial', mode='realtime', controller=controller,
                         scenario=scenario_name, seed=int(scenario.seed), port=board.port,
                         overrides=overrides).check()
    specs = build_graph(config)
    context = Context()
    rclpy.init(context=context)
    executor = make_executor(context)   # $BALANCEBOT_EXECUTOR (events by default)
    monitor, latest = _diagnostics_listener(context, board.port)
    executor.add_node(monitor)
    graph: Any = (OneProcessRunner(specs) if runner == 'one'
                  else MultiProcessRunner(specs, log_dir=log_dir, rt_priority=rt_priority))
    t0 = time.perf_counter()
    died: dict[str, int] = {}
    during_episode: dict[str, str] = {}   # the bridge's last /diagnostics before the end
    board.start()
    try:
        if runner == 'one':
            graph.start(context, executor)
        else:
            graph.start(wait_ready=lambda names: wait_for_nodes(monitor, executor, names, 60.0,
                                                                graph.dead))
        end = time.monotonic() + timeout_s
        if not _arm_bridge(monitor, executor, end=end, dead=graph.dead) and not graph.dead():
            msg = 'serial_bridge/arm never succeeded (board not configured?)'
            raise HilError(msg)
        present = {spec.name for spec in specs}
        resets = [name for name in RESET_NODES if name in present]
        _reset_then_release(board, monitor, executor, resets, end=end, dead=graph.dead,
                            latest=latest)
        hook_ctx = HilContext(board, graph, lambda timeout_s=5.0: _arm_bridge(
            monitor, executor, end=time.monotonic() + timeout_s, dead=graph.dead))
        while time.monotonic() < end and not board.done.is_set():
            executor.spin_once(timeout_sec=0.05 if on_tick is None else 0.01)
            if on_tick is not None and board.released.is_set():
                on_tick(time.monotonic() - board.release_wall, hook_ctx)
            if not board.done.is_set():
                during_episode = dict(latest)
            died = graph.dead()
            if died:
                break
        # The link figures must cover the whole episode: the second /diagnostics snapshot
        # received after the end was composed at least one period after it (bounded wait).
        seen = int(latest.get('_snapshot', 0))
        drain = time.monotonic() + 10.0
        while (time.monotonic() < drain and not died and board.done.is_set()
               and int(latest.get('_snapshot', 0)) < seen + 2):
            executor.spin_once(timeout_sec=0.05)
    finally:
        if runner == 'one':
            graph.stop()
        else:
            graph.stop()
            executor.remove_node(monitor)
        time.sleep(0.1)
        board.stop()
        monitor.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=context)
    if died:
        logs = {n: graph.log(n)[-1500:] for n in died} if runner != 'one' else {}
        msg = f'node(s) died: {died}; logs: {logs}'
        raise HilError(msg)
    if not board.started.is_set():
        msg = 'the bridge never configured the simulated board (no CONFIG received)'
        raise HilError(msg)
    if not board.done.is_set():
        msg = (f'episode incomplete after {timeout_s} s: {board.k} of {board.max_steps} '
               'periods')
        raise HilError(msg)
    traj = Trajectory(**board.episode_log())
    metrics = episode_metrics(traj, band_deg=DEFAULT_BAND_DEG, hold_s=DEFAULT_HOLD_S)
    names = METRIC_NAMES
    if scenario_drives(scenario):
        # The drive node (reset before the controllers, just before the release) plays the
        # profile from its first sample after the reset (the board's stamps, no sample grid): a
        # few held samples before the release, so the episode's time leads the profile's by
        # those samples (not corrected).
        metrics.update(drive_metrics(traj))
        names = (*METRIC_NAMES, *DRIVE_METRIC_NAMES)
    agg = aggregate([metrics])
    out: dict[str, Any] = {
        'controller': controller, 'scenario': scenario.name, 'seeds': 1,
        'seed_list': [int(scenario.seed)], 'fell': agg['fell'],
        'fall_seeds': [int(scenario.seed)] if metrics['fell'] else [],
        'band_deg': float(DEFAULT_BAND_DEG), 'hold_s': float(DEFAULT_HOLD_S), 'options': {},
    }
    for key in names:
        out[key] = agg[key]
    out['step_time_us'] = None
    out['step_time_p99_us'] = None
    out['episode_wall_s'] = time.perf_counter() - t0
    link = {k: _number(v) for k, v in latest.items() if not k.startswith('_')}
    # After the end the board stops streaming, so the final snapshot's frame rate is 0 and its
    # status warns; the status and rate the bridge reported while the episode ran are kept too.
    link['diagnostic_level'] = latest.get('_level')
    link['diagnostic_message'] = latest.get('_message')
    link['frame_rate_hz_during_episode'] = _number(during_episode.get('frame_rate_hz', 'nan'))
    link['diagnostic_level_during_episode'] = during_episode.get('_level')
    link['diagnostic_message_during_episode'] = during_episode.get('_message')
    out['link'] = link
    s = board.stats
    out['board'] = {
        'sensor_frames': s.sensor_frames, 'pwm_frames': s.pwm_frames,
        'heartbeats': s.heartbeats, 'configs': s.configs,
        'rx_rejected_frames': board.decoder.stats.rejected,
        'rx_crc_errors': board.decoder.stats.crc_errors,
        'watchdog_trips': s.watchdog_trips, 'tilt_trips': s.tilt_trips,
        'late_commands': s.late_commands, 'hold_samples': board.hold_ticks,
        'hold_entries': board.hold_state.entries, 'hold_handbacks': board.hold_state.handbacks,
        'hold_timeouts': board.hold_state.timeouts, 'hold_periods': s.hold_ticks,
        'arms': s.arms, 'disarms': s.disarms, 'pwm_ignored_disarmed': s.pwm_ignored_disarmed,
        'armed_at_end': int(board.armed), 'fall_k': board.fall_k,
        'episode_frame_rate_hz': board.k / (board.done_wall - board.release_wall),
        'injected': {'flipped_bytes': s.flipped_bytes, 'dropped_bytes': s.dropped_bytes,
                     'garbage_bytes': s.garbage_bytes,
                     'garbage_bursts_tx': s.garbage_bursts_tx,
                     'delimiters_hit_tx': s.delimiters_hit_tx,
                     'corrupted_frames_tx': s.corrupted_frames_tx,
                     'corrupted_frames_rx': s.corrupted_frames_rx},
    }
    if on_tick is not None:
        out['hook'] = hook_ctx.notes
    out['note'] = graph_note(config)
    out['runner'] = runner
    out['mode'] = mode
    return out


def build_parser() -> argparse.ArgumentParser:
    """CLI of ``hil`` / ``python -m balancebot_bringup.hil``."""
    ap = cli.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument('--scenario', default='case1')
    ap.add_argument('--controller', default='mjaya-dflc')
    ap.add_argument('--seed', type=int, default=None)
    ap.add_argument('--runner', choices=('multi', 'one'), default='multi')
    ap.add_argument('--mode', choices=('realtime', 'lockstep'), default='lockstep',
                    help='realtime: the board ticks at 1/Ts on the wall clock (late answers '
                         'hold the previous PWM); lockstep: each step waits for the answer, '
                         'the board time is published on /clock (load-independent)')
    ap.add_argument('--flip', type=float, default=0.0, help='bit-flip probability per byte')
    ap.add_argument('--drop', type=float, default=0.0, help='byte-drop probability')
    ap.add_argument('--garbage', type=float, default=0.0,
                    help='probability of a garbage burst before a frame')
    ap.add_argument('--timeout', type=float, default=120.0)
    ap.add_argument('--log-dir', default=None)
    ap.add_argument('--rt-priority', type=int, default=None,
                    help='realtime, multi runner: node processes and the board on SCHED_FIFO')
    return ap


def main(argv: list[str] | None = None) -> int:
    """Run one HIL episode and print the JSON result (exit 1 on a fall, 2 on an error)."""
    from balancebot_bridge.sim_board import SimBoardError

    from balancebot_bringup.runners import cli_errors

    args = build_parser().parse_args(argv)

    def body() -> int:
        if not args.timeout > 0.0:
            msg = f'--timeout must be > 0 s, got {args.timeout!r}'
            raise cli.CliError(msg)
        faults = LinkFaults(args.flip, args.drop, args.garbage)
        result = run_hil(args.scenario, args.controller, args.seed, runner=args.runner,
                         tx_faults=faults, rx_faults=faults, timeout_s=args.timeout,
                         log_dir=args.log_dir, mode=args.mode, rt_priority=args.rt_priority)
        print(json.dumps(result, indent=2, default=str))
        return 1 if result['fell'] else 0

    return cli.run_cli(PROG, body, (HilError, SimBoardError, *cli_errors()))


if __name__ == '__main__':
    sys.exit(main())
