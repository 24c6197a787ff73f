"""End-to-end tests across processes: every node its own process from install/ (real DDS)."""

from __future__ import annotations

import json
import signal

import numpy as np
import pytest
import rclpy  # noqa: F401  (a hard requirement: a missing rclpy fails, never skips)
from balancebot_bringup.graph import GraphConfig, build_graph
from balancebot_bringup.runners import MultiProcessRunner, RunnerError, run_graph
from balancebot_node_helpers.node_main import EXECUTORS

pytestmark = pytest.mark.ros


@pytest.mark.slow
@pytest.mark.parametrize('executor', EXECUTORS)
def test_graph_multiprocess_lockstep_balances_case1_exactly_like_the_core(tmp_path, executor):
    """Every node process (and the runner) on ``executor``: the core's trajectory, bit for bit."""
    from balancebot_bringup.report import trajectory_from_bag
    from balancebot_tuner.episode import run_episode
    from balancebot_tuner.metrics import episode_metrics

    bag = tmp_path / 'case1'
    result = run_graph(GraphConfig(controller='dflc', scenario='case1'), runner='multi',
                       executor=executor, bag=bag, timeout_s=240.0, log_dir=tmp_path / 'logs')
    assert result['status']['state'] == 'finished', result
    assert result['executor'] == executor
    assert all(code == 0 for code in result['returncodes'].values()), result['returncodes']
    traj = trajectory_from_bag(bag)
    assert not traj.fallen and len(traj) == traj.scenario.steps
    assert np.max(np.abs(np.degrees(traj.state[-100:, 2]))) < 10.0
    metrics = episode_metrics(traj)
    assert not metrics['fell']
    core = run_episode(traj.scenario, 'dflc', seed=traj.scenario.seed)
    np.testing.assert_array_equal(traj.torque_cmd_nm, core.torque_cmd_nm)
    np.testing.assert_array_equal(traj.state, core.state)


def _wait(runner, probe_ex, done, timeout_s):
    from balancebot_bringup.testing import spin_until

    return spin_until(probe_ex, lambda: done() or bool(runner.dead()), timeout_s) and done()


@pytest.mark.slow
def test_graph_killing_the_fusion_process_leaves_no_torque_applied(tmp_path):
    from balancebot_bringup.testing import Probe, ros_context, spin_for, spin_until
    from balancebot_control.ros_conversions import command_qos, latched_qos, stamp_key
    from balancebot_sim.plant_node import TRUTH_QOS
    from balancebot_sim.scenario import load_scenario
    from geometry_msgs.msg import WrenchStamped
    from std_msgs.msg import String

    specs = build_graph(GraphConfig(controller='dflc', mode='realtime', duration_s=60.0,
                                    initial_tilt_deg=4.0))
    with ros_context() as (ctx, ex):
        probe = Probe(ctx)
        applied = probe.listen(WrenchStamped, 'plant/applied_torque', TRUTH_QOS)
        commands = probe.listen(WrenchStamped, 'wheel_torque_cmd', command_qos())
        status = probe.listen(String, 'plant/episode_status', latched_qos())
        ex.add_node(probe.node)
        runner = MultiProcessRunner(specs, log_dir=tmp_path / 'logs')
        with runner:
            # Before the kill: the plant applies fusion's torque and the probe hears fusion
            # (its subscription may match fusion's publisher after the plant's).
            assert _wait(runner, ex, lambda: sum(m.wrench.torque.y != 0.0 for m in applied)
                         > 20 and len(commands) > 5, 120.0), {
                             n: runner.log(n)[-500:] for n in runner.procs}
            n_kill = len(applied)
            runner.signal_node('fusion', signal.SIGKILL)
            # Without torque the upright robot falls (unstable open loop): the episode ends with
            # a 'fallen' status that carries the command timeouts counted since the kill.
            assert spin_until(ex, lambda: bool(status) and json.loads(
                status[-1].data)['state'] == 'fallen', 30.0), (n_kill, len(applied))
            spin_for(ex, 0.3)
            dead = runner.dead()
            # The post-kill window starts from the LAST command fusion ever sent (its stamp is
            # the sample it answered), not from what the probe had received at the kill (under
            # load the probe lags the plant): skip 25 samples (0.25 s, 5 x the plant's 0.05 s
            # command timeout) after it; every later sample must be stepped at zero torque.
            assert commands, 'fusion never commanded'
            last_ns = max(stamp_key(m.header) for m in commands)
            ts_ns = round(load_scenario('case1').sample_time_s * 1e9)
            tail = [m.wrench.torque.y for m in applied
                    if stamp_key(m.header) > last_ns + 25 * ts_ns]
        assert dead == {'fusion': -signal.SIGKILL}
        assert len(tail) >= 5
        assert tail == [0.0] * len(tail)
        assert json.loads(status[-1].data)['command_timeouts'] > 0
    codes = runner.returncodes
    assert all(codes[n] == 0 for n in codes if n != 'fusion'), codes


def test_graph_runner_reports_a_node_that_dies(tmp_path):
    config = GraphConfig(controller='lqr', duration_s=1.0,
                         overrides={'classical': {'controller': 'mpc'}})
    with pytest.raises(RunnerError, match='classical') as info:
        run_graph(config, runner='multi', timeout_s=120.0, log_dir=tmp_path)
    assert 'controller must be one of' in str(info.value)


# The real-time episode (outcome and latency depend on the wall clock and the machine load) is
# measured in bench/graph.py (realtime_multi / realtime_one, both executors), never asserted
# here; the real-time mode itself is covered above (the fusion kill) and in the node tests.
