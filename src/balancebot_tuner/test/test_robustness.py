"""Robustness: family sampler, perturbed true plant, lockstep ROA bisection, the CLI."""

from __future__ import annotations

import math

import pytest
from balancebot_sim.scenario import load_scenario
from balancebot_tuner.robustness import (
    DEFAULT_FAMILY,
    RoaSettings,
    RobustnessError,
    bisect_limit,
    bisection,
    draw_family,
    family_with,
    main,
    make_runner,
    parse_ranges,
    perturbed_scenario,
    recovers,
    regions_of_attraction,
    run_lockstep,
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
    plant = perturbed_scenario(nominal, DEFAULT_FAMILY, draw)
    assert plant.actuator.command_delay_steps == 1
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


def test_lockstep_bisections_equal_one_at_a_time():
    thresholds = [3.3, 17.0, 40.2]
    rounds = []

    def test(queries):
        rounds.append(len(queries))
        return [v <= thresholds[i] for i, v in queries]

    together = run_lockstep([bisection(0.0, 44.0, 0.5) for _ in thresholds], test)
    alone = [bisect_limit(lambda v, t=t: v <= t, 0.0, 44.0, 0.5) for t in thresholds]
    assert together == alone
    assert len(rounds) == 2 + math.ceil(math.log2(44.0 / 0.5))


def test_roa_of_a_real_controller_is_a_consistent_bracket():
    """The reported limit recovers and the reported failure does not, re-run on their own."""
    from balancebot_sim.scenario import apply_overrides
    from balancebot_tuner.batch_episode import EpisodeJob

    scenario = load_scenario('case1')
    settings = RoaSettings(seeds=(0,), duration_s=3.0, tilt_tol_deg=2.0, rate_tol_dps=40.0)
    runner = make_runner('batch')
    roa = regions_of_attraction(['lqr'], scenario, settings, runner)['lqr']
    assert roa['tilt_fail_deg'] is not None and roa['rate_fail_dps'] is not None
    assert 0.0 < roa['tilt_deg'] < roa['tilt_fail_deg'] <= roa['tilt_deg'] + 2.0

    def rows(theta, rate):
        start = apply_overrides(scenario, {'disturbances': [], 'duration_s': 3.0,
                                           'initial_state.theta_deg': theta,
                                           'initial_state.theta_dot_dps': rate})
        return runner([EpisodeJob(start, 'lqr', 0)])

    assert recovers(rows(roa['tilt_deg'], 0.0), settings.band_deg)
    assert not recovers(rows(roa['tilt_fail_deg'], 0.0), settings.band_deg)
    assert recovers(rows(0.0, roa['rate_dps']), settings.band_deg)
    assert not recovers(rows(0.0, roa['rate_fail_dps']), settings.band_deg)


def test_cli_writes_report_json_and_figures(tmp_path, capsys):
    code = main(['--controllers', 'lqr', 'pid', '--seeds', '3', '--roa-seeds', '1',
                 '--grid', '0.8', '1.2', '--workers', '1', '--out', str(tmp_path), '--json'])
    assert code == 0
    import json

    result = json.loads(capsys.readouterr().out)
    assert set(result['monte_carlo']['controllers']) == {'lqr', 'pid'}
    assert len(result['monte_carlo']['draws']) == 3
    for name in ('robustness.md', 'robustness.json', 'perturbations.png', 'mass_com_rmse.png',
                 'roa.png'):
        assert (tmp_path / name).is_file()
    assert 'x RMS' in (tmp_path / 'robustness.md').read_text()


def test_cli_rejects_bad_input_with_one_line(tmp_path, capsys):
    assert main(['--controllers', 'nope', '--out', str(tmp_path)]) == 2
    assert main(['--controllers', 'lqr', '--range', 'body_mass=2', '--out', str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith('balancebot_tuner.robustness: error:')
                                 for line in err)


def test_recovery_needs_every_seed_to_stay_up_and_inside_the_band():
    up = {'fell': False, 'tail_max_abs_tilt_deg': 1.0}
    assert recovers([up, up], 3.0)
    assert not recovers([up, {'fell': True, 'tail_max_abs_tilt_deg': 50.0}], 3.0)
    assert not recovers([up, {'fell': False, 'tail_max_abs_tilt_deg': 4.0}], 3.0)
