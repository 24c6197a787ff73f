"""Stress cases (issue 10 item 6): the case list, design vs true plant, the report, the CLI."""

from __future__ import annotations

import dataclasses
import json

import pytest
from balancebot_sim.scenario import load_scenario

from balancebot_tuner import stress


@pytest.fixture(scope='module')
def case1():
    return load_scenario('case1')


def test_the_issue_families_are_all_there():
    names = [c.name for c in stress.STRESS_CASES]
    assert len(names) == len(set(names))
    assert 'impulse_+3nm_at_2s' not in names          # the scenarios' own impulse: 'nominal'
    for expected in ('mass_x0.65', 'mass_x1.35', 'com_x0.7', 'com_x1.3', 'mass_x0.65_com_x0.7',
                     'mass_x1.35_com_x1.3', 'start_+15deg_+50dps', 'start_-15deg_-50dps',
                     'impulse_+3nm_at_0s', 'impulse_-3nm_at_5s', 'dead_zone_0.15',
                     'sensor_noise_x2'):
        assert expected in names


@pytest.mark.parametrize('case', stress.STRESS_CASES, ids=lambda c: c.name)
def test_mismatch_changes_only_the_true_plant(case, case1):
    design, plant = case.scenarios(case1)
    if case.plant_factors or case.plant_values:
        assert design == case1                       # the controllers keep the nominal design
        assert plant != design
        for key, factor in case.plant_factors.items():
            section, name = key.split('.', 1)
            got = getattr(getattr(plant, section), name)
            assert got == pytest.approx(getattr(getattr(case1, section), name) * factor)
        same = dataclasses.replace(plant, plant=design.plant, actuator=design.actuator,
                                   noise=design.noise)
        assert same == design                        # nothing outside plant/actuator/noise
    else:
        assert plant == design                       # an episode condition: both see it


def test_impulse_and_start_cases_set_what_they_say(case1):
    design, _ = stress.stress_cases(['impulse_-3nm_at_0.3s'])[0].scenarios(case1)
    (d,) = design.disturbances
    assert (d.t_s, d.duration_s, d.torque_nm) == (0.3, 0.02, -3.0)
    design, _ = stress.stress_cases(['start_-15deg_+50dps'])[0].scenarios(case1)
    assert (design.initial_state.theta_deg, design.initial_state.theta_dot_dps) == (-15.0, 50.0)


def test_unknown_case_is_rejected_and_order_is_kept():
    with pytest.raises(stress.StressError, match='unknown stress case'):
        stress.stress_cases(['nominal', 'no_such_case'])
    with pytest.raises(stress.StressError, match='named twice'):
        stress.stress_cases(['nominal', 'nominal'])
    picked = stress.stress_cases(['dead_zone_0.15', 'nominal'])
    assert [c.name for c in picked] == ['nominal', 'dead_zone_0.15']


def test_run_stress_groups_rows_per_controller_and_case(case1, tmp_path):
    cases = stress.stress_cases(['nominal', 'com_x0.7'])
    seen = []

    def runner(jobs):
        seen.extend(jobs)
        return [{'tilt_rmse_deg': 1.0, 'x_rms_m': 0.1, 'effort_integral_nms': 1.0,
                 'fell': job.controller == 'pid' and job.plant_scenario != job.scenario,
                 'tail_max_abs_tilt_deg': 0.5} for job in jobs]

    result = stress.run_stress(['lqr', 'pid'], cases, [case1], [3000, 3001], runner,
                               estimator_options={'p0': [0.05, 0.0]})
    assert len(seen) == 2 * 2 * 2
    assert all(job.estimator_options == {'p0': [0.05, 0.0]} for job in seen)
    assert result['controllers']['lqr']['falls'] == 0
    assert result['controllers']['pid']['falls'] == 2
    assert result['controllers']['pid']['cases_with_falls'] == ['com_x0.7']
    md = stress.write_report(result, tmp_path).read_text(encoding='utf-8')
    assert '| CoM distance x0.7 | 0/2 1.00° 0.10 m 1.00 | **2/2** |' in md
    assert '| **all cases: falls** | 0/4 | 2/4 |' in md
    assert json.loads((tmp_path / 'stress.json').read_text())['seeds'] == [3000, 3001]
    with pytest.raises(stress.StressError, match='3 rows for 8 episodes'):
        stress.run_stress(['lqr', 'pid'], cases, [case1], [3000, 3001], lambda jobs: jobs[:3])


def test_cli_runs_real_episodes_and_reports_a_fall(tmp_path, capsys):
    out = tmp_path / 'out'
    rc = stress.main(['--controllers', 'lqr', '--scenarios', 'case1', '--cases', 'nominal',
                      'mass_x0.65_com_x0.7', '--seeds', '2', '--workers', '1', '--out',
                      str(out), '--json'])
    assert rc == 0
    result = json.loads(capsys.readouterr().out)
    cells = result['controllers']['lqr']['cases']
    assert cells['nominal']['summary']['falls'] == 0
    assert cells['mass_x0.65_com_x0.7']['summary']['falls'] == 2   # measured: the LQR chatters
    assert (out / 'stress.md').is_file()


@pytest.mark.parametrize('argv', [
    ['--controllers', 'no_such_controller'],
    ['--controllers', 'lqr', '--seeds', '0'],
    ['--controllers', 'lqr', '--cases', 'no_such_case'],
    ['--controllers', 'lqr', '--estimator', 'not-a-pair'],
])
def test_cli_errors_are_one_line_and_exit_2(argv, tmp_path, capsys):
    rc = stress.main([*argv, '--out', str(tmp_path / 'o'), '--workers', '1'])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith('balancebot_tuner.stress: error: ')
