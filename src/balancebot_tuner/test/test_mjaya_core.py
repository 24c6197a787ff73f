"""MJaya core: eq (16) update, projection (15a), greedy rule, determinism, convergence."""

from __future__ import annotations

import numpy as np
import pytest
from balancebot_tuner.mjaya import (
    Bounds,
    MJaya,
    MJayaConfig,
    MJayaError,
    jaya_update,
    project,
    run_optimizer,
)
from hypothesis import given, settings
from hypothesis import strategies as st


def test_jaya_update_hand_computed() -> None:
    x = np.array([[0.5, 0.2], [-0.5, 0.2]])
    best = np.array([1.0, 0.4])
    rep = np.array([[0.0, 0.1], [0.0, 0.1]])
    r1 = np.array([[0.5, 0.25], [0.5, 0.25]])
    r2 = np.array([[0.2, 1.0], [0.2, 1.0]])
    # x + r1 (best - |x|) - r2 (rep - |x|), by hand:
    # 0.5 + 0.5*0.5 - 0.2*(-0.5) = 0.85;   0.2 + 0.25*0.2 - 1.0*(-0.1) = 0.35
    # -0.5 + 0.5*(1 - 0.5) - 0.2*(0 - 0.5) = -0.15
    expected = np.array([[0.85, 0.35], [-0.15, 0.35]])
    np.testing.assert_allclose(jaya_update(x, best, rep, r1, r2), expected, rtol=0, atol=1e-15)


@pytest.mark.parametrize('seed', [0, 1, 2])
@pytest.mark.parametrize('p', [0.0, 0.5, 1.0])
def test_ask_matches_eq16_with_replayed_draws(seed: int, p: float) -> None:
    bounds = Bounds(lower=(0.0, 0.0, 0.0), upper=(10.0, 10.0, 10.0))
    init = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [2.0, 2.0, 2.0], [7.0, 1.0, 0.5]])
    costs = np.array([3.0, 9.0, 1.0, 5.0])       # best = 2, worst = 1, second-worst = 3
    opt = MJaya(bounds, MJayaConfig(population=4, iterations=3, p_second_worst=p, lipschitz=0.1),
                np.random.default_rng(seed), initial=init)
    np.testing.assert_array_equal(opt.ask(), init)
    opt.tell(costs)
    proposal = opt.ask()
    replay = np.random.default_rng(seed)          # the initial population drew nothing
    r1, r2, coin = replay.random((4, 3)), replay.random((4, 3)), replay.random(4)
    rep = np.where((coin < p)[:, None], init[3], init[1])
    expected = np.clip(init + r1 * (init[2] - init) - r2 * (rep - init), 0.0, 10.0)
    np.testing.assert_allclose(proposal, expected, rtol=0, atol=1e-12)


def test_classic_always_uses_worst() -> None:
    init = np.array([[1.0, 1.0, 1.0], [4.0, 4.0, 4.0], [2.0, 2.0, 2.0]]) * 1e-3
    bounds = Bounds(lower=(0.0, 0.0, 0.0), upper=(1.0, 1.0, 1.0))
    opt = MJaya(bounds, MJayaConfig(population=3, iterations=2, p_second_worst=1.0,
                                    classic=True), np.random.default_rng(3), initial=init)
    opt.ask()
    opt.tell([1.0, 3.0, 2.0])
    replay = np.random.default_rng(3)
    r1, r2 = replay.random((3, 3)), replay.random((3, 3))
    expected = init + r1 * (init[0] - init) - r2 * (init[1] - init)
    np.testing.assert_allclose(opt.ask(), np.clip(expected, 0.0, 1.0), atol=1e-15)


@pytest.mark.parametrize('seed', [0, 7])
def test_projection_keeps_box_and_step_cap(seed: int) -> None:
    bounds = Bounds()
    rng = np.random.default_rng(seed)
    raw = rng.normal(0.0, 0.05, size=(500, 3))
    raw[0] = [np.nan, np.inf, -np.inf]
    lower, upper = bounds.arrays()
    out = project(raw, bounds, step_cap=2.0)
    assert np.all(out >= lower) and np.all(out <= upper)
    cap = 2e-3                                     # 2 / L_J with L_J = 1000
    capped = project(raw, bounds, step_cap=cap)
    assert np.all(capped.max(axis=1) <= cap) and np.all(capped >= lower)
    assert np.any(out.max(axis=1) > cap)           # the cap did bite


@pytest.mark.parametrize('seed', [0, 1])
def test_optimizer_candidates_respect_lipschitz_cap(seed: int) -> None:
    config = MJayaConfig(population=8, iterations=6, lipschitz=500.0)   # cap = 0.003996
    opt = MJaya(Bounds(), config, np.random.default_rng(seed))
    result = run_optimizer(opt, lambda c: -np.sum(c, axis=1))   # pushes towards the upper bounds
    cands = np.concatenate([np.array(r.candidates) for r in result.history])
    assert cands.max() <= config.step_cap
    assert np.all(cands >= np.array(Bounds().lower))


def test_empty_admissible_set_raises() -> None:
    with pytest.raises(MJayaError, match='admissible set'):
        MJaya(Bounds(), MJayaConfig(lipschitz=1e5), np.random.default_rng(0))


def _sphere_log(c: np.ndarray) -> np.ndarray:
    opt = np.array([2e-3, 5e-4, 1e-4])
    return np.sum(np.log10(c / opt) ** 2, axis=1)


def _sphere_lin(c: np.ndarray) -> np.ndarray:
    opt = np.array([2e-3, 5e-4, 1e-4])
    scale = np.array(Bounds().upper)
    return np.sum(((c - opt) / scale) ** 2, axis=1)


@pytest.mark.parametrize('seed', [0, 1, 2])
@pytest.mark.parametrize(('log_space', 'func'), [(False, _sphere_lin), (True, _sphere_log)])
def test_converges_on_analytic_function(seed: int, log_space: bool, func) -> None:
    config = MJayaConfig(population=12, iterations=40, log_space=log_space)
    opt = MJaya(Bounds(), config, np.random.default_rng(seed))
    result = run_optimizer(opt, func)
    first = result.history[0].best_j
    assert result.best_j < 0.01 * first
    assert result.best_j < 1e-3
    best = [r.best_ever_j for r in result.history]
    assert np.all(np.diff(best) <= 0.0)
    assert result.evaluations == 12 * 40


@pytest.mark.parametrize('seed', [0, 5])
def test_greedy_population_costs_never_increase(seed: int) -> None:
    opt = MJaya(Bounds(), MJayaConfig(population=6, iterations=8, greedy=True),
                np.random.default_rng(seed))
    opt.ask()
    opt.tell(_sphere_lin(opt.ask()))
    before = opt.costs.copy()
    for _ in range(6):
        cand = opt.ask()
        j = _sphere_lin(cand)
        opt.tell(j)
        after = opt.costs
        np.testing.assert_array_equal(after, np.minimum(before, j))
        before = after.copy()


def test_non_greedy_replaces_population() -> None:
    opt = MJaya(Bounds(), MJayaConfig(population=5, iterations=3, greedy=False),
                np.random.default_rng(0))
    opt.tell(_sphere_lin(opt.ask()))
    cand = opt.ask()
    j = np.full(5, 1e6)                        # all worse: non-greedy keeps them anyway
    opt.tell(j)
    np.testing.assert_array_equal(opt.population, cand)
    np.testing.assert_array_equal(opt.costs, j)
    assert opt.result().best_j < 1e6           # best ever is still remembered


@pytest.mark.parametrize('seed', [0, 11])
def test_same_seed_same_history_and_state_round_trip(seed: int) -> None:
    def run(split: bool) -> list[dict]:
        config = MJayaConfig(population=5, iterations=6, p_second_worst=0.5)
        opt = MJaya(Bounds(), config, np.random.default_rng(seed))
        for _ in range(3):
            opt.tell(_sphere_log(opt.ask()))
        if split:                                # resume a fresh optimizer from the state
            state = opt.state_dict()
            opt = MJaya(Bounds(), config, np.random.default_rng(999))
            opt.load_state_dict(state)
        run_optimizer(opt, _sphere_log)
        return [r.to_dict() for r in opt.history]

    assert run(False) == run(False)
    assert run(False) == run(True)


def test_validation_errors_name_the_setting() -> None:
    with pytest.raises(MJayaError, match='population'):
        MJayaConfig(population=2)
    with pytest.raises(MJayaError, match='p_second_worst'):
        MJayaConfig(p_second_worst=1.5)
    with pytest.raises(MJayaError, match=r'bounds\.eta_c'):
        Bounds(lower=(1e-4, 1e-2, 1e-5), upper=(1e-2, 5e-3, 1e-3))
    with pytest.raises(MJayaError, match='rng'):
        MJaya(Bounds(), MJayaConfig(), None)
    opt = MJaya(Bounds(), MJayaConfig(population=3, iterations=1), np.random.default_rng(0))
    with pytest.raises(MJayaError, match='ask'):
        opt.tell([1.0, 2.0, 3.0])
    opt.ask()
    with pytest.raises(MJayaError, match='finite'):
        opt.tell([1.0, np.nan, 3.0])
    with pytest.raises(MJayaError, match='expected 3 costs'):
        opt.tell([1.0, 2.0])
    opt.tell([1.0, 2.0, 3.0])
    with pytest.raises(MJayaError, match='iterations'):
        opt.ask()


def test_cores_import_without_rclpy() -> None:
    import subprocess
    import sys

    code = ('import sys; sys.modules["rclpy"] = None; import balancebot_tuner.mjaya, '
            'balancebot_tuner.objective, balancebot_tuner.evaluation, '
            'balancebot_tuner.checkpoint, balancebot_tuner.tune')
    subprocess.run([sys.executable, '-c', code], check=True)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=3,
                max_size=3),
       st.floats(min_value=1e-3, max_value=1e4))
def test_projection_property_idempotent_and_admissible(raw: list[float], lipschitz: float) -> None:
    config = MJayaConfig(lipschitz=lipschitz)
    bounds = Bounds()
    out = project(np.array(raw), bounds, config.step_cap)
    lower, upper = bounds.arrays()
    assert np.all(np.isfinite(out))
    assert np.all(out >= lower) and np.all(out <= upper) and out.max() < 2.0 / lipschitz
    np.testing.assert_array_equal(project(out, bounds, config.step_cap), out)
