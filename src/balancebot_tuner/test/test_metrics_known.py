"""Metrics on hand-built trajectories with known answers, and their aggregation over seeds."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from balancebot_sim.scenario import Disturbance, Scenario
from balancebot_tuner.episode import Trajectory, run_episode
from balancebot_tuner.metrics import MetricsError, aggregate, episode_metrics

TS = 0.01
IMPULSE = (Disturbance(2.0, 0.02, 3.0),)


def _traj(theta_deg, *, u=None, x=None, disturbances=IMPULSE,
          fallen=False, fall_time=None, limit=2.0, u_cmd=None, theta_ref_deg=0.0):
    theta_deg = np.asarray(theta_deg, dtype=float)
    n = theta_deg.size
    duration = n * TS if not fallen else 10.0
    sc = Scenario(duration_s=duration, sample_time_s=TS, disturbances=tuple(disturbances),
                  theta_ref_deg=theta_ref_deg)
    sc = dataclasses.replace(sc, actuator=dataclasses.replace(sc.actuator, torque_limit_nm=limit))
    state = np.zeros((n, 4))
    state[:, 2] = np.radians(theta_deg)
    if x is not None:
        state[:, 0] = x
    u = np.zeros(n) if u is None else np.asarray(u, dtype=float)
    return Trajectory(scenario=sc, controller_name='test', seed=0, t_s=np.arange(n) * TS,
                      state=state, estimate=state.copy(), torque_cmd_nm=u if u_cmd is None
                      else np.asarray(u_cmd, dtype=float), torque_applied_nm=u,
                      fallen=fallen, fall_time_s=fall_time, controller_time_us=np.ones(n),
                      final_state=state[-1].copy())


def _profile():
    """8 deg for 0.3 s, -1.5 deg until 0.8 s, 0.5 deg to 2 s; impulse: 4 deg 2.0-2.5 s, then 0."""
    t = np.arange(400) * TS
    th = np.where(t < 0.3, 8.0, np.where(t < 0.8, -1.5, 0.5))
    th = np.where((t >= 2.0) & (t < 2.5), 4.0, th)
    th = np.where(t >= 2.5, 0.0, th)
    return th


def test_rmse_and_max():
    th = np.full(200, 3.0)
    th[::2] = -3.0
    m = episode_metrics(_traj(th, disturbances=()))
    assert m['tilt_rmse_deg'] == pytest.approx(3.0)
    assert m['max_abs_tilt_deg'] == pytest.approx(3.0)
    m = episode_metrics(_traj([3.0, 4.0], disturbances=()))
    assert m['tilt_rmse_deg'] == pytest.approx(math.sqrt(12.5))


def test_rmse_is_about_the_reference():
    m = episode_metrics(_traj(np.full(100, 2.0), disturbances=(), theta_ref_deg=2.0))
    assert m['tilt_rmse_deg'] == pytest.approx(0.0)


def test_settling_overshoot_peak_recovery_known():
    m = episode_metrics(_traj(_profile()), band_deg=2.0, hold_s=0.5)
    assert m['settling_time_s'] == pytest.approx(0.3)          # |-1.5| < 2 from 0.3 s on
    assert m['settling_time_strict_s'] == pytest.approx(0.3)
    assert m['overshoot_deg'] == pytest.approx(1.5)             # largest after the crossing
    assert m['peak_after_impulse_deg'] == pytest.approx(4.0)
    assert m['recovery_time_s'] == pytest.approx(0.5)           # back in the band at 2.5 s
    assert m['recovery_time_strict_s'] == pytest.approx(0.5)
    m1 = episode_metrics(_traj(_profile()), band_deg=1.0, hold_s=0.5)
    assert m1['settling_time_s'] == pytest.approx(0.8)          # 0.5 deg from 0.8 s on


def test_a_fan_does_not_end_the_settling_window_and_events_are_sorted():
    fan = Disturbance(0.0, math.inf, force_n=0.15, kind='fan')
    late = Disturbance(3.5, 0.1, force_n=3.0)
    m = episode_metrics(_traj(_profile(), disturbances=(late, fan, *IMPULSE)), band_deg=2.0)
    assert m['settling_time_s'] == pytest.approx(0.3)
    assert m['peak_after_impulse_deg'] == pytest.approx(4.0)   # the 2 s impulse comes first
    assert m['recovery_time_s'] == pytest.approx(0.5)


def test_dwell_versus_strict_settling():
    """A brief excursion out of the band after settling moves only the strict time."""
    th = _profile()
    th[150] = 3.0                                               # one sample at 1.5 s
    m = episode_metrics(_traj(th), band_deg=2.0, hold_s=0.5)
    assert m['settling_time_s'] == pytest.approx(0.3)
    assert m['settling_time_strict_s'] == pytest.approx(1.51)


def test_no_crossing_no_overshoot_and_unsettled_is_none():
    th = np.linspace(8.0, 3.0, 300)
    m = episode_metrics(_traj(th, disturbances=()), band_deg=1.0)
    assert m['overshoot_deg'] == 0.0
    assert m['settling_time_s'] is None and m['settling_time_strict_s'] is None
    assert m['peak_after_impulse_deg'] is None and m['recovery_time_s'] is None


def test_not_recovered_is_none():
    th = _profile()
    th[-1] = 5.0
    m = episode_metrics(_traj(th), band_deg=2.0, hold_s=0.0)
    assert m['recovery_time_strict_s'] is None
    assert m['peak_after_impulse_deg'] == pytest.approx(5.0)


def test_effort_and_saturation():
    u = np.concatenate([np.full(100, 2.0), np.full(100, -1.0), np.zeros(200)])
    m = episode_metrics(_traj(np.zeros(400), u=u))
    assert m['effort_integral_nms'] == pytest.approx((200 + 100) * TS)
    assert m['u_rms_nm'] == pytest.approx(math.sqrt((100 * 4 + 100 * 1) / 400))
    assert m['u_max_nm'] == pytest.approx(2.0)
    assert m['saturation_fraction'] == pytest.approx(0.25)
    # Saturation counts the command (before the actuator): a 5 N*m command is saturated.
    m = episode_metrics(_traj(np.zeros(4), u=[2.0, 0.0, 0.0, 0.0], u_cmd=[5.0, -3.0, 1.0, 0.0]))
    assert m['saturation_fraction'] == pytest.approx(0.5)


def test_drift_and_x_rms():
    x = np.linspace(0.0, -0.3, 100)
    m = episode_metrics(_traj(np.zeros(100), x=x, disturbances=()))
    assert m['final_drift_m'] == pytest.approx(0.3)
    assert m['x_rms_m'] == pytest.approx(float(np.sqrt(np.mean(x**2))))


def test_fall():
    th = np.linspace(8.0, 46.0, 120)
    m = episode_metrics(_traj(th, fallen=True, fall_time=1.19, u=np.full(120, 2.0)))
    assert m['fell'] is True and m['fall_time_s'] == pytest.approx(1.19)
    assert m['settling_time_s'] is None and m['overshoot_deg'] is None
    assert m['effort_integral_nms'] == pytest.approx(119 * 2.0 * TS)  # fall row: no command


def test_option_errors():
    with pytest.raises(MetricsError, match='band_deg'):
        episode_metrics(_traj(np.zeros(10)), band_deg=0.0)
    with pytest.raises(MetricsError, match='hold_s'):
        episode_metrics(_traj(np.zeros(10)), hold_s=-1.0)


def test_aggregate_known():
    ms = [{'tilt_rmse_deg': 1.0, 'settling_time_s': None, 'fell': False},
          {'tilt_rmse_deg': 2.0, 'settling_time_s': 0.5, 'fell': True},
          {'tilt_rmse_deg': 4.0, 'settling_time_s': 0.7, 'fell': False}]
    a = aggregate(ms)
    assert a['fell'] == 1 and a['episodes'] == 3
    assert a['tilt_rmse_deg']['mean'] == pytest.approx(7.0 / 3.0)
    assert a['tilt_rmse_deg']['std'] == pytest.approx(float(np.std([1.0, 2.0, 4.0], ddof=1)))
    assert a['tilt_rmse_deg']['worst'] == 4.0 and a['tilt_rmse_deg']['n'] == 3
    assert a['settling_time_s'] == {'mean': pytest.approx(0.6), 'std': pytest.approx(
        float(np.std([0.5, 0.7], ddof=1))), 'worst': 0.7, 'n': 2}
    one = aggregate([{'tilt_rmse_deg': 1.5, 'fell': False}])
    assert one['tilt_rmse_deg']['std'] == 0.0
    none = aggregate([{'recovery_time_s': None}])
    assert none['recovery_time_s'] == {'mean': None, 'std': None, 'worst': None, 'n': 0}
    with pytest.raises(MetricsError, match='at least one'):
        aggregate([])


@pytest.mark.parametrize('seed', [0, 1])
def test_metrics_of_a_real_episode_are_consistent(seed):
    from balancebot_sim.scenario import load_scenario

    traj = run_episode(load_scenario('case1'), 'lqr', seed=seed)
    m = episode_metrics(traj)
    th = np.degrees(traj.state[:, 2])
    assert m['tilt_rmse_deg'] == pytest.approx(float(np.sqrt(np.mean(th**2))))
    assert m['peak_after_impulse_deg'] == pytest.approx(float(np.max(np.abs(th[200:]))))
    assert 0.0 <= m['saturation_fraction'] <= 1.0
    assert m['fell'] is False
