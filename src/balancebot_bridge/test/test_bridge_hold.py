"""Arming and the on-board hold mode of the simulated board, driven by a minimal host (no ROS).

The host speaks the protocol over the pty with pyserial and answers every SENSOR frame with the
LQR torque on the board's true state (the test is about the board, not the estimator); it stops
answering for a while to make the board hold, then resumes. Lockstep with a short lockstep
timeout: an unanswered sample costs 20 ms of wall time, and the outcome does not depend on the
machine's load.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import serial
from balancebot_bridge.sim_board import SimBoard
from balancebot_control.lqr import design_lqr
from balancebot_sim.scenario import load_scenario

from balancebot_bridge import hold, motor_map
from balancebot_bridge import protocol as p

MOTOR = motor_map.MotorParams()
# The bridge's default hold gains (bridge_node.py: hold_gains), converted as the bridge does.
HOLD = hold.gains_to_config(12.43, 1.05, 0.047, full_duty_torque_nm=MOTOR.full_duty_torque_nm,
                            counts_per_rev=2200, after_ms=25, timeout_ms=1500, handback_ticks=5,
                            dead_zone=MOTOR.pwm_dead_zone)


class Host:
    """Configure, (optionally) arm, answer samples except those in ``silent``."""

    def __init__(self, board: SimBoard) -> None:
        self.board = board
        self.ser = serial.Serial(board.port, 115200, timeout=0.005)
        self.dec = p.StreamDecoder()
        self.seq = 0
        self.frames: list[p.Frame] = []
        self.k_gain = design_lqr(board.scenario)

    def send(self, payload: p.Payload) -> None:
        self.ser.write(p.encode(payload, self.seq))
        self.seq += 1

    def pump(self) -> list[p.Frame]:
        new = self.dec.feed(self.ser.read(4096))
        self.frames += new
        return new

    def wait_for(self, cls: type, timeout_s: float = 5.0) -> p.Frame:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for f in self.pump():
                if isinstance(f.payload, cls):
                    return f
        pytest.fail(f'no {cls.__name__} within {timeout_s} s')

    def configure(self, hold_cfg: p.HoldConfigFrame = HOLD) -> None:
        self.wait_for(p.HelloFrame)
        self.send(p.ConfigFrame(accel_range_g=4, gyro_range_dps=500))
        self.wait_for(p.ConfigAckFrame)
        self.send(hold_cfg)
        ack = self.wait_for(p.HoldAckFrame).payload
        assert ack.result == p.AckResult.OK and ack.config == hold_cfg

    def run(self, until_k: int, silent: range = range(0), timeout_s: float = 60.0) -> None:
        """Answer sensor frames with LQR PWM until the board reached period ``until_k``."""
        end = time.monotonic() + timeout_s
        while self.board.k < until_k and not self.board.done.is_set():
            assert time.monotonic() < end, f'board stuck at k={self.board.k}'
            for f in self.pump():
                if isinstance(f.payload, p.SensorFrame) and self.board.k not in silent:
                    u = float(np.clip(-self.k_gain @ self.board.sim.state, -2.0, 2.0))
                    pwm = motor_map.torque_to_pwm(u, (0.0, 0.0), MOTOR)
                    self.send(p.PwmFrame(pwm[0], pwm[1], f.seq))

    def close(self) -> None:
        self.ser.close()


@pytest.fixture
def board_host():
    made: list[tuple[SimBoard, Host]] = []

    def make(**kw):
        scenario = load_scenario('case1', {'duration_s': 6.0, 'disturbances': []})
        board = SimBoard(scenario, mode='lockstep', lockstep_timeout_s=0.02, release_after=5,
                         **kw).start()
        host = Host(board)
        made.append((board, host))
        return board, host

    yield make
    for board, host in made:
        host.close()
        board.stop()


def test_board_starts_disarmed_and_ignores_pwm(board_host) -> None:
    board, host = board_host()
    host.configure()
    host.run(until_k=0)  # nothing released: answers do not count while disarmed
    for _ in range(30):
        host.pump()
        host.send(p.PwmFrame(200, 200, 0))
        time.sleep(0.005)
    assert board.stats.pwm_ignored_disarmed >= 30 and board.stats.pwm_frames == 0
    assert not board.released.is_set() and board.applied_pwm == (0, 0)
    sensors = [f.payload for f in host.frames if isinstance(f.payload, p.SensorFrame)]
    assert sensors and all(not s.status & p.Status.ARMED and s.mode == p.Mode.DISARMED
                           for s in sensors)
    # Arming is refused before CONFIG... and accepted after it: the ARMED bit comes back.
    host.send(p.ArmFrame(1))
    deadline = time.monotonic() + 5.0
    while not any(isinstance(f.payload, p.SensorFrame) and f.payload.status & p.Status.ARMED
                  for f in host.pump()):
        assert time.monotonic() < deadline
    # A new CONFIG (what the bridge sends after every reconnect) disarms again.
    host.send(p.ConfigFrame(accel_range_g=4, gyro_range_dps=500))
    host.wait_for(p.ConfigAckFrame)
    assert not board.armed and board.stats.disarms == 1


def test_hold_engages_balances_and_hands_back(board_host) -> None:
    board, host = board_host()
    host.configure()
    host.send(p.ArmFrame(1))
    host.run(until_k=100)
    assert board.hold_state.mode == p.Mode.HOST and board.stats.hold_ticks == 0
    host.run(until_k=300, silent=range(150, 200))   # 0.5 s without commands
    st = board.hold_state
    modes = np.array(board.mode_log)
    pwm = np.array(board.applied_pwm_log)
    n_hold = int(np.sum(modes == p.Mode.HOLD))
    print(f'hold: entries {st.entries}, hand-backs {st.handbacks}, {n_hold} periods in HOLD, '
          f'{int(np.sum(modes == p.Mode.HANDBACK))} in HANDBACK, max |tilt| during hold '
          f'{np.degrees(np.abs(np.array(board.state_log)[150:205, 2]).max()):.2f} deg')
    assert (st.entries, st.handbacks, st.timeouts) == (1, 1, 0)
    assert 40 <= n_hold <= 50 and board.fall_k is None
    assert np.sum(modes == p.Mode.HANDBACK) == HOLD.handback_ticks
    # The hold law drove the motors (not zero all along), and the hand-back ramps: no step at
    # its start larger than the blend allows (|hold - cmd| / (ticks + 1) + rounding).
    i = int(np.argmax(modes == p.Mode.HANDBACK))
    assert np.any(pwm[modes == p.Mode.HOLD] != 0)
    n = HOLD.handback_ticks + 1
    assert abs(int(pwm[i, 0]) - int(pwm[i - 1, 0])) <= abs(int(pwm[i - 1, 0])
                                                            - board.pwm[0]) + 255 // n + 1
    sensors = [f.payload for f in host.frames if isinstance(f.payload, p.SensorFrame)]
    assert sensors[-1].hold_entries == 1 and sensors[-1].hold_handbacks == 1
    assert any(s.status & p.Status.HOLD and s.mode == p.Mode.HOLD for s in sensors)


def test_hold_times_out_to_motors_off(board_host) -> None:
    board, host = board_host()
    host.configure(p.HoldConfigFrame(**{**HOLD.__dict__, 'timeout_ms': 300}))
    host.send(p.ArmFrame(1))
    host.run(until_k=100)
    host.run(until_k=180, silent=range(100, 10**6))
    modes = np.array(board.mode_log)
    pwm = np.array(board.applied_pwm_log)
    st = board.hold_state
    assert (st.entries, st.handbacks, st.timeouts) == (1, 0, 1)
    assert board.hold_state.mode in (p.Mode.IDLE, p.Mode.TILT)
    off = int(np.argmax(modes[100:] == p.Mode.IDLE)) + 100
    # HOLD from the 3rd missing period to the timeout (300 ms = 30 periods), then motors off.
    assert 25 <= int(np.sum(modes[100:off] == p.Mode.HOLD)) <= 31
    assert np.all(pwm[off:] == 0)


def test_estop_disarms_at_once(board_host) -> None:
    board, host = board_host()
    host.configure()
    host.send(p.ArmFrame(1))
    host.run(until_k=60)
    host.send(p.ArmFrame(0))
    host.run(until_k=90)
    modes = np.array(board.mode_log)
    pwm = np.array(board.applied_pwm_log)
    assert board.stats.disarms == 1 and not board.armed
    first = int(np.argmax(modes == p.Mode.DISARMED))
    assert first > 0 and np.all(modes[first:] == p.Mode.DISARMED) and np.all(pwm[first:] == 0)
    assert board.stats.pwm_ignored_disarmed > 0   # the host kept sending: ignored
