"""odometry node with real rclpy (private Context, EventsExecutor by default): odom, TF, QoS."""

from __future__ import annotations

import math

import numpy as np
import pytest
from balancebot_control.odometry import RobotOdometry
from balancebot_control.odometry_node import OdometryNode
from balancebot_control.ros_conversions import (
    command_qos,
    fill_filtered_imu,
    set_stamp,
    stamp_key,
)
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import Trigger

from balancebot_control import odometry_node
from balancebot_node_helpers import node_main

pytestmark = pytest.mark.ros
MS = 1_000_000


@pytest.fixture
def ros():
    """A private context, an executor (BALANCEBOT_EXECUTOR, else events) and a probe node."""
    with node_main.ros_context() as (ctx, ex):
        probe = Node('odometry_probe', context=ctx)
        ex.add_node(probe)
        yield ctx, ex, probe


def _spin_until(ex, done, timeout_s=10.0):
    return node_main.spin_until(ex, done, timeout_s, period_s=0.02)


def _imu(t_ns, theta, rate, angle_var=1e-6, rate_var=4e-4):
    msg = Imu()
    set_stamp(msg.header, t_ns)
    msg.header.frame_id = 'imu_link'
    fill_filtered_imu(msg, theta, rate, angle_var, rate_var)
    return msg


def _joints(t_ns, angle, rate):
    msg = JointState()
    set_stamp(msg.header, t_ns)
    msg.name = ['right_wheel_joint', 'left_wheel_joint']   # order-independent lookup
    msg.position = [angle[1], angle[0]]
    msg.velocity = [rate[1], rate[0]]
    return msg


def _setup(ctx, ex, probe, **params):
    got = []
    probe.create_subscription(Odometry, 'odom', got.append, command_qos())
    imu = probe.create_publisher(Imu, 'imu/data', qos_profile_sensor_data)
    joints = probe.create_publisher(JointState, 'joint_states', qos_profile_sensor_data)
    node = OdometryNode(context=ctx, parameter_overrides=[Parameter(k, value=v)
                                                          for k, v in params.items()])
    ex.add_node(node)
    assert _spin_until(ex, lambda: imu.get_subscription_count() and joints.get_subscription_count()
                       and node._pub.get_subscription_count())
    return node, imu, joints, got


def test_odom_pairs_by_stamp_and_matches_the_core(ros):
    ctx, ex, probe = ros
    node, imu, joints, got = _setup(ctx, ex, probe)
    core = RobotOdometry(0.04, 0.14, noise=node.odometry.noise, yaw_mode='differential')
    assert node.odometry.yaw_mode == 'differential'   # the node's default: the plant turns
    samples = [(k * 10 * MS, 0.05 * k, 0.3, (2.0 * k, 2.0 * k), (20.0, 20.0)) for k in range(5)]
    for t, theta, rate, angle, wrate in samples:
        joints.publish(_joints(t, angle, wrate))   # joints first, imu second: still paired
        imu.publish(_imu(t, theta, rate))
        assert _spin_until(ex, lambda t=t: any(stamp_key(m.header) == t for m in got))
    assert [stamp_key(m.header) for m in got] == [s[0] for s in samples]
    for msg, (_, theta, rate, angle, wrate) in zip(got, samples, strict=True):
        est = core.update(angle, wrate, theta, rate, theta_var=1e-6, theta_dot_var=4e-4)
        assert msg.header.frame_id == 'odom' and msg.child_frame_id == 'base_link'
        p = msg.pose.pose
        assert (p.position.x, p.position.y, p.position.z) == est.position
        o = p.orientation
        assert 2.0 * math.atan2(o.y, o.w) == pytest.approx(theta, abs=1e-12)
        assert msg.twist.twist.linear.x == est.linear_velocity[0]
        assert msg.twist.twist.angular.y == rate
        np.testing.assert_array_equal(np.reshape(msg.pose.covariance, (6, 6)),
                                      est.pose_covariance)
        np.testing.assert_array_equal(np.reshape(msg.twist.covariance, (6, 6)),
                                      est.twist_covariance)
        assert msg.pose.covariance[4 * 6 + 4] == pytest.approx(1e-6)   # pitch: the filter's P
    assert got[-1].pose.pose.position.x == pytest.approx(0.04 * (8.0 + 0.2))


def test_odom_heading_from_the_wheel_difference(ros):
    """The right wheel ahead: a left turn, yaw > 0, y > 0, twist angular.z = the yaw rate."""
    ctx, ex, probe = ros
    node, imu, joints, got = _setup(ctx, ex, probe)
    r, d = 0.04, 0.14
    w_l, w_r = 10.0, 14.0
    for k in range(20):
        t = k * 10 * MS
        joints.publish(_joints(t, (w_l * k * 0.01, w_r * k * 0.01), (w_l, w_r)))
        imu.publish(_imu(t, 0.0, 0.0))
        assert _spin_until(ex, lambda t=t: any(stamp_key(m.header) == t for m in got))
    last = got[-1]
    yaw_rate = r * (w_r - w_l) / d
    assert last.twist.twist.angular.z == pytest.approx(yaw_rate)
    o = last.pose.pose.orientation
    yaw = math.atan2(2 * (o.x * o.y + o.z * o.w), 1 - 2 * (o.y * o.y + o.z * o.z))
    assert yaw == pytest.approx(yaw_rate * 0.19)
    p = last.pose.pose.position
    # An arc of radius D/2 (wR + wL)/(wR - wL) from the origin heading +x, turning left.
    radius = 0.5 * d * (w_r + w_l) / (w_r - w_l)
    assert p.y > 0.0
    assert math.hypot(p.x, p.y - radius) == pytest.approx(radius, rel=1e-4)
    cov = np.reshape(last.pose.covariance, (6, 6))
    assert 0.0 < cov[5, 5] < 1.0 and 0.0 < cov[1, 1] < 1.0     # measured, not "unknown"
    assert node.published == 20


def test_repeated_stamp_is_not_published_twice_and_time_going_back_restarts(ros):
    ctx, ex, probe = ros
    node, imu, joints, got = _setup(ctx, ex, probe, odometry_origin='start')
    for t, angle in ((0, 0.0), (10 * MS, 5.0)):
        joints.publish(_joints(t, (angle, angle), (0.0, 0.0)))
        imu.publish(_imu(t, 0.0, 0.0))
        assert _spin_until(ex, lambda t=t: any(stamp_key(m.header) == t for m in got))
    assert got[-1].pose.pose.position.x == pytest.approx(0.2)
    # The lockstep plant re-sends the newest sample: no second odom for it.
    joints.publish(_joints(10 * MS, (5.0, 5.0), (0.0, 0.0)))
    imu.publish(_imu(10 * MS, 0.0, 0.0))
    node_main.spin_until(ex, lambda: False, 0.3, period_s=0.02)
    assert len(got) == 2 and node.published == 2
    # Stamp 0 again: the plant restarted its episode; origin 'start' puts it back at x0 = 0.
    joints.publish(_joints(0, (9.0, 9.0), (0.0, 0.0)))
    imu.publish(_imu(0, 0.0, 0.0))
    assert _spin_until(ex, lambda: len(got) == 3)
    assert got[-1].pose.pose.position.x == 0.0
    reset = probe.create_client(Trigger, 'odometry/reset')
    assert _spin_until(ex, reset.service_is_ready)
    future = reset.call_async(Trigger.Request())
    assert _spin_until(ex, future.done) and future.result().success


def test_bad_samples_are_skipped_with_a_warning(ros):
    ctx, ex, probe = ros
    _node, imu, joints, got = _setup(ctx, ex, probe)
    joints.publish(_joints(0, (0.0, 0.0), (0.0, 0.0)))
    imu.publish(_imu(0, math.nan, 0.0))
    bad = JointState()
    bad.name = ['left_wheel_joint']
    bad.position, bad.velocity = [0.0], [0.0]
    joints.publish(bad)
    node_main.spin_until(ex, lambda: False, 0.3, period_s=0.02)
    assert got == []
    joints.publish(_joints(10 * MS, (1.0, 1.0), (0.0, 0.0)))
    imu.publish(_imu(10 * MS, 0.0, 0.0))
    assert _spin_until(ex, lambda: len(got) == 1)


def test_parameters_are_validated_and_noise_is_live(ros):
    ctx, ex, _probe = ros
    node = OdometryNode(context=ctx)
    ex.add_node(node)
    # Default angle noise: the scenario encoder's quantization (2200 counts per turn).
    assert node.get_parameter('wheel_angle_std_rad').value == pytest.approx(
        2 * math.pi / 2200 / math.sqrt(12))
    res = node.set_parameters([Parameter('slip_variance_per_m', value=-1.0)])[0]
    assert not res.successful
    res = node.set_parameters([Parameter('slip_variance_per_m', value=2)])[0]   # int accepted
    assert res.successful and node.odometry.noise.slip_variance_per_m == 2.0
    assert not node.set_parameters([Parameter('yaw_mode', value='planar')])[0].successful
    # auto (default): differential with encoders, planar without (equal virtual wheels).
    assert node.odometry.yaw_mode == 'differential'
    blind = OdometryNode('odometry_blind', context=ctx, parameter_overrides=[
        Parameter('scenario', value='case1-encoderless')])
    assert blind.odometry.yaw_mode == 'planar'
    blind.destroy_node()
    with pytest.raises(ValueError, match='yaw_mode'):
        OdometryNode('odometry_bad', context=ctx,
                     parameter_overrides=[Parameter('yaw_mode', value='spin')])
    with pytest.raises(ValueError, match='odometry_origin'):
        OdometryNode('odometry_bad2', context=ctx,
                     parameter_overrides=[Parameter('odometry_origin', value='gps')])
    for name in node._parameters:
        if name != 'use_sim_time':
            assert node.describe_parameter(name).description.strip(), name


def test_tf_follows_what_the_install_provides(ros):
    """pip-only: no tf2_msgs, so no /tf publisher; the transform itself is still well formed."""
    ctx, ex, _probe = ros
    node = OdometryNode(context=ctx)
    ex.add_node(node)
    try:
        import tf2_msgs.msg  # noqa: F401
        have_tf2 = True
    except ImportError:
        have_tf2 = False
    assert odometry_node.tf_available() == have_tf2
    assert (node._tf_pub is not None) == have_tf2
    topics = dict(node.get_topic_names_and_types())
    assert ('/tf' in topics) == have_tf2
    msg = Odometry()
    set_stamp(msg.header, 30 * MS)
    msg.header.frame_id, msg.child_frame_id = 'odom', 'base_link'
    msg.pose.pose.position.x, msg.pose.pose.position.z = 0.3, 0.04
    msg.pose.pose.orientation.y, msg.pose.pose.orientation.w = math.sin(0.05), math.cos(0.05)
    tf = node.transform(msg)
    assert (tf.header.frame_id, tf.child_frame_id) == ('odom', 'base_link')
    assert stamp_key(tf.header) == 30 * MS
    assert (tf.transform.translation.x, tf.transform.translation.z) == (0.3, 0.04)
    assert tf.transform.rotation.y == math.sin(0.05)
    off = OdometryNode('odometry_no_tf', context=ctx,
                       parameter_overrides=[Parameter('publish_tf', value=False)])
    assert off._tf_pub is None
