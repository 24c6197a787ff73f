"""Batched controllers against the scalar ones, row by row (balancebot_control.batch_control).

For every registry controller, B scalar controllers with different scenarios (plants, hence LQR
gains and priors; torque and fall limits), options and learning rates per row are built and
reset with distinct generators, copied into one batch, and both are driven with the same
observation sequences: the torques must agree to 1e-9 at every one of >= 1000 steps, with rows
dropped and reordered by ``keep`` mid-sequence, a row through the fall latch and inputs beyond
the normalization ranges. No telemetry is read during the run (the batch does not need it); at
the end the learned parameters are compared too.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from balancebot_control.batch_control import BatchControlError, make_batch_controller
from balancebot_control.interfaces import Observation, Reference
from balancebot_control.lqr import LQRController
from balancebot_control.registry import controller_names, make_controller
from balancebot_sim.scenario import load_scenario

STEPS = 1200
TOL = 1e-9
FALL_ROW = 2          # this row's tilt goes beyond every fall cutoff for a few samples
FALL_STEPS = range(300, 306)

#: per-row options of each controller (row b uses ROW_OPTIONS[name][b % len])
ROW_OPTIONS = {
    'lqr': [{}, {'q': (50.0, 2.0, 300.0, 1.0)}, {'r': 2.0}, {'saturate': False},
            {'gain': (-3.0, -4.0, -30.0, -3.0)}],
    'pid': [{}, {'ki_theta': 2.0, 'ki_x': 0.1}, {'ki_theta': 5.0, 'integral_limit_nm': 0.05},
            {'saturate': False, 'ki_x': 0.3}, {'kp_theta': 20.0, 'theta_sp_max_deg': 3.0}],
}
FUZZY_ROWS = [{}, {'eta_w': 2e-3, 'eta_c': 3e-4, 'eta_sigma': 4e-5},
              {'eta_w': 1e-2, 'eta_c': 5e-3, 'eta_sigma': 1e-3}, {'adapt': False},
              {'position_loop': False, 'error_rate_weight_tilt': 0.1},
              {'prior': False, 'eta_w': 5e-3}]
FUZZY = ('dflc', 'dflc-literal', 'mjaya-dflc', 't1fnn', 'fcmac')
ROW_OPTIONS.update(dict.fromkeys(FUZZY, FUZZY_ROWS))


@pytest.fixture(scope='module')
def scenarios():
    """case1, case2, experiment and a variant with another plant and tighter limits."""
    base = load_scenario('case1')
    tight = dataclasses.replace(
        base, fall_limit_deg=30.0, plant=dataclasses.replace(base.plant, body_mass_kg=0.7),
        actuator=dataclasses.replace(base.actuator, torque_limit_nm=1.5))
    return [base, load_scenario('case2'), load_scenario('experiment'), tight]


def _scalar_rows(name, scenarios, n_rows, seed):
    ctls = []
    for b in range(n_rows):
        scenario = scenarios[(b + seed) % len(scenarios)]
        options = dict(ROW_OPTIONS[name][b % len(ROW_OPTIONS[name])])
        if scenario is scenarios[-1] and name in FUZZY:
            options['prior'] = False   # its own limits without a (slow) prior fit per learner
        ctl = make_controller(name, scenario, **options)
        ctl.reset(np.random.default_rng([seed, b]))
        ctls.append(ctl)
    return ctls


def _sequences(n_rows, seed):
    """Observations (STEPS, B, 4), sample times (STEPS, B), references (STEPS, B) x 2."""
    rng = np.random.default_rng(1000 + seed)
    scale = np.array([0.004, 0.02, 0.004, 0.04])
    walk = np.cumsum(rng.normal(0.0, 1.0, (STEPS, n_rows, 4)) * scale, axis=0)
    obs = 0.9 * walk + rng.normal(0.0, 1.0, (STEPS, n_rows, 4)) * scale * 3
    obs[:, :, 0] += 0.5 * np.sin(np.arange(STEPS) / 150.0)[:, None]     # beyond +-0.2 m
    obs[FALL_STEPS, FALL_ROW, 2] = math.radians(70.0)                    # the fall latch
    t = np.arange(STEPS)[:, None] * 0.01 + rng.uniform(0.0, 0.004, (STEPS, n_rows))
    t[500] = t[499]                                                      # dt = 0: default
    x_ref = np.where(np.arange(STEPS)[:, None] > 700, 0.05, 0.0) * np.ones(n_rows)
    theta_ref = np.full((STEPS, n_rows), math.radians(0.5))
    return obs, t, x_ref, theta_ref


def _scalar_torques(ctls, rows, k, sequences):
    obs, t, x_ref, theta_ref = sequences
    out = []
    for b in rows:
        o = Observation(float(t[k, b]), *map(float, obs[k, b]))
        out.append(ctls[b].compute(o, Reference(float(x_ref[k, b]), float(theta_ref[k, b]))))
    return np.array(out)


@pytest.mark.parametrize('seed', range(3))
@pytest.mark.parametrize('name', controller_names())
def test_batch_equals_scalar_rows(name, seed, scenarios):
    n_rows = 6
    ctls = _scalar_rows(name, scenarios, n_rows, seed)
    batch = make_batch_controller(ctls)
    assert batch is not None and batch.size == n_rows
    sequences = _sequences(n_rows, seed)
    obs, t, x_ref, theta_ref = sequences
    rows = np.arange(n_rows)
    worst = 0.0
    for k in range(STEPS):
        if k == 400:
            rows = rows[[0, 2, 3, 5]]            # episodes 1 and 4 ended
            batch.keep(np.array([0, 2, 3, 5]))
        elif k == 900:
            rows = rows[::-1]                    # reordered
            batch.keep(np.arange(rows.size)[::-1])
        u_scalar = _scalar_torques(ctls, rows, k, sequences)
        u_batch = batch.compute(t[k, rows], obs[k, rows], x_ref[k, rows], theta_ref[k, rows])
        assert u_batch.shape == (rows.size,)
        worst = max(worst, float(np.max(np.abs(u_batch - u_scalar))))
        assert worst <= TOL, f'{name} step {k}: |u_batch - u_scalar| = {worst:g}'
    assert batch.size == rows.size == 4
    telemetry = getattr(batch, 'telemetry', None)
    if telemetry is not None:
        tel = telemetry()
        for j, b in enumerate(rows):
            for key, value in ctls[b].telemetry().items():
                assert abs(tel[key][j] - value) <= TOL, (name, b, key)
    if hasattr(ctls[0], 'fusion'):
        fallen = [c.fusion.fallen for c in ctls]
        assert fallen[FALL_ROW] and sum(fallen) == 1      # the latch was exercised, only there
        assert np.all(batch.compute(t[-1, rows], obs[-1, rows], x_ref[-1, rows],
                                    theta_ref[-1, rows])[rows == FALL_ROW] == 0.0)


@pytest.mark.parametrize('name', controller_names())
def test_batch_leaves_the_scalar_controllers_alone(name, scenarios):
    ctls = _scalar_rows(name, scenarios, 3, 0)
    before = [getattr(c, 'telemetry', dict)() for c in ctls]
    batch = make_batch_controller(ctls)
    obs, t, x_ref, theta_ref = _sequences(3, 0)
    for k in range(50):
        batch.compute(t[k], obs[k], x_ref[k], theta_ref[k])
    assert [getattr(c, 'telemetry', dict)() for c in ctls] == before


def test_adapting_rows_do_learn(scenarios):
    """The comparison above is not vacuous: the batch's adapting rows change their parameters."""
    ctls = _scalar_rows('dflc', scenarios, 4, 0)
    batch = make_batch_controller(ctls)
    start = batch.tilt.learner.flat.copy()
    obs, t, x_ref, theta_ref = _sequences(4, 0)
    for k in range(200):
        batch.compute(t[k], obs[k], x_ref[k], theta_ref[k])
    moved = np.max(np.abs(batch.tilt.learner.flat - start), axis=0)
    assert np.all(moved[[0, 1, 2]] > 1e-6) and moved[3] == 0.0      # row 3: adapt=False


def test_unsupported_and_bad_input(scenarios):
    class Custom(LQRController):
        pass

    sc = scenarios[0]
    assert make_batch_controller([Custom((1.0, 1.0, 1.0, 1.0), 2.0)]) is None
    with pytest.raises(BatchControlError, match='mixes controller classes'):
        make_batch_controller([make_controller('lqr', sc), make_controller('pid', sc)])
    with pytest.raises(BatchControlError, match='learner structures'):
        make_batch_controller([make_controller('dflc', sc), make_controller('t1fnn', sc)])
    with pytest.raises(BatchControlError, match='at least one'):
        make_batch_controller([])
    for name in ('lqr', 'pid', 'dflc'):
        batch = make_batch_controller([make_controller(name, sc) for _ in range(3)])
        z = np.zeros(3)
        with pytest.raises(BatchControlError, match=r'shape \(3, 4\)'):
            batch.compute(z, np.zeros((2, 4)), z, z)
        bad = np.zeros((3, 4))
        bad[1, 2] = math.nan
        with pytest.raises(BatchControlError, match=r'row\(s\) \[1\]'):
            batch.compute(z, bad, z, z)
        for index in ([0, 0], [3], [[0]], [0.5]):
            with pytest.raises(BatchControlError, match='keep'):
                batch.keep(np.array(index))
        batch.keep(np.array([], dtype=np.intp))
        assert batch.size == 0
        assert batch.compute(np.zeros(0), np.zeros((0, 4)), np.zeros(0), np.zeros(0)).shape == (0,)


@pytest.mark.parametrize('name', ['dflc', 't1fnn', 'fcmac'])
def test_pickled_and_deep_copied_learners_keep_their_views(name, scenarios):
    """A copied controller steps like the original and its telemetry views follow its steps."""
    import copy
    import pickle

    ctl = make_controller(name, scenarios[0])
    ctl.reset(np.random.default_rng(0))
    seq = _sequences(3, 0)             # row 0 (no fall)
    for k in range(20):
        _scalar_torques([ctl], [0], k, seq)
    copies = [copy.deepcopy(ctl), pickle.loads(pickle.dumps(ctl))]
    for k in range(20, 60):
        u = _scalar_torques([ctl], [0], k, seq)
        for other in copies:
            assert _scalar_torques([other], [0], k, seq)[0] == u[0]
    for other in copies:
        assert other.telemetry() == ctl.telemetry()
