"""Scenario description: initial state, plant, actuator, noise, disturbances (YAML, validated).

CONTRACT (field names are used by the runner, the plant node, the tuner and the HIL board; keep
them): see the dataclasses below. ``load_scenario(name_or_path, overrides)`` merges a partial
YAML (or dict) over the defaults and rejects unknown keys, wrong types and out-of-range values
with a :class:`ScenarioError` whose message names the offending key (dotted path).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from balancebot_sim.dynamics import PlantParams


class ScenarioError(ValueError):
    """A scenario file or dict is invalid; the message names the key."""


@dataclass(frozen=True)
class InitialState:
    """Initial state in user units (degrees for the tilt)."""

    x_m: float = 0.0
    x_dot_mps: float = 0.0
    theta_deg: float = 8.0
    theta_dot_dps: float = 0.0


@dataclass(frozen=True)
class ActuatorParams:
    """Motor/driver model between the commanded and the applied wheel torque (both wheels)."""

    torque_limit_nm: float = 2.0
    dead_zone_nm: float = 0.0
    motor_model: bool = False  # True: PWM duty -> voltage -> torque with back-EMF (see actuator.py)


@dataclass(frozen=True)
class NoiseParams:
    """Paper Section 4 noise levels; where each is injected is documented in docs/model.md."""

    process_std: float = 0.05
    sensor_std: float = 0.03


@dataclass(frozen=True)
class Disturbance:
    """External load on the body during ``[t_s, t_s + duration_s)``: torque (N*m) and/or force (N)."""

    t_s: float
    duration_s: float
    torque_nm: float = 0.0
    force_n: float = 0.0


@dataclass(frozen=True)
class Scenario:
    """One episode's complete description; same scenario + same seed => same trajectory."""

    name: str = 'case1'
    duration_s: float = 10.0
    sample_time_s: float = 0.01
    initial_state: InitialState = field(default_factory=InitialState)
    plant: PlantParams = field(default_factory=PlantParams)
    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    noise: NoiseParams = field(default_factory=NoiseParams)
    disturbances: tuple[Disturbance, ...] = ()
    seed: int = 0
    fall_limit_deg: float = 45.0
    rk4_substeps: int = 4
    x_ref_m: float = 0.0
    theta_ref_deg: float = 0.0

    @property
    def steps(self) -> int:
        """Number of control periods in the episode."""
        return round(self.duration_s / self.sample_time_s)
