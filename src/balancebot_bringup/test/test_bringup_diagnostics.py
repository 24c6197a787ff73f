"""/diagnostics of the nodes that can refuse to act, bad inputs, typed status (real rclpy)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from balancebot_bringup.testing import Probe, ros_context, spin_for, spin_until, stamp_ns
from balancebot_control.ros_conversions import (
    command_qos,
    latched_qos,
    make_wrench,
    pitch_to_quaternion,
    set_stamp,
)
from balancebot_node_helpers.diagnostics import flatten, status_values
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String

pytestmark = pytest.mark.ros


def _params(**values):
    return [Parameter(k, value=v) for k, v in values.items()]


def _raw_imu(t_ns, ax=0.0, az=9.81, gy=0.0):
    msg = Imu()
    set_stamp(msg.header, t_ns)
    msg.linear_acceleration.x, msg.linear_acceleration.z = ax, az
    msg.angular_velocity.y = gy
    return msg


def _filtered_imu(t_ns, theta, theta_dot=0.0):
    msg = Imu()
    set_stamp(msg.header, t_ns)
    qx, qy, qz, qw = pitch_to_quaternion(theta)
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = qx, qy, qz, qw
    msg.angular_velocity.y = theta_dot
    return msg


def _joints(t_ns, angle=0.0, rate=0.0):
    msg = JointState()
    set_stamp(msg.header, t_ns)
    msg.name = ['left_wheel_joint', 'right_wheel_joint']
    msg.position = [angle, angle]
    msg.velocity = [rate, rate]
    return msg


def _latest(diags, name):
    """The newest status called ``name`` on /diagnostics (None if none yet)."""
    found = [s for arr in diags for s in arr.status if s.name == name]
    return found[-1] if found else None


def _diag_probe(ctx):
    probe = Probe(ctx)
    diags = probe.listen(DiagnosticArray, '/diagnostics', command_qos())
    return probe, diags


def test_flatten_gives_plotting_tools_key_value_strings():
    assert flatten({'a': {'b': 1, 'c': None}, 'd': 0.5, 'e': True, 'f': [1, 2],
                    'g': math.nan}) == {'a.b': '1', 'a.c': '', 'd': '0.5', 'e': 'true',
                                        'f': '[1, 2]', 'g': 'nan'}


def test_fusion_diagnostics_report_the_fall_latch_and_stale_inputs():
    from balancebot_control.fusion_node import FusionNode

    with ros_context() as (ctx, ex):
        probe, diags = _diag_probe(ctx)
        cmd = probe.listen(WrenchStamped, 'wheel_torque_cmd', command_qos())
        ut = probe.publisher(WrenchStamped, 'u_theta', command_qos())
        ux = probe.publisher(WrenchStamped, 'u_x', command_qos())
        imu = probe.publisher(Imu, 'imu/data')
        ex.add_node(probe.node)
        node = FusionNode(context=ctx, parameter_overrides=_params(stale_timeout_s=0.2))
        ex.add_node(node)
        name = 'fusion: torque fusion'
        assert spin_until(ex, lambda: _latest(diags, name) is not None)
        assert _latest(diags, name).level == DiagnosticStatus.OK
        assert spin_until(ex, lambda: ut.get_subscription_count() and imu.get_subscription_count())
        # A non-finite branch torque is skipped and counted; the sample then goes stale.
        ut.publish(make_wrench(0, 0.3))
        ux.publish(make_wrench(0, -0.1))
        imu.publish(_filtered_imu(0, 0.01))
        assert spin_until(ex, lambda: len(cmd) == 1)
        ut.publish(make_wrench(10_000_000, math.inf))
        ux.publish(make_wrench(10_000_000, 0.0))
        imu.publish(_filtered_imu(10_000_000, 0.01))
        assert spin_until(ex, lambda: len(cmd) == 2)          # zero torque after 0.2 s
        assert cmd[-1].wrench.torque.y == 0.0 and node.stale_cutoffs == 1
        node.diagnostics.publish_update()
        assert spin_until(ex, lambda: _latest(diags, name).level == DiagnosticStatus.WARN)
        values = status_values(_latest(diags, name))
        assert values['stale_cutoffs'] == '1' and values['skipped_inputs'] == '1'
        assert values['fall_latched'] == 'false'
        # Beyond the fall cutoff the latch holds: ERROR at once, until ~/reset.
        for k in (2, 3):
            ut.publish(make_wrench(k * 10_000_000, 0.3))
            ux.publish(make_wrench(k * 10_000_000, 0.3))
            imu.publish(_filtered_imu(k * 10_000_000, math.radians(60.0)))
        assert spin_until(ex, lambda: _latest(diags, name).level == DiagnosticStatus.ERROR)
        assert status_values(_latest(diags, name))['fall_latched'] == 'true'
        assert 'fall latch' in _latest(diags, name).message


def test_fusion_treats_a_non_finite_tilt_as_a_fall():
    from balancebot_control.fusion_node import FusionNode

    with ros_context() as (ctx, ex):
        probe = Probe(ctx)
        cmd = probe.listen(WrenchStamped, 'wheel_torque_cmd', command_qos())
        ut = probe.publisher(WrenchStamped, 'u_theta', command_qos())
        ux = probe.publisher(WrenchStamped, 'u_x', command_qos())
        imu = probe.publisher(Imu, 'imu/data')
        ex.add_node(probe.node)
        node = FusionNode(context=ctx)
        ex.add_node(node)
        assert spin_until(ex, lambda: imu.get_subscription_count() > 0)
        ut.publish(make_wrench(0, 0.5))
        ux.publish(make_wrench(0, 0.5))
        imu.publish(_filtered_imu(0, math.nan))
        assert spin_until(ex, lambda: len(cmd) == 1)
        assert cmd[0].wrench.torque.y == 0.0 and node.core.fallen


@pytest.mark.parametrize('branch', ['tilt', 'wheel'])
def test_branch_skips_non_finite_orientation_gyro_and_joint_values(branch):
    from balancebot_control.branch_node import BranchNode

    with ros_context() as (ctx, ex):
        probe = Probe(ctx)
        out = probe.listen(WrenchStamped, 'u_theta' if branch == 'tilt' else 'u_x',
                           command_qos())
        imu = probe.publisher(Imu, 'imu/data')
        joints = probe.publisher(JointState, 'joint_states')
        ex.add_node(probe.node)
        node = BranchNode(f'{branch}_dflc', branch=branch, context=ctx)
        ex.add_node(node)
        assert spin_until(ex, lambda: imu.get_subscription_count()
                          and joints.get_subscription_count())
        bad = [(_filtered_imu(0, math.nan), _joints(0)),          # orientation
               (_filtered_imu(10_000_000, 0.1, math.inf), _joints(10_000_000)),   # gyro
               (_filtered_imu(20_000_000, 0.1), _joints(20_000_000, math.nan))]   # joints
        for m_imu, m_joints in bad:
            joints.publish(m_joints)
            imu.publish(m_imu)
        spin_for(ex, 0.3)
        assert out == []
        joints.publish(_joints(30_000_000, 0.01, 0.1))
        imu.publish(_filtered_imu(30_000_000, 0.1, 0.2))
        assert spin_until(ex, lambda: len(out) == 1)
        assert stamp_ns(out[0].header) == 30_000_000 and math.isfinite(out[0].wrench.torque.y)
        learned = np.concatenate([np.ravel(v) for v in node.core.get_parameters().values()])
        assert np.all(np.isfinite(learned))


@pytest.mark.parametrize(('factory', 'name', 'kwargs'), [
    ('balancebot_control.branch_node:BranchNode', 'reference', {'branch': 'tilt'}),
    ('balancebot_control.classical_node:ClassicalNode', 'x_ref_m', {}),
    ('balancebot_control.classical_node:ClassicalNode', 'theta_ref_deg', {}),
])
def test_infinite_set_points_are_rejected_with_a_reason(factory, name, kwargs):
    module, cls = factory.split(':')
    node_class = getattr(__import__(module, fromlist=[cls]), cls)
    with ros_context() as (ctx, _ex):
        node = node_class(context=ctx, **kwargs)
        before = node.get_parameter(name).value
        for value in (math.inf, -math.inf):
            result = node.set_parameters([Parameter(name, value=value)])[0]
            assert not result.successful and 'finite' in result.reason
        assert math.isnan(before) and math.isnan(node.get_parameter(name).value)
        assert node.set_parameters([Parameter(name, value=0)])[0].successful


def test_imu_filter_diagnostics_count_skipped_samples_and_the_covariance_is_3x3():
    from balancebot_control.imu_filter_node import ImuFilterNode

    with ros_context() as (ctx, ex):
        probe, diags = _diag_probe(ctx)
        raw = probe.publisher(Imu, 'imu/data_raw')
        out = probe.listen(Imu, 'imu/data')
        ex.add_node(probe.node)
        node = ImuFilterNode(context=ctx)
        ex.add_node(node)
        name = 'imu_filter: tilt filter'
        assert spin_until(ex, lambda: raw.get_subscription_count() > 0)
        good = _raw_imu(0)
        good.angular_velocity_covariance = [4e-4, 1e-5, 2e-5, 1e-5, 9e-4, 3e-5, 2e-5, 3e-5, 5e-4]
        raw.publish(good)
        raw.publish(_raw_imu(10_000_000, gy=math.nan))
        assert spin_until(ex, lambda: node.skipped == 1 and out)
        node.diagnostics.publish_update()
        assert spin_until(ex, lambda: _latest(diags, name) is not None)
        status = _latest(diags, name)
        assert status.level == DiagnosticStatus.WARN
        values = status_values(status)
        assert values['skipped_non_finite'] == '1' and values['filtered'] == '1'
        # x and z: the raw gyro's rows; y: the filter's rate variance, uncorrelated.
        cov = list(out[0].angular_velocity_covariance)
        assert cov[0] == 4e-4 and cov[8] == 5e-4 and cov[2] == cov[6] == 2e-5
        assert cov[1] == cov[3] == cov[5] == cov[7] == 0.0
        assert cov[4] == pytest.approx(node._estimator.filter.covariance[1, 1])
        node.diagnostics.publish_update()   # nothing new skipped: OK again
        assert spin_until(ex, lambda: _latest(diags, name).level == DiagnosticStatus.OK)


def test_replay_clock_makes_recorded_stamps_fresh_for_the_stale_check():
    """use_sim_time + a replayed /clock: max_age_s measures against the recording's time."""
    from balancebot_control.imu_filter_node import ImuFilterNode

    with ros_context() as (ctx, ex):
        probe = Probe(ctx)
        raw = probe.publisher(Imu, 'imu/data_raw')
        clock = probe.publisher(Clock, '/clock', command_qos())
        out = probe.listen(Imu, 'imu/data')
        ex.add_node(probe.node)
        node = ImuFilterNode(context=ctx, parameter_overrides=_params(
            max_age_s=0.2, use_sim_time=True))
        ex.add_node(node)
        assert spin_until(ex, lambda: raw.get_subscription_count()
                          and clock.get_subscription_count())
        t = 1_700_000_000 * 10**9    # a robot recording's host-mapped stamps
        clock.publish(Clock(clock=_time(t + 50_000_000)))
        assert spin_until(ex, lambda: node.get_clock().now().nanoseconds == t + 50_000_000)
        raw.publish(_raw_imu(t))                      # 0.05 s old in the replay: fresh
        assert spin_until(ex, lambda: len(out) == 1)
        clock.publish(Clock(clock=_time(t + 1_010_000_000)))
        assert spin_until(ex, lambda: node.get_clock().now().nanoseconds > t + 10**9)
        raw.publish(_raw_imu(t + 10_000_000))         # 1 s old: still refused
        assert spin_until(ex, lambda: node.skip_counts['stale'] == 1)
        assert len(out) == 1


def _time(t_ns):
    from builtin_interfaces.msg import Time

    sec, nanosec = divmod(t_ns, 10**9)
    return Time(sec=sec, nanosec=nanosec)


def test_plant_diagnostics_carry_the_episode_status_and_command_timeouts():
    from balancebot_sim.plant_node import PlantNode

    with ros_context() as (ctx, ex):
        probe, diags = _diag_probe(ctx)
        raw = probe.listen(Imu, 'imu/data_raw')
        status = probe.listen(String, 'plant/episode_status', latched_qos())
        cmd = probe.publisher(WrenchStamped, 'wheel_torque_cmd', command_qos())
        ex.add_node(probe.node)
        plant = PlantNode(context=ctx, parameter_overrides=_params(
            mode='realtime', command_timeout_s=0.05, duration_s=5.0, initial_tilt_deg=0.0))
        ex.add_node(plant)
        name = 'plant: simulated plant'
        assert spin_until(ex, lambda: raw and cmd.get_subscription_count() > 0)
        # Covariances from the scenario's sensor noise (case1: sigma 0.03).
        assert list(raw[0].angular_velocity_covariance) == pytest.approx(
            [0.03 ** 2, 0, 0, 0, 0.03 ** 2, 0, 0, 0, 0.03 ** 2])
        assert raw[0].linear_acceleration_covariance[4] == pytest.approx((0.03 * 9.8) ** 2)
        cmd.publish(make_wrench(plant._stamp_ns, 0.0))  # arms the real-time clock, then silence
        assert spin_until(ex, lambda: plant._timeouts > 3)
        plant.diagnostics.publish_update()
        assert spin_until(ex, lambda: _latest(diags, name) is not None
                          and _latest(diags, name).level == DiagnosticStatus.WARN)
        values = status_values(_latest(diags, name))
        assert int(values['command_timeouts']) > 3 and values['state'] == 'running'
        assert values['mode'] == 'realtime' and 'latency_ms.p99' in values
        # The same key/values as the JSON status (which stays for compatibility).
        assert set(flatten(json.loads(status[-1].data))) == set(values)


def test_tuner_diagnostics_carry_its_state():
    from balancebot_tuner.tuner_node import TunerNode

    with ros_context() as (ctx, ex):
        probe, diags = _diag_probe(ctx)
        ex.add_node(probe.node)
        tuner = TunerNode(context=ctx)
        ex.add_node(tuner)
        name = 'tuner: tuning'
        assert spin_until(ex, lambda: _latest(diags, name) is not None)
        status = _latest(diags, name)
        assert status.level == DiagnosticStatus.OK
        assert status_values(status)['state'] == 'idle'
        tuner._publish({'state': 'failed', 'message': 'graph lost'})
        assert spin_until(ex, lambda: _latest(diags, name).level == DiagnosticStatus.ERROR)
        assert _latest(diags, name).message == 'failed: graph lost'


@pytest.mark.parametrize('value', [math.nan, math.inf])
def test_plant_ignores_a_non_finite_command(value):
    from balancebot_sim.plant_node import PlantNode

    with ros_context() as (ctx, ex):
        probe = Probe(ctx)
        raw = probe.listen(Imu, 'imu/data_raw')
        cmd = probe.publisher(WrenchStamped, 'wheel_torque_cmd', command_qos())
        ex.add_node(probe.node)
        plant = PlantNode(context=ctx, parameter_overrides=_params(duration_s=0.05))
        ex.add_node(plant)
        assert spin_until(ex, lambda: raw and cmd.get_subscription_count() > 0)
        cmd.publish(make_wrench(0, value))
        spin_for(ex, 0.3)
        assert plant._sim.k == 0                    # not stepped on a non-finite torque
        cmd.publish(make_wrench(0, 0.1))
        assert spin_until(ex, lambda: plant._sim.k == 1)
        assert plant._sim.applied_torque_nm == pytest.approx(0.1)
