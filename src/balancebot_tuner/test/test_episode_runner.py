"""Episode runner: determinism, timeline, fall handling, rng derivation, telemetry, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from balancebot_control.interfaces import Observation, Reference
from balancebot_sim.scenario import load_scenario
from balancebot_sim.simulator import Simulator
from balancebot_tuner.episode import EpisodeError, controller_rng, run_episode


@pytest.fixture(scope='module')
def short():
    return load_scenario('case1', {'duration_s': 3.0})


class _Zero:
    """Does nothing: the robot falls."""

    name = 'zero'

    def reset(self, rng=None):
        del rng

    def compute(self, obs: Observation, ref: Reference) -> float:
        return 0.0


class _Drawing:
    """Records its rng draws and exposes telemetry; torque from a fixed PD law."""

    name = 'drawing'

    def __init__(self):
        self.draws = []
        self.k = 0

    def reset(self, rng=None):
        self.rng = rng
        self.draws = [float(v) for v in rng.random(3)]
        self.k = 0

    def compute(self, obs, ref):
        self.k += 1
        self.rng.random(self.k % 3)  # a varying number of draws per step
        return max(-2.0, min(2.0, 15.0 * obs.theta_rad + 1.7 * obs.theta_dot_radps
                             + 5.0 * obs.x_m + 5.0 * obs.x_dot_mps))

    def telemetry(self):
        return {'k': float(self.k)}


@pytest.mark.parametrize('controller', ['lqr', 'pid'])
@pytest.mark.parametrize('seed', [0, 7])
def test_same_seed_same_trajectory(short, controller, seed):
    a = run_episode(short, controller, seed=seed)
    b = run_episode(short, controller, seed=seed)
    for name in ('t_s', 'state', 'estimate', 'torque_cmd_nm', 'torque_applied_nm'):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    for key, values in a.measurements.items():
        np.testing.assert_array_equal(values, b.measurements[key])


@pytest.mark.parametrize('seeds', [(0, 1), (3, 11)])
def test_different_seeds_differ(short, seeds):
    a = run_episode(short, 'lqr', seed=seeds[0])
    b = run_episode(short, 'lqr', seed=seeds[1])
    assert not np.array_equal(a.state, b.state)


def test_default_seed_is_the_scenarios(short):
    a = run_episode(short, 'lqr')
    b = run_episode(short, 'lqr', seed=short.seed)
    np.testing.assert_array_equal(a.state, b.state)
    assert a.seed == short.seed


def test_timeline_and_shapes(short):
    traj = run_episode(short, 'lqr', seed=0)
    n = short.steps
    assert len(traj) == n
    np.testing.assert_allclose(traj.t_s, np.arange(n) * short.sample_time_s, atol=1e-12)
    assert traj.state.shape == traj.estimate.shape == (n, 4)
    assert traj.torque_cmd_nm.shape == traj.torque_applied_nm.shape == (n,)
    assert traj.measurements['accel_mps2'].shape == (n, 3)
    assert traj.measurements['wheel_angle_rad'].shape == (n, 2)
    assert np.all(np.isfinite(traj.controller_time_us)) and np.all(traj.controller_time_us > 0)
    assert traj.state[0, 2] == pytest.approx(math.radians(8.0))
    assert not traj.fallen and traj.fall_time_s is None


def test_matches_a_hand_loop_with_the_simulator(short):
    """Row k = sample k; command k is applied over [t_k, t_k + Ts)."""
    traj = run_episode(short, 'lqr', seed=4)
    sim = Simulator(short, rng=np.random.default_rng(4))
    states = [sim.state]
    for u in traj.torque_cmd_nm:
        sim.step(u)
        states.append(sim.state)
    np.testing.assert_array_equal(np.asarray(states[:-1]), traj.state)
    np.testing.assert_array_equal(states[-1], traj.final_state)


def test_fall_stops_the_episode(short):
    traj = run_episode(short, _Zero(), seed=0)
    assert traj.fallen
    assert traj.fall_time_s is not None and traj.fall_time_s < short.duration_s
    k = len(traj) - 1
    assert k < short.steps
    assert traj.t_s[-1] == pytest.approx(traj.fall_time_s)
    assert abs(math.degrees(traj.state[-1, 2])) > short.fall_limit_deg
    assert all(abs(math.degrees(th)) <= short.fall_limit_deg for th in traj.state[:-1, 2])
    assert traj.torque_cmd_nm[-1] == 0.0 and math.isnan(traj.controller_time_us[-1])
    np.testing.assert_array_equal(traj.final_state, traj.state[-1])


def test_controller_rng_is_derived_from_the_seed_and_independent_of_the_plant(short):
    c1, c2, c3 = _Drawing(), _Drawing(), _Drawing()
    a = run_episode(short, c1, seed=5)
    b = run_episode(short, c2, seed=5)
    c = run_episode(short, c3, seed=6)
    assert c1.draws == c2.draws != c3.draws
    assert c1.draws == [float(v) for v in controller_rng(5).random(3)]
    np.testing.assert_array_equal(a.state, b.state)
    assert not np.array_equal(a.state, c.state)
    # The plant stream is default_rng(seed), untouched by the controller's draws.
    ref = Simulator(short, rng=np.random.default_rng(5))
    np.testing.assert_array_equal(ref.sample.accel_mps2, a.measurements['accel_mps2'][0])


def test_telemetry_is_recorded_per_row(short):
    traj = run_episode(short, _Drawing(), seed=0)
    np.testing.assert_array_equal(traj.telemetry['k'], np.arange(1, len(traj) + 1))
    pid = run_episode(short, 'pid', seed=0)
    assert set(pid.telemetry) >= {'theta_sp_rad'}
    assert pid.telemetry['theta_sp_rad'].shape == (len(pid),)


def test_controller_options_are_used(short):
    a = run_episode(short, 'lqr', seed=0, controller_options={'r': 10.0})
    b = run_episode(short, 'lqr', seed=0)
    assert not np.array_equal(a.torque_cmd_nm, b.torque_cmd_nm)


@pytest.mark.parametrize(('kwargs', 'match'), [
    ({'seed': -1}, 'seed'),
    ({'seed': 1.5}, 'seed'),
    ({'controller_options': {'r': 1.0}}, 'controller_options'),
])
def test_errors(short, kwargs, match):
    controller = _Zero() if 'controller_options' in kwargs else 'lqr'
    with pytest.raises(EpisodeError, match=match):
        run_episode(short, controller, **kwargs)


def test_non_finite_torque_is_an_error(short):
    class _Nan(_Zero):
        name = 'nan'

        def compute(self, obs, ref):
            return math.nan

    with pytest.raises(EpisodeError, match=r"'nan'.*non-finite"):
        run_episode(short, _Nan(), seed=0)
