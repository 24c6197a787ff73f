"""BatchSimulator: every row reproduces the scalar Simulator (states, samples, noise streams)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from balancebot_sim.batch import BatchSimulator, BatchSimulatorError
from balancebot_sim.scenario import load_scenario
from balancebot_sim.simulator import Simulator

TOL = 1e-9
K = (-0.8, -1.1, -4.1, -0.57)


def _policy(state, t):
    """Crude stabilizing feedback plus a wobble (exercises saturation and the dead zone)."""
    return -sum(k * s for k, s in zip(K, state, strict=True)) + 0.4 * math.sin(7.0 * t)


def _scalar(sc, seed, n):
    sim = Simulator(sc, rng=np.random.default_rng(seed))
    states, samples, applied = [sim.state], [sim.sample], []
    fall = None
    for _ in range(n):
        sim.step(_policy(sim.state, sim.t_s))
        states.append(sim.state)
        samples.append(sim.sample)
        applied.append(sim.applied_torque_nm)
        if sim.fallen and fall is None:
            fall = sim.fall_time_s
    return np.array(states), samples, np.array(applied), fall


def _batch(scenarios, seeds, n, block_steps=7):
    sim = BatchSimulator(scenarios, seeds, full_sensors=True, block_steps=block_steps)
    states, samples, applied = [sim.state], [sim.sample], []
    for _ in range(n):
        u = np.array([_policy(s, t) for s, t in zip(sim.state, sim.t_s, strict=True)])
        sim.step(u)
        states.append(sim.state)
        samples.append(sim.sample)
        applied.append(sim.applied_torque_nm.copy())
    return np.array(states), samples, np.array(applied), sim


SCENARIOS = [
    ('case1', {}),
    ('case2', {}),
    ('experiment', {}),                                        # DC motor, dead zone, gusty fan
    ('case1', {'sensors.gyro_bias_dps': 0.7, 'sensors.quantize': False}),
    ('case1', {'sample_time_s': 0.005, 'rk4_substeps': 2, 'actuator.pwm_levels': 0,
               'actuator.motor_model': True}),
    ('experiment', {'disturbances.0.gust_std_n': 0.0, 'initial_state.theta_deg': 30.0,
                    'actuator.torque_limit_nm': 0.6}),               # falls
    ('case2', {'initial_state.theta_deg': 50.0}),              # fallen at reset
    ('case1', {'actuator.command_delay_steps': 1}),            # transport delays
    ('experiment', {'actuator.command_delay_steps': 3}),
]


@pytest.mark.parametrize('seed0', [0, 3, 11])
def test_rows_equal_scalar_simulator(seed0):
    n = 260
    scenarios = [load_scenario(name, ov) for name, ov in SCENARIOS]
    seeds = [seed0 + i for i in range(len(scenarios))]
    states, samples, applied, sim = _batch(scenarios, seeds, n)
    for b, (sc, seed) in enumerate(zip(scenarios, seeds, strict=True)):
        s_ref, smp_ref, app_ref, fall = _scalar(sc, seed, n)
        np.testing.assert_allclose(states[:, b], s_ref, rtol=0, atol=TOL)
        np.testing.assert_allclose(applied[:, b], app_ref, rtol=0, atol=TOL)
        for k in (0, 1, 2, 50, 199, 200, 201, n):
            ref, got = smp_ref[k], samples[k]
            assert got.t_s[b] == ref.t_s
            np.testing.assert_allclose(got.accel_mps2[b], ref.accel_mps2, rtol=0, atol=TOL)
            np.testing.assert_allclose(got.gyro_radps[b], ref.gyro_radps, rtol=0, atol=TOL)
            np.testing.assert_array_equal(got.accel_raw[b], ref.accel_raw)
            np.testing.assert_array_equal(got.gyro_raw[b], ref.gyro_raw)
            assert got.encoder_counts[b] == ref.encoder_counts[0]
            assert got.wheel_angle_rad[b] == pytest.approx(ref.wheel_angle_rad[0], abs=TOL)
            assert got.wheel_velocity_rad_s[b] == pytest.approx(ref.wheel_velocity_rad_s[0],
                                                                abs=TOL)
        assert bool(sim.fallen[b]) == (fall is not None or abs(s_ref[0, 2]) > math.pi / 4)
        if fall is not None and not abs(s_ref[0, 2]) > math.pi / 4:
            assert sim.fall_time_s[b] == pytest.approx(fall, abs=1e-12)
    assert sim.fallen[5] and sim.fallen[6] and not sim.fallen[0]


def test_block_predraw_equals_per_step_draws():
    """standard_normal((K, n)) in one call == K calls of standard_normal(n) (the scalar way)."""
    rng_a = np.random.default_rng(42)
    rng_b = np.random.default_rng(42)
    head_a = rng_a.standard_normal(9)
    steps_a = np.array([rng_a.standard_normal(8) for _ in range(50)])
    head_b = rng_b.standard_normal(9)
    steps_b = np.concatenate([rng_b.standard_normal((20, 8)), rng_b.standard_normal((30, 8))])
    np.testing.assert_array_equal(head_a, head_b)
    np.testing.assert_array_equal(steps_a, steps_b)


def test_block_size_does_not_change_results():
    scenarios = [load_scenario('experiment', {'duration_s': 1.0})] * 2
    a = _batch(scenarios, [5, 6], 60, block_steps=1)[0]
    b = _batch(scenarios, [5, 6], 60, block_steps=200)[0]
    np.testing.assert_array_equal(a, b)


def test_keep_drops_rows_and_continues_their_streams():
    scenarios = [load_scenario('case1'), load_scenario('experiment'), load_scenario('case2')]
    full = BatchSimulator(scenarios, [1, 2, 3], block_steps=5)
    part = BatchSimulator(scenarios, [1, 2, 3], block_steps=5)
    for k in range(30):
        if k == 12:
            part.keep([2, 1])
        full.step(np.full(3, 0.1))
        part.step(np.full(part.size, 0.1))
    np.testing.assert_array_equal(part.state, full.state[[2, 1]])
    np.testing.assert_array_equal(part.sample.gyro_y, full.sample.gyro_y[[2, 1]])
    assert part.size == 2
    assert list(part.seeds) == [3, 2]


def test_bad_input_names_the_value():
    sim = BatchSimulator([load_scenario('case1')] * 2, [0, 1])
    with pytest.raises(BatchSimulatorError, match='shape'):
        sim.step(np.zeros(3))
    with pytest.raises(BatchSimulatorError, match='row 1'):
        sim.step(np.array([0.0, math.nan]))
    with pytest.raises(BatchSimulatorError, match='keep'):
        sim.keep([5])
    with pytest.raises(BatchSimulatorError, match='2 seeds for 1'):
        BatchSimulator([load_scenario('case1')], [0, 1])
