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

Driving (issue #13; docs/metrics.md, "Driving"): when the DESIGN scenario has a ``drive``
profile, the runner plays it as the cmd_vel. At sample k it reads the command in force at t_k
(``scenario.drive_command_at``), shapes it (:class:`~balancebot_control.drive.VelocityShaper`,
reset at ``x_ref_m``; sample 0 uses the reset reference, sample k >= 1 the reference advanced by
``Ts`` toward the command at t_k), passes ``Reference(x_ref, theta_ref, x_dot_ref,
x_drive = x_ref - x_ref_m)`` to the controller, runs the
:class:`~balancebot_control.drive.YawRateController` on the measured yaw rate (encoders:
:func:`~balancebot_control.drive.yaw_rate_from_wheels` on the sampled wheel speeds; the gyro's z
when ``sensors.encoders`` is false; the PI's own limit is the design scenario's torque limit),
clamps ``dtau`` to the headroom the total torque leaves under that limit
(:func:`~balancebot_control.drive.limit_yaw_torque`, as the ROS fusion node does) and calls
``Simulator.step(u, dtau)``. Without a profile nothing of this runs: the trajectory is the planar
one, bit for bit.

``controller_time_us`` is the wall-clock time of ``controller.compute`` alone (perf_counter_ns),
the figure compared with the paper's Table 3 computation time; the runner's own overhead per step
is measured by bench/ (see docs/metrics.md).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from balancebot_control.drive import (
    DriveLimits,
    VelocityShaper,
    YawRateController,
    limit_yaw_torque,
    yaw_rate_from_wheels,
)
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
    drive_cmd : (N, 2) the raw drive profile at t_k: speed (m/s), yaw rate (rad/s).
    drive_ref : (N, 3) the shaped reference used at t_k: x_ref (m), speed (m/s), yaw rate (rad/s).
    yaw_rad, yaw_rate_radps : (N,) true yaw and yaw rate (rad, rad/s; + = left).
    yaw_rate_meas_radps : (N,) the yaw rate the yaw loop measured (encoders or gyro z), rad/s.
    yaw_torque_cmd_nm, yaw_torque_applied_nm : (N,) differential torque ``tau_R - tau_L``
        commanded / applied over [t_k, t_k + Ts), N*m.
    position_xy_m : (N, 2) true world position of the axle midpoint (start frame), m.
    The drive arrays are empty (size 0) for a scenario without a drive profile.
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
    drive_cmd: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))
    drive_ref: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    yaw_rad: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    yaw_rate_radps: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    yaw_rate_meas_radps: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    yaw_torque_cmd_nm: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    yaw_torque_applied_nm: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    position_xy_m: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))

    @property
    def drives(self) -> bool:
        """True when the episode played a drive profile (the drive arrays are filled)."""
        return self.drive_ref.shape[0] > 0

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


#: ``run_episode(drive_options=...)`` keys: ``limits`` (a DriveLimits), the yaw PI gains.
DRIVE_OPTIONS = ('limits', 'kp_nms_per_rad', 'ki_nm_per_rad')


def scenario_drives(scenario: Any) -> bool:
    """True when ``scenario`` has a non-empty ``drive`` profile (the runner then drives)."""
    return bool(getattr(scenario, 'drive', ()))


class _Driver:
    """The runner's drive side: profile -> shaped reference, measured yaw rate -> dtau."""

    def __init__(self, scenario: Any, theta_ref_rad: float,
                 options: Mapping[str, Any] | None = None) -> None:
        opts = dict(options or {})
        unknown = sorted(set(opts) - set(DRIVE_OPTIONS))
        if unknown:
            msg = f'episode drive_options {unknown} unknown; known: {", ".join(DRIVE_OPTIONS)}'
            raise EpisodeError(msg)
        self.scenario = scenario
        self.ts = float(scenario.sample_time_s)
        self.x_ref0 = float(scenario.x_ref_m)
        self.theta_ref = theta_ref_rad
        limits = opts.get('limits') or DriveLimits()
        self.shaper = VelocityShaper(limits, x_ref0_m=self.x_ref0)
        self.limit = float(scenario.actuator.torque_limit_nm)
        gains = {k: float(opts[k]) for k in ('kp_nms_per_rad', 'ki_nm_per_rad') if k in opts}
        self.yaw = YawRateController(**gains, torque_limit_nm=self.limit)
        plant = scenario.plant
        self.r = float(plant.wheel_radius_m)
        self.d = float(plant.wheel_base_m)
        self.encoders = bool(scenario.sensors.encoders)

    def reference(self, k: int, t_s: float) -> tuple[tuple[float, float], Any]:
        """Raw command at t_s and the shaped reference of sample ``k`` (module doc)."""
        cmd = self.scenario.drive_command_at(t_s)
        ref = self.shaper.reference if k == 0 else self.shaper.update(cmd[0], cmd[1], self.ts)
        return cmd, ref

    def controller_reference(self, ref: Any) -> Reference:
        """The controller's :class:`Reference` for a shaped drive reference."""
        return Reference(x_m=ref.x_m, theta_rad=self.theta_ref, x_dot_mps=ref.x_dot_mps,
                         x_drive_m=ref.x_m - self.x_ref0)

    def measured_yaw_rate(self, sample: Any) -> float:
        """Encoder yaw rate (wheel speeds are (left, right)); gyro z without encoders."""
        if self.encoders:
            left, right = sample.wheel_velocity_rad_s
            return yaw_rate_from_wheels(left, right, self.r, self.d)
        return float(sample.gyro_radps[2])

    def yaw_torque(self, yaw_rate_ref: float, measured: float, total: float) -> float:
        """The yaw loop's ``dtau``, clamped to the headroom the total leaves.

        As the ROS graph does it (drive node: the PI with its own limit; fusion node:
        ``limit_yaw_torque``), so that the graph can reproduce the runner.
        """
        dtau = self.yaw.step(yaw_rate_ref, measured, self.ts)
        return limit_yaw_torque(total, dtau, self.limit)


def run_episode(scenario: Any, controller: Controller | str, seed: int | None = None,
                controller_options: dict[str, Any] | None = None,
                estimator_options: dict[str, Any] | None = None, *,
                plant_scenario: Any | None = None,
                drive_options: Mapping[str, Any] | None = None) -> Trajectory:
    """Run one closed-loop episode and record it (module doc).

    ``controller`` is a Controller object or a registry name (built for ``scenario`` with
    ``controller_options``); ``seed`` None uses ``scenario.seed``; ``estimator_options`` go to
    :class:`~balancebot_control.estimation.StateEstimator`; ``plant_scenario`` is the true
    plant simulated (None: ``scenario`` itself; module doc, "Design model vs true plant");
    ``drive_options`` (:data:`DRIVE_OPTIONS`) replace the drive defaults of a driven episode.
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
    driver = (_Driver(scenario, ref.theta_rad, drive_options) if scenario_drives(scenario)
              else None)
    if driver is not None:
        d_cmd = np.zeros((n_max, 2))
        d_ref = np.zeros((n_max, 3))
        d_yaw = np.zeros((n_max, 5))   # yaw, yaw rate, measured yaw rate, dtau cmd, applied
        d_xy = np.zeros((n_max, 2))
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
        if driver is not None:
            cmd, dref = driver.reference(n, sample.t_s)
            ref = driver.controller_reference(dref)
            d_cmd[n] = cmd
            d_ref[n] = (dref.x_m, dref.x_dot_mps, dref.yaw_rate_radps)
            d_yaw[n, 0] = sim.yaw_rad
            d_yaw[n, 1] = sim.yaw_rate_radps
            d_yaw[n, 2] = driver.measured_yaw_rate(sample)
            d_xy[n] = sim.position_xy_m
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
        if driver is None:
            sample = sim.step(u)
        else:
            dtau = driver.yaw_torque(dref.yaw_rate_radps, d_yaw[n, 2], u)
            d_yaw[n, 3] = dtau
            sample = sim.step(u, dtau)
            d_yaw[n, 4] = sim.applied_yaw_torque_nm
        u_app[n] = sim.applied_torque_nm
        n += 1
        fallen = sim.fallen

    final_state = sim.state
    # A full episode keeps the N = steps command rows (the extra last sample is final_state);
    # a fall keeps the fall sample as its last row.
    rows = n + 1 if fallen else n
    telemetry = {key: arr[:rows].copy() for key, arr in tel.items()}
    drive: dict[str, Any] = {}
    if driver is not None:
        drive = {'drive_cmd': d_cmd[:rows].copy(), 'drive_ref': d_ref[:rows].copy(),
                 'yaw_rad': d_yaw[:rows, 0].copy(), 'yaw_rate_radps': d_yaw[:rows, 1].copy(),
                 'yaw_rate_meas_radps': d_yaw[:rows, 2].copy(),
                 'yaw_torque_cmd_nm': d_yaw[:rows, 3].copy(),
                 'yaw_torque_applied_nm': d_yaw[:rows, 4].copy(),
                 'position_xy_m': d_xy[:rows].copy()}
    return Trajectory(
        scenario=plant, controller_name=str(getattr(ctrl, 'name', type(ctrl).__name__)),
        seed=seed, t_s=t[:rows].copy(), state=state[:rows].copy(), estimate=est[:rows].copy(),
        torque_cmd_nm=u_cmd[:rows].copy(), torque_applied_nm=u_app[:rows].copy(),
        fallen=bool(fallen), fall_time_s=sim.fall_time_s if fallen else None,
        controller_time_us=dt_us[:rows].copy(), telemetry=telemetry,
        measurements={k: v[:rows].copy() for k, v in meas.items()},
        final_state=final_state, gyro_bias_est_radps=bias[:rows].copy(),
        design_scenario=scenario, **drive)
