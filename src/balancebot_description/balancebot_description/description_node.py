"""ROS 2 ``description_publisher`` node: the URDF on ``robot_description`` (latched) and its TF.

Publishes the URDF text once as ``std_msgs/String`` on the relative topic ``robot_description``
with a transient-local, reliable, depth-1 QoS (late subscribers such as RViz's RobotModel display,
Foxglove's 3D panel or the live view still get it), the convention of robot_state_publisher.
Parameter ``urdf_path`` (read-only): '' takes the installed ``share/balancebot_description/urdf/
balancebot.urdf``.

TF (``publish_tf``, only where ``tf2_msgs`` is importable: a full ROS 2 install; the pip-only
wheels lack it): the fixed joints once on ``/tf_static`` (latched) and the wheel joints on ``/tf``
at every ``joint_states`` sample (its stamp), from the URDF kinematics of urdf_model.py - what
robot_state_publisher would do, without it. With ``odom -> base_link`` from the odometry node
RViz then shows the whole robot. Pip-only: no TF at all (the live view computes the transforms
for Foxglove itself).
"""

from __future__ import annotations

from typing import Any

from balancebot_node_helpers.node_main import run_node
from geometry_msgs.msg import TransformStamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from balancebot_description.urdf_model import (
    MOVING,
    Joint,
    UrdfError,
    joint_transform,
    parse_joints,
    read_urdf,
    urdf_path,
)

try:  # a full ROS 2 install; the pip-only wheels have no tf2_msgs
    from tf2_msgs.msg import TFMessage
except ImportError:
    TFMessage = None

#: Reliable, transient local, depth 1: the latched description.
DESCRIPTION_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)


#: ``/tf`` QoS of tf2_ros' TransformBroadcaster (reliable, volatile, depth 100).
TF_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def joint_transforms(joints: list[Joint], positions: dict[str, float], stamp: Any
                     ) -> list[Any]:
    """``geometry_msgs/TransformStamped`` parent -> child of ``joints`` at ``positions`` (rad)."""
    out = []
    for joint in joints:
        (x, y, z), (qx, qy, qz, qw) = joint_transform(joint, positions.get(joint.name, 0.0))
        tf = TransformStamped()
        tf.header.stamp = stamp
        tf.header.frame_id = joint.parent
        tf.child_frame_id = joint.child
        t, r = tf.transform.translation, tf.transform.rotation
        t.x, t.y, t.z = float(x), float(y), float(z)
        r.x, r.y, r.z, r.w = float(qx), float(qy), float(qz), float(qw)
        out.append(tf)
    return out


class DescriptionPublisher(Node):
    """Latched ``robot_description`` from the URDF file (see module docstring)."""

    def __init__(self, node_name: str = 'description_publisher', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.declare_parameter('urdf_path', '', ParameterDescriptor(
            description="URDF file to publish; '' takes the installed "
                        'share/balancebot_description/urdf/balancebot.urdf.', read_only=True))
        self.declare_parameter('publish_tf', True, ParameterDescriptor(
            description='Publish the URDF joints on /tf_static (fixed) and /tf (wheels, from '
                        'joint_states); only where tf2_msgs is importable (full ROS 2 install).',
            read_only=True))
        path = str(self.get_parameter('urdf_path').value) or str(urdf_path())
        try:
            self.urdf = read_urdf(path)
            joints = parse_joints(self.urdf)
        except UrdfError as exc:
            msg = f'description_publisher: {exc}'
            raise ValueError(msg) from None
        self.urdf_file = path
        self.fixed = [j for j in joints if j.type not in MOVING]
        self.moving = [j for j in joints if j.type in MOVING]
        self._pub = self.create_publisher(String, 'robot_description', DESCRIPTION_QOS)
        self._pub.publish(String(data=self.urdf))
        self._tf_pub = None
        if bool(self.get_parameter('publish_tf').value):
            if TFMessage is not None:
                static = self.create_publisher(TFMessage, '/tf_static', DESCRIPTION_QOS)
                stamp = self.get_clock().now().to_msg()
                static.publish(TFMessage(transforms=joint_transforms(self.fixed, {}, stamp)))
                self._static_pub = static
                self._tf_pub = self.create_publisher(TFMessage, '/tf', TF_QOS)
                self._joint_sub = self.create_subscription(
                    JointState, 'joint_states', self._on_joints, qos_profile_sensor_data)
            else:
                self.get_logger().info('tf2_msgs is not importable (pip-only install): no TF')
        self.get_logger().info(f'robot_description published from {path}')

    def _on_joints(self, msg: JointState) -> None:
        positions = dict(zip(msg.name, msg.position, strict=False))
        if self._tf_pub is not None:
            self._tf_pub.publish(TFMessage(transforms=joint_transforms(
                self.moving, positions, msg.header.stamp)))


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run balancebot_description description_publisher``."""
    run_node(DescriptionPublisher, args)


if __name__ == '__main__':
    main()
