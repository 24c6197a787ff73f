"""The shipped LQR / PID defaults are exactly the values of data/fair_defaults.yaml."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from balancebot_control.interfaces import ControllerError
from balancebot_sim.scenario import load_scenario

from balancebot_control import lqr, pid


def _file_values(name: str) -> dict:
    data = yaml.safe_load(lqr.FAIR_DEFAULTS_FILE.read_text())
    return data['controllers'][name]['values']


def test_lqr_defaults_are_the_file_values():
    v = _file_values('lqr')
    assert (v['q_x'], v['q_x_dot'], v['q_theta'], v['q_theta_dot']) == lqr.DEFAULT_Q
    assert v['r'] == lqr.DEFAULT_R
    sc = load_scenario('case1')
    k = lqr.make_lqr_controller(sc).gain
    np.testing.assert_array_equal(
        k, lqr.design_lqr(sc, [v['q_x'], v['q_x_dot'], v['q_theta'], v['q_theta_dot']], v['r']))


def test_pid_defaults_are_the_file_values():
    v = _file_values('pid')
    assert {k: pid.DEFAULT_GAINS[k] for k in v} == v
    assert pid.DEFAULT_GAINS['ki_theta'] == 0.0
    assert pid.DEFAULT_GAINS['ki_x'] == 0.0
    ctl = pid.make_pid_controller(load_scenario('case1'))
    assert (ctl.kp_theta, ctl.kd_theta, ctl.kp_x, ctl.kd_x) == (
        v['kp_theta'], v['kd_theta'], v['kp_x'], v['kd_x'])


def test_missing_section_or_file_is_a_clear_error(tmp_path):
    path = tmp_path / 'd.yaml'
    path.write_text('controllers: {lqr: {values: {q_x: 1.0}}}\n')
    with pytest.raises(ControllerError, match="no fair-tuned defaults for 'pid'"):
        lqr.fair_defaults('pid', path)
    with pytest.raises(ControllerError, match=r'balancebot_tuner\.fair'):
        lqr.fair_defaults('lqr', tmp_path / 'absent.yaml')
