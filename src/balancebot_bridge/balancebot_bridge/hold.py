"""Arming, on-board hold mode and motor timeouts of the board: one step per sample tick.

The same state machine as ``firmware/balancebot_fw/bbhold.c`` (the C twin runs on the Mega; the
simulated board uses this one); both are checked against the shared vectors
``firmware/test/hold_vectors.txt`` (``python -m balancebot_bridge.vectors --write``). Per tick,
with ``age`` = ms since the newest valid PWM frame (applied while armed):

* not armed -> DISARMED, motors off (the board boots disarmed; CONFIG and ARM 0 disarm);
* tilt fault (|tilt| beyond the fall limit, or no IMU) -> TILT, motors off;
* no PWM since arming -> IDLE, motors off;
* ``age > timeout`` (``timeout_ms`` with hold on, else CONFIG's ``watchdog_ms``) -> IDLE, motors
  off (the WATCHDOG fault; a hold that ends here counts a ``timeout``);
* hold on and ``age > after_ms`` -> HOLD: the on-board law
  ``duty = 1e-6 (k_tilt theta + k_rate theta_dot + k_wheel wheel_cps)`` -> PWM with the dead zone
  (``entries`` counts each engagement);
* fresh PWM after HOLD -> HANDBACK for ``handback_ticks`` ticks: output = cmd + (hold - cmd) *
  b / (handback_ticks + 1) for b = handback_ticks .. 1 (integer division truncating toward zero,
  as C), then HOST (``handbacks`` counts each);
* else HOST: the host's PWM.

Plain Python, no ROS; integers where the C code uses integers, so only the duty (float32 on the
AVR, float64 here) may round one PWM count apart.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from balancebot_bridge import protocol as p

PWM_MAX = p.PWM_MAX


def _tdiv(a: int, b: int) -> int:
    """Integer division truncating toward zero (C semantics)."""
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b > 0) else -q


def duty_to_pwm(duty: float, dead_zone: int) -> int:
    """Signed duty (saturated at +-1) -> signed PWM with the dead zone added back (0, NaN: 0)."""
    if math.isnan(duty) or duty == 0.0:
        return 0
    mag = min(abs(duty), 1.0)
    pwm = min(PWM_MAX, int(dead_zone + mag * (PWM_MAX - dead_zone) + 0.5))
    return pwm if duty > 0 else -pwm


@dataclass
class HoldInput:
    """What the board knows at one tick."""

    armed: bool
    tilt_fault: bool
    have_cmd: bool          # a valid PWM frame arrived since arming
    cmd_age_ms: int         # ms since the newest one
    cmd_pwm: tuple[int, int]
    tilt_rad: float
    rate_radps: float
    wheel_cps: float        # mean encoder rate of both wheels, counts/s
    watchdog_ms: int = 100  # CONFIG watchdog (used when hold is off)


@dataclass
class HoldState:
    """Mode and counters (wrapping u16 counters on the wire)."""

    mode: int = p.Mode.DISARMED
    entries: int = 0
    handbacks: int = 0
    timeouts: int = 0
    hold_pwm: tuple[int, int] = (0, 0)
    blend: int = 0


def hold_law(cfg: p.HoldConfigFrame, tilt_rad: float, rate_radps: float,
             wheel_cps: float) -> tuple[int, int]:
    """PWM pair of the on-board law (both wheels the same)."""
    duty = p.HOLD_GAIN_SCALE * (cfg.k_tilt * tilt_rad + cfg.k_rate * rate_radps
                                + cfg.k_wheel * wheel_cps)
    pwm = duty_to_pwm(duty, cfg.dead_zone)
    return (pwm, pwm)


def step(cfg: p.HoldConfigFrame, st: HoldState, inp: HoldInput) -> tuple[int, int]:
    """One tick (module docstring): updates ``st``, returns the PWM pair for the motors."""
    prev = st.mode
    if not inp.armed:
        st.mode = p.Mode.DISARMED
        return (0, 0)
    if inp.tilt_fault:
        st.mode = p.Mode.TILT
        return (0, 0)
    if not inp.have_cmd:
        st.mode = p.Mode.IDLE
        return (0, 0)
    timeout = cfg.timeout_ms if cfg.enabled else inp.watchdog_ms
    if inp.cmd_age_ms > timeout:
        if prev == p.Mode.HOLD:
            st.timeouts += 1
        st.mode = p.Mode.IDLE
        return (0, 0)
    if cfg.enabled and inp.cmd_age_ms > cfg.after_ms:
        if prev != p.Mode.HOLD:
            st.entries += 1
        st.mode = p.Mode.HOLD
        st.hold_pwm = hold_law(cfg, inp.tilt_rad, inp.rate_radps, inp.wheel_cps)
        return st.hold_pwm
    if prev == p.Mode.HOLD:
        st.handbacks += 1
        st.blend = cfg.handback_ticks
        st.mode = p.Mode.HANDBACK if st.blend > 0 else p.Mode.HOST
    if st.mode == p.Mode.HANDBACK and st.blend > 0:
        n = cfg.handback_ticks + 1
        out = tuple(c + _tdiv((h - c) * st.blend, n)
                    for c, h in zip(inp.cmd_pwm, st.hold_pwm, strict=True))
        st.blend -= 1
        st.mode = p.Mode.HANDBACK   # HOST from the next tick once the blend is used up
        return (int(out[0]), int(out[1]))
    st.mode = p.Mode.HOST
    return (int(inp.cmd_pwm[0]), int(inp.cmd_pwm[1]))


def gains_to_config(tilt_nm_per_rad: float, rate_nm_per_radps: float,
                    wheel_nm_per_radps: float, *, full_duty_torque_nm: float,
                    counts_per_rev: int, after_ms: int, timeout_ms: int,
                    handback_ticks: int, dead_zone: int) -> p.HoldConfigFrame:
    """Torque gains -> the board's integer micro-duty gains (HOLD_CONFIG).

    Gains in N*m per rad of tilt, per rad/s of tilt rate, per rad/s of wheel speed relative to
    the body (+ drives forward); the board's wheel gain is per encoder count/s.
    """
    def micro(v: float) -> int:
        return round(v / full_duty_torque_nm / p.HOLD_GAIN_SCALE)

    rad_per_count = 2.0 * math.pi / counts_per_rev
    return p.HoldConfigFrame(micro(tilt_nm_per_rad), micro(rate_nm_per_radps),
                             micro(wheel_nm_per_radps * rad_per_count), int(after_ms),
                             int(timeout_ms), int(handback_ticks), int(dead_zone))
