"""Driving on ROS: Twist / Odometry / WrenchStamped <-> drive numbers, and followers (no rclpy).

Topics (docs/driving.md):

* ``cmd_vel`` (geometry_msgs/Twist): ``linear.x`` forward speed (m/s), ``angular.z`` yaw rate
  (rad/s, positive turns left, REP-103); the other four components are ignored (a differential
  drive cannot follow them). :func:`twist_command` refuses non-finite values and values beyond
  the physical bounds of a command (:data:`COMMAND_SPEED_BOUND_MPS`, 2 m/s, and
  :data:`COMMAND_YAW_RATE_BOUND_RADPS`, 360 deg/s: the bounds of the scenario's drive commands);
  within them, the drive node's shaper clips to its (smaller) limits.
* ``drive/reference`` (nav_msgs/Odometry, frame ``odom``, child ``base_link``, stamp = the sensor
  sample's): ``pose.pose.position.x`` = x_ref (m), ``twist.twist.linear.x`` = v_ref (m/s),
  ``twist.twist.angular.z`` = yaw-rate reference (rad/s); orientation identity, covariances 0
  (a set point, not an estimate).
* ``yaw_torque_cmd`` (geometry_msgs/WrenchStamped, frame ``base_link``): ``wrench.torque.z`` =
  ``dtau = tau_R - tau_L`` (N*m, positive turns left), same stamp.

:class:`DriveFollower` is what the controller nodes (branch, classical) do with
``drive/reference``: per sensor sample (stamp) the reference of the same stamp; a sample whose
reference has not come yet waits for it (the node bounds the wait in wall time and then takes
the newest; after such a timeout the next samples take the newest at once, until a reference
comes again); once the newest reference is older than ``stale_s`` (0.5 s of sample time) it holds
the last x_ref with v_ref = 0 (never a jump back to the parameter reference). Before the first
reference of an episode it answers None: the node behaves exactly as without a drive node.
:class:`StampedValue` is the same idea for ``yaw_torque_cmd`` in the classical node: the value of
the sample's stamp, else the newest younger than ``stale_s``, else 0.
"""

from __future__ import annotations

import math
from typing import Any

from balancebot_control.drive import (
    MAX_SPEED_BOUND_MPS,
    MAX_YAW_RATE_BOUND_DPS,
    DriveReference,
)
from balancebot_control.ros_conversions import BASE_FRAME, StampCache, set_stamp

#: Bounds of an acceptable cmd_vel (beyond: dropped as invalid, not clipped).
COMMAND_SPEED_BOUND_MPS = MAX_SPEED_BOUND_MPS
COMMAND_YAW_RATE_BOUND_RADPS = math.radians(MAX_YAW_RATE_BOUND_DPS)
ODOM_FRAME = 'odom'
#: Age (sample time) beyond which a drive reference or yaw torque is stale, s.
STALE_S = 0.5
#: Returned by :meth:`DriveFollower.reference` when the sample's reference should be waited for.
WAIT = 'wait'


class DriveRosError(ValueError):
    """A drive message cannot be used (the message names the field and value)."""


def twist_command(msg: Any) -> tuple[float, float]:
    """``geometry_msgs/Twist`` -> ``(speed m/s, yaw rate rad/s)`` (:class:`DriveRosError`)."""
    speed = float(msg.linear.x)
    yaw_rate = float(msg.angular.z)
    if not (math.isfinite(speed) and math.isfinite(yaw_rate)):
        text = f'cmd_vel must be finite, got linear.x {speed!r}, angular.z {yaw_rate!r}'
        raise DriveRosError(text)
    if abs(speed) > COMMAND_SPEED_BOUND_MPS:
        text = (f'cmd_vel linear.x must be within +-{COMMAND_SPEED_BOUND_MPS:g} m/s, '
                f'got {speed!r}')
        raise DriveRosError(text)
    if abs(yaw_rate) > COMMAND_YAW_RATE_BOUND_RADPS:
        text = (f'cmd_vel angular.z must be within +-{COMMAND_YAW_RATE_BOUND_RADPS:.4f} rad/s '
                f'({MAX_YAW_RATE_BOUND_DPS:g} deg/s), got {yaw_rate!r}')
        raise DriveRosError(text)
    return speed, yaw_rate


def fill_drive_reference(msg: Any, t_ns: int, ref: DriveReference,
                         frame_id: str = ODOM_FRAME, child_frame_id: str = BASE_FRAME) -> None:
    """Write ``ref`` into ``nav_msgs/Odometry`` (layout: module docstring)."""
    set_stamp(msg.header, t_ns)
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    msg.pose.pose.position.x = float(ref.x_m)
    msg.pose.pose.orientation.w = 1.0
    msg.twist.twist.linear.x = float(ref.x_dot_mps)
    msg.twist.twist.angular.z = float(ref.yaw_rate_radps)


def make_drive_reference(t_ns: int, ref: DriveReference, frame_id: str = ODOM_FRAME) -> Any:
    """A ``nav_msgs/Odometry`` ``drive/reference`` message for stamp ``t_ns``."""
    from nav_msgs.msg import Odometry

    msg = Odometry()
    fill_drive_reference(msg, t_ns, ref, frame_id)
    return msg


def drive_reference(msg: Any) -> DriveReference:
    """``drive/reference`` (nav_msgs/Odometry) -> :class:`DriveReference`; must be finite."""
    ref = DriveReference(float(msg.pose.pose.position.x), float(msg.twist.twist.linear.x),
                         float(msg.twist.twist.angular.z))
    if not all(math.isfinite(v) for v in (ref.x_m, ref.x_dot_mps, ref.yaw_rate_radps)):
        text = f'drive/reference must be finite, got {ref}'
        raise DriveRosError(text)
    return ref


def make_yaw_wrench(t_ns: int, yaw_torque_nm: float, frame_id: str = BASE_FRAME) -> Any:
    """A ``geometry_msgs/WrenchStamped`` with torque.z = ``dtau`` (N*m) and the given stamp."""
    from geometry_msgs.msg import WrenchStamped

    out = WrenchStamped()
    set_stamp(out.header, t_ns)
    out.header.frame_id = frame_id
    out.wrench.torque.z = float(yaw_torque_nm)
    return out


def yaw_torque(msg: Any) -> float:
    """``yaw_torque_cmd`` -> torque.z (N*m); must be finite."""
    value = float(msg.wrench.torque.z)
    if not math.isfinite(value):
        text = f'yaw_torque_cmd torque.z must be finite, got {value!r}'
        raise DriveRosError(text)
    return value


def _stale_ns(stale_s: float) -> int:
    value = float(stale_s)
    if not (math.isfinite(value) and value > 0.0):
        text = f'stale_s must be a finite number > 0, got {stale_s!r}'
        raise DriveRosError(text)
    return round(value * 1e9)


class DriveFollower:
    """Per-sample ``(x_ref, v_ref)`` from the ``drive/reference`` stream (see module docstring).

    Keys are integer-nanosecond stamps (``ros_conversions.stamp_key``). Pure bookkeeping, no
    clock: the node decides how long a sample may wait (``force``).
    """

    def __init__(self, stale_s: float = STALE_S, size: int = 256) -> None:
        self.stale_ns = _stale_ns(stale_s)
        self._size = int(size)
        self._refs: dict[int, tuple[float, float]] = {}
        self.newest_key: int | None = None
        self._newest: tuple[float, float] = (0.0, 0.0)
        self.received = 0

    def reset(self) -> None:
        """A new episode: forget every reference (None until the next one)."""
        self._refs.clear()
        self.newest_key = None
        self.received = 0

    @property
    def active(self) -> bool:
        """True once a reference arrived this episode."""
        return self.newest_key is not None

    def offer(self, key: int, x_m: float, v_mps: float) -> None:
        """Store the reference stamped ``key``."""
        self._refs[key] = (float(x_m), float(v_mps))
        if len(self._refs) > self._size:
            del self._refs[min(self._refs)]
        self.received += 1
        if self.newest_key is None or key >= self.newest_key:
            self.newest_key = key
            self._newest = (float(x_m), float(v_mps))

    def stale(self, key: int) -> bool:
        """True when the newest reference is more than ``stale_s`` older than sample ``key``."""
        return self.newest_key is not None and key - self.newest_key > self.stale_ns

    def reference(self, key: int, force: bool = False) -> tuple[float, float] | str | None:
        """``(x_ref, v_ref)`` for sample ``key``, None (no reference yet) or :data:`WAIT`.

        The reference of the same stamp; when it is missing: stale -> ``(x_last, 0)``; not
        stale -> :data:`WAIT`, or with ``force`` the newest reference at or before ``key``.
        """
        if self.newest_key is None:
            return None
        if key < self.newest_key - self.stale_ns:
            # References from far ahead of the sample: the samples restarted their episode and
            # the drive node has not yet: forget them (None until the new episode's come).
            self.reset()
            return None
        exact = self._refs.get(key)
        if exact is not None:
            return exact
        if self.stale(key):
            return self._newest[0], 0.0
        if key < self.newest_key:
            # A later sample's reference came but not this one's: it will not come (in order).
            force = True
        if not force:
            return WAIT
        return self._closest(key)

    def _closest(self, key: int) -> tuple[float, float]:
        older = [k for k in self._refs if k <= key]
        return self._refs[max(older)] if older else self._newest


class StampedValue:
    """A scalar stream by stamp: the sample's own value, else the newest fresh one, else 0."""

    def __init__(self, stale_s: float = STALE_S, size: int = 64) -> None:
        self.stale_ns = _stale_ns(stale_s)
        self._values = StampCache(size)
        self.newest_key: int | None = None
        self._newest = 0.0

    def reset(self) -> None:
        """Forget everything (a new episode)."""
        self._values.clear()
        self.newest_key = None
        self._newest = 0.0

    def offer(self, key: int, value: float) -> None:
        """Store the value stamped ``key``."""
        self._values.put(key, float(value))
        if self.newest_key is None or key >= self.newest_key:
            self.newest_key = key
            self._newest = float(value)

    def value(self, key: int) -> float:
        """The value for sample ``key`` (rule: class docstring)."""
        exact = self._values.get(key)
        if exact is not None:
            return exact
        if self.newest_key is None or abs(key - self.newest_key) > self.stale_ns:
            return 0.0
        return self._newest



class DriveInputsMixin:
    """The controller nodes' side of ``drive/reference`` (branch, classical; module docstring).

    The node calls :meth:`init_drive` after creating ``self._pairs`` (a
    :class:`~balancebot_control.ros_conversions.PairedInputs` whose ``compute`` is
    :meth:`_compute`) and implements ``_compute_sample(key, parts, drive)``, where ``drive`` is
    ``(x_ref, v_ref)`` or None (no reference this episode: today's behaviour). A sample whose
    reference has not come yet waits (its inputs kept) until it comes or ``drive_wait_s`` of wall
    time passed (then the newest is used). No timer exists before the first reference: a graph
    without a drive node is unchanged. Needs rclpy's ``Node`` after it in the bases.
    """

    _pairs: Any

    def init_drive(self) -> None:
        """Declare ``drive_timeout_s`` / ``drive_wait_s`` and subscribe ``drive/reference``."""
        import time

        from nav_msgs.msg import Odometry

        from balancebot_control.ros_conversions import command_qos, float_descriptor

        node: Any = self
        node.declare_parameter('drive_timeout_s', STALE_S, float_descriptor(
            'drive/reference older than this (sample time) is stale: hold the last x_ref with '
            'v_ref 0, s.', 0.01, 60.0, read_only=True))
        node.declare_parameter('drive_wait_s', 0.02, float_descriptor(
            "Wall time a sample waits for its stamp's drive/reference once references flow "
            '(then the newest is used), s; the bringup sets a longer one in lockstep.',
            0.0, 60.0, read_only=True))
        self._drive = DriveFollower(float(node.get_parameter('drive_timeout_s').value))
        self._drive_wait_s = float(node.get_parameter('drive_wait_s').value)
        self._drive_waiting: dict[int, tuple[dict[str, Any], float]] = {}
        self._drive_now = time.monotonic
        self._drive_timer: Any = None
        self._drive_missing = False
        self.drive_late = 0
        self._drive_sub = node.create_subscription(Odometry, 'drive/reference',
                                                   self._on_drive_reference, command_qos())

    def _compute(self, key: int, parts: dict[str, Any]) -> Any:
        # After a wait timed out, the next samples do not wait until a reference comes again
        # (a dead drive node delays one sample by drive_wait_s, not every one until stale).
        drive = self._drive.reference(key, force=self._drive_missing)
        if drive == WAIT:
            waited = self._drive_waiting.get(key)
            self._drive_waiting[key] = (parts, waited[1] if waited else self._drive_now())
            return None
        return self._compute_sample(key, parts, drive)

    def _compute_sample(self, key: int, parts: dict[str, Any],
                        drive: tuple[float, float] | None) -> Any:
        raise NotImplementedError

    def _resolve_drive(self, key: int, force: bool) -> None:
        parts, _ = self._drive_waiting.pop(key)
        drive = self._drive.reference(key, force=force)
        if drive == WAIT:          # cannot happen with force; keep the sample just in case
            return
        try:
            out = self._compute_sample(key, parts, drive)
        except Exception as exc:
            self._warn(f'stamp {key * 1e-9:.6f} s skipped: {exc}')  # type: ignore[attr-defined]
            return
        if out is not None:
            self._pairs.answer(key, out)

    def _on_drive_reference(self, msg: Any) -> None:
        from balancebot_control.ros_conversions import stamp_key

        try:
            ref = drive_reference(msg)
        except DriveRosError as exc:
            self._warn(f'{exc}: skipped')  # type: ignore[attr-defined]
            return
        key = stamp_key(msg.header)
        if self._drive.newest_key is not None and key < self._drive.newest_key:
            self._drive.reset()            # the drive node restarted its episode
        self._drive.offer(key, ref.x_m, ref.x_dot_mps)
        self._drive_missing = False
        if self._drive_timer is None:
            from balancebot_control.ros_conversions import steady_clock

            period = min(0.05, max(0.005, 0.5 * self._drive_wait_s))
            self._drive_timer = self.create_timer(  # type: ignore[attr-defined]
                period, self._on_drive_wait_check, clock=steady_clock())
        for k in sorted(k for k in self._drive_waiting if k <= key):
            self._resolve_drive(k, force=False)

    def _on_drive_wait_check(self) -> None:
        now = self._drive_now()
        late = sum(now - since > self._drive_wait_s for _, since in self._drive_waiting.values())
        if not late:
            return
        self.drive_late += late
        self._drive_missing = True
        # Every waiting sample goes now, in stamp order: the later ones must not come after the
        # samples that _compute answers at once from here on (controllers step in order).
        for k in sorted(self._drive_waiting):
            self._resolve_drive(k, force=True)

    def drive_restart(self) -> None:
        """A new episode of the samples: forget the waiting ones (references reset themselves)."""
        self._drive_waiting.clear()
        self._drive_missing = False
