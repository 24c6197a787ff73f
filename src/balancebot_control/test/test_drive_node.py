"""drive node (cmd_vel -> drive/reference + yaw_torque_cmd) and the controllers following it."""

from __future__ import annotations

import math

import pytest
import rclpy
from balancebot_control.drive import (
    DriveLimits,
    DriveReference,
    VelocityShaper,
    YawRateController,
    limit_yaw_torque,
)
from balancebot_control.drive_node import DriveNode
from balancebot_control.drive_ros import (
    WAIT,
    DriveFollower,
    DriveInputsMixin,
    DriveRosError,
    StampedValue,
    drive_reference,
    make_drive_reference,
    make_yaw_wrench,
    twist_command,
    yaw_torque,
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
from geometry_msgs.msg import Twist, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu, JointState

from balancebot_node_helpers import node_main

pytestmark = pytest.mark.ros
MS = 1_000_000
R, D = 0.04, 0.14          # case1 wheel radius and base (PlantParams defaults)


@pytest.fixture
def ros():
    """A private context, an executor and a probe node (nodes and context shut down after)."""
    with node_main.ros_context() as (ctx, ex):
        probe = Node('drive_probe', context=ctx)
        ex.add_node(probe)
        yield ctx, ex, probe
    rclpy.try_shutdown(context=ctx)


def _spin_until(ex, done, timeout_s=10.0):
    return node_main.spin_until(ex, done, timeout_s, period_s=0.02)


def _twist(vx, wz):
    msg = Twist()
    msg.linear.x = float(vx)
    msg.angular.z = float(wz)
    return msg


def _joints(t_ns, rate_left=0.0, rate_right=0.0, angle=0.0):
    msg = JointState()
    set_stamp(msg.header, t_ns)
    msg.name = ['left_wheel_joint', 'right_wheel_joint']
    msg.position, msg.velocity = [angle, angle], [float(rate_left), float(rate_right)]
    return msg


class Rig:
    """The drive node between a probe's publishers and subscriptions."""

    def __init__(self, ctx, ex, probe, **params):
        self.ex = ex
        self.refs: list[Odometry] = []
        self.yaw: list[WrenchStamped] = []
        probe.create_subscription(Odometry, 'drive/reference', self.refs.append, command_qos())
        probe.create_subscription(WrenchStamped, 'yaw_torque_cmd', self.yaw.append,
                                  command_qos())
        self.cmd = probe.create_publisher(Twist, 'cmd_vel', command_qos())
        self.joints = probe.create_publisher(JointState, 'joint_states', qos_profile_sensor_data)
        self.imu = probe.create_publisher(Imu, 'imu/data_raw', qos_profile_sensor_data)
        self.node = DriveNode(context=ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in {'sample_grid_s': 0.01, **params}.items()])
        ex.add_node(self.node)
        assert _spin_until(ex, lambda: self.cmd.get_subscription_count() and (
            self.joints.get_subscription_count() or self.imu.get_subscription_count()))

    def command(self, vx, wz):
        n = self.node.cmd_received + self.node.cmd_dropped
        self.cmd.publish(_twist(vx, wz))
        assert _spin_until(self.ex, lambda: self.node.cmd_received + self.node.cmd_dropped > n)

    def sample(self, msg, publisher=None):
        n = len(self.refs)
        (publisher or self.joints).publish(msg)
        assert _spin_until(self.ex, lambda: len(self.refs) > n and len(self.yaw) > n)
        return self.refs[-1], self.yaw[-1]


def test_conversions_validate_and_round_trip():
    assert twist_command(_twist(0.3, -0.5)) == (0.3, -0.5)
    for bad, match in (((math.nan, 0.0), 'must be finite'), ((2.5, 0.0), 'linear.x must be'),
                       ((0.0, 7.0), 'angular.z must be within')):
        with pytest.raises(DriveRosError, match=match):
            twist_command(_twist(*bad))
    from balancebot_control.drive import DriveReference

    ref = DriveReference(1.25, 0.3, -0.2)
    msg = make_drive_reference(123 * MS, ref)
    assert stamp_key(msg.header) == 123 * MS
    assert msg.header.frame_id == 'odom' and msg.child_frame_id == 'base_link'
    assert drive_reference(msg) == ref
    msg.twist.twist.linear.x = math.inf
    with pytest.raises(DriveRosError, match='drive/reference must be finite'):
        drive_reference(msg)
    wrench = WrenchStamped()
    wrench.wrench.torque.z = math.nan
    with pytest.raises(DriveRosError, match=r'torque\.z must be finite'):
        yaw_torque(wrench)


def test_cmd_vel_is_shaped_per_sample_exactly_as_the_core(ros):
    ctx, ex, probe = ros
    rig = Rig(ctx, ex, probe)
    rig.command(0.3, 0.6)
    shaper = VelocityShaper(DriveLimits(), 0.0)
    yaw = YawRateController()
    rates = [(0.0, 0.0), (0.0, 0.0), (0.1, 0.3), (-0.2, 0.4), (0.0, 1.0)]
    for k, (left, right) in enumerate(rates):
        ref_msg, yaw_msg = rig.sample(_joints(k * 10 * MS, left, right))
        # Sample 0 stands (the core runner's k = 0), then one shaper step per period.
        expected = shaper.reference if k == 0 else shaper.update(0.3, 0.6, 0.01)
        dtau = yaw.step(expected.yaw_rate_radps, R * (right - left) / D, 0.01)
        assert stamp_key(ref_msg.header) == stamp_key(yaw_msg.header) == k * 10 * MS
        assert drive_reference(ref_msg) == expected
        assert yaw_torque(yaw_msg) == dtau
    # The shaper limits the change per sample: 0.5 m/s^2 and 180 deg/s^2 over 10 ms.
    assert expected.x_dot_mps == pytest.approx(4 * 0.5 * 0.01)
    assert expected.yaw_rate_radps == pytest.approx(4 * math.radians(180.0) * 0.01)
    assert yaw_torque(rig.yaw[1]) > 0.0        # a left-turn reference, not turning yet: +dtau


def test_stale_cmd_vel_stands_still_and_invalid_ones_are_dropped_and_counted(ros):
    ctx, ex, probe = ros
    rig = Rig(ctx, ex, probe, cmd_vel_timeout_s=0.2)
    rig.command(0.3, 0.0)
    for k in range(4):
        ref, _ = rig.sample(_joints(k * 10 * MS))
    v_peak = drive_reference(ref).x_dot_mps
    assert v_peak > 0.0
    rig.command(math.nan, 0.0)
    rig.command(3.0, 0.0)                      # beyond the 2 m/s bound of a command
    assert rig.node.cmd_dropped == 2
    node_main.spin_until(ex, lambda: False, 0.3)  # > cmd_vel_timeout_s without a valid command
    ref, _ = rig.sample(_joints(4 * 10 * MS))
    assert rig.node.command == (0.0, 0.0)
    assert drive_reference(ref).x_dot_mps == pytest.approx(v_peak - 0.5 * 0.01)
    assert rig.node.cmd_timeouts == 1
    level, message, values = rig.node.diagnostic_status()
    assert level == 'warn' and '2 invalid cmd_vel dropped' in message
    assert values['cmd_vel_dropped'] == 2 and values['cmd_vel_stale'] is True
    assert rig.node.diagnostic_status()[0] == 'ok'  # nothing new dropped since
    assert rig.node.diagnostics.name == 'drive: drive'
    assert _spin_until(ex, lambda: rig.node.diagnostics.published >= 1, 5.0)  # the 1 s timer


def test_a_cmd_vel_from_the_future_is_stale_after_a_clock_step_back(ros):
    ctx, ex, probe = ros
    rig = Rig(ctx, ex, probe, cmd_vel_timeout_s=0.5)
    rig.command(0.3, 0.0)
    assert rig.node.cmd_vel_fresh()
    now_ns = rig.node._now_ns
    rig.node._now_ns = lambda: now_ns() - 10_000_000_000   # the node clock stepped back 10 s
    assert not rig.node.cmd_vel_fresh()                     # stale: stand still
    ref, _ = rig.sample(_joints(0))
    assert rig.node.command == (0.0, 0.0) and drive_reference(ref).x_dot_mps == 0.0
    rig.command(0.3, 0.0)                                   # a new command drives again
    assert rig.node.cmd_vel_fresh()


def test_an_episode_restart_forgets_the_last_cmd_vel(ros):
    ctx, ex, probe = ros
    rig = Rig(ctx, ex, probe, cmd_vel_timeout_s=5.0)
    rig.command(0.3, 0.0)
    rig.sample(_joints(5 * 10 * MS))
    assert rig.node.command == (0.3, 0.0)
    rig.sample(_joints(0))                                  # an older stamp: a new episode
    assert rig.node.command == (0.0, 0.0) and not rig.node.cmd_vel_fresh()


def test_repeated_stamp_is_answered_again_and_an_older_one_restarts(ros):
    ctx, ex, probe = ros
    rig = Rig(ctx, ex, probe, scenario='case1')
    rig.command(0.3, 0.0)
    for k in range(4):
        first, _ = rig.sample(_joints(k * 10 * MS))
    again, _ = rig.sample(_joints(3 * 10 * MS))
    assert drive_reference(again) == drive_reference(first)
    assert rig.node.samples == 4
    assert drive_reference(first).x_dot_mps > 0.0
    restarted, _ = rig.sample(_joints(0))
    # Standing at x_ref_m again (the first sample of the new episode).
    assert drive_reference(restarted) == VelocityShaper(DriveLimits(), 0.0).reference


def test_gyro_source_uses_imu_z(ros):
    ctx, ex, probe = ros
    rig = Rig(ctx, ex, probe, yaw_rate_source='gyro')
    imu = Imu()
    set_stamp(imu.header, 0)
    imu.angular_velocity.z = 0.4
    _, yaw_msg = rig.sample(imu, rig.imu)
    assert yaw_torque(yaw_msg) == YawRateController().step(0.0, 0.4, 0.01)
    assert yaw_torque(yaw_msg) < 0.0           # turning left with a zero reference: -dtau


def test_parameters_are_validated(ros):
    ctx, ex, probe = ros
    rig = Rig(ctx, ex, probe)
    node = rig.node
    bad = node.set_parameters([Parameter('max_accel_mps2', value=5.0)])[0]
    assert not bad.successful                  # beyond the descriptor range (2 m/s^2)
    ok = node.set_parameters([Parameter('yaw_kp_nms_per_rad', value=0.08)])[0]
    assert ok.successful and node.yaw.kp == 0.08
    assert node.set_parameters([Parameter('max_speed_mps', value=0.4)])[0].successful
    assert node.shaper.limits.max_speed_mps == 0.4
    rig.command(0.3, 0.0)
    rig.sample(_joints(0))
    rig.sample(_joints(10 * MS))
    moving = node.set_parameters([Parameter('max_speed_mps', value=0.3)])[0]
    assert not moving.successful and 'only while standing' in moving.reason
    assert node.shaper.limits.max_speed_mps == 0.4
    with pytest.raises(ValueError, match='yaw_rate_source must be one of'):
        DriveNode('drive_bad', context=ctx,
                  parameter_overrides=[Parameter('yaw_rate_source', value='compass')])
    with pytest.raises(ValueError, match='has no drive profile'):
        DriveNode('drive_bad2', context=ctx,
                  parameter_overrides=[Parameter('play_scenario', value=True)])


@pytest.mark.parametrize(('start_ns', 'grid_s'), [(0, 0.01), (1_765_000_123_456_789_000, 0.0)])
def test_play_scenario_plays_the_drive_profile_by_sample_time_and_ignores_cmd_vel(ros, start_ns,
                                                                                 grid_s):
    """By sample time on the plant's grid; from the first sample with ROS-time stamps (robot)."""
    from balancebot_sim.scenario import load_scenario

    ctx, ex, probe = ros
    rig = Rig(ctx, ex, probe, scenario='drive', play_scenario=True, sample_grid_s=grid_s)
    scenario = load_scenario('drive')
    rig.command(-0.3, 0.0)                     # ignored while playing
    shaper = VelocityShaper(DriveLimits(), scenario.x_ref_m)
    # Samples around the t = 1 s and t = 4 s command changes (dt of the jumps: 1 s, 2.9 s).
    previous = 0
    for k in (0, 1, 99, 100, 101, 102, 400, 401):
        ref, _ = rig.sample(_joints(start_ns + k * 10 * MS))
        t_play = k * 0.01 if grid_s else (k * 10 * MS) * 1e-9
        expected = shaper.reference if k == 0 else shaper.update(
            *scenario.drive_command_at(t_play), (k - previous) * 0.01)
        previous = k
        got = drive_reference(ref)
        if grid_s:
            assert got == expected, k
        else:   # dt from float seconds of ROS time: 2.4e-7 s resolution at 1.77e9 s
            assert (got.x_m, got.x_dot_mps, got.yaw_rate_radps) == pytest.approx(
                (expected.x_m, expected.x_dot_mps, expected.yaw_rate_radps), abs=1e-5), k
        assert rig.node.command == scenario.drive_command_at(t_play)
    assert rig.node.command == (0.3, math.radians(45.0))
    _, message, values = rig.node.diagnostic_status()
    assert values['source'] == 'scenario' and 'playing' in message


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


class _WaitStub(DriveInputsMixin):
    """The mixin's waiting rules without a node: a fake wall clock, answers in order."""

    def __init__(self, wait_s):
        self._drive = DriveFollower(stale_s=0.5)
        self._drive_wait_s = wait_s
        self._drive_waiting = {}
        self.now = 0.0
        self._drive_now = lambda: self.now
        self._drive_missing = False
        self.drive_late = 0
        self.answered = []
        self._pairs = self

    def answer(self, key, out):
        self.answered.append(out)

    def sample(self, key, now):
        self.now = now
        out = self._compute(key, {})
        if out is not None:
            self.answered.append(out)

    def _compute_sample(self, key, parts, drive):
        return key


def test_a_timed_out_wait_releases_every_waiting_sample_in_stamp_order():
    stub = _WaitStub(wait_s=0.02)
    stub._drive.offer(0, 0.0, 0.0)          # references flow: later samples wait for theirs
    stub.sample(10 * MS, 0.010)
    stub.sample(20 * MS, 0.020)
    assert stub.answered == []
    stub.now = 0.031                         # sample 10 waited 21 ms, sample 20 only 11 ms
    stub._on_drive_wait_check()
    stub.sample(30 * MS, 0.031)              # the drive node is missing: answered at once
    assert stub.answered == [10 * MS, 20 * MS, 30 * MS]
    assert stub.drive_late == 1


def test_stamped_value_uses_the_sample_stamp_else_the_newest_fresh_else_zero():
    v = StampedValue(stale_s=0.5)
    assert v.value(0) == 0.0
    v.offer(10 * MS, 0.2)
    v.offer(20 * MS, 0.3)
    assert v.value(10 * MS) == 0.2 and v.value(30 * MS) == 0.3
    assert v.value(20 * MS + 501 * MS) == 0.0


# -- nodes --------------------------------------------------------------------------------------

def _imu(t_ns, theta, rate):
    msg = Imu()
    set_stamp(msg.header, t_ns)
    fill_filtered_imu(msg, theta, rate, 1e-6, 4e-4)
    return msg


class FollowRig:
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
        self.joints.publish(_joints(t_ns, wheel_rate, wheel_rate, angle))

    def wait_output(self, n, timeout_s=10.0):
        assert _spin_until(self.ex, lambda: len(self.out) >= n, timeout_s), len(self.out)
        return self.out[n - 1]


SAMPLES = [(0.02, 0.1, 0.0, 0.0), (0.015, -0.05, 0.01, 0.4), (0.01, 0.2, 0.03, 0.8)]


def _core(name, scenario):
    ctrl = make_controller(name, scenario)
    ctrl.reset(controller_rng_for(scenario.seed))
    return ctrl, WheelOdometry(scenario.plant.wheel_radius_m, scenario.initial_state.x_m)


def _classical_rig(ros, drive_wait_s):
    """An lqr classical node on case1 in a FollowRig, and its core twin (controller, odometry)."""
    from balancebot_control.classical_node import ClassicalNode

    ctx, ex, probe = ros
    rig = FollowRig(ctx, ex, probe, ClassicalNode, 'wheel_torque_cmd', controller='lqr',
                    sample_grid_s=0.01, drive_wait_s=drive_wait_s)
    scenario = load_scenario('case1')
    return (rig, scenario, *_core('lqr', scenario))


@pytest.mark.ros
def test_classical_follows_the_reference_of_each_stamp_and_adds_the_yaw_torque(ros):
    rig, scenario, ctrl, odo = _classical_rig(ros, drive_wait_s=5.0)
    ex = rig.ex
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
    rig, scenario, ctrl, odo = _classical_rig(ros, drive_wait_s=0.05)
    ex = rig.ex
    rig.reference(0, 0.01, 0.3)
    node_main.spin_until(ex, lambda: rig.node._drive.active, 5.0)
    # Sample 0 follows; sample 1 (no reference within drive_wait_s) takes the newest, sample 2
    # at once (no second wait); sample 60 (0.6 s after the last reference) holds x_ref, v_ref 0.
    for n, (k, expected_ref) in enumerate(((0, (0.01, 0.3)), (1, (0.01, 0.3)),
                                           (2, (0.01, 0.3)), (60, (0.01, 0.0)))):
        theta, rate, angle, wheel_rate = SAMPLES[min(n, 2)]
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
@pytest.mark.parametrize('branch', ['wheel', 'tilt'])
def test_branches_follow_the_reference_as_the_core_controller(ros, branch):
    # Wheel: wheel_branch_inputs with x_drive; tilt: the lean loop on (x, x_dot - v_ref, x_ref).
    from balancebot_control.branch_node import BranchNode

    ctx, ex, probe = ros
    rig = FollowRig(ctx, ex, probe,
                    lambda **kw: BranchNode(f'{branch}_dflc', branch=branch, **kw),
                    'u_x' if branch == 'wheel' else 'u_theta', drive_wait_s=5.0)
    scenario = load_scenario('case1')
    ctrl, odo = _core('dflc', scenario)
    # Wheel: metres away (x_drive keeps it in range); tilt: inside the lean's +-1.5 deg bound,
    # where v_ref changes the lean (a saturated lean would not show it).
    refs = [(0.0, 0.0), (0.3, 0.2), (0.6, 0.3)] if branch == 'wheel' else \
        [(0.0, 0.0), (0.01, 0.05), (0.02, 0.08)]
    for k, ((theta, rate, angle, wheel_rate), (x_ref, v_ref)) in enumerate(
            zip(SAMPLES, refs, strict=True)):
        t = k * 10 * MS
        rig.reference(t, x_ref, v_ref)
        if k == 0:
            node_main.spin_until(ex, lambda: rig.node._drive.active, 5.0)
        rig.sample(t, theta, rate, angle, wheel_rate)
        msg = rig.wait_output(k + 1)
        x, x_dot = odo.update([angle, angle], [wheel_rate, wheel_rate], theta, rate)
        if branch == 'wheel':
            x_w, v_w, ref_w = wheel_branch_inputs(x, x_dot, x_ref, v_ref,
                                                  x_ref - scenario.x_ref_m)
            expected = ctrl.wheel.step((x_w, v_w), ref_w)
        else:
            lean = ctrl.lean(x, x_dot - v_ref, x_ref, 0.0)
            assert abs(lean) < ctrl.lean.max_rad
            if k:
                assert lean != ctrl.lean(x, x_dot, x_ref, 0.0)
            expected = ctrl.tilt.step((theta, rate), lean)
        assert msg.wrench.torque.y == expected, k
        assert math.isfinite(expected)
