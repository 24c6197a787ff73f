r"""Wheel position and speed without encoders: the x-momentum driven by the commanded torque.

The paper's prototype has an MPU6050 and no wheel encoders. Its controllers still need ``x`` and
``x_dot``; this module estimates them from the tilt estimate (theta, theta_dot from the IMU) and
the commanded wheel torque, with the plant and actuator models of the scenario. No ROS, no numpy
(pure floats; the batched mirror is :mod:`balancebot_control.batch_estimation`).

Why the momentum: the translational equation of the model (balancebot_sim.dynamics) is

.. math::
    a\ddot x + b\cos\theta\,\ddot\theta - b\sin\theta\,\dot\theta^2 = u/r - D_x\dot x + F

and its left side is exactly :math:`\frac{d}{dt}(a\dot x + b\cos\theta\,\dot\theta)`. So the
generalized momentum :math:`p = a\dot x + b\cos\theta\,\dot\theta` changes only through the
wheel torque, the rolling damping and horizontal forces on the body:
:math:`\dot p = u/r - D_x\dot x + F`. The estimator integrates it with the applied torque that
the actuator model gives for the command (saturation, dead zone, DC motor with back-EMF at the
estimated wheel speed, command delay), ``F`` unknown and taken as 0, and reads the speed back
with the measured tilt (no differentiated gyro):

.. math::
    p_{k+1} = p_k + \Delta t\,(\tau(u_k, \hat w_k)/r - D_x\hat{\dot x}_k), \qquad
    \hat{\dot x}_{k+1} = (p_{k+1} - b\cos\hat\theta_{k+1}\,\hat{\dot\theta}_{k+1}) / a, \qquad
    \hat x_{k+1} = \hat x_k + \tfrac{\Delta t}{2}(\hat{\dot x}_k + \hat{\dot x}_{k+1})

with :math:`\hat w_k = \hat{\dot x}_k / r - \hat{\dot\theta}_k` the wheel speed relative to the
body and :math:`p_0 = a\dot x_0 + b\cos\hat\theta_0\hat{\dot\theta}_0` from the scenario's
initial speed (the robot is released at rest). A body torque (the paper's impulse) does not
enter :math:`\dot p`, so it causes no estimate error; anything that pushes the robot along x
(process noise on x, fans, a slope, model error in the torque) is not observable without a
wheel or ground reference and makes ``x_dot`` drift as a random walk and ``x`` as its integral
(docs/encoderless.md has the measured drift).

The estimate is handed on as virtual encoder readings (:meth:`WheelMomentumEstimator.
wheel_readings`: the wheel angle and rate relative to the body, ``x / r - theta`` and
``x_dot / r - theta_dot``), read back by the same tilt-corrected odometry as real encoders
(``x = r (phi + theta)``), in the episode runner and in the ROS graph alike, so both see the
same floats.
"""

from __future__ import annotations

import math
from typing import Any


class WheelEstimatorError(ValueError):
    """Invalid estimator input (non-finite tilt or torque); the message names the value."""


class WheelMomentumEstimator:
    """``(x, x_dot)`` from theta, theta_dot and the commanded torque (module doc).

    Parameters
    ----------
    plant : balancebot_sim PlantParams (masses, radius, damping).
    actuator : balancebot_sim ActuatorParams (the applied-torque model and command delay).
    sample_time_s : nominal period, used when a stamp does not advance, s.
    x0_m, x_dot0_mps : position and speed at the first sample (the scenario's initial state).

    """

    def __init__(self, plant: Any, actuator: Any, sample_time_s: float, x0_m: float = 0.0,
                 x_dot0_mps: float = 0.0) -> None:
        from balancebot_sim.actuator import Actuator

        self.plant = plant
        self.actuator = Actuator(actuator)
        self.delay_steps = int(actuator.command_delay_steps)
        self.sample_time_s = float(sample_time_s)
        self.x0_m = float(x0_m)
        self.x_dot0_mps = float(x_dot0_mps)
        self.a = float(plant.translating_mass)
        self.b = float(plant.coupling)
        self.r = float(plant.wheel_radius_m)
        self.damping = float(plant.damping_x_nspm)
        self.reset()

    def reset(self) -> None:
        """Forget everything: the next :meth:`update` is the first sample."""
        self._started = False
        self._last_t = 0.0
        self._pending = [0.0] * self.delay_steps
        self.x_m = self.x0_m
        self.x_dot_mps = self.x_dot0_mps
        self.momentum = 0.0
        self.theta_rad = 0.0
        self.theta_dot_radps = 0.0
        self.applied_torque_nm = 0.0

    @property
    def wheel_rel_speed_radps(self) -> float:
        """Estimated wheel speed relative to the body ``x_dot / r - theta_dot``, rad/s."""
        return self.x_dot_mps / self.r - self.theta_dot_radps

    def wheel_readings(self) -> tuple[float, float]:
        """Virtual encoder readings of the estimate at the last sample (module doc).

        ``(x / r - theta rad, x_dot / r - theta_dot rad/s)``: the wheel angle and rate relative
        to the body.
        """
        return (self.x_m / self.r - self.theta_rad,
                self.x_dot_mps / self.r - self.theta_dot_radps)

    def update(self, t_s: float, theta_rad: float, theta_dot_radps: float,
               torque_cmd_nm: float | None) -> tuple[float, float]:
        """One sample -> ``(x m, x_dot m/s)``.

        ``torque_cmd_nm``: the command issued over the period that ended at this sample (None:
        nothing commanded yet, 0). Raises :class:`WheelEstimatorError` (state untouched) on
        non-finite input.
        """
        t = float(t_s)
        theta = float(theta_rad)
        theta_dot = float(theta_dot_radps)
        cmd = 0.0 if torque_cmd_nm is None else float(torque_cmd_nm)
        if not (math.isfinite(t) and math.isfinite(theta) and math.isfinite(theta_dot)
                and math.isfinite(cmd)):
            msg = (f'wheel estimator input is not finite: t_s={t_s!r}, theta={theta_rad!r}, '
                   f'theta_dot={theta_dot_radps!r}, torque={torque_cmd_nm!r}')
            raise WheelEstimatorError(msg)
        if not self._started:
            self._started = True
            self._last_t = t
            self.theta_rad = theta
            self.theta_dot_radps = theta_dot
            self.momentum = self.a * self.x_dot_mps + self.b * math.cos(theta) * theta_dot
            return self.x_m, self.x_dot_mps
        dt = t - self._last_t
        if not dt > 0.0:
            dt = self.sample_time_s
        self._last_t = t
        if self._pending:
            self._pending.append(cmd)
            cmd = self._pending.pop(0)
        v = self.x_dot_mps
        tau = self.actuator.applied_torque(cmd, v / self.r - self.theta_dot_radps)
        self.applied_torque_nm = tau
        self.momentum += dt * (tau / self.r - self.damping * v)
        v_new = (self.momentum - self.b * math.cos(theta) * theta_dot) / self.a
        self.x_m += 0.5 * dt * (v + v_new)
        self.x_dot_mps = v_new
        self.theta_rad = theta
        self.theta_dot_radps = theta_dot
        return self.x_m, self.x_dot_mps


def from_scenario(scenario: Any) -> WheelMomentumEstimator:
    """The estimator for a balancebot_sim Scenario (its plant, actuator, period, initial x)."""
    init = scenario.initial_state
    return WheelMomentumEstimator(scenario.plant, scenario.actuator, scenario.sample_time_s,
                                  init.x_m, init.x_dot_mps)
