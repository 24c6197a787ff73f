"""Shared controller-side types: what every controller sees and returns (no ROS).

A controller maps an :class:`Observation` (filtered tilt from the Kalman filter, wheel odometry
from the encoders) and a :class:`Reference` to the total wheel torque command in N*m, before the
actuator's saturation. Fusion/saturation inside a controller (eq 4) is the controller's business;
the actuator model in the simulator applies the physical limit again.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class Observation:
    """Estimated state at sample time ``t_s`` (SI units, REP-103: theta = pitch about +y)."""

    t_s: float
    x_m: float
    x_dot_mps: float
    theta_rad: float
    theta_dot_radps: float


@dataclass(frozen=True)
class Reference:
    """Set points: x_ref (m) for the wheel branch, theta_ref (rad) for the tilt branch.

    ``x_dot_mps`` is the forward-velocity reference (m/s) of a driven robot
    (:mod:`balancebot_control.drive`): every controller uses ``x_dot - x_dot_mps`` where it used
    ``x_dot``, so the default 0 leaves the behavior unchanged to the bit. ``x_drive_m`` is the
    part of ``x_m`` the driving added (the integrated speed reference, ``x_ref(t) - x_ref(0)``,
    m; 0 without driving): the fuzzy wheel branch, whose antecedents normalize the raw ``x`` over
    +-0.2 m, sees ``x - x_drive_m`` (:func:`balancebot_control.learning.wheel_branch_inputs`).
    """

    x_m: float = 0.0
    theta_rad: float = 0.0
    x_dot_mps: float = 0.0
    x_drive_m: float = 0.0


class Controller(Protocol):
    """Anything that turns observations into a wheel torque command, one sample at a time."""

    name: str

    def reset(self, rng: np.random.Generator | None = None) -> None:
        """Restore the initial (learning) parameters; ``rng`` draws random initial weights."""
        ...

    def compute(self, obs: Observation, ref: Reference) -> float:
        """Return the total wheel torque command, N*m (may adapt internal parameters)."""
        ...


class ControllerError(ValueError):
    """A controller name or option is invalid."""
