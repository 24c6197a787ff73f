"""Yaw torque through the fusion: the core (no ROS) and the fusion node with real rclpy."""

from __future__ import annotations

import math

import pytest
from balancebot_control.fusion import FusionError, NewestYawTorque, TorqueFusion
from balancebot_control.ros_conversions import (
    command_qos,
    make_wrench,
    pitch_to_quaternion,
    set_stamp,
)
from sensor_msgs.msg import Imu

MS = 1_000_000
TS_NS = 10 * MS


def test_newest_yaw_torque_by_stamp_and_age():
    hold = NewestYawTorque(0.5)
    assert hold.at(0) == 0.0                       # nothing yet
    hold.offer(0, 0.2)
    hold.offer(TS_NS, 0.3)
    assert hold.at(0) == 0.2                       # never a command from a later sample
    assert hold.at(TS_NS) == 0.3
    assert hold.at(5 * TS_NS) == 0.3               # the newest one, 40 ms old
    assert hold.at(TS_NS + 499 * MS) == 0.3
    assert hold.at(TS_NS + 500 * MS) == 0.0        # 0.5 s old: stale
    hold.offer(TS_NS, -0.1)                        # a repeated stamp replaces the value
    assert hold.at(TS_NS) == -0.1
    hold.offer(0, 0.7)                             # time went backwards: a new episode
    assert hold.at(TS_NS) == 0.7
    hold.reset()
    assert hold.at(TS_NS) == 0.0
    with pytest.raises(FusionError, match='max_age_s must be finite and > 0'):
        NewestYawTorque(0.0)
    with pytest.raises(FusionError, match='yaw torque must be finite'):
        hold.offer(0, math.nan)


def test_fusion_clamps_the_yaw_torque_to_the_headroom_and_zeroes_it_when_fallen():
    core = TorqueFusion(0.7, 2.0, math.radians(45.0))
    assert core.yaw_torque(0.5, 0.3) == 0.3
    assert core.yaw_torque(1.5, 0.9) == pytest.approx(0.5)     # each wheel <= 1 N*m
    assert core.yaw_torque(-1.5, -0.9) == pytest.approx(-0.5)
    assert core.yaw_torque(2.0, 0.4) == 0.0                    # the total takes everything
    core.fuse(0.0, 0.0, math.radians(60.0))
    assert core.fallen and core.yaw_torque(0.0, 0.3) == 0.0
    core.reset()
    assert core.yaw_torque(0.0, 0.3) == 0.3


def _filtered_imu(t_ns, theta):
    msg = Imu()
    set_stamp(msg.header, t_ns)
    o = msg.orientation
    o.x, o.y, o.z, o.w = pitch_to_quaternion(theta)
    return msg


@pytest.mark.ros
@pytest.mark.parametrize('paired', [False, True])
def test_fusion_node_passes_clamps_and_zeroes_the_yaw_torque(paired):
    from balancebot_bringup.testing import Probe, ros_context, spin_for, spin_until, stamp_ns
    from balancebot_control.fusion_node import FusionNode
    from geometry_msgs.msg import WrenchStamped
    from rclpy.parameter import Parameter

    with ros_context() as (ctx, ex):
        probe = Probe(ctx)
        out = probe.listen(WrenchStamped, 'wheel_torque_cmd', command_qos())
        ut = probe.publisher(WrenchStamped, 'u_theta', command_qos())
        ux = probe.publisher(WrenchStamped, 'u_x', command_qos())
        yaw = probe.publisher(WrenchStamped, 'yaw_torque_cmd', command_qos())
        imu = probe.publisher(Imu, 'imu/data')
        ex.add_node(probe.node)
        node = FusionNode(context=ctx, parameter_overrides=[
            Parameter('stale_timeout_s', value=1.0), Parameter('torque_limit_nm', value=2.0),
            Parameter('yaw_paired', value=paired)])
        ex.add_node(node)
        assert spin_until(ex, lambda: imu.get_subscription_count() > 0
                          and yaw.get_subscription_count() > 0
                          and ux.get_subscription_count() > 0)

        def sample(k, u, dtau, theta=0.0):
            """Branch outputs u for sample k (fused: u), the yaw command first (or None)."""
            t = k * TS_NS
            if dtau is not None:
                yaw.publish(make_wrench(t, 0.0, torque_z=dtau))
                spin_for(ex, 0.05)   # unpaired: the yaw command is there before the branches
            ut.publish(make_wrench(t, u))
            ux.publish(make_wrench(t, u))
            imu.publish(_filtered_imu(t, theta))
            assert spin_until(ex, lambda: any(stamp_ns(m.header) == t for m in out), 5.0)
            return next(m for m in out if stamp_ns(m.header) == t).wrench.torque

        got = sample(0, 0.5, 0.3)                  # passed through
        assert (got.y, got.z) == (pytest.approx(0.5), 0.3)
        got = sample(1, 1.5, 0.9)                  # clamped: |dtau| <= 2 - 1.5
        assert (got.y, got.z) == (pytest.approx(1.5), pytest.approx(0.5))
        if not paired:
            # No new yaw command: the last one (sample 1) is used while younger than 0.5 s ...
            assert sample(10, 0.0, None).z == 0.9
            # ... and zero once it is 0.5 s old (stamp time).
            assert sample(51, 0.0, None).z == 0.0
        # A non-finite torque.z is skipped and counted.
        yaw.publish(make_wrench(60 * TS_NS, 0.0, torque_z=math.nan))
        assert spin_until(ex, lambda: node.skipped_yaw_inputs == 1)
        status = node.diagnostic_status()
        assert status[2]['skipped_yaw_inputs'] == 1 and status[0] == 'warn'
        # Stale inputs (u_x of sample 65 never comes): the cutoff's zero command has no yaw.
        t = 65 * TS_NS
        yaw.publish(make_wrench(t, 0.0, torque_z=0.3))
        ut.publish(make_wrench(t, 0.5))
        imu.publish(_filtered_imu(t, 0.0))
        assert spin_until(ex, lambda: any(stamp_ns(m.header) == t for m in out), 5.0)
        got = next(m for m in out if stamp_ns(m.header) == t).wrench.torque
        assert (got.y, got.z) == (0.0, 0.0) and node.stale_cutoffs == 1
        # Fallen: the yaw torque is zero too.
        got = sample(70, 0.5, 0.3, theta=math.radians(60.0))
        assert (got.y, got.z) == (0.0, 0.0)
        assert node.core.fallen
