"""Robustness core: family sampler, perturbed true plant, command delay, ROA search."""

from __future__ import annotations

import math

import numpy as np
import pytest
from balancebot_sim.scenario import load_scenario
from balancebot_tuner.robustness import (
    DEFAULT_FAMILY,
    DelayedCommand,
    RobustnessError,
    bisect_limit,
    draw_family,
    family_with,
    parse_ranges,
    perturbed_scenario,
    recovers,
)


@pytest.mark.parametrize('seed', [0, 1, 17])
def test_draws_are_deterministic_per_seed_and_index(seed):
    a = [draw_family(DEFAULT_FAMILY, seed, i) for i in range(5)]
    b = [draw_family(DEFAULT_FAMILY, seed, i) for i in reversed(range(5))][::-1]
    assert a == b
    assert a[0] != a[1]
    assert draw_family(DEFAULT_FAMILY, seed + 1, 0) != a[0]


@pytest.mark.parametrize('seed', [0, 3])
def test_draws_stay_inside_their_ranges(seed):
    for i in range(50):
        draw = draw_family(DEFAULT_FAMILY, seed, i)
        for p in DEFAULT_FAMILY:
            assert p.lo <= draw[p.name] <= p.hi
            if p.integer:
                assert draw[p.name] == int(draw[p.name])


def test_perturbation_changes_only_the_true_plant():
    nominal = load_scenario('case1')
    draw = {p.name: p.hi for p in DEFAULT_FAMILY}
    plant, delay = perturbed_scenario(nominal, DEFAULT_FAMILY, draw)
    assert delay == 1
    assert math.isclose(plant.plant.body_mass_kg, nominal.plant.body_mass_kg * 1.35)
    assert math.isclose(plant.plant.com_distance_m, nominal.plant.com_distance_m * 1.30)
    assert plant.actuator.dead_zone_nm == pytest.approx(0.15)
    assert plant.sensors.gyro_bias_dps == pytest.approx(2.0)
    assert nominal == load_scenario('case1')          # the design scenario is untouched
    assert plant.initial_state == nominal.initial_state


def test_family_ranges_are_overridable_and_checked():
    family = family_with(parse_ranges(['body_mass=0.5:1.5']))
    assert next(p for p in family if p.name == 'body_mass').lo == 0.5
    with pytest.raises(RobustnessError, match='unknown perturbation'):
        family_with({'mass': (0.5, 1.5)})
    with pytest.raises(RobustnessError, match='finite lo <= hi'):
        family_with({'dead_zone': (0.2, 0.1)})
    with pytest.raises(RobustnessError, match='NAME=LO:HI'):
        parse_ranges(['body_mass=0.5'])


@pytest.mark.parametrize('threshold', [0.3, 12.34, 31.4, 43.9])
def test_bisection_brackets_a_known_limit(threshold):
    calls = []

    def ok(v):
        calls.append(v)
        return v <= threshold

    good, bad = bisect_limit(ok, 0.0, 44.0, 0.25)
    assert good <= threshold < bad
    assert bad - good <= 0.25
    assert len(calls) <= 2 + math.ceil(math.log2(44.0 / 0.25))


def test_bisection_edges():
    assert bisect_limit(lambda v: True, 0.0, 10.0, 0.5) == (10.0, None)
    with pytest.raises(RobustnessError, match='does not recover even from'):
        bisect_limit(lambda v: False, 0.0, 10.0, 0.5)
    with pytest.raises(RobustnessError, match='lo < hi'):
        bisect_limit(lambda v: True, 1.0, 1.0, 0.5)


class _Counter:
    name = 'counter'

    def __init__(self):
        self.k = 0

    def reset(self, rng=None):
        self.k = 0

    def compute(self, obs, ref):
        self.k += 1
        return float(self.k)


@pytest.mark.parametrize('delay', [0, 1, 3])
def test_delayed_command_applies_the_command_delay_samples_later(delay):
    ctrl = DelayedCommand(_Counter(), delay)
    ctrl.reset(np.random.default_rng(0))
    out = [ctrl.compute(None, None) for _ in range(6)]
    assert out == [0.0] * delay + [float(k) for k in range(1, 7 - delay)]
    with pytest.raises(RobustnessError, match='>= 0 samples'):
        DelayedCommand(_Counter(), -1)


def test_recovery_needs_every_seed_to_stay_up_and_inside_the_band():
    up = {'fell': False, 'tail_max_abs_tilt_deg': 1.0}
    assert recovers([up, up], 3.0)
    assert not recovers([up, {'fell': True, 'tail_max_abs_tilt_deg': 50.0}], 3.0)
    assert not recovers([up, {'fell': False, 'tail_max_abs_tilt_deg': 4.0}], 3.0)
