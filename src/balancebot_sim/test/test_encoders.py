"""sensors.encoders: scenario key, scalar sensor model, batched simulator (docs/encoderless.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from balancebot_sim.batch import BatchSimulator
from balancebot_sim.scenario import ScenarioError, load_scenario
from balancebot_sim.simulator import Simulator

TOL = 1e-9


def _policy(state, t):
    return 0.8 * state[0] + 1.1 * state[1] + 4.1 * state[2] + 0.57 * state[3] \
        + 0.3 * math.sin(5.0 * t)


def test_key_defaults_true_parses_and_is_validated():
    assert load_scenario('case1').sensors.encoders is True
    assert load_scenario('case2').sensors.encoders is True
    assert load_scenario('case1', {'sensors.encoders': False}).sensors.encoders is False
    with pytest.raises(ScenarioError, match=r'sensors\.encoders'):
        load_scenario('case1', {'sensors.encoders': 'no'})
    with pytest.raises(ScenarioError, match=r'sensors\.encoders'):
        load_scenario('case1', {'sensors.encoders': 0})


@pytest.mark.parametrize('name', ['case1', 'experiment'])
def test_no_encoders_same_plant_and_imu_wheels_nan(name):
    """Switching the encoders off changes only the wheel channels (no extra random draws)."""
    with_enc = Simulator(load_scenario(name), rng=np.random.default_rng(3))
    without = Simulator(load_scenario(name, {'sensors.encoders': False}),
                        rng=np.random.default_rng(3))
    moved = False
    for _ in range(300):
        for sim in (with_enc, without):
            sim.step(_policy(sim.state, sim.t_s))
        a, b = with_enc.sample, without.sample
        np.testing.assert_array_equal(with_enc.state, without.state)
        np.testing.assert_array_equal(a.accel_mps2, b.accel_mps2)
        np.testing.assert_array_equal(a.gyro_radps, b.gyro_radps)
        np.testing.assert_array_equal(a.accel_raw, b.accel_raw)
        assert np.isnan(b.wheel_angle_rad).all() and np.isnan(b.wheel_velocity_rad_s).all()
        np.testing.assert_array_equal(b.encoder_counts, (0, 0))
        moved = moved or a.encoder_counts[0] != 0
    assert moved  # the encoders of the reference run did count


def test_batch_rows_without_encoders_equal_scalar():
    configs = [('case1', {'sensors.encoders': False}), ('case1', {}),
               ('experiment', {'sensors.encoders': False, 'actuator.command_delay_steps': 2}),
               ('case2', {'sensors.encoders': False, 'sensors.quantize': False})]
    scenarios = [load_scenario(n, o) for n, o in configs]
    seeds = [4, 5, 6, 7]
    scalars = [Simulator(sc, rng=np.random.default_rng(s)) for sc, s in zip(scenarios, seeds,
                                                                            strict=True)]
    batch = BatchSimulator(scenarios, seeds, full_sensors=True, block_steps=11)
    np.testing.assert_array_equal(batch.sample.torque_cmd_nm, np.zeros(4))
    for _ in range(250):
        u = np.array([_policy(s.state, s.t_s) for s in scalars])
        for sim, cmd in zip(scalars, u, strict=True):
            sim.step(cmd)
        sample = batch.step(u)
        np.testing.assert_array_equal(sample.torque_cmd_nm, u)    # issued, before the delay
        for b, sim in enumerate(scalars):
            np.testing.assert_allclose(batch.state[b], sim.state, rtol=0, atol=TOL)
            s = sim.sample
            np.testing.assert_allclose(sample.accel_mps2[b], s.accel_mps2, rtol=0, atol=TOL)
            np.testing.assert_allclose(sample.gyro_radps[b], s.gyro_radps, rtol=0, atol=TOL)
            for got, ref in ((sample.wheel_angle_rad[b], s.wheel_angle_rad[0]),
                             (sample.wheel_velocity_rad_s[b], s.wheel_velocity_rad_s[0])):
                if math.isnan(ref):
                    assert math.isnan(got)
                else:
                    assert got == pytest.approx(ref, abs=TOL)
            assert sample.encoder_counts[b] == s.encoder_counts[0]
    assert not math.isnan(batch.sample.wheel_angle_rad[1])
    batch.keep([2, 0])
    assert np.isnan(batch.sample.wheel_angle_rad).all()
    np.testing.assert_array_equal(batch.sample.torque_cmd_nm, u[[2, 0]])
