"""Tilt Kalman filter (TKJ structure) and complementary filter: equations, convergence, guards."""

from __future__ import annotations

import math

import numpy as np
import pytest
from balancebot_control.complementary import ComplementaryError, ComplementaryFilter
from balancebot_control.estimation import TiltEstimator, accel_pitch_rad
from balancebot_control.kalman import KalmanError, TiltKalmanFilter
from balancebot_sim.dynamics import PlantParams
from balancebot_sim.scenario import NoiseParams, SensorParams
from balancebot_sim.sensors import SensorModel

DT = 0.01


def _matrix_kalman(zs, gyros, dt, *, q_angle, q_bias, r, x0=(0.0, 0.0), p0=(0.0, 0.0)):
    """Textbook matrix-form KF with x = [angle, bias], u = gyro (independent of kalman.py)."""
    F = np.array([[1.0, -dt], [0.0, 1.0]])
    G = np.array([dt, 0.0])
    Q = np.diag([q_angle * dt, q_bias * dt])
    H = np.array([[1.0, 0.0]])
    x = np.array(x0, dtype=float)
    P = np.diag(p0).astype(float)
    out = []
    for z, w in zip(zs, gyros, strict=True):
        x = F @ x + G * w
        P = F @ P @ F.T + Q
        S = H @ P @ H.T + r
        K = P @ H.T / S
        x = x + (K * (z - H @ x)).ravel()
        P = (np.eye(2) - K @ H) @ P
        out.append((x.copy(), P.copy()))
    return out


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_tkj_update_equals_matrix_kalman(seed):
    rng = np.random.default_rng(seed)
    zs = rng.normal(0.1, 0.05, 300)
    gyros = rng.normal(0.02, 0.1, 300)
    params = {'q_angle': 0.002, 'q_bias': 0.004, 'r_measure': 0.05}
    f = TiltKalmanFilter(**params, p0=(0.1, 0.2))
    ref = _matrix_kalman(zs, gyros, DT, q_angle=params['q_angle'], q_bias=params['q_bias'],
                         r=params['r_measure'], p0=(0.1, 0.2))
    for z, w, (x, P) in zip(zs, gyros, ref, strict=True):
        angle, rate, bias = f.update(z, w, DT)
        assert angle == pytest.approx(x[0], abs=1e-12)
        assert bias == pytest.approx(x[1], abs=1e-12)
        np.testing.assert_allclose(f.covariance, P, atol=1e-12)
    assert rate == pytest.approx(gyros[-1] - ref[-2][0][1], abs=1e-12)


def test_tkj_defaults():
    f = TiltKalmanFilter()
    assert (f.q_angle, f.q_bias, f.r_measure) == (0.001, 0.003, 0.03)
    np.testing.assert_array_equal(f.covariance, np.zeros((2, 2)))


@pytest.mark.parametrize('seed', range(5))
def test_kalman_converges_to_tilt_and_bias_synthetic(seed):
    rng = np.random.default_rng(seed)
    bias_true = rng.uniform(-0.05, 0.05)           # rad/s (about +-3 deg/s)
    f = TiltKalmanFilter()
    n = 3000
    t = np.arange(n) * DT
    theta = 0.1 * np.sin(0.5 * t)
    rate = 0.05 * np.cos(0.5 * t)
    errs = []
    for k in range(n):
        z = theta[k] + rng.normal(0.0, 0.03)
        w = rate[k] + bias_true + rng.normal(0.0, 0.01)
        angle, _, bias = f.update(z, w, DT)
        errs.append(angle - theta[k])
    tail = np.asarray(errs[-1000:])
    assert np.sqrt(np.mean(tail**2)) < 0.01        # rad, well under the 0.03 measurement noise
    assert bias == pytest.approx(bias_true, abs=0.01)


def test_kalman_rejects_bad_samples_without_corrupting_state():
    f = TiltKalmanFilter()
    for _ in range(50):
        f.update(0.2, 0.0, DT)
    before = (f.angle, f.bias, f.covariance)
    for args, match in [((0.2, 0.0, 0.0), 'dt'), ((0.2, 0.0, -DT), 'dt'),
                        ((0.2, 0.0, math.nan), 'dt'), ((math.nan, 0.0, DT), 'accel_angle_rad'),
                        ((0.2, math.inf, DT), 'gyro_rate_radps')]:
        with pytest.raises(KalmanError, match=match):
            f.update(*args)
    assert (f.angle, f.bias) == before[:2]
    np.testing.assert_array_equal(f.covariance, before[2])


@pytest.mark.parametrize(('key', 'value'), [('q_angle', 0.0), ('q_bias', -1.0),
                                            ('r_measure', math.nan)])
def test_kalman_parameter_errors_name_the_key(key, value):
    with pytest.raises(KalmanError, match=key):
        TiltKalmanFilter(**{key: value})


def test_kalman_reset_and_set_angle():
    f = TiltKalmanFilter()
    f.set_angle(0.3)
    f.update(0.3, 0.1, DT)
    f.reset()
    assert (f.angle, f.bias, f.rate) == (0.0, 0.0, 0.0)
    with pytest.raises(KalmanError, match='set_angle'):
        f.set_angle(math.nan)


@pytest.mark.parametrize('seed', range(3))
def test_complementary_converges_and_estimates_bias(seed):
    rng = np.random.default_rng(seed)
    f = ComplementaryFilter(tau_s=0.5, bias_gain=0.5)
    bias_true = 0.03
    for _ in range(6000):
        f.update(0.15 + rng.normal(0.0, 0.03), bias_true + rng.normal(0.0, 0.01), DT)
    assert f.angle == pytest.approx(0.15, abs=0.01)
    assert f.bias == pytest.approx(bias_true, abs=0.005)


def test_complementary_without_bias_gain_has_steady_offset():
    # The plain complementary filter cannot remove a gyro bias: offset = bias * tau.
    f = ComplementaryFilter(tau_s=0.5)
    for _ in range(3000):
        f.update(0.0, 0.02, DT)
    assert f.angle == pytest.approx(0.02 * 0.5, rel=0.05)


def test_complementary_errors():
    with pytest.raises(ComplementaryError, match='tau_s'):
        ComplementaryFilter(tau_s=0.0)
    with pytest.raises(ComplementaryError, match='bias_gain'):
        ComplementaryFilter(bias_gain=-1.0)
    f = ComplementaryFilter()
    with pytest.raises(ComplementaryError, match='dt'):
        f.update(0.0, 0.0, 0.0)
    assert f.angle == 0.0


@pytest.mark.parametrize('theta_deg', [-30.0, -8.0, 0.0, 5.0, 15.0])
def test_accel_pitch_inverts_the_sensor_model_at_rest(theta_deg):
    sensors = SensorModel(SensorParams(gyro_bias_dps=0.0, quantize=False), NoiseParams(0.0, 0.0),
                          PlantParams(), DT)
    sensors.reset()
    th = math.radians(theta_deg)
    s = sensors.measure(0.0, (0.0, 0.0, th, 0.0), 0.0, 0.0, [0.0] * 6)
    assert accel_pitch_rad(s.accel_mps2[0], s.accel_mps2[2]) == pytest.approx(th, abs=1e-12)


@pytest.mark.parametrize('filter_name', ['kalman', 'complementary'])
@pytest.mark.parametrize('seed', range(3))
def test_tilt_estimator_with_the_mpu6050_model(filter_name, seed):
    """Static tilt, 2 deg/s gyro bias, paper sensor noise, int16 quantization."""
    rng = np.random.default_rng(seed)
    sensors = SensorModel(SensorParams(gyro_bias_dps=2.0), NoiseParams(0.05, 0.03),
                          PlantParams(), DT)
    sensors.reset()
    options = {} if filter_name == 'kalman' else {'bias_gain': 0.5}
    est = TiltEstimator(filter_name, init_from_accel=False, **options)
    th = math.radians(6.0)
    errs, biases, rates = [], [], []
    for k in range(4000):
        sample = sensors.measure(k * DT, (0.0, 0.0, th, 0.0), 0.0, 0.0,
                                 rng.standard_normal(6).tolist())
        angle, rate, bias = est.update(sample.accel_mps2, sample.gyro_radps, DT)
        errs.append(angle - th)
        biases.append(bias)
        rates.append(rate)
    # Over the last 10 s: the tilt is unbiased, the bias estimate centres on the true 2 deg/s
    # (TKJ's large Q_bias makes the instantaneous estimate wander), the rate on zero.
    assert abs(float(np.mean(errs[-1000:]))) < math.radians(0.2)
    assert float(np.mean(biases[-1000:])) == pytest.approx(math.radians(2.0),
                                                           abs=math.radians(0.2))
    assert abs(float(np.mean(rates[-1000:]))) < math.radians(0.2)
