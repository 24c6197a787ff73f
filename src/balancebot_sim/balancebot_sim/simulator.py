"""Stepping simulator: plant + actuator + disturbances + noise + sensors at the control period.

CONTRACT used by the episode runner (balancebot_tuner), the plant node and the simulated serial
board (balancebot_bridge). Timeline: ``reset()`` returns sample 0 at t = 0; the controller answers
with u_0; ``step(u_0)`` integrates over [0, Ts) with u_0 held (ZOH) and returns sample 1 at t = Ts.
All randomness comes from ``numpy.random.default_rng(scenario.seed)`` (or an injected generator),
drawn in a fixed order per step, so the same scenario and seed give the same trajectory.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from balancebot_sim.scenario import Scenario


@dataclass(frozen=True)
class SensorSample:
    """What the robot's sensors report at time ``t_s`` (SI units, REP-103 body axes).

    accel_mps2 : MPU6050 accelerometer (x fwd, y left, z up in the body frame), specific force.
    gyro_radps : MPU6050 gyro (pitch rate is index 1, about +y), bias and noise included.
    accel_raw, gyro_raw : the same as int16 counts at the configured full-scale ranges.
    wheel_angle_rad : encoder angles (left, right) of the wheels RELATIVE TO THE BODY, quantized.
    wheel_velocity_rad_s : encoder-derived velocities (finite difference over Ts).
    encoder_counts : raw encoder counts (left, right).
    """

    t_s: float
    accel_mps2: NDArray[np.float64]
    gyro_radps: NDArray[np.float64]
    accel_raw: NDArray[np.int16]
    gyro_raw: NDArray[np.int16]
    wheel_angle_rad: NDArray[np.float64]
    wheel_velocity_rad_s: NDArray[np.float64]
    encoder_counts: NDArray[np.int64]


class Simulator:
    """Advance the true plant one control period at a time (see module docstring)."""

    def __init__(self, scenario: Scenario, rng: np.random.Generator | None = None) -> None:
        raise NotImplementedError  # implemented by the sim core work (issue 2)

    # Attributes after reset(): scenario, t_s (float), k (int), state (4,) true state,
    # applied_torque_nm (last torque actually applied after the actuator model),
    # fallen (bool), fall_time_s (float | None), done (bool: k >= scenario.steps or fallen).

    def reset(self, scenario: Scenario | None = None,
              rng: np.random.Generator | None = None) -> SensorSample:
        """Restart from the scenario's initial state; returns sample 0."""
        raise NotImplementedError

    def step(self, torque_cmd_nm: float) -> SensorSample:
        """Apply the command for one period (actuator model, disturbances, noise); next sample."""
        raise NotImplementedError
