"""Simulated Arduino Mega 2560 board on a pty: the firmware's behaviour with the plant behind it.

The board speaks the protocol of :mod:`balancebot_bridge.protocol` on the master side of a pty;
the bridge opens the slave side (or a stable symlink to it, like ``/dev/serial/by-id``) with
pyserial exactly as it opens the real board. Behind the protocol runs
``balancebot_sim.simulator.Simulator``: the PWM pair answering sample k is converted to the
(total, yaw) wheel torque by :func:`balancebot_bridge.motor_map.pwm_to_torques`, each motor at
its wheel's TRUE speed relative to the body (``w -+ psi_dot D / (2 r)`` left/right: a turning
robot's wheels spin at different speeds), the plant is stepped with both
(``Simulator.step(total, yaw)``, yaw = ``tau_R - tau_L``) over [t_k, t_k + Ts) with them held and
sample k+1 is sent at t_k + Ts
(timeline of docs/architecture.md). In real time the board waits for that answer until
``answer_window * Ts`` after the sample; a later answer is a late command (the previous PWM is
held, as the real board would keep driving it). The real board applies a PWM the moment it
arrives (a few ms after the sample); treating it as applied at t_k is optimistic by that
latency, which the bridge reports (control_latency_ms).

Firmware behaviour mirrored here (balancebot_fw.ino): HELLO at boot and every 0.5 s until
configured; CONFIG checked and ACKed (and it disarms); boots disarmed, ARM 1 arms, ARM 0 disarms
at once, PWM frames are ignored while disarmed; HOLD_CONFIG checked and answered by HOLD_ACK;
heartbeats echoed at once; per period the mode machine of :mod:`balancebot_bridge.hold` (the
Python twin of bbhold.c): the host's PWM, the on-board hold law when no fresh PWM arrived for
``after_ms``, the hand-back blend, motors off after the hold timeout (or the watchdog time with
hold off: WATCHDOG fault) or when |tilt| of the on-board complementary estimate exceeds the fall
limit (TILT fault, cleared below half the limit); FAULT frame on every change of the fault byte;
corrupted frames counted (``rx_errors``) and dropped.

Modes: ``realtime`` (timer-driven at 1/Ts on the wall clock, like the real board) and ``lockstep``
(the next step waits for the command answering the last sample, deterministic on a loaded machine;
a missing answer within ``lockstep_timeout_s`` counts as a watchdog expiry).

Fault injection (tests): bit flips, dropped bytes and garbage bursts on either direction (rates per
byte / per frame, from an injected numpy Generator, until the episode ends), :meth:`SimBoard.cut`
(link silent for a while, port stays), :meth:`SimBoard.unplug` / :meth:`SimBoard.replug` (port
disappears and comes back under the same symlink).
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import math
import os
import select
import sys
import threading
import time
import tty
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from balancebot_bridge import hold, motor_map
from balancebot_bridge import protocol as p

FIRMWARE_VERSION = 0x0200  # protocol v2 (config.h)
HELLO_PERIOD_S = 0.5
HOST_ALIVE_S = 0.5   # HOST_ALIVE status: a heartbeat in the last 0.5 s (firmware HOST_ALIVE_MS)
TILT_FILTER_ALPHA = 0.98  # complementary filter weight of the gyro path (same as the firmware)
STANDARD_GRAVITY = 9.80665
ACCEL_LSB_PER_G = {2: 16384.0, 4: 8192.0, 8: 4096.0, 16: 2048.0}
GYRO_LSB_PER_DPS = {250: 131.0, 500: 65.5, 1000: 32.8, 2000: 16.4}
RESET_CAUSE_POWER_ON = 0x01  # AVR MCUSR PORF


class SimBoardError(RuntimeError):
    """The simulated board cannot start (bad mode, link path, scenario)."""


@dataclass
class LinkFaults:
    """Fault injection rates (0 = off) for one direction of the link."""

    bit_flip_per_byte: float = 0.0
    drop_per_byte: float = 0.0
    garbage_per_frame: float = 0.0  # probability of a burst of 1..16 random bytes before a frame

    def __post_init__(self) -> None:
        """Each rate is a probability in [0, 1]."""
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, int | float) and 0.0 <= value <= 1.0):
                msg = f'link fault {f.name} must be a probability in [0, 1], got {value!r}'
                raise SimBoardError(msg)


@dataclass
class BoardStats:
    """What the board did and what was injected (for the fault tests)."""

    sensor_frames: int = 0
    frames_sent: int = 0
    pwm_frames: int = 0
    heartbeats: int = 0
    configs: int = 0
    flipped_bytes: int = 0
    dropped_bytes: int = 0
    garbage_bytes: int = 0
    garbage_bursts_tx: int = 0
    delimiters_hit_tx: int = 0  # dropped/flipped 0x00: the next frame merges and is lost too
    corrupted_frames_tx: int = 0   # board->host frames altered by the injection
    corrupted_frames_rx: int = 0   # host->board frames altered by the injection (before decoding)
    watchdog_trips: int = 0
    tilt_trips: int = 0
    lockstep_timeouts: int = 0
    late_commands: int = 0  # realtime: no answer within the answer window (previous PWM held)
    unplugs: int = 0
    pwm_ignored_disarmed: int = 0  # valid PWM frames that arrived while disarmed
    arms: int = 0
    disarms: int = 0               # ARM 0 frames (e-stop) and CONFIG frames while armed
    hold_ticks: int = 0            # periods driven by the hold law (HOLD or HANDBACK)
    # (wall time of the last valid command, wall time the motors were switched off), monotonic s
    watchdog_events: list[tuple[float, float]] = field(default_factory=list)


def _quantize(value: float, lsb: float) -> int:
    raw = round(value * lsb)
    return max(-32768, min(32767, raw))


class TiltEstimator:
    """Complementary filter of the firmware: pitch (rad) from accel x/z and gyro y counts."""

    def __init__(self, alpha: float = TILT_FILTER_ALPHA) -> None:
        self.alpha = alpha
        self.angle: float | None = None

    def reset(self) -> None:
        """Forget the estimate (the next sample initialises it from the accelerometer)."""
        self.angle = None

    def update(self, accel: tuple[int, int, int], gyro_y_radps: float, dt_s: float) -> float:
        """One filter step; returns the pitch estimate, rad (+ leaning forward)."""
        acc_angle = math.atan2(-accel[0], accel[2])
        if self.angle is None:
            self.angle = acc_angle
        else:
            self.angle = (self.alpha * (self.angle + gyro_y_radps * dt_s)
                          + (1.0 - self.alpha) * acc_angle)
        return self.angle


class SimBoard:
    """The simulated board (see module docstring): :meth:`start`, then :meth:`stop`."""

    def __init__(self, scenario, *, motor: motor_map.MotorParams | None = None,
                 mode: str = 'realtime', link_path: str | Path | None = None,
                 rng: np.random.Generator | None = None, max_steps: int | None = None,
                 tx_faults: LinkFaults | None = None, rx_faults: LinkFaults | None = None,
                 lockstep_timeout_s: float = 0.25, hold_after_end: bool = True,
                 release_after: int = 20, answer_window: float = 0.9,
                 motor_back_emf: bool | None = None, rt_priority: int | None = None) -> None:
        from balancebot_sim.simulator import Simulator

        if mode not in ('realtime', 'lockstep'):
            msg = f'mode must be realtime or lockstep, got {mode!r}'
            raise SimBoardError(msg)
        # Motors: with back-EMF when the scenario asks for a motor model, else ideal (torque =
        # duty * stall torque), the exact inverse of the bridge's default linear map.
        self.motor_back_emf = (bool(scenario.actuator.motor_model) if motor_back_emf is None
                               else bool(motor_back_emf))
        if scenario.actuator.motor_model:
            # The motors are modelled here (PWM -> torque); the simulator must not do it twice.
            scenario = dataclasses.replace(
                scenario, actuator=dataclasses.replace(scenario.actuator, motor_model=False))
        self.scenario = scenario
        self.motor = motor or motor_map.MotorParams()
        self.mode = mode
        self.ts = scenario.sample_time_s
        self.max_steps = scenario.steps if max_steps is None else max_steps
        self.rng = rng if rng is not None else np.random.default_rng(scenario.seed + 7919)
        self.tx_faults = tx_faults or LinkFaults()
        self.rx_faults = rx_faults or LinkFaults()
        self.lockstep_timeout_s = lockstep_timeout_s
        self.hold_after_end = hold_after_end
        self.release_after = release_after
        if not 0.0 <= answer_window < 1.0:
            msg = f'answer_window must be in [0, 1), got {answer_window!r}'
            raise SimBoardError(msg)
        self.answer_window = answer_window
        self.rt_priority = rt_priority   # SCHED_FIFO priority of the board thread (None: normal)
        self.hold_ticks = 0
        self._answers = 0
        self.sim = Simulator(scenario)
        self.stats = BoardStats()
        self.decoder = p.StreamDecoder()
        self.config = p.ConfigFrame(watchdog_ms=100, fall_limit_cdeg=4500,
                                    accel_range_g=scenario.sensors.accel_range_g,
                                    gyro_range_dps=scenario.sensors.gyro_range_dps)
        self.configured = False
        self.armed = False
        self.have_cmd = False
        self.hold_config = p.HoldConfigFrame()   # hold off until the host sends HOLD_CONFIG
        self.hold_state = hold.HoldState()
        self.mode_log: list[int] = []            # board mode per period after the release
        self.disarm_wall: list[float] = []       # monotonic time of every disarm
        self._prev_enc: tuple[int, int] | None = None
        self.wheel_cps = 0.0
        self.rate_radps = 0.0
        self.tilt = TiltEstimator()
        self.tilt_rad = 0.0
        self.faults = 0
        self.pwm = (0, 0)          # last commanded PWM
        self.applied_pwm = (0, 0)  # what the motors got in the last period (after failsafes)
        self.last_cmd_seq = 0
        self.last_cmd_board_s: float | None = None
        self.last_sensor_seq = 0
        self.answered_seq: int | None = None
        self.torque_log: list[float] = []     # motor torque from the PWM over [t_k, t_k+1)
        self.yaw_torque_log: list[float] = []  # its yaw part tau_R - tau_L, N*m
        self.applied_log: list[float] = []    # torque the simulator applied (its saturation)
        self.state_log: list[np.ndarray] = []  # true state at sample k
        # true yaw, yaw rate and world position (x, y) at sample k; applied yaw torque over k
        self.yaw_state_log: list[tuple[float, float, float, float]] = []
        self.applied_yaw_log: list[float] = []
        self.release_ticks: int | None = None   # hold_ticks at the release (board time H Ts)
        self.fall_k: int | None = None
        self.applied_pwm_log: list[tuple[int, int]] = []
        self.tick_wall: list[float] = []      # monotonic time each period started (realtime)
        self.done = threading.Event()
        self.started = threading.Event()
        self.released = threading.Event()
        self.release_wall = self.done_wall = math.nan
        self._last_cmd_wall: float | None = None
        self._last_hb_wall = -math.inf
        self._seq = 0
        self._lock = threading.RLock()
        self._answer = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._cut_until = 0.0
        self._plugged = False
        self._master = -1
        self._slave = -1
        self._tmpdir: Path | None = None
        if link_path is None:
            import tempfile
            self._tmpdir = Path(tempfile.mkdtemp(prefix='bb_simboard_'))
            link_path = self._tmpdir / 'ttyBB0'
        self.link_path = Path(link_path)
        self._t0 = 0.0
        self.k = 0
        self._open_pty()

    # ----------------------------------------------------------------------------------- pty
    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        tmp = self.link_path.with_name(self.link_path.name + '.tmp')
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        try:
            tmp.symlink_to(os.ttyname(slave))
            tmp.replace(self.link_path)
        except OSError as exc:   # e.g. the link's folder does not exist: no pty left open
            self._close_pty()
            msg = f'cannot create the port link {self.link_path}: {exc.strerror or exc}'
            raise SimBoardError(msg) from exc
        self.decoder.reset()
        self._plugged = True

    def _close_pty(self) -> None:
        self._plugged = False
        with contextlib.suppress(FileNotFoundError):
            self.link_path.unlink()
        for fd in (self._master, self._slave):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = -1

    @property
    def port(self) -> str:
        """Path the bridge opens (a symlink to the current pty slave)."""
        return str(self.link_path)

    # ----------------------------------------------------------------------------- control
    def start(self) -> SimBoard:
        """Start the board thread (boot: HELLO, then sample 0)."""
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, name='sim_board', daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the board thread and remove the pty and its symlink."""
        self._stop.set()
        with self._answer:
            self._answer.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        with self._lock:
            self._close_pty()
        if self._tmpdir is not None:
            with contextlib.suppress(OSError):
                self._tmpdir.rmdir()

    def cut(self, duration_s: float) -> None:
        """Silence the link both ways for ``duration_s`` (a broken wire; the port stays)."""
        self._cut_until = time.monotonic() + duration_s

    def unplug(self) -> None:
        """Make the port disappear (USB unplug): the bridge's reads fail, the symlink goes."""
        with self._lock:
            self.stats.unplugs += 1
            self._close_pty()

    def replug(self) -> None:
        """Bring the port back under the same path (the board keeps running, like on battery)."""
        with self._lock:
            if not self._plugged:
                self._open_pty()
                self.configured = False

    @property
    def answers(self) -> int:
        """PWM frames so far that answered the newest sensor frame (the graph is up when > 0)."""
        return self._answers

    def release(self) -> None:
        """Release the held robot at the next period (instead of after ``release_after``)."""
        with self._lock:
            self.release_after = 0

    # ------------------------------------------------------------------------------ wire
    def _board_time_s(self) -> float:
        return (self.hold_ticks + self.k) * self.ts

    def _inject(self, data: bytes, faults: LinkFaults, tx: bool) -> bytes:
        if not (faults.bit_flip_per_byte or faults.drop_per_byte or faults.garbage_per_frame):
            return data
        if self.done.is_set():
            return data   # faults cover the episode: the counts then match the bridge's
        out = bytearray()
        altered = False
        if faults.garbage_per_frame and self.rng.random() < faults.garbage_per_frame:
            burst = self.rng.integers(0, 256, size=int(self.rng.integers(1, 17)), dtype=np.uint8)
            out += burst.tobytes()
            self.stats.garbage_bytes += len(burst)
            if tx:
                self.stats.garbage_bursts_tx += 1
        for byte in data:
            if faults.drop_per_byte and self.rng.random() < faults.drop_per_byte:
                self.stats.dropped_bytes += 1
                self.stats.delimiters_hit_tx += int(tx and byte == 0)
                altered = True
                continue
            value = byte
            if faults.bit_flip_per_byte and self.rng.random() < faults.bit_flip_per_byte:
                value ^= 1 << int(self.rng.integers(0, 8))
                self.stats.flipped_bytes += 1
                self.stats.delimiters_hit_tx += int(tx and byte == 0)
                altered = True
            out.append(value)
        if altered:
            if tx:
                self.stats.corrupted_frames_tx += 1
            else:
                self.stats.corrupted_frames_rx += 1
        return bytes(out)

    def _send(self, payload: p.Payload) -> None:
        wire = p.encode(payload, self._seq)
        self._seq = (self._seq + 1) & 0xFFFF
        self.stats.frames_sent += 1
        if not self._plugged or time.monotonic() < self._cut_until:
            return
        wire = self._inject(wire, self.tx_faults, tx=True)
        try:
            os.write(self._master, wire)
        except BlockingIOError:
            pass  # nobody reads the port: the UART bytes are lost, as on the real board
        except OSError as exc:
            if exc.errno not in (errno.EIO, errno.EBADF):
                raise

    def _poll_rx(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for bytes from the host and handle the frames."""
        if not self._plugged:
            time.sleep(max(0.0, timeout_s))
            return
        try:
            ready, _, _ = select.select([self._master], [], [], max(0.0, timeout_s))
        except (OSError, ValueError):
            time.sleep(max(0.0, timeout_s))
            return
        if not ready:
            return
        try:
            data = os.read(self._master, 4096)
        except BlockingIOError:
            return
        except OSError:
            time.sleep(max(0.0, min(timeout_s, 0.005)))
            return
        if time.monotonic() < self._cut_until:
            return
        data = self._inject(data, self.rx_faults, tx=False)
        before = self.decoder.stats.rejected
        for frame in self.decoder.feed(data):
            self._handle(frame)
        if self.decoder.stats.rejected != before:
            self._set_faults(self.faults | p.Fault.RX_ERROR)

    def _handle(self, frame: p.Frame) -> None:
        msg = frame.payload
        with self._lock:
            if isinstance(msg, p.PwmFrame):
                if abs(msg.left) > p.PWM_MAX or abs(msg.right) > p.PWM_MAX:
                    return  # out of range: not a valid command
                if not self.armed:
                    self.stats.pwm_ignored_disarmed += 1
                    return
                self.have_cmd = True
                self.stats.pwm_frames += 1
                self.pwm = (msg.left, msg.right)
                self.last_cmd_seq = frame.seq
                self.last_cmd_board_s = self._board_time_s()
                self._last_cmd_wall = time.monotonic()
                self.answered_seq = msg.sensor_seq
                if msg.sensor_seq == self.last_sensor_seq:
                    self._answers += 1
                self._answer.notify_all()
            elif isinstance(msg, p.HeartbeatFrame):
                self.stats.heartbeats += 1
                self._last_hb_wall = time.monotonic()
                self._send(p.HeartbeatEchoFrame(msg.token, self._t_us()))
            elif isinstance(msg, p.ArmFrame):
                if msg.arm and self.configured:
                    if not self.armed:
                        self.stats.arms += 1
                    self.armed = True
                    self.have_cmd = False   # motors off until the first PWM after arming
                else:
                    self._disarm()
            elif isinstance(msg, p.HoldConfigFrame):
                result = msg.check()
                if result == p.AckResult.OK:
                    self.hold_config = msg
                self._send(p.HoldAckFrame(frame.seq, int(result), self.hold_config))
            elif isinstance(msg, p.ConfigFrame):
                self.stats.configs += 1
                self._disarm()   # a (re)configuration always comes back disarmed
                result = msg.check()
                if result == p.AckResult.OK:
                    self.config = msg
                    self.configured = True
                    self._set_faults(self.faults & ~p.Fault.CONFIG_REJECTED)
                else:
                    self._set_faults(self.faults | p.Fault.CONFIG_REJECTED)
                self._send(p.ConfigAckFrame(frame.seq, int(result), self.config))

    def _disarm(self) -> None:
        if self.armed:
            self.stats.disarms += 1
            self.disarm_wall.append(time.monotonic())
        self.armed = False
        self.have_cmd = False
        self.applied_pwm = (0, 0)   # the real board switches the motors off on arrival

    def _t_us(self) -> int:
        return round(self._board_time_s() * 1e6) & 0xFFFFFFFF

    def _set_faults(self, faults: int) -> None:
        faults &= 0xFF
        if faults != self.faults:
            raised = faults & ~self.faults
            self.faults = faults
            self._send(p.FaultFrame(faults, raised, self._t_us()))

    # ------------------------------------------------------------------------------- loop
    def _sensor_frame(self, sample) -> p.SensorFrame:
        a_lsb = ACCEL_LSB_PER_G[self.config.accel_range_g] / STANDARD_GRAVITY
        g_lsb = GYRO_LSB_PER_DPS[self.config.gyro_range_dps] * 180.0 / math.pi
        accel = tuple(_quantize(float(v), a_lsb) for v in sample.accel_mps2)
        gyro = tuple(_quantize(float(v), g_lsb) for v in sample.gyro_radps)
        enc = tuple(int(c) for c in sample.encoder_counts)
        self.rate_radps = gyro[1] / g_lsb
        self.tilt_rad = self.tilt.update(accel, self.rate_radps, self.ts)
        if self._prev_enc is not None:   # the firmware's mean encoder rate, counts/s
            self.wheel_cps = (0.5 * ((enc[0] - self._prev_enc[0]) + (enc[1] - self._prev_enc[1]))
                              / self.ts)
        self._prev_enc = (enc[0], enc[1])
        mode = self.hold_state.mode
        status = p.Status.IMU_OK
        if self.configured:
            status |= p.Status.CONFIGURED
        if self.armed:
            status |= p.Status.ARMED
        if time.monotonic() - self._last_hb_wall < HOST_ALIVE_S:
            status |= p.Status.HOST_ALIVE
        if mode in (p.Mode.HOST, p.Mode.HOLD, p.Mode.HANDBACK):
            status |= p.Status.MOTORS_ENABLED
        if mode in (p.Mode.HOLD, p.Mode.HANDBACK):
            status |= p.Status.HOLD
        st = self.hold_state
        return p.SensorFrame(self._t_us(), accel, gyro, (enc[0], enc[1]), int(status),
                             self.faults, self.last_cmd_seq, self.decoder.stats.rejected & 0xFFFF,
                             int(mode), st.entries & 0xFFFF, st.handbacks & 0xFFFF)

    def _emit_sample(self, sample) -> None:
        with self._lock:
            frame = self._sensor_frame(sample)
            self.last_sensor_seq = self._seq
            self.stats.sensor_frames += 1
            self._send(frame)

    def _failsafes(self, now_wall: float) -> tuple[int, int]:
        """PWM the motors get for the next period: tilt check, then the mode machine (hold.py)."""
        faults = self.faults & ~p.Fault.RX_ERROR  # RX_ERROR is reported for one sample only
        hc = self.hold_config
        wd_s = (hc.timeout_ms if hc.enabled else self.config.watchdog_ms) / 1000.0
        last_wall = self._last_cmd_wall
        age_s = math.inf if last_wall is None else now_wall - last_wall
        if self.mode == 'lockstep':  # the watchdog and the hold run on the board time
            last_b = self.last_cmd_board_s
            age_s = math.inf if last_b is None else self._board_time_s() - last_b
            last_wall = now_wall if age_s > wd_s + 1e-9 and last_b is not None else last_wall
        expired = not self.have_cmd or age_s > wd_s + 1e-9
        if expired:
            if not faults & p.Fault.WATCHDOG and self.have_cmd and last_wall is not None:
                self.stats.watchdog_trips += 1
                self.stats.watchdog_events.append((last_wall, now_wall))
            faults |= p.Fault.WATCHDOG
        else:
            faults &= ~p.Fault.WATCHDOG
        limit = math.radians(self.config.fall_limit_cdeg / 100.0)
        if abs(self.tilt_rad) > limit:
            if not faults & p.Fault.TILT:
                self.stats.tilt_trips += 1
            faults |= p.Fault.TILT
        elif abs(self.tilt_rad) < limit / 2.0:
            faults &= ~p.Fault.TILT
        self._set_faults(faults)
        age_ms = 2**31 if not math.isfinite(age_s) else max(0, round(age_s * 1000.0))
        inp = hold.HoldInput(self.armed, bool(faults & p.Fault.TILT), self.have_cmd, age_ms,
                             self.pwm, self.tilt_rad, self.rate_radps, self.wheel_cps,
                             self.config.watchdog_ms)
        out = hold.step(hc, self.hold_state, inp)
        if self.hold_state.mode in (p.Mode.HOLD, p.Mode.HANDBACK) and self.released.is_set():
            self.stats.hold_ticks += 1
        return out

    def _run(self) -> None:
        if self.rt_priority is not None:   # this thread only (Linux schedules threads)
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(self.rt_priority)))
        self._send(p.HelloFrame(RESET_CAUSE_POWER_ON, FIRMWARE_VERSION))
        next_hello = time.monotonic() + HELLO_PERIOD_S
        next_tick = deadline = 0.0
        started = False
        pending = None
        while not self._stop.is_set():
            now = time.monotonic()
            if not self.configured and now >= next_hello:
                with self._lock:
                    self._send(p.HelloFrame(RESET_CAUSE_POWER_ON, FIRMWARE_VERSION))
                next_hello = now + HELLO_PERIOD_S
            if not started:
                # Nothing is streamed before the host configured the board; then the robot is
                # held at its initial state until released (see _advance).
                if not self.configured:
                    self._poll_rx(0.02)
                    continue
                started = True
                self.started.set()
                self._emit_sample(self.sim.sample)
                next_tick = time.monotonic() + self.ts
                deadline = next_tick - (1.0 - self.answer_window) * self.ts
                continue
            if pending is None:
                if self.k >= self.max_steps:
                    if not self.done.is_set():
                        self.done_wall = time.monotonic()
                    self.done.set()
                    if not self.hold_after_end:
                        break
                    self._poll_rx(0.02)
                    continue
                answered = self.answered_seq == self.last_sensor_seq
                if self.mode == 'lockstep':
                    wait_end = now + self.lockstep_timeout_s
                    while (not answered and not self._stop.is_set()
                           and time.monotonic() < wait_end):
                        self._poll_rx(min(0.02, wait_end - time.monotonic()))
                        answered = self.answered_seq == self.last_sensor_seq
                    if not answered:
                        self.stats.lockstep_timeouts += 1
                elif not answered and now < deadline:
                    self._poll_rx(min(deadline - now, 0.02))
                    continue
                elif not answered:
                    self.stats.late_commands += 1
                if self._stop.is_set():
                    break
                pending = self._advance()
                continue
            if self.mode == 'realtime':
                if now < next_tick:
                    self._poll_rx(min(next_tick - now, 0.02))
                    continue
                next_tick += self.ts
                if next_tick < now - 5 * self.ts:  # we were starved: do not run a burst
                    next_tick = now + self.ts
                deadline = next_tick - (1.0 - self.answer_window) * self.ts
            self._emit_sample(pending)
            pending = None

    def _advance(self):
        """Next sample: failsafes, then the held sample 0 or one plant step with the PWM."""
        if not self.released.is_set():
            # Held at the initial state until the host answered ``release_after`` samples (the
            # graph is up and subscribed); then released: the episode's t = 0 is sample 0.
            with self._lock:
                self.applied_pwm = self._failsafes(time.monotonic())  # the motors run, held
                if self._answers < self.release_after:
                    self.hold_ticks += 1
                    return self.sim.sample
                self.released.set()
                self.release_wall = time.monotonic()
                self.release_ticks = self.hold_ticks
                self.state_log.append(self.sim.state)
                self.yaw_state_log.append(self._yaw_state())
        with self._lock:
            pwm = self._failsafes(time.monotonic())
            self.applied_pwm = pwm
            self.mode_log.append(int(self.hold_state.mode))
            self.tick_wall.append(time.monotonic())
            torque, yaw = motor_map.pwm_to_torques(pwm, self.wheel_speeds_radps(), self.motor,
                                                   self.motor_back_emf)
            self.torque_log.append(torque)
            self.yaw_torque_log.append(yaw)
            self.applied_pwm_log.append(pwm)
        sample = self.sim.step(torque, yaw)
        self.applied_log.append(float(self.sim.applied_torque_nm))
        self.applied_yaw_log.append(float(self.sim.applied_yaw_torque_nm))
        self.state_log.append(self.sim.state)
        self.yaw_state_log.append(self._yaw_state())
        self.k += 1
        if self.sim.fallen and self.fall_k is None:
            self.fall_k = self.k
        return sample

    def wheel_speeds_radps(self) -> tuple[float, float]:
        """True (left, right) wheel speeds relative to the body, rad/s (the motors' speeds).

        The axle midpoint's ``x_dot / r - theta_dot`` minus / plus the yaw part
        ``psi_dot D / (2 r)`` (equal wheels while the robot does not turn).
        """
        w = self.sim.wheel_rel_speed_radps
        turn = self.sim.yaw_rate_radps * self.scenario.plant.yaw_torque_gain
        return w - turn, w + turn

    def _yaw_state(self) -> tuple[float, float, float, float]:
        x, y = self.sim.position_xy_m
        return float(self.sim.yaw_rad), float(self.sim.yaw_rate_radps), float(x), float(y)

    def _drive_log(self, rows: int) -> dict[str, np.ndarray]:
        """The Trajectory's drive arrays for ``rows`` samples (a scenario with a drive profile).

        True yaw, yaw rate, world position and the yaw torques are the board's own. The profile is
        taken from the release (the HIL resets the drive node just before it, and the drive node
        plays the profile from its first sample after a reset): episode sample k is profile time
        ``k Ts``, to within the few held samples the reset precedes the release by.
        ``drive_ref`` is the profile shaped as the drive node does (default DriveLimits, the
        standing reference at the release, one shaper step per period) - a reconstruction; the
        measured yaw rate of the yaw loop is not known here (NaN).
        """
        from balancebot_control.drive import DriveLimits, VelocityShaper

        with self._lock:
            yaw = np.array(self.yaw_state_log[:rows], dtype=float).reshape(-1, 4)
            dtau = np.array(self.yaw_torque_log[:rows], dtype=float)
            dtau_app = np.array(self.applied_yaw_log[:rows], dtype=float)
        yaw_full = np.zeros((rows, 4))
        yaw_full[:len(yaw)] = yaw
        cmd = np.array([self.scenario.drive_command_at(k * self.ts) for k in range(rows)],
                       dtype=float).reshape(rows, 2)
        shaper = VelocityShaper(DriveLimits(), x_ref0_m=float(self.scenario.x_ref_m))
        refs = []
        for i in range(rows):
            if i > 0:
                speed, rate = self.scenario.drive_command_at(i * self.ts)
                shaper.update(speed, rate, self.ts)
            r = shaper.reference
            refs.append((r.x_m, r.x_dot_mps, r.yaw_rate_radps))
        out = {'drive_cmd': cmd, 'drive_ref': np.array(refs, dtype=float).reshape(rows, 3),
               'yaw_rad': yaw_full[:, 0], 'yaw_rate_radps': yaw_full[:, 1],
               'yaw_rate_meas_radps': np.full(rows, np.nan),
               'yaw_torque_cmd_nm': np.zeros(rows), 'yaw_torque_applied_nm': np.zeros(rows),
               'position_xy_m': yaw_full[:, 2:4].copy()}
        m = min(rows, len(dtau))
        out['yaw_torque_cmd_nm'][:m] = dtau[:m]
        out['yaw_torque_applied_nm'][:m] = dtau_app[:m]
        if self.fall_k is not None and rows:
            out['yaw_torque_cmd_nm'][-1] = out['yaw_torque_applied_nm'][-1] = 0.0
        return out

    def episode_log(self) -> dict[str, Any]:
        """The episode so far as the keyword arguments of ``balancebot_tuner.episode.Trajectory``.

        True states (m, m/s, rad, rad/s) per sample, ``t_s`` in s; ``torque_cmd_nm`` is the motor
        torque (N·m) the received PWM produced (the host's torque command after the motor map and
        the board's failsafes); ``estimate`` and ``controller_time_us`` are not known here (NaN).
        Plain arrays, so the driver package needs nothing above ``balancebot_control``; the HIL
        runner (``balancebot_bringup.hil``) builds the Trajectory from them. A scenario with a
        ``drive`` profile adds the drive arrays (:meth:`_drive_log`).
        """
        with self._lock:
            n_cmd = len(self.torque_log)
            states = np.array(self.state_log[:n_cmd + 1])
            torque = np.array(self.torque_log)
            applied = np.array(self.applied_log)
        fallen = self.fall_k is not None
        rows = (self.fall_k + 1) if fallen else min(n_cmd, self.max_steps)
        u_cmd = np.zeros(rows)
        u_app = np.zeros(rows)
        m = min(rows, n_cmd)
        u_cmd[:m], u_app[:m] = torque[:m], applied[:m]
        if fallen:
            u_cmd[-1] = u_app[-1] = 0.0  # the fall row carries no command
        log = {
            'scenario': self.scenario, 'controller_name': 'hil', 'seed': int(self.scenario.seed),
            't_s': np.arange(rows) * self.ts, 'state': states[:rows],
            'estimate': np.full((rows, 4), np.nan),
            'torque_cmd_nm': u_cmd, 'torque_applied_nm': u_app, 'fallen': fallen,
            'fall_time_s': None if not fallen else self.fall_k * self.ts,
            'controller_time_us': np.full(rows, np.nan),
            'final_state': states[-1] if len(states) else np.zeros(4)}
        if getattr(self.scenario, 'drive', ()):
            log.update(self._drive_log(rows))
        return log


def main(argv: list[str] | None = None) -> int:
    """CLI: run a simulated board on a pty until Ctrl-C (prints the port); 2 on an error."""
    from balancebot_sim.scenario import ScenarioError, load_scenario

    from balancebot_node_helpers import cli

    parser = cli.ArgumentParser(prog='sim_board',
                                description='simulated balancebot board on a pty')
    parser.add_argument('--scenario', default='case1')
    parser.add_argument('--mode', default='realtime', choices=('realtime', 'lockstep'))
    parser.add_argument('--link', default=None, help='symlink path for the pty slave')
    args = parser.parse_args(argv)

    def body() -> int:
        board = SimBoard(load_scenario(args.scenario), mode=args.mode, link_path=args.link,
                         max_steps=sys.maxsize)
        board.start()
        print(f'simulated board on {board.port} ({args.mode}); Ctrl-C to stop', flush=True)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
        finally:
            board.stop()
        return 0

    return cli.run_cli('sim_board', body, (SimBoardError, ScenarioError))


if __name__ == '__main__':
    sys.exit(main())
