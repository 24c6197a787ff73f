"""Actuator: commanded wheel torque -> torque actually applied (both wheels together).

Two models, selected by :attr:`ActuatorParams.motor_model` (defaults and sources: docs/model.md,
"Actuator"):

* ideal (default): saturation at ``torque_limit_nm`` then a dead zone,
* DC motor: the firmware maps the torque command linearly to a PWM duty (full duty = stall torque
  at the voltage left by the L298N, no back-EMF compensation); the L298N, wired the usual Arduino
  way (IN1/IN2 = direction, ENA = PWM, fast decay), applies ``+-(V_supply - V_drop)`` during the
  on-time and lets the motor coast during the off-time, so each motor gives on average
  ``|duty| k (sign(duty) V_eff - k w_rel) / R`` with ``w_rel`` the wheel speed relative to the
  body; the sum is saturated (driver current limit) and passed through the dead zone.

Pure functions of their inputs; no state, no randomness.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from balancebot_sim.scenario import ActuatorParams

N_MOTORS = 2


class ActuatorError(ValueError):
    """Invalid actuator input (non-finite command or wheel speed)."""


@dataclass(frozen=True)
class MotorConstants:
    """Per-motor constants derived from the stall/no-load ratings (output shaft, gearbox lumped).

    k_nm_per_a : torque constant = back-EMF constant k, N*m/A = V*s/rad (k = V_rated / w0).
    resistance_ohm : armature resistance R = k V_rated / T_stall, ohm.
    effective_voltage_v : voltage at full duty, V_supply - V_drop, V.
    full_duty_torque_nm : stall torque of BOTH motors at full duty, N*m.
    """

    k_nm_per_a: float
    resistance_ohm: float
    effective_voltage_v: float
    full_duty_torque_nm: float


def motor_constants(params: ActuatorParams) -> MotorConstants:
    """Derive k, R and the full-duty stall torque from the ratings in ``params``."""
    k = params.rated_voltage_v / params.no_load_speed_radps
    resistance = k * params.rated_voltage_v / params.stall_torque_nm
    v_eff = params.supply_voltage_v - params.driver_drop_v
    return MotorConstants(k, resistance, v_eff, N_MOTORS * k * v_eff / resistance)


def dead_zone(torque_nm: float, dead_zone_nm: float) -> float:
    """Shifted dead zone: 0 inside ``[-dz, dz]``, ``sign(tau) (|tau| - dz)`` outside, N*m."""
    if torque_nm > dead_zone_nm:
        return torque_nm - dead_zone_nm
    if torque_nm < -dead_zone_nm:
        return torque_nm + dead_zone_nm
    return 0.0


def torque_to_duty(cmd_nm: float, params: ActuatorParams,
                   constants: MotorConstants | None = None) -> float:
    """Firmware map torque command -> PWM duty in [-1, 1] (quantized to ``pwm_levels``)."""
    c = constants or motor_constants(params)
    duty = max(-1.0, min(1.0, cmd_nm / c.full_duty_torque_nm))
    if params.pwm_levels > 0:
        duty = round(duty * params.pwm_levels) / params.pwm_levels
    return duty


def motor_torque(duty: float, wheel_rel_speed_radps: float, params: ActuatorParams,
                 constants: MotorConstants | None = None) -> float:
    """Total torque of the two motors for a PWM duty and the wheel speed relative to the body.

    ``N |duty| k (sign(duty) (V_supply - V_drop) - k w_rel) / R``, N*m: current flows during the
    on-time only (fast decay, coasting when off; inductance neglected), so a zero duty gives
    zero torque and back-EMF braking scales with the duty.
    """
    c = constants or motor_constants(params)
    if duty == 0.0:
        return 0.0
    voltage = math.copysign(c.effective_voltage_v, duty)
    current = (voltage - c.k_nm_per_a * wheel_rel_speed_radps) / c.resistance_ohm
    return N_MOTORS * abs(duty) * c.k_nm_per_a * current


class Actuator:
    """Callable actuator model bound to one :class:`ActuatorParams` (constants precomputed)."""

    def __init__(self, params: ActuatorParams) -> None:
        self.params = params
        self.constants = motor_constants(params)

    def applied_torque(self, cmd_nm: float, wheel_rel_speed_radps: float = 0.0) -> float:
        """Torque applied to the wheels (both), N*m, for command ``cmd_nm`` (N*m).

        ``wheel_rel_speed_radps`` = ``x_dot / r - theta_dot`` (only used by the motor model).
        A NaN/inf command raises :class:`ActuatorError`.
        """
        cmd = float(cmd_nm)
        w_rel = float(wheel_rel_speed_radps)
        if not (math.isfinite(cmd) and math.isfinite(w_rel)):
            msg = (f'actuator input must be finite, got cmd_nm={cmd_nm!r}, '
                   f'wheel_rel_speed_radps={wheel_rel_speed_radps!r}')
            raise ActuatorError(msg)
        p = self.params
        if p.motor_model:
            duty = torque_to_duty(cmd, p, self.constants)
            tau = motor_torque(duty, w_rel, p, self.constants)
        else:
            tau = cmd
        tau = max(-p.torque_limit_nm, min(p.torque_limit_nm, tau))
        return dead_zone(tau, p.dead_zone_nm)

    __call__ = applied_torque


def applied_torque(cmd_nm: float, wheel_rel_speed_radps: float,
                   params: ActuatorParams) -> float:
    """Functional form of :meth:`Actuator.applied_torque`, N*m."""
    return Actuator(params).applied_torque(cmd_nm, wheel_rel_speed_radps)
