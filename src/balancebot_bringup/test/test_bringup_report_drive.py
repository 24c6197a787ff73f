"""report: a driven episode's table gains the drive metrics, its figures the speed/yaw/path."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
from balancebot_bringup.report import drive_arrays, main, metrics_table
from balancebot_sim.scenario import load_scenario


def test_core_drive_report(tmp_path, capsys):
    out = tmp_path / 'r'
    assert main(['--core', 'drive', '--controller', 'lqr', '--seed', '3', '--out',
                 str(out)]) == 0
    assert 'report:' in capsys.readouterr().out
    md = (out / 'report.md').read_text()
    head = next(line for line in md.splitlines() if line.startswith('| case |'))
    assert head.startswith('| case | velocity_rmse_mps | yaw_rate_rmse_dps | tilt_rmse_deg')
    for name in ('drive_speed.png', 'drive_yaw_rate.png', 'drive_path.png'):
        assert (out / name).stat().st_size > 0
        assert name in md


def test_planar_table_has_no_drive_columns():
    table = metrics_table({'case1': {'tilt_rmse_deg': 1.0}})
    assert 'velocity_rmse_mps' not in table


def _stamp(k):
    ns = k * 10_000_000
    return SimpleNamespace(stamp=SimpleNamespace(sec=ns // 1_000_000_000,
                                                 nanosec=ns % 1_000_000_000))


def _truth(k, yaw, rate):
    q = SimpleNamespace(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
    return SimpleNamespace(header=_stamp(k), pose=SimpleNamespace(pose=SimpleNamespace(
        orientation=q)), twist=SimpleNamespace(twist=SimpleNamespace(
            angular=SimpleNamespace(z=rate))))


def _wrench(k, z):
    return SimpleNamespace(header=_stamp(k),
                           wrench=SimpleNamespace(torque=SimpleNamespace(z=z)))


def test_drive_arrays_from_messages():
    sc = load_scenario('drive')
    keys = [k * 10_000_000 for k in range(4)]
    yaws = [0.0, 0.0, math.pi / 2, math.pi / 2]
    msgs = {
        '/plant/ground_truth': [(0, _truth(k, yaws[k], 0.1 * k)) for k in range(4)],
        '/drive/reference': [(0, SimpleNamespace(
            header=_stamp(k), pose=SimpleNamespace(pose=SimpleNamespace(
                position=SimpleNamespace(x=0.5 * k))),
            twist=SimpleNamespace(twist=SimpleNamespace(
                linear=SimpleNamespace(x=0.2), angular=SimpleNamespace(z=0.3)))))
            for k in range(3)],
        '/wheel_torque_cmd': [(0, _wrench(k, 0.01 * k)) for k in range(4)],
        '/plant/applied_torque': [(0, _wrench(k, 0.02 * k)) for k in range(4)],
    }
    state = np.zeros((4, 4))
    state[:, 0] = [0.0, 1.0, 2.0, 3.0]
    d = drive_arrays(msgs, sc, keys, state)
    np.testing.assert_allclose(d['yaw_rate_radps'], [0.0, 0.1, 0.2, 0.3])
    np.testing.assert_allclose(d['yaw_rad'], yaws, atol=1e-12)
    np.testing.assert_allclose(d['drive_ref'][:3], [[0.0, 0.2, 0.3], [0.5, 0.2, 0.3],
                                                    [1.0, 0.2, 0.3]])
    assert np.all(np.isnan(d['drive_ref'][3]))                 # no reference for that stamp
    np.testing.assert_allclose(d['yaw_torque_cmd_nm'], [0.0, 0.01, 0.02, 0.03])
    np.testing.assert_allclose(d['yaw_torque_applied_nm'], [0.0, 0.02, 0.04, 0.06])
    assert d['drive_cmd'].shape == (4, 2) and np.all(d['drive_cmd'] == 0.0)   # t < 1 s
    # No pose topic: rebuilt from the sagittal steps along the mid-step heading.
    np.testing.assert_allclose(d['position_xy_m'],
                               [[0.0, 0.0], [1.0, 0.0], [1.0 + math.sqrt(0.5), math.sqrt(0.5)],
                                [1.0 + math.sqrt(0.5), 1.0 + math.sqrt(0.5)]], atol=1e-12)
    assert np.all(np.isnan(d['yaw_rate_meas_radps']))


def test_drive_arrays_use_the_pose_topic():
    sc = load_scenario('drive')
    pose = [(0, SimpleNamespace(header=_stamp(k), pose=SimpleNamespace(
        position=SimpleNamespace(x=1.0 + k, y=-k)))) for k in range(2)]
    d = drive_arrays({'/plant/ground_truth_pose': pose}, sc, [0, 10_000_000], np.zeros((2, 4)))
    np.testing.assert_allclose(d['position_xy_m'], [[1.0, 0.0], [2.0, -1.0]])
