"""ROS 2 ``tuner`` node: Modified-Jaya tuning of eta_w, eta_c, eta_sigma through the running graph.

``~/tune`` (std_srvs/Trigger) starts a run in a background thread and answers at once (it refuses,
with the reason, while a run is in progress or when a parameter/graph check fails); ``~/cancel``
(std_srvs/Trigger) stops the run cleanly between two service calls (checkpoint kept: calling
``~/tune`` again with the same ``output_dir`` resumes; the branches get back the learning rates
they had before the run, also after a failure when they still answer). Progress goes to the
latched ``~/status`` (std_msgs/String, one JSON object: state idle|running|finished|cancelled|
failed, iteration, evaluations, best_j, best_eta, j_default, message, ...), to ``/diagnostics``
(the same status as key/values, 1 s and at every change: ERROR failed, WARN cancelled, else OK)
and to the log.

Each candidate is one lockstep episode per seed of the graph
(:class:`balancebot_tuner.graph_evaluation.GraphEpisodeRunner`), scored with eq (15) by the
offline objective; the optimizer is the offline MJaya core. At the end the best eta is set on the
branch nodes and written to ``<output_dir>/best_eta.yaml`` (``--params-file`` of both branches).

The run uses its own worker node (``<name>_worker``) and executor in the thread, so the services
of this node keep answering while episodes run. Both executors are the process's choice
(``BALANCEBOT_EXECUTOR``: ``events``, the default, or ``single``; see node_main).
"""

from __future__ import annotations

import json
import threading
import time
import traceback
from typing import Any

from balancebot_node_helpers.parameters import NumericParametersMixin
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import Trigger

from balancebot_node_helpers import diagnostics
from balancebot_tuner.graph_evaluation import (
    EFFORTS,
    GraphCancelledError,
    GraphEpisodeRunner,
    TuneSettings,
    TuneSettingsError,
    run_tuning,
)
from balancebot_tuner.mjaya import ETA_LOWER, ETA_UPPER
from balancebot_tuner.objective import ObjectiveWeights

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
WEIGHT_KEYS = ('q_theta', 'q_x', 'r_u', 'q_d', 'fall_x_m', 'fall_offset')


def _d(description: str, *, lo: float | None = None, hi: float | None = None,
       ilo: int | None = None, ihi: int | None = None, read_only: bool = False,
       ptype: int | None = None) -> ParameterDescriptor:
    desc = ParameterDescriptor(description=description, read_only=read_only)
    if ptype is not None:
        desc.type = ptype
    if lo is not None and hi is not None:
        desc.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi))]
    if ilo is not None and ihi is not None:
        desc.integer_range = [IntegerRange(from_value=int(ilo), to_value=int(ihi), step=1)]
    return desc


# name -> (default, descriptor)
def parameter_table() -> dict[str, tuple[Any, ParameterDescriptor]]:
    """Every tuner parameter with its default and documented descriptor (units, ranges)."""
    w = ObjectiveWeights()
    s = TuneSettings()
    t: dict[str, tuple[Any, ParameterDescriptor]] = {
        'population': (s.population, _d('MJaya population P (candidates per iteration).',
                                        ilo=3, ihi=1000)),
        'iterations': (s.iterations, _d('MJaya iterations K, including the initial population '
                                        '(P*K candidate evaluations).', ilo=1, ihi=100000)),
        'seeds': (list(s.seeds), _d('Episode seeds (plant noise and eq 10 jitter); J is the '
                                    'mean over them. Integers >= 0.',
                                    ptype=ParameterType.PARAMETER_INTEGER_ARRAY)),
        'optimizer_seed': (s.optimizer_seed, _d('Seed of the MJaya random generator.',
                                                ilo=0, ihi=2**31 - 1)),
        'p_second_worst': (s.p_second_worst, _d('Probability that the repulsion of eq (16) uses '
                                                'the second-worst candidate.', lo=0.0, hi=1.0)),
        'greedy': (s.greedy, _d("Rao's greedy rule: a candidate replaces its parent only if "
                                'better.')),
        'classic': (s.classic, _d('Classic Jaya (always repelled by the worst candidate).')),
        'log_space': (s.log_space, _d('Search log10(eta) instead of eta.')),
        'lipschitz': (s.lipschitz, _d('L_J of eq (23): every eta < 2 / L_J (1).',
                                      lo=1e-6, hi=1e6)),
        'eta_lower': (list(ETA_LOWER), _d('Lower bounds (15a) of [eta_w, eta_c, eta_sigma] (1).',
                                          ptype=ParameterType.PARAMETER_DOUBLE_ARRAY)),
        'eta_upper': (list(ETA_UPPER), _d('Upper bounds (15a) of [eta_w, eta_c, eta_sigma] (1).',
                                          ptype=ParameterType.PARAMETER_DOUBLE_ARRAY)),
        'weights.effort': (w.effort, _d("Effort term of eq (15): 'command' (fused command) or "
                                        "'applied' (after the actuator).")),
        'weights.disturbance_time_s': (-1.0, _d('Start of the q_d term, s of sim time; -1 uses '
                                                "the scenario's first disturbance.",
                                                lo=-1.0, hi=3600.0)),
        'scenario': (s.scenario, _d('Scenario name or YAML path; must be the scenario the graph '
                                    'nodes were started with.')),
        'duration_s': (s.duration_s, _d('Episode duration, s of sim time; 0 keeps the '
                                        "scenario's.", lo=0.0, hi=3600.0)),
        'output_dir': (s.output_dir, _d('Folder of checkpoint, episode journal, history, '
                                        'best_eta.yaml and summary.json; the same folder '
                                        'resumes a run.')),
        'fresh': (s.fresh, _d('Discard a checkpoint in output_dir instead of resuming.')),
        'evaluate_default': (s.evaluate_default, _d("Also evaluate the branches' learning "
                                                    'rates at the start (j_default).')),
        'apply_best': (s.apply_best, _d('Set the best eta on the branch nodes at the end.')),
        'plots': (s.plots, _d('Write convergence.png and eta_trajectory.png at the end.')),
        'plant_node': (s.plant_node, _d('Name of the plant node (~/reset, ground truth).',
                                        read_only=True)),
        'branch_nodes': (list(s.branch_nodes), _d('Branch nodes whose eta are tuned.',
                                                  read_only=True)),
        'reset_nodes': (list(s.reset_nodes), _d('Other nodes reset before every episode.',
                                                read_only=True)),
        'command_topic': (s.command_topic, _d('Fused wheel torque command topic.',
                                              read_only=True)),
        'service_timeout_s': (s.service_timeout_s, _d('Wall-clock timeout of one service call, '
                                                      's.', lo=0.01, hi=600.0)),
        'stall_timeout_s': (s.stall_timeout_s, _d('An episode without a new sample for this '
                                                  'long (wall clock) fails, s.',
                                                  lo=0.1, hi=600.0)),
        'startup_timeout_s': (s.startup_timeout_s, _d('Joining an episode already running '
                                                      '(plant autostart): wait this long for '
                                                      'its first command before it counts as '
                                                      'stalled, s.', lo=0.1, hi=600.0)),
        'episode_timeout_s': (s.episode_timeout_s, _d('Wall-clock limit of one episode, s.',
                                                      lo=1.0, hi=86400.0)),
    }
    for key in WEIGHT_KEYS:
        unit = {'q_theta': '1/rad', 'q_x': '1/m', 'r_u': '1/(N*m)', 'q_d': '1/rad',
                'fall_x_m': 'm', 'fall_offset': '1'}[key]
        what = {'fall_x_m': 'x error charged per sample lost to a fall',
                'fall_offset': 'fixed cost of a fall'}.get(key, 'weight of eq (15)')
        t[f'weights.{key}'] = (float(getattr(w, key)),
                               _d(f'{key}: {what} ({unit}), >= 0.', lo=0.0, hi=1e9))
    return t


def settings_from_values(values: dict[str, Any]) -> TuneSettings:
    """TuneSettings from parameter values (raises :class:`TuneSettingsError` naming the key)."""
    weights = {k: float(values[f'weights.{k}']) for k in WEIGHT_KEYS}
    effort = str(values['weights.effort'])
    if effort not in EFFORTS:
        msg = f'weights.effort must be one of {EFFORTS}, got {effort!r}'
        raise TuneSettingsError(msg)
    weights['effort'] = effort
    t_d = float(values['weights.disturbance_time_s'])
    weights['disturbance_time_s'] = None if t_d < 0.0 else t_d
    for key in ('eta_lower', 'eta_upper'):
        if len(values[key]) != 3:
            msg = f'{key} needs 3 values [eta_w, eta_c, eta_sigma], got {list(values[key])}'
            raise TuneSettingsError(msg)
    return TuneSettings(
        population=int(values['population']), iterations=int(values['iterations']),
        seeds=tuple(int(v) for v in values['seeds']),
        optimizer_seed=int(values['optimizer_seed']),
        p_second_worst=float(values['p_second_worst']), greedy=bool(values['greedy']),
        classic=bool(values['classic']), log_space=bool(values['log_space']),
        lipschitz=float(values['lipschitz']),
        eta_lower=tuple(float(v) for v in values['eta_lower']),
        eta_upper=tuple(float(v) for v in values['eta_upper']),
        weights=weights, scenario=str(values['scenario']),
        duration_s=float(values['duration_s']), output_dir=str(values['output_dir']),
        fresh=bool(values['fresh']), evaluate_default=bool(values['evaluate_default']),
        apply_best=bool(values['apply_best']), plots=bool(values['plots']),
        plant_node=str(values['plant_node']),
        branch_nodes=tuple(str(v) for v in values['branch_nodes']),
        reset_nodes=tuple(str(v) for v in values['reset_nodes']),
        command_topic=str(values['command_topic']),
        service_timeout_s=float(values['service_timeout_s']),
        stall_timeout_s=float(values['stall_timeout_s']),
        startup_timeout_s=float(values['startup_timeout_s']),
        episode_timeout_s=float(values['episode_timeout_s'])).check()


class TunerNode(NumericParametersMixin, Node):
    """MJaya tuner driving the live graph (see module docstring)."""

    def __init__(self, node_name: str = 'tuner', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self._table = parameter_table()
        for name, (default, desc) in self._table.items():
            self.declare_parameter(name, default, desc)
        settings_from_values(self._values())       # the start-up values must be valid
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._status_pub = self.create_publisher(String, '~/status', LATCHED)
        self._tune_srv = self.create_service(Trigger, '~/tune', self._on_tune)
        self._cancel_srv = self.create_service(Trigger, '~/cancel', self._on_cancel)
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._cancel = threading.Event()
        self._thread_done = True
        self.status: dict[str, Any] = {'state': 'idle', 'message': 'waiting for ~/tune'}
        self.last_summary: dict[str, Any] | None = None
        self.diagnostics = diagnostics.Diagnostics(self, 'tuning',
                                                   update=self.diagnostic_status)
        self._publish(self.status)

    # -- parameters -----------------------------------------------------------------------------
    def _values(self) -> dict[str, Any]:
        return {name: self.get_parameter(name).value for name in self._table}

    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        if self.running:
            return SetParametersResult(successful=False, reason=(
                'a tuning run is in progress: parameters are frozen until it ends '
                '(call ~/cancel first)'))
        values = self._values()
        values.update({p.name: p.value for p in params})
        try:
            settings_from_values(values)
        except (TuneSettingsError, ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    # -- status ---------------------------------------------------------------------------------
    @property
    def running(self) -> bool:
        """True while a tuning run is in progress (until its terminal status is published)."""
        return (self._thread is not None and self._thread.is_alive()
                and not self._thread_done)

    def _publish(self, status: dict[str, Any]) -> None:
        self.status = status
        self._status_pub.publish(String(data=json.dumps(status, allow_nan=False,
                                                         default=str)))
        self.diagnostics.publish_update()

    def diagnostic_status(self) -> tuple[str, str, dict[str, Any]]:
        """(level, message, values) of ``/diagnostics``: the status as key/values."""
        status = dict(self.status)
        state = str(status.get('state'))
        level = {'failed': diagnostics.ERROR, 'cancelled': diagnostics.WARN}.get(
            state, diagnostics.OK)
        return level, f'{state}: {status.get("message", "")}', status

    # -- services -------------------------------------------------------------------------------
    def _on_tune(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        del request
        with self._lock:
            if self.running:
                st = self.status
                response.success = False
                response.message = (
                    f'a tuning run is already running (iteration {st.get("iteration")}/'
                    f'{st.get("iterations")}, {st.get("evaluations")} evaluations); call '
                    '~/cancel to stop it')
                return response
            try:
                settings = settings_from_values(self._values())
            except (TuneSettingsError, ValueError) as exc:
                response.success = False
                response.message = f'invalid tuner parameters: {exc}'
                return response
            self._cancel.clear()
            self._thread_done = False
            self._publish({'state': 'running', 'message': 'starting', 'iteration': 0,
                           'iterations': settings.iterations, 'evaluations': 0,
                           'output_dir': settings.output_dir})
            self._thread = threading.Thread(target=self._run, args=(settings,),
                                            name='mjaya-tuning', daemon=True)
            self._thread.start()
        response.success = True
        response.message = (f'tuning started: P={settings.population}, '
                            f'K={settings.iterations}, seeds {list(settings.seeds)}, scenario '
                            f'{settings.scenario}, output {settings.output_dir}')
        self.get_logger().info(response.message)
        return response

    def _on_cancel(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        del request
        if not self.running:
            response.success = False
            response.message = 'no tuning run in progress'
            return response
        self._cancel.set()
        response.success = True
        response.message = 'cancel requested: the run stops at its next service call'
        return response

    def wait(self, timeout_s: float | None = None) -> bool:
        """Join the tuning thread (tests); True when no run is in progress afterwards."""
        if self._thread is not None:
            self._thread.join(timeout_s)
        return not self.running

    # -- the run (background thread) ------------------------------------------------------------
    def _run(self, settings: TuneSettings) -> None:
        from balancebot_node_helpers.node_main import make_executor

        logger = self.get_logger()
        # No global arguments: a process-wide `-r __node:=tuner` must not rename the worker too.
        worker = Node(f'{self.get_name()}_worker', namespace=self.get_namespace(),
                      context=self.context, use_global_arguments=False)
        executor = make_executor(self.context)
        executor.add_node(worker)
        t0 = time.perf_counter()
        last = dict(self.status)

        def publish(status: dict[str, Any]) -> None:
            last.clear()
            last.update(status)
            if status.get('state') == 'running':   # the terminal status is published below
                self._publish(status)

        final: dict[str, Any] = {}
        runner: GraphEpisodeRunner | None = None
        try:
            runner = GraphEpisodeRunner(worker, executor, settings, self._cancel,
                                        log=logger.warning)
            runner.prepare()
            summary = run_tuning(settings, runner, publish=publish, log=logger.info,
                                 apply_eta=runner.apply_eta)
            summary['episodes_per_s_graph'] = (runner.episodes / runner.episode_seconds
                                               if runner.episode_seconds > 0 else None)
            summary['retries'] = runner.retries
            summary['service_ms_per_round'] = (1e3 * runner.service_seconds
                                               / max(runner.service_rounds, 1))
            summary['service_s_per_episode'] = runner.service_seconds / max(runner.episodes, 1)
            summary['graph_s_per_episode'] = runner.episode_seconds / max(runner.episodes, 1)
            self.last_summary = summary
            final = {**last, 'summary': summary}
            logger.info(f'tuning finished: {json.dumps(summary)}')
        except GraphCancelledError:
            final = {**last, 'state': 'cancelled', 'seconds': time.perf_counter() - t0,
                     'message': 'cancelled by ~/cancel; call ~/tune with the same output_dir '
                                'to resume'}
            logger.info('tuning cancelled')
        except Exception as exc:
            final = {**last, 'state': 'failed', 'seconds': time.perf_counter() - t0,
                     'message': f'{type(exc).__name__}: {exc}'}
            logger.error(f'tuning failed: {exc}')
            logger.debug(traceback.format_exc())
        finally:
            if final.get('state') in ('cancelled', 'failed') and runner is not None:
                self._restore(runner)
            executor.remove_node(worker)
            worker.destroy_node()
            executor.shutdown(timeout_sec=1.0)
            # The terminal status goes out last, under the lock of ~/tune: once a client has
            # seen it, ~/tune accepts a new run.
            with self._lock:
                self._publish(final or {**last, 'state': 'failed', 'message': 'tuning aborted'})
                self._thread_done = True


    def _restore(self, runner: GraphEpisodeRunner) -> None:
        """Give the branches back the learning rates they had before the run (best effort)."""
        if not runner.default_eta:
            return
        self._cancel.clear()
        for attempt in (1, 2, 3):   # a cancelled episode may still be running: ask again
            try:
                runner.apply_eta(runner.default_eta)
            except Exception as exc:
                self.get_logger().warning(
                    f'could not restore the branch learning rates (attempt {attempt}): {exc}')
                continue
            self.get_logger().info(f'branch learning rates restored to {runner.default_eta}')
            return


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run balancebot_tuner tuner``: a running tuning is cancelled first."""
    from balancebot_node_helpers.node_main import run_node

    def stop_run(node: TunerNode) -> None:
        node._cancel.set()
        node.wait(5.0)

    run_node(TunerNode, args, before_destroy=stop_run)


if __name__ == '__main__':
    main()
