"""Fuzzy controllers through the registry: construction, options, determinism, closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
from balancebot_control.interfaces import ControllerError, Observation, Reference
from balancebot_control.learning import (
    DEFAULT_ETA_FILE,
    DFLC_POSITION_LOOP,
    LEAN_K_V,
    LEAN_K_X,
    LEAN_MAX_RAD,
    FuzzyBranch,
    LeanReference,
    LearningError,
    branch_options,
    load_eta,
    make_mjaya_dflc_controller,
)
from balancebot_control.registry import make_controller
from balancebot_sim.scenario import load_scenario

FUZZY = ('dflc', 'dflc-literal', 'mjaya-dflc', 't1fnn', 'fcmac')


@pytest.fixture(scope='module')
def case1():
    return load_scenario('case1')


@pytest.mark.parametrize('name', FUZZY)
def test_factories_build_and_are_deterministic(name, case1):
    ctl = make_controller(name, case1)
    assert ctl.name == name
    obs = Observation(0.0, 0.01, 0.02, math.radians(3.0), math.radians(10.0))
    outs = []
    for _ in range(2):
        ctl.reset(np.random.default_rng(7))
        outs.append([ctl.compute(obs, Reference()) for _ in range(5)])
    assert outs[0] == outs[1]
    tel = ctl.telemetry()
    assert 'tilt.w0' in tel and 'wheel.e' in tel
    assert all(isinstance(v, float) for v in tel.values())


def test_eta_options_reach_both_branches(case1):
    eta = {'eta_w': 2e-3, 'eta_c': 3e-4, 'eta_sigma': 4e-5}
    ctl = make_controller('dflc', case1, position_loop=False, **eta)
    for br in (ctl.tilt, ctl.wheel):
        assert br.eta == eta
    # Default (position loop): the wheel antecedents stay at the prior whatever eta says.
    ctl = make_controller('dflc', case1, **eta)
    assert ctl.tilt.eta == eta
    assert ctl.wheel.eta == {'eta_w': 2e-3, 'eta_c': 0.0, 'eta_sigma': 0.0}
    assert ctl.frozen_eta == {'tilt': (), 'wheel': ('eta_c', 'eta_sigma')}
    with pytest.raises(ControllerError, match='eta_c'):
        make_controller('dflc', case1, eta_c=1.0)
    with pytest.raises(ControllerError, match='unknown option'):
        make_controller('t1fnn', case1, gain=3)


def test_mjaya_reads_tuned_file_or_says_it_fell_back(case1, tmp_path):
    missing = make_mjaya_dflc_controller(case1, eta_file=tmp_path / 'nope.yaml')
    assert 'not found' in missing.description and 'DEFAULT' in missing.description
    f = tmp_path / 'tuned.yaml'
    eta = '  ros__parameters: {eta_w: 0.005, eta_c: 0.001, eta_sigma: 0.0001}\n'
    f.write_text('tilt_dflc:\n' + eta + 'wheel_dflc:\n' + eta)
    tuned = make_mjaya_dflc_controller(case1, eta_file=f)
    assert tuned.tilt.eta['eta_w'] == 0.005 and str(f) in tuned.description
    bad = tmp_path / 'bad.yaml'
    bad.write_text('tilt_dflc: {}\n')
    with pytest.raises(LearningError, match=r'tilt_dflc\.ros__parameters'):
        load_eta(bad, 'tilt')


def test_default_eta_file_within_table1_bounds():
    for branch in ('tilt', 'wheel'):
        eta = load_eta(DEFAULT_ETA_FILE, branch)
        FuzzyBranch('x', [(-1, 1), (-1, 1)], **eta)   # validates against Table 1


def test_literal_variant_is_paper_config(case1):
    ctl = make_controller('dflc-literal', case1)
    ctl.reset(np.random.default_rng(0))
    for br in (ctl.tilt, ctl.wheel):
        assert np.all(np.abs(br.learner.params['w']) <= 1e-3)
        assert br.output_gain == 1.0 and br.error_rate_weight == 0.0
        np.testing.assert_allclose(br.learner.params['c'][0], [0.0, 0.5, 1.0])


@pytest.mark.parametrize('learner', ['dflc', 't1fnn', 'fcmac'])
def test_prior_matches_lqr_slope_at_upright(learner, case1):
    from balancebot_control.learning import PRIOR_Q, PRIOR_R
    from balancebot_control.lqr import design_lqr

    k = design_lqr(case1, PRIOR_Q, PRIOR_R)
    br = FuzzyBranch(**branch_options('tilt', learner, case1), w_init_epsilon=0.0)
    h = 1e-4
    slope = (br.output((h, 0.0)) - br.output((-h, 0.0))) / (2 * h)
    assert slope == pytest.approx(-k[2] / 0.7, rel=0.1)


@pytest.mark.parametrize('seed', range(2))
@pytest.mark.parametrize('case', ['case1', 'case2'])
def test_dflc_balances_with_runner(case, seed):
    from balancebot_tuner.episode import run_episode

    traj = run_episode(load_scenario(case), 'dflc', seed=seed)
    assert not traj.fallen
    assert abs(math.degrees(traj.state[-1, 2])) < 10.0


def test_lean_reference_sign_bound_and_validation():
    lean = LeanReference(0.12, 0.23, math.radians(1.5))
    # Ahead of x_ref or rolling forward -> asked to lean back (negative theta_ref).
    assert lean(0.1, 0.0) == pytest.approx(-0.012)
    assert lean(0.0, -0.1) == pytest.approx(0.023)
    assert lean(0.3, 0.0, x_ref_m=0.2, theta_ref_rad=0.01) == pytest.approx(0.01 - 0.012)
    assert lean(50.0, 3.0) == pytest.approx(-math.radians(1.5))
    assert lean(-50.0, -3.0) == pytest.approx(math.radians(1.5))
    assert LeanReference(0.0, 0.0)(5.0, 5.0, theta_ref_rad=0.02) == 0.02
    with pytest.raises(LearningError, match='lean_k_x'):
        LeanReference(-1.0, 0.2)
    with pytest.raises(LearningError, match='lean_max'):
        LeanReference(0.1, 0.2, 0.0)


@pytest.mark.parametrize('learner', ['dflc', 't1fnn', 'fcmac'])
def test_position_loop_feeds_the_lean_to_the_tilt_branch(learner, case1):
    obs = Observation(0.0, 0.15, 0.05, math.radians(2.0), 0.0)
    ref = Reference(x_m=0.05, theta_rad=0.0)
    on = make_controller(learner, case1, position_loop=True, eta_c=2e-3)
    on.reset(np.random.default_rng(3))
    on.compute(obs, ref)
    want = -(LEAN_K_X * 0.10 + LEAN_K_V * 0.05)
    assert abs(want) < LEAN_MAX_RAD
    assert on.tilt.last_error == pytest.approx(want - obs.theta_rad)
    assert on.wheel.last_error == pytest.approx(ref.x_m - obs.x_m)
    # Wheel antecedents fixed at the prior (after every eta option), tilt keeps its rates.
    assert on.wheel.eta['eta_c'] == 0.0 and on.wheel.eta['eta_sigma'] == 0.0
    assert on.wheel.eta['eta_w'] > 0.0 and on.tilt.eta['eta_c'] == 2e-3
    off = make_controller(learner, case1, position_loop=False)
    off.reset(np.random.default_rng(3))
    off.compute(obs, ref)
    assert off.lean is None
    assert off.tilt.last_error == pytest.approx(-obs.theta_rad)
    assert off.wheel.eta['eta_c'] > 0.0
    both = make_controller(learner, case1, position_loop=True, wheel_antecedents=True,
                           lean_k_x=0.0, lean_k_v=0.0)
    both.compute(obs, ref)
    assert both.tilt.last_error == pytest.approx(-obs.theta_rad)
    assert both.wheel.eta['eta_c'] > 0.0
    assert (make_controller(learner, case1).lean is not None) == DFLC_POSITION_LOOP


def test_literal_variant_never_gets_the_position_loop_by_default(case1):
    ctl = make_controller('dflc-literal', case1)
    assert ctl.lean is None
    assert ctl.wheel.eta == ctl.tilt.eta


@pytest.mark.parametrize('seed', range(2))
@pytest.mark.parametrize('case', ['case1', 'case2'])
def test_position_loop_balances_and_bounds_the_drift(case, seed):
    from balancebot_tuner.episode import run_episode

    scenario = load_scenario(case)
    traj = run_episode(scenario, 'dflc', seed=seed, controller_options={'position_loop': True})
    assert not traj.fallen
    x_err = traj.state[:, 0] - scenario.x_ref_m
    # Without the loop these seeds end 1.4-2.6 m away (docs/dflc.md); LQR within 0.1 m.
    assert abs(x_err[-1]) < 0.3
    assert float(np.sqrt(np.mean(x_err ** 2))) < 0.5


def test_working_split_ranges_and_prior_weights(case1):
    """Issue 10 design: branch saturations limit/share, theta_dot range, own prior weights."""
    from balancebot_control.lqr import design_lqr
    from balancebot_control.normalization import PAPER_TILT_RANGES, TILT_RANGES

    limit = case1.actuator.torque_limit_nm
    ctl = make_controller('dflc', case1)
    assert ctl.tilt.u_max == pytest.approx(limit / 0.7)
    assert ctl.wheel.u_max == pytest.approx(limit / 0.3)
    assert ctl.tilt.normalizer.ranges == TILT_RANGES
    assert ctl.tilt.error_rate_weight == pytest.approx(0.3)
    lit = make_controller('dflc-literal', case1)
    assert lit.tilt.u_max == lit.wheel.u_max == limit
    assert lit.tilt.normalizer.ranges == PAPER_TILT_RANGES
    # the fused prior is the LQR law of prior_q near upright (both shares)
    q = (1.0, 10.0, 300.0, 1.0)
    ctl = make_controller('dflc', case1, prior_q=list(q), prior_r=2.0, adapt=False)
    k = design_lqr(case1, q, 2.0)
    h = 1e-4
    for br, col in ((ctl.tilt, 2), (ctl.wheel, 0)):
        share = 0.7 if br is ctl.tilt else 0.3
        slope = share * (br.output((h, 0.0)) - br.output((-h, 0.0))) / (2 * h)
        assert slope == pytest.approx(-k[col], rel=0.1)
    with pytest.raises(LearningError, match='prior_q'):
        make_controller('dflc', case1, prior_q=[1.0, 2.0])
    with pytest.raises(LearningError, match='prior_r'):
        make_controller('dflc', case1, prior_r=0.0)
