"""Message <-> number conversions shared by the balancebot nodes (thin, no state).

Stamps are the pairing key of the whole graph: every message derived from sensor sample k carries
the stamp of sample k, and nodes pair inputs by comparing :func:`stamp_key` values (integer
nanoseconds), never floats. Tilt travels as a pitch-only quaternion about +y (REP-103: positive
when the body top leans forward).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from balancebot_node_helpers.node_main import run_node  # re-exported for the control nodes
from numpy.typing import NDArray

__all__ = ['run_node']

WHEEL_JOINTS = ('left_wheel_joint', 'right_wheel_joint')
IMU_FRAME = 'imu_link'
BASE_FRAME = 'base_link'
#: Variance reported for the unobserved roll and yaw in ``imu/data`` (rad^2): "unknown".
UNOBSERVED_VARIANCE = 1.0e6


class ConversionError(ValueError):
    """A message cannot be converted (the message names the field)."""


def seconds_to_ns(t_s: float) -> int:
    """Sample time in s -> integer nanoseconds (rounded, so k*Ts sums map to one stamp)."""
    return round(float(t_s) * 1e9)


def set_stamp(header: Any, t_ns: int) -> None:
    """Write integer nanoseconds into a ``std_msgs/Header``."""
    header.stamp.sec, header.stamp.nanosec = divmod(int(t_ns), 1_000_000_000)


def stamp_key(header: Any) -> int:
    """Header stamp -> integer nanoseconds (the pairing key)."""
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def stamp_seconds(header: Any) -> float:
    """Header stamp -> seconds (float)."""
    return stamp_key(header) * 1e-9


def pitch_to_quaternion(theta_rad: float) -> tuple[float, float, float, float]:
    """Pitch about +y -> unit quaternion ``(x, y, z, w)`` that decodes back to exactly ``theta``.

    ``y = sin(theta/2)`` is nudged by a few ulps (the quaternion stays unit to ~1e-16) until
    :func:`quaternion_to_pitch` returns ``theta_rad`` bit for bit, so the tilt crosses the graph
    without float noise (the lockstep graph reproduces the core runner exactly). Exact for every
    normal float; a subnormal tilt (< 2.2e-308 rad) may come back one step of 5e-324 off.
    """
    theta = float(theta_rad)
    half = 0.5 * theta
    y, w = math.sin(half), math.cos(half)
    if not math.isfinite(theta) or abs(theta) >= 0.5 * math.pi:
        return 0.0, y, 0.0, w
    for _ in range(16):
        got = quaternion_to_pitch(0.0, y, 0.0, w)
        if got == theta:
            break
        y = math.nextafter(y, math.inf if got < theta else -math.inf)
    return 0.0, y, 0.0, w


def quaternion_to_pitch(x: float, y: float, z: float, w: float) -> float:
    """Quaternion -> pitch about +y (rad).

    Pitch-only quaternions (x = z = 0) decode as ``2 atan2(y, w)``; general ones as the ZYX Euler
    pitch ``asin(2 (w y - z x))``.
    """
    if x == 0.0 and z == 0.0:
        return 2.0 * math.atan2(y, w)
    sinp = 2.0 * (w * y - z * x)
    return math.asin(max(-1.0, min(1.0, sinp)))


def grid_seconds(t_ns: int, grid_s: float) -> float:
    """Stamp -> seconds; with ``grid_s`` > 0 the sample time ``k * grid_s`` (k = nearest index).

    The simulated plant stamps sample k with ``k * Ts`` (computed in float as ``k * Ts``);
    recomputing that float here gives the same dt as the core runner bit for bit. ``grid_s`` = 0
    returns the stamp as is (real hardware).
    """
    if grid_s > 0.0:
        return round(t_ns / (grid_s * 1e9)) * grid_s
    return t_ns * 1e-9


def imu_arrays(msg: Any) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``sensor_msgs/Imu`` -> ``(accel m/s^2 (3,), gyro rad/s (3,))``."""
    a = msg.linear_acceleration
    g = msg.angular_velocity
    return (np.array([a.x, a.y, a.z], dtype=np.float64),
            np.array([g.x, g.y, g.z], dtype=np.float64))


def imu_pitch(msg: Any) -> tuple[float, float]:
    """Filtered ``imu/data`` -> ``(theta rad, theta_dot rad/s)``."""
    q = msg.orientation
    return quaternion_to_pitch(q.x, q.y, q.z, q.w), float(msg.angular_velocity.y)


def fill_filtered_imu(msg: Any, theta_rad: float, theta_dot_radps: float,
                      angle_var: float, rate_var: float, *,
                      gyro_covariance: Any = None) -> None:
    """Write the filtered pitch, its rate and their variances into ``sensor_msgs/Imu``.

    Orientation covariance: roll and yaw unobserved (:data:`UNOBSERVED_VARIANCE`), pitch
    ``angle_var``. Angular-velocity covariance (3x3, row-major): x and z are the raw gyro axes
    passed through, so their rows/columns are those of ``gyro_covariance`` (the raw message's;
    zeros = unknown); the y row and column are the filtered rate's: ``rate_var`` on the diagonal,
    0 off it (the bias-corrected rate is a filter output, not the raw y axis).
    """
    qx, qy, qz, qw = pitch_to_quaternion(theta_rad)
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = qx, qy, qz, qw
    msg.angular_velocity.y = float(theta_dot_radps)
    cov = [0.0] * 9
    cov[0] = cov[8] = UNOBSERVED_VARIANCE
    cov[4] = max(float(angle_var), 0.0)
    msg.orientation_covariance = cov
    gcov = [0.0] * 9 if gyro_covariance is None else [float(v) for v in gyro_covariance]
    for i in (1, 3, 5, 7):
        gcov[i] = 0.0
    gcov[4] = max(float(rate_var), 0.0)
    msg.angular_velocity_covariance = gcov


def joint_arrays(msg: Any) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``sensor_msgs/JointState`` -> ``(angles rad (2,), velocities rad/s (2,))`` left, right.

    Joints are looked up by name (order-independent); raises :class:`ConversionError` when a wheel
    joint or its position/velocity is missing.
    """
    names = list(msg.name)
    pos = list(msg.position)
    vel = list(msg.velocity)
    angles = np.empty(2)
    rates = np.empty(2)
    for i, joint in enumerate(WHEEL_JOINTS):
        try:
            j = names.index(joint)
        except ValueError:
            msg_ = f'joint_states has no {joint!r} (names: {names})'
            raise ConversionError(msg_) from None
        if j >= len(pos) or j >= len(vel):
            msg_ = f'joint_states lacks position/velocity for {joint!r}'
            raise ConversionError(msg_)
        angles[i] = pos[j]
        rates[i] = vel[j]
    return angles, rates


def wrench_torque(msg: Any) -> float:
    """``geometry_msgs/WrenchStamped`` -> torque.y (N*m)."""
    return float(msg.wrench.torque.y)


def wrench_yaw_torque(msg: Any) -> float:
    """``geometry_msgs/WrenchStamped`` -> torque.z, the yaw torque ``tau_R - tau_L`` (N*m)."""
    return float(msg.wrench.torque.z)


def make_wrench(t_ns: int, torque_y: float, frame_id: str = BASE_FRAME, *,
                torque_z: float = 0.0) -> Any:
    """Build a ``geometry_msgs/WrenchStamped`` with torque.y (total), torque.z (yaw), a stamp.

    The wheel command convention (docs/hardware.md): torque.y = total wheel torque
    ``tau_L + tau_R``, torque.z = yaw torque ``tau_R - tau_L`` (N*m, + turns left).
    """
    from geometry_msgs.msg import WrenchStamped

    out = WrenchStamped()
    set_stamp(out.header, t_ns)
    out.header.frame_id = frame_id
    out.wrench.torque.y = float(torque_y)
    out.wrench.torque.z = float(torque_z)
    return out


def all_finite(*values: Any) -> bool:
    """True when every value (scalars or arrays) is finite."""
    return all(bool(np.all(np.isfinite(np.asarray(v, dtype=np.float64)))) for v in values)


def controller_rng_for(seed: int) -> Any:
    """The controller generator of episode ``seed`` (same stream as the episode runner)."""
    import numpy as np

    return np.random.default_rng(np.random.SeedSequence(int(seed)).spawn(1)[0])


def load_node_scenario(name: str, seed: int) -> Any:
    """Scenario used by the controller nodes for model constants (seed applied if >= 0)."""
    from balancebot_sim.scenario import load_scenario

    return load_scenario(name, {'seed': int(seed)} if seed >= 0 else None)


# -- node helpers (descriptors, QoS, main idiom); rclpy is imported lazily ------------------------

def float_descriptor(description: str, lo: float, hi: float, read_only: bool = False) -> Any:
    """``ParameterDescriptor`` for a double in ``[lo, hi]`` (rclpy enforces the range)."""
    from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor

    return ParameterDescriptor(description=description, read_only=read_only,
                               floating_point_range=[FloatingPointRange(from_value=float(lo),
                                                                        to_value=float(hi))])


def int_descriptor(description: str, lo: int, hi: int, read_only: bool = False) -> Any:
    """``ParameterDescriptor`` for an integer in ``[lo, hi]``."""
    from rcl_interfaces.msg import IntegerRange, ParameterDescriptor

    return ParameterDescriptor(description=description, read_only=read_only,
                               integer_range=[IntegerRange(from_value=int(lo), to_value=int(hi),
                                                           step=1)])


def descriptor(description: str, read_only: bool = False) -> Any:
    """``ParameterDescriptor`` without a range (strings, bools)."""
    from rcl_interfaces.msg import ParameterDescriptor

    return ParameterDescriptor(description=description, read_only=read_only)


def command_qos() -> Any:
    """Reliable, depth 10: commands and branch outputs."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def latched_qos() -> Any:
    """Reliable, transient-local, depth 1: status topics."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def steady_clock() -> Any:
    """Wall (steady) clock for watchdogs and stale-input timers, independent of /clock."""
    from rclpy.clock import Clock, ClockType

    return Clock(clock_type=ClockType.STEADY_TIME)


class StampCache:
    """Small stamp -> value cache (pairing inputs and answering repeated stamps idempotently)."""

    def __init__(self, size: int = 64) -> None:
        from collections import OrderedDict

        self._data: OrderedDict[int, Any] = OrderedDict()
        self._size = int(size)

    def put(self, key: int, value: Any) -> None:
        """Store ``value`` under stamp ``key`` (oldest entries drop out)."""
        self._data[key] = value
        self._data.move_to_end(key)
        while len(self._data) > self._size:
            self._data.popitem(last=False)

    def get(self, key: int) -> Any:
        """The value stored under ``key`` or None."""
        return self._data.get(key)

    def pop(self, key: int) -> Any:
        """Remove and return the value under ``key`` (None if absent)."""
        return self._data.pop(key, None)

    def clear(self) -> None:
        """Forget everything."""
        self._data.clear()

    def drop_older(self, key: int) -> None:
        """Forget every entry with a stamp older than ``key``."""
        for k in [k for k in self._data if k < key]:
            del self._data[k]

    def __contains__(self, key: object) -> bool:
        return key in self._data

    def __len__(self) -> int:
        return len(self._data)


class PairedInputs:
    """Pair the messages of several inputs by stamp and answer each stamp exactly once.

    ``offer(slot, key, value)`` stores one input; when every slot holds a value for ``key``,
    ``compute(key, values)`` is called and its result published (and cached). The newest answered
    stamp arriving again is answered from the cache (the lockstep plant re-sends the current
    sample); a stamp older than the newest answer means the source restarted its episode (time
    went backwards): ``on_restart()`` is called and the pairing starts afresh. One stream's
    messages arrive in order (DDS), so an older stamp cannot be a late message of this episode.
    """

    def __init__(self, slots: tuple[str, ...], compute: Any, publish: Any, warn: Any, *,
                 on_restart: Any = None, size: int = 64) -> None:
        import time

        self._now = time.monotonic
        self.slots = tuple(slots)
        self._compute = compute
        self._publish = publish
        self._warn = warn
        self._on_restart = on_restart
        self._pending: dict[int, dict[str, Any]] = {}
        self._arrival: dict[int, float] = {}
        self.answers = StampCache(size)
        self.first_key: int | None = None
        self.last_key: int | None = None

    def reset(self) -> None:
        """Forget pending inputs, answers and the episode start."""
        self._pending.clear()
        self._arrival.clear()
        self.answers.clear()
        self.first_key = None
        self.last_key = None

    def offer(self, slot: str, key: int, value: Any) -> None:
        """Store one input value for stamp ``key`` (see class docstring)."""
        if self.last_key is not None:
            if key == self.last_key:
                cached = self.answers.get(key)
                if cached is not None:
                    self._publish(cached)
                return
            if key < self.last_key:
                # Time went backwards: the source restarted its episode (plant ~/reset).
                self.reset()
                if self._on_restart is not None:
                    self._on_restart()
        parts = self._pending.setdefault(key, {})
        self._arrival.setdefault(key, self._now())
        parts[slot] = value
        if len(parts) < len(self.slots):
            return
        del self._pending[key]
        del self._arrival[key]
        try:
            out = self._compute(key, parts)
        except Exception as exc:
            self._warn(f'stamp {key * 1e-9:.6f} s skipped: {exc}')
            return
        if out is None:
            return
        self.answer(key, out)

    def answer(self, key: int, out: Any) -> None:
        """Record and publish the answer for ``key``; older pending inputs are dropped."""
        self.answers.put(key, out)
        if self.first_key is None:
            self.first_key = key
        self.last_key = key
        for k in [k for k in self._pending if k < key]:
            del self._pending[k]
            del self._arrival[k]
        self._publish(out)

    def expired(self, timeout_s: float) -> list[int]:
        """Pending stamps whose first input arrived more than ``timeout_s`` ago (removed)."""
        now = self._now()
        old = sorted(k for k, t in self._arrival.items() if now - t > timeout_s)
        for k in old:
            del self._pending[k]
            del self._arrival[k]
        return old

    def pending_slots(self, key: int) -> list[str]:
        """Slots still missing for a pending stamp (all slots if unknown)."""
        parts = self._pending.get(key, {})
        return [s for s in self.slots if s not in parts]


class SampleInputsMixin:
    """Callbacks shared by the nodes that pair ``imu/data`` with ``joint_states`` by stamp.

    The node sets ``self._pairs`` (a :class:`PairedInputs` with slots ``imu`` and, if it
    subscribes them, ``joints``) and ``self._scenario``; the mixin needs ``get_logger`` and
    ``get_parameter`` from ``rclpy.node.Node`` (listed after it in the bases) and imports no rclpy.
    """

    _pairs: PairedInputs
    _scenario: Any

    def _warn(self, text: str) -> None:
        """Throttled warning (1 s): callbacks never throw, they warn and skip the sample."""
        self.get_logger().warning(text, throttle_duration_sec=1.0)  # type: ignore[attr-defined]

    def _on_imu(self, msg: Any) -> None:
        value = imu_pitch(msg)
        if not all_finite(value):
            # Skipped, never fed to the core: one NaN would poison the adapted parameters.
            self._warn(f'imu/data stamped {stamp_seconds(msg.header):.6f} s skipped: '
                       f'non-finite tilt or rate {value}')
            return
        self._pairs.offer('imu', stamp_key(msg.header), value)

    def _on_joints(self, msg: Any) -> None:
        try:
            value = joint_arrays(msg)
        except ValueError as exc:
            self._warn(str(exc))
            return
        if not all_finite(*value):
            self._warn(f'joint_states stamped {stamp_seconds(msg.header):.6f} s skipped: '
                       f'non-finite wheel angle or rate {[list(v) for v in value]}')
            return
        self._pairs.offer('joints', stamp_key(msg.header), value)

    def episode_seed(self) -> int:
        """Seed of the controller generator: the ``seed`` parameter, or the scenario's."""
        seed = int(self.get_parameter('seed').value)  # type: ignore[attr-defined]
        return int(self._scenario.seed) if seed < 0 else seed
