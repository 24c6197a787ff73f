"""Keyboard teleop for pip-only installs: keys -> ``cmd_vel`` (geometry_msgs/Twist) at 10 Hz.

The key layout is ``teleop_twist_keyboard``'s (the ROS 2 package a full install uses), so the same
fingers drive either: ``i`` forward, ``,`` back, ``j``/``l`` turn left/right on the spot,
``u``/``o`` forward while turning, ``m``/``.`` back while turning, ``k`` or space stop; ``q``/``z``
scale both speeds by 1.1 / 0.9, ``w``/``x`` the forward speed only, ``e``/``c`` the turn rate only.
Positive ``angular.z`` turns left (REP-103, counter-clockwise seen from above).

A motion key holds for ``key_timeout_s`` (0.5 s): a held key auto-repeats and keeps the robot
moving, a released one stops it half a second later (the drive node's own ``cmd_vel`` timeout is
the same 0.5 s, so a dead teleop stops the robot too). The executable publishes at ``rate_hz``
(10 Hz) all the time, zero when no key is held, and a zero twist on exit (Ctrl-C, Ctrl-D, end of
input, SIGINT/SIGTERM). On a terminal it puts stdin in cbreak mode (termios: no line buffering,
no echo; Ctrl-C read as a key) and restores it on exit; from a pipe (``printf iii |
teleop_keyboard``, the tests) it reads the characters as they come and stops at the end of input.

This module is the plain-Python part (no rclpy): the key -> command mapping (:func:`apply_key`,
:func:`command_at`), tested without a terminal, and the terminal reader; the node and the
executable are in :mod:`balancebot_bringup.teleop_keyboard_node`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import select
import time
from dataclasses import dataclass
from typing import Any

#: Motion keys -> (forward direction, turn direction) (teleop_twist_keyboard's layout).
MOVE_KEYS: dict[str, tuple[int, int]] = {
    'u': (1, 1), 'i': (1, 0), 'o': (1, -1),
    'j': (0, 1), 'k': (0, 0), 'l': (0, -1),
    'm': (-1, -1), ',': (-1, 0), '.': (-1, 1),
    ' ': (0, 0),
}
#: Speed keys -> (factor on the forward speed, factor on the turn rate).
SPEED_KEYS: dict[str, tuple[float, float]] = {
    'q': (1.1, 1.1), 'z': (0.9, 0.9),
    'w': (1.1, 1.0), 'x': (0.9, 1.0),
    'e': (1.0, 1.1), 'c': (1.0, 0.9),
}
#: Ctrl-C, Ctrl-D: quit (on a terminal Ctrl-C arrives as a character: ISIG is off).
QUIT_KEYS = ('\x03', '\x04')

KEY_MAP = """\
balancebot keyboard teleop: publishes cmd_vel (geometry_msgs/Twist) at {rate:g} Hz
---------------------------
   u    i    o        i / ,   forward / back
   j    k    l        j / l   turn left / right on the spot
   m    ,    .        u o m . forward or back while turning
                      k, space: stop
q / z : speed and turn x1.1 / x0.9
w / x : speed only     e / c : turn only
A key holds for {timeout:g} s: hold it (auto-repeat) to keep moving. Ctrl-C / Ctrl-D: quit.
speed {speed:.2f} m/s (max {max_speed:.2f}), turn {turn:.1f} deg/s (max {max_turn:.1f})
"""


class TeleopError(ValueError):
    """An invalid teleop setting (the message names it)."""


@dataclass(frozen=True)
class TeleopLimits:
    """Bounds of the speeds the keys can reach (the drive node applies its own limits too)."""

    max_speed_mps: float = 0.5
    max_turn_radps: float = math.radians(90.0)
    key_timeout_s: float = 0.5

    def __post_init__(self) -> None:
        for name in ('max_speed_mps', 'max_turn_radps', 'key_timeout_s'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                msg = f'teleop {name} must be a finite number > 0, got {value!r}'
                raise TeleopError(msg)


@dataclass(frozen=True)
class TeleopState:
    """Speeds (magnitudes), the held motion (directions -1/0/1) and when its key came (s)."""

    speed_mps: float = 0.3
    turn_radps: float = math.radians(45.0)
    linear: int = 0
    angular: int = 0
    last_key_s: float | None = None


def apply_key(state: TeleopState, key: str, now_s: float,
              limits: TeleopLimits = TeleopLimits()) -> TeleopState:
    """The state after ``key`` at time ``now_s`` (unknown keys leave it unchanged).

    A motion key sets the directions and restarts the hold; a speed key scales the magnitudes
    (clamped to ``limits``) without touching the motion or its hold time.
    """
    if key in MOVE_KEYS:
        linear, angular = MOVE_KEYS[key]
        return dataclasses.replace(state, linear=linear, angular=angular, last_key_s=now_s)
    if key in SPEED_KEYS:
        fs, ft = SPEED_KEYS[key]
        return dataclasses.replace(
            state, speed_mps=min(state.speed_mps * fs, limits.max_speed_mps),
            turn_radps=min(state.turn_radps * ft, limits.max_turn_radps))
    return state


def command_at(state: TeleopState, now_s: float,
               limits: TeleopLimits = TeleopLimits()) -> tuple[float, float]:
    """``(linear.x m/s, angular.z rad/s)`` at ``now_s``; zero once the key outlived its hold."""
    if state.last_key_s is None or now_s - state.last_key_s > limits.key_timeout_s:
        return 0.0, 0.0
    return state.linear * state.speed_mps, state.angular * state.turn_radps


def key_map_text(state: TeleopState, limits: TeleopLimits, rate_hz: float) -> str:
    """The key map and current speeds, as printed at start."""
    return KEY_MAP.format(rate=rate_hz, timeout=limits.key_timeout_s, speed=state.speed_mps,
                          max_speed=limits.max_speed_mps, turn=math.degrees(state.turn_radps),
                          max_turn=math.degrees(limits.max_turn_radps))


class KeyReader:
    """Single characters from a file descriptor, cbreak mode on a terminal (see module doc)."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self._saved: Any = None
        self.eof = False
        if os.isatty(fd):
            import termios
            import tty

            self._saved = termios.tcgetattr(fd)
            tty.setcbreak(fd)
            # Ctrl-C as a character (ISIG off): it quits through the loop, which then sends
            # the zero twist while the context is still up.
            attrs = termios.tcgetattr(fd)
            attrs[3] &= ~termios.ISIG
            termios.tcsetattr(fd, termios.TCSADRAIN, attrs)

    def read(self, timeout_s: float) -> str | None:
        """One character, or None when none came within ``timeout_s`` (or at end of input)."""
        if self.eof:
            time.sleep(max(0.0, timeout_s))
            return None
        ready, _, _ = select.select([self.fd], [], [], max(0.0, timeout_s))
        if not ready:
            return None
        data = os.read(self.fd, 1)
        if not data:
            self.eof = True
            return None
        return data.decode('latin-1')

    def close(self) -> None:
        """Restore the terminal settings."""
        if self._saved is not None:
            import termios

            termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
            self._saved = None
