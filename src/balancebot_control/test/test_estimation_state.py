"""StateEstimator: tilt-corrected odometry, dt handling, options, importable without rclpy."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest
from balancebot_control.estimation import EstimationError, StateEstimator, WheelOdometry
from balancebot_sim.scenario import SensorParams, load_scenario
from balancebot_sim.simulator import Simulator


def _quiet(scenario, **sensor_changes):
    sensors = dataclasses.replace(SensorParams(), gyro_bias_dps=0.0, **sensor_changes)
    return dataclasses.replace(scenario, noise=dataclasses.replace(scenario.noise, process_std=0.0,
                                                                   sensor_std=0.0),
                               sensors=sensors)


def test_odometry_is_tilt_corrected():
    odo = WheelOdometry(0.04)
    # Body tilted 0.2 rad, wheel not rolled: encoders read -theta relative to the body.
    x, x_dot = odo.update((-0.2, -0.2), (-1.0, -1.0), 0.2, 1.0)
    assert x == pytest.approx(0.0)
    assert x_dot == pytest.approx(0.0)
    x, _ = odo.update((2.0, 2.0), (0.0, 0.0), 0.5, 0.0)
    assert x == pytest.approx(0.04 * 2.5)


def test_odometry_errors():
    with pytest.raises(EstimationError, match='wheel_radius_m'):
        WheelOdometry(0.0)


def _track(scenario, **options):
    """Run a stabilizing law on the TRUE state; return (x error, tilt error) of the estimate."""
    sim = Simulator(scenario)
    est = StateEstimator(scenario, **options)
    sample = sim.sample
    errs = []
    u = None
    for _ in range(scenario.steps):
        obs = est.update(sample, u)
        s = sim.state
        errs.append((obs.x_m - s[0], obs.theta_rad - s[2]))
        u = float(np.clip(5.0 * s[0] + 5.0 * s[1] + 15.0 * s[2] + 1.7 * s[3], -2.0, 2.0))
        sample = sim.step(u)
    return np.asarray(errs)


@pytest.mark.parametrize('x0', [0.0, 0.3])
def test_odometry_error_is_r_times_tilt_error(x0):
    sc = _quiet(load_scenario('case1', {'initial_state.x_m': x0, 'duration_s': 3.0}),
                quantize=False)
    errs = _track(sc)
    # Exact encoders: the odometry error is r * (tilt estimate error).
    np.testing.assert_allclose(errs[:, 0], 0.04 * errs[:, 1], atol=1e-9)


@pytest.mark.parametrize('mode', ['model', 'torque', True])
def test_accel_compensation_removes_the_linear_acceleration_error(mode):
    """Noise-free release from 8 deg, before the impulse at 2 s.

    The plain TKJ tilt is corrupted by the accelerations the accelerometer sees (about 0.9 deg
    RMS here); the compensation removes most of it. The impulse itself is an unmodelled load,
    so it is excluded.
    """
    sc = _quiet(load_scenario('case1', {'duration_s': 3.0}), quantize=False)
    pre = slice(0, 200)
    plain = _track(sc)[pre, 1]
    comp = _track(sc, accel_compensation=mode)[pre, 1]
    assert float(np.sqrt(np.mean(plain**2))) > math.radians(0.6)
    assert float(np.sqrt(np.mean(comp**2))) < math.radians(0.3)
    assert abs(comp[0]) < math.radians(0.05)   # sample 0: released at 8 deg, u = 0


def test_accel_compensation_uses_the_actuator_model():
    """With the DC-motor model the applied torque is not the command; the estimator predicts it."""
    sc = _quiet(load_scenario('experiment', {'duration_s': 3.0, 'disturbances': []}),
                quantize=False)
    comp = _track(sc, accel_compensation='model')
    assert float(np.sqrt(np.mean(comp[:, 1] ** 2))) < math.radians(0.3)


def test_accel_compensation_option_error():
    with pytest.raises(EstimationError, match='accel_compensation'):
        StateEstimator(load_scenario('case1'), accel_compensation='full')


def test_start_origin_places_the_first_sample_at_x0():
    sc = load_scenario('case1', {'initial_state.x_m': 0.25})
    sim = Simulator(sc)
    obs = StateEstimator(sc, odometry_origin='start').update(sim.sample)
    assert obs.x_m == pytest.approx(0.25)
    with pytest.raises(EstimationError, match='odometry_origin'):
        StateEstimator(sc, odometry_origin='gps')


def test_dt_from_stamps_and_fallback():
    sc = _quiet(load_scenario('case1'))
    sim = Simulator(sc)
    est = StateEstimator(sc, filter='complementary')
    s0 = sim.sample
    est.update(s0)
    again = dataclasses.replace(s0)  # same stamp: nominal Ts is used, no error
    obs = est.update(again)
    assert math.isfinite(obs.theta_rad)
    est.reset()
    assert est.update(s0).t_s == 0.0


def test_estimator_option_errors():
    sc = load_scenario('case1')
    with pytest.raises(EstimationError, match='filter'):
        StateEstimator(sc, filter='madgwick')
    with pytest.raises(EstimationError, match='r_measure'):
        StateEstimator(sc, r_measure=-1.0)
    with pytest.raises(EstimationError, match='tau_q'):
        StateEstimator(sc, filter='complementary', tau_q=1.0)


def test_non_finite_imu_sample_is_rejected_and_state_kept():
    sc = load_scenario('case1')
    sim = Simulator(sc)
    est = StateEstimator(sc)
    est.update(sim.sample)
    good = sim.step(0.0)
    est.update(good)
    before = est.tilt.angle
    bad = dataclasses.replace(good, t_s=good.t_s + 0.01,
                              accel_mps2=np.array([math.nan, 0.0, 9.8]))
    with pytest.raises(EstimationError, match='not finite'):
        est.update(bad)
    assert est.tilt.angle == before
    bad_wheel = dataclasses.replace(good, t_s=good.t_s + 0.01,
                                    wheel_velocity_rad_s=np.array([math.inf, 0.0]))
    with pytest.raises(EstimationError, match='wheel_velocity_rad_s'):
        est.update(bad_wheel)
    assert est.tilt.angle == before


def test_cores_import_without_rclpy():
    code = ("import sys; sys.modules['rclpy'] = None; "
            "import balancebot_control.kalman, balancebot_control.complementary, "
            "balancebot_control.estimation, balancebot_control.lqr, balancebot_control.pid")
    subprocess.run([sys.executable, '-c', code], check=True)
