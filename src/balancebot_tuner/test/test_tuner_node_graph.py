"""Tuner node through the real multi-process graph: a run, J == offline J, refuse, cancel, faults.

One graph (plant, imu_filter, tilt_dflc, wheel_dflc, fusion; one process each, lockstep, case1
shortened to 1 s = 100 steps so that the tier stays short on 2 cores) is shared by the tests of
this module; the tuner node runs in the test process with a client probe in one executor. Every
process spins rclpy's EventsExecutor (the default); the J-identity run is repeated on the old
SingleThreadedExecutor path (``BALANCEBOT_EXECUTOR=single`` for the graph processes, the test
executor and the tuner's worker) on a graph of its own.
"""

from __future__ import annotations

import json
import signal
import time
from contextlib import contextmanager

import numpy as np
import pytest
import rclpy
from balancebot_bringup.graph import GraphConfig, build_graph
from balancebot_bringup.runners import MultiProcessRunner, wait_for_nodes
from balancebot_bringup.testing import Probe, spin_until
from balancebot_node_helpers.node_main import EXECUTOR_ENV, EXECUTORS
from balancebot_tuner.graph_evaluation import TuneSettings, run_tuning
from balancebot_tuner.tuner_node import TunerNode

from balancebot_node_helpers import node_main

pytestmark = [pytest.mark.ros, pytest.mark.slow]

DURATION_S = 1.0
SEED = 0


@contextmanager
def running_graph(log_dir, scenario='case1', autostart=False, executor_kind=None,
                  **tuner_parameters):
    """Multi-process graph (plant autostart off by default) + in-process tuner node and probe.

    ``executor_kind`` (events/single; None: $BALANCEBOT_EXECUTOR) for the graph processes and
    the test executor; the tuner's worker takes $BALANCEBOT_EXECUTOR.
    """
    from balancebot_node_helpers.node_main import make_executor
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    config = GraphConfig(controller='dflc', scenario=scenario, seed=SEED, duration_s=DURATION_S,
                         overrides={'plant': {'autostart': autostart}})
    runner = MultiProcessRunner(build_graph(config), log_dir=log_dir, executor=executor_kind)
    ctx = Context()
    rclpy.init(context=ctx)
    executor = make_executor(ctx, executor_kind)
    probe = Probe(ctx, 'tuner_test_probe')
    executor.add_node(probe.node)
    values = {'duration_s': DURATION_S, 'seeds': [SEED], 'service_timeout_s': 2.0,
              'stall_timeout_s': 2.0, 'scenario': scenario, **tuner_parameters}
    tuner = TunerNode(context=ctx,
                      parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])
    executor.add_node(tuner)
    try:
        runner.start(wait_ready=lambda names: wait_for_nodes(probe.node, executor, names, 60.0,
                                                             runner.dead))
        names = [s.name for s in runner.specs]
        assert wait_for_nodes(probe.node, executor, names, 60.0, runner.dead), runner.dead()
        yield runner, ctx, executor, probe, tuner
    finally:
        tuner._cancel.set()
        tuner.wait(10.0)
        runner.stop()
        for node in list(executor.get_nodes()):
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=ctx)


@pytest.fixture(scope='module')
def graph(request, tmp_path_factory):
    """The shared graph on the EventsExecutor, or (indirect param ``single``) the old path.

    One instance at a time (pytest finishes a module fixture before building it with another
    param): two graphs with the same node names must never coexist.
    """
    kind = getattr(request, 'param', 'events')
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(EXECUTOR_ENV, kind)        # the in-process tuner's worker executor too
        with running_graph(tmp_path_factory.mktemp(f'graph_logs_{kind}'),
                           executor_kind=kind) as g:
            assert node_main.is_events_executor(g[2]) is (kind == 'events')
            yield g


def _call(executor, probe, name):
    from std_srvs.srv import Trigger

    return probe.call(executor, Trigger, f'tuner/{name}', Trigger.Request())


def _set(tuner, **values):
    from rclpy.parameter import Parameter

    results = tuner.set_parameters([Parameter(k, value=v) for k, v in values.items()])
    assert all(r.successful for r in results), [r.reason for r in results]


def _wait_state(executor, tuner, states, timeout_s):
    ok = spin_until(executor, lambda: tuner.status.get('state') in states, timeout_s)
    assert ok, tuner.status
    return tuner.status


def _branch_eta(executor, probe, node):
    from rcl_interfaces.srv import GetParameters

    resp = probe.call(executor, GetParameters, f'{node}/get_parameters',
                      GetParameters.Request(names=['eta_w', 'eta_c', 'eta_sigma']))
    return [v.double_value for v in resp.values]


def _in_effect(node, eta):
    """[eta_w, eta_c, eta_sigma] as ``node`` holds them (wheel: eta_c, eta_sigma read-only 0).

    The position loop holds the wheel antecedents' rates at 0 (docs/dflc.md).
    """
    return [eta[0], 0.0, 0.0] if node == 'wheel_dflc' else list(eta)


@pytest.mark.parametrize('graph', EXECUTORS, indirect=True)
def test_small_run_completes_and_matches_the_offline_objective(graph, tmp_path):
    runner, _ctx, executor, probe, tuner = graph
    # Generous timeouts here: on this shared 2-core machine a 2 s service or stall timeout can
    # fire under load, and this test counts retries (the fault tests use the short ones).
    _set(tuner, population=4, iterations=3, output_dir=str(tmp_path / 'graph'), fresh=True,
         service_timeout_s=20.0, stall_timeout_s=20.0)
    try:
        _small_run_matches_the_offline_objective(runner, executor, probe, tuner, tmp_path)
    finally:
        _set(tuner, service_timeout_s=2.0, stall_timeout_s=2.0)



def _small_run_matches_the_offline_objective(runner, executor, probe, tuner, tmp_path):
    statuses = []
    from balancebot_control.ros_conversions import latched_qos
    from std_msgs.msg import String

    probe.node.create_subscription(String, 'tuner/status',
                                   lambda m: statuses.append(json.loads(m.data)), latched_qos())
    resp = _call(executor, probe, 'tune')
    assert resp.success, resp.message
    status = _wait_state(executor, tuner, ('finished', 'failed', 'cancelled'), 180.0)
    assert status['state'] == 'finished', status['message']
    summary = tuner.last_summary
    assert summary['evaluations'] == 12 and summary['retries'] == 0
    spin_until(executor, lambda: statuses and statuses[-1]['state'] == 'finished', 5.0)
    assert statuses[-1]['state'] == 'finished'
    assert {s['iteration'] for s in statuses if 'iteration' in s} >= {1, 2, 3}

    # Same loop, engine and objective on the offline episode runner: same candidates, same J.
    offline = run_tuning(TuneSettings(population=4, iterations=3, seeds=(SEED,),
                                      duration_s=DURATION_S,
                                      output_dir=str(tmp_path / 'offline')).check(),
                         None, controller='dflc')
    hist = json.loads((tmp_path / 'graph' / 'history.json').read_text())['iterations']
    ref = json.loads((tmp_path / 'offline' / 'history.json').read_text())['iterations']
    for h, r in zip(hist, ref, strict=True):
        np.testing.assert_allclose(h['candidates'], r['candidates'], rtol=1e-12, atol=0.0)
        np.testing.assert_allclose(h['costs'], r['costs'], rtol=1e-12, atol=0.0)
    assert summary['j_best'] == pytest.approx(offline['j_best'], rel=1e-12)
    assert summary['j_default'] == pytest.approx(offline['j_default'], rel=1e-12)

    # Best eta applied to both branches and written as a parameters file.
    import yaml

    params = yaml.safe_load((tmp_path / 'graph' / 'best_eta.yaml').read_text())
    best = [summary['eta_best'][k] for k in ('eta_w', 'eta_c', 'eta_sigma')]
    for node in ('tilt_dflc', 'wheel_dflc'):
        assert _branch_eta(executor, probe, node) == _in_effect(node, best)
        assert list(params[node]['ros__parameters'].values()) == best
    assert runner.dead() == {}


def test_tune_while_running_is_refused_and_cancel_ends_the_run_which_then_resumes(graph,
                                                                                 tmp_path):
    _runner, _ctx, executor, probe, tuner = graph
    out = tmp_path / 'cancel'
    _set(tuner, population=4, iterations=3, output_dir=str(out), fresh=True, optimizer_seed=3)
    before = _branch_eta(executor, probe, 'tilt_dflc')
    assert _call(executor, probe, 'tune').success
    again = _call(executor, probe, 'tune')
    assert not again.success and 'already running' in again.message
    from rclpy.parameter import Parameter

    frozen = tuner.set_parameters([Parameter('population', value=5)])[0]
    assert not frozen.successful and 'in progress' in frozen.reason
    assert spin_until(executor, lambda: (tuner.status.get('evaluations') or 0) >= 4, 120.0)
    resp = _call(executor, probe, 'cancel')
    assert resp.success, resp.message
    t0 = time.monotonic()
    status = _wait_state(executor, tuner, ('cancelled', 'finished', 'failed'), 30.0)
    assert status['state'] == 'cancelled', status
    assert time.monotonic() - t0 < 30.0
    assert tuner.wait(5.0)
    assert not (out / 'summary.json').exists()
    for node in ('tilt_dflc', 'wheel_dflc'):   # learning rates of before the run restored
        assert _branch_eta(executor, probe, node) == _in_effect(node, before)
    # Restart with the same output folder: resumes from the checkpoint and finishes.
    _set(tuner, fresh=False)
    assert _call(executor, probe, 'tune').success
    status = _wait_state(executor, tuner, ('finished', 'failed', 'cancelled'), 180.0)
    assert status['state'] == 'finished', status['message']
    assert tuner.last_summary['resumed'] is True
    assert tuner.last_summary['evaluations'] == 12
    assert tuner.last_summary['episodes_run_this_process'] < 13


def test_several_seeds_score_the_offline_mean_over_the_seeds(graph, tmp_path):
    from balancebot_tuner.objective import episode_cost
    from rcl_interfaces.srv import DescribeParameters

    _runner, _ctx, executor, probe, tuner = graph
    desc = probe.call(executor, DescribeParameters, 'tilt_dflc/describe_parameters',
                      DescribeParameters.Request(names=['seed'])).descriptors[0]
    assert not desc.read_only  # the tuner sets the branch seed per episode (applied at ~/reset)
    _set(tuner, population=3, iterations=1, seeds=[SEED, SEED + 1],
         output_dir=str(tmp_path / 'seeds'), fresh=True)
    try:
        assert _call(executor, probe, 'tune').success
        status = _wait_state(executor, tuner, ('finished', 'failed', 'cancelled'), 120.0)
        assert tuner.wait(5.0)
    finally:
        _set(tuner, seeds=[SEED])
    assert status['state'] == 'finished', status['message']
    hist = json.loads((tmp_path / 'seeds' / 'history.json').read_text())['iterations']
    scenario = TuneSettings(duration_s=DURATION_S).load_scenario()
    offline = [np.mean([episode_cost(scenario, 'dflc', s, np.asarray(c))
                        for s in (SEED, SEED + 1)]) for c in hist[0]['candidates']]
    np.testing.assert_allclose(hist[0]['costs'], offline, rtol=1e-12, atol=0.0)


def test_a_node_that_disappears_stops_the_run_with_a_clear_status(graph, tmp_path):
    runner, _ctx, executor, probe, tuner = graph
    _set(tuner, population=4, iterations=50, output_dir=str(tmp_path / 'fault'), fresh=True)
    assert _call(executor, probe, 'tune').success
    assert spin_until(executor, lambda: (tuner.status.get('episodes_run') or 0) >= 2, 120.0)
    runner.signal_node('fusion', signal.SIGKILL)
    t0 = time.monotonic()
    status = _wait_state(executor, tuner, ('failed', 'finished', 'cancelled'), 60.0)
    assert status['state'] == 'failed'
    assert 'fusion' in status['message'] or 'stalled' in status['message'], status['message']
    assert time.monotonic() - t0 < 60.0
    assert tuner.wait(5.0)

