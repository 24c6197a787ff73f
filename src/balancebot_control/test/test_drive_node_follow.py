"""Controllers following drive/reference: DriveFollower rules, the classical and wheel nodes."""

from __future__ import annotations

import math

import pytest
import rclpy
from balancebot_control.drive import DriveReference, limit_yaw_torque
from balancebot_control.drive_ros import (
    WAIT,
    DriveFollower,
    DriveRosError,
    StampedValue,
    make_drive_reference,
    make_yaw_wrench,
)
from balancebot_control.estimation import WheelOdometry
from balancebot_control.interfaces import Observation, Reference
from balancebot_control.learning import wheel_branch_inputs
from balancebot_control.registry import make_controller
from balancebot_control.ros_conversions import (
    command_qos,
    controller_rng_for,
    fill_filtered_imu,
    set_stamp,
    stamp_key,
)
from balancebot_sim.scenario import load_scenario
from geometry_msgs.msg import WrenchStamped
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu, JointState

from balancebot_node_helpers import node_main

MS = 1_000_000


# -- the pure rules -------------------------------------------------------------------------------

def test_follower_answers_none_until_a_reference_then_by_stamp_wait_and_hold():
    f = DriveFollower(stale_s=0.5)
    assert f.reference(0) is None and not f.active
    f.offer(10 * MS, 0.1, 0.2)
    assert f.reference(10 * MS) == (0.1, 0.2)
    assert f.reference(20 * MS) == WAIT                      # not come yet: wait for it
    assert f.reference(20 * MS, force=True) == (0.1, 0.2)    # waited long enough: the newest
    f.offer(30 * MS, 0.3, 0.25)
    assert f.reference(20 * MS) == (0.1, 0.2)                # a later one came: it will not
    # Stale (> 0.5 s of sample time after the newest): hold x_ref, v_ref 0.
    assert f.reference(30 * MS + 500 * MS) == WAIT
    assert f.reference(30 * MS + 501 * MS) == (0.3, 0.0)
    # References far (> stale_s) ahead of the sample: the samples restarted; forget them.
    f2 = DriveFollower(stale_s=0.5)
    f2.offer(2000 * MS, 1.0, 0.3)
    assert f2.reference(0) is None and not f2.active
    with pytest.raises(DriveRosError, match='stale_s must be a finite number > 0'):
        DriveFollower(stale_s=0.0)


def test_stamped_value_uses_the_sample_stamp_else_the_newest_fresh_else_zero():
    v = StampedValue(stale_s=0.5)
    assert v.value(0) == 0.0
    v.offer(10 * MS, 0.2)
    v.offer(20 * MS, 0.3)
    assert v.value(10 * MS) == 0.2 and v.value(30 * MS) == 0.3
    assert v.value(20 * MS + 501 * MS) == 0.0


# -- nodes --------------------------------------------------------------------------------------

@pytest.fixture
def ros():
    """A private context, an executor and a probe node (the context's shutdown ends them)."""
    ctx = Context()
    rclpy.init(context=ctx)
    ex = node_main.make_executor(ctx)
    probe = Node('follow_probe', context=ctx)
    ex.add_node(probe)
    yield ctx, ex, probe
    ex.shutdown(timeout_sec=1.0)
    rclpy.try_shutdown(context=ctx)


def _spin_until(ex, done, timeout_s=10.0):
    return node_main.spin_until(ex, done, timeout_s, period_s=0.02)


def _imu(t_ns, theta, rate):
    msg = Imu()
    set_stamp(msg.header, t_ns)
    fill_filtered_imu(msg, theta, rate, 1e-6, 4e-4)
    return msg


def _joints(t_ns, angle, rate):
    msg = JointState()
    set_stamp(msg.header, t_ns)
    msg.name = ['left_wheel_joint', 'right_wheel_joint']
    msg.position = [angle, angle]
    msg.velocity = [rate, rate]
    return msg


class Rig:
    """A controller node fed imu/data, joint_states, drive/reference, yaw_torque_cmd."""

    def __init__(self, ctx, ex, probe, node_class, output, **params):
        self.ex = ex
        self.out: list[WrenchStamped] = []
        probe.create_subscription(WrenchStamped, output, self.out.append, command_qos())
        self.imu = probe.create_publisher(Imu, 'imu/data', qos_profile_sensor_data)
        self.joints = probe.create_publisher(JointState, 'joint_states', qos_profile_sensor_data)
        self.drive = probe.create_publisher(type(make_drive_reference(0, DriveReference(
            0.0, 0.0, 0.0))), 'drive/reference', command_qos())
        self.yaw = probe.create_publisher(WrenchStamped, 'yaw_torque_cmd', command_qos())
        self.node = node_class(context=ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()])
        ex.add_node(self.node)
        assert _spin_until(ex, lambda: all(p.get_subscription_count() for p in (
            self.imu, self.joints, self.drive)))

    def reference(self, t_ns, x, v):
        self.drive.publish(make_drive_reference(t_ns, DriveReference(x, v, 0.0)))

    def sample(self, t_ns, theta, rate, angle, wheel_rate):
        self.imu.publish(_imu(t_ns, theta, rate))
        self.joints.publish(_joints(t_ns, angle, wheel_rate))

    def wait_output(self, n, timeout_s=10.0):
        assert _spin_until(self.ex, lambda: len(self.out) >= n, timeout_s), len(self.out)
        return self.out[n - 1]


SAMPLES = [(0.02, 0.1, 0.0, 0.0), (0.015, -0.05, 0.01, 0.4), (0.01, 0.2, 0.03, 0.8)]


def _core(name, scenario):
    ctrl = make_controller(name, scenario)
    ctrl.reset(controller_rng_for(scenario.seed))
    return ctrl, WheelOdometry(scenario.plant.wheel_radius_m, scenario.initial_state.x_m)


@pytest.mark.ros
def test_classical_follows_the_reference_of_each_stamp_and_adds_the_yaw_torque(ros):
    from balancebot_control.classical_node import ClassicalNode

    ctx, ex, probe = ros
    rig = Rig(ctx, ex, probe, ClassicalNode, 'wheel_torque_cmd', controller='lqr',
              sample_grid_s=0.01, drive_wait_s=5.0)
    scenario = load_scenario('case1')
    ctrl, odo = _core('lqr', scenario)
    refs = [(0.0, 0.0), (0.002, 0.1), (0.005, 0.2)]
    yaw = [0.05, -0.3, 1.9]
    for k, ((theta, rate, angle, wheel_rate), (x_ref, v_ref)) in enumerate(
            zip(SAMPLES, refs, strict=True)):
        t = k * 10 * MS
        rig.yaw.publish(make_yaw_wrench(t, yaw[k]))
        if k == 0:
            rig.reference(t, x_ref, v_ref)     # the first reference: the follower is active
            node_main.spin_until(ex, lambda: rig.node._drive.active, 5.0)
            rig.sample(t, theta, rate, angle, wheel_rate)
        else:
            # The inputs before the reference: the sample waits for its stamp's reference.
            rig.sample(t, theta, rate, angle, wheel_rate)
            node_main.spin_until(ex, lambda: False, 0.3)
            assert len(rig.out) == k
            rig.reference(t, x_ref, v_ref)
        msg = rig.wait_output(k + 1)
        x, x_dot = odo.update([angle, angle], [wheel_rate, wheel_rate], theta, rate)
        u = ctrl.compute(Observation(k * 0.01, x, x_dot, theta, rate), Reference(
            x_m=x_ref, theta_rad=0.0, x_dot_mps=v_ref, x_drive_m=x_ref - scenario.x_ref_m))
        assert stamp_key(msg.header) == t
        assert msg.wrench.torque.y == u
        assert msg.wrench.torque.z == limit_yaw_torque(u, yaw[k], 2.0)
    assert rig.out[2].wrench.torque.z < 1.9    # clamped to the headroom the total leaves


@pytest.mark.ros
def test_classical_holds_the_last_x_ref_with_zero_speed_once_the_reference_is_stale(ros):
    from balancebot_control.classical_node import ClassicalNode

    ctx, ex, probe = ros
    rig = Rig(ctx, ex, probe, ClassicalNode, 'wheel_torque_cmd', controller='lqr',
              sample_grid_s=0.01, drive_wait_s=0.05)
    scenario = load_scenario('case1')
    ctrl, odo = _core('lqr', scenario)
    rig.reference(0, 0.01, 0.3)
    node_main.spin_until(ex, lambda: rig.node._drive.active, 5.0)
    # Sample 0 follows; sample 1 (no reference within drive_wait_s) takes the newest;
    # sample 60 (0.6 s after the last reference) holds x_ref with v_ref 0.
    for n, (k, expected_ref) in enumerate(((0, (0.01, 0.3)), (1, (0.01, 0.3)),
                                           (60, (0.01, 0.0)))):
        theta, rate, angle, wheel_rate = SAMPLES[n]
        rig.sample(k * 10 * MS, theta, rate, angle, wheel_rate)
        msg = rig.wait_output(n + 1)
        x, x_dot = odo.update([angle, angle], [wheel_rate, wheel_rate], theta, rate)
        u = ctrl.compute(Observation(k * 0.01, x, x_dot, theta, rate), Reference(
            x_m=expected_ref[0], theta_rad=0.0, x_dot_mps=expected_ref[1],
            x_drive_m=expected_ref[0] - scenario.x_ref_m))
        assert msg.wrench.torque.y == u, k
        assert msg.wrench.torque.z == 0.0          # no yaw torque ever came
    assert rig.node.drive_late == 1


@pytest.mark.ros
def test_wheel_branch_follows_the_reference_through_wheel_branch_inputs(ros):
    from balancebot_control.branch_node import BranchNode

    ctx, ex, probe = ros
    rig = Rig(ctx, ex, probe, lambda **kw: BranchNode('wheel_dflc', branch='wheel', **kw),
              'u_x', drive_wait_s=5.0)
    scenario = load_scenario('case1')
    ctrl, odo = _core('dflc', scenario)
    refs = [(0.0, 0.0), (0.3, 0.2), (0.6, 0.3)]       # metres away: x_drive keeps it in range
    for k, ((theta, rate, angle, wheel_rate), (x_ref, v_ref)) in enumerate(
            zip(SAMPLES, refs, strict=True)):
        t = k * 10 * MS
        rig.reference(t, x_ref, v_ref)
        if k == 0:
            node_main.spin_until(ex, lambda: rig.node._drive.active, 5.0)
        rig.sample(t, theta, rate, angle, wheel_rate)
        msg = rig.wait_output(k + 1)
        x, x_dot = odo.update([angle, angle], [wheel_rate, wheel_rate], theta, rate)
        x_w, v_w, ref_w = wheel_branch_inputs(x, x_dot, x_ref, v_ref, x_ref - scenario.x_ref_m)
        assert msg.wrench.torque.y == ctrl.wheel.step((x_w, v_w), ref_w), k
        assert math.isfinite(msg.wrench.torque.y)
