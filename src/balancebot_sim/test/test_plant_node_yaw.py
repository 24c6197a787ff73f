"""Plant node with a yaw torque (torque.z): it turns, the ground truth and the pose show it."""

from __future__ import annotations

import math

import pytest
from balancebot_bringup.testing import Probe, ros_context, spin_for, spin_until, stamp_ns
from balancebot_control.ros_conversions import command_qos, make_wrench
from balancebot_sim.plant_node import (
    TRUTH_QOS,
    odometry_msg_from_state,
    odometry_state,
    odometry_yaw,
    quaternion_yaw_pitch,
    yaw_pitch_quaternion,
)
from balancebot_sim.scenario import load_scenario
from balancebot_sim.simulator import Simulator
from geometry_msgs.msg import PoseStamped, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter

TS_NS = 10_000_000


def _quat_yaw(q):
    """Heading of the body x axis projected on the ground, from any quaternion (x, y, z, w)."""
    x, y, z, w = q
    return math.atan2(2 * (x * y + z * w), 1 - 2 * (y * y + z * z))


@pytest.mark.parametrize('yaw', [0.3, -2.0, 3.5, -7.0])
def test_yaw_pitch_quaternion_round_trip(yaw):
    theta = 0.2
    q = yaw_pitch_quaternion(yaw, theta)
    assert math.fsum(v * v for v in q) == pytest.approx(1.0, abs=1e-15)
    want = math.remainder(yaw, 2 * math.pi)
    assert _quat_yaw(q) == pytest.approx(want, abs=1e-12)
    got_yaw, got_theta = quaternion_yaw_pitch(*q)
    assert got_yaw == pytest.approx(want, abs=1e-12)
    assert got_theta == pytest.approx(theta, abs=1e-15)
    # Yaw 0: the pitch-only quaternion, decoded exactly.
    assert yaw_pitch_quaternion(0.0, theta)[0] == yaw_pitch_quaternion(0.0, theta)[2] == 0.0
    msg = odometry_msg_from_state(0, [0.1, 0.2, theta, 0.3])
    assert odometry_state(msg) == (0.1, 0.2, theta, 0.3)
    assert odometry_yaw(msg) == (0.0, 0.0)


@pytest.mark.ros
def test_plant_turns_left_under_a_positive_yaw_torque():
    from balancebot_sim.plant_node import PlantNode

    steps, total, dtau = 40, 0.05, 0.01
    with ros_context() as (ctx, ex):
        probe = Probe(ctx)
        truth = probe.listen(Odometry, 'plant/ground_truth', TRUTH_QOS)
        pose = probe.listen(PoseStamped, 'plant/ground_truth_pose', TRUTH_QOS)
        applied = probe.listen(WrenchStamped, 'plant/applied_torque', TRUTH_QOS)
        cmd = probe.publisher(WrenchStamped, 'wheel_torque_cmd', command_qos())
        ex.add_node(probe.node)
        plant = PlantNode(context=ctx, parameter_overrides=[
            Parameter('duration_s', value=1.0), Parameter('initial_tilt_deg', value=0.0)])
        ex.add_node(plant)
        assert spin_until(ex, lambda: truth and pose)
        # A non-finite yaw torque is ignored: the plant does not step.
        cmd.publish(make_wrench(0, total, torque_z=math.nan))
        spin_for(ex, 0.2)
        assert plant._sim.k == 0
        for k in range(steps):
            assert spin_until(ex, lambda k=k: plant._stamp_ns == k * TS_NS)
            cmd.publish(make_wrench(k * TS_NS, total, torque_z=dtau))
        assert spin_until(ex, lambda: len(truth) > steps and len(pose) > steps
                          and len(applied) >= steps)
        sim = plant._sim
        assert sim.k == steps
    # The same commands straight into the core: the node's ground truth is that trajectory.
    ref = Simulator(load_scenario('case1', {'duration_s': 1.0,
                                            'initial_state': {'theta_deg': 0.0}}))
    states = [(ref.state.tolist(), ref.yaw_rad, ref.yaw_rate_radps, ref.position_xy_m)]
    for _ in range(steps):
        ref.step(total, dtau)
        states.append((ref.state.tolist(), ref.yaw_rad, ref.yaw_rate_radps, ref.position_xy_m))
    truth = sorted(truth, key=lambda m: stamp_ns(m.header))
    pose = sorted(pose, key=lambda m: stamp_ns(m.header))
    assert [stamp_ns(m.header) for m in truth] == [k * TS_NS for k in range(steps + 1)]
    for msg, p, (state, yaw, rate, xy) in zip(truth, pose, states, strict=True):
        got = odometry_state(msg)
        assert got[0] == state[0] and got[2] == pytest.approx(state[2], abs=1e-15)
        got_yaw, got_rate = odometry_yaw(msg)
        want_yaw = math.remainder(yaw, 2 * math.pi)   # the quaternion's yaw is wrapped
        assert got_rate == rate and got_yaw == pytest.approx(want_yaw, abs=1e-12)
        assert p.header.frame_id == 'odom'
        assert (p.pose.position.x, p.pose.position.y) == xy
        assert _quat_yaw((p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z,
                          p.pose.orientation.w)) == pytest.approx(want_yaw, abs=1e-12)
    # Positive dtau = tau_R - tau_L turns left: yaw rate > 0, the path bends towards +y.
    final_yaw, final_rate = odometry_yaw(truth[-1])
    assert final_rate > 0.1 and final_yaw > 0.0
    assert pose[-1].pose.position.x > 0.0 and pose[-1].pose.position.y > 0.0
    assert all(m.wrench.torque.z > 0.0 for m in applied)
