"""Message conversions and stamp pairing (no running ROS graph)."""

from __future__ import annotations

import math

import pytest
from balancebot_control.ros_conversions import (
    ConversionError,
    PairedInputs,
    grid_seconds,
    joint_arrays,
    pitch_to_quaternion,
    quaternion_to_pitch,
    seconds_to_ns,
)
from hypothesis import given
from hypothesis import strategies as st


@given(st.floats(min_value=-1.55, max_value=1.55, allow_nan=False, allow_subnormal=False))
def test_pitch_crosses_the_quaternion_exactly(theta):
    q = pitch_to_quaternion(theta)
    assert quaternion_to_pitch(*q) == theta
    assert abs(q[1] ** 2 + q[3] ** 2 - 1.0) < 1e-15
    assert q[0] == q[2] == 0.0


@given(st.floats(min_value=-2.2e-308, max_value=2.2e-308, allow_nan=False))
def test_pitch_of_a_subnormal_tilt_is_off_by_at_most_one_subnormal_step(theta):
    # Below 2.2e-308 theta/2 is not always representable (2 atan2(y, 1) = 2 y is even in units
    # of 5e-324): exactness is not possible there; the error stays one step of 5e-324.
    q = pitch_to_quaternion(theta)
    assert abs(quaternion_to_pitch(*q) - theta) <= 5e-324


def test_general_quaternion_pitch_uses_the_euler_formula():
    # 90 deg yaw then 0.2 rad pitch: pitch from asin(2 (w y - z x)).
    cy, sy = math.cos(math.pi / 4), math.sin(math.pi / 4)
    cp, sp = math.cos(0.1), math.sin(0.1)
    x, y, z, w = -sy * sp, cy * sp, sy * cp, cy * cp
    assert quaternion_to_pitch(x, y, z, w) == pytest.approx(0.2)


@pytest.mark.parametrize('ts', [0.01, 0.005, 0.004])
def test_grid_seconds_gives_back_the_simulator_float(ts):
    for k in (0, 1, 3, 7, 49, 333, 999, 12345):
        t = k * ts  # what balancebot_sim.simulator computes
        assert grid_seconds(seconds_to_ns(t), ts) == t
    assert grid_seconds(1_500_000_000, 0.0) == 1.5


def test_joint_arrays_finds_joints_by_name_and_names_what_is_missing():
    from sensor_msgs.msg import JointState

    msg = JointState()
    msg.name = ['right_wheel_joint', 'left_wheel_joint']
    msg.position = [2.0, 1.0]
    msg.velocity = [20.0, 10.0]
    angles, rates = joint_arrays(msg)
    assert list(angles) == [1.0, 2.0] and list(rates) == [10.0, 20.0]
    msg.name = ['left_wheel_joint', 'caster']
    with pytest.raises(ConversionError, match='right_wheel_joint'):
        joint_arrays(msg)


def _pairer(out, warnings, restarts):
    return PairedInputs(('a', 'b'), lambda key, parts: (key, parts['a'] + parts['b']),
                        out.append, warnings.append, on_restart=lambda: restarts.append(1))


def test_pairing_answers_once_per_stamp_and_repeats_from_the_cache():
    out, warnings, restarts = [], [], []
    p = _pairer(out, warnings, restarts)
    p.offer('a', 0, 1.0)
    assert out == []
    p.offer('b', 0, 2.0)
    assert out == [(0, 3.0)]
    p.offer('a', 0, 99.0)  # the lockstep plant re-sent sample 0: cached answer, no recompute
    assert out == [(0, 3.0), (0, 3.0)]
    p.offer('b', 10, 1.0)
    p.offer('a', 20, 1.0)
    p.offer('b', 20, 1.0)
    assert out[-1] == (20, 2.0)
    assert p.pending_slots(10) == ['a', 'b']  # older incomplete stamps were dropped
    assert restarts == [] and warnings == []


def test_pairing_restarts_when_time_goes_back():
    out, warnings, restarts = [], [], []
    p = _pairer(out, warnings, restarts)
    for k in (0, 10, 20):
        p.offer('a', k, 1.0)
        p.offer('b', k, float(k))
    p.offer('a', 0, 5.0)  # a new episode: fresh computation, not the old cached answer
    p.offer('b', 0, 5.0)
    assert restarts == [1]
    assert out[-1] == (0, 10.0)


def test_pairing_expiry_reports_incomplete_stamps():
    out, warnings, restarts = [], [], []
    p = _pairer(out, warnings, restarts)
    p.offer('a', 0, 1.0)
    assert p.expired(1e9) == []
    assert p.expired(-1.0) == [0]
    assert p.pending_slots(0) == ['a', 'b']


def test_ground_truth_twist_is_in_base_link_and_decodes_exactly():
    """nav_msgs/Odometry: twist in child_frame_id (base_link, pitched by theta); exact inverse."""
    import math

    import numpy as np
    from balancebot_sim.plant_node import body_velocity, odometry_msg_from_state, odometry_state

    msg = odometry_msg_from_state(0, [0.3, 0.5, math.radians(30.0), -0.2])
    assert msg.child_frame_id == 'base_link'
    v = msg.twist.twist.linear
    # Moving forward while leaning forward: the body x axis sees cos, its z axis sin.
    assert v.x == pytest.approx(0.5 * math.cos(math.radians(30.0)), abs=1e-15)
    assert v.z == pytest.approx(0.5 * math.sin(math.radians(30.0)), abs=1e-15)
    assert msg.twist.twist.angular.y == -0.2
    rng = np.random.default_rng(0)
    for _ in range(2000):
        state = [rng.normal(), rng.normal() * 10.0 ** rng.uniform(-6, 1),
                 rng.uniform(-1.4, 1.4), rng.normal()]
        assert odometry_state(odometry_msg_from_state(0, state)) == tuple(state)
    assert body_velocity(0.0, 0.3) == (0.0, 0.0)
