"""Objective J of eq (15): hand-computed sums, post-disturbance term, fall penalty, validation."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from balancebot_tuner.objective import (
    EpisodeSpec,
    ObjectiveError,
    ObjectiveWeights,
    cost_from_arrays,
    eta_options,
    evaluate_candidate,
    fall_sample_cost,
    trajectory_cost,
)

SPEC = EpisodeSpec(steps=4, sample_time_s=0.01, x_ref_m=0.1, theta_ref_rad=0.0,
                   disturbance_time_s=0.02, fall_limit_rad=math.radians(45.0),
                   torque_limit_nm=2.0)


def test_cost_hand_computed() -> None:
    state = np.array([[0.0, 0, 0.1, 0], [0.1, 0, -0.2, 0], [0.3, 0, 0.05, 0], [0.1, 0, 0.0, 0],
                      [9.0, 0, 9.0, 0]])                     # row 4 is beyond N = 4: ignored
    u = np.array([1.0, -0.5, 0.25, 0.0, 100.0])
    w = ObjectiveWeights(q_theta=2.0, q_x=3.0, r_u=0.5, q_d=10.0)
    # q_theta sum|theta| = 2 * 0.35; q_x sum|0.1 - x| = 3 * (0.1 + 0 + 0.2 + 0);
    # r_u sum|u| = 0.5 * 1.75; q_d |theta| for k >= k_d = 2: 10 * 0.05
    expected = 2 * 0.35 + 3 * 0.3 + 0.5 * 1.75 + 10 * 0.05
    assert cost_from_arrays(state, u, SPEC, w) == pytest.approx(expected, rel=1e-12)


def test_no_disturbance_means_no_qd_term() -> None:
    spec = EpisodeSpec(steps=3, sample_time_s=0.01)
    state = np.zeros((3, 4))
    state[:, 2] = 0.1
    w = ObjectiveWeights(q_theta=1.0, q_x=0.0, r_u=0.0, q_d=5.0)
    assert cost_from_arrays(state, np.zeros(3), spec, w) == pytest.approx(0.3)
    w_td = ObjectiveWeights(q_theta=1.0, q_x=0.0, r_u=0.0, q_d=5.0, disturbance_time_s=0.01)
    assert cost_from_arrays(state, np.zeros(3), spec, w_td) == pytest.approx(0.3 + 5 * 0.2)


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_fall_penalty_finite_and_monotone_in_time_left(seed: int) -> None:
    rng = np.random.default_rng(seed)
    spec = EpisodeSpec(steps=200, sample_time_s=0.01, disturbance_time_s=1.0)
    state = rng.normal(0.0, 0.05, size=(200, 4))
    u = rng.normal(0.0, 0.5, size=200)
    full = cost_from_arrays(state, u, spec)
    costs = [cost_from_arrays(state[:n], u[:n], spec) for n in range(1, 200)]
    assert all(math.isfinite(c) for c in costs)
    # Falling earlier (more time left) always costs more; any fall costs more than no fall here.
    assert np.all(np.diff(costs) < 0.0)
    assert min(costs) > full
    per_sample = fall_sample_cost(spec, ObjectiveWeights())
    assert costs[0] - costs[1] == pytest.approx(per_sample - _row_cost(state[1], u[1], 1, spec))


def _row_cost(s: np.ndarray, u: float, k: int, spec: EpisodeSpec) -> float:
    w = ObjectiveWeights()
    k_d = round(spec.disturbance_time_s / spec.sample_time_s)
    return (w.q_theta * abs(s[2]) + w.q_x * abs(s[0]) + w.r_u * abs(u)
            + (w.q_d * abs(s[2]) if k >= k_d else 0.0))


def test_non_finite_samples_count_as_fall_never_nan() -> None:
    spec = EpisodeSpec(steps=10, sample_time_s=0.01)
    state = np.zeros((10, 4))
    state[4, 2] = np.nan
    state[6, 0] = np.inf
    j = cost_from_arrays(state, np.zeros(10), spec)
    w = ObjectiveWeights()
    assert math.isfinite(j)
    assert j == pytest.approx(w.fall_offset + 6 * fall_sample_cost(spec, w))


def test_trajectory_cost_uses_fall_time_and_effort_choice() -> None:
    scenario = SimpleNamespace(steps=10, sample_time_s=0.01, x_ref_m=0.0, theta_ref_deg=0.0,
                               disturbances=(), fall_limit_deg=45.0,
                               actuator=SimpleNamespace(torque_limit_nm=2.0))
    state = np.zeros((10, 4))
    traj = SimpleNamespace(scenario=scenario, state=state, torque_cmd_nm=np.full(10, 3.0),
                           torque_applied_nm=np.full(10, 2.0), fallen=True, fall_time_s=0.035)
    w = ObjectiveWeights(r_u=1.0, fall_offset=7.0)
    spec = EpisodeSpec.from_scenario(scenario)
    # samples 0..3 kept (fall sample k = 3 included), 6 missing
    expected = 4 * 3.0 + 7.0 + 6 * fall_sample_cost(spec, w)
    assert trajectory_cost(traj, w) == pytest.approx(expected)
    w_app = ObjectiveWeights(r_u=1.0, fall_offset=7.0, effort='applied')
    assert trajectory_cost(traj, w_app) == pytest.approx(expected - 4 * 1.0)


def test_evaluate_candidate_means_over_seeds() -> None:
    calls = []

    def runner(scenario, controller, seed=None, controller_options=None):
        calls.append((controller, seed, dict(controller_options)))
        state = np.zeros((scenario.steps, 4))
        state[:, 2] = 0.01 * seed
        return SimpleNamespace(scenario=scenario, state=state,
                               torque_cmd_nm=np.zeros(scenario.steps),
                               torque_applied_nm=np.zeros(scenario.steps), fallen=False,
                               fall_time_s=None)

    scenario = SimpleNamespace(steps=5, sample_time_s=0.01, x_ref_m=0.0, theta_ref_deg=0.0,
                               disturbances=(), fall_limit_deg=45.0,
                               actuator=SimpleNamespace(torque_limit_nm=2.0))
    mean, costs = evaluate_candidate([1e-3, 2e-4, 3e-5], [scenario], [1, 3], runner=runner,
                                     controller='dflc')
    assert costs.shape == (1, 2)
    np.testing.assert_allclose(costs, [[0.05, 0.15]])
    assert mean == pytest.approx(0.1)
    assert calls[0] == ('dflc', 1, {'eta_w': 1e-3, 'eta_c': 2e-4, 'eta_sigma': 3e-5})


def test_validation_errors() -> None:
    with pytest.raises(ObjectiveError, match='q_x'):
        ObjectiveWeights(q_x=-1.0)
    with pytest.raises(ObjectiveError, match='effort'):
        ObjectiveWeights(effort='both')
    with pytest.raises(ObjectiveError, match='state'):
        cost_from_arrays(np.zeros((3, 3)), np.zeros(3), SPEC)
    with pytest.raises(ObjectiveError, match='eta'):
        eta_options([1.0, 2.0])


@pytest.mark.parametrize('seed', [3, 4])
def test_telemetry_free_episode_matches_runner_by_name(seed: int) -> None:
    from balancebot_sim.scenario import load_scenario
    from balancebot_tuner.episode import run_episode
    from balancebot_tuner.objective import episode_cost

    scenario = load_scenario('case1', overrides={'duration_s': 0.5})
    eta = [2e-3, 3e-4, 5e-5]
    traj = run_episode(scenario, 'dflc', seed=seed, controller_options=eta_options(eta))
    assert episode_cost(scenario, 'dflc', seed, eta) == trajectory_cost(traj)
