"""Recorder, report and the lockstep graph == core episode runner (one process, real rclpy)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import rclpy  # noqa: F401  (a hard requirement: a missing rclpy fails, never skips)
from balancebot_bringup.graph import GraphConfig
from balancebot_bringup.recorder import (
    RecorderError,
    bag_summary,
    cdr_stamp_ns,
    read_bag,
)
from balancebot_bringup.report import ReportError, trajectory_from_bag
from balancebot_bringup.runners import run_graph

pytestmark = pytest.mark.ros


def _core(traj, controller):
    from balancebot_tuner.episode import run_episode

    return run_episode(traj.scenario, controller, seed=int(traj.scenario.seed))


@pytest.mark.parametrize('seed', [0, 3])
@pytest.mark.parametrize('controller', ['lqr', 'dflc'])
def test_lockstep_graph_reproduces_the_core_runner(tmp_path, controller, seed):
    bag = tmp_path / 'bag'
    result = run_graph(GraphConfig(controller=controller, seed=seed, duration_s=1.5),
                       runner='one', bag=bag, timeout_s=120.0)
    assert result['status']['state'] == 'finished'
    traj = trajectory_from_bag(bag)
    assert traj.scenario.seed == seed and traj.scenario.duration_s == 1.5
    core = _core(traj, controller)
    assert len(traj) == len(core) == 150
    # Bit for bit: every float crosses the graph exactly (stamps on the sample grid, the tilt in
    # an exactly decodable quaternion), so nothing but identical arithmetic remains.
    np.testing.assert_array_equal(traj.torque_cmd_nm, core.torque_cmd_nm)
    np.testing.assert_array_equal(traj.torque_applied_nm, core.torque_applied_nm)
    np.testing.assert_array_equal(traj.state, core.state)
    np.testing.assert_array_equal(traj.estimate, core.estimate)


def test_lockstep_graph_on_the_events_executor_is_exact_too(tmp_path):
    bag = tmp_path / 'bag'
    run_graph(GraphConfig(controller='dflc', seed=1, duration_s=1.0), runner='one',
              executor='events', bag=bag, timeout_s=120.0)
    traj = trajectory_from_bag(bag)
    core = _core(traj, 'dflc')
    np.testing.assert_array_equal(traj.torque_cmd_nm, core.torque_cmd_nm)
    np.testing.assert_array_equal(traj.state, core.state)


def test_recorded_bag_reads_back_with_rosbags(tmp_path):
    bag = tmp_path / 'bag'
    run_graph(GraphConfig(controller='dflc', duration_s=0.5), runner='one', bag=bag,
              timeout_s=60.0)
    info = bag_summary(bag)
    assert info['storage'] == 'mcap'
    topics = info['topics']
    assert topics['/plant/ground_truth']['count'] == 51  # samples 0..50
    assert topics['/wheel_torque_cmd']['count'] >= 50
    assert topics['/u_theta']['type'] == 'geometry_msgs/msg/WrenchStamped'
    msgs = read_bag(bag, ['plant/episode_status', 'imu/data_raw'])
    last = json.loads(msgs['/plant/episode_status'][-1][1].data)
    assert last['state'] == 'finished' and last['k'] == 50
    raw = msgs['/imu/data_raw']
    assert raw[0][1].header.frame_id == 'imu_link'
    # Bag time = sample time (a sample the plant re-sent after a host pause repeats its stamp).
    assert sorted({t for t, _ in raw})[:3] == [0, 10_000_000, 20_000_000]
    assert all(t == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for t, m in raw)
    # Message definitions are stored with each connection (needed by ros2 bag play/info).
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        for conn in reader.connections:
            assert conn.ext.offered_qos_profiles, conn.topic
            assert conn.msgdef.data and conn.digest.startswith('RIHS01_'), conn.topic


def test_report_cli_writes_metrics_and_figures(tmp_path):
    from balancebot_bringup.report import main

    bag = tmp_path / 'bag'
    run_graph(GraphConfig(controller='lqr', duration_s=0.5), runner='one', bag=bag,
              timeout_s=60.0)
    out = tmp_path / 'report'
    assert main([str(bag), '--out', str(out)]) == 0
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['bag']['metrics']['fell'] is False
    assert (out / 'report.md').read_text().count('.png') == 3
    assert (out / 'bag_tilt.png').stat().st_size > 0


def test_recorder_and_report_errors_name_the_problem(tmp_path):
    with pytest.raises(RecorderError, match='not a rosbag2'):
        read_bag(tmp_path)
    assert cdr_stamp_ns(b'\x00\x01\x00\x00' + (5).to_bytes(4, 'little')
                        + (7).to_bytes(4, 'little')) == 5_000_000_007
    assert cdr_stamp_ns(b'\x00\x00') is None
    # A valid bag without ground truth: the report says which topic is missing.
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    string = store.types['std_msgs/msg/String']
    status = json.dumps({'scenario_source': 'case1', 'seed': 0, 'state': 'finished'})
    with Writer(tmp_path / 'empty', version=9) as writer:
        conn = writer.add_connection('/plant/episode_status', 'std_msgs/msg/String',
                                     typestore=store)
        writer.write(conn, 0, store.serialize_cdr(string(data=status), string.__msgtype__))
    with pytest.raises(ReportError, match='ground_truth'):
        trajectory_from_bag(tmp_path / 'empty')


def test_second_episode_after_resets_reproduces_the_core_runner():
    """The tuner's loop: reset branches + plant (new seed) -> the next episode is exact again."""
    from balancebot_bringup.graph import build_graph
    from balancebot_bringup.runners import OneProcessRunner
    from balancebot_bringup.testing import Probe, ros_context, spin_until, stamp_ns
    from balancebot_control.ros_conversions import command_qos, latched_qos, quaternion_to_pitch
    from balancebot_sim.plant_node import TRUTH_QOS
    from balancebot_sim.scenario import load_scenario
    from balancebot_tuner.episode import run_episode
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.parameter import Parameter
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    specs = build_graph(GraphConfig(controller='dflc', duration_s=0.5))
    with ros_context() as (ctx, ex):
        probe = Probe(ctx)
        status = probe.listen(String, 'plant/episode_status', latched_qos())
        truth = probe.listen(Odometry, 'plant/ground_truth', TRUTH_QOS)
        cmds = probe.listen(WrenchStamped, 'wheel_torque_cmd', command_qos())
        ex.add_node(probe.node)
        graph = OneProcessRunner(specs).start(ctx, ex)

        def finished(episode):
            return bool(status) and json.loads(status[-1].data)['episode'] == episode \
                and json.loads(status[-1].data)['state'] == 'finished'

        assert spin_until(ex, lambda: finished(1), 60.0)
        for name in ('plant', 'tilt_dflc', 'wheel_dflc'):
            assert graph.nodes[name].set_parameters([Parameter('seed', value=5)])[0].successful
        n_truth = len(truth)
        n_cmd = len(cmds)
        for name in ('tilt_dflc', 'wheel_dflc', 'fusion', 'plant'):
            assert probe.call(ex, Trigger, f'{name}/reset', Trigger.Request()).success
        assert spin_until(ex, lambda: finished(2), 60.0)
        starts = [i for i, m in enumerate(truth) if stamp_ns(m.header) == 0]
        assert len(starts) == 2 and starts[1] >= n_truth - 1
        ep2 = truth[starts[1]:]
        state = np.array([(m.pose.pose.position.x, m.twist.twist.linear.x,
                           quaternion_to_pitch(m.pose.pose.orientation.x,
                                               m.pose.pose.orientation.y,
                                               m.pose.pose.orientation.z,
                                               m.pose.pose.orientation.w),
                           m.twist.twist.angular.y) for m in ep2])
        c0 = [i for i, m in enumerate(cmds) if stamp_ns(m.header) == 0][-1]
        assert c0 >= n_cmd
        u = {stamp_ns(m.header): m.wrench.torque.y for m in cmds[c0:]}
        graph.stop()
    core = run_episode(load_scenario('case1', {'duration_s': 0.5}), 'dflc', seed=5)
    assert [stamp_ns(m.header) for m in ep2][:3] == [0, 10_000_000, 20_000_000]
    np.testing.assert_array_equal(state[:len(core)], core.state)
    np.testing.assert_array_equal([u[k * 10_000_000] for k in range(len(core))],
                                  core.torque_cmd_nm)
