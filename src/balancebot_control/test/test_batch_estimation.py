"""BatchStateEstimator: every row reproduces the scalar StateEstimator on the same samples."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from balancebot_control.batch_estimation import BatchEstimationError, BatchStateEstimator
from balancebot_control.estimation import StateEstimator
from balancebot_sim.scenario import load_scenario
from balancebot_sim.simulator import Simulator

TOL = 1e-9
CONFIGS = [
    ('case1', {}),
    ('case2', {'q_angle': 0.004, 'r_measure': 0.05, 'p0': (0.1, 0.2)}),
    ('case1', {'init_from_accel': False, 'angle0': 0.05, 'bias0': 0.01}),
    ('experiment', {'odometry_origin': 'start'}),
    ('case1', {'sample_time_s': 0.005}),
]


def _samples(sc, seed, n):
    sim = Simulator(sc, rng=np.random.default_rng(seed))
    out = [sim.sample]
    for k in range(n):
        out.append(sim.step(0.3 * np.sin(0.05 * k) - 3.0 * sim.state[2]))
    return out


def _batch_sample(samples):
    return SimpleNamespace(
        t_s=np.array([s.t_s for s in samples]),
        accel_x=np.array([s.accel_mps2[0] for s in samples]),
        accel_z=np.array([s.accel_mps2[2] for s in samples]),
        gyro_y=np.array([s.gyro_radps[1] for s in samples]),
        wheel_angle_rad=np.array([s.wheel_angle_rad[0] for s in samples]),
        wheel_velocity_rad_s=np.array([s.wheel_velocity_rad_s[0] for s in samples]))


def _check(configs, seed, n=300):
    scenarios, scalars, batch_rows, streams = [], [], [], []
    for name, opts in configs:
        overrides = {k: v for k, v in opts.items() if k == 'sample_time_s'}
        est_opts = {k: v for k, v in opts.items() if k != 'sample_time_s'}
        sc = load_scenario(name, {**overrides, 'initial_state.x_m': 0.3})
        scenarios.append(sc)
        scalars.append(StateEstimator(sc, **est_opts))
        batch_rows.append(StateEstimator(sc, **est_opts))
        streams.append(_samples(sc, seed, n))
    batch = BatchStateEstimator(batch_rows)
    for k in range(n + 1):
        obs = batch.update(_batch_sample([st[k] for st in streams]))
        for b, est in enumerate(scalars):
            o = est.update(streams[b][k])
            ref = (o.x_m, o.x_dot_mps, o.theta_rad, o.theta_dot_radps)
            np.testing.assert_allclose(obs[b], ref, rtol=0, atol=TOL)
            assert batch.gyro_bias_radps[b] == pytest.approx(est.gyro_bias_radps, abs=TOL)
    return batch


@pytest.mark.parametrize('seed', [0, 5])
def test_kalman_rows_equal_scalar(seed):
    _check(CONFIGS, seed)


@pytest.mark.parametrize('seed', [1, 2])
def test_complementary_rows_equal_scalar(seed):
    configs = [('case1', {'filter': 'complementary'}),
               ('case2', {'filter': 'complementary', 'tau_s': 0.3, 'bias_gain': 0.5}),
               ('experiment', {'filter': 'complementary', 'bias_gain': 0.2,
                               'odometry_origin': 'start'})]
    _check(configs, seed)


def test_keep_and_reset():
    sc = load_scenario('case1')
    rows = [StateEstimator(sc) for _ in range(3)]
    batch = BatchStateEstimator(rows)
    streams = [_samples(sc, s, 20) for s in (0, 1, 2)]
    for k in range(10):
        batch.update(_batch_sample([st[k] for st in streams]))
    batch.keep([2, 0])
    ref = BatchStateEstimator([StateEstimator(sc) for _ in range(2)])
    for k in range(20):
        out = ref.update(_batch_sample([streams[2][k], streams[0][k]]))
        if k >= 10:
            np.testing.assert_array_equal(
                batch.update(_batch_sample([streams[2][k], streams[0][k]])), out)
    batch.reset()
    ref.reset()
    np.testing.assert_array_equal(
        batch.update(_batch_sample([streams[2][0], streams[0][0]])),
        ref.update(_batch_sample([streams[2][0], streams[0][0]])))


def test_unbatchable_and_bad_input_are_named():
    sc = load_scenario('case1')
    with pytest.raises(BatchEstimationError, match='estimator 1 cannot be batched'):
        BatchStateEstimator([StateEstimator(sc), StateEstimator(sc, accel_compensation=True)])
    with pytest.raises(BatchEstimationError, match='mixes tilt filters'):
        BatchStateEstimator([StateEstimator(sc), StateEstimator(sc, filter='complementary')])
    batch = BatchStateEstimator([StateEstimator(sc), StateEstimator(sc)])
    s = _batch_sample(_samples(sc, 0, 1)[:1] * 2)
    s.gyro_y = np.array([0.0, np.nan])
    with pytest.raises(BatchEstimationError, match='row 1'):
        batch.update(s)
    with pytest.raises(BatchEstimationError, match='keep'):
        batch.keep([3])
