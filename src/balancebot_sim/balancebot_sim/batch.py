"""Batched simulator: B episodes stepped together as ``(B,)`` numpy arrays (no ROS).

Row ``b`` mirrors ``Simulator(scenarios[b], rng=default_rng(seeds[b]))`` operation by operation
(same formulas, same evaluation order; the scalar code is pure-float, this one numpy), so every
row reproduces the scalar trajectory to floating-point rounding (bit-identical on this machine,
tested to 1e-9 in test_sim_batch.py). Timeline, noise injection, actuator, disturbances and
sensor models are those of :mod:`balancebot_sim.simulator` (docs/model.md); rows may differ in
every scenario field (plant, actuator, noise, sensors, disturbances, initial state, duration,
sample time, RK4 sub-steps). The batch engine is planar: it has no yaw (no differential torque)
and refuses a scenario with a ``drive`` profile (use the scalar engine).

Noise streams: each row owns ``default_rng(seed)`` and draws exactly what the scalar simulator
draws, in the same order: at reset ONE ``standard_normal(n_bias + n_gust + 6)``, then per step
``n_step = 2 + n_gust + 6`` normals. The per-step draws are made ``block_steps`` steps at a time
per row (``standard_normal((block_steps, n_step))`` yields the same numbers as ``block_steps``
calls of ``standard_normal(n_step)``), so the per-step cost has no Python loop over rows.

Only what the episode runner needs is computed by default: the pitch-plane accelerometer axes
(x, z), the pitch gyro (y) and the encoders; ``full_sensors=True`` also produces the other axes
and the raw int16 counts (tests compare them with :class:`~balancebot_sim.sensors.SensorModel`).
Rows that end (fall, end of horizon) are dropped with :meth:`BatchSimulator.keep`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from balancebot_sim.actuator import N_MOTORS, motor_constants
from balancebot_sim.numerics import warn_if_numpy_differs
from balancebot_sim.scenario import Scenario
from balancebot_sim.sensors import (
    ACCEL_LSB_PER_G,
    GYRO_LSB_PER_DPS,
    INT16_MAX,
    INT16_MIN,
    N_RESET_NORMALS,
    N_SAMPLE_NORMALS,
    STANDARD_GRAVITY,
)
from balancebot_sim.simulator import N_PROCESS_NORMALS, SimulatorError

__all__ = ['BatchSample', 'BatchSimulator', 'BatchSimulatorError']

TWO_PI = 2.0 * math.pi
DEFAULT_BLOCK_STEPS = 200
Array = NDArray[np.float64]


class BatchSimulatorError(SimulatorError):
    """Invalid batch input (shapes, non-finite commands, row indices); names the value."""


@dataclass
class BatchSample:
    """Sensor samples of the B rows at ``t_s`` (SI units, body axes as in SensorSample).

    accel_x, accel_z : accelerometer specific force along body x and z, m/s^2.
    gyro_y : pitch-rate gyro, rad/s (bias and noise included).
    wheel_angle_rad, wheel_velocity_rad_s : encoder angle relative to the body and its finite
        difference (both wheels read the same in the planar model).
        NaN in the rows without encoders (``sensors.encoders`` false; counts 0 there).
    accel_mps2, gyro_radps (B, 3), accel_raw, gyro_raw (B, 3) int16, encoder_counts (B,) int64:
        only with ``full_sensors`` (else None).
    torque_cmd_nm : the command each row was given by the :meth:`BatchSimulator.step` that
        produced this sample (before any command delay; 0 at reset). The controller's own
        knowledge, carried here so that the batched estimator of an encoder-less robot gets it
        (balancebot_control.batch_estimation); None only for samples built elsewhere.
    """

    t_s: Array
    accel_x: Array
    accel_z: Array
    gyro_y: Array
    wheel_angle_rad: Array
    wheel_velocity_rad_s: Array
    accel_mps2: Array | None = None
    gyro_radps: Array | None = None
    accel_raw: NDArray[np.int16] | None = None
    gyro_raw: NDArray[np.int16] | None = None
    encoder_counts: NDArray[np.int64] | None = None
    torque_cmd_nm: Array | None = None


def _row_constants(sc: Scenario) -> dict[str, float]:
    """Per-row constants computed with the same Python float expressions as the scalar path."""
    p = sc.plant
    a = sc.actuator
    s = sc.sensors
    mc = motor_constants(a)
    ts = sc.sample_time_s
    h = ts / sc.rk4_substeps
    return {
        'ts': ts, 'h': h, 'h2': 0.5 * h, 'h6': h / 6.0, 'substeps': float(sc.rk4_substeps),
        'steps': float(sc.steps),
        # plant (dynamics._rk4_scalar / _accelerations)
        'a': p.translating_mass, 'b': p.coupling, 'c': p.body_inertia_axle,
        'ac': p.translating_mass * p.body_inertia_axle, 'bb': p.coupling * p.coupling,
        'bg': p.coupling * p.gravity_mps2, 'dx': p.damping_x_nspm, 'dth': p.damping_theta_nmspr,
        'r': p.wheel_radius_m, 'l': p.com_distance_m, 'g': p.gravity_mps2,
        'proc_std': sc.noise.process_std / math.sqrt(ts),
        'fall_limit': math.radians(sc.fall_limit_deg),
        # actuator
        'lim': a.torque_limit_nm, 'dz': a.dead_zone_nm, 'motor': float(a.motor_model),
        'full_duty': mc.full_duty_torque_nm, 'k_m': mc.k_nm_per_a, 'r_ohm': mc.resistance_ohm,
        'v_eff': mc.effective_voltage_v, 'pwm_on': float(a.pwm_levels > 0),
        'pwm': float(a.pwm_levels) if a.pwm_levels > 0 else 1.0,
        'delay': float(a.command_delay_steps),
        # sensors
        'imu_h': s.imu_height_m, 'ka': ACCEL_LSB_PER_G[s.accel_range_g] / STANDARD_GRAVITY,
        'kg': GYRO_LSB_PER_DPS[s.gyro_range_dps] * 180.0 / math.pi,
        'cpr': float(s.encoder_counts_per_rev), 'c2r': 2.0 * math.pi / s.encoder_counts_per_rev,
        'sg': sc.noise.sensor_std, 'sa': sc.noise.sensor_std * p.gravity_mps2,
        'quantize': float(s.quantize), 'encoders': float(s.encoders),
    }


class BatchSimulator:
    """B simulators in lockstep (module doc); attributes are ``(B,)`` arrays of the live rows.

    Attributes: k (int, periods done, common to all rows), t_s, x, x_dot, theta, theta_dot,
    applied_torque_nm, body_torque_nm, body_force_n, fallen (bool), fall_time_s (NaN when
    not fallen), steps (int), seeds (int), sample (last :class:`BatchSample`), size.
    """

    def __init__(self, scenarios: Sequence[Scenario], seeds: Sequence[int] | None = None, *,
                 full_sensors: bool = False, block_steps: int = DEFAULT_BLOCK_STEPS) -> None:
        if not scenarios:
            msg = 'BatchSimulator needs at least one scenario'
            raise BatchSimulatorError(msg)
        warn_if_numpy_differs()   # the engine's bit-agreement with the scalar runner
        if seeds is None:
            seeds = [sc.seed for sc in scenarios]
        if len(seeds) != len(scenarios):
            msg = f'BatchSimulator: {len(seeds)} seeds for {len(scenarios)} scenarios'
            raise BatchSimulatorError(msg)
        if block_steps < 1:
            msg = f'block_steps must be >= 1, got {block_steps!r}'
            raise BatchSimulatorError(msg)
        for b, sc in enumerate(scenarios):
            if sc.drive:
                msg = (f'BatchSimulator: scenario {sc.name!r} (row {b}) has a drive profile; '
                       'the batch engine does not model yaw, use --engine scalar')
                raise BatchSimulatorError(msg)
        self.full_sensors = bool(full_sensors)
        self._block_steps = int(block_steps)
        self.scenarios = list(scenarios)
        self.seeds = np.array([int(s) for s in seeds], dtype=np.int64)
        self._init_rows()
        self.reset()

    # ------------------------------------------------------------------ construction
    def _init_rows(self) -> None:
        consts = [_row_constants(sc) for sc in self.scenarios]
        r: dict[str, Array] = {k: np.array([c[k] for c in consts]) for k in consts[0]}
        self._r = r
        self.steps = r['steps'].astype(np.int64)
        self._max_sub = int(r['substeps'].max())
        self._uniform_sub = bool(np.all(r['substeps'] == self._max_sub))
        self._any_motor = bool(r['motor'].any())
        self._all_motor = bool(r['motor'].all())
        self._q_all = bool(r['quantize'].all())
        self._q_none = not r['quantize'].any()
        self._all_enc = bool(r['encoders'].all())
        # Disturbances, padded to D columns (padding never overlaps: start = end = inf).
        n_dist = max(len(sc.disturbances) for sc in self.scenarios)
        self._n_dist = n_dist
        n_rows = len(self.scenarios)
        shape = (n_dist, n_rows)
        d_start = np.full(shape, np.inf)
        d_end = np.full(shape, np.inf)
        d_torque = np.zeros(shape)
        d_force = np.zeros(shape)
        g_phi = np.zeros(shape)
        g_c = np.zeros(shape)
        g_std = np.zeros(shape)
        self._cols: list[NDArray[np.intp]] = []   # per row: block columns of its normals
        self._n_step: list[int] = []
        self._gust_index: list[list[int]] = []    # per row: disturbance column of each gust
        for b, sc in enumerate(self.scenarios):
            gusts = []
            for d, dist in enumerate(sc.disturbances):
                d_start[d, b] = dist.t_s
                d_end[d, b] = dist.t_s + dist.duration_s
                d_torque[d, b] = dist.torque_nm
                d_force[d, b] = dist.force_n
                if dist.kind == 'fan' and dist.gust_std_n > 0.0:
                    phi = math.exp(-sc.sample_time_s / dist.gust_time_constant_s)
                    g_phi[d, b] = phi
                    g_c[d, b] = math.sqrt(1.0 - phi * phi) * dist.gust_std_n
                    g_std[d, b] = dist.gust_std_n
                    gusts.append(d)
            self._gust_index.append(gusts)
            cols = [0, 1] + [N_PROCESS_NORMALS + d for d in gusts] + \
                [N_PROCESS_NORMALS + n_dist + i for i in range(N_SAMPLE_NORMALS)]
            self._cols.append(np.array(cols, dtype=np.intp))
            self._n_step.append(len(cols))
        self._gusty_cols = [d for d in range(n_dist) if np.any(g_std[d] > 0.0)]
        self._dist = {'start': d_start, 'end': d_end, 'torque': d_torque, 'force': d_force,
                      'phi': g_phi, 'c': g_c, 'std': g_std}
        # Per-column window bounds, to skip a column when no row's window meets the period.
        self._dist_lo = [float(d_start[d].min()) for d in range(n_dist)]
        self._dist_hi = [float(d_end[d].max()) for d in range(n_dist)]
        self._n_col = N_PROCESS_NORMALS + n_dist + N_SAMPLE_NORMALS
        self._ca = np.stack((r['c'], r['a']))   # [c; a] for the stacked accelerations
        self._h_pair = tuple(np.stack((r[k], r[k])) for k in ('h', 'h2', 'h6'))
        self._ts_lo = float(r['ts'].min())
        self._ts_hi = float(r['ts'].max())
        self._max_delay = int(r['delay'].max())

    @property
    def size(self) -> int:
        """Number of live rows B."""
        return int(self.seeds.shape[0])

    def reset(self) -> BatchSample:
        """Restart every row from its scenario's initial state with ``default_rng(seed)``."""
        self._rngs = [np.random.default_rng(int(s)) for s in self.seeds]
        n_rows = len(self._rngs)
        bias = np.zeros((3, n_rows))
        gust = np.zeros((self._n_dist, n_rows))
        z0 = np.zeros((N_SAMPLE_NORMALS, n_rows))
        for b, (sc, rng) in enumerate(zip(self.scenarios, self._rngs, strict=True)):
            sp = sc.sensors
            n_bias = N_RESET_NORMALS if sp.gyro_bias_dps is None else 0
            gusts = self._gust_index[b]
            z = rng.standard_normal(n_bias + len(gusts) + N_SAMPLE_NORMALS).tolist()
            if sp.gyro_bias_dps is None:
                std = math.radians(sp.gyro_bias_std_dps)
                bias[:, b] = [std * float(v) for v in z[:n_bias]]
            else:
                bias[1, b] = math.radians(sp.gyro_bias_dps)
            for j, d in enumerate(gusts):
                gust[d, b] = sc.disturbances[d].gust_std_n * float(z[n_bias + j])
            z0[:, b] = z[n_bias + len(gusts):]
        self._bias = bias
        self._gust = gust
        self._block = np.zeros((self._n_col, self._block_steps, n_rows))
        self._block_pos = self._block_steps       # refill before the first step
        # Command history for actuator.command_delay_steps: row j = issued j + 1 periods ago.
        self._history = np.zeros((self._max_delay, n_rows))
        init = [sc.initial_state for sc in self.scenarios]
        self._xt = np.array([[i.x_m for i in init], [math.radians(i.theta_deg) for i in init]])
        self._vw = np.array([[i.x_dot_mps for i in init],
                             [math.radians(i.theta_dot_dps) for i in init]])
        self.k = 0
        self.t_s = np.zeros(n_rows)
        self.applied_torque_nm = np.zeros(n_rows)
        self._body = self._load_at(self.t_s)
        self.fallen = np.abs(self.theta) > self._r['fall_limit']
        self.fall_time_s = np.where(self.fallen, 0.0, np.nan)
        self._prev_angle: Array | None = None
        x_dd, th_dd = self._accelerations(0.0, *self._body)
        self.sample = self._measure(x_dd, th_dd, z0, np.zeros(n_rows))
        return self.sample

    # ------------------------------------------------------------------ state views
    # The state is held stacked: [x; theta] and [x_dot; theta_dot] (2, B), so the RK4 stage and
    # final updates are one numpy operation per pair (the same element-wise arithmetic).
    @property
    def x(self) -> Array:
        """Wheel-axle position (B,), m (a view)."""
        return self._xt[0]

    @property
    def theta(self) -> Array:
        """Body pitch (B,), rad (a view)."""
        return self._xt[1]

    @property
    def x_dot(self) -> Array:
        """Velocity (B,), m/s (a view)."""
        return self._vw[0]

    @property
    def theta_dot(self) -> Array:
        """Pitch rate (B,), rad/s (a view)."""
        return self._vw[1]

    @property
    def body_torque_nm(self) -> Array:
        """Disturbance torque of the last period (B,), N*m (at t = 0: the load at t = 0)."""
        return np.broadcast_to(self._body[0], (self.size,))

    @property
    def body_force_n(self) -> Array:
        """Disturbance force of the last period (B,), N (gusts included)."""
        return np.broadcast_to(self._body[1], (self.size,))

    # ------------------------------------------------------------------ models
    def _load_at(self, t: Array) -> tuple[Array, Array]:
        """Disturbances.load_at: instantaneous (torque, force) at ``t`` (gusts included)."""
        dd = self._dist
        torque: Array | float = 0.0
        force: Array | float = 0.0
        for d in range(self._n_dist):
            on = (dd['start'][d] <= t) & (t < dd['end'][d])
            torque = torque + np.where(on, dd['torque'][d], 0.0)
            force = force + np.where(on, dd['force'][d] + self._gust[d], 0.0)
        n = self.size
        return np.broadcast_to(torque, (n,)).copy(), np.broadcast_to(force, (n,)).copy()

    def _period_load(self, t0: Array) -> tuple[Array | float, Array | float]:
        """Disturbances.period_load: (torque, force) averaged over [t0, t0 + Ts)."""
        dd = self._dist
        ts = self._r['ts']
        torque: Array | float = 0.0
        force: Array | float = 0.0
        k = self.k
        t_lo = k * self._ts_lo
        t_hi = (k + 1) * self._ts_hi
        t1 = None
        for d in range(self._n_dist):
            if t_hi < self._dist_lo[d] - 1e-9 or t_lo > self._dist_hi[d] + 1e-9:
                continue
            if t1 is None:
                t1 = t0 + ts
            overlap = np.minimum(t1, dd['end'][d]) - np.maximum(t0, dd['start'][d])
            frac = np.where(overlap > 0.0, np.minimum(overlap / ts, 1.0), 0.0)
            torque = torque + frac * dd['torque'][d]
            force = force + frac * (dd['force'][d] + self._gust[d])
        return torque, force

    def _actuate(self, cmd: Array, w_rel: Array) -> Array:
        """Actuator.applied_torque per row (ideal or DC-motor model, saturation, dead zone)."""
        r = self._r
        tau = cmd
        if self._any_motor:
            duty = np.minimum(np.maximum(cmd / r['full_duty'], -1.0), 1.0)
            duty = np.where(r['pwm_on'] > 0.0, np.rint(duty * r['pwm']) / r['pwm'], duty)
            voltage = np.copysign(r['v_eff'], duty)
            current = (voltage - r['k_m'] * w_rel) / r['r_ohm']
            motor = N_MOTORS * np.abs(duty) * r['k_m'] * current
            motor = np.where(duty == 0.0, 0.0, motor)
            tau = motor if self._all_motor else np.where(r['motor'] > 0.0, motor, cmd)
        lim = r['lim']
        tau = np.minimum(np.maximum(tau, -lim), lim)
        dz = r['dz']
        return np.where(tau > dz, tau - dz, np.where(tau < -dz, tau + dz, 0.0))

    def _accelerations(self, u: Array | float, body_torque: Array | float,
                       body_force: Array | float) -> tuple[Array, Array]:
        """dynamics._accelerations at the current state (and sin/cos of theta kept).

        Both outputs in one stacked operation: ``[c; a] * [rhs_x; rhs_t] - m12 * [rhs_t;
        rhs_x]``, element for element the scalar ``c rhs_x - m12 rhs_t`` and ``a rhs_t - m12
        rhs_x``.
        """
        r = self._r
        b = r['b']
        sin_t = np.sin(self.theta)
        cos_t = np.cos(self.theta)
        td = self.theta_dot
        rhs = np.empty((2, self.size))
        rhs[0] = u / r['r'] + b * sin_t * td * td - r['dx'] * self.x_dot + body_force
        rhs[1] = (r['bg'] * sin_t - u - r['dth'] * td + body_torque
                  + body_force * r['l'] * cos_t)
        m12 = b * cos_t
        det = r['ac'] - m12 * m12
        self._sin_t, self._cos_t = sin_t, cos_t
        acc = (self._ca * rhs - m12 * rhs[::-1]) / det
        return acc[0], acc[1]

    def _quantize(self, value: Array, lsb: Array) -> tuple[Array, Array]:
        raw = np.minimum(np.maximum(np.rint(value * lsb), INT16_MIN), INT16_MAX)
        if self._q_none:
            return value, raw
        out = raw / lsb
        if not self._q_all:
            out = np.where(self._r['quantize'] > 0.0, out, value)
        return out, raw

    def _measure(self, x_dd: Array, th_dd: Array, z: Array, cmd: Array) -> BatchSample:
        """SensorModel.measure (z: (6, B) normals: gyro x y z, accel x y z); cmd: the command."""
        r = self._r
        s, c = self._sin_t, self._cos_t
        td = self.theta_dot
        h = r['imu_h']
        g = r['g']
        sa = r['sa']
        fx = x_dd * c + h * th_dd - g * s
        fz = x_dd * s - h * td * td + g * c
        ka, kg = r['ka'], r['kg']
        ax, ax_raw = self._quantize(fx + sa * z[3], ka)
        az, az_raw = self._quantize(fz + sa * z[5], ka)
        gy, gy_raw = self._quantize(td + self._bias[1] + r['sg'] * z[1], kg)
        phi_rel = self.x / r['r'] - self.theta
        count = np.floor(phi_rel * r['cpr'] / TWO_PI)
        if self._q_none:
            angle = phi_rel
        else:
            angle = count * r['c2r']
            if not self._q_all:
                angle = np.where(r['quantize'] > 0.0, angle, phi_rel)
        if self._prev_angle is None:
            velocity = np.zeros(self.size)
        else:
            velocity = (angle - self._prev_angle) / r['ts']
        self._prev_angle = angle
        if not self._all_enc:
            enc = r['encoders'] > 0.0
            angle = np.where(enc, angle, np.nan)
            velocity = np.where(enc, velocity, np.nan)
            count = np.where(enc, count, 0.0)
        sample = BatchSample(self.t_s, ax, az, gy, angle, velocity, torque_cmd_nm=cmd)
        if self.full_sensors:
            ay, ay_raw = self._quantize(0.0 + sa * z[4], ka)
            gx, gx_raw = self._quantize(self._bias[0] + r['sg'] * z[0], kg)
            gz, gz_raw = self._quantize(self._bias[2] + r['sg'] * z[2], kg)
            sample.accel_mps2 = np.stack((ax, ay, az), axis=1)
            sample.gyro_radps = np.stack((gx, gy, gz), axis=1)
            sample.accel_raw = np.stack((ax_raw, ay_raw, az_raw), axis=1).astype(np.int16)
            sample.gyro_raw = np.stack((gx_raw, gy_raw, gz_raw), axis=1).astype(np.int16)
            sample.encoder_counts = count.astype(np.int64)
        return sample

    def _refill(self) -> None:
        """Draw the next ``block_steps`` steps of normals of every row from its own stream."""
        blk = self._block
        n_blk = self._block_steps
        for rows, cols in self._groups():
            buf = np.empty((len(rows), n_blk, len(cols)))
            for j, b in enumerate(rows):
                self._rngs[b].standard_normal(out=buf[j])   # = standard_normal((K, n_step))
            sub = buf.transpose(2, 1, 0)
            if len(rows) == self.size:
                blk[cols] = sub
            else:
                for i, c in enumerate(cols.tolist()):
                    blk[c][:, rows] = sub[i]
        self._block_pos = 0

    def _groups(self) -> list[tuple[NDArray[np.intp], NDArray[np.intp]]]:
        """Rows sharing one layout of their per-step normals: (rows, block columns)."""
        layouts: dict[tuple[int, ...], list[int]] = {}
        for b, cols in enumerate(self._cols):
            layouts.setdefault(tuple(cols.tolist()), []).append(b)
        return [(np.array(rows, dtype=np.intp), np.array(cols, dtype=np.intp))
                for cols, rows in layouts.items()]

    # ------------------------------------------------------------------ stepping
    @property
    def state(self) -> Array:
        """True states (B, 4) ``[x, x_dot, theta, theta_dot]``, a fresh array."""
        return np.stack((self._xt[0], self._vw[0], self._xt[1], self._vw[1]), axis=1)

    def step(self, torque_cmd_nm: Array) -> BatchSample:
        """Apply each row's command for one period (Simulator.step per row); next samples."""
        cmd = np.asarray(torque_cmd_nm, dtype=float)
        if cmd.shape != (self.size,):
            msg = f'torque_cmd_nm: expected shape ({self.size},), got {cmd.shape}'
            raise BatchSimulatorError(msg)
        if not np.isfinite(cmd).all():
            bad = int(np.flatnonzero(~np.isfinite(cmd))[0])
            msg = f'torque_cmd_nm must be finite, got {cmd[bad]!r} in row {bad}'
            raise BatchSimulatorError(msg)
        r = self._r
        issued = cmd.copy()
        if self._max_delay:
            cmd = self._delayed(cmd)
        ts = r['ts']
        t0 = self.k * ts
        v, w = self.x_dot, self.theta_dot
        tau = self._actuate(cmd, v / r['r'] - w)
        torque, force = self._period_load(t0)
        if self._block_pos >= self._block_steps:
            self._refill()
        z = self._block[:, self._block_pos]
        self._block_pos += 1
        # Process noise (simulator.py): generalized accelerations through M(theta_k).
        pstd = r['proc_std']
        w_x = pstd * z[0]
        w_th = pstd * z[1]
        cos_th = self._cos_t                      # cos(theta_k), kept from the last sample
        m12 = r['b'] * cos_th
        q_x = r['a'] * w_x + m12 * w_th
        q_th = m12 * w_x + r['c'] * w_th
        force_total = force + q_x
        torque_total = torque + q_th - q_x * r['l'] * cos_th
        self._xt, self._vw = self._rk4(tau, torque_total, force_total)
        self.k += 1
        self.t_s = self.k * ts
        self.applied_torque_nm = tau
        self._body = (torque, force)
        new_fall = np.abs(self.theta) > r['fall_limit']
        if new_fall.any():
            first = new_fall & ~self.fallen
            self.fall_time_s = np.where(first, self.t_s, self.fall_time_s)
            self.fallen = self.fallen | new_fall
        dd = self._dist
        for d in self._gusty_cols:
            self._gust[d] = dd['phi'][d] * self._gust[d] + dd['c'][d] * z[N_PROCESS_NORMALS + d]
        x_dd, th_dd = self._accelerations(tau, torque_total, force_total)
        self.sample = self._measure(x_dd, th_dd, z[N_PROCESS_NORMALS + self._n_dist:], issued)
        return self.sample

    def _delayed(self, cmd: Array) -> Array:
        """The command each row applies now: issued ``delay`` periods ago (Simulator.step)."""
        delay = self._r['delay'].astype(np.intp)
        hist = self._history
        past = hist[np.maximum(delay - 1, 0), np.arange(cmd.shape[0])]
        applied = np.where(delay > 0, past, cmd)
        hist[1:] = hist[:-1].copy()
        hist[0] = cmd
        return applied

    def _rk4(self, u: Array, body_torque: Array,
             body_force: Array) -> tuple[Array, Array]:
        """dynamics._rk4_scalar per row (same expressions, same order), on stacked pairs.

        ``[x; theta]`` and ``[x_dot; theta_dot]`` and the accelerations ``[x_dd; theta_dd]``
        are (2, B): each stacked operation is, element for element, the scalar one.
        """
        r = self._r
        b, ac, bb, bg = r['b'], r['ac'], r['bb'], r['bg']
        a, c = r['a'], r['c']
        dx, dth = r['dx'], r['dth']
        fx0 = u / r['r'] + body_force
        ft0 = body_torque - u
        fl = body_force * r['l']
        sin, cos = np.sin, np.cos
        n = self.size

        def acc(vw: Array, th: Array, s_t: Array | None = None,
                c_t: Array | None = None) -> Array:
            v, w = vw[0], vw[1]
            if s_t is None:
                s_t = sin(th)
                c_t = cos(th)
            rhs_x = fx0 + b * s_t * w * w - dx * v
            rhs_t = bg * s_t + ft0 - dth * w + fl * c_t
            m12 = b * c_t
            inv = 1.0 / (ac - bb * c_t * c_t)
            out = np.empty((2, n))
            np.multiply(c * rhs_x - m12 * rhs_t, inv, out=out[0])
            np.multiply(a * rhs_t - m12 * rhs_x, inv, out=out[1])
            return out

        h, h2, h6 = self._h_pair
        xt, vw = self._xt, self._vw
        for i in range(self._max_sub):
            th, w = xt[1], vw[1]
            k1 = acc(vw, th, *((self._sin_t, self._cos_t) if i == 0 else ()))
            vw2 = vw + h2 * k1
            k2 = acc(vw2, th + h2[0] * w)
            vw3 = vw + h2 * k2
            k3 = acc(vw3, th + h2[0] * vw2[1])
            vw4 = vw + h * k3
            k4 = acc(vw4, th + h[0] * vw3[1])
            xt_new = xt + h6 * (vw + 2.0 * vw2 + 2.0 * vw3 + vw4)
            vw_new = vw + h6 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            if self._uniform_sub:
                xt, vw = xt_new, vw_new
            else:
                live = i < r['substeps']
                xt, vw = np.where(live, xt_new, xt), np.where(live, vw_new, vw)
        return xt, vw

    # ------------------------------------------------------------------ compaction
    def keep(self, index: NDArray[np.intp] | Sequence[int]) -> None:
        """Keep only rows ``index`` (in that order); the others are dropped."""
        idx = np.asarray(index, dtype=np.intp)
        if idx.ndim != 1 or (idx.size and (idx.min() < 0 or idx.max() >= self.size)):
            msg = f'keep() rows must be a 1-D index into [0, {self.size}), got {index!r}'
            raise BatchSimulatorError(msg)
        self._body = (self.body_torque_nm[idx], self.body_force_n[idx])
        self._r = {k: v[idx] for k, v in self._r.items()}
        self._dist = {k: v[:, idx] for k, v in self._dist.items()}
        self._bias = self._bias[:, idx]
        self._gust = self._gust[:, idx]
        self._block = self._block[:, :, idx]
        self._history = self._history[:, idx]
        rows = idx.tolist()
        self._rngs = [self._rngs[i] for i in rows]
        self._cols = [self._cols[i] for i in rows]
        self._n_step = [self._n_step[i] for i in rows]
        self._gust_index = [self._gust_index[i] for i in rows]
        self.scenarios = [self.scenarios[i] for i in rows]
        self.seeds = self.seeds[idx]
        self.steps = self.steps[idx]
        self._xt, self._vw = self._xt[:, idx], self._vw[:, idx]
        self._ca = self._ca[:, idx]
        self._h_pair = tuple(hp[:, idx] for hp in self._h_pair)
        self._sin_t, self._cos_t = self._sin_t[idx], self._cos_t[idx]
        for name in ('t_s', 'applied_torque_nm', 'fallen', 'fall_time_s'):
            setattr(self, name, getattr(self, name)[idx])
        if self._prev_angle is not None:
            self._prev_angle = self._prev_angle[idx]
        s = self.sample
        self.sample = BatchSample(*(None if f is None else f[idx] for f in (
            s.t_s, s.accel_x, s.accel_z, s.gyro_y, s.wheel_angle_rad, s.wheel_velocity_rad_s,
            s.accel_mps2, s.gyro_radps, s.accel_raw, s.gyro_raw, s.encoder_counts,
            s.torque_cmd_nm)))
