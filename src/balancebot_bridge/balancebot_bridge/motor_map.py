"""Wheel torque <-> signed L298N PWM through a DC gear-motor model with dead-zone compensation.

Model of ONE motor driven by the L298N (IN1/IN2 direction, ENA = PWM, fast decay, coasting in
the off-time; the same average model as balancebot_sim.actuator), output-shaft quantities::

    k = V_rated / w0                  (torque constant = back-EMF constant, N*m/A = V*s/rad)
    R = k V_rated / T_stall           (armature resistance, ohm)
    V_eff = V_supply - V_drop         (voltage at full duty, V)
    tau(d, w) = |d| k (sign(d) V_eff - k w) / R          (N*m; d = duty in [-1, 1])

with ``w`` the wheel speed RELATIVE TO THE BODY (rad/s; what the encoders measure). The motor
does not move below a PWM of ``pwm_dead_zone`` (static friction and the L298N's minimum on-time),
so the effective duty is ``d = sign(pwm) (|pwm| - dz) / (pwm_max - dz)`` above it and 0 below.

* :func:`torques_to_pwm` (host/bridge): total torque of both wheels and the yaw (differential)
  torque (N*m) -> PWM per motor, inverting the model at each wheel's measured speed (back-EMF
  compensation) and adding the dead zone back (dead-zone compensation); rounded to integers and
  saturated at ``pwm_max``. :func:`torque_to_pwm` is the same with no yaw torque.
* :func:`pwm_to_torques` (simulated board): PWM pair -> (total, yaw) torque at each wheel's true
  speed; :func:`pwm_to_torque` the total only.

Per-wheel split (docs/hardware.md): ``tau`` = total (WrenchStamped torque.y), ``dtau`` = yaw torque
``tau_R - tau_L`` (torque.z, + turns left, counter-clockwise seen from above), so
``tau_L = (tau - dtau) / 2`` and ``tau_R = (tau + dtau) / 2``. :func:`wheel_torques` limits
``dtau`` to the headroom the total leaves so that no wheel exceeds half of the limit (the total,
which keeps the robot upright, has priority; with ``dtau = 0`` the split is exactly the old
``tau / 2`` per wheel).

Without back-EMF compensation (``back_emf_compensation = False``, the default) the map is the
linear ``d = tau / tau_stall_eff`` most hobby firmware uses (and balancebot_sim's motor model
assumes). The compensation uses the encoder speed, a finite difference that lags the speed at
the sample by Ts/2; with the quick torque reversals of a balancing loop it over-delivers torque
and destabilised the HIL loop (docs/serial-protocol.md, "Motor map").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from balancebot_control.drive import limit_yaw_torque

N_MOTORS = 2


class MotorMapError(ValueError):
    """A motor parameter or input is invalid; the message names it."""


@dataclass(frozen=True)
class MotorParams:
    """Parameters of the motor map (defaults: the balancebot_sim actuator defaults).

    supply_voltage_v : battery voltage at the L298N, V.
    driver_drop_v : L298N saturation drop, V.
    rated_voltage_v : voltage of the stall/no-load ratings, V.
    stall_torque_nm : stall torque of ONE motor at the rated voltage (output shaft), N*m.
    no_load_speed_radps : no-load speed of ONE motor at the rated voltage, rad/s.
    pwm_max : full-duty PWM value (analogWrite 255).
    pwm_dead_zone : largest PWM that does not move the wheel (measure it: docs/hardware.md).
    back_emf_compensation : invert the back-EMF term with the measured wheel speed.
    """

    supply_voltage_v: float = 12.0
    driver_drop_v: float = 2.0
    rated_voltage_v: float = 12.0
    stall_torque_nm: float = 1.2
    no_load_speed_radps: float = 20.94
    pwm_max: int = 255
    pwm_dead_zone: int = 20
    back_emf_compensation: bool = False

    def __post_init__(self) -> None:
        for name in ('supply_voltage_v', 'rated_voltage_v', 'stall_torque_nm',
                     'no_load_speed_radps'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                msg = f'motor parameter {name} must be finite and > 0, got {value!r}'
                raise MotorMapError(msg)
        if not (math.isfinite(self.driver_drop_v)
                and 0.0 <= self.driver_drop_v < self.supply_voltage_v):
            msg = (f'motor parameter driver_drop_v must be in [0, supply_voltage_v), '
                   f'got {self.driver_drop_v!r}')
            raise MotorMapError(msg)
        if not 1 <= self.pwm_max <= 32767:
            msg = f'motor parameter pwm_max must be in 1..32767, got {self.pwm_max!r}'
            raise MotorMapError(msg)
        if not 0 <= self.pwm_dead_zone < self.pwm_max:
            msg = (f'motor parameter pwm_dead_zone must be in [0, pwm_max), '
                   f'got {self.pwm_dead_zone!r}')
            raise MotorMapError(msg)

    @property
    def k(self) -> float:
        """Torque / back-EMF constant of one motor, N*m/A."""
        return self.rated_voltage_v / self.no_load_speed_radps

    @property
    def resistance_ohm(self) -> float:
        """Armature resistance of one motor, ohm."""
        return self.k * self.rated_voltage_v / self.stall_torque_nm

    @property
    def effective_voltage_v(self) -> float:
        """Motor voltage at full duty, V."""
        return self.supply_voltage_v - self.driver_drop_v

    @property
    def full_duty_torque_nm(self) -> float:
        """Stall torque of BOTH motors at full duty, N*m."""
        return N_MOTORS * self.k * self.effective_voltage_v / self.resistance_ohm


def _finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        msg = f'{name} must be finite, got {value!r}'
        raise MotorMapError(msg)
    return value


def duty_to_torque(duty: float, wheel_speed_radps: float, params: MotorParams) -> float:
    """Torque of ONE motor for an effective duty in [-1, 1] at relative wheel speed w, N*m."""
    if duty == 0.0:
        return 0.0
    k, r = params.k, params.resistance_ohm
    voltage = math.copysign(params.effective_voltage_v, duty)
    return abs(duty) * k * (voltage - k * wheel_speed_radps) / r


def torque_to_duty(torque_nm: float, wheel_speed_radps: float, params: MotorParams) -> float:
    """Duty in [-1, 1] giving ``torque_nm`` on ONE motor at w (inverse of duty_to_torque)."""
    if torque_nm == 0.0:
        return 0.0
    k, r, v = params.k, params.resistance_ohm, params.effective_voltage_v
    emf = k * wheel_speed_radps if params.back_emf_compensation else 0.0
    if torque_nm > 0.0:
        headroom = v - emf  # forward torque needs V_eff above the back-EMF
        duty = 1.0 if headroom <= 0.0 else torque_nm * r / (k * headroom)
        return min(duty, 1.0)
    headroom = v + emf
    duty = 1.0 if headroom <= 0.0 else -torque_nm * r / (k * headroom)
    return -min(duty, 1.0)


def duty_to_pwm(duty: float, params: MotorParams) -> int:
    """Effective duty -> integer PWM with the dead zone added back (0 stays 0)."""
    if duty == 0.0:
        return 0
    span = params.pwm_max - params.pwm_dead_zone
    pwm = params.pwm_dead_zone + abs(duty) * span
    pwm_int = min(params.pwm_max, round(pwm))
    if pwm_int <= params.pwm_dead_zone:  # too small to leave the dead zone after rounding
        return 0
    return int(math.copysign(pwm_int, duty))


def pwm_to_duty(pwm: int, params: MotorParams) -> float:
    """Integer PWM -> effective duty: 0 inside the dead zone, linear beyond it."""
    mag = min(abs(int(pwm)), params.pwm_max)
    if mag <= params.pwm_dead_zone:
        return 0.0
    duty = (mag - params.pwm_dead_zone) / (params.pwm_max - params.pwm_dead_zone)
    return math.copysign(duty, pwm)


def wheel_torques(total_nm: float, yaw_nm: float,
                  torque_limit_nm: float) -> tuple[float, float]:
    """(total, yaw) torque -> (left, right) wheel torque, N*m, each within +-limit / 2.

    The yaw torque is clamped to ``limit - |total|`` (0 when the total alone reaches the limit),
    so ``|tau_L|, |tau_R| <= limit / 2`` whenever ``|total| <= limit``; the total is never
    changed (a total beyond the limit saturates in the motors as before).
    """
    tau = _finite('total_nm', total_nm)
    dtau = _finite('yaw_nm', yaw_nm)
    limit = _finite('torque_limit_nm', torque_limit_nm)
    if limit <= 0.0:
        msg = f'torque_limit_nm must be > 0, got {torque_limit_nm!r}'
        raise MotorMapError(msg)
    dtau = limit_yaw_torque(tau, dtau, limit)   # the controllers' own clamp (drive.py)
    return (tau - dtau) / N_MOTORS, (tau + dtau) / N_MOTORS


def torques_to_pwm(torque_nm: float, yaw_torque_nm: float,
                   wheel_speed_radps: tuple[float, float],
                   params: MotorParams) -> tuple[int, int]:
    """(total, yaw) torque (N*m) at the (left, right) relative wheel speeds -> (left, right) PWM.

    Split by :func:`wheel_torques` with the motors' full-duty stall torque as the limit.
    """
    per_wheel = wheel_torques(_finite('torque_nm', torque_nm),
                              _finite('yaw_torque_nm', yaw_torque_nm),
                              params.full_duty_torque_nm)
    return tuple(duty_to_pwm(torque_to_duty(tau, _finite('wheel_speed_radps', w), params),
                             params)
                 for tau, w in zip(per_wheel, wheel_speed_radps,
                                   strict=True))  # type: ignore[return-value]


def torque_to_pwm(torque_nm: float, wheel_speed_radps: tuple[float, float],
                  params: MotorParams) -> tuple[int, int]:
    """Total torque of both wheels (N*m, + forward) -> (left, right) PWM, split equally."""
    return torques_to_pwm(torque_nm, 0.0, wheel_speed_radps, params)


def pwm_to_torque(pwm: tuple[int, int], wheel_speed_radps: tuple[float, float],
                  params: MotorParams, back_emf: bool = True) -> float:
    """(left, right) PWM at the wheels' relative speeds -> total torque of both wheels, N*m.

    ``back_emf=False`` models ideal motors (torque = duty * stall torque at V_eff, no speed
    dependence): the inverse of the linear map, used when the plant's actuator is ideal.
    """
    return sum(pwm_to_wheel_torques(pwm, wheel_speed_radps, params, back_emf))


def pwm_to_wheel_torques(pwm: tuple[int, int], wheel_speed_radps: tuple[float, float],
                         params: MotorParams, back_emf: bool = True) -> tuple[float, float]:
    """(left, right) PWM at each wheel's relative speed -> (left, right) motor torque, N*m."""
    left, right = (duty_to_torque(pwm_to_duty(p, params),
                                  _finite('wheel_speed_radps', w) if back_emf else 0.0, params)
                   for p, w in zip(pwm, wheel_speed_radps, strict=True))
    return left, right


def pwm_to_torques(pwm: tuple[int, int], wheel_speed_radps: tuple[float, float],
                   params: MotorParams, back_emf: bool = True) -> tuple[float, float]:
    """(left, right) PWM at each wheel's relative speed -> (total, yaw) torque, N*m.

    ``total = tau_L + tau_R`` (what :func:`pwm_to_torque` returns), ``yaw = tau_R - tau_L``.
    """
    left, right = pwm_to_wheel_torques(pwm, wheel_speed_radps, params, back_emf)
    return sum((left, right)), right - left   # the total summed exactly as pwm_to_torque
