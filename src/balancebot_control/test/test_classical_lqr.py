"""Discrete LQR on the ZOH model: gains against independent computations, closed loop, sweeps."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
import scipy.signal
from balancebot_control.interfaces import ControllerError, Observation, Reference
from balancebot_control.lqr import DEFAULT_Q, DEFAULT_R, LQRController, design_lqr, dlqr
from balancebot_control.registry import make_controller
from balancebot_sim.dynamics import discretize_zoh, linearize
from balancebot_sim.scenario import load_scenario
from balancebot_tuner.episode import run_episode


def _independent_gain(scenario, q, r):
    """K from scipy.signal.cont2discrete (ZOH) + solve_discrete_are, written out separately."""
    A, B = linearize(scenario.plant)
    Ad, Bd, *_ = scipy.signal.cont2discrete((A, B, np.eye(4), np.zeros((4, 1))),
                                            scenario.sample_time_s, method='zoh')
    Q = np.diag(q)
    R = np.array([[r]])
    P = scipy.linalg.solve_discrete_are(Ad, Bd, Q, R)
    return (np.linalg.inv(R + Bd.T @ P @ Bd) @ Bd.T @ P @ Ad).ravel(), Ad, Bd, P


def _riccati_iteration(Ad, Bd, Q, R, iters=20000):
    """Value iteration of the Riccati difference equation (no scipy)."""
    P = Q.copy()
    for _ in range(iters):
        K = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
        P_new = Q + Ad.T @ P @ (Ad - Bd @ K)
        if np.max(np.abs(P_new - P)) < 1e-12 * np.max(np.abs(P)):
            return K.ravel()
        P = P_new
    return K.ravel()


@pytest.mark.parametrize('q', [DEFAULT_Q, (10.0, 1.0, 100.0, 1.0), (1.0, 0.0, 50.0, 0.1)])
@pytest.mark.parametrize('r', [DEFAULT_R, 0.1, 5.0])
def test_gain_matches_solve_discrete_are(q, r):
    sc = load_scenario('case1')
    k_ind, Ad, Bd, P = _independent_gain(sc, q, r)
    k = design_lqr(sc, q, r)
    np.testing.assert_allclose(k, k_ind, rtol=1e-8, atol=1e-10)
    # P solves the DARE: A'PA - P - A'PB (R + B'PB)^-1 B'PA + Q = 0.
    resid = (Ad.T @ P @ Ad - P - Ad.T @ P @ Bd @ np.linalg.solve(r + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
             + np.diag(q))
    assert np.max(np.abs(resid)) < 1e-8 * max(1.0, np.max(np.abs(P)))


def test_gain_matches_riccati_iteration():
    sc = load_scenario('case1')
    A, B = linearize(sc.plant)
    Ad, Bd = discretize_zoh(A, B, sc.sample_time_s)
    k_iter = _riccati_iteration(Ad, Bd, np.diag(DEFAULT_Q), np.array([[DEFAULT_R]]))
    np.testing.assert_allclose(design_lqr(sc), k_iter, rtol=1e-6)


def test_closed_loop_is_stable_and_signs_follow_the_convention():
    sc = load_scenario('case1')
    k = design_lqr(sc)
    A, B = linearize(sc.plant)
    Ad, Bd = discretize_zoh(A, B, sc.sample_time_s)
    assert np.max(np.abs(np.linalg.eigvals(Ad - Bd @ k[None, :]))) < 1.0
    assert np.max(np.abs(np.linalg.eigvals(Ad))) > 1.0   # open loop unstable
    assert k[2] < 0.0   # forward lean -> forward torque (docs/architecture.md)


def test_dlqr_helper_returns_dare_solution():
    sc = load_scenario('case1')
    A, B = linearize(sc.plant)
    Ad, Bd = discretize_zoh(A, B, sc.sample_time_s)
    K, P = dlqr(Ad, Bd, np.eye(4), 1.0)
    np.testing.assert_allclose(P, scipy.linalg.solve_discrete_are(Ad, Bd, np.eye(4), [[1.0]]))
    assert K.shape == (1, 4)


def test_compute_is_minus_k_times_error_and_clipped():
    ctrl = LQRController([-1.0, -2.0, -10.0, -0.5], torque_limit_nm=2.0)
    obs = Observation(0.0, 0.1, 0.05, 0.02, -0.1)
    ref = Reference(x_m=0.04, theta_rad=0.01)
    expected = -(-1.0 * 0.06 - 2.0 * 0.05 - 10.0 * 0.01 - 0.5 * -0.1)
    assert ctrl.compute(obs, ref) == pytest.approx(expected)
    assert ctrl.compute(Observation(0.0, 0.0, 0.0, 1.0, 0.0), Reference()) == 2.0
    assert ctrl.compute(Observation(0.0, 0.0, 0.0, -1.0, 0.0), Reference()) == -2.0
    unclipped = LQRController([0.0, 0.0, -10.0, 0.0], torque_limit_nm=None)
    assert unclipped.compute(Observation(0.0, 0.0, 0.0, 1.0, 0.0), Reference()) == 10.0


@pytest.mark.parametrize(('kwargs', 'match'), [
    ({'q': (1.0, 2.0, 3.0)}, 'q'),
    ({'q': (1.0, -2.0, 3.0, 4.0)}, 'q'),
    ({'r': 0.0}, 'r'),
    ({'gain': (1.0, 2.0)}, 'gain'),
])
def test_option_errors_name_the_option(kwargs, match):
    with pytest.raises(ControllerError, match=match):
        make_controller('lqr', load_scenario('case1'), **kwargs)


@pytest.mark.parametrize('case', ['case1', 'case2'])
@pytest.mark.parametrize('seed', range(20))
def test_lqr_keeps_the_paper_cases_up(case, seed):
    """Default gains, 2 N*m limit, 3 N*m/0.02 s impulse at 2 s, paper noise: no fall."""
    sc = load_scenario(case)
    assert sc.actuator.torque_limit_nm == 2.0
    assert any(d.torque_nm == 3.0 and d.t_s == 2.0 for d in sc.disturbances)
    traj = run_episode(sc, 'lqr', seed=seed)
    assert not traj.fallen
    assert len(traj) == sc.steps
    assert abs(math.degrees(traj.final_state[2])) < 5.0
    assert abs(traj.final_state[0]) < 0.3
