"""Recorder, report and the lockstep graph == core episode runner (one process, real rclpy)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import rclpy  # a hard requirement: a missing rclpy fails, never skips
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
    from balancebot_control.ros_conversions import command_qos, latched_qos
    from balancebot_sim.plant_node import TRUTH_QOS, odometry_state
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
        state = np.array([odometry_state(m) for m in ep2])
        c0 = [i for i, m in enumerate(cmds) if stamp_ns(m.header) == 0][-1]
        assert c0 >= n_cmd
        u = {stamp_ns(m.header): m.wrench.torque.y for m in cmds[c0:]}
        graph.stop()
    core = run_episode(load_scenario('case1', {'duration_s': 0.5}), 'dflc', seed=5)
    assert [stamp_ns(m.header) for m in ep2][:3] == [0, 10_000_000, 20_000_000]
    np.testing.assert_array_equal(state[:len(core)], core.state)
    np.testing.assert_array_equal([u[k * 10_000_000] for k in range(len(core))],
                                  core.torque_cmd_nm)


class _Talker:
    """Publishers in namespace /bot on a private context, spun in a thread (for the CLIs)."""

    def __init__(self):
        import threading

        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import Imu
        from std_msgs.msg import Int32

        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = Node('talker', namespace='/bot', context=self.ctx)
        self.imu = self.node.create_publisher(Imu, 'imu/data_raw', qos_profile_sensor_data)
        self.counter = self.node.create_publisher(Int32, 'counter', 10)
        self.k = 0
        self.node.create_timer(0.02, self._tick)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _tick(self):
        from sensor_msgs.msg import Imu
        from std_msgs.msg import Int32

        self.k += 1
        msg = Imu()
        msg.header.stamp.sec, msg.header.stamp.nanosec = self.k, 0
        self.imu.publish(msg)
        self.counter.publish(Int32(data=self.k))

    def _spin(self):
        while not self.stop.is_set():
            self.ex.spin_once(timeout_sec=0.02)

    def close(self):
        self.stop.set()
        self.thread.join()
        self.ex.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def test_record_cli_output_option_namespace_and_discovered_types(tmp_path, capsys):
    from balancebot_bringup.recorder import main

    talker = _Talker()
    try:
        named = tmp_path / 'named'
        # ros2 bag record style: topics positional, -o, --ros-args applied to the recorder node
        # (relative names resolve in /bot); std_msgs/Int32 is in no table: typed by discovery.
        assert main(['imu/data_raw', 'counter', '-o', str(named), '--duration', '2.5',
                     '--ros-args', '-r', '__ns:=/bot']) == 0
        everything = tmp_path / 'all'
        assert main(['-a', '-o', str(everything), '--duration', '2.5']) == 0
    finally:
        talker.close()
    topics = bag_summary(named)['topics']
    assert sorted(topics) == ['/bot/counter', '/bot/imu/data_raw']
    assert topics['/bot/counter']['type'] == 'std_msgs/msg/Int32'
    assert topics['/bot/counter']['count'] > 10 and topics['/bot/imu/data_raw']['count'] > 10
    imu = read_bag(named, ['/bot/imu/data_raw'])['/bot/imu/data_raw']
    assert all(t == m.header.stamp.sec * 10**9 for t, m in imu)  # bag time = header stamp
    topics = bag_summary(everything)['topics']
    assert {'/bot/counter', '/bot/imu/data_raw'} <= set(topics)
    assert topics['/bot/counter']['count'] > 10
    # An existing output folder is one clear line and exit code 2.
    assert main(['-o', str(named), '--duration', '0.1']) == 2
    assert 'already exists' in capsys.readouterr().err


def test_play_cli_republishes_with_the_recorded_stamps(tmp_path):
    """The play CLI (--clock, --rate) -> a recorder: the same stamps come back, same names."""
    import threading
    import time

    from balancebot_bringup.play import main as play
    from balancebot_bringup.recorder import BagRecorder
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    bag = tmp_path / 'bag'
    run_graph(GraphConfig(controller='lqr', duration_s=0.3), runner='one', bag=bag,
              timeout_s=60.0)
    ctx = Context()
    rclpy.init(context=ctx)
    rec = BagRecorder(tmp_path / 'copy', ['imu/data_raw', 'joint_states', '/clock'],
                      context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(rec.node)
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            ex.spin_once(timeout_sec=0.02)

    thread = threading.Thread(target=spin)
    thread.start()
    try:
        assert play([str(bag), '--topics', 'imu/data_raw', 'joint_states', '--clock',
                     '--rate', '2', '--delay', '5']) == 0
        time.sleep(0.5)
    finally:
        stop.set()
        thread.join()
        rec.close()
        ex.shutdown(timeout_sec=1.0)
        rec.node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    want = read_bag(bag, ['imu/data_raw'])['/imu/data_raw']
    got = read_bag(tmp_path / 'copy', ['imu/data_raw', '/clock'])
    assert sorted({t for t, _ in got['/imu/data_raw']}) == sorted({t for t, _ in want})
    assert {t for t, _ in got['/clock']} == {t for t, _ in want}


def test_play_cli_errors_are_one_line_and_exit_code_2(tmp_path, capsys):
    from balancebot_bringup.play import main as play

    assert play([str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count('\n') == 0 and 'not a rosbag2' in err
    assert play([str(tmp_path), '--rate', '-1']) == 2
