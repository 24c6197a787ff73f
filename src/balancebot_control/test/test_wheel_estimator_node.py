"""wheel_estimator node composed in-process with real rclpy: estimated joint_states = the core."""

from __future__ import annotations

import math

import numpy as np
import pytest
from balancebot_bringup.testing import Probe, ros_context, spin_for, spin_until, stamp_ns
from balancebot_control.estimation import StateEstimator
from balancebot_control.ros_conversions import (
    WHEEL_JOINTS,
    command_qos,
    make_wrench,
    pitch_to_quaternion,
    set_stamp,
)
from balancebot_sim.scenario import load_scenario
from balancebot_sim.simulator import Simulator
from geometry_msgs.msg import WrenchStamped
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import Trigger

pytestmark = pytest.mark.ros
TS_NS = 10_000_000
N = 25


def _reference(n):
    """Core episode without encoders: (theta, theta_dot, command, x, x_dot) per sample."""
    sc = load_scenario('case1', {'sensors.encoders': False})
    sim = Simulator(sc, rng=np.random.default_rng(2))
    est = StateEstimator(sc)
    rows, u = [], None
    sample = sim.sample
    for _ in range(n):
        obs = est.update(sample, u)
        u = 12.0 * obs.theta_rad + 1.5 * obs.theta_dot_radps + 0.3 * math.sin(9.0 * obs.t_s)
        rows.append((obs.theta_rad, obs.theta_dot_radps, u, obs.x_m, obs.x_dot_mps))
        sample = sim.step(u)
    return rows, sc.plant.wheel_radius_m


def _imu(k, theta, theta_dot):
    msg = Imu()
    set_stamp(msg.header, k * TS_NS)
    q = pitch_to_quaternion(theta)
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = q
    msg.angular_velocity.y = theta_dot
    return msg


def _answers(box, k):
    return [m for m in box if stamp_ns(m.header) == k * TS_NS]


def _graph(ctx, ex, **params):
    """Probe (joint_states box, imu/data and wheel_torque_cmd publishers) + the node, matched."""
    from balancebot_control.wheel_estimator_node import WheelEstimatorNode

    probe = Probe(ctx)
    box = probe.listen(JointState, 'joint_states')
    pubs = (probe.publisher(Imu, 'imu/data'),
            probe.publisher(WrenchStamped, 'wheel_torque_cmd', command_qos()))
    ex.add_node(probe.node)
    node = WheelEstimatorNode(context=ctx, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()])
    ex.add_node(node)
    assert spin_until(ex, lambda: all(p.get_subscription_count() for p in pubs)
                      and probe.node.count_publishers('joint_states'))
    return probe, node, box, pubs


def test_joint_states_reproduce_the_core_and_wait_for_the_command():
    rows, r = _reference(N)
    with ros_context() as (ctx, ex):
        probe, node, joints, (imu, cmd) = _graph(ctx, ex, scenario='case1', sample_grid_s=0.01)
        for k, (theta, theta_dot, _u, x, x_dot) in enumerate(rows):
            if k in (3, 11):
                # The sample comes before the command it needs: no answer until it arrives.
                imu.publish(_imu(k, theta, theta_dot))
                spin_for(ex, 0.1)
                assert not _answers(joints, k)
                cmd.publish(make_wrench((k - 1) * TS_NS, rows[k - 1][2]))
            else:
                if k:
                    cmd.publish(make_wrench((k - 1) * TS_NS, rows[k - 1][2]))
                    spin_for(ex, 0.02)
                imu.publish(_imu(k, theta, theta_dot))
            assert spin_until(ex, lambda k=k: _answers(joints, k))
            out = _answers(joints, k)[0]
            assert list(out.name) == list(WHEEL_JOINTS)
            # What the branch/classical nodes' odometry reads back: x = r (phi + theta).
            assert r * (out.position[0] + theta) == pytest.approx(x, abs=1e-9)
            assert r * (out.velocity[1] + theta_dot) == pytest.approx(x_dot, abs=1e-9)
        assert abs(rows[-1][4]) > 1e-3                 # the estimate did move
        assert node.late_commands == 0
        # A re-sent sample is answered from the cache.
        k = N - 1
        imu.publish(_imu(k, rows[k][0], rows[k][1]))
        assert spin_until(ex, lambda: len(_answers(joints, k)) == 2)
        assert list(_answers(joints, k)[1].position) == list(_answers(joints, k)[0].position)
        # Non-finite input is dropped, counted in the diagnostics.
        imu.publish(_imu(N, math.nan, 0.0))
        cmd.publish(make_wrench(N * TS_NS, math.inf))
        assert spin_until(ex, lambda: node.dropped == 2)
        level, _, values = node.diagnostic_status()
        assert level != 'OK' and values['dropped'] == 2
        # ~/reset: the next sample starts again from the scenario's initial state.
        probe.call(ex, Trigger, 'wheel_estimator/reset', Trigger.Request())
        imu.publish(_imu(40, 0.1, 0.5))
        assert spin_until(ex, lambda: _answers(joints, 40))
        out = _answers(joints, 40)[0]
        assert r * (out.position[0] + 0.1) == pytest.approx(0.0, abs=1e-12)
        assert r * (out.velocity[0] + 0.5) == pytest.approx(0.0, abs=1e-12)


def test_without_waiting_a_missing_command_uses_the_newest():
    with ros_context() as (ctx, ex):
        _, node, joints, (imu, cmd) = _graph(ctx, ex, wait_for_command=False)
        imu.publish(_imu(0, 0.0, 0.0))
        assert spin_until(ex, lambda: _answers(joints, 0))
        cmd.publish(make_wrench(0, 1.0))
        spin_for(ex, 0.05)
        imu.publish(_imu(2, 0.0, 0.0))          # sample 1 lost; its command never came
        assert spin_until(ex, lambda: _answers(joints, 2))
        sc = load_scenario('case1')
        # dt = 0.02 s with the newest command (1 N*m, stamped 0): x_dot = dt u / (r a).
        expected = 0.02 * 1.0 / sc.plant.wheel_radius_m / sc.plant.translating_mass
        assert node.core.x_dot_mps == pytest.approx(expected, rel=1e-9)
