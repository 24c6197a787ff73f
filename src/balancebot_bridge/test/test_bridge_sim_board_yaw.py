"""Simulated board: PWM pair -> (total, yaw) torque at each wheel's own speed -> a turning plant.

The board's period step (``SimBoard._advance``) is driven directly, without the pty thread, so
the test is deterministic: armed, a fresh host PWM every period (lockstep board time).
"""

from __future__ import annotations

import dataclasses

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
