"""Episode runner: plant + sensors + estimator + controller at Ts -> :class:`Trajectory` (no ROS).

Timeline (docs/architecture.md): ``Simulator.reset()`` gives sample 0 at t = 0; the estimator turns
sample k into an Observation, the controller answers u_k, ``Simulator.step(u_k)`` holds u_k over
``[t_k, t_k + Ts)`` and returns sample k + 1. Row k of every array is sample k: true state and
estimate at t_k and the command u_k issued at t_k (with the torque the actuator applied over the
period). A full episode has N = ``scenario.steps`` rows; ``final_state`` is the true state after
the last period. If the plant falls (|theta| > fall_limit) at sample k the episode stops there:
row k holds the fall sample (state, estimate) with zero torques and a NaN compute time, since no
command was issued for it (N = k + 1).

Randomness (deterministic for a given seed): ``seed`` (default ``scenario.seed``) seeds the
plant/sensor generator ``numpy.random.default_rng(seed)`` - exactly what ``Simulator`` would use
for a scenario with that seed - and the controller's generator (``controller.reset(rng)``, e.g.
random initial fuzzy weights) is ``default_rng(SeedSequence(seed).spawn(1)[0])``, an independent
stream. The same seed therefore gives the same trajectory, and the plant noise does not change
when a controller draws more or fewer random numbers.

Design model vs true plant: ``scenario`` is the DESIGN scenario the robot's software knows (the
controller is built from it, the estimator uses its wheel radius, sample time and initial x, the
set points are its ``x_ref_m``/``theta_ref_deg``); ``plant_scenario`` (default: the same) is the
TRUE plant, actuator, sensors, noise and disturbances that are simulated, and the trajectory's
``scenario``. A mismatch study changes only ``plant_scenario`` (``evaluate --mismatch``).

``controller_time_us`` is the wall-clock time of ``controller.compute`` alone (perf_counter_ns),
the figure compared with the paper's Table 3 computation time; the runner's own overhead per step
is measured by bench/ (see docs/metrics.md).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from balancebot_control.estimation import StateEstimator
from balancebot_control.interfaces import Controller, Reference
from balancebot_control.registry import make_controller
from balancebot_sim.simulator import Simulator
from numpy.typing import NDArray

MEASUREMENT_KEYS = ('accel_mps2', 'gyro_radps', 'wheel_angle_rad', 'wheel_velocity_rad_s')


class EpisodeError(ValueError):
    """Invalid runner input (controller, seed, options); the message names it."""


@dataclass
class Trajectory:
    """Everything recorded in one episode (SI units; row k = sample k at ``t_s[k]``).

    scenario : the Scenario simulated, i.e. the true plant (with ``seed`` set to the seed used).
    controller_name, seed : what ran.
    t_s : (N,) sample times, s.
    state : (N, 4) true state [x, x_dot, theta, theta_dot].
    estimate : (N, 4) the estimator's Observation as an array.
    torque_cmd_nm : (N,) controller command (before the actuator).
    torque_applied_nm : (N,) torque the actuator applied over [t_k, t_k + Ts).
    fallen, fall_time_s : fall flag and time (None if it did not fall).
    controller_time_us : (N,) compute time of ``controller.compute``, microseconds.
    telemetry : name -> (N,) values of ``controller.telemetry()`` after each compute.
    measurements : accel_mps2 (N, 3), gyro_radps (N, 3), wheel_angle_rad (N, 2),
        wheel_velocity_rad_s (N, 2): the sensor samples.
    final_state : (4,) true state after the last period (the fall state if it fell).
    gyro_bias_est_radps : (N,) the estimator's gyro bias estimate.
    design_scenario : the scenario the controller and estimator were built from (module doc);
        the same as ``scenario`` without a mismatch.
    """

    scenario: Any
    controller_name: str
    seed: int
    t_s: NDArray[np.float64]
    state: NDArray[np.float64]
    estimate: NDArray[np.float64]
    torque_cmd_nm: NDArray[np.float64]
    torque_applied_nm: NDArray[np.float64]
    fallen: bool
    fall_time_s: float | None
    controller_time_us: NDArray[np.float64]
    telemetry: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    measurements: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    final_state: NDArray[np.float64] = field(default_factory=lambda: np.zeros(4))
    gyro_bias_est_radps: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    design_scenario: Any = None

    def __len__(self) -> int:
        """Number of rows N."""
        return int(self.t_s.shape[0])


def controller_rng(seed: int) -> np.random.Generator:
    """The controller's generator for episode ``seed`` (independent of the plant's stream)."""
    return np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])


def _check_seed(seed: Any) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        msg = f'episode seed must be an integer >= 0, got {seed!r}'
        raise EpisodeError(msg)
    return int(seed)


def with_seed(scenario: Any, seed: int) -> Any:
    """``scenario`` with ``seed`` (the same object when it already has it)."""
    return scenario if seed == scenario.seed else dataclasses.replace(scenario, seed=seed)


def run_episode(scenario: Any, controller: Controller | str, seed: int | None = None,
                controller_options: dict[str, Any] | None = None,
                estimator_options: dict[str, Any] | None = None, *,
                plant_scenario: Any | None = None) -> Trajectory:
    """Run one closed-loop episode and record it (module doc).

    ``controller`` is a Controller object or a registry name (built for ``scenario`` with
    ``controller_options``); ``seed`` None uses ``scenario.seed``; ``estimator_options`` go to
    :class:`~balancebot_control.estimation.StateEstimator`; ``plant_scenario`` is the true
    plant simulated (None: ``scenario`` itself; module doc, "Design model vs true plant").
    """
    seed = _check_seed(scenario.seed if seed is None else seed)
    scenario = with_seed(scenario, seed)
    plant = scenario if plant_scenario is None else with_seed(plant_scenario, seed)
    if isinstance(controller, str):
        ctrl: Controller = make_controller(controller, scenario, **(controller_options or {}))
    else:
        if controller_options:
            msg = ('episode controller_options apply only to a controller given by name, got '
                   f'options {sorted(controller_options)} with a {type(controller).__name__}')
            raise EpisodeError(msg)
        ctrl = controller
    ctrl.reset(controller_rng(seed))
    estimator = StateEstimator(scenario, **(estimator_options or {}))
    sim = Simulator(plant, rng=np.random.default_rng(seed))
    sample = sim.sample

    steps = plant.steps
    n_max = steps + 1
    t = np.zeros(n_max)
    state = np.zeros((n_max, 4))
    est = np.zeros((n_max, 4))
    u_cmd = np.zeros(n_max)
    u_app = np.zeros(n_max)
    dt_us = np.full(n_max, math.nan)
    bias = np.zeros(n_max)
    meas = {'accel_mps2': np.zeros((n_max, 3)), 'gyro_radps': np.zeros((n_max, 3)),
            'wheel_angle_rad': np.zeros((n_max, 2)), 'wheel_velocity_rad_s': np.zeros((n_max, 2))}
    accel_m, gyro_m = meas['accel_mps2'], meas['gyro_radps']
    wa_m, wv_m = meas['wheel_angle_rad'], meas['wheel_velocity_rad_s']
    telemetry_fn = getattr(ctrl, 'telemetry', None)
    tel: dict[str, NDArray[np.float64]] = {}
    ref = Reference(x_m=scenario.x_ref_m, theta_rad=math.radians(scenario.theta_ref_deg))
    clock = time.perf_counter_ns
    estimate = estimator.update
    compute = ctrl.compute

    n = 0
    fallen = sim.fallen
    u_prev: float | None = None
    while True:
        obs = estimate(sample, u_prev)
        t[n] = sample.t_s
        state[n] = sim.state
        est[n] = (obs.x_m, obs.x_dot_mps, obs.theta_rad, obs.theta_dot_radps)
        bias[n] = estimator.gyro_bias_radps
        accel_m[n] = sample.accel_mps2
        gyro_m[n] = sample.gyro_radps
        wa_m[n] = sample.wheel_angle_rad
        wv_m[n] = sample.wheel_velocity_rad_s
        if fallen or n >= steps:
            break
        t0 = clock()
        u = compute(obs, ref)
        dt_us[n] = (clock() - t0) * 1e-3
        if telemetry_fn is not None:
            for key, value in telemetry_fn().items():
                arr = tel.get(key)
                if arr is None:
                    arr = tel[key] = np.full(n_max, math.nan)
                arr[n] = value
        u = float(u)
        if not math.isfinite(u):
            msg = f'controller {ctrl.name!r} returned a non-finite torque {u!r} at t={t[n]:.3f} s'
            raise EpisodeError(msg)
        u_cmd[n] = u
        u_prev = u
        sample = sim.step(u)
        u_app[n] = sim.applied_torque_nm
        n += 1
        fallen = sim.fallen

    final_state = sim.state
    # A full episode keeps the N = steps command rows (the extra last sample is final_state);
    # a fall keeps the fall sample as its last row.
    rows = n + 1 if fallen else n
    telemetry = {key: arr[:rows].copy() for key, arr in tel.items()}
    return Trajectory(
        scenario=plant, controller_name=str(getattr(ctrl, 'name', type(ctrl).__name__)),
        seed=seed, t_s=t[:rows].copy(), state=state[:rows].copy(), estimate=est[:rows].copy(),
        torque_cmd_nm=u_cmd[:rows].copy(), torque_applied_nm=u_app[:rows].copy(),
        fallen=bool(fallen), fall_time_s=sim.fall_time_s if fallen else None,
        controller_time_us=dt_us[:rows].copy(), telemetry=telemetry,
        measurements={k: v[:rows].copy() for k, v in meas.items()},
        final_state=final_state, gyro_bias_est_radps=bias[:rows].copy(),
        design_scenario=scenario)
