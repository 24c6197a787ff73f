"""Tests of the fuzzy cores: memberships (eq 6), firing (7-8), output (9), projection (21)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import skfuzzy
from balancebot_control.fcmac import FCMAC, FCMACError
from balancebot_control.fusion import FusionError, TorqueFusion
from balancebot_control.normalization import PAPER_TILT_RANGES, NormalizationError, Normalizer
from balancebot_control.sdfs import SDFS, SDFSError, asymmetric_gaussian, default_spread
from balancebot_control.t1fnn import T1FNN


@pytest.mark.parametrize('seed', range(5))
def test_membership_matches_skfuzzy_gauss2mf(seed):
    rng = np.random.default_rng(seed)
    z = np.linspace(0.0, 1.0, 201)
    c = rng.uniform(0.1, 0.9)
    s_left, s_right = rng.uniform(0.05, 0.6, 2)
    ours = asymmetric_gaussian(z, c, s_left, s_right)
    ref = skfuzzy.gauss2mf(z, c, s_left, c, s_right)
    np.testing.assert_allclose(ours, ref, rtol=1e-12, atol=1e-15)
    assert asymmetric_gaussian(c, c, s_left, s_right) == 1.0


@pytest.mark.parametrize('seed', range(3))
def test_sdfs_firing_and_output_by_hand(seed):
    rng = np.random.default_rng(seed)
    fs = SDFS(2, 3)
    fs.params['w'][...] = rng.uniform(-1, 1, 3)
    fs.params['sigma_left'][...] = rng.uniform(0.1, 0.5, (2, 3))
    fs.params['sigma_right'][...] = rng.uniform(0.1, 0.5, (2, 3))
    z = rng.uniform(0, 1, 2)
    mu = np.array([[skfuzzy.gauss2mf(np.array([z[i]]), fs.params['c'][i, k],
                                     fs.params['sigma_left'][i, k], fs.params['c'][i, k],
                                     fs.params['sigma_right'][i, k])[0] for k in range(3)]
                   for i in range(2)])
    f = mu.prod(axis=0)                     # eq 7: same-rank sets of all inputs
    fbar = f / f.sum()                      # eq 8
    np.testing.assert_allclose(fs.memberships(z), mu, rtol=1e-12)
    np.testing.assert_allclose(fs.firing(z), fbar, rtol=1e-12)
    np.testing.assert_allclose(fs.output(z), fbar @ fs.params['w'], rtol=1e-12)  # eq 9


def test_t1fnn_is_full_grid_and_fcmac_has_layers():
    t1 = T1FNN(2, 3)
    assert t1.n_rules == 9
    fc = FCMAC(2, 3, n_layers=2)
    assert fc.n_rules == 18
    assert SDFS(2, 3).n_rules == 3
    z = np.array([0.3, 0.8])
    sig = t1.params['sigma'][0]
    mu = np.exp(-0.5 * ((z[:, None] - t1.params['c'][0]) / sig) ** 2)
    f = np.array([mu[0, a] * mu[1, b] for a in range(3) for b in range(3)])
    np.testing.assert_allclose(t1.firing(z), f / f.sum(), rtol=1e-12)
    with pytest.raises(FCMACError, match='n_layers'):
        FCMAC(2, 3, n_layers=1)


def test_projection_bounds():
    fs = SDFS(2, 3, w_max=2.0, sigma_min=0.05, sigma_max=1.0)
    fs.params['w'][...] = [-5.0, 0.5, 7.0]
    fs.params['c'][0, 0] = -0.3
    fs.params['c'][1, 2] = 1.4
    fs.params['sigma_left'][0, 1] = 0.001
    fs.params['sigma_right'][1, 1] = 3.0
    fs.project()
    np.testing.assert_array_equal(fs.params['w'], [-2.0, 0.5, 2.0])
    assert fs.params['c'].min() >= 0.0 and fs.params['c'].max() <= 1.0
    assert fs.params['sigma_left'].min() >= 0.05
    assert fs.params['sigma_right'].max() <= 1.0


def test_default_spread_crosses_at_half():
    s = default_spread(3)
    assert math.isclose(asymmetric_gaussian(0.25, 0.0, s, s), 0.5, rel_tol=1e-12)


def test_normalizer_eq5_and_errors():
    norm = Normalizer(PAPER_TILT_RANGES)
    z = norm.normalize([math.radians(10.0), math.radians(-300.0)])
    np.testing.assert_allclose(z, [0.75, 0.0])
    with pytest.raises(NormalizationError, match='expects 2 inputs'):
        norm.normalize([0.0])
    with pytest.raises(NormalizationError, match='min < max'):
        Normalizer([(1.0, -1.0)])
    with pytest.raises(NormalizationError, match='NaN'):
        norm.normalize([math.nan, 0.0])


def test_sdfs_errors_name_the_value():
    with pytest.raises(SDFSError, match='n_sets'):
        SDFS(2, 1)
    with pytest.raises(SDFSError, match='sigma_min'):
        SDFS(2, 3, sigma_min=0.0)
    with pytest.raises(SDFSError, match='finite normalized inputs'):
        SDFS(2, 3).output([0.1, math.inf])


def test_fusion_eq4_saturation_and_cutoff():
    fu = TorqueFusion(0.7, 2.0, math.radians(45.0))
    assert math.isclose(fu.fuse(1.0, -1.0, 0.0), 0.4)
    assert fu.fuse(10.0, 10.0, 0.0) == 2.0
    assert fu.fuse(-10.0, 0.0, 0.0) == -2.0
    assert fu.fuse(1.0, 1.0, math.radians(50.0)) == 0.0
    assert fu.fallen and fu.fuse(1.0, 1.0, 0.0) == 0.0
    fu.reset()
    assert fu.fuse(1.0, 1.0, 0.0) == 1.0
    with pytest.raises(FusionError, match='alpha'):
        TorqueFusion(alpha=1.5)
    with pytest.raises(FusionError, match='torque_limit_nm'):
        fu.set_torque_limit(-1.0)
