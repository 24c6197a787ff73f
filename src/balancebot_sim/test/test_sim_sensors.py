"""MPU6050 and encoder models: gravity, mount-point kinematics, quantization, encoders."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from balancebot_sim.dynamics import PlantParams
from balancebot_sim.scenario import NoiseParams, SensorParams
from balancebot_sim.sensors import (
    ACCEL_LSB_PER_G,
    STANDARD_GRAVITY,
    SensorError,
    SensorModel,
    encoder_counts,
    quantize_int16,
    specific_force_body,
)

PLANT = PlantParams()
QUIET = NoiseParams(process_std=0.0, sensor_std=0.0)
NO_BIAS = SensorParams(gyro_bias_dps=0.0)
ZEROS = [0.0] * 6


def _model(sensors=NO_BIAS, noise=QUIET):
    model = SensorModel(sensors, noise, PLANT, 0.01)
    model.reset([0.0] * model.n_reset_normals)
    return model


def test_upright_at_rest_reads_plus_g_on_z():
    sample = _model().measure(0.0, [0.0, 0.0, 0.0, 0.0], 0.0, 0.0, ZEROS)
    lsb = ACCEL_LSB_PER_G[4]
    assert sample.accel_raw.tolist() == [0, 0, round(9.80 / STANDARD_GRAVITY * lsb)]
    np.testing.assert_allclose(sample.accel_mps2, [0.0, 0.0, 9.80], atol=STANDARD_GRAVITY / lsb)
    assert sample.gyro_raw.tolist() == [0, 0, 0]


@pytest.mark.parametrize('theta_deg', [-30.0, -8.0, 5.0, 15.0, 60.0])
def test_tilted_at_rest_sees_gravity_direction(theta_deg):
    """Leaning forward (+theta) at rest: f = (-g sin, 0, g cos); atan2(-f_x, f_z) = theta."""
    theta = math.radians(theta_deg)
    sample = _model().measure(0.0, [0.0, 0.0, theta, 0.0], 0.0, 0.0, ZEROS)
    f = sample.accel_mps2
    assert f[0] == pytest.approx(-9.8 * math.sin(theta), abs=2e-3)
    assert f[2] == pytest.approx(9.8 * math.cos(theta), abs=2e-3)
    assert math.degrees(math.atan2(-f[0], f[2])) == pytest.approx(theta_deg, abs=0.02)


def test_specific_force_matches_numerical_differentiation_of_mount_point():
    """Specific force f = R^T (P_ddot + (0, 0, g)), P = (x + h sin t, h cos t), numerically."""
    h, g = 0.1, 9.8
    x = lambda t: 0.3 * t**2 + 0.1 * t  # noqa: E731
    th = lambda t: 0.4 * math.sin(3 * t)  # noqa: E731
    t, dt = 0.37, 1e-4

    def mount(t):
        return np.array([x(t) + h * math.sin(th(t)), h * math.cos(th(t))])

    acc = (mount(t + dt) - 2 * mount(t) + mount(t - dt)) / dt**2
    theta = th(t)
    theta_dot = (th(t + dt) - th(t - dt)) / (2 * dt)
    x_dd = (x(t + dt) - 2 * x(t) + x(t - dt)) / dt**2
    th_dd = (th(t + dt) - 2 * th(t) + th(t - dt)) / dt**2
    fw = acc + np.array([0.0, g])  # world (x, z) specific force
    ex = np.array([math.cos(theta), -math.sin(theta)])
    ez = np.array([math.sin(theta), math.cos(theta)])
    fx, fy, fz = specific_force_body(theta, theta_dot, x_dd, th_dd, height_m=h,
                                     gravity_mps2=g)
    assert fx == pytest.approx(fw @ ex, abs=1e-5)
    assert fz == pytest.approx(fw @ ez, abs=1e-5)
    assert fy == 0.0


def test_forward_acceleration_reads_positive_x():
    sample = _model().measure(0.0, [0.0, 0.0, 0.0, 0.0], 2.0, 0.0, ZEROS)
    assert sample.accel_mps2[0] == pytest.approx(2.0, abs=1e-3)


def test_gyro_reads_pitch_rate_plus_bias_on_y():
    model = _model(SensorParams(gyro_bias_dps=1.5))
    sample = model.measure(0.0, [0.0, 0.0, 0.0, 0.2], 0.0, 0.0, ZEROS)
    assert sample.gyro_radps[1] == pytest.approx(0.2 + math.radians(1.5), abs=3e-4)
    assert sample.gyro_raw[1] == round(math.degrees(0.2 + math.radians(1.5)) * 65.5)


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_drawn_gyro_bias(seed):
    model = SensorModel(SensorParams(gyro_bias_std_dps=2.0), QUIET, PLANT, 0.01)
    z = np.random.default_rng(seed).standard_normal(3)
    model.reset(z)
    np.testing.assert_allclose(model.gyro_bias_radps, np.radians(2.0 * z))


def test_quantization_steps_and_saturation():
    assert quantize_int16(1.0, 8192.0) == 8192
    assert quantize_int16(1.00005, 8192.0) == 8192
    assert quantize_int16(5.0, 8192.0) == 32767  # beyond +-4 g
    assert quantize_int16(-5.0, 8192.0) == -32768
    # a 600 deg/s pitch rate saturates the +-500 deg/s gyro
    sample = _model().measure(0.0, [0.0, 0.0, 0.0, math.radians(600.0)], 0.0, 0.0, ZEROS)
    assert sample.gyro_raw[1] == 32767
    assert sample.gyro_radps[1] == pytest.approx(math.radians(32767 / 65.5))
    # the reported SI values are the quantized ones
    sample = _model().measure(0.0, [0.0, 0.0, 0.0, 0.01234], 0.0, 0.0, ZEROS)
    assert sample.gyro_radps[1] * 180 / math.pi * 65.5 == pytest.approx(sample.gyro_raw[1])
    unq = _model(dataclasses.replace(NO_BIAS, quantize=False))
    assert unq.measure(0.0, [0.0, 0.0, 0.0, 0.01234], 0.0, 0.0, ZEROS).gyro_radps[1] == 0.01234


def test_encoder_measures_wheel_angle_relative_to_body():
    """phi_rel = x / r - theta: tilting the body forward at fixed x turns the wheel backward."""
    cpr = 2200
    model = _model(SensorParams(gyro_bias_dps=0.0, encoder_counts_per_rev=cpr))
    s = model.measure(0.0, [0.0, 0.0, 0.1, 0.0], 0.0, 0.0, ZEROS)
    assert s.wheel_angle_rad[0] == pytest.approx(-0.1, abs=2 * math.pi / cpr)
    assert s.wheel_angle_rad[0] == s.wheel_angle_rad[1]
    assert s.encoder_counts[0] == math.floor(-0.1 * cpr / (2 * math.pi))
    # roll forward 0.04 m (one radian of wheel) with the body upright
    s = model.measure(0.01, [0.04, 0.0, 0.0, 0.0], 0.0, 0.0, ZEROS)
    assert s.wheel_angle_rad[0] == pytest.approx(1.0, abs=2 * math.pi / cpr)
    expected_velocity = (s.wheel_angle_rad[0] - math.floor(-0.1 * cpr / (2 * math.pi))
                         * 2 * math.pi / cpr) / 0.01
    assert s.wheel_velocity_rad_s[0] == pytest.approx(expected_velocity)
    assert encoder_counts(2 * math.pi, cpr) == cpr
    assert encoder_counts(-1e-9, cpr) == -1


def test_first_sample_has_zero_encoder_velocity():
    s = _model().measure(0.0, [0.5, 1.0, 0.0, 0.0], 0.0, 0.0, ZEROS)
    assert s.wheel_velocity_rad_s.tolist() == [0.0, 0.0]


def test_sensor_noise_scaling():
    model = _model(noise=NoiseParams(process_std=0.0, sensor_std=0.03))
    s = model.measure(0.0, [0.0, 0.0, 0.0, 0.0], 0.0, 0.0, [1.0, 2.0, 0.0, 1.0, 0.0, -1.0])
    assert s.gyro_radps[:2] == pytest.approx([0.03, 0.06], abs=3e-4)
    assert s.accel_mps2[0] == pytest.approx(0.03 * 9.8, abs=2e-3)
    assert s.accel_mps2[2] == pytest.approx(9.8 - 0.03 * 9.8, abs=2e-3)


def test_wrong_number_of_normals():
    with pytest.raises(SensorError, match='6 normals'):
        _model().measure(0.0, [0.0] * 4, 0.0, 0.0, [0.0])
    with pytest.raises(SensorError, match='3 normals'):
        SensorModel(SensorParams(), QUIET, PLANT, 0.01).reset([])
