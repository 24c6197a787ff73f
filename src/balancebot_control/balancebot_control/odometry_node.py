"""ROS 2 ``odometry`` node: ``imu/data`` + ``joint_states`` -> ``odom`` (+ TF odom -> base_link).

Thin adapter over :class:`balancebot_control.odometry.RobotOdometry`: the forward position and
speed are the controllers' tilt-corrected wheel odometry (the same x/x_dot the wheel branch and
the classical controllers compute), from the filtered tilt of ``imu/data`` and the wheel angles and
rates of ``joint_states``, paired by stamp. ``odom`` (nav_msgs/Odometry, reliable depth 10, the
default of RViz's and Nav2's subscriptions) carries the pose of ``base_link`` (the tilting axle
frame) in ``odom`` and its twist in ``base_link``, with the covariances documented in
odometry.py; the stamp is the sample's.

TF: when ``tf2_msgs`` is importable (a full ROS 2 install) and ``publish_tf`` is true, the same
pose goes to ``/tf`` as ``odom -> base_link``. A pip-only install has no ``tf2_msgs`` (the
``ros-jazzy-*`` wheels on the index do not include it): no ``/tf`` then, which the node logs once
at start (the live view computes the transforms for Foxglove itself). The link transforms below
``base_link`` (wheels, IMU) come from the URDF: ``robot_state_publisher`` on a full install.

A stamp going backwards (the plant restarted its episode) restarts the odometry; the newest stamp
arriving again (the lockstep plant re-sending) is not published twice.
"""

from __future__ import annotations

from typing import Any

from balancebot_node_helpers.node_main import trigger_callback
from balancebot_node_helpers.parameters import NumericParametersMixin
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import Trigger

from balancebot_control.estimation import ODOMETRY_ORIGINS
from balancebot_control.odometry import (
    YAW_MODES,
    OdometryError,
    OdometryEstimate,
    OdometryNoise,
    RobotOdometry,
)
from balancebot_control.ros_conversions import (
    PairedInputs,
    SampleInputsMixin,
    all_finite,
    command_qos,
    descriptor,
    float_descriptor,
    imu_pitch,
    load_node_scenario,
    run_node,
    set_stamp,
    stamp_key,
    stamp_seconds,
)

try:  # a full ROS 2 install; the pip-only wheels have no tf2_msgs
    from tf2_msgs.msg import TFMessage
except ImportError:
    TFMessage = None

NOISE_PARAMS = ('wheel_angle_std_rad', 'wheel_velocity_std_radps', 'slip_variance_per_m')
#: QoS of ``/tf`` (tf2_ros' TransformBroadcaster: reliable, volatile, depth 100).
TF_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def tf_available() -> bool:
    """True when ``tf2_msgs`` could be imported (full ROS 2 install)."""
    return TFMessage is not None


def fill_odometry(msg: Any, est: OdometryEstimate) -> None:
    """Write pose, twist and covariances of ``est`` into ``nav_msgs/Odometry``."""
    pose, twist = msg.pose, msg.twist
    pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = est.position
    o = pose.pose.orientation
    o.x, o.y, o.z, o.w = est.orientation
    lin, ang = twist.twist.linear, twist.twist.angular
    lin.x, lin.y, lin.z = est.linear_velocity
    ang.x, ang.y, ang.z = est.angular_velocity
    pose.covariance = [float(v) for v in est.pose_covariance.ravel()]
    twist.covariance = [float(v) for v in est.twist_covariance.ravel()]


class OdometryNode(NumericParametersMixin, SampleInputsMixin, Node):
    """Estimated odometry from the wheels and the tilt (see module docstring)."""

    def __init__(self, node_name: str = 'odometry', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.declare_parameter('scenario', 'case1', descriptor(
            'Scenario name or file giving the wheel radius, wheel base, encoder resolution and '
            'sample time.', read_only=True))
        self.declare_parameter('odometry_origin', 'encoder', descriptor(
            'encoder: x = 0 at the encoder zero (the simulator); start: the first sample is the '
            "scenario's initial x (encoders zeroed at power-on).", read_only=True))
        self.declare_parameter('yaw_mode', 'auto', descriptor(
            'differential: yaw from the two wheel angles, position integrated along it (the '
            "plant and the robot turn); planar: yaw 0, y 0 assumed (the paper's planar model, "
            'their variances "unknown"); auto: differential when the scenario has encoders, '
            "else planar (the wheel_estimator's virtual wheels are equal: no yaw in them).",
            read_only=True))
        self.declare_parameter('odom_frame', 'odom', descriptor(
            'Frame of the pose (header.frame_id).', read_only=True))
        self.declare_parameter('base_frame', 'base_link', descriptor(
            'Frame of the twist (child_frame_id): the axle centre, tilting with the body.',
            read_only=True))
        self.declare_parameter('publish_tf', True, descriptor(
            'Publish odom -> base_link on /tf (only where tf2_msgs is importable: a full ROS 2 '
            'install).', read_only=True))
        self._scenario = load_node_scenario(str(self.get_parameter('scenario').value), -1)
        sensors = self._scenario.sensors
        derived = OdometryNoise.from_encoder(int(sensors.encoder_counts_per_rev),
                                             float(self._scenario.sample_time_s))
        self.declare_parameter('wheel_angle_std_rad', derived.wheel_angle_std_rad,
                               float_descriptor(
            'Std of one wheel angle, rad (default: the encoder quantization of the scenario, '
            '2 pi / counts / sqrt(12)).', 0.0, 10.0))
        self.declare_parameter('wheel_velocity_std_radps', derived.wheel_velocity_std_radps,
                               float_descriptor(
            'Std of one wheel rate, rad/s (default: one count per sample time / sqrt(12)).',
            0.0, 1000.0))
        self.declare_parameter('slip_variance_per_m', 1.0e-4, float_descriptor(
            'Growth of var(x) per metre travelled (wheel slip), m^2/m; an assumed value '
            '(1 cm std after 1 m), not identified.', 0.0, 10.0))
        origin = str(self.get_parameter('odometry_origin').value)
        yaw_mode = str(self.get_parameter('yaw_mode').value)
        if origin not in ODOMETRY_ORIGINS:
            msg = f'odometry_origin must be one of {ODOMETRY_ORIGINS}, got {origin!r}'
            raise ValueError(msg)
        if yaw_mode == 'auto':
            yaw_mode = 'differential' if sensors.encoders else 'planar'
        if yaw_mode not in YAW_MODES:
            msg = f"yaw_mode must be one of {('auto', *YAW_MODES)}, got {yaw_mode!r}"
            raise ValueError(msg)
        plant = self._scenario.plant
        self.odometry = RobotOdometry(plant.wheel_radius_m, plant.wheel_base_m,
                                      x0_m=self._scenario.initial_state.x_m, origin=origin,
                                      noise=self._noise({}), yaw_mode=yaw_mode)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.odom_frame = str(self.get_parameter('odom_frame').value)
        self.base_frame = str(self.get_parameter('base_frame').value)
        self._pub = self.create_publisher(Odometry, 'odom', command_qos())
        self._tf_pub = None
        if bool(self.get_parameter('publish_tf').value):
            if tf_available():
                self._tf_pub = self.create_publisher(TFMessage, '/tf', TF_QOS)
            else:
                self.get_logger().info(
                    'tf2_msgs is not importable (pip-only install): no /tf; odom only')
        self.published = 0
        self._last_published: int | None = None
        self._pairs = PairedInputs(('imu', 'joints'), self._compute, self._publish, self._warn,
                                   on_restart=self.odometry.reset)
        self._imu_sub = self.create_subscription(Imu, 'imu/data', self._on_imu,
                                                 qos_profile_sensor_data)
        self._joint_sub = self.create_subscription(JointState, 'joint_states', self._on_joints,
                                                   qos_profile_sensor_data)
        self._reset_srv = self.create_service(
            Trigger, '~/reset', trigger_callback(self.reset, 'odometry reset'))

    def _noise(self, changes: dict[str, float]) -> OdometryNoise:
        values = {p: float(changes.get(p, self.get_parameter(p).value)) for p in NOISE_PARAMS}
        return OdometryNoise(**values)

    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        changes = {p.name: p.value for p in params if p.name in NOISE_PARAMS}
        if not changes:
            return SetParametersResult(successful=True)
        try:
            noise = self._noise(changes)
        except (OdometryError, TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.odometry.noise = noise
        return SetParametersResult(successful=True)

    def _on_imu(self, msg: Imu) -> None:
        theta, rate = imu_pitch(msg)
        var = (float(msg.orientation_covariance[4]), float(msg.angular_velocity_covariance[4]))
        if not all_finite(theta, rate, *var):
            self._warn(f'imu/data stamped {stamp_seconds(msg.header):.6f} s skipped: '
                       f'non-finite tilt, rate or variance {(theta, rate, *var)}')
            return
        self._pairs.offer('imu', stamp_key(msg.header), (theta, rate, *var))

    def _compute(self, key: int, parts: dict[str, Any]) -> Odometry:
        theta, rate, theta_var, rate_var = parts['imu']
        angles, rates = parts['joints']
        est = self.odometry.update(angles, rates, theta, rate, theta_var=theta_var,
                                   theta_dot_var=rate_var)
        out = Odometry()
        set_stamp(out.header, key)
        out.header.frame_id = self.odom_frame
        out.child_frame_id = self.base_frame
        fill_odometry(out, est)
        return out

    def _publish(self, out: Odometry) -> None:
        key = stamp_key(out.header)
        if key == self._last_published:
            return      # the lockstep plant re-sent this sample: published already
        self._last_published = key
        self._pub.publish(out)
        self.published += 1
        if self._tf_pub is not None:
            self._tf_pub.publish(TFMessage(transforms=[self.transform(out)]))

    def transform(self, odom: Odometry) -> Any:
        """``geometry_msgs/TransformStamped`` odom -> base_link of an ``odom`` message."""
        tf = TransformStamped()
        tf.header = odom.header
        tf.child_frame_id = odom.child_frame_id
        p = odom.pose.pose.position
        tf.transform.translation.x, tf.transform.translation.y = p.x, p.y
        tf.transform.translation.z = p.z
        tf.transform.rotation = odom.pose.pose.orientation
        return tf

    def reset(self) -> None:
        """Forget the pairing and restart the odometry at the next sample."""
        self._pairs.reset()
        self.odometry.reset()
        self._last_published = None


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run balancebot_control odometry``."""
    run_node(OdometryNode, args)


if __name__ == '__main__':
    main()

