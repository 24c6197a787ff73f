"""Keyboard teleop: the pure key -> Twist mapping, and the executable fed through a pipe."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time

import pytest
from balancebot_bringup.teleop_keyboard import (
    MOVE_KEYS,
    SPEED_KEYS,
    TeleopError,
    TeleopLimits,
    TeleopState,
    apply_key,
    command_at,
    key_map_text,
)

LIMITS = TeleopLimits()


def _stop(proc):
    """Kill the teleop process if it still runs."""
    if proc.poll() is None:
        proc.kill()
        proc.wait()


@pytest.mark.parametrize(('key', 'expected'), [
    ('i', (0.3, 0.0)), (',', (-0.3, 0.0)), ('j', (0.0, math.radians(45.0))),
    ('l', (0.0, -math.radians(45.0))), ('u', (0.3, math.radians(45.0))),
    ('o', (0.3, -math.radians(45.0))), ('m', (-0.3, -math.radians(45.0))),
    ('.', (-0.3, math.radians(45.0))), ('k', (0.0, 0.0)), (' ', (0.0, 0.0)),
])
def test_motion_keys_follow_teleop_twist_keyboard(key, expected):
    # Positive angular.z turns left (REP-103): j and u turn left.
    state = apply_key(TeleopState(), key, 10.0, LIMITS)
    assert command_at(state, 10.0, LIMITS) == pytest.approx(expected, abs=1e-12)


def test_a_key_holds_for_the_timeout_then_the_command_is_zero():
    state = apply_key(TeleopState(), 'i', 1.0, LIMITS)
    assert command_at(state, 1.0 + 0.49, LIMITS) == (0.3, 0.0)
    assert command_at(state, 1.0 + 0.51, LIMITS) == (0.0, 0.0)
    # Auto-repeat (the key held) keeps it moving; no key at all is zero.
    state = apply_key(state, 'i', 1.4, LIMITS)
    assert command_at(state, 1.8, LIMITS) == (0.3, 0.0)
    assert command_at(TeleopState(), 0.0, LIMITS) == (0.0, 0.0)


def test_speed_keys_scale_and_clamp_without_moving():
    state = apply_key(TeleopState(), 'q', 0.0, LIMITS)
    assert state.speed_mps == pytest.approx(0.33)
    assert state.turn_radps == pytest.approx(math.radians(49.5))
    assert command_at(state, 0.0, LIMITS) == (0.0, 0.0)     # a speed key is no motion
    for _ in range(20):
        state = apply_key(state, 'w', 0.0, LIMITS)
    assert state.speed_mps == LIMITS.max_speed_mps
    state = apply_key(state, 'c', 0.0, LIMITS)
    assert state.turn_radps == pytest.approx(math.radians(49.5) * 0.9)
    assert apply_key(state, 'Z', 0.0, LIMITS) is state      # unknown keys: unchanged


def test_limits_are_validated_and_the_key_map_names_every_key():
    with pytest.raises(TeleopError, match='key_timeout_s must be a finite number > 0'):
        TeleopLimits(key_timeout_s=0.0)
    with pytest.raises(TeleopError, match='max_speed_mps'):
        TeleopLimits(max_speed_mps=math.nan)
    text = key_map_text(TeleopState(), LIMITS, 10.0)
    for key in [*MOVE_KEYS, *SPEED_KEYS]:
        if key != ' ':
            assert key in text
    assert 'speed 0.30 m/s' in text and 'turn 45.0 deg/s' in text


@pytest.mark.ros
def test_executable_publishes_keys_at_10_hz_and_zero_after_release_and_on_exit():
    from balancebot_bringup.testing import Probe, ros_context, spin_until
    from balancebot_control.ros_conversions import command_qos
    from geometry_msgs.msg import Twist

    with ros_context() as (ctx, ex):
        probe = Probe(ctx)
        got = probe.listen(Twist, 'cmd_vel', command_qos())
        ex.add_node(probe.node)
        proc = subprocess.Popen(
            [sys.executable, '-m', 'balancebot_bringup.teleop_keyboard_node'],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            env=dict(os.environ))
        try:
            assert spin_until(ex, lambda: len(got) >= 3, 30.0), proc.stderr.read1(4096)
            assert all(m.linear.x == 0.0 and m.angular.z == 0.0 for m in got)
            # Publishing rate: 10 Hz (counted over 1 s of wall time, loose for a loaded machine).
            n0, t0 = len(got), time.monotonic()
            spin_until(ex, lambda: time.monotonic() - t0 > 1.0, 5.0)
            assert 5 <= len(got) - n0 <= 13
            start = len(got)
            proc.stdin.write(b'u')
            proc.stdin.flush()
            assert spin_until(ex, lambda: any(m.linear.x > 0 for m in got[start:]), 5.0)
            moving = next(m for m in got[start:] if m.linear.x > 0)
            assert moving.linear.x == pytest.approx(0.3)
            assert moving.angular.z == pytest.approx(math.radians(45.0))
            # Released: zero again within the 0.5 s hold (plus a publishing period).
            first = got.index(moving)
            assert spin_until(ex, lambda: any(m.linear.x == 0.0 for m in got[first:]), 5.0)
            n_moving = sum(1 for m in got[first:] if m.linear.x > 0)
            assert 3 <= n_moving <= 7          # 0.5 s at 10 Hz
            proc.stdin.write(b'i')
            proc.stdin.flush()
            mark = len(got)
            assert spin_until(ex, lambda: any(m.linear.x > 0 for m in got[mark:]), 5.0)
            proc.stdin.close()                 # end of input: quit, with a zero twist
            proc.wait(timeout=20.0)
            n = len(got)
            spin_until(ex, lambda: len(got) > n + 2, 2.0)
            assert got[-1].linear.x == 0.0 and got[-1].angular.z == 0.0
            assert proc.returncode == 0, proc.stderr.read()
            assert 'u    i    o' in proc.stderr.read().decode()
        finally:
            _stop(proc)


@pytest.mark.ros
def test_on_a_terminal_keys_need_no_enter_and_ctrl_c_quits_with_a_zero_twist():
    import pty
    import termios

    from balancebot_bringup.testing import Probe, ros_context, spin_until
    from balancebot_control.ros_conversions import command_qos
    from geometry_msgs.msg import Twist

    master, slave = pty.openpty()
    before = termios.tcgetattr(slave)
    with ros_context() as (ctx, ex):
        probe = Probe(ctx)
        got = probe.listen(Twist, 'cmd_vel', command_qos())
        ex.add_node(probe.node)
        proc = subprocess.Popen(
            [sys.executable, '-m', 'balancebot_bringup.teleop_keyboard_node'],
            stdin=slave, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            assert spin_until(ex, lambda: len(got) >= 2, 30.0)
            os.write(master, b'j')                 # no Enter: cbreak mode
            assert spin_until(ex, lambda: any(m.angular.z > 0 for m in got), 5.0)
            os.write(master, b'\x03')              # Ctrl-C as a key: quit through the loop
            proc.wait(timeout=20.0)
            n = len(got)
            spin_until(ex, lambda: len(got) > n + 2, 2.0)
            assert proc.returncode == 0
            assert got[-1].linear.x == 0.0 and got[-1].angular.z == 0.0
            assert termios.tcgetattr(slave) == before   # terminal settings restored
        finally:
            _stop(proc)
            os.close(master)
            os.close(slave)
