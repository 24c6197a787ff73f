"""Evaluation backend of the tuner node: one candidate = one lockstep episode of the live graph.

The optimizer loop, the engine and the objective are the offline tuner's own
(:func:`balancebot_tuner.mjaya.run_optimizer`, :class:`balancebot_tuner.evaluation.
EvaluationEngine` with ``workers=1``, :func:`balancebot_tuner.objective.trajectory_cost`, eq 15);
only the episode *runner* differs: :class:`GraphEpisodeRunner` has the signature of
``balancebot_tuner.episode.run_episode`` and, instead of simulating, drives the running node graph:

1. ``SetParameters`` on both branch nodes (``eta_w``, ``eta_c``, ``eta_sigma``; ``seed`` when the
   branch declares it writable) and on the plant (``scenario``, ``seed``, ``duration_s``,
   ``initial_tilt_deg`` = NaN);
2. ``~/reset`` (std_srvs/Trigger) of the branches, the imu filter and the fusion, then of the
   plant, which starts the episode (lockstep);
3. collects ``plant/ground_truth`` (true state), ``wheel_torque_cmd`` (the fused command u_k) and,
   for ``effort: applied``, ``plant/applied_torque`` until ``plant/episode_status`` says
   finished/fallen and the command for the last sample arrived (the graph is quiet again);
4. returns a Trajectory-like record with the same rows as the offline runner (row k = sample k;
   a fall keeps the fall sample with zero torque), scored by the unchanged objective.

Service calls never use ``spin_until_future_complete`` (~17 ms per call here): all requests of a
phase are sent at once and the worker's executor (EventsExecutor, or SingleThreadedExecutor with
``BALANCEBOT_EXECUTOR=single``) is spun with ``spin_once(timeout_sec=0.05)`` until every future
is done (sub-millisecond per call).

Faults: a service or an episode that does not answer within its timeout raises
:class:`GraphTimeoutError`; the runner retries the episode once and then raises
:class:`GraphEvaluationError` (the run stops, its checkpoint and episode journal stay). A node
that is gone from the ROS graph raises :class:`GraphNodeLostError` at once (all subclasses of the
module's one error, :class:`GraphEvaluationError`). :class:`TuneSettings` and :func:`run_tuning`
(checkpoint/resume, history, params file) hold no rclpy; ``run_tuning(runner=None,
controller='dflc')`` is the same loop on the offline episode runner (tests, bench).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
from balancebot_node_helpers.node_main import spin_until

from balancebot_tuner.checkpoint import (
    CheckpointError,
    EpisodeJournal,
    code_fingerprint,
    read_json,
    require_same_code,
    write_json_atomic,
)
from balancebot_tuner.evaluation import EvaluationEngine
from balancebot_tuner.mjaya import ETA_NAMES, Bounds, IterationRecord, MJaya, MJayaConfig
from balancebot_tuner.objective import ObjectiveWeights

CHECKPOINT_VERSION = 1
EFFORTS = ('command', 'applied')


class GraphEvaluationError(RuntimeError):
    """An episode through the graph failed (after its retry); the message names node and step."""


class GraphTimeoutError(GraphEvaluationError):
    """A node did not answer a service call, or an episode stalled, within its timeout."""


class GraphNodeLostError(GraphEvaluationError):
    """A node the tuner needs is no longer in the ROS graph."""


class GraphCancelledError(GraphEvaluationError):
    """The run was cancelled (``~/cancel``)."""


class TuneSettingsError(ValueError):
    """A tuner setting is invalid; the message names the parameter and the value."""


# ------------------------------------------------------------------------------ settings
@dataclass(frozen=True)
class TuneSettings:
    """Everything a tuning run needs (the tuner node's parameters, validated; no rclpy).

    Units: ``duration_s`` s of simulated time (0 keeps the scenario's), timeouts s of wall clock.
    """

    population: int = 4
    iterations: int = 3
    seeds: tuple[int, ...] = (0,)
    optimizer_seed: int = 0
    p_second_worst: float = 0.3
    greedy: bool = True
    classic: bool = False
    log_space: bool = False
    lipschitz: float = 1.0
    eta_lower: tuple[float, ...] = Bounds().lower
    eta_upper: tuple[float, ...] = Bounds().upper
    weights: dict[str, Any] = field(default_factory=lambda: ObjectiveWeights().as_dict())
    scenario: str = 'case1'
    duration_s: float = 0.0
    output_dir: str = 'results/tuner'
    fresh: bool = False
    evaluate_default: bool = True
    apply_best: bool = True
    plots: bool = False
    plant_node: str = 'plant'
    branch_nodes: tuple[str, ...] = ('tilt_dflc', 'wheel_dflc')
    reset_nodes: tuple[str, ...] = ('imu_filter', 'fusion')
    command_topic: str = 'wheel_torque_cmd'
    service_timeout_s: float = 2.0
    stall_timeout_s: float = 5.0
    startup_timeout_s: float = 30.0
    episode_timeout_s: float = 300.0

    def check(self) -> TuneSettings:
        """Validate every field (raises :class:`TuneSettingsError` naming it); returns self."""
        try:
            self.mjaya_config()
            self.bounds()
            self.objective_weights()
        except ValueError as exc:
            raise TuneSettingsError(str(exc)) from None
        if not self.seeds:
            msg = 'seeds: need at least one episode seed'
            raise TuneSettingsError(msg)
        for s in self.seeds:
            if isinstance(s, bool) or int(s) != s or s < 0:
                msg = f'seeds: every seed must be an integer >= 0, got {s!r}'
                raise TuneSettingsError(msg)
        if len(set(self.seeds)) != len(self.seeds):
            msg = f'seeds: duplicate seeds in {list(self.seeds)}'
            raise TuneSettingsError(msg)
        if self.optimizer_seed < 0:
            msg = f'optimizer_seed must be >= 0, got {self.optimizer_seed}'
            raise TuneSettingsError(msg)
        if not (math.isfinite(self.duration_s) and 0.0 <= self.duration_s <= 3600.0):
            msg = (f'duration_s must be in [0, 3600] s (0 keeps the scenario), '
                   f'got {self.duration_s}')
            raise TuneSettingsError(msg)
        for key in ('service_timeout_s', 'stall_timeout_s', 'startup_timeout_s',
                    'episode_timeout_s'):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0.0):
                msg = f'{key} must be finite and > 0 s, got {value}'
                raise TuneSettingsError(msg)
        if not self.output_dir:
            msg = 'output_dir must not be empty'
            raise TuneSettingsError(msg)
        if not self.scenario:
            msg = 'scenario must not be empty'
            raise TuneSettingsError(msg)
        if not self.branch_nodes or not self.plant_node:
            msg = 'plant_node and branch_nodes must name the graph nodes'
            raise TuneSettingsError(msg)
        self.load_scenario()
        return self

    def mjaya_config(self) -> MJayaConfig:
        """The MJaya settings."""
        return MJayaConfig(population=self.population, iterations=self.iterations,
                           p_second_worst=self.p_second_worst, greedy=self.greedy,
                           classic=self.classic, lipschitz=self.lipschitz,
                           log_space=self.log_space)

    def bounds(self) -> Bounds:
        """The box bounds (15a) of eta."""
        return Bounds(lower=tuple(float(v) for v in self.eta_lower),
                      upper=tuple(float(v) for v in self.eta_upper))

    def objective_weights(self) -> ObjectiveWeights:
        """The eq (15) weights."""
        w = dict(self.weights)
        unknown = sorted(set(w) - set(ObjectiveWeights().as_dict()))
        if unknown:
            msg = f'weights: unknown key(s) {unknown}'
            raise TuneSettingsError(msg)
        return ObjectiveWeights(**w)

    def load_scenario(self) -> Any:
        """The Scenario of every episode (file seed; the runner sets the episode seed)."""
        from balancebot_sim.scenario import load_scenario

        overrides = {'duration_s': float(self.duration_s)} if self.duration_s > 0.0 else None
        try:
            return load_scenario(self.scenario, overrides)
        except Exception as exc:
            msg = f'scenario {self.scenario!r}: {exc}'
            raise TuneSettingsError(msg) from None

    def run_config(self) -> dict[str, Any]:
        """The settings that define a run (a resumed run must match them exactly)."""
        return json.loads(json.dumps({
            'version': CHECKPOINT_VERSION, 'backend': 'graph', 'scenario': self.scenario,
            'duration_s': self.duration_s, 'seeds': list(self.seeds),
            'optimizer_seed': self.optimizer_seed, 'mjaya': dict(self.mjaya_config().__dict__),
            'bounds': {'lower': list(self.bounds().lower), 'upper': list(self.bounds().upper)},
            'weights': self.objective_weights().as_dict(),
        }))


# ----------------------------------------------------------------------- ROS-side runner
def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


class GraphEpisodeRunner:
    """Runs episodes through the live graph; a drop-in ``runner`` for the evaluation engine.

    ``node`` is a worker node the runner owns the callbacks of (clients, subscriptions) and
    ``executor`` the executor spinning only it (in the tuning thread; either kind).
    ``cancel`` (a threading.Event) aborts a wait with :class:`GraphCancelledError`.
    """

    def __init__(self, node: Any, executor: Any, settings: TuneSettings,
                 cancel: threading.Event | None = None,
                 log: Callable[[str], None] | None = None) -> None:
        """Create the clients and subscriptions (see class docstring)."""
        from geometry_msgs.msg import WrenchStamped
        from nav_msgs.msg import Odometry
        from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import String
        from std_srvs.srv import Trigger

        self.node = node
        self.executor = executor
        self.settings = settings
        self.cancel = cancel if cancel is not None else threading.Event()
        self.log = log if log is not None else (lambda text: None)
        plant = settings.plant_node
        self._set: dict[str, Any] = {}
        self._get: dict[str, Any] = {}
        self._describe: dict[str, Any] = {}
        self._reset: dict[str, Any] = {}
        #: Learning rates a branch declares read-only (held at 0, e.g. the wheel antecedents
        #: under the position loop): never set on that branch.
        self.frozen_eta: dict[str, set[str]] = {}
        for name in (plant, *settings.branch_nodes):
            self._set[name] = node.create_client(SetParameters, f'{name}/set_parameters')
            self._get[name] = node.create_client(GetParameters, f'{name}/get_parameters')
            self._describe[name] = node.create_client(DescribeParameters,
                                                      f'{name}/describe_parameters')
        for name in (*settings.branch_nodes, *settings.reset_nodes, plant):
            self._reset[name] = node.create_client(Trigger, f'{name}/reset')
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.truth: dict[int, tuple[float, float, float, float]] = {}
        self.command: dict[int, float] = {}
        self.applied: dict[int, float] = {}
        self.status: dict[str, Any] = {}
        self._last_progress = time.monotonic()
        self._truth_sub = node.create_subscription(Odometry, f'{plant}/ground_truth',
                                                   self._on_truth, reliable)
        self._applied_sub = None
        if settings.objective_weights().effort == 'applied':   # else one stream less to take
            self._applied_sub = node.create_subscription(
                WrenchStamped, f'{plant}/applied_torque', self._on_applied, reliable)
        self._command_sub = node.create_subscription(WrenchStamped, settings.command_topic,
                                                     self._on_command, reliable)
        node.create_subscription(String, f'{plant}/episode_status', self._on_status, latched)
        self.default_eta: dict[str, float] = {}
        self.branch_seed_writable = False
        self.branch_seed: int | None = None
        self.episodes = 0
        self.episode_seconds = 0.0
        self.retries = 0
        self.service_seconds = 0.0    # wall time spent in service rounds (all calls of a phase)
        self.service_rounds = 0

    # -- subscriptions --------------------------------------------------------------------------
    def _on_truth(self, msg: Any) -> None:
        from balancebot_sim.plant_node import odometry_state

        # Twist in base_link (nav_msgs/Odometry): odometry_state is the plant's exact inverse.
        self.truth[_stamp_ns(msg.header)] = odometry_state(msg)
        self._last_progress = time.monotonic()

    def _on_command(self, msg: Any) -> None:
        self.command[_stamp_ns(msg.header)] = float(msg.wrench.torque.y)
        self._last_progress = time.monotonic()

    def _on_applied(self, msg: Any) -> None:
        self.applied[_stamp_ns(msg.header)] = float(msg.wrench.torque.y)

    def _on_status(self, msg: Any) -> None:
        try:
            self.status = json.loads(msg.data)
        except ValueError:
            return
        self._last_progress = time.monotonic()

    # -- spinning and service calls -------------------------------------------------------------
    def _check_cancel(self) -> None:
        if self.cancel.is_set():
            msg = 'cancelled'
            raise GraphCancelledError(msg)

    def spin_until(self, done: Callable[[], bool], timeout_s: float) -> bool:
        """spin_once(0.05) until ``done()`` or the timeout (no spin_until_future_complete)."""
        return spin_until(self.executor, done, timeout_s, check=self._check_cancel)

    def missing_nodes(self) -> list[str]:
        """Graph nodes the tuner needs that are not in the ROS graph (node names)."""
        present = {name for name, _ns in self.node.get_node_names_and_namespaces()}
        needed = (self.settings.plant_node, *self.settings.branch_nodes,
                  *self.settings.reset_nodes)
        return [n for n in needed if n not in present]

    def _lost_or_timeout(self, what: str) -> GraphEvaluationError:
        missing = self.missing_nodes()
        if missing:
            return GraphNodeLostError(f'{what}: node(s) {missing} left the ROS graph')
        return GraphTimeoutError(what)

    def call_all(self, calls: Sequence[tuple[str, Any, Any]]) -> list[Any]:
        """Send every (label, client, request) at once, spin until all answered; responses."""
        timeout = self.settings.service_timeout_s
        for label, client, _req in calls:
            if not client.service_is_ready() and not self.spin_until(client.service_is_ready,
                                                                     timeout):
                raise self._lost_or_timeout(
                    f'service {client.srv_name} ({label}) not available within {timeout} s')
        t0 = time.perf_counter()
        futures = [(label, client, client.call_async(req)) for label, client, req in calls]
        try:
            ok = self.spin_until(lambda: all(f.done() for _l, _c, f in futures), timeout)
        except GraphCancelledError:
            for _l, client, fut in futures:
                client.remove_pending_request(fut)
            raise
        if not ok:
            late = [(label, client) for label, client, f in futures if not f.done()]
            for _l, client, fut in futures:
                if not fut.done():
                    client.remove_pending_request(fut)
            names = ', '.join(f'{c.srv_name} ({label})' for label, c in late)
            raise self._lost_or_timeout(f'no answer from {names} within {timeout} s')
        self.service_seconds += time.perf_counter() - t0
        self.service_rounds += 1
        return [f.result() for _l, _c, f in futures]

    # -- graph preparation ----------------------------------------------------------------------
    def _writable(self, branch: str, values: dict[str, Any]) -> dict[str, Any]:
        """``values`` without the learning rates ``branch`` holds read-only."""
        frozen = self.frozen_eta.get(branch, set())
        return {k: v for k, v in values.items() if k not in frozen}

    @staticmethod
    def _param_msgs(values: dict[str, Any]) -> list[Any]:
        from rclpy.parameter import Parameter

        return [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]

    def prepare(self) -> None:
        """Check the graph once: services up, branch scenario/seed, default eta, plant idle."""
        from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
        from rclpy.parameter import parameter_value_to_python

        st = self.settings
        # Every service up first; then a short settle: a client that has just discovered a
        # service can lose the first reply while the reply endpoints are still being matched
        # (seen here on freshly started graphs), so the read-only calls below are also resent.
        clients = [*self._set.values(), *self._get.values(), *self._describe.values(),
                   *self._reset.values()]
        if not self.spin_until(lambda: all(c.service_is_ready() for c in clients),
                               5.0 * st.service_timeout_s):
            missing = [c.srv_name for c in clients if not c.service_is_ready()]
            raise self._lost_or_timeout(f'services {missing} not available')
        # The streams J is computed from: a sample published before these matched is lost.
        subs = [self._truth_sub, self._command_sub]
        if self._applied_sub is not None:
            subs.append(self._applied_sub)
        if not self.spin_until(lambda: all(x.get_publisher_count() > 0 for x in subs),
                               st.startup_timeout_s):
            unmatched = [x.topic_name for x in subs if x.get_publisher_count() == 0]
            raise self._lost_or_timeout(
                f'no publisher matched {unmatched} within {st.startup_timeout_s} s')
        settle = time.monotonic() + 0.3
        self.spin_until(lambda: time.monotonic() > settle, 1.0)
        names = ['eta_w', 'eta_c', 'eta_sigma', 'scenario', 'seed']
        calls = [(f'{b} get', self._get[b], GetParameters.Request(names=names))
                 for b in st.branch_nodes]
        calls += [(f'{b} describe', self._describe[b],
                   DescribeParameters.Request(names=['seed', *ETA_NAMES]))
                  for b in st.branch_nodes]
        calls += [(f'{n} warm-up', self._set[n], SetParameters.Request(parameters=[]))
                  for n in (st.plant_node, *st.branch_nodes)]
        for attempt in range(3):
            try:
                responses = self.call_all(calls)
                break
            except GraphTimeoutError as exc:
                if attempt == 2:
                    raise
                self.log(f'graph check: {exc}; asking again')
        n = len(st.branch_nodes)
        scenario = st.load_scenario()
        seeds: set[int] = set()
        writable = []
        for b, resp, desc in zip(st.branch_nodes, responses[:n], responses[n:2 * n],
                                 strict=True):
            if len(resp.values) != len(names):
                msg = f'{b}: parameters {names} not all declared (is it a branch node?)'
                raise GraphEvaluationError(msg)
            vals = dict(zip(names, (parameter_value_to_python(v) for v in resp.values),
                            strict=True))
            if str(vals['scenario']) != st.scenario:
                msg = (f'{b} runs scenario {vals["scenario"]!r} (read-only) but the tuner '
                       f'parameter scenario is {st.scenario!r}: start the graph with the same '
                       'scenario or set the tuner scenario to it')
                raise GraphEvaluationError(msg)
            seed = int(vals['seed'])
            seeds.add(seed if seed >= 0 else int(scenario.seed))
            writable.append(bool(desc.descriptors) and not desc.descriptors[0].read_only)
            self.frozen_eta[b] = {d.name for d in desc.descriptors[1:] if d.read_only}
            if b == st.branch_nodes[0]:
                self.default_eta = {k: float(vals[k]) for k in ETA_NAMES}
        self.branch_seed_writable = all(writable)
        self.branch_seed = seeds.pop() if len(seeds) == 1 else None
        if not self.branch_seed_writable:
            wrong = [s for s in st.seeds if s != self.branch_seed]
            if wrong:
                msg = (f"seeds {list(st.seeds)}: the branch nodes' seed (eq 10 weight jitter) is "
                       f'read-only and fixed at {self.branch_seed}; an episode seed must equal '
                       f'it for J to match the offline objective. Set the tuner seeds to '
                       f'[{self.branch_seed}] or start the graph with seed:={st.seeds[0]}')
                raise GraphEvaluationError(msg)
        # Wait for a running episode (e.g. the plant's autostart) to end before resetting.
        self.spin_until(lambda: bool(self.status), min(2.0, st.service_timeout_s))
        if self.status.get('state') == 'running':
            self.log('waiting for the running episode of the plant to end before tuning')
            # A freshly started graph may not have answered sample 0 yet: node names appear
            # before their subscriptions match (measured ~3 s here), so until the first command
            # the allowance is startup_timeout_s instead of stall_timeout_s.
            if not self._wait_episode_end(int(self.status.get('episode', 0)),
                                          first_answer_s=st.startup_timeout_s):
                raise self._lost_or_timeout('the running plant episode did not end')
            # Joined mid-episode: the command answering its last sample marks the end. The plant
            # finished, so the graph answered every earlier sample; a worker subscription that
            # matched the fusion node late can miss this one: then a quiet graph (no sample, no
            # command for 0.5 s) is the end.
            last = round(float(self.status['t_s']) * 1e9)
            if not self.spin_until(lambda: last in self.command, st.stall_timeout_s):
                self._last_progress = time.monotonic()
                quiet = 0.5
                if not self.spin_until(
                        lambda: time.monotonic() - self._last_progress > quiet,
                        st.stall_timeout_s + quiet):
                    raise self._lost_or_timeout(
                        f'the graph kept publishing {st.stall_timeout_s} s after the running '
                        f'episode ended (t = {self.status["t_s"]} s)')
                self.log(f'no command seen for the last sample (t = {self.status["t_s"]} s) '
                         f'of the running episode; the graph is quiet, tuning starts')
            else:
                self.log('the running episode ended; tuning starts')

    # -- one episode ----------------------------------------------------------------------------
    def __call__(self, scenario: Any, controller: Any, seed: int | None = None,
                 controller_options: dict[str, Any] | None = None) -> SimpleNamespace:
        """One episode with the eta of ``controller_options`` (runner signature); retry once."""
        del controller
        eta = {k: float(v) for k, v in (controller_options or {}).items() if k in ETA_NAMES}
        eta = {**self.default_eta, **eta}
        seed = int(scenario.seed if seed is None else seed)
        for attempt in (1, 2):
            try:
                return self._episode(scenario, seed, eta)
            except GraphTimeoutError as exc:
                if attempt == 2:
                    msg = f'episode seed {seed} eta {eta} failed twice: {exc}'
                    raise GraphEvaluationError(msg) from None
                self.retries += 1
                self.log(f'evaluation failed ({exc}); retrying once')
        msg = 'unreachable'
        raise GraphEvaluationError(msg)

    def _wait_episode_end(self, episode: int, first_answer_s: float | None = None) -> bool:
        """Spin until ``episode`` ends; False past episode_timeout_s, raises on a stall.

        A stall is no new sample or command for stall_timeout_s; with ``first_answer_s`` the
        allowance is that long until the first command seen in this wait arrives.
        """
        st = self.settings
        end = time.monotonic() + st.episode_timeout_s
        commands_before = len(self.command)

        def done() -> bool:
            s = self.status
            if s.get('episode') == episode and s.get('state') in ('finished', 'fallen'):
                return True
            allowance = st.stall_timeout_s
            if first_answer_s is not None and len(self.command) == commands_before:
                allowance = max(allowance, first_answer_s)
            if time.monotonic() - self._last_progress > allowance:
                raise self._lost_or_timeout(
                    f'episode {episode} stalled: no sample for {allowance} s '
                    f'(last status {s.get("state")!r} at k = {s.get("k")})')
            return time.monotonic() > end

        self._last_progress = time.monotonic()
        return self.spin_until(done, st.episode_timeout_s + 1.0) and time.monotonic() <= end

    def _wait_quiet(self, status: dict[str, Any]) -> int:
        """Wait for the truth of every sample and the command answering the last one."""
        k_last = int(status['k'])
        st = self.settings

        def last_stamp() -> int | None:
            if len(self.truth) < k_last + 1:
                return None
            return sorted(self.truth)[k_last]

        needs_applied = self._applied_sub is not None

        def quiet() -> bool:
            stamp = last_stamp()
            if needs_applied and len(self.applied) < k_last:   # one per step: samples 0..k-1
                return False
            return stamp is not None and stamp in self.command

        if not self.spin_until(quiet, st.stall_timeout_s):
            raise self._lost_or_timeout(
                f'no command for the last sample k = {k_last} within {st.stall_timeout_s} s')
        for _ in range(3):  # drain what is still queued
            self.executor.spin_once(timeout_sec=0.0)
        return k_last

    def _episode(self, scenario: Any, seed: int, eta: dict[str, float]) -> SimpleNamespace:
        st = self.settings
        t0 = time.perf_counter()
        branch_values: dict[str, Any] = dict(eta)
        if self.branch_seed_writable:
            branch_values['seed'] = seed
        elif seed != self.branch_seed:
            msg = f'episode seed {seed} differs from the read-only branch seed {self.branch_seed}'
            raise GraphEvaluationError(msg)
        from rcl_interfaces.srv import SetParameters
        from std_srvs.srv import Trigger

        plant_values = {'scenario': st.scenario, 'seed': seed,
                        'duration_s': float(scenario.duration_s), 'initial_tilt_deg': math.nan}
        calls = [(f'{b} eta', self._set[b],
                  SetParameters.Request(parameters=self._param_msgs(self._writable(b,
                                                                                   branch_values))))
                 for b in st.branch_nodes]
        calls.append((f'{st.plant_node} scenario', self._set[st.plant_node],
                      SetParameters.Request(parameters=self._param_msgs(plant_values))))
        responses = self.call_all(calls)
        for (label, _c, req), resp in zip(calls, responses, strict=True):
            for p, r in zip(req.parameters, resp.results, strict=True):
                if not r.successful:
                    msg = f'{label}: parameter {p.name} rejected: {r.reason}'
                    raise GraphEvaluationError(msg)
        resets = [(f'{n} reset', self._reset[n], Trigger.Request())
                  for n in (*st.branch_nodes, *st.reset_nodes)]
        for (label, _c, _r), resp in zip(resets, self.call_all(resets), strict=True):
            if not resp.success:
                msg = f'{label}: {resp.message}'
                raise GraphEvaluationError(msg)
        self.truth.clear()
        self.command.clear()
        self.applied.clear()
        previous = int(self.status.get('episode', 0) or 0)
        (resp,) = self.call_all([(f'{st.plant_node} reset', self._reset[st.plant_node],
                                  Trigger.Request())])
        if not resp.success:
            msg = f'{st.plant_node} reset: {resp.message}'
            raise GraphEvaluationError(msg)
        episode = previous + 1
        with contextlib.suppress(IndexError, ValueError):   # 'episode N started'
            episode = int(resp.message.split()[1])
        if not self._wait_episode_end(episode):
            raise self._lost_or_timeout(
                f'episode {episode} did not end within {st.episode_timeout_s} s')
        status = dict(self.status)
        if (status.get('seed') != seed or status.get('steps') != scenario.steps
                or not math.isclose(float(status.get('duration_s') or 0.0),
                                    float(scenario.duration_s))):
            msg = (f'plant ran seed {status.get("seed")} steps {status.get("steps")}, expected '
                   f'seed {seed} steps {scenario.steps}: were the plant parameters changed '
                   'during the run?')
            raise GraphEvaluationError(msg)
        k_last = self._wait_quiet(status)
        traj = self._trajectory(scenario, seed, status, k_last)
        self.episodes += 1
        self.episode_seconds += time.perf_counter() - t0
        return traj

    def _trajectory(self, scenario: Any, seed: int, status: dict[str, Any],
                    k_last: int) -> SimpleNamespace:
        fallen = bool(status.get('fallen'))
        stamps = sorted(self.truth)[:k_last + 1]
        rows = k_last + 1 if fallen else k_last          # the offline runner's rows
        stamps = stamps[:rows]
        state = np.array([self.truth[s] for s in stamps], dtype=float).reshape(-1, 4)
        u_cmd = np.zeros(rows)
        u_app = np.zeros(rows)
        n_cmd = rows - 1 if fallen else rows             # no command is issued at a fall sample
        for i, s in enumerate(stamps[:n_cmd]):
            if s not in self.command:
                msg = f'episode seed {seed}: no command received for sample k = {i}'
                raise GraphTimeoutError(msg)
            u_cmd[i] = self.command[s]
            u_app[i] = self.applied.get(s, math.nan)
        ft = status.get('fall_time_s')
        return SimpleNamespace(
            scenario=dataclasses.replace(scenario, seed=seed), controller_name='graph',
            seed=seed, t_s=np.array(stamps, dtype=float) * 1e-9, state=state,
            torque_cmd_nm=u_cmd, torque_applied_nm=u_app, fallen=fallen,
            fall_time_s=None if ft is None else float(ft))

    # -- end of run -----------------------------------------------------------------------------
    def apply_eta(self, eta: dict[str, float]) -> None:
        """Set the learning rates on every branch node (the tuned result)."""
        from rcl_interfaces.srv import SetParameters

        calls = [(f'{b} eta', self._set[b],
                  SetParameters.Request(parameters=self._param_msgs(self._writable(b, eta))))
                 for b in self.settings.branch_nodes]
        for (label, _c, _r), resp in zip(calls, self.call_all(calls), strict=True):
            bad = [r.reason for r in resp.results if not r.successful]
            if bad:
                msg = f'{label}: rejected {bad}'
                raise GraphEvaluationError(msg)


# ---------------------------------------------------------------------------- the run
Runner = Callable[..., Any]
StatusCallback = Callable[[dict[str, Any]], None]


def run_tuning(settings: TuneSettings, runner: Runner | None, *, controller: str = 'graph',
               publish: StatusCallback | None = None,
               log: Callable[[str], None] | None = None,
               apply_eta: Callable[[dict[str, float]], None] | None = None) -> dict[str, Any]:
    """MJaya through ``runner`` (the offline loop, engine and objective), resumable.

    Writes into ``settings.output_dir``: ``checkpoint.json``, ``episodes.jsonl``,
    ``history.json``/``history.csv`` (as the offline ``tune``), ``best_eta.yaml`` (ROS 2
    parameters file for both branches) and ``summary.json``; returns the summary.
    ``publish(status)`` gets a progress dict after every episode and iteration. ``runner=None``
    runs the offline episode runner with the registry ``controller`` (the reference backend).
    """
    from balancebot_tuner.tune import plot_history, write_history, write_params_file

    say = log if log is not None else (lambda text: None)
    t_start = time.perf_counter()
    out = Path(settings.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    config = settings.mjaya_config()
    run_config = settings.run_config()
    ckpt_path = out / 'checkpoint.json'
    journal = EpisodeJournal(out / 'episodes.jsonl')
    if settings.fresh:
        ckpt_path.unlink(missing_ok=True)
        journal.path.unlink(missing_ok=True)
    optimizer = MJaya(settings.bounds(), config, np.random.default_rng(settings.optimizer_seed))
    elapsed_before, resumed = 0.0, False
    fingerprint = code_fingerprint()
    if ckpt_path.exists():
        ckpt = read_json(ckpt_path)
        if ckpt.get('config') != run_config:
            msg = (f'{ckpt_path}: checkpoint belongs to a run with different settings; use the '
                   'same parameters, another output_dir, or fresh:=true')
            raise CheckpointError(msg)
        require_same_code(ckpt, ckpt_path, fingerprint,
                          'set fresh:=true (tune_service --fresh) or another output_dir')
        optimizer.load_state_dict(ckpt['optimizer'])
        elapsed_before = float(ckpt.get('seconds', 0.0))
        resumed = True
        say(f'resuming from {ckpt_path}: iteration {optimizer.iteration}/{config.iterations}, '
            f'{optimizer.evaluations} evaluations done')
    cache = journal.load()
    scenario = settings.load_scenario()
    engine = EvaluationEngine([scenario], list(settings.seeds), controller=controller,
                              weights=settings.objective_weights(), workers=1, runner=runner,
                              cache=cache)
    progress: dict[str, Any] = {
        'state': 'running', 'iteration': optimizer.iteration, 'iterations': config.iterations,
        'population': config.population, 'evaluations': optimizer.evaluations,
        'best_j': None if optimizer.best_ever_eta is None else optimizer.best_ever_j,
        'best_eta': (None if optimizer.best_ever_eta is None
                     else dict(zip(ETA_NAMES, optimizer.best_ever_eta.tolist(), strict=True))),
        'j_default': None, 'episodes_run': 0, 'resumed': resumed,
        'output_dir': str(out), 'message': 'running'}
    episodes_run = 0

    def seconds() -> float:
        return elapsed_before + time.perf_counter() - t_start

    def emit(**changes: Any) -> None:
        progress.update(changes, seconds=seconds())
        if publish is not None:
            publish(dict(progress))

    def on_result(results: list[tuple[str, float]]) -> None:
        nonlocal episodes_run
        journal.append(results)
        episodes_run += len(results)
        emit(episodes_run=episodes_run)

    engine.on_result = on_result
    emit()
    j_default: float | None = None
    if settings.evaluate_default:
        j_default = engine.evaluate_default()
        say(f'default eta: J = {j_default:.6g}')
        emit(j_default=j_default)

    def checkpoint(opt: MJaya, record: IterationRecord) -> None:
        write_json_atomic(ckpt_path, {'config': run_config, 'optimizer': opt.state_dict(),
                                      'seconds': seconds(), 'j_default': j_default,
                                      'code_fingerprint': fingerprint})
        write_history(out, opt.history, {'config': run_config, 'j_default': j_default})
        best = dict(zip(ETA_NAMES, record.best_ever_eta, strict=True))
        say(f'iteration {record.iteration + 1}/{config.iterations}: best J = '
            f'{record.best_ever_j:.6g}, mean J = {record.mean_j:.6g}, best eta = '
            + ', '.join(f'{k}={v:.4g}' for k, v in best.items())
            + f', {opt.evaluations} evaluations')
        emit(iteration=opt.iteration, evaluations=opt.evaluations, best_j=record.best_ever_j,
             best_eta=best)

    while not optimizer.done:
        cand = optimizer.ask()
        record = optimizer.tell(engine.evaluate_batch(cand))
        checkpoint(optimizer, record)

    result = optimizer.result()
    eta_best = dict(zip(ETA_NAMES, result.best_eta.tolist(), strict=True))
    params_file = out / 'best_eta.yaml'
    header = [f'MJaya-tuned learning rates through the ROS graph: J_best = {result.best_j:.6g}'
              + ('' if j_default is None else f' (default eta: J = {j_default:.6g})')
              + f', {result.evaluations} evaluations',
              f'scenario {settings.scenario}, seeds {list(settings.seeds)}, '
              f'P={config.population}, K={config.iterations}, '
              f'optimizer seed {settings.optimizer_seed}']
    write_params_file(params_file, result.best_eta, header)
    write_history(out, optimizer.history, {'config': run_config, 'j_default': j_default})
    if settings.plots:
        plot_history(out, optimizer.history, j_default, f'graph, {settings.scenario}')
    applied = False
    if settings.apply_best and apply_eta is not None:
        apply_eta(eta_best)
        applied = True
        say('best eta applied to ' + ', '.join(settings.branch_nodes))
    total = seconds()
    summary = {
        'j_best': result.best_j, 'j_default': j_default, 'eta_best': eta_best,
        'evaluations': result.evaluations,
        'episodes': result.evaluations * len(settings.seeds),
        'episodes_run_this_process': episodes_run, 'resumed': resumed,
        'seconds': total, 'params_file': str(params_file), 'applied': applied,
        'episodes_per_s': (episodes_run / max(time.perf_counter() - t_start, 1e-9)
                           if episodes_run else None),   # None: resumed with nothing left
    }
    write_json_atomic(out / 'summary.json', summary)
    emit(state='finished', message=f'finished: J_best = {result.best_j:.6g}',
         iteration=optimizer.iteration, evaluations=result.evaluations, best_j=result.best_j,
         best_eta=eta_best, params_file=str(params_file), summary=summary)
    return summary
