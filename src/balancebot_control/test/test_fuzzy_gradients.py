"""Every adaptation law (11)-(14) (and the baselines') against a finite-difference gradient.

Convention (balancebot_control.learning): ``e = (y_ref - y1) - lambda y2`` and the plant is
taken as locally linear in the branch torque, ``y1 = y1_0 + s (u - u_0)`` with the assumed
sensitivity ``s`` (paper: -1/2). Then ``E(phi) = 1/2 (e_0 - s (u(phi) - u_0))^2`` and the update
must be ``Delta phi = -eta dE/dphi``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from balancebot_control.learning import FuzzyBranch, LearningError
from balancebot_control.normalization import TILT_RANGES, WHEEL_RANGES, NormalizationError

ETA = {'eta_w': 1e-2, 'eta_c': 5e-3, 'eta_sigma': 1e-3}


def _random_branch(learner, rng, ranges, *, sensitivity=-0.5, lam=0.0, gain=1.0):
    br = FuzzyBranch('b', ranges, learner=learner, output_gain=gain, u_max=1e6,
                     error_rate_weight=lam, output_sensitivity=sensitivity, **ETA)
    p = br.learner.params
    p['w'][...] = rng.uniform(-2, 2, p['w'].shape)
    p['c'][...] = np.clip(p['c'] + rng.uniform(-0.1, 0.1, p['c'].shape), 0.0, 1.0)
    for key in p:
        if key.startswith('sigma'):
            p[key][...] = rng.uniform(0.15, 0.5, p[key].shape)
    return br


@pytest.mark.parametrize('learner', ['dflc', 't1fnn', 'fcmac'])
@pytest.mark.parametrize('seed', range(4))
def test_updates_are_minus_eta_times_fd_gradient(learner, seed):
    rng = np.random.default_rng(seed)
    ranges = TILT_RANGES if seed % 2 == 0 else WHEEL_RANGES
    sensitivity = (-0.5, -1.3, 0.7, -0.5)[seed]
    lam = (0.0, 0.1, 0.5, 1.0)[seed]
    gain = (1.0, 2.0, 0.5, 1.0)[seed]
    br = _random_branch(learner, rng, ranges, sensitivity=sensitivity, lam=lam, gain=gain)
    hi = np.array([r[1] for r in ranges])
    inputs = rng.uniform(-0.8, 0.8, 2) * hi
    ref = 0.3 * hi[0] * rng.uniform(-1, 1)
    update = br.parameter_update(inputs, ref)
    e0 = br.error(inputs.tolist(), ref)
    z = br.normalizer.normalize(inputs)
    learner_obj = br.learner
    u0 = gain * learner_obj.output(z)

    def cost():
        u = gain * learner_obj.output(z)
        e = e0 - sensitivity * (u - u0)
        return 0.5 * e * e

    eta_of = {'w': ETA['eta_w'], 'c': ETA['eta_c'], 'sigma': ETA['eta_sigma']}
    checked = 0
    for key, group in learner_obj.groups.items():
        p = learner_obj.params[key]
        fd = np.zeros_like(p)
        for idx in np.ndindex(p.shape):
            old = p[idx]
            h = 1e-6
            p[idx] = old + h
            e_plus = cost()
            p[idx] = old - h
            e_minus = cost()
            p[idx] = old
            fd[idx] = (e_plus - e_minus) / (2 * h)
        expected = -eta_of[group] * fd
        np.testing.assert_allclose(update[key], expected, rtol=1e-5,
                                   atol=1e-9 * max(1.0, np.abs(expected).max()), err_msg=key)
        checked += 1
    assert checked == len(learner_obj.groups)


@pytest.mark.parametrize('seed', range(3))
def test_spread_update_only_on_active_side(seed):
    rng = np.random.default_rng(seed)
    br = _random_branch('dflc', rng, TILT_RANGES)
    inputs = rng.uniform(-0.3, 0.3, 2) * np.array([r[1] for r in TILT_RANGES])
    z = br.normalizer.normalize(inputs)
    upd = br.parameter_update(inputs, 0.0)
    left = z[:, None] < br.learner.params['c']
    assert np.all(upd['sigma_right'][left] == 0.0)
    assert np.all(upd['sigma_left'][~left] == 0.0)
    assert np.any(upd['sigma_left'][left] != 0.0)


def test_paper_law_11_literally():
    """With s = -1/2, G = 1: w <- w - 1/2 eta_w e fbar (eq 11)."""
    br = FuzzyBranch('tilt', TILT_RANGES, learner='dflc', **ETA, w_init_epsilon=0.0)
    br.reset()
    inputs = (math.radians(5.0), math.radians(20.0))
    fbar = br.learner.firing(br.normalizer.normalize(inputs))
    w0 = br.learner.params['w'].copy()
    e = 0.0 - inputs[0]
    br.step(inputs, 0.0)
    np.testing.assert_allclose(br.learner.params['w'], w0 - 0.5 * ETA['eta_w'] * e * fbar)


def test_step_moves_output_against_error():
    """Forward lean (theta > 0): the tilt branch learns more positive (forward) torque."""
    br = FuzzyBranch('tilt', TILT_RANGES, learner='dflc', **ETA)
    inputs = (math.radians(8.0), 0.0)
    before = br.output(inputs)
    for _ in range(50):
        br.step(inputs, 0.0)
    assert br.output(inputs) > before


def test_branch_setters_validate():
    br = FuzzyBranch('tilt', TILT_RANGES)
    with pytest.raises(LearningError, match='eta_w'):
        br.set_learning_rates(0.5, 1e-4, 1e-5)
    with pytest.raises(LearningError, match='eta_sigma'):
        br.set_learning_rates(1e-3, 1e-4, -1.0)
    with pytest.raises(LearningError, match='u_max'):
        br.set_saturation(0.0)
    with pytest.raises(LearningError, match='output_gain'):
        br.set_output_gain(math.nan)
    with pytest.raises(LearningError, match='unknown learner'):
        FuzzyBranch('tilt', TILT_RANGES, learner='anfis')
    with pytest.raises(NormalizationError, match='expects 2 inputs'):
        br.step((0.1, 0.2, 0.3), 0.0)
    br.set_learning_rates(0.0, 0.0, 0.0)
    assert br.eta == {'eta_w': 0.0, 'eta_c': 0.0, 'eta_sigma': 0.0}


@pytest.mark.parametrize('learner', ['dflc', 't1fnn', 'fcmac'])
@pytest.mark.parametrize('seed', range(3))
def test_pure_float_hot_path_equals_numpy_reference(learner, seed):
    rng = np.random.default_rng(seed)
    fast = _random_branch(learner, rng, TILT_RANGES, lam=0.1)
    ref = FuzzyBranch('b', TILT_RANGES, learner=learner, u_max=1e6, error_rate_weight=0.1,
                      **ETA)
    ref.learner.load_params(fast.learner.copy_params())
    hi = np.array([r[1] for r in TILT_RANGES])
    for _ in range(20):
        inputs = rng.uniform(-1.2, 1.2, 2) * hi          # also outside the range (clipping)
        # reference: numpy gradients of the same law, then the projection
        upd = ref.parameter_update(inputs, 0.0)
        y_ref = ref.learner.output(ref.normalizer.normalize(inputs))
        for key, delta in upd.items():
            ref.learner.params[key] += delta
        ref.learner.project()
        u = fast.step(inputs, 0.0)
        assert math.isclose(u, y_ref, rel_tol=1e-9, abs_tol=1e-12)
        for key in ref.learner.params:
            np.testing.assert_allclose(fast.learner.params[key], ref.learner.params[key],
                                       rtol=1e-9, atol=1e-12, err_msg=key)
