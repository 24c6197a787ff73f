"""Driving in the offline runner: drive profile, controller + yaw loop; metrics, engine."""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest
from balancebot_sim.scenario import load_scenario
from balancebot_tuner.batch_episode import EpisodeJob, run_batch
from balancebot_tuner.episode import run_episode, scenario_drives
from balancebot_tuner.evaluate import main as evaluate_main
from balancebot_tuner.executors import ExecutorError, engine_for
from balancebot_tuner.metrics import DRIVE_METRIC_NAMES, drive_mask, drive_metrics, episode_metrics


@pytest.fixture(scope='module')
def drive():
    return load_scenario('drive', {'duration_s': 7.5})


@pytest.fixture(scope='module')
def lqr_traj(drive):
    return run_episode(drive, 'lqr', seed=3)


def test_drive_episode_follows_the_profile(drive, lqr_traj):
    tr = lqr_traj
    n = len(tr)
    assert not tr.fallen and tr.drives
    assert tr.drive_cmd.shape == (n, 2) and tr.drive_ref.shape == (n, 3)
    assert tr.position_xy_m.shape == (n, 2) and tr.yaw_rate_radps.shape == (n,)
    t = tr.t_s
    # The raw profile is the scenario's, the shaped speed never exceeds it nor the accel limit.
    for k in (0, 150, 450, 650):
        assert tuple(tr.drive_cmd[k]) == drive.drive_command_at(t[k])
    v_ref = tr.drive_ref[:, 1]
    assert np.max(np.abs(np.diff(v_ref))) <= 0.5 * drive.sample_time_s + 1e-12
    assert v_ref[0] == 0.0 and v_ref[350] == pytest.approx(0.3)
    # Cruise: the true speed near 0.3 m/s on average; 2 s at 45 deg/s turn 90 deg left.
    cruise = (t >= 2.0) & (t < 4.0)
    assert float(np.mean(tr.state[cruise, 1])) == pytest.approx(0.3, abs=0.05)
    assert math.degrees(tr.yaw_rad[-1]) == pytest.approx(90.0, abs=5.0)
    turning = (t >= 4.5) & (t < 6.0)
    assert math.degrees(float(np.mean(tr.yaw_rate_radps[turning]))) == pytest.approx(45.0, abs=2)
    # The path turns left: y grows after the turn, the distance matches the sagittal x.
    assert tr.position_xy_m[-1, 1] > 0.3
    step = np.hypot(*np.diff(tr.position_xy_m, axis=0).T)
    assert float(np.sum(step)) == pytest.approx(float(np.sum(np.abs(np.diff(tr.state[:, 0])))),
                                                rel=0.02)


def test_yaw_torque_respects_each_wheel_limit(drive, lqr_traj):
    tr = lqr_traj
    lim = drive.actuator.torque_limit_nm
    u, dtau = tr.torque_cmd_nm, tr.yaw_torque_cmd_nm
    assert np.all(np.abs(u + dtau) <= lim + 1e-12)
    assert np.all(np.abs(u - dtau) <= lim + 1e-12)
    assert np.max(np.abs(dtau)) > 0.0
    # Standing before the first command change: no yaw torque at all.
    assert np.all(tr.yaw_torque_cmd_nm[tr.t_s < 1.0] == 0.0)


def test_measured_yaw_rate_from_encoders_and_gyro(drive, lqr_traj):
    tr = lqr_traj
    p = drive.plant
    wv = tr.measurements['wheel_velocity_rad_s']
    enc = p.wheel_radius_m * (wv[:, 1] - wv[:, 0]) / p.wheel_base_m
    np.testing.assert_allclose(tr.yaw_rate_meas_radps, enc, rtol=0, atol=1e-12)
    gyro_sc = load_scenario('drive', {'duration_s': 2.0, 'sensors.encoders': False})
    gt = run_episode(gyro_sc, 'lqr', seed=3)
    np.testing.assert_array_equal(gt.yaw_rate_meas_radps, gt.measurements['gyro_radps'][:, 2])


def test_planar_scenario_records_no_drive(drive):
    case1 = load_scenario('case1', {'duration_s': 0.5})
    assert not scenario_drives(case1) and scenario_drives(drive)
    tr = run_episode(case1, 'lqr', seed=0)
    assert not tr.drives
    assert tr.drive_ref.shape == (0, 3) and tr.yaw_rate_radps.size == 0
    m = episode_metrics(tr)
    assert not set(DRIVE_METRIC_NAMES) & set(m)


def test_batch_runner_runs_drive_jobs_scalar(drive):
    short = dataclasses.replace(drive, duration_s=2.0)
    case1 = load_scenario('case1', {'duration_s': 1.0})
    jobs = [EpisodeJob(short, 'pid', 4), EpisodeJob(case1, 'pid', 4)]
    trajs = run_batch(jobs)
    ref = run_episode(short, 'pid', seed=4)
    np.testing.assert_array_equal(trajs[0].state, ref.state)
    np.testing.assert_array_equal(trajs[0].yaw_torque_cmd_nm, ref.yaw_torque_cmd_nm)
    assert trajs[0].drives and not trajs[1].drives


def test_drive_mask_excludes_one_second_after_each_command():
    t = np.arange(0.0, 5.0, 0.5)
    keep = drive_mask(t, (0.0, 2.0, 2.5))
    assert list(t[keep]) == [1.0, 1.5, 3.5, 4.0, 4.5]


def _fake(t, v, v_cmd, w, w_cmd, *, changes):
    sc = SimpleNamespace(drive_change_times=changes)
    state = np.zeros((len(t), 4))
    state[:, 1] = v
    return SimpleNamespace(t_s=np.asarray(t, float), state=state, scenario=sc,
                           design_scenario=sc, drive_cmd=np.column_stack([v_cmd, w_cmd]),
                           yaw_rate_radps=np.asarray(w, float))


def test_drive_metrics_known_values():
    t = np.arange(0.0, 3.0, 0.5)                       # 0, 0.5, ..., 2.5
    v = np.array([9.0, 9.0, 0.4, 0.1, 0.3, 0.3])       # scored from t = 1.0 on
    w = np.radians([0.0, 0.0, 10.0, 0.0, 0.0, 20.0])
    tr = _fake(t, v, np.full(6, 0.3), w, np.zeros(6), changes=(0.0,))
    m = drive_metrics(tr)
    assert m['velocity_rmse_mps'] == pytest.approx(math.sqrt((0.01 + 0.04) / 4))
    assert m['yaw_rate_rmse_dps'] == pytest.approx(math.sqrt((100.0 + 400.0) / 4))
    none = drive_metrics(_fake(t[:2], v[:2], np.zeros(2), w[:2], np.zeros(2), changes=(0.0,)))
    assert none == dict.fromkeys(DRIVE_METRIC_NAMES)


def test_drive_metrics_in_episode_metrics(lqr_traj):
    m = episode_metrics(lqr_traj)
    assert 0.0 < m['velocity_rmse_mps'] < 0.3
    assert 0.0 < m['yaw_rate_rmse_dps'] < 10.0
    # x RMS of a driven episode is the tracking error against the moving x_ref.
    x_err = lqr_traj.state[:, 0] - lqr_traj.drive_ref[:, 0]
    assert m['x_rms_m'] == pytest.approx(float(np.sqrt(np.mean(x_err**2))))
    assert m['x_rms_m'] < 0.5 < float(np.sqrt(np.mean(lqr_traj.state[:, 0] ** 2)))


def test_engine_for_drive_scenarios(drive, capsys):
    case1 = load_scenario('case1')
    assert engine_for('batch', True, [case1], 'x') == 'batch'
    assert engine_for('scalar', True, [drive], 'x') == 'scalar'
    assert capsys.readouterr().err == ''
    assert engine_for('batch', False, [case1, drive], 'x') == 'batch'
    assert 'x: note: scenario drive drives' in capsys.readouterr().err
    with pytest.raises(ExecutorError, match=r'--engine batch: scenario drive drives .* '
                       r'use --engine scalar'):
        engine_for('batch', True, [drive], 'x')


def test_evaluate_cli_explicit_batch_with_drive_is_an_error(capsys):
    code = evaluate_main(['--controller', 'lqr', '--scenario', 'drive', '--seeds', '1',
                          '--engine', 'batch'])
    assert code == 2
    assert 'evaluate: error: --engine batch: scenario drive drives' in capsys.readouterr().err


def test_step_figures_known_response():
    from balancebot_tuner.yaw_step import step_figures

    t = np.arange(0.0, 3.0, 0.01)
    r = np.clip(t - 1.0, 0.0, None)
    w = 45.0 * (1.0 - np.exp(-r / 0.1))             # first order, tau = 0.1 s
    fig = step_figures(t, w, 45.0)
    assert fig['rise_s'] == pytest.approx(0.1 * math.log(9.0), abs=0.011)
    assert fig['overshoot_pct'] == 0.0
    assert fig['settling_s'] == pytest.approx(0.1 * math.log(20.0), abs=0.011)
    assert abs(fig['final_error_dps']) < 1e-3


def test_yaw_step_cli_measures_the_default_loop(capsys):
    from balancebot_tuner.yaw_step import main

    assert main(['--seeds', '1']) == 0
    out = capsys.readouterr().out
    rows = {line.split()[0]: line.split() for line in out.splitlines()[1:]
            if line.startswith(('step', 'shaped'))}
    assert set(rows) == {'step', 'shaped'}
    # The loop holds the commanded rate: small overshoot, settled within 1 s, tiny torques.
    assert float(rows['step'][3]) < 20.0
    assert float(rows['step'][5]) < 1.0
    assert abs(float(rows['shaped'][7])) < 1.0
    assert main(['--yaw-rate-dps', '0']) == 2


def test_compare_drive_tables_goal_and_figures(tmp_path):
    from balancebot_tuner.compare import run_compare

    result = run_compare(['lqr'], ['drive', 'case1'], 1, tmp_path, workers=1, duration=2.5,
                         pareto=False, seed_start=5)
    assert result['drive_scenarios'] == ['drive'] and result['kick_scenario'] == 'case1'
    agg = result['aggregate']
    assert agg['drive']['lqr']['velocity_rmse_mps']['n'] == 1
    assert 'velocity_rmse_mps' not in agg['case1']['lqr']
    md = (tmp_path / 'comparison.md').read_text()
    drive_table = md.split('## drive\n')[1].split('## case1')[0]
    case1_table = md.split('## case1\n')[1].split('##')[0]
    assert 'velocity RMSE (m/s)' in drive_table and 'yaw-rate RMSE (deg/s)' in drive_table
    assert 'velocity RMSE' not in case1_table
    v = agg['drive']['lqr']['velocity_rmse_mps']['worst']
    verdict = 'meets it' if v <= 0.1 and agg['drive']['lqr']['fell'] == 0 else 'does NOT'
    assert f'- lqr: {verdict}' in md
    for name in ('drive_speed.png', 'drive_yaw_rate.png', 'drive_path.png'):
        assert name in result['figures'] and (tmp_path / name).stat().st_size > 0
    assert 'case1_speed.png' not in result['figures']


def test_plots_refuse_drive_quantities_of_a_planar_trajectory(tmp_path):
    from balancebot_tuner.plots import PlotError, plot_overlay, plot_path

    tr = run_episode(load_scenario('case1', {'duration_s': 0.2}), 'lqr', seed=0)
    with pytest.raises(PlotError, match="'speed' needs a driven trajectory"):
        plot_overlay({'lqr': tr}, 'speed', tmp_path / 'x.png')
    with pytest.raises(PlotError, match="plot_path: the trajectory of 'lqr' did not drive"):
        plot_path({'lqr': tr}, tmp_path / 'y.png')
