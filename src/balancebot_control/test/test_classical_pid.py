"""Cascaded PID: signs, anti-windup, option errors, and the paper cases over 20 seeds."""

from __future__ import annotations

import math

import pytest
from balancebot_control.interfaces import ControllerError, Observation, Reference
from balancebot_control.pid import DEFAULT_GAINS, make_pid_controller
from balancebot_sim.scenario import load_scenario
from balancebot_tuner.episode import run_episode


@pytest.fixture
def scenario():
    return load_scenario('case1')


def test_signs(scenario):
    pid = make_pid_controller(scenario)
    # Forward lean -> forward (positive) torque.
    assert pid.compute(Observation(0.0, 0.0, 0.0, 0.05, 0.0), Reference()) > 0.0
    # Ahead of the reference, upright: the outer loop asks for a backward lean (theta_sp < 0),
    # which the inner loop starts by driving forward (non-minimum-phase wheel response).
    pid.reset()
    u = pid.compute(Observation(0.0, 0.1, 0.0, 0.0, 0.0), Reference())
    assert pid.telemetry()['theta_sp_rad'] < 0.0
    assert u > 0.0


def test_proportional_values(scenario):
    pid = make_pid_controller(scenario, saturate=False)
    obs = Observation(0.0, 0.02, 0.1, 0.03, 0.2)
    theta_sp = -(DEFAULT_GAINS['kp_x'] * 0.02 + DEFAULT_GAINS['kd_x'] * 0.1)
    expected = DEFAULT_GAINS['kp_theta'] * (0.03 - theta_sp) + DEFAULT_GAINS['kd_theta'] * 0.2
    assert pid.compute(obs, Reference()) == pytest.approx(expected)


def test_set_point_is_clipped(scenario):
    pid = make_pid_controller(scenario, theta_sp_max_deg=5.0, saturate=False)
    pid.compute(Observation(0.0, 10.0, 0.0, 0.0, 0.0), Reference())
    assert pid.telemetry()['theta_sp_rad'] == pytest.approx(-math.radians(5.0))


def test_anti_windup_freezes_the_integrator_in_saturation(scenario):
    pid = make_pid_controller(scenario, ki_theta=5.0)
    obs = Observation(0.0, 0.0, 0.0, 0.5, 0.0)       # big lean: u saturates at +2 N*m
    for k in range(500):
        u = pid.compute(Observation(k * 0.01, 0.0, 0.0, 0.5, 0.0), Reference())
        assert u == 2.0
    assert pid.telemetry()['i_theta_rads'] == 0.0
    # Without saturation the integrator does accumulate.
    pid = make_pid_controller(scenario, ki_theta=5.0, saturate=False)
    for k in range(10):
        pid.compute(Observation(k * 0.01, *[obs.x_m, obs.x_dot_mps, 0.01, 0.0]), Reference())
    assert pid.telemetry()['i_theta_rads'] > 0.0


def test_integral_term_is_clamped(scenario):
    pid = make_pid_controller(scenario, ki_theta=10.0, integral_limit_nm=0.3, saturate=False)
    for k in range(2000):
        pid.compute(Observation(k * 0.01, 0.0, 0.0, 0.05, 0.0), Reference())
    assert 10.0 * pid.telemetry()['i_theta_rads'] == pytest.approx(0.3)


@pytest.mark.parametrize(('kwargs', 'match'), [
    ({'kp_theta': -1.0}, 'kp_theta'),
    ({'kd_x': math.nan}, 'kd_x'),
    ({'kq': 1.0}, 'kq'),
    ({'theta_sp_max_deg': -1.0}, 'theta_sp_max_rad'),
])
def test_option_errors_name_the_option(scenario, kwargs, match):
    with pytest.raises(ControllerError, match=match):
        make_pid_controller(scenario, **kwargs)


@pytest.mark.parametrize('case', ['case1', 'case2'])
@pytest.mark.parametrize('seed', range(20))
def test_pid_keeps_the_paper_cases_up(case, seed):
    traj = run_episode(load_scenario(case), 'pid', seed=seed)
    assert not traj.fallen
    assert abs(math.degrees(traj.final_state[2])) < 5.0
    assert abs(traj.final_state[0]) < 0.3
