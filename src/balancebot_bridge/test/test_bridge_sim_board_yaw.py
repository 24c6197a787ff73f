"""Simulated board: PWM pair -> (total, yaw) torque at each wheel's own speed -> a turning plant.

The board's period step (``SimBoard._advance``) is driven directly, without the pty thread, so
the test is deterministic: armed, a fresh host PWM every period (lockstep board time).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from balancebot_bridge.sim_board import SimBoard
from balancebot_sim.scenario import load_scenario
from balancebot_sim.simulator import Simulator

from balancebot_bridge import motor_map


def _board(motor_model: bool) -> SimBoard:
    sc = load_scenario('case1', {'initial_state': {'theta_deg': 0.0}, 'duration_s': 1.0})
    sc = dataclasses.replace(sc, actuator=dataclasses.replace(sc.actuator,
                                                               motor_model=motor_model))
    board = SimBoard(sc, mode='lockstep', release_after=0)
    board.configured = board.armed = board.have_cmd = True
    board.released.set()
    return board


def _drive(board: SimBoard, pwm: tuple[int, int], steps: int) -> None:
    for _ in range(steps):
        board.pwm = pwm
        board.last_cmd_board_s = board._board_time_s()   # a fresh command every period
        board._advance()


@pytest.mark.parametrize('motor_model', [False, True])
def test_unequal_pwm_turns_the_plant_left_with_each_wheels_own_speed(motor_model):
    board = _board(motor_model)
    try:
        _drive(board, (-80, 80), 30)    # right forward, left back: dtau > 0, a left turn in place
        assert board.applied_pwm_log[-1] == (-80, 80)
        assert all(y > 0.0 for y in board.yaw_torque_log)
        assert board.sim.yaw_rate_radps > 0.0 and board.sim.yaw_rad > 0.0
        # The wheels spin at different speeds now, and the board's torques use them.
        left, right = board.wheel_speeds_radps()
        assert right > left
        want = motor_map.pwm_to_torques((-80, 80), (left, right), board.motor,
                                        board.motor_back_emf)
        _drive(board, (-80, 80), 1)
        assert (board.torque_log[-1], board.yaw_torque_log[-1]) == want
        assert board.sim.applied_yaw_torque_nm > 0.0
    finally:
        board.stop()


def test_equal_pwm_is_the_planar_board_bit_for_bit():
    board = _board(False)
    try:
        _drive(board, (90, 90), 40)
        assert board.yaw_torque_log == [0.0] * 40 and board.sim.yaw_rad == 0.0
        # The same torques straight into a plain simulator: the same trajectory.
        ref = Simulator(board.scenario)
        for torque in board.torque_log:
            ref.step(torque)
        assert board.sim.state.tolist() == ref.state.tolist()
        w = board.sim.wheel_rel_speed_radps
        assert board.wheel_speeds_radps() == (w, w)
    finally:
        board.stop()


@pytest.mark.parametrize('held', [0, 7])
def test_episode_log_of_a_drive_scenario_has_the_drive_arrays(held):
    from balancebot_control.drive import DriveLimits, VelocityShaper
    from balancebot_control.lqr import design_lqr

    sc = load_scenario('drive', {'duration_s': 2.0})
    board = SimBoard(sc, mode='lockstep', release_after=1)
    board.configured = board.armed = board.have_cmd = True
    try:
        for _ in range(held):          # held at the initial state: board time runs on
            board._advance()
        board._answers = 1             # the host answered: released at the next period
        gain = design_lqr(sc)
        for _ in range(150):           # balanced on the true state, turning with dtau 0.02
            u = float(np.clip(-gain @ board.sim.state, -1.5, 1.5))
            _drive(board, motor_map.torques_to_pwm(u, 0.02, (0.0, 0.0), board.motor), 1)
        log = board.episode_log()
    finally:
        board.stop()
    assert board.release_ticks == held
    assert len(log['t_s']) == 150 and not log['fallen']
    assert log['position_xy_m'].shape == (150, 2) and log['yaw_rad'].shape == (150,)
    assert np.mean(log['yaw_torque_cmd_nm']) > 0.0             # the PWM pairs' left turn
    assert log['yaw_rate_radps'][-1] > 0.0 and log['yaw_rad'][-1] > 0.0
    assert log['yaw_rad'][0] == 0.0
    assert tuple(log['position_xy_m'][0]) == (sc.initial_state.x_m, 0.0)
    # The profile from the release, whatever the held samples before it (the HIL resets the
    # drive node just before the release and the node plays the profile from that reset).
    t_episode = np.arange(150) * sc.sample_time_s
    np.testing.assert_array_equal(log['drive_cmd'], [sc.drive_command_at(t) for t in t_episode])
    # The reference shaped as the drive node (and the core runner) shapes it: standing at the
    # release, one shaper step per period.
    shaper = VelocityShaper(DriveLimits(), sc.x_ref_m)
    refs = [shaper.reference]
    for k in range(1, 150):
        refs.append(shaper.update(*sc.drive_command_at(k * sc.sample_time_s),
                                  sc.sample_time_s))
    want = [(r.x_m, r.x_dot_mps, r.yaw_rate_radps) for r in refs]
    np.testing.assert_array_equal(log['drive_ref'], want)


def test_episode_log_of_a_planar_scenario_has_no_drive_arrays():
    board = _board(False)
    try:
        _drive(board, (90, 90), 5)
        log = board.episode_log()
    finally:
        board.stop()
    assert 'drive_ref' not in log and 'yaw_rad' not in log
