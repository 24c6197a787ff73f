"""Torque fusion of the Tilt and Wheel branch outputs (paper eq 4), saturation and fall cutoff.

``u = sat(alpha u_theta + (1 - alpha) u_x, +-torque_limit)`` in N*m, with ``alpha = 0.7``
(Table 1). When the measured tilt leaves ``+-fall_cutoff`` (rad) the command is cut to 0 and the
fusion latches ``fallen`` until :meth:`TorqueFusion.reset`; the robot is treated as fallen and
the motors are released (as the firmware would do).

Yaw (issue #13): the differential torque ``dtau = tau_R - tau_L`` (N*m, + turns left) of the drive
node travels beside the total. :meth:`TorqueFusion.yaw_torque` clamps it with
:func:`balancebot_control.drive.limit_yaw_torque` to the headroom the fused total leaves (no wheel
beyond ``torque_limit / 2``), and it is 0 once fallen. :class:`NewestYawTorque` holds the newest
commands by stamp: for sample ``k`` it gives the newest one stamped at or before ``k`` and younger
than ``max_age_s`` in stamp time (else 0).
"""

from __future__ import annotations

import math
from collections import deque

from balancebot_control.drive import limit_yaw_torque

#: Default age (stamp time, s) beyond which a yaw-torque command is stale (the drive rule).
YAW_MAX_AGE_S = 0.5


class FusionError(ValueError):
    """A fusion parameter is invalid."""


class TorqueFusion:
    """Eq 4 plus saturation and a latched fall cutoff (pure floats, no ROS)."""

    def __init__(self, alpha: float = 0.7, torque_limit_nm: float = 2.0,
                 fall_cutoff_rad: float = math.radians(45.0)) -> None:
        self.alpha = 0.7
        self.torque_limit_nm = 2.0
        self.fall_cutoff_rad = math.radians(45.0)
        self.set_alpha(alpha)
        self.set_torque_limit(torque_limit_nm)
        self.set_fall_cutoff(fall_cutoff_rad)
        self.fallen = False
        self.last_u = 0.0

    def set_alpha(self, alpha: float) -> None:
        """Fusion coefficient, 0 <= alpha <= 1 (eq 4)."""
        a = float(alpha)
        if not 0.0 <= a <= 1.0:
            msg = f'fusion alpha must lie in [0, 1], got {alpha!r}'
            raise FusionError(msg)
        self.alpha = a

    def set_torque_limit(self, torque_limit_nm: float) -> None:
        """Symmetric saturation of the fused command, N*m (> 0)."""
        v = float(torque_limit_nm)
        if not (math.isfinite(v) and v > 0.0):
            msg = f'fusion torque_limit_nm must be finite and > 0, got {torque_limit_nm!r}'
            raise FusionError(msg)
        self.torque_limit_nm = v

    def set_fall_cutoff(self, fall_cutoff_rad: float) -> None:
        """|theta| beyond which the command is cut to zero, rad (> 0; inf disables)."""
        v = float(fall_cutoff_rad)
        if not v > 0.0:
            msg = f'fusion fall_cutoff_rad must be > 0, got {fall_cutoff_rad!r}'
            raise FusionError(msg)
        self.fall_cutoff_rad = v

    def reset(self) -> None:
        """Clear the fall latch."""
        self.fallen = False
        self.last_u = 0.0

    def fuse(self, u_theta: float, u_x: float, theta_rad: float = 0.0) -> float:
        """Fused, saturated torque command, N*m (0 once fallen)."""
        if self.fallen or abs(theta_rad) > self.fall_cutoff_rad or math.isnan(theta_rad):
            self.fallen = True
            self.last_u = 0.0
            return 0.0
        u = self.alpha * u_theta + (1.0 - self.alpha) * u_x
        lim = self.torque_limit_nm
        u = lim if u > lim else -lim if u < -lim else u
        self.last_u = u
        return u

    def yaw_torque(self, total_nm: float, yaw_nm: float) -> float:
        """Yaw torque beside the fused ``total_nm``: clamped to its headroom, 0 when fallen."""
        if self.fallen:
            return 0.0
        return limit_yaw_torque(total_nm, yaw_nm, self.torque_limit_nm)


class NewestYawTorque:
    """The newest yaw-torque command for a sample, by stamp (pure Python, no ROS).

    ``offer(stamp_ns, dtau)`` stores a command; ``at(key_ns)`` returns the newest command stamped
    at or before ``key_ns`` if ``key_ns - stamp < max_age_s``, else 0.0. Stamps are the sample
    stamps the drive node answers, so the age is measured in sample time: the same in lockstep
    (deterministic, no wall clock) and in realtime (a drive node that stopped answering goes
    stale after ``max_age_s`` of samples). A stamp older than the newest one stored means the
    episode restarted: everything is forgotten first.
    """

    def __init__(self, max_age_s: float = YAW_MAX_AGE_S, size: int = 64) -> None:
        self.set_max_age(max_age_s)
        self._cmds: deque[tuple[int, float]] = deque(maxlen=int(size))

    def set_max_age(self, max_age_s: float) -> None:
        """Age beyond which a command is stale, s (> 0)."""
        v = float(max_age_s)
        if not (math.isfinite(v) and v > 0.0):
            msg = f'yaw torque max_age_s must be finite and > 0, got {max_age_s!r}'
            raise FusionError(msg)
        self.max_age_ns = round(v * 1e9)

    def reset(self) -> None:
        """Forget every command (a new episode)."""
        self._cmds.clear()

    def offer(self, stamp_ns: int, yaw_nm: float) -> None:
        """Store the command stamped ``stamp_ns`` (a finite torque, N*m)."""
        v = float(yaw_nm)
        if not math.isfinite(v):
            msg = f'yaw torque must be finite, got {yaw_nm!r}'
            raise FusionError(msg)
        if self._cmds and stamp_ns < self._cmds[-1][0]:
            self._cmds.clear()   # time went backwards: the episode restarted
        if self._cmds and stamp_ns == self._cmds[-1][0]:
            self._cmds.pop()     # a repeat of the newest stamp replaces it
        self._cmds.append((int(stamp_ns), v))

    def at(self, key_ns: int) -> float:
        """Yaw torque for the sample stamped ``key_ns``, N*m (0.0 when none is fresh)."""
        for stamp, value in reversed(self._cmds):
            if stamp <= key_ns:
                return value if key_ns - stamp < self.max_age_ns else 0.0
        return 0.0
