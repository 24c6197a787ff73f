"""Simulator: timeline, determinism over seeds, fall detection, noise injection, impulse."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from balancebot_sim.dynamics import dynamics, rk4_step
from balancebot_sim.scenario import load_scenario
from balancebot_sim.simulator import SensorSample, Simulator, SimulatorError
from scipy.integrate import solve_ivp

QUIET = {'noise.process_std': 0.0, 'noise.sensor_std': 0.0, 'sensors.gyro_bias_dps': 0.0}


def _lqr_like(state):
    """A crude stabilizing state feedback (u = -K s, K[theta] < 0) for closed-loop runs."""
    k = (-0.8, -1.1, -4.1, -0.57)
    return -sum(ki * si for ki, si in zip(k, state, strict=True))


def _run(scenario, rng=None, n=None, policy=_lqr_like):
    sim = Simulator(scenario, rng)
    samples = [sim.reset()]
    states = [sim.state]
    for _ in range(n or scenario.steps):
        samples.append(sim.step(policy(sim.state)))
        states.append(sim.state)
    return sim, np.array(states), samples


def _flat(samples):
    return np.array([np.concatenate([s.accel_mps2, s.gyro_radps, s.wheel_angle_rad])
                     for s in samples])


def test_timeline_and_attributes():
    sc = load_scenario('case1')
    sim = Simulator(sc)
    s0 = sim.reset()
    assert isinstance(s0, SensorSample)
    assert s0.t_s == 0.0
    assert (sim.k, sim.t_s, sim.fallen, sim.fall_time_s, sim.done) == (0, 0.0, False, None, False)
    np.testing.assert_allclose(sim.state, [0.0, 0.0, math.radians(8.0), 0.0])
    s1 = sim.step(0.3)
    assert s1.t_s == pytest.approx(0.01)
    assert (sim.k, sim.t_s) == (1, pytest.approx(0.01))
    assert sim.applied_torque_nm == 0.3
    sim.step(5.0)
    assert sim.applied_torque_nm == 2.0  # torque limit


def test_noise_free_step_equals_rk4_with_zoh():
    sc = load_scenario('case1', QUIET | {'disturbances': []})
    sim = Simulator(sc)
    s = sim.state
    sim.step(0.25)
    np.testing.assert_array_equal(sim.state, rk4_step(s, 0.25, sc.plant, 0.01, 4))


@pytest.mark.parametrize('seed', [0, 1, 7, 12345])
def test_same_seed_same_trajectory(seed):
    sc = load_scenario('experiment', {'seed': seed, 'duration_s': 2.0})
    _, states_a, samples_a = _run(sc)
    _, states_b, samples_b = _run(sc)
    np.testing.assert_array_equal(states_a, states_b)
    np.testing.assert_array_equal(_flat(samples_a), _flat(samples_b))
    # reset() on the same object replays the episode
    sim = Simulator(sc)
    sim.reset()
    for _ in range(5):
        sim.step(0.1)
    replay = [sim.reset()] + [sim.step(0.1) for _ in range(5)]
    sim2 = Simulator(sc)
    fresh = [sim2.reset()] + [sim2.step(0.1) for _ in range(5)]
    np.testing.assert_array_equal(_flat(replay), _flat(fresh))


@pytest.mark.parametrize('seed', [0, 1, 7, 12345])
def test_different_seeds_differ(seed):
    sc = load_scenario('case1', {'seed': seed, 'duration_s': 1.0})
    _, states_a, samples_a = _run(sc)
    _, states_b, samples_b = _run(load_scenario('case1', {'seed': seed + 1, 'duration_s': 1.0}))
    assert np.max(np.abs(states_a - states_b)) > 1e-4
    assert np.max(np.abs(_flat(samples_a) - _flat(samples_b))) > 1e-3


def test_injected_generator_is_used():
    sc = load_scenario('case1', {'duration_s': 0.5})
    a = _flat(_run(sc, np.random.default_rng(99))[2])
    b = _flat(_run(sc, np.random.default_rng(99))[2])
    c = _flat(_run(sc)[2])
    np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(a - c)) > 1e-3


def test_closed_loop_stays_up_and_episode_ends():
    sim, states, _ = _run(load_scenario('case2'))
    assert not sim.fallen
    assert sim.done
    assert sim.k == 1000
    assert np.max(np.abs(states[-200:, 2])) < math.radians(3.0)


def test_fall_detection_matches_solve_ivp():
    sc = load_scenario('case1', QUIET | {'disturbances': []})
    sim, states, _ = _run(sc, n=100, policy=lambda s: 0.0)
    assert sim.fallen
    assert sim.done
    limit = math.radians(sc.fall_limit_deg)

    def crossing(t, s):
        return abs(s[2]) - limit

    crossing.terminal = True
    ref = solve_ivp(lambda t, s: dynamics(t, s, 0.0, sc.plant), (0, 5),
                    [0.0, 0.0, math.radians(8.0), 0.0], events=crossing, rtol=1e-10,
                    atol=1e-12)
    t_cross = ref.t_events[0][0]
    # the fall is flagged at the first sample after the crossing
    assert t_cross <= sim.fall_time_s < t_cross + sc.sample_time_s
    first = int(np.argmax(np.abs(states[:, 2]) > limit))
    assert sim.fall_time_s == pytest.approx(first * sc.sample_time_s)
    # stepping after the fall keeps integrating but keeps the first fall time
    t_fall = sim.fall_time_s
    sim.step(0.0)
    assert sim.fall_time_s == t_fall


def test_fall_limit_is_configurable():
    sc = load_scenario('case1', QUIET | {'fall_limit_deg': 10.0, 'disturbances': []})
    sim, _, _ = _run(sc, n=50, policy=lambda s: 0.0)
    assert sim.fallen
    assert sim.fall_time_s < 0.3


@pytest.mark.parametrize('seed', [0, 3])
def test_process_noise_velocity_increments(seed):
    """Velocity increments per period have std sigma_process * sqrt(Ts) (gravity ~ 0)."""
    sc = load_scenario('case1', {'seed': seed, 'disturbances': [], 'plant.gravity_mps2': 1e-9,
                                 'plant.damping_x_nspm': 0.0, 'plant.damping_theta_nmspr': 0.0,
                                 'initial_state.theta_deg': 0.0, 'duration_s': 40.0})
    _, states, _ = _run(sc, policy=lambda s: 0.0)
    expected = 0.05 * math.sqrt(0.01)
    for idx in (1, 3):
        inc = np.diff(states[:, idx])
        assert inc.std() == pytest.approx(expected, rel=0.05)
        assert abs(inc.mean()) < 4 * expected / math.sqrt(len(inc))
    # the two channels are independent
    corr = np.corrcoef(np.diff(states[:, 1]), np.diff(states[:, 3]))[0, 1]
    assert abs(corr) < 0.05


def test_sensor_noise_statistics_upright_at_rest():
    sc = load_scenario('case1', {'disturbances': [], 'noise.process_std': 0.0,
                                 'initial_state.theta_deg': 0.0, 'sensors.gyro_bias_dps': 0.0,
                                 'duration_s': 30.0})
    _, states, samples = _run(sc, policy=lambda s: 0.0)
    assert np.max(np.abs(states)) == 0.0  # exact equilibrium without process noise
    gyro = np.array([s.gyro_radps for s in samples])
    accel = np.array([s.accel_mps2 for s in samples])
    np.testing.assert_allclose(gyro.std(axis=0), 0.03, rtol=0.05)
    np.testing.assert_allclose(accel.std(axis=0), 0.03 * 9.8, rtol=0.05)
    assert accel[:, 2].mean() == pytest.approx(9.8, abs=0.01)


def test_gyro_bias_is_constant_per_episode():
    sc = load_scenario('case1', {'noise.sensor_std': 0.0, 'noise.process_std': 0.0,
                                 'disturbances': [], 'initial_state.theta_deg': 0.0,
                                 'sensors.gyro_bias_std_dps': 2.0})
    _, _, samples = _run(sc, n=20, policy=lambda s: 0.0)
    gyro_y = {float(s.gyro_radps[1]) for s in samples}
    assert len(gyro_y) == 1
    assert next(iter(gyro_y)) != 0.0


def test_impulse_kick_through_the_simulator():
    """A misaligned pulse (5 ms, 13 ms long) still adds int tau dt to p_theta (gravity ~ 0)."""
    sc = load_scenario('case1', QUIET | {
        'disturbances': [{'t_s': 0.005, 'duration_s': 0.013, 'torque_nm': 3.0}],
        'plant.gravity_mps2': 1e-9, 'plant.damping_x_nspm': 0.0,
        'plant.damping_theta_nmspr': 0.0, 'initial_state.theta_deg': 0.0})
    sim, states, _ = _run(sc, n=3, policy=lambda s: 0.0)
    p = sc.plant
    _, x_dot, theta, theta_dot = states[-1]
    p_theta = p.coupling * math.cos(theta) * x_dot + p.body_inertia_axle * theta_dot
    assert p_theta == pytest.approx(3.0 * 0.013, rel=1e-4)
    assert sim.body_torque_nm == 0.0  # third period: the pulse is over


def test_accelerometer_sees_gravity_when_tilted_and_held():
    """Held at 20 deg by a torque balancing gravity: accel reads the tilted gravity vector."""
    sc = load_scenario('case1', QUIET | {'disturbances': [], 'initial_state.theta_deg': 20.0})
    p = sc.plant
    theta = math.radians(20.0)
    hold = -p.coupling * p.gravity_mps2 * math.sin(theta)  # body torque that cancels gravity
    sc = load_scenario('case1', QUIET | {
        'initial_state.theta_deg': 20.0,
        'disturbances': [{'t_s': 0.0, 'duration_s': 10.0, 'torque_nm': hold}]})
    sim = Simulator(sc)
    sample = sim.reset()
    for _ in range(10):
        sample = sim.step(0.0)
    np.testing.assert_allclose(sim.state, [0.0, 0.0, theta, 0.0], atol=1e-12)
    assert sample.accel_mps2[0] == pytest.approx(-9.8 * math.sin(theta), abs=2e-3)
    assert sample.accel_mps2[2] == pytest.approx(9.8 * math.cos(theta), abs=2e-3)


def test_motor_model_scenario_runs():
    sim, _, _ = _run(load_scenario('experiment', {'duration_s': 3.0}))
    assert not sim.fallen
    assert abs(sim.applied_torque_nm) <= 2.0


def test_rejects_non_finite_command():
    sim = Simulator(load_scenario('case1'))
    with pytest.raises(SimulatorError, match='torque_cmd_nm'):
        sim.step(float('nan'))


def test_cores_import_without_rclpy():
    code = ("import sys; sys.modules['rclpy'] = None; "
            'import balancebot_sim.simulator, balancebot_sim.scenario, balancebot_sim.sensors, '
            'balancebot_sim.actuator, balancebot_sim.disturbances, balancebot_sim.dynamics')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            check=False)
    assert result.returncode == 0, result.stderr


@pytest.mark.parametrize('delay', [1, 2, 5])
def test_command_delay_applies_each_command_delay_periods_later(delay):
    sc = load_scenario('case1', {'actuator.command_delay_steps': delay, 'duration_s': 0.5})
    sim = Simulator(sc, rng=np.random.default_rng(4))
    commands = [0.01 * (k + 1) for k in range(30)]
    applied = []
    for u in commands:
        sim.step(u)
        applied.append(sim.applied_torque_nm)
    assert applied == [0.0] * delay + commands[:len(commands) - delay]
    sim.reset()
    sim.step(0.5)
    assert sim.applied_torque_nm == 0.0          # the delay line starts empty after a reset
