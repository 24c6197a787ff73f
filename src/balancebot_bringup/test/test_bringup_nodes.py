"""Node tests with real rclpy (a private Context per test): plant, imu_filter, branches, fusion."""

from __future__ import annotations

import json
import math

import pytest
from balancebot_bringup.testing import Probe, ros_context, spin_for, spin_until, stamp_ns
from balancebot_control.ros_conversions import (
    command_qos,
    latched_qos,
    make_wrench,
    pitch_to_quaternion,
    set_stamp,
)
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

pytestmark = pytest.mark.ros


def _params(**values):
    return [Parameter(k, value=v) for k, v in values.items()]


def _truth_qos():
    from balancebot_sim.plant_node import TRUTH_QOS

    return TRUTH_QOS


def test_plant_lockstep_steps_only_on_the_matching_stamp():
    from balancebot_sim.plant_node import PlantNode

    with ros_context() as (ctx, ex):
        probe = Probe(ctx)
        imu = probe.listen(Imu, 'imu/data_raw')
        joints = probe.listen(JointState, 'joint_states')
        truth = probe.listen(Odometry, 'plant/ground_truth', _truth_qos())
        cmd = probe.publisher(WrenchStamped, 'wheel_torque_cmd', command_qos())
        ex.add_node(probe.node)
        plant = PlantNode(context=ctx, parameter_overrides=_params(duration_s=0.05))
        ex.add_node(plant)
        assert spin_until(ex, lambda: imu and joints and truth)
        first = imu[0]
        assert stamp_ns(first.header) == 0
        assert first.header.frame_id == 'imu_link'
        assert first.orientation_covariance[0] == -1.0
        assert list(joints[0].name) == ['left_wheel_joint', 'right_wheel_joint']
        # A command for a sample that was never published does not step the plant.
        cmd.publish(make_wrench(10_000_000, 0.5))
        spin_for(ex, 0.2)
        assert {stamp_ns(m.header) for m in truth} == {0}
        cmd.publish(make_wrench(0, 0.5))
        assert spin_until(ex, lambda: any(stamp_ns(m.header) == 10_000_000 for m in truth))
        assert plant._sim.k == 1
        assert plant._sim.applied_torque_nm == pytest.approx(0.5)


def test_plant_reset_service_restarts_the_episode_from_its_parameters():
    from balancebot_sim.plant_node import PlantNode

    with ros_context() as (ctx, ex):
        probe = Probe(ctx)
        status = probe.listen(String, 'plant/episode_status', latched_qos())
        cmd = probe.publisher(WrenchStamped, 'wheel_torque_cmd', command_qos())
        ex.add_node(probe.node)
        plant = PlantNode(context=ctx, parameter_overrides=_params(duration_s=0.03))
        ex.add_node(plant)
        for k in range(3):
            assert spin_until(ex, lambda k=k: plant._stamp_ns == k * 10_000_000)
            cmd.publish(make_wrench(k * 10_000_000, 0.0))
        assert spin_until(ex, lambda: status and json.loads(status[-1].data)['state']
                          == 'finished')
        plant.set_parameters([Parameter('initial_tilt_deg', value=3.0)])
        resp = probe.call(ex, Trigger, 'plant/reset', Trigger.Request())
        assert resp.success, resp.message
        assert plant._sim.k == 0
        assert math.degrees(plant._sim.state[2]) == pytest.approx(3.0)
        assert spin_until(ex, lambda: json.loads(status[-1].data)['episode'] == 2)
        assert json.loads(status[-1].data)['state'] == 'running'


def test_plant_rejects_bad_parameters_and_keeps_the_old_value():
    from balancebot_sim.plant_node import PlantNode

    with ros_context() as (ctx, ex):
        plant = PlantNode(context=ctx, parameter_overrides=_params(autostart=False))
        ex.add_node(plant)
        res = plant.set_parameters([Parameter('initial_tilt_deg', value=120.0)])[0]
        assert not res.successful
        assert 'initial_tilt_deg' in res.reason
        assert math.isnan(plant.get_parameter('initial_tilt_deg').value)
        res = plant.set_parameters([Parameter('scenario', value='no_such_case')])[0]
        assert not res.successful and 'no_such_case' in res.reason
        assert plant.get_parameter('scenario').value == 'case1'
        res = plant.set_parameters([Parameter('mode', value='realtime')])[0]
        assert not res.successful  # read-only


def test_silent_controller_leaves_the_realtime_plant_at_zero_torque():
    from balancebot_sim.plant_node import PlantNode

    with ros_context() as (ctx, ex):
        probe = Probe(ctx)
        applied = probe.listen(WrenchStamped, 'plant/applied_torque', _truth_qos())
        cmd = probe.publisher(WrenchStamped, 'wheel_torque_cmd', command_qos())
        ex.add_node(probe.node)
        plant = PlantNode(context=ctx, parameter_overrides=_params(
            mode='realtime', command_timeout_s=0.15, duration_s=5.0, initial_tilt_deg=0.0))
        ex.add_node(plant)
        assert spin_until(ex, lambda: plant._running)
        # One small command from upright (a fall, if any, comes well after the timeout), then
        # silence. The 0.15 s timeout leaves the first wall-clock period 140 ms of slack.
        cmd.publish(make_wrench(plant._stamp_ns, 0.02))
        assert spin_until(ex, lambda: any(m.wrench.torque.y == pytest.approx(0.02)
                                          for m in applied), 3.0)
        spin_for(ex, 0.6)
        assert plant.status('running')['command_timeouts'] > 0
        last = [m.wrench.torque.y for m in applied[-5:]]
        print(f'{len(applied)} periods stepped, {plant.status("running")["command_timeouts"]} '
              'at zero torque')
        assert last == [0.0] * 5


def _raw_imu(t_ns, ax=0.0, az=9.81, gy=0.0):
    msg = Imu()
    set_stamp(msg.header, t_ns)
    msg.header.frame_id = 'imu_link'
    msg.orientation_covariance[0] = -1.0
    msg.linear_acceleration.x, msg.linear_acceleration.z = ax, az
    msg.angular_velocity.y = gy
    return msg


def test_imu_filter_skips_a_nan_sample_with_a_warning(capfd):
    from balancebot_control.imu_filter_node import ImuFilterNode

    with ros_context() as (ctx, ex):
        probe = Probe(ctx)
        out = probe.listen(Imu, 'imu/data')
        raw = probe.publisher(Imu, 'imu/data_raw')
        ex.add_node(probe.node)
        node = ImuFilterNode(context=ctx)
        ex.add_node(node)
        assert spin_until(ex, lambda: raw.get_subscription_count() > 0)
        raw.publish(_raw_imu(0, ax=float('nan')))
        assert spin_until(ex, lambda: node.skipped == 1)
        spin_for(ex, 0.1)
        assert out == []
        raw.publish(_raw_imu(10_000_000, ax=-9.81 * math.sin(0.1), az=9.81 * math.cos(0.1)))
        assert spin_until(ex, lambda: len(out) == 1)
        from balancebot_control.ros_conversions import imu_pitch

        theta, _ = imu_pitch(out[0])
        assert theta == pytest.approx(0.1)
        assert stamp_ns(out[0].header) == 10_000_000
    assert 'skipped' in capfd.readouterr().err


def test_imu_filter_kalman_parameters_are_live_and_validated():
    from balancebot_control.imu_filter_node import ImuFilterNode

    with ros_context() as (ctx, ex):
        node = ImuFilterNode(context=ctx)
        ex.add_node(node)
        assert node.set_parameters([Parameter('q_angle', value=0.01)])[0].successful
        assert node._estimator.filter.q_angle == 0.01
        res = node.set_parameters([Parameter('r_measure', value=-1.0)])[0]
        assert not res.successful and res.reason
        assert node.get_parameter('r_measure').value == 0.03
        assert node._estimator.filter.r_measure == 0.03


def test_branch_rejects_out_of_range_learning_rates_with_a_reason():
    from balancebot_control.branch_node import BranchNode

    with ros_context() as (ctx, ex):
        probe = Probe(ctx)
        ex.add_node(probe.node)
        node = BranchNode('tilt_dflc', branch='tilt', context=ctx)
        ex.add_node(node)
        old = node.get_parameter('eta_w').value
        req = SetParameters.Request()
        req.parameters = [Parameter('eta_w', value=0.5).to_parameter_msg()]
        res = probe.call(ex, SetParameters, 'tilt_dflc/set_parameters', req).results[0]
        assert not res.successful and res.reason
        assert node.get_parameter('eta_w').value == old
        assert node.core.eta['eta_w'] == old
        # Inside the descriptor range but below the Table 1 bound: the core's setter says why.
        res = node.set_parameters([Parameter('eta_w', value=5e-5)])[0]
        assert not res.successful and 'Table 1' in res.reason
        assert node.core.eta['eta_w'] == old
        assert node.set_parameters([Parameter('eta_w', value=0.002)])[0].successful
        assert node.core.eta['eta_w'] == 0.002


def _filtered_imu(t_ns, theta, theta_dot=0.0):
    msg = Imu()
    set_stamp(msg.header, t_ns)
    qx, qy, qz, qw = pitch_to_quaternion(theta)
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = qx, qy, qz, qw
    msg.angular_velocity.y = theta_dot
    return msg


@pytest.mark.parametrize('branch', ['tilt', 'wheel'])
def test_branch_answers_each_stamp_and_reset_restores_initial_parameters(branch):
    import numpy as np
    from balancebot_control.branch_node import BranchNode

    with ros_context() as (ctx, ex):
        probe = Probe(ctx)
        topic = 'u_theta' if branch == 'tilt' else 'u_x'
        out = probe.listen(WrenchStamped, topic, command_qos())
        imu = probe.publisher(Imu, 'imu/data')
        joints = probe.publisher(JointState, 'joint_states')
        ex.add_node(probe.node)
        node = BranchNode(f'{branch}_dflc', branch=branch, context=ctx)
        ex.add_node(node)
        initial = node.core.learner.get_vector().copy()
        assert spin_until(ex, lambda: imu.get_subscription_count() > 0)
        for k in range(5):
            js = JointState()
            set_stamp(js.header, k * 10_000_000)
            js.name = ['left_wheel_joint', 'right_wheel_joint']
            js.position = [0.1 * k, 0.1 * k]
            js.velocity = [1.0, 1.0]
            joints.publish(js)
            imu.publish(_filtered_imu(k * 10_000_000, 0.1, 0.5))
            assert spin_until(ex, lambda k=k: len(out) == k + 1)
        assert [stamp_ns(m.header) for m in out] == [k * 10_000_000 for k in range(5)]
        imu.publish(_filtered_imu(40_000_000, 0.1, 0.5))  # a repeat: answered from the cache
        assert spin_until(ex, lambda: len(out) == 6)
        assert out[5].wrench.torque.y == out[4].wrench.torque.y
        assert not np.array_equal(node.core.learner.get_vector(), initial)
        resp = probe.call(ex, Trigger, f'{branch}_dflc/reset', Trigger.Request())
        assert resp.success
        np.testing.assert_array_equal(node.core.learner.get_vector(), initial)


def test_fusion_eq4_fall_and_stale_cutoffs():
    from balancebot_control.fusion_node import FusionNode

    with ros_context() as (ctx, ex):
        probe = Probe(ctx)
        out = probe.listen(WrenchStamped, 'wheel_torque_cmd', command_qos())
        ut = probe.publisher(WrenchStamped, 'u_theta', command_qos())
        ux = probe.publisher(WrenchStamped, 'u_x', command_qos())
        imu = probe.publisher(Imu, 'imu/data')
        ex.add_node(probe.node)
        node = FusionNode(context=ctx, parameter_overrides=_params(stale_timeout_s=1.0))
        ex.add_node(node)
        res = node.set_parameters([Parameter('alpha', value=1.5)])[0]
        assert not res.successful and node.get_parameter('alpha').value == 0.7
        assert spin_until(ex, lambda: imu.get_subscription_count() > 0
                          and ux.get_subscription_count() > 0)
        ut.publish(make_wrench(0, 1.0))
        ux.publish(make_wrench(0, -0.5))
        imu.publish(_filtered_imu(0, 0.05))
        assert spin_until(ex, lambda: len(out) == 1)
        assert out[0].wrench.torque.y == pytest.approx(0.7 * 1.0 + 0.3 * -0.5)
        # Stale input: u_x of sample 1 never comes -> zero torque after the timeout.
        ut.publish(make_wrench(10_000_000, 1.0))
        imu.publish(_filtered_imu(10_000_000, 0.05))
        assert spin_until(ex, lambda: len(out) == 2, 5.0)
        assert stamp_ns(out[1].header) == 10_000_000 and out[1].wrench.torque.y == 0.0
        assert node.stale_cutoffs == 1
        # Beyond the fall cutoff: zero, latched for the next samples.
        for k, theta in ((2, math.radians(60.0)), (3, 0.0)):
            ut.publish(make_wrench(k * 10_000_000, 1.0))
            ux.publish(make_wrench(k * 10_000_000, 1.0))
            imu.publish(_filtered_imu(k * 10_000_000, theta))
            assert spin_until(ex, lambda k=k: len(out) == k + 1)
            assert out[k].wrench.torque.y == 0.0
        assert node.core.fallen


def test_imu_filter_skips_stale_samples_when_max_age_is_set():
    from balancebot_control.imu_filter_node import ImuFilterNode

    with ros_context() as (ctx, ex):
        probe = Probe(ctx)
        out = probe.listen(Imu, 'imu/data')
        raw = probe.publisher(Imu, 'imu/data_raw')
        ex.add_node(probe.node)
        node = ImuFilterNode(context=ctx, parameter_overrides=_params(max_age_s=0.5))
        ex.add_node(node)
        assert spin_until(ex, lambda: raw.get_subscription_count() > 0)
        raw.publish(_raw_imu(10_000_000))  # stamped 1970: stale against the node clock
        assert spin_until(ex, lambda: node.skipped == 1)
        now = node.get_clock().now().nanoseconds
        raw.publish(_raw_imu(now))
        assert spin_until(ex, lambda: len(out) == 1)
