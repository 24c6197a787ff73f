"""WheelMomentumEstimator and the encoder-less StateEstimator / BatchStateEstimator rows."""

from __future__ import annotations

import math
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from balancebot_control.batch_estimation import BatchEstimationError, BatchStateEstimator
from balancebot_control.estimation import EstimationError, StateEstimator
from balancebot_control.wheel_estimator import WheelEstimatorError, from_scenario
from balancebot_sim.scenario import load_scenario
from balancebot_sim.simulator import Simulator

TOL = 1e-9
QUIET = {'noise.process_std': 0.0, 'noise.sensor_std': 0.0, 'sensors.gyro_bias_dps': 0.0,
         'sensors.encoders': False}


def _policy(state, t):
    return 0.8 * state[0] + 1.1 * state[1] + 4.1 * state[2] + 0.57 * state[3] \
        + 0.3 * math.sin(5.0 * t)


def _track(plant_sc, design_sc, n=300):
    """Drive the plant, feed the core the TRUE tilt; max |error| of (x, x_dot)."""
    sim = Simulator(plant_sc, rng=np.random.default_rng(0))
    est = from_scenario(design_sc)
    u = None
    err_x = err_v = 0.0
    for _ in range(n + 1):
        s = sim.state
        x, v = est.update(sim.t_s, s[2], s[3], u)
        err_x, err_v = max(err_x, abs(x - s[0])), max(err_v, abs(v - s[1]))
        u = _policy(s, sim.t_s)
        sim.step(u)
    return err_x, err_v


@pytest.mark.parametrize(('name', 'overrides'), [
    ('case1', {}),                                             # with the 3 N*m body impulse
    ('case2', {'actuator.command_delay_steps': 2}),
    ('experiment', {'disturbances': [], 'actuator.dead_zone_nm': 0.0}),   # DC motor model
    ('case1', {'actuator.torque_limit_nm': 0.4, 'actuator.dead_zone_nm': 0.05}),
])
def test_momentum_tracks_the_true_speed_from_the_true_tilt(name, overrides):
    sc = load_scenario(name, {**QUIET, **overrides})
    err_x, err_v = _track(sc, sc)
    # Only the integration differs (Euler on p, trapezoid on x vs the plant's RK4).
    assert err_v < 2e-3
    assert err_x < 2e-3


def test_a_missing_delay_model_or_a_horizontal_force_is_seen_as_error():
    sc = load_scenario('case2', {**QUIET, 'actuator.command_delay_steps': 2})
    _, err_v = _track(sc, load_scenario('case2', QUIET))
    assert err_v > 0.02
    # A horizontal force on the body is not observable without a wheel reference:
    # the speed error grows as F t / a (docs/encoderless.md).
    fan = {'disturbances': [{'kind': 'fan', 't_s': 0.0, 'duration_s': 10.0, 'force_n': 0.5}]}
    sc = load_scenario('case1', {**QUIET, **fan})
    _, err_v = _track(sc, load_scenario('case1', QUIET), n=200)
    expected = 0.5 * 2.0 / sc.plant.translating_mass
    assert err_v == pytest.approx(expected, rel=0.2)


def test_non_finite_input_is_rejected_and_state_kept():
    est = from_scenario(load_scenario('case1'))
    est.update(0.0, 0.1, 0.0, None)
    est.update(0.01, 0.1, 0.2, 0.5)
    before = (est.x_m, est.x_dot_mps, est.momentum)
    for bad in ((0.02, math.nan, 0.0, 0.1), (0.02, 0.1, math.inf, 0.1),
                (0.02, 0.1, 0.0, math.nan), (math.nan, 0.1, 0.0, 0.1)):
        with pytest.raises(WheelEstimatorError, match='not finite'):
            est.update(*bad)
    assert (est.x_m, est.x_dot_mps, est.momentum) == before
    est.reset()
    assert est.update(5.0, 0.0, 0.0, 1.0) == (0.0, 0.0)    # first sample: initial state


def test_state_estimator_without_encoders_uses_the_command():
    sc = load_scenario('case1', {'sensors.encoders': False, 'initial_state.x_m': 0.2})
    sim = Simulator(sc, rng=np.random.default_rng(1))
    est = StateEstimator(sc)
    obs = est.update(sim.sample)
    assert (obs.x_m, obs.x_dot_mps) == pytest.approx((0.2, 0.0), abs=1e-15)
    sim.step(1.0)
    pushed = est.update(sim.sample, 1.0).x_dot_mps
    est.reset()
    est.update(sim.reset(rng=np.random.default_rng(1)))
    sim.step(1.0)
    unpushed = est.update(sim.sample, 0.0).x_dot_mps
    # The same sample, a different command: only the command moves the speed estimate.
    assert pushed - unpushed == pytest.approx(0.01 * 1.0 / sc.plant.wheel_radius_m
                                              / sc.plant.translating_mass, rel=1e-9)
    with pytest.raises(EstimationError, match='torque command is not finite'):
        est.update(sim.step(0.0), math.inf)


def _stream(sc, seed, n):
    sim = Simulator(sc, rng=np.random.default_rng(seed))
    samples, cmds = [sim.sample], [None]
    for _ in range(n):
        u = _policy(sim.state, sim.t_s)
        samples.append(sim.step(u))
        cmds.append(u)
    return samples, cmds


FIELDS = ('t_s', 'accel_x', 'accel_z', 'gyro_y', 'wheel_angle_rad', 'wheel_velocity_rad_s')


def _batch_sample(samples, cmds):
    """The pitch-plane channels of scalar samples as a BatchSample-like namespace."""
    columns = np.array([(s.t_s, s.accel_mps2[0], s.accel_mps2[2], s.gyro_radps[1],
                         s.wheel_angle_rad[0], s.wheel_velocity_rad_s[0]) for s in samples]).T
    return SimpleNamespace(**dict(zip(FIELDS, columns, strict=True)),
                           torque_cmd_nm=np.array([0.0 if c is None else c for c in cmds]))


CONFIGS = [
    ('case1', {'sensors.encoders': False}, {}),
    ('case1', {}, {}),
    ('case2', {'sensors.encoders': False, 'actuator.command_delay_steps': 2}, {}),
    ('experiment', {'sensors.encoders': False}, {}),              # DC motor, dead zone, fan
    ('case1', {'sensors.encoders': False, 'actuator.command_delay_steps': 1,
               'actuator.torque_limit_nm': 0.5, 'sample_time_s': 0.005},
     {'q_angle': 0.004}),
    ('experiment', {}, {'odometry_origin': 'start'}),
]


@pytest.mark.parametrize('via_sample', [True, False])
def test_batch_rows_equal_scalar(via_sample):
    scenarios = [load_scenario(n, {**o, 'initial_state.x_m': 0.1}) for n, o, _ in CONFIGS]
    scalars = [StateEstimator(sc, **e) for sc, (_, _, e) in zip(scenarios, CONFIGS, strict=True)]
    batch = BatchStateEstimator([StateEstimator(sc, **e) for sc, (_, _, e)
                                 in zip(scenarios, CONFIGS, strict=True)])
    streams = [_stream(sc, seed, 400) for seed, sc in enumerate(scenarios)]
    for k in range(401):
        bs = _batch_sample([st[0][k] for st in streams], [st[1][k] for st in streams])
        obs = batch.update(bs) if via_sample else batch.update(
            SimpleNamespace(**{**vars(bs), 'torque_cmd_nm': None}), bs.torque_cmd_nm)
        for b, est in enumerate(scalars):
            o = est.update(streams[b][0][k], streams[b][1][k])
            ref = (o.x_m, o.x_dot_mps, o.theta_rad, o.theta_dot_radps)
            np.testing.assert_allclose(obs[b], ref, rtol=0, atol=TOL)
        if k == 200:                   # drop and reorder rows mid-run
            keep = [3, 0, 2, 4, 5]
            batch.keep(keep)
            scalars = [scalars[i] for i in keep]
            streams = [streams[i] for i in keep]
    assert abs(obs[0, 1]) > 1e-3        # the encoder-less rows did move


def test_batch_command_shape_and_finiteness():
    sc = load_scenario('case1', {'sensors.encoders': False})
    batch = BatchStateEstimator([StateEstimator(sc), StateEstimator(sc)])
    samples, cmds = _stream(sc, 0, 2)
    batch.update(_batch_sample([samples[0]] * 2, [None] * 2))
    bs = _batch_sample([samples[1]] * 2, [cmds[1]] * 2)
    with pytest.raises(BatchEstimationError, match='finite commands'):
        batch.update(bs, np.array([0.1, math.nan]))
    with pytest.raises(BatchEstimationError, match='finite commands'):
        batch.update(bs, np.array([0.1]))


def test_core_imports_without_rclpy():
    code = ("import sys; sys.modules['rclpy'] = None; "
            "import balancebot_control.wheel_estimator, balancebot_control.estimation")
    subprocess.run([sys.executable, '-c', code], check=True)


def test_batched_episodes_without_encoders_equal_the_scalar_runner():
    """run_batch (BatchSample.torque_cmd_nm -> BatchStateEstimator) == run_episode per row."""
    from balancebot_tuner.batch_episode import EpisodeJob, run_batch
    from balancebot_tuner.episode import run_episode

    short = {'duration_s': 3.0, 'sensors.encoders': False}
    jobs = [EpisodeJob(load_scenario('case1', short), 'lqr', seed=11),
            EpisodeJob(load_scenario('case2', {**short, 'actuator.command_delay_steps': 1}),
                       'pid', seed=12),
            EpisodeJob(load_scenario('experiment', short), 'lqr', seed=13),
            EpisodeJob(load_scenario('case1', {'duration_s': 3.0}), 'lqr', seed=14)]
    for job, traj in zip(jobs, run_batch(jobs), strict=True):
        ref = run_episode(job.scenario, job.controller, seed=job.seed)
        assert traj.fallen == ref.fallen
        np.testing.assert_allclose(traj.torque_cmd_nm, ref.torque_cmd_nm, rtol=0, atol=TOL)
        np.testing.assert_allclose(traj.state, ref.state, rtol=0, atol=TOL)
        np.testing.assert_allclose(traj.estimate, ref.estimate, rtol=0, atol=TOL)
