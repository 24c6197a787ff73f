"""Actuator (torque limit, dead zone, DC motor) and disturbance models."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from balancebot_sim.actuator import (
    Actuator,
    ActuatorError,
    applied_torque,
    motor_constants,
    torque_to_duty,
)
from balancebot_sim.disturbances import DisturbanceError, Disturbances
from balancebot_sim.scenario import ActuatorParams, Disturbance

IDEAL = ActuatorParams()
MOTOR = ActuatorParams(motor_model=True, pwm_levels=0)


@pytest.mark.parametrize(('cmd', 'expected'), [(0.5, 0.5), (2.5, 2.0), (-7.0, -2.0),
                                               (0.0, 0.0)])
def test_ideal_saturates(cmd, expected):
    assert applied_torque(cmd, 0.0, IDEAL) == pytest.approx(expected)


@pytest.mark.parametrize(('cmd', 'expected'), [(0.05, 0.0), (-0.1, 0.0), (0.3, 0.2),
                                               (-0.3, -0.2), (5.0, 1.9)])
def test_dead_zone_is_shifted_after_saturation(cmd, expected):
    params = ActuatorParams(dead_zone_nm=0.1)
    assert Actuator(params)(cmd) == pytest.approx(expected)


def test_motor_defaults_give_the_torque_limit_at_full_duty():
    c = motor_constants(MOTOR)
    assert c.k_nm_per_a == pytest.approx(12.0 / 20.94)
    assert c.effective_voltage_v == pytest.approx(10.0)  # 12 V minus the L298N's 2 V
    assert c.full_duty_torque_nm == pytest.approx(2.0, rel=1e-3)
    assert 10.0 / c.resistance_ohm < 2.0  # stall current within the L298N's 2 A per channel


def test_motor_back_emf_reduces_torque_with_speed():
    act = Actuator(MOTOR)
    c = act.constants
    w0_eff = c.effective_voltage_v / c.k_nm_per_a  # no-load speed at 10 V
    assert act(1.0, 0.0) == pytest.approx(1.0, rel=1e-9)
    assert act(1.0, 0.5 * w0_eff) == pytest.approx(0.5 * 0.5 * c.full_duty_torque_nm)
    assert act(2.0, w0_eff) == pytest.approx(0.0, abs=1e-12)
    assert act(-2.0, -w0_eff) == pytest.approx(0.0, abs=1e-12)
    assert act(0.0, 10.0) == 0.0  # zero duty: the motor coasts (fast decay)
    # driving against the rotation brakes harder than at stall, but the limit still holds
    assert act(-2.0, 5.0) == pytest.approx(-2.0)


def test_pwm_quantization():
    params = ActuatorParams(motor_model=True)
    duty = torque_to_duty(0.01, params)
    assert duty * 255 == pytest.approx(round(duty * 255))
    assert torque_to_duty(100.0, params) == 1.0


def test_actuator_rejects_nan():
    with pytest.raises(ActuatorError, match='cmd_nm=nan'):
        Actuator(IDEAL)(math.nan)


def test_pulse_period_average_preserves_impulse():
    dist = Disturbances([Disturbance(t_s=0.013, duration_s=0.02, torque_nm=3.0, force_n=1.0)],
                        0.01)
    loads = [dist.period_load(k * 0.01) for k in range(6)]
    torque_impulse = sum(t for t, _ in loads) * 0.01
    assert torque_impulse == pytest.approx(0.06)
    assert sum(f for _, f in loads) * 0.01 == pytest.approx(0.02)
    assert loads[0] == (0.0, 0.0)
    assert loads[1][0] == pytest.approx(2.1)  # 0.7 of the period overlaps
    assert dist.load_at(0.02) == (3.0, 1.0)
    assert dist.load_at(0.033) == (0.0, 0.0)
    assert dist.impulse(0.0, 1.0) == pytest.approx((0.06, 0.02))


def test_fan_gusts_have_the_configured_statistics():
    fan = Disturbance(kind='fan', t_s=0.0, duration_s=math.inf, force_n=0.2, gust_std_n=0.1,
                      gust_time_constant_s=0.5)
    dist = Disturbances([fan], 0.01)
    rng = np.random.default_rng(3)
    dist.reset(rng.standard_normal(dist.n_reset_normals))
    forces = []
    for k in range(40000):
        forces.append(dist.period_load(k * 0.01)[1])
        dist.advance(rng.standard_normal(dist.n_step_normals))
    forces = np.array(forces)
    assert forces.mean() == pytest.approx(0.2, abs=0.02)
    assert forces.std() == pytest.approx(0.1, rel=0.1)
    g = forces - forces.mean()
    lag = 50  # one time constant: correlation e^-1
    corr = np.dot(g[:-lag], g[lag:]) / np.dot(g, g)
    assert corr == pytest.approx(math.exp(-1.0), abs=0.1)


def test_disturbances_reject_wrong_normals():
    fan = Disturbance(kind='fan', t_s=0.0, duration_s=1.0, gust_std_n=0.1)
    dist = Disturbances([fan], 0.01)
    with pytest.raises(DisturbanceError, match='expected 1 gust normals'):
        dist.advance([])
    with pytest.raises(DisturbanceError, match='sample_time_s'):
        Disturbances([], 0.0)


def test_no_gust_consumes_no_random_numbers():
    dist = Disturbances([dataclasses.replace(Disturbance(t_s=1.0, duration_s=2.0), kind='fan',
                                             force_n=0.3)], 0.01)
    assert dist.n_step_normals == 0
    assert dist.period_load(1.5) == (0.0, pytest.approx(0.3))
