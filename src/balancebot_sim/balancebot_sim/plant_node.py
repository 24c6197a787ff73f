"""ROS 2 plant node: wraps :class:`balancebot_sim.simulator.Simulator` (the very same core).

Publishes the MPU6050 stream ``imu/data_raw`` (sensor_msgs/Imu), the encoders ``joint_states``
(sensor_msgs/JointState; none when the scenario has ``sensors.encoders: false``, the paper's
encoder-less prototype: balancebot_control's ``wheel_estimator`` node then publishes estimated
ones), ``/clock`` (sample time), ``~/ground_truth`` (nav_msgs/Odometry: the sagittal state and
the yaw, :func:`odometry_msg_from_state`), ``~/ground_truth_pose`` (geometry_msgs/PoseStamped,
frame ``odom``: the world position x, y of the axle midpoint in the start frame and the yaw, for
the top-down path), ``~/applied_torque`` (geometry_msgs/WrenchStamped, torque after the actuator
model: torque.y total, torque.z yaw) and the latched ``~/episode_status`` (std_msgs/String, one
JSON object); consumes ``wheel_torque_cmd`` (geometry_msgs/WrenchStamped, torque.y = total wheel
torque ``tau_L + tau_R``, torque.z = yaw torque ``tau_R - tau_L``, N*m, + turns left; both into
``Simulator.step(total, yaw)``; torque.z = 0 is the planar plant of before, bit for bit). Sample k
is stamped with its sample time k*Ts; the command answering it must carry the same stamp. A
command with a non-finite torque.y or torque.z is ignored (throttled warning).

Modes (``mode``, read-only):

* ``lockstep``: sample k+1 is computed only once the command stamped k arrived (deterministic,
  faster than real time). If it does not arrive within ``resend_period_s`` (wall clock) sample k is
  published again (discovery, a lost best-effort message); downstream nodes answer a repeated
  stamp from their cache, so repeats never change the trajectory.
* ``realtime``: sample 0 is re-sent (as in lockstep) until its command arrives - the robot is held
  upright until the controller runs - then a wall-clock timer steps every Ts with the newest
  command; when no command newer than ``command_timeout_s`` exists the plant applies zero torque.

``~/reset`` (std_srvs/Trigger) restarts the episode from ``scenario``/``seed``/
``initial_tilt_deg``/``duration_s``. Sample-to-command latency (wall clock) is measured for every
answered sample (sample 0 excluded: it waits for the graph to start) and reported in the status.
The status is also published on ``/diagnostics`` (key/values, 1 s and at every change): ERROR
once the episode fell, WARN when realtime periods ran on zero torque (command timeouts) in the
last period, else OK. ``imu/data_raw`` carries the sensor model's noise variances (scenario
``noise.sensor_std``: gyro sigma^2 (rad/s)^2, accelerometer (sigma g)^2 (m/s^2)^2 per axis; the
quantization's LSB^2/12 is below 1e-6 of them and left out).
"""

from __future__ import annotations

import json
import math
import time
from collections import OrderedDict
from typing import Any

import numpy as np
from balancebot_node_helpers.node_main import run_node
from balancebot_node_helpers.parameters import NumericParametersMixin
from geometry_msgs.msg import PoseStamped, WrenchStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from balancebot_node_helpers import diagnostics
from balancebot_sim.scenario import Scenario, load_scenario
from balancebot_sim.simulator import SensorSample, Simulator

WHEEL_JOINTS = ('left_wheel_joint', 'right_wheel_joint')
MODES = ('lockstep', 'realtime')
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
COMMAND_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
# Ground truth and applied torque keep a history for late joiners (a recorder starting together
# with the plant still gets sample 0 even when DDS discovery takes seconds on a loaded machine:
# 1000 samples = a whole 10 s episode at 100 Hz).
TRUTH_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _set_stamp(header: Any, t_ns: int) -> None:
    header.stamp.sec, header.stamp.nanosec = divmod(int(t_ns), 1_000_000_000)


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def sample_stamp_ns(sample: SensorSample) -> int:
    """Sample time (s) -> integer stamp (ns), the pairing key of the graph."""
    return round(float(sample.t_s) * 1e9)


def imu_msg_from_sample(sample: SensorSample, frame_id: str = 'imu_link', *,
                        gyro_var: float = 0.0, accel_var: float = 0.0) -> Imu:
    """SensorSample -> raw ``sensor_msgs/Imu`` (no orientation: covariance[0] = -1).

    ``gyro_var`` ((rad/s)^2) and ``accel_var`` ((m/s^2)^2) fill the diagonals of the angular
    velocity and linear acceleration covariances (0: unknown).
    """
    msg = Imu()
    _set_stamp(msg.header, sample_stamp_ns(sample))
    msg.header.frame_id = frame_id
    msg.orientation_covariance[0] = -1.0
    for i in (0, 4, 8):
        msg.angular_velocity_covariance[i] = float(gyro_var)
        msg.linear_acceleration_covariance[i] = float(accel_var)
    g = np.asarray(sample.gyro_radps, dtype=np.float64)
    a = np.asarray(sample.accel_mps2, dtype=np.float64)
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = (float(v) for v in g)
    msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = (
        float(v) for v in a)
    return msg


def joint_state_msg_from_sample(sample: SensorSample) -> JointState:
    """SensorSample -> ``sensor_msgs/JointState`` (wheel angle relative to the body, rate)."""
    msg = JointState()
    _set_stamp(msg.header, sample_stamp_ns(sample))
    msg.header.frame_id = 'base_link'
    msg.name = list(WHEEL_JOINTS)
    msg.position = [float(v) for v in np.asarray(sample.wheel_angle_rad, dtype=np.float64)]
    msg.velocity = [float(v) for v in np.asarray(sample.wheel_velocity_rad_s, dtype=np.float64)]
    return msg


def pitch_quaternion_yw(theta: float) -> tuple[float, float]:
    """Pitch -> quaternion (y, w), y nudged so that ``2 atan2(y, w)`` returns ``theta`` exactly.

    Same encoding as balancebot_control.ros_conversions.pitch_to_quaternion (no float noise in
    the recorded ground truth).
    """
    y, w = math.sin(0.5 * theta), math.cos(0.5 * theta)
    if math.isfinite(theta) and abs(theta) < 0.5 * math.pi:
        for _ in range(16):
            got = 2.0 * math.atan2(y, w)
            if got == theta:
                break
            y = math.nextafter(y, math.inf if got < theta else -math.inf)
    return y, w


def world_speed(vx: float, vz: float, theta: float) -> float:
    """``base_link`` linear velocity (vx, vz) of the axle at pitch ``theta`` -> forward x_dot, m/s.

    base_link is pitched by theta about +y: world x = cos(theta) bx + sin(theta) bz.
    """
    return vx * math.cos(theta) + vz * math.sin(theta)


def body_velocity(x_dot: float, theta: float) -> tuple[float, float]:
    """Forward axle speed x_dot (m/s, world) -> its ``base_link`` components (vx, vz), m/s.

    ``(x_dot cos(theta), x_dot sin(theta))``, nudged by a few ulps (vz up to 8, vx up to 8 per vz)
    until :func:`world_speed` returns ``x_dot`` bit for bit, so the recorded ground truth still
    reproduces the core runner's state exactly (0 misses in 2e5 random draws over
    |theta| < 1.5 rad and |x_dot| 1e-9 .. 10 m/s; a miss keeps the unnudged pair).
    """
    c, s = math.cos(theta), math.sin(theta)
    vx0, vz0 = x_dot * c, x_dot * s
    if not (math.isfinite(vx0) and math.isfinite(vz0)):
        return vx0, vz0
    candidates = [vz0]
    up = down = vz0
    for _ in range(8):
        up, down = math.nextafter(up, math.inf), math.nextafter(down, -math.inf)
        candidates += [up, down]
    for vz in candidates:
        vx = vx0
        for _ in range(8):
            got = vx * c + vz * s
            if got == x_dot:
                return vx, vz
            vx = math.nextafter(vx, math.inf if (got < x_dot) == (c > 0.0) else -math.inf)
    return vx0, vz0


def yaw_pitch_quaternion(yaw: float, theta: float) -> tuple[float, float, float, float]:
    """``q_z(yaw) * q_y(theta)`` as ``(x, y, z, w)``; yaw wrapped to [-pi, pi].

    With ``yaw == 0`` exactly the pitch-only quaternion of :func:`pitch_quaternion_yw`
    (x = z = 0), so the planar ground truth is unchanged bit for bit.
    """
    y, w = pitch_quaternion_yw(theta)
    if yaw == 0.0:
        return 0.0, y, 0.0, w
    half = 0.5 * math.remainder(float(yaw), 2.0 * math.pi)
    sz, cz = math.sin(half), math.cos(half)
    return -sz * y, cz * y, sz * w, cz * w


def quaternion_yaw_pitch(x: float, y: float, z: float, w: float) -> tuple[float, float]:
    """Inverse of :func:`yaw_pitch_quaternion`: ``(yaw, theta)``, rad (exact when yaw is 0)."""
    if x == 0.0 and z == 0.0:
        return 0.0, 2.0 * math.atan2(y, w)
    yaw = 2.0 * math.atan2(z, w)   # w = cos(yaw/2) cos(theta/2) >= 0 for |yaw|, |theta| <= pi
    sz, cz = math.sin(0.5 * yaw), math.cos(0.5 * yaw)
    return yaw, 2.0 * math.atan2(cz * y - sz * x, cz * w + sz * z)


def odometry_msg_from_state(t_ns: int, state: Any, yaw_rad: float = 0.0,
                            yaw_rate_radps: float = 0.0) -> Odometry:
    """True state [x, x_dot, theta, theta_dot] and the yaw -> ``nav_msgs/Odometry`` (ground truth).

    Pose in ``odom``: position.x = the SAGITTAL x (the distance rolled along the heading, what
    the controllers regulate and the tuner scores; the world path is ``~/ground_truth_pose``),
    orientation ``q_z(yaw) q_y(theta)`` (:func:`yaw_pitch_quaternion`). Twist in
    ``child_frame_id`` = ``base_link`` as nav_msgs/Odometry defines it: linear = the axle velocity
    in the pitched body frame (:func:`body_velocity`; the yaw does not change it, the axle moves
    along the heading), angular.y = theta_dot (about +y in both frames) and angular.z = the yaw
    rate psi_dot itself (the drive contract; its exact base_link component would be
    ``psi_dot cos(theta)``, angular.x ``-psi_dot sin(theta)``, left 0 here).
    :func:`odometry_state` and :func:`odometry_yaw` decode it (exactly while the yaw is 0).
    """
    x, x_dot, theta, theta_dot = (float(v) for v in state)
    msg = Odometry()
    _set_stamp(msg.header, t_ns)
    msg.header.frame_id = 'odom'
    msg.child_frame_id = 'base_link'
    msg.pose.pose.position.x = x
    o = msg.pose.pose.orientation
    o.x, o.y, o.z, o.w = yaw_pitch_quaternion(float(yaw_rad), theta)
    msg.twist.twist.linear.x, msg.twist.twist.linear.z = body_velocity(x_dot, theta)
    msg.twist.twist.angular.y = theta_dot
    msg.twist.twist.angular.z = float(yaw_rate_radps)
    return msg


def odometry_state(msg: Any) -> tuple[float, float, float, float]:
    """Ground-truth ``nav_msgs/Odometry`` -> [x, x_dot, theta, theta_dot] (exact inverse)."""
    q = msg.pose.pose.orientation
    _, theta = quaternion_yaw_pitch(q.x, q.y, q.z, q.w)
    twist = msg.twist.twist
    return (float(msg.pose.pose.position.x),
            world_speed(float(twist.linear.x), float(twist.linear.z), theta), theta,
            float(twist.angular.y))


def odometry_yaw(msg: Any) -> tuple[float, float]:
    """Ground-truth ``nav_msgs/Odometry`` -> (yaw in [-pi, pi], yaw rate), rad, rad/s."""
    q = msg.pose.pose.orientation
    return quaternion_yaw_pitch(q.x, q.y, q.z, q.w)[0], float(msg.twist.twist.angular.z)


def pose_msg_from_world(t_ns: int, xy_m: tuple[float, float], yaw_rad: float) -> PoseStamped:
    """World position (x, y) of the axle midpoint and the yaw -> ``PoseStamped`` in ``odom``.

    z = 0 (the ground below the axle, as in ``~/ground_truth``); orientation = the yaw only
    (``q_z(yaw)``, the heading of the top-down path).
    """
    msg = PoseStamped()
    _set_stamp(msg.header, t_ns)
    msg.header.frame_id = 'odom'
    msg.pose.position.x, msg.pose.position.y = float(xy_m[0]), float(xy_m[1])
    half = 0.5 * math.remainder(float(yaw_rad), 2.0 * math.pi)
    msg.pose.orientation.z, msg.pose.orientation.w = math.sin(half), math.cos(half)
    return msg


def _percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


class PlantNode(NumericParametersMixin, Node):
    """Simulated robot behind the fixed sensor/command interface (see module docstring)."""

    def __init__(self, node_name: str = 'plant', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.declare_parameter('scenario', 'case1', ParameterDescriptor(
            description='Scenario name (built-in) or path to a scenario YAML; used by ~/reset.'))
        self.declare_parameter('seed', -1, ParameterDescriptor(
            description='Random seed of the episode; -1 keeps the scenario file seed.',
            integer_range=[IntegerRange(from_value=-1, to_value=2**31 - 1, step=1)]))
        self.declare_parameter('initial_tilt_deg', math.nan, ParameterDescriptor(
            description='Initial tilt override in degrees (|value| < 90); NaN keeps the '
                        "scenario's initial tilt."))
        self.declare_parameter('duration_s', 0.0, ParameterDescriptor(
            description='Episode duration override in s; 0 keeps the scenario duration.',
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=3600.0)]))
        self.declare_parameter('mode', 'lockstep', ParameterDescriptor(
            description='lockstep (step k -> k+1 once the command stamped k arrived) or '
                        'realtime (wall-clock timer at 1/Ts).', read_only=True))
        self.declare_parameter('command_timeout_s', 0.05, ParameterDescriptor(
            description='realtime: apply zero torque when the newest command is older than '
                        'this (wall clock), s.',
            floating_point_range=[FloatingPointRange(from_value=0.001, to_value=10.0)]))
        self.declare_parameter('resend_period_s', 0.25, ParameterDescriptor(
            description='lockstep: publish the current sample again when its command has not '
                        'arrived after this long (wall clock), s.',
            floating_point_range=[FloatingPointRange(from_value=0.01, to_value=10.0)]))
        self.declare_parameter('autostart', True, ParameterDescriptor(
            description='Start an episode at startup (else wait for ~/reset).', read_only=True))
        self.declare_parameter('publish_clock', True, ParameterDescriptor(
            description='Publish /clock with the sample time.', read_only=True))
        mode = self.get_parameter('mode').value
        if mode not in MODES:
            msg = f'plant parameter mode must be one of {MODES}, got {mode!r}'
            raise ValueError(msg)
        self._mode = str(mode)
        self._check_tilt(self.get_parameter('initial_tilt_deg').value)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._imu_pub = self.create_publisher(Imu, 'imu/data_raw', qos_profile_sensor_data)
        self._joint_pub = self.create_publisher(JointState, 'joint_states',
                                                qos_profile_sensor_data)
        self._truth_pub = self.create_publisher(Odometry, '~/ground_truth', TRUTH_QOS)
        self._pose_pub = self.create_publisher(PoseStamped, '~/ground_truth_pose', TRUTH_QOS)
        self._applied_pub = self.create_publisher(WrenchStamped, '~/applied_torque', TRUTH_QOS)
        self._status_pub = self.create_publisher(String, '~/episode_status', LATCHED)
        self._clock_pub = (self.create_publisher(ClockMsg, '/clock', 10)
                           if self.get_parameter('publish_clock').value else None)
        self._cmd_sub = self.create_subscription(WrenchStamped, 'wheel_torque_cmd',
                                                 self._on_command, COMMAND_QOS)
        self._reset_srv = self.create_service(Trigger, '~/reset', self._on_reset)

        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._sim: Simulator | None = None
        self._scenario: Scenario | None = None
        self._episode = 0
        self._running = False
        self._stamp_ns = 0
        self._last_progress = time.monotonic()
        self._sent: OrderedDict[int, float] = OrderedDict()
        self._latency_s: list[float] = []
        self._cmd_torque = 0.0
        self._cmd_yaw = 0.0
        self._cmd_stamp_ns = -1
        self._cmd_wall = -math.inf
        self._timeouts = 0
        self._resends = 0
        self._t_first_cmd = None
        self._t_end = None
        self._timer = None
        self._armed = False
        self._gyro_var = self._accel_var = 0.0
        self._reported_timeouts = 0
        self._state = 'idle'
        self.diagnostics = diagnostics.Diagnostics(self, 'simulated plant',
                                                   update=self.diagnostic_status)
        period = min(0.05, float(self.get_parameter('resend_period_s').value) / 2.0)
        self._resend_timer = self.create_timer(period, self._on_resend_check, clock=self._steady)
        self._publish_status('idle')
        if self.get_parameter('autostart').value:
            self.start_episode()

    # -- parameters -----------------------------------------------------------------------------

    @staticmethod
    def _check_tilt(value: Any) -> None:
        tilt = float(value)
        if math.isfinite(tilt) and abs(tilt) >= 90.0:
            msg = f'initial_tilt_deg must be NaN or |value| < 90, got {tilt!r}'
            raise ValueError(msg)

    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        for p in params:
            if p.name == 'initial_tilt_deg':
                try:
                    self._check_tilt(p.value)
                except (TypeError, ValueError) as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
            if p.name == 'scenario':
                try:
                    load_scenario(str(p.value))
                except Exception as exc:
                    return SetParametersResult(successful=False,
                                               reason=f'scenario {p.value!r}: {exc}')
        return SetParametersResult(successful=True)

    def build_scenario(self) -> Scenario:
        """The scenario of the next episode, from the node parameters."""
        overrides: dict[str, Any] = {}
        seed = int(self.get_parameter('seed').value)
        if seed >= 0:
            overrides['seed'] = seed
        tilt = float(self.get_parameter('initial_tilt_deg').value)
        if math.isfinite(tilt):
            overrides['initial_state'] = {'theta_deg': tilt}
        duration = float(self.get_parameter('duration_s').value)
        if duration > 0.0:
            overrides['duration_s'] = duration
        return load_scenario(str(self.get_parameter('scenario').value), overrides or None)

    # -- episode --------------------------------------------------------------------------------

    def start_episode(self) -> None:
        """(Re)start from the scenario in the parameters and publish sample 0."""
        scenario = self.build_scenario()
        self._scenario = scenario
        sigma = float(scenario.noise.sensor_std)
        self._gyro_var = sigma ** 2
        self._accel_var = (sigma * float(scenario.plant.gravity_mps2)) ** 2
        if self._sim is None:
            self._sim = Simulator(scenario)
            sample = self._sim.reset()
        else:
            sample = self._sim.reset(scenario, np.random.default_rng(scenario.seed))
        self._episode += 1
        self._sent.clear()
        self._latency_s = []
        self._cmd_torque, self._cmd_stamp_ns, self._cmd_wall = 0.0, -1, -math.inf
        self._cmd_yaw = 0.0
        self._timeouts = 0
        self._resends = 0
        self._t_first_cmd: float | None = None
        self._t_end: float | None = None
        self._running = True
        self._armed = False
        if self._timer is not None:
            self._timer.cancel()
            self.destroy_timer(self._timer)
            self._timer = None
        self.get_logger().info(
            f'episode {self._episode}: scenario {scenario.name!r} seed {scenario.seed} '
            f'{scenario.steps} steps of {scenario.sample_time_s} s, mode {self._mode}')
        self._publish_status('running')
        self._publish_sample(sample)

    def _publish_sample(self, sample: SensorSample, resend: bool = False) -> None:
        sim = self._sim
        t_ns = sample_stamp_ns(sample)
        self._stamp_ns = t_ns
        self._current_sample = sample
        if self._clock_pub is not None:
            clock = ClockMsg()
            clock.clock.sec, clock.clock.nanosec = divmod(t_ns, 1_000_000_000)
            self._clock_pub.publish(clock)
        if not resend:
            self._truth_pub.publish(odometry_msg_from_state(t_ns, sim.state, sim.yaw_rad,
                                                            sim.yaw_rate_radps))
            self._pose_pub.publish(pose_msg_from_world(t_ns, sim.position_xy_m, sim.yaw_rad))
        if self._scenario is None or self._scenario.sensors.encoders:
            self._joint_pub.publish(joint_state_msg_from_sample(sample))
        self._imu_pub.publish(imu_msg_from_sample(sample, gyro_var=self._gyro_var,
                                                  accel_var=self._accel_var))
        now = time.perf_counter()
        self._last_progress = time.monotonic()
        if t_ns not in self._sent:
            self._sent[t_ns] = now
            while len(self._sent) > 1000:
                self._sent.popitem(last=False)

    def _advance(self, torque_nm: float, yaw_torque_nm: float = 0.0) -> None:
        """Step the core with (total, yaw) torque and publish the next sample (or finish)."""
        sim = self._sim
        answered_ns = self._stamp_ns
        sample = sim.step(float(torque_nm), float(yaw_torque_nm))
        applied = make_applied(answered_ns, float(sim.applied_torque_nm),
                               float(sim.applied_yaw_torque_nm))
        self._applied_pub.publish(applied)
        self._publish_sample(sample)
        if sim.done:
            self._finish()

    def _finish(self) -> None:
        self._running = False
        self._t_end = time.perf_counter()
        sim = self._sim
        if self._mode == 'realtime' and self._timer is not None:
            self._timer.cancel()
        state = 'fallen' if sim.fallen else 'finished'
        self.get_logger().info(f'episode {self._episode} {state} at t = {sim.t_s:.3f} s')
        self._publish_status(state)

    def status(self, state: str) -> dict[str, Any]:
        """The episode status as a dict (published as JSON on ``~/episode_status``)."""
        sim = self._sim
        scenario = self._scenario
        lat_ms = [v * 1e3 for v in self._latency_s]
        return {
            'episode': self._episode,
            'state': state,
            'mode': self._mode,
            'scenario': None if scenario is None else scenario.name,
            'scenario_source': str(self.get_parameter('scenario').value),
            'duration_s': None if scenario is None else float(scenario.duration_s),
            'initial_tilt_deg': (None if scenario is None
                                 else float(scenario.initial_state.theta_deg)),
            'seed': None if scenario is None else int(scenario.seed),
            'steps': None if scenario is None else int(scenario.steps),
            'k': None if sim is None or scenario is None else int(sim.k),
            't_s': None if sim is None or scenario is None else float(sim.t_s),
            'fallen': bool(sim is not None and scenario is not None and sim.fallen),
            'fall_time_s': (None if sim is None or scenario is None or sim.fall_time_s is None
                            else float(sim.fall_time_s)),
            'wall_s': (None if self._t_first_cmd is None or self._t_end is None
                       else self._t_end - self._t_first_cmd),
            'command_timeouts': self._timeouts,
            'resends': self._resends,
            'latency_ms': {'n': len(lat_ms), 'p50': _percentile(lat_ms, 50),
                           'p99': _percentile(lat_ms, 99),
                           'max': max(lat_ms) if lat_ms else None},
        }

    def _publish_status(self, state: str) -> None:
        self._state = state
        self._status_pub.publish(String(data=json.dumps(self.status(state))))
        self.diagnostics.publish_update()

    def diagnostic_status(self) -> tuple[str, str, dict[str, Any]]:
        """(level, message, values) of ``/diagnostics``: the episode status as key/values."""
        values = self.status(self._state)
        new = self._timeouts - self._reported_timeouts
        self._reported_timeouts = self._timeouts
        text = f'episode {values["episode"]} {self._state}'
        if values['fallen']:
            return diagnostics.ERROR, f'{text}: fell at t = {values["fall_time_s"]} s', values
        if new > 0:
            return (diagnostics.WARN, f'{text}: {new} period(s) on zero torque (no command '
                    'newer than command_timeout_s)', values)
        return diagnostics.OK, text, values

    # -- callbacks ------------------------------------------------------------------------------

    def _on_command(self, msg: WrenchStamped) -> None:
        t_ns = _stamp_ns(msg.header)
        torque = float(msg.wrench.torque.y)
        yaw = float(msg.wrench.torque.z)
        sent = self._sent.get(t_ns)
        if not (math.isfinite(torque) and math.isfinite(yaw)):
            self.get_logger().warning(
                f'non-finite torque command (y {torque!r}, z {yaw!r}) ignored',
                throttle_duration_sec=1.0)
            return
        if not self._running or t_ns < self._cmd_stamp_ns or t_ns > self._stamp_ns:
            return  # stale, or an answer to a sample this episode never published
        first_answer = t_ns > self._cmd_stamp_ns
        if sent is not None and first_answer:
            now = time.perf_counter()
            if self._t_first_cmd is None:
                self._t_first_cmd = now  # sample 0 waits for the graph to start: not counted
            else:
                self._latency_s.append(now - sent)
        self._cmd_torque, self._cmd_yaw, self._cmd_stamp_ns = torque, yaw, t_ns
        self._cmd_wall = time.monotonic()
        if self._mode == 'lockstep' and t_ns == self._stamp_ns:
            self._advance(torque, yaw)
        elif self._mode == 'realtime' and not self._armed:
            # The controller answered sample 0: the wall clock starts now (like a robot held
            # upright until its controller runs), one period after sample 0.
            self._armed = True
            self._timer = self.create_timer(self._scenario.sample_time_s, self._on_tick,
                                            clock=self._steady)

    def _on_tick(self) -> None:
        if not self._running:
            return
        timeout = float(self.get_parameter('command_timeout_s').value)
        if time.monotonic() - self._cmd_wall > timeout:
            torque = yaw = 0.0
            self._timeouts += 1
            self.get_logger().warning(
                f'no wheel_torque_cmd for > {timeout} s: applying zero torque',
                throttle_duration_sec=1.0)
        else:
            torque, yaw = self._cmd_torque, self._cmd_yaw
        self._advance(torque, yaw)

    def _on_resend_check(self) -> None:
        if not self._running or self._armed:
            return
        period = float(self.get_parameter('resend_period_s').value)
        if time.monotonic() - self._last_progress > period:
            self._resends += 1
            if self._resends % 20 == 1:
                self.get_logger().info(
                    f'waiting for wheel_torque_cmd stamped {self._stamp_ns * 1e-9:.3f} s: '
                    f'publishing the sample again ({self._resends})')
            self._publish_sample(self._current_sample, resend=True)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        del request
        try:
            self.start_episode()
        except Exception as exc:
            response.success = False
            response.message = f'reset failed: {exc}'
            return response
        response.success = True
        response.message = f'episode {self._episode} started'
        return response


def make_applied(t_ns: int, torque_nm: float, yaw_torque_nm: float = 0.0) -> WrenchStamped:
    """Applied torque (after the actuator model) as a stamped wrench: y total, z yaw."""
    msg = WrenchStamped()
    _set_stamp(msg.header, t_ns)
    msg.header.frame_id = 'base_link'
    msg.wrench.torque.y = torque_nm
    msg.wrench.torque.z = yaw_torque_nm
    return msg


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run balancebot_sim plant``."""
    run_node(PlantNode, args)


if __name__ == '__main__':
    main()
