"""Fuzzy controllers through the registry: construction, options, determinism, closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
from balancebot_control.interfaces import ControllerError, Observation, Reference
from balancebot_control.learning import (
    DEFAULT_ETA_FILE,
    FuzzyBranch,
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
    ctl = make_controller('dflc', case1, eta_w=2e-3, eta_c=3e-4, eta_sigma=4e-5)
    for br in (ctl.tilt, ctl.wheel):
        assert br.eta == {'eta_w': 2e-3, 'eta_c': 3e-4, 'eta_sigma': 4e-5}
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
    from balancebot_control.lqr import design_lqr

    k = design_lqr(case1)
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
