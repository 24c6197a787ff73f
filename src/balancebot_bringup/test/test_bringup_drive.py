"""Driving through the graph (issue #13): the drive node in the graph description, and end to end.

End to end: the built-in ``drive`` scenario (stand 1 s, cruise 0.3 m/s, turn left 45 deg/s for
2 s, cruise, a push at 8 s, stop at 10 s) in the one-process lockstep graph, scored on the
plant's ground truth. Tolerances, all physical:

* cruise speed: the mean over 2-4 s (1 s after the cruise command, the ramp takes 0.6 s at
  0.5 m/s^2) within 0.1 m/s of 0.3 m/s: the issue's velocity-RMSE goal as the bound of a mean;
* the turn: the mean yaw rate over 5-6 s (the yaw reference ramps in 0.25 s at 180 deg/s^2 and
  the PI settles within about 0.6 s: wn 10 rad/s, zeta 0.7) within 10 % of 45 deg/s, and the
  heading change over the whole turn 90 deg within 5 deg (the commanded 45 deg/s x 2 s);
* the stop: the mean speed over 11-14 s (1 s after the stop command) within the same 0.1 m/s of
  0 (the fuzzy controllers then roll back toward the stopped x_ref at up to 0.1 m/s);
* the graph reproduces the core episode runner: the drive node's references equal
  ``Trajectory.drive_ref``, and the commands (``wheel_torque_cmd`` torque.y and torque.z) equal
  ``torque_cmd_nm`` and ``yaw_torque_cmd_nm``, bit for bit, so the metrics agree to rounding
  (the ground truth's decode with a yaw). Measured on this scenario's seed 0; other seeds can
  differ by the 1-ulp tilt of ``imu/data``'s quaternion (``pitch_to_quaternion`` does not
  round-trip every value, docs/driving.md).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from balancebot_bringup.graph import (
    GraphConfig,
    GraphError,
    build_graph,
    config_from_launch_values,
    drives,
    recorded_topics,
)


def _names(specs):
    return [s.name for s in specs]


def _spec(specs, name):
    return next(s for s in specs if s.name == name)


def test_default_graph_has_no_drive_node_and_is_unchanged():
    specs = build_graph(GraphConfig())
    assert 'drive' not in _names(specs)
    for s in specs:
        assert 'drive_wait_s' not in s.parameters
    assert 'yaw_paired' not in _spec(specs, 'fusion').parameters
    assert 'drive/reference' not in recorded_topics(GraphConfig())


def test_drive_flag_adds_the_drive_node_listening_to_cmd_vel():
    cfg = GraphConfig(drive=True, controller='lqr')
    specs = build_graph(cfg)
    drive = _spec(specs, 'drive')
    assert drive.executable == 'drive' and drive.package == 'balancebot_control'
    assert drive.parameters['play_scenario'] is False
    assert drive.parameters['yaw_rate_source'] == 'encoders'
    assert drive.parameters['sample_grid_s'] == 0.01
    assert _spec(specs, 'classical').parameters['drive_wait_s'] == 1.0   # lockstep setting
    assert set(recorded_topics(cfg)) >= {'cmd_vel', 'drive/reference', 'yaw_torque_cmd'}
    realtime = build_graph(GraphConfig(drive=True, mode='realtime'))
    assert _spec(realtime, 'wheel_dflc').parameters['drive_wait_s'] == 0.02
    assert 'yaw_paired' not in _spec(realtime, 'fusion').parameters
    assert config_from_launch_values({'drive': 'true'}).drive is True
    with pytest.raises(GraphError, match='graph drive must be true or false'):
        GraphConfig(drive='yes').check()


def test_a_drive_scenario_adds_the_drive_node_playing_its_profile():
    cfg = GraphConfig(scenario='drive')
    assert drives(cfg)
    specs = build_graph(cfg)
    assert _spec(specs, 'drive').parameters['play_scenario'] is True
    assert _spec(specs, 'fusion').parameters['yaw_paired'] is True       # lockstep: by stamp
    for name in ('tilt_dflc', 'wheel_dflc'):
        assert _spec(specs, name).parameters['drive_wait_s'] == 1.0
    # Driving a drive scenario by hand instead: the override wins.
    manual = build_graph(GraphConfig(scenario='drive',
                                     overrides={'drive': {'play_scenario': False}}))
    assert _spec(manual, 'drive').parameters['play_scenario'] is False


def test_encoderless_scenario_drives_on_the_gyro():
    specs = build_graph(GraphConfig(scenario='case1-encoderless', drive=True))
    assert _spec(specs, 'drive').parameters['yaw_rate_source'] == 'gyro'


def _ground_truth_run(controller, scenario='drive', cmd_vel=None, refs=None, **settings):
    """Run a scenario in the one-process lockstep graph; (status, t, v, yaw, yaw rate, cmd_vel n).

    ``refs`` (a dict) collects ``drive/reference`` by stamp under ``'ref'`` (x_ref, v_ref,
    yaw-rate ref) and ``wheel_torque_cmd`` under ``'cmd'`` (torque.y, torque.z).

    ``cmd_vel`` = (speed, yaw rate): a probe publishes it at 20 Hz (wall) the whole time.
    """
    import rclpy
    from balancebot_bringup.graph import config_from_settings
    from balancebot_bringup.runners import EpisodeMonitor, OneProcessRunner, make_executor
    from balancebot_control.ros_conversions import command_qos
    from balancebot_sim.plant_node import TRUTH_QOS, odometry_state, odometry_yaw
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from rclpy.context import Context

    specs = build_graph(config_from_settings(controller=controller, scenario=scenario,
                                             **settings))
    ctx = Context()
    rclpy.init(context=ctx)
    ex = make_executor(ctx)
    monitor = EpisodeMonitor(ctx)
    ex.add_node(monitor.node)
    truth: dict[int, Odometry] = {}

    def keep(msg):
        truth[msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec] = msg

    monitor.node.create_subscription(Odometry, 'plant/ground_truth', keep, TRUTH_QOS)
    if refs is not None:
        from balancebot_control.drive_ros import drive_reference
        from geometry_msgs.msg import WrenchStamped

        def stamp(msg):
            return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec

        def keep_ref(msg):
            ref = drive_reference(msg)
            refs.setdefault('ref', {})[stamp(msg)] = (ref.x_m, ref.x_dot_mps, ref.yaw_rate_radps)

        def keep_cmd(msg):
            refs.setdefault('cmd', {})[stamp(msg)] = (msg.wrench.torque.y, msg.wrench.torque.z)

        monitor.node.create_subscription(Odometry, 'drive/reference', keep_ref, command_qos())
        monitor.node.create_subscription(WrenchStamped, 'wheel_torque_cmd', keep_cmd,
                                         command_qos())
    if cmd_vel is not None:
        pub = monitor.node.create_publisher(Twist, 'cmd_vel', command_qos())
        twist = Twist()
        twist.linear.x, twist.angular.z = cmd_vel
        monitor.node.create_timer(0.05, lambda: pub.publish(twist))
    runner = OneProcessRunner(specs)
    drive = None
    try:
        runner.start(ctx, ex)
        drive = runner.nodes.get('drive')
        assert runner.spin_until(monitor.finished, 600.0), monitor.status
        for _ in range(20):
            ex.spin_once(timeout_sec=0.02)
        received = None if drive is None else drive.cmd_received
    finally:
        runner.stop()
        monitor.node.destroy_node()
        ex.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=ctx)
    keys = sorted(truth)
    t = np.array([k * 1e-9 for k in keys])
    v = np.array([odometry_state(truth[k])[1] for k in keys])
    yaw = np.unwrap([odometry_yaw(truth[k])[0] for k in keys])
    rate = np.array([odometry_yaw(truth[k])[1] for k in keys])
    return monitor.status, t, v, yaw, rate, received


@pytest.mark.ros
@pytest.mark.parametrize('controller', ['lqr', 'mjaya-dflc'])
def test_drive_scenario_end_to_end_balances_drives_and_turns(controller):
    from balancebot_sim.scenario import load_scenario
    from balancebot_tuner.episode import run_episode
    from balancebot_tuner.metrics import drive_mask, drive_metrics

    streams: dict[str, dict[int, tuple[float, ...]]] = {}
    status, t, v, yaw, rate, _ = _ground_truth_run(controller, refs=streams)
    scenario = load_scenario('drive')
    assert status['state'] == 'finished' and not status['fallen'], status
    assert t[-1] == pytest.approx(scenario.duration_s)
    cruise = (t >= 2.0) & (t < 4.0)
    assert abs(np.mean(v[cruise]) - 0.3) <= 0.1
    turn = (t >= 5.0) & (t < 6.0)
    assert abs(math.degrees(np.mean(rate[turn])) - 45.0) <= 4.5
    heading = math.degrees(yaw[np.searchsorted(t, 9.0)] - yaw[np.searchsorted(t, 3.9)])
    assert abs(heading - 90.0) <= 5.0
    assert abs(np.mean(v[t >= 11.0])) <= 0.1
    # The core runner on the same scenario and seed: the same references and commands.
    trajectory = run_episode(scenario, controller)
    n = len(trajectory.t_s)          # the graph also answers the final sample (t = 14 s)
    refs, cmds = streams['ref'], streams['cmd']
    assert len(refs) in (n, n + 1) and len(cmds) >= n
    assert np.array_equal(np.array([refs[k] for k in sorted(refs)][:n]), trajectory.drive_ref)
    cmd_graph = np.array([cmds[k] for k in sorted(cmds)][:n])
    assert np.array_equal(cmd_graph[:, 0], trajectory.torque_cmd_nm)
    assert np.array_equal(cmd_graph[:, 1], trajectory.yaw_torque_cmd_nm)
    # So the metrics (docs/metrics.md) agree, from the graph's ground truth.
    cmd = np.array([scenario.drive_command_at(tt) for tt in t[:n]])
    scored = drive_mask(t[:n], scenario.drive_change_times)
    graph = {'velocity_rmse_mps': float(np.sqrt(np.mean((v[:n] - cmd[:, 0])[scored] ** 2))),
             'yaw_rate_rmse_dps': float(np.degrees(np.sqrt(np.mean(
                 (rate[:n] - cmd[:, 1])[scored] ** 2))))}
    for key, value in drive_metrics(trajectory).items():
        assert graph[key] == pytest.approx(value, rel=1e-9), key


@pytest.mark.ros
def test_cmd_vel_drives_the_graph_with_the_drive_flag():
    # case1 (no profile) with drive: the drive node follows cmd_vel (forward 0.3 m/s, turning
    # right at 30 deg/s), published the whole episode; the same physical bounds as above.
    status, t, v, yaw, rate, received = _ground_truth_run(
        'pid', scenario='case1', cmd_vel=(0.3, -math.radians(30.0)), drive=True,
        duration_s=4.0)
    assert status['state'] == 'finished' and not status['fallen'], status
    assert received and received > 0
    # Speed over 3-4 s (1 s after case1's impulse at 2 s), the yaw rate over 2-4 s (ramps done).
    assert abs(np.mean(v[t >= 3.0]) - 0.3) <= 0.1
    assert abs(math.degrees(np.mean(rate[t >= 2.0])) + 30.0) <= 3.0
    assert yaw[-1] < 0.0                       # turned right (clockwise seen from above)
