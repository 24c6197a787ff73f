"""Bag workflows: record, replay into the controllers-only graph, get the same commands back.

A lockstep run is recorded; its sensor topics are replayed with the pip-only player into the
graph of source none (no plant, use_sim_time, /clock from the bag).
"""

from __future__ import annotations

import numpy as np
import pytest
import rclpy  # noqa: F401  (a hard requirement: a missing rclpy fails, never skips)
from balancebot_bringup.graph import (
    GraphConfig,
    GraphError,
    bag_play_command,
    build_graph,
    recorded_topics,
)
from balancebot_bringup.play import BagPlayer, PlayError
from balancebot_bringup.recorder import read_bag
from balancebot_bringup.runners import OneProcessRunner, run_graph
from balancebot_bringup.testing import Probe, ros_context, stamp_ns
from balancebot_control.ros_conversions import command_qos, make_wrench
from geometry_msgs.msg import WrenchStamped

pytestmark = pytest.mark.ros

SENSORS = ['imu/data_raw', 'joint_states']


def _record(tmp_path, controller, seed, duration_s=1.0):
    bag = tmp_path / 'bag'
    result = run_graph(GraphConfig(controller=controller, seed=seed, duration_s=duration_s),
                       runner='one', bag=bag, timeout_s=120.0)
    assert result['status']['state'] == 'finished'
    recorded = {stamp_ns(m.header): m.wrench.torque.y
                for _t, m in read_bag(bag, ['wheel_torque_cmd'])['/wheel_torque_cmd']}
    return bag, recorded


def _replay(bag, config, **play):
    """Controllers-only graph + player in one executor; returns stamp -> replayed command."""
    specs = build_graph(config)
    assert {s.name for s in specs}.isdisjoint({'plant', 'serial_bridge'})
    assert all(s.parameters['use_sim_time'] is True for s in specs)
    with ros_context() as (ctx, ex):
        probe = Probe(ctx)
        cmds = probe.listen(WrenchStamped, 'wheel_torque_cmd', command_qos())
        ex.add_node(probe.node)
        graph = OneProcessRunner(specs).start(ctx, ex)
        player = BagPlayer(bag, SENSORS, context=ctx, clock=True, **play)
        ex.add_node(player.node)

        def spin(timeout_s):
            ex.spin_once(timeout_sec=timeout_s)

        assert player.wait_for_subscribers(spin, 10.0)
        counts = player.play(spin, answer_timeout_s=5.0)
        end = 0
        while end < 20:   # drain the last answers
            spin(0.02)
            end += 1
        timeouts = player.timeouts
        ex.remove_node(player.node)
        player.close()
        graph.stop()
        replayed = {}
        for m in cmds:
            replayed.setdefault(stamp_ns(m.header), m.wrench.torque.y)
    assert counts == {'/imu/data_raw': counts['/imu/data_raw'],
                      '/joint_states': counts['/joint_states']}
    assert timeouts == 0
    return replayed


@pytest.mark.parametrize('controller', ['dflc', 'lqr'])
def test_replayed_sensor_topics_give_the_recorded_commands_bit_for_bit(tmp_path, controller):
    bag, recorded = _record(tmp_path, controller, seed=2)
    assert len(recorded) == 101  # samples 0..100 (the graph answers the last one too)
    # The recording's stamps lie on the k*Ts grid: with the same grid the filter's dt is the
    # same float and nothing but identical arithmetic remains.
    config = GraphConfig(source='none', controller=controller, seed=2,
                         overrides={'imu_filter': {'sample_grid_s': 0.01},
                                    'classical': {'sample_grid_s': 0.01}})
    replayed = _replay(bag, config, lockstep='wheel_torque_cmd')
    assert sorted(replayed) == sorted(recorded)
    keys = sorted(recorded)
    np.testing.assert_array_equal([replayed[k] for k in keys], [recorded[k] for k in keys])


def test_replay_with_stamps_as_they_are_matches_within_the_stamp_rounding(tmp_path):
    """The default controllers-only graph (no sample grid: a robot bag has none).

    dt then comes from the integer-ns stamps (round(k*Ts*1e9) * 1e-9) instead of the float k*Ts:
    the two differ in the last bits, and without the plant in the loop that difference cannot grow
    through the dynamics, only pass through the Kalman step and the online adaptation. Measured
    (1 s runs, dflc seeds 4 and 7, lqr seed 4): largest difference 1.8e-15 N*m (a few ulps of
    commands up to 1.8 N*m). The tolerance 1e-12 N*m is 500x that and still 1e-12 of the
    commands' size: any real change in the replay (a lost or reordered sample, another seed,
    another learning rate) moves the commands by orders of magnitude more.
    """
    bag, recorded = _record(tmp_path, 'dflc', seed=4)
    replayed = _replay(bag, GraphConfig(source='none', controller='dflc', seed=4,
                                        mode='realtime'), lockstep='wheel_torque_cmd')
    keys = sorted(recorded)
    assert sorted(replayed) == keys
    got = np.array([replayed[k] for k in keys])
    want = np.array([recorded[k] for k in keys])
    assert np.max(np.abs(want)) > 1e-3
    np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-12)


def test_controllers_only_graph_description():
    specs = {s.name: s for s in build_graph(GraphConfig(source='none', controller='dflc',
                                                        mode='realtime'))}
    assert sorted(specs) == ['fusion', 'imu_filter', 'tilt_dflc', 'wheel_dflc']
    # The stale-age check stays on (0.2 s in real time), measured against the replayed /clock.
    assert specs['imu_filter'].parameters['max_age_s'] == pytest.approx(0.2)
    assert specs['imu_filter'].parameters['sample_grid_s'] == 0.0
    assert recorded_topics(GraphConfig(source='none')) == [
        'imu/data_raw', 'imu/data', 'joint_states', 'u_theta', 'u_x', 'wheel_torque_cmd']
    with pytest.raises(GraphError, match='source must be one of'):
        GraphConfig(source='bag').check()
    # launch play:=<bag> (full ROS 2): the sensor streams with --clock, only without a plant.
    assert bag_play_command('b', GraphConfig(source='none')) == [
        'ros2', 'bag', 'play', 'b', '--clock', '--topics', '/imu/data_raw', '/joint_states']
    with pytest.raises(GraphError, match='controllers-only'):
        bag_play_command('b', GraphConfig(source='sim'))


def test_player_errors_name_the_bag_and_topic(tmp_path):
    with pytest.raises(PlayError, match='not a rosbag2'):
        BagPlayer(tmp_path)
    bag, _ = _record(tmp_path, 'lqr', seed=0, duration_s=0.1)
    with ros_context() as (ctx, _ex), pytest.raises(PlayError, match='no topic'):
        BagPlayer(bag, ['imu/nothing'], context=ctx)


def test_lockstep_player_resends_an_unanswered_stamp(tmp_path):
    """A sample lost on the way (here: ignored once by a stand-in controller) is re-published."""
    from collections import Counter

    from sensor_msgs.msg import Imu

    bag, _ = _record(tmp_path, 'lqr', seed=0, duration_s=0.1)
    with ros_context() as (ctx, ex):
        probe = Probe(ctx)
        seen = Counter()
        answer = probe.publisher(WrenchStamped, 'wheel_torque_cmd', command_qos())

        def on_imu(msg):
            key = stamp_ns(msg.header)
            seen[key] += 1
            if seen[key] == 2:     # the first copy of every stamp is "lost"
                answer.publish(make_wrench(key, 0.0))

        probe.node.create_subscription(Imu, 'imu/data_raw', on_imu, 10)
        ex.add_node(probe.node)
        player = BagPlayer(bag, ['imu/data_raw'], context=ctx, lockstep='wheel_torque_cmd')
        ex.add_node(player.node)

        def spin(timeout_s):
            ex.spin_once(timeout_sec=timeout_s)

        assert player.wait_for_subscribers(spin, 10.0)
        player.play(spin, answer_timeout_s=5.0)
        ex.remove_node(player.node)
        player.close()
    assert player.timeouts == 0
    assert player.resends >= len(seen) == 11
    assert all(n >= 2 for n in seen.values())


def test_a_multi_process_recording_holds_every_sensor_sample(tmp_path):
    """run_graph --runner multi --record: the plant starts once the recorder matched it."""
    bag = tmp_path / 'bag'
    result = run_graph(GraphConfig(controller='lqr', seed=1, duration_s=0.5), runner='multi',
                       bag=bag, timeout_s=180.0)
    assert result['status']['state'] == 'finished' and result['status']['episode'] == 1
    msgs = read_bag(bag, SENSORS)
    for topic in ('/imu/data_raw', '/joint_states'):
        assert {stamp_ns(m.header) for _t, m in msgs[topic]} == {
            k * 10_000_000 for k in range(51)}, topic
