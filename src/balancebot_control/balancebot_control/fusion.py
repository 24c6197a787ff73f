"""Torque fusion of the Tilt and Wheel branch outputs (paper eq 4), saturation and fall cutoff.

``u = sat(alpha u_theta + (1 - alpha) u_x, +-torque_limit)`` in N*m, with ``alpha = 0.7``
(Table 1). When the measured tilt leaves ``+-fall_cutoff`` (rad) the command is cut to 0 and the
fusion latches ``fallen`` until :meth:`TorqueFusion.reset`; the robot is treated as fallen and
the motors are released (as the firmware would do).
"""

from __future__ import annotations

import math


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
