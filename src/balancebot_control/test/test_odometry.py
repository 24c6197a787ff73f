"""RobotOdometry (no rclpy): the controllers' x/x_dot, pose/twist geometry, yaw, covariances."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from balancebot_control.estimation import StateEstimator
from balancebot_control.odometry import (
    CONSTRAINED_VARIANCE,
    UNOBSERVED_VARIANCE,
    OdometryError,
    OdometryNoise,
    RobotOdometry,
)
from balancebot_sim.scenario import load_scenario
from balancebot_sim.simulator import Simulator

R, D = 0.04, 0.14


def _rotate_y(theta, v):
    """Body -> odom for a pitch ``theta`` about +y."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([c * v[0] + s * v[2], v[1], -s * v[0] + c * v[2]])


def _quat_matrix(q):
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


@pytest.mark.parametrize('case', ['case1', 'case2'])
def test_x_and_speed_are_the_controllers_in_a_simulated_episode(case):
    """Same samples, same tilt: the odometry x/x_dot are the StateEstimator's bit for bit."""
    scenario = load_scenario(case)
    sim = Simulator(scenario)
    est = StateEstimator(scenario)
    odo = RobotOdometry(scenario.plant.wheel_radius_m, scenario.plant.wheel_base_m,
                        x0_m=scenario.initial_state.x_m)
    sample = sim.sample
    moved = 0.0
    for k in range(300):
        obs = est.update(sample)
        out = odo.update(sample.wheel_angle_rad, sample.wheel_velocity_rad_s, obs.theta_rad,
                         obs.theta_dot_radps)
        assert out.x_m == obs.x_m, k
        assert out.forward_speed_mps == obs.x_dot_mps, k
        assert out.pitch_rad == obs.theta_rad
        assert out.y_m == 0.0 and out.yaw_rad == 0.0 and out.z_m == R
        moved = max(moved, abs(out.x_m))
        # A slow push forward, so x actually changes.
        sample = sim.step(-4.0 * obs.theta_rad - 0.5 * obs.theta_dot_radps + 0.05)
    assert moved > 0.01


def test_pose_and_twist_geometry():
    odo = RobotOdometry(R, D)
    theta, theta_dot = 0.3, -0.8
    out = odo.update((1.0, 1.0), (5.0, 5.0), theta, theta_dot)
    assert out.x_m == pytest.approx(R * (1.0 + theta))
    assert out.forward_speed_mps == pytest.approx(R * (5.0 + theta_dot))
    q = out.orientation
    assert math.sqrt(sum(v * v for v in q)) == pytest.approx(1.0, abs=1e-15)
    assert 2.0 * math.atan2(q[1], q[3]) == pytest.approx(theta, abs=1e-15)
    # The twist is the axle velocity (v, 0, 0) of odom, expressed in the tilted base_link.
    np.testing.assert_allclose(_rotate_y(theta, out.linear_velocity),
                               [out.forward_speed_mps, 0.0, 0.0], atol=1e-15)
    assert out.angular_velocity == (pytest.approx(0.0), theta_dot, pytest.approx(0.0))
    np.testing.assert_allclose(_quat_matrix(q), [[math.cos(theta), 0, math.sin(theta)],
                                                 [0, 1, 0],
                                                 [-math.sin(theta), 0, math.cos(theta)]],
                               atol=1e-15)


def test_differential_yaw_from_two_wheel_angles():
    odo = RobotOdometry(R, D, yaw_mode='differential')
    odo.update((0.0, 0.0), (0.0, 0.0), 0.0, 0.0)
    # Turn in place: wheels opposite, the centre does not move; the tilt cancels in the yaw.
    out = odo.update((-1.0, 1.0), (-2.0, 2.0), 0.1, 0.0)
    assert out.yaw_rad == pytest.approx(R * 2.0 / D)
    assert out.yaw_rate_radps == pytest.approx(R * 4.0 / D)
    # Only the tilt correction moved the axle (R * 0.1), along the mid-step heading.
    assert out.x_m == pytest.approx(R * 0.1 * math.cos(0.5 * out.yaw_rad), abs=1e-15)
    assert out.y_m == pytest.approx(R * 0.1 * math.sin(0.5 * out.yaw_rad), abs=1e-15)
    q = out.orientation
    rot = _quat_matrix(q)
    # Heading of the body x axis projected on the ground = yaw.
    assert math.atan2(rot[1, 0], rot[0, 0]) == pytest.approx(out.yaw_rad, abs=1e-12)


def test_differential_drives_a_circle_of_the_expected_radius():
    """Constant unequal wheel speeds: the path is a circle of radius D/2 (wR + wL)/(wR - wL)."""
    odo = RobotOdometry(R, D, yaw_mode='differential')
    w_l, w_r, dt = 8.0, 12.0, 0.001
    pts = []
    for k in range(8000):
        t = k * dt
        out = odo.update((w_l * t, w_r * t), (w_l, w_r), 0.0, 0.0)
        pts.append((out.x_m, out.y_m))
    radius = 0.5 * D * (w_r + w_l) / (w_r - w_l)
    pts = np.array(pts)
    centre = np.array([0.0, radius])   # starts at the origin heading +x, turning left
    np.testing.assert_allclose(np.hypot(*(pts - centre).T), radius, rtol=1e-5)
    assert out.yaw_rate_radps == pytest.approx(R * (w_r - w_l) / D)


def test_differential_follows_the_turning_simulator():
    """The plant turning (H1's yaw DOF): heading and world path from the encoders."""
    scenario = load_scenario('case1', {'initial_state': {'theta_deg': 0.0}})
    sim = Simulator(scenario)
    est = StateEstimator(scenario)
    odo = RobotOdometry(R, D, x0_m=scenario.initial_state.x_m, yaw_mode='differential')
    sample = sim.sample
    for _ in range(300):
        obs = est.update(sample)
        out = odo.update(sample.wheel_angle_rad, sample.wheel_velocity_rad_s, obs.theta_rad,
                         obs.theta_dot_radps)
        # Encoder quantization: one count of 2 pi / 2200 on one wheel is r/D of that in yaw.
        assert abs(out.yaw_rad - sim.yaw_rad) <= 2 * math.pi / 2200 * R / D + 1e-12
        assert math.dist((out.x_m, out.y_m), sim.position_xy_m) < 5e-3
        # Balance (a PD on the estimate), roll forward slowly and turn left.
        sample = sim.step(15 * obs.theta_rad + 1.5 * obs.theta_dot_radps
                          + 0.3 * (0.2 - obs.x_dot_mps), 0.004)
    assert not sim.fallen
    assert sim.yaw_rad > 3.0 and abs(sim.position_xy_m[1]) > 0.01   # it really turned
    assert out.yaw_rate_radps == pytest.approx(sim.yaw_rate_radps, abs=0.05)


def test_differential_with_equal_wheels_is_the_planar_odometry():
    planar = RobotOdometry(R, D)
    diff = RobotOdometry(R, D, yaw_mode='differential')
    rng = np.random.default_rng(3)
    phi, theta = 0.0, 0.0
    for _ in range(500):
        phi += rng.normal(0.0, 0.05)
        theta = rng.normal(0.0, 0.1)
        a, b = planar.update((phi, phi), (1.0, 1.0), theta, 0.0), diff.update(
            (phi, phi), (1.0, 1.0), theta, 0.0)
        assert b.yaw_rad == 0.0 and b.y_m == 0.0
        assert b.x_m == a.x_m   # bit for bit until the heading first changes


def test_start_origin_zeroes_position_and_heading():
    odo = RobotOdometry(R, D, x0_m=0.5, origin='start', yaw_mode='differential')
    out = odo.update((3.0, 4.0), (0.0, 0.0), 0.2, 0.0)
    assert out.x_m == pytest.approx(0.5)
    assert out.yaw_rad == 0.0
    odo.reset()
    assert odo.update((7.0, 7.5), (0.0, 0.0), 0.0, 0.0).yaw_rad == 0.0


def test_covariances_follow_the_documented_model():
    noise = OdometryNoise.from_encoder(2200, 0.01, slip_variance_per_m=1e-3)
    step = 2.0 * math.pi / 2200
    assert noise.wheel_angle_std_rad == pytest.approx(step / math.sqrt(12.0))
    assert noise.wheel_velocity_std_radps == pytest.approx(step / 0.01 / math.sqrt(12.0))
    odo = RobotOdometry(R, D, noise=noise)
    theta_var, rate_var = 4e-6, 9e-4
    first = odo.update((0.0, 0.0), (0.0, 0.0), 0.0, 0.0, theta_var=theta_var,
                       theta_dot_var=rate_var)
    p = first.pose_covariance
    assert p[0, 0] == pytest.approx(R * R * (0.5 * noise.wheel_angle_std_rad**2 + theta_var))
    assert p[0, 4] == p[4, 0] == pytest.approx(R * theta_var)
    assert p[4, 4] == theta_var
    assert p[2, 2] == p[3, 3] == CONSTRAINED_VARIANCE
    assert p[1, 1] == p[5, 5] == UNOBSERVED_VARIANCE     # planar: assumed, not measured
    t = first.twist_covariance
    assert t[0, 0] == pytest.approx(R * R * (0.5 * noise.wheel_velocity_std_radps**2 + rate_var))
    assert t[4, 4] == rate_var and t[5, 5] == UNOBSERVED_VARIANCE
    # Slip: var(x) grows with the path length (forward 1 m, back 1 m: s = 2 m).
    odo.update((25.0, 25.0), (0.0, 0.0), 0.0, 0.0, theta_var=theta_var,
               theta_dot_var=rate_var)
    last = odo.update((0.0, 0.0), (0.0, 0.0), 0.0, 0.0, theta_var=theta_var,
                      theta_dot_var=rate_var)
    assert last.distance_m == pytest.approx(2.0)
    assert last.pose_covariance[0, 0] - p[0, 0] == pytest.approx(2.0 * 1e-3)
    for m in (last.pose_covariance, last.twist_covariance):
        np.testing.assert_array_equal(m, m.T)
        assert np.all(np.linalg.eigvalsh(m) >= 0.0)


def test_differential_covariances_are_finite_and_grow_with_distance():
    odo = RobotOdometry(R, D, yaw_mode='differential',
                        noise=OdometryNoise(1e-3, 0.1, 1e-3))
    a = odo.update((0.0, 0.0), (0.0, 0.0), 0.0, 0.0)
    b = odo.update((25.0, 25.0), (0.0, 0.0), 0.0, 0.0)
    assert a.pose_covariance[5, 5] == pytest.approx(2.0 * (R / D) ** 2 * 1e-6)
    assert b.pose_covariance[1, 1] > a.pose_covariance[1, 1]
    assert b.pose_covariance[5, 5] > a.pose_covariance[5, 5]
    assert b.twist_covariance[5, 5] == pytest.approx(2.0 * (R / D) ** 2 * 0.01)


def test_errors_name_the_problem():
    with pytest.raises(OdometryError, match=r"yaw_mode.*'spin'"):
        RobotOdometry(R, D, yaw_mode='spin')
    with pytest.raises(OdometryError, match='wheel_base_m'):
        RobotOdometry(R, 0.0, yaw_mode='differential')
    with pytest.raises(OdometryError, match='wheel_radius_m'):
        RobotOdometry(-1.0, D)
    with pytest.raises(OdometryError, match='slip_variance_per_m'):
        OdometryNoise(slip_variance_per_m=-1.0)
    with pytest.raises(OdometryError, match='counts_per_rev'):
        OdometryNoise.from_encoder(0, 0.01)
    odo = RobotOdometry(R, D)
    with pytest.raises(OdometryError, match='not finite'):
        odo.update((0.0, math.nan), (0.0, 0.0), 0.0, 0.0)
    with pytest.raises(OdometryError, match='two wheel angles'):
        odo.update((0.0,), (0.0, 0.0), 0.0, 0.0)
    # The rejected samples left no trace: the first good one defines the state.
    assert odo.update((1.0, 1.0), (0.0, 0.0), 0.0, 0.0).distance_m == 0.0


def test_core_imports_without_rclpy():
    code = "import sys; sys.modules['rclpy'] = None; import balancebot_control.odometry"
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            check=False, timeout=60)
    assert result.returncode == 0, result.stderr
