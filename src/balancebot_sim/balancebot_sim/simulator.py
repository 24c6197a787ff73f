"""Stepping simulator: plant + actuator + disturbances + noise + sensors at the control period.

CONTRACT used by the episode runner (balancebot_tuner), the plant node and the simulated serial
board (balancebot_bridge). Timeline: ``reset()`` returns sample 0 at t = 0; the controller answers
with u_0; ``step(u_0)`` integrates over [0, Ts) with u_0 held (ZOH) and returns sample 1 at t = Ts.
All randomness comes from ``numpy.random.default_rng(scenario.seed)`` (or an injected generator),
drawn in a fixed order, so the same scenario and seed give the same trajectory:

* reset: gyro bias (3 normals, only when ``sensors.gyro_bias_dps`` is None), initial fan gusts
  (one per gusty fan), sample-0 sensor noise (6);
* every step, ONE ``standard_normal(2 + n_gust + 6)`` call: process noise on x and theta, gust
  updates, sensor noise (gyro x y z, accel x y z).

Inside one period ``[t_k, t_k + Ts)`` the applied torque (actuator model evaluated at t_k with the
wheel speed relative to the body at t_k), the disturbance load (averaged over the period) and the
process noise (a white generalized acceleration held over the period, converted to a body force
and torque through the mass matrix at t_k) are all held constant and integrated with
``scenario.rk4_substeps`` RK4 sub-steps. Sensor noise is added at sampling (docs/model.md).

Yaw (issue #13; docs/model.md, "Yaw"): ``step(tau, dtau)`` also takes the differential torque
``dtau = tau_R - tau_L`` (per wheel ``tau_R = (tau + dtau) / 2``, ``tau_L = (tau - dtau) / 2``;
positive dtau turns left). Each wheel is half of the actuator pair at its own speed relative to
the body, ``tau_w = A(2 tau_w_cmd, w_w) / 2`` with ``w_R,L = x_dot / r - theta_dot +- psi_dot D /
(2 r)``; the sagittal model gets ``tau_R + tau_L``, the yaw ``I psi_dd = D/(2r) (tau_R - tau_L) -
D_psi psi_dot`` (integrated exactly over the period). The world position of the axle midpoint
advances by the period's sagittal displacement along the heading at mid-period. The yaw draws no
random numbers and, until the first non-zero ``dtau``, none of its code runs: every planar
trajectory is bit-identical to the model without yaw.
"""

from __future__ import annotations

import math

import numpy as np

from balancebot_sim.actuator import Actuator
from balancebot_sim.disturbances import Disturbances
from balancebot_sim.dynamics import accelerations, rk4_step, yaw_acceleration, yaw_propagate
from balancebot_sim.scenario import Scenario
from balancebot_sim.sensors import N_SAMPLE_NORMALS, SensorModel, SensorSample

__all__ = ['SensorSample', 'Simulator', 'SimulatorError']

N_PROCESS_NORMALS = 2


class SimulatorError(ValueError):
    """Invalid use of the simulator (e.g. a non-finite command)."""


class Simulator:
    """Advance the true plant one control period at a time (see module docstring).

    Attributes (valid after construction, which performs the first :meth:`reset`):
    scenario, t_s (float, s), k (int, periods done), state ((4,) true state), applied_torque_nm
    (last torque actually applied after the actuator model, N*m), body_torque_nm / body_force_n
    (disturbance load of the last period, N*m / N), fallen (bool), fall_time_s (float | None),
    done (bool: k >= scenario.steps or fallen; advisory, :meth:`step` keeps integrating),
    sample (last SensorSample), yaw_rad / yaw_rate_radps (true yaw and its rate, rad, rad/s,
    positive = left), applied_yaw_torque_nm (last applied ``tau_R - tau_L``, N*m),
    position_xy_m (axle midpoint in the start frame).
    """

    def __init__(self, scenario: Scenario, rng: np.random.Generator | None = None) -> None:
        self._fresh = False
        self.reset(scenario, rng)
        self._fresh = True

    def reset(self, scenario: Scenario | None = None,
              rng: np.random.Generator | None = None) -> SensorSample:
        """Restart from the scenario's initial state; returns sample 0.

        Without ``rng`` the generator is ``default_rng(scenario.seed)``, so ``reset()`` always
        replays the same episode; the generator given to the constructor is used by the first
        episode (a ``reset()`` right after construction returns that episode's sample 0).
        """
        if self._fresh and scenario is None and rng is None:
            self._fresh = False
            return self.sample
        self._fresh = False
        if scenario is not None:
            self.scenario = scenario
        sc = self.scenario
        self.rng = rng if rng is not None else np.random.default_rng(sc.seed)
        self._plant = sc.plant
        self._ts = sc.sample_time_s
        self._actuator = Actuator(sc.actuator)
        self._dist = Disturbances(sc.disturbances, sc.sample_time_s)
        self._sensors = SensorModel(sc.sensors, sc.noise, sc.plant, sc.sample_time_s)
        self._n_gust = self._dist.n_step_normals
        self._n_step = N_PROCESS_NORMALS + self._n_gust + N_SAMPLE_NORMALS
        self._proc_acc_std = sc.noise.process_std / math.sqrt(sc.sample_time_s)
        self._fall_limit = math.radians(sc.fall_limit_deg)
        self._steps = sc.steps
        # Commands issued but not applied yet (actuator.command_delay_steps), oldest first.
        # Each entry is (total, differential) torque.
        self._pending = [(0.0, 0.0)] * sc.actuator.command_delay_steps

        n_bias = self._sensors.n_reset_normals
        z = self.rng.standard_normal(n_bias + self._n_gust + N_SAMPLE_NORMALS).tolist()
        self._sensors.reset(z[:n_bias])
        self._dist.reset(z[n_bias:n_bias + self._n_gust])
        init = sc.initial_state
        self._s = (init.x_m, init.x_dot_mps, math.radians(init.theta_deg),
                   math.radians(init.theta_dot_dps))
        self.k = 0
        self.t_s = 0.0
        self.applied_torque_nm = 0.0
        self.applied_yaw_torque_nm = 0.0
        self.yaw_rad = 0.0
        self.yaw_rate_radps = 0.0
        self._yaw_acc = 0.0
        # World position (x, y) of the axle midpoint; None while the robot has never turned
        # (then it is (x, 0) exactly, see position_xy_m).
        self._xy: tuple[float, float] | None = None
        self.body_torque_nm, self.body_force_n = self._dist.load_at(0.0)
        self.fallen = abs(self._s[2]) > self._fall_limit
        self.fall_time_s: float | None = 0.0 if self.fallen else None
        self.done = self.fallen or self._steps <= 0
        x_dd, th_dd = accelerations(self._plant, self._s, 0.0, self.body_torque_nm,
                                    self.body_force_n)
        self.sample = self._sensors.measure(0.0, self._s, x_dd, th_dd,
                                            z[n_bias + self._n_gust:])
        return self.sample

    @property
    def state(self) -> np.ndarray:
        """True state ``[x, x_dot, theta, theta_dot]`` (m, m/s, rad, rad/s), a fresh copy."""
        return np.array(self._s)

    @property
    def position_xy_m(self) -> tuple[float, float]:
        """World position of the axle midpoint, m, in the start frame (x forward at t = 0).

        ``(x, 0)`` exactly while the robot has never turned (x includes ``initial_state.x_m``).
        """
        if self._xy is None:
            return (self._s[0], 0.0)
        return self._xy

    @property
    def wheel_rel_speed_radps(self) -> float:
        """Wheel speed relative to the body ``x_dot / r - theta_dot``, rad/s."""
        return self._s[1] / self._plant.wheel_radius_m - self._s[3]

    def step(self, torque_cmd_nm: float, yaw_torque_nm: float = 0.0) -> SensorSample:
        """Apply the command for one period (actuator model, disturbances, noise); next sample.

        ``torque_cmd_nm``: total wheel torque ``tau_R + tau_L``; ``yaw_torque_nm``: differential
        ``tau_R - tau_L`` (positive turns left), both N*m (module doc).
        """
        self._fresh = False
        cmd = float(torque_cmd_nm)
        dcmd = float(yaw_torque_nm)
        if not math.isfinite(cmd):
            msg = f'torque_cmd_nm must be finite, got {torque_cmd_nm!r}'
            raise SimulatorError(msg)
        if not math.isfinite(dcmd):
            msg = f'yaw_torque_nm must be finite, got {yaw_torque_nm!r}'
            raise SimulatorError(msg)
        if self._pending:
            self._pending.append((cmd, dcmd))
            cmd, dcmd = self._pending.pop(0)
        p = self._plant
        ts = self._ts
        s = self._s
        t0 = self.k * ts
        w_rel = s[1] / p.wheel_radius_m - s[3]
        yaw_rate = self.yaw_rate_radps
        turning = dcmd != 0.0 or yaw_rate != 0.0
        if turning:
            # Each wheel is half of the actuator pair at its own relative speed.
            w_yaw = yaw_rate * p.yaw_torque_gain
            tau_r = 0.5 * self._actuator.applied_torque(cmd + dcmd, w_rel + w_yaw)
            tau_l = 0.5 * self._actuator.applied_torque(cmd - dcmd, w_rel - w_yaw)
            tau = tau_r + tau_l
            dtau = tau_r - tau_l
        else:
            tau = self._actuator.applied_torque(cmd, w_rel)
            dtau = 0.0
        torque, force = self._dist.period_load(t0, ts)
        z = self.rng.standard_normal(self._n_step).tolist()
        # Process noise: generalized accelerations (w_x, w_theta) held over the period, applied as
        # the generalized forces M(theta_k) w: body force F = Q_x, torque = Q_theta - F l cos.
        w_x = self._proc_acc_std * z[0]
        w_th = self._proc_acc_std * z[1]
        m12 = p.coupling * math.cos(s[2])
        q_x = p.translating_mass * w_x + m12 * w_th
        q_th = m12 * w_x + p.body_inertia_axle * w_th
        force_total = force + q_x
        torque_total = torque + q_th - q_x * p.com_distance_m * math.cos(s[2])
        new = rk4_step(s, tau, p, ts, self.scenario.rk4_substeps, t0,
                       torque_total, force_total)
        x0 = s[0]
        self._s = s = tuple(new.tolist())
        if turning or self._xy is not None:  # once turned, the position follows the heading
            self._step_yaw(dtau, x0, s[0])
        self.k += 1
        self.t_s = self.k * ts
        self.applied_torque_nm = tau
        self.applied_yaw_torque_nm = dtau
        self.body_torque_nm = torque
        self.body_force_n = force
        if not self.fallen and abs(s[2]) > self._fall_limit:
            self.fallen = True
            self.fall_time_s = self.t_s
        self.done = self.fallen or self.k >= self._steps
        self._dist.advance(z[N_PROCESS_NORMALS:N_PROCESS_NORMALS + self._n_gust])
        x_dd, th_dd = accelerations(p, s, tau, torque_total, force_total)
        self.sample = self._sensors.measure(self.t_s, s, x_dd, th_dd,
                                            z[N_PROCESS_NORMALS + self._n_gust:],
                                            yaw_rad=self.yaw_rad,
                                            yaw_rate_radps=self.yaw_rate_radps,
                                            yaw_accel_radps2=self._yaw_acc)
        return self.sample

    def _step_yaw(self, dtau: float, x0: float, x1: float) -> None:
        """Advance the yaw exactly over one period, the world position by ``x1 - x0``."""
        p = self._plant
        psi0, rate0 = self.yaw_rad, self.yaw_rate_radps
        heading_mid, _ = yaw_propagate(psi0, rate0, dtau, p, 0.5 * self._ts)
        self.yaw_rad, self.yaw_rate_radps = yaw_propagate(psi0, rate0, dtau, p, self._ts)
        self._yaw_acc = yaw_acceleration(self.yaw_rate_radps, dtau, p)
        px, py = (x0, 0.0) if self._xy is None else self._xy
        dx = x1 - x0
        self._xy = (px + dx * math.cos(heading_mid), py + dx * math.sin(heading_mid))
