"""description_publisher with real rclpy: latched robot_description, relative name, errors."""

from __future__ import annotations

import pytest
from balancebot_description.description_node import DescriptionPublisher
from balancebot_description.urdf_model import read_urdf
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from balancebot_node_helpers import node_main

pytestmark = pytest.mark.ros


@pytest.fixture
def ros():
    with node_main.ros_context() as (ctx, ex):
        yield ctx, ex


def test_late_subscriber_gets_the_urdf_once(ros):
    ctx, ex = ros
    node = DescriptionPublisher(context=ctx, namespace='bot')
    ex.add_node(node)
    node_main.spin_until(ex, lambda: False, 0.2, period_s=0.02)
    # Subscribed after the one publication: transient local delivers it anyway.
    probe = Node('probe', context=ctx, namespace='bot')
    got = []
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    probe.create_subscription(String, 'robot_description', got.append, qos)
    ex.add_node(probe)
    assert node_main.spin_until(ex, lambda: got, 10.0, period_s=0.02)
    node_main.spin_until(ex, lambda: False, 0.2, period_s=0.02)
    assert len(got) == 1
    assert got[0].data == read_urdf()
    info = probe.get_publishers_info_by_topic('/bot/robot_description')   # relative name
    assert len(info) == 1
    assert info[0].qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert info[0].qos_profile.reliability == ReliabilityPolicy.RELIABLE
    desc = node.describe_parameter('urdf_path')
    assert desc.read_only and desc.description.strip()


def test_urdf_path_parameter_and_errors(ros, tmp_path):
    ctx, _ = ros
    own = tmp_path / 'other.urdf'
    own.write_text('<robot name="x"><link name="a"/></robot>')
    node = DescriptionPublisher(context=ctx, parameter_overrides=[
        Parameter('urdf_path', value=str(own))])
    assert node.urdf == own.read_text()
    node.destroy_node()
    with pytest.raises(ValueError, match='cannot read URDF'):
        DescriptionPublisher('d2', context=ctx, parameter_overrides=[
            Parameter('urdf_path', value=str(tmp_path / 'absent.urdf'))])
    bad = tmp_path / 'bad.urdf'
    bad.write_text('<robot><joint')
    with pytest.raises(ValueError, match='not well-formed'):
        DescriptionPublisher('d3', context=ctx, parameter_overrides=[
            Parameter('urdf_path', value=str(bad))])


def test_tf_only_where_tf2_msgs_exists_and_the_transforms_are_the_urdf(ros):
    from balancebot_description.urdf_model import joint_transform
    from builtin_interfaces.msg import Time

    from balancebot_description import description_node

    ctx, ex = ros
    node = DescriptionPublisher(context=ctx)
    ex.add_node(node)
    try:
        import tf2_msgs.msg  # noqa: F401
        have_tf2 = True
    except ImportError:
        have_tf2 = False
    assert (description_node.TFMessage is not None) == have_tf2
    assert (node._tf_pub is not None) == have_tf2
    topics = dict(node.get_topic_names_and_types())
    assert ('/tf' in topics) == have_tf2 and ('/tf_static' in topics) == have_tf2
    assert sorted(j.name for j in node.moving) == ['left_wheel_joint', 'right_wheel_joint']
    assert sorted(j.name for j in node.fixed) == ['body_joint', 'chassis_joint', 'imu_joint']
    stamp = Time(sec=3, nanosec=5)
    tfs = description_node.joint_transforms(node.moving, {'left_wheel_joint': 0.4}, stamp)
    for tf, joint in zip(tfs, node.moving, strict=True):
        xyz, q = joint_transform(joint, 0.4 if joint.name == 'left_wheel_joint' else 0.0)
        assert (tf.header.frame_id, tf.child_frame_id) == (joint.parent, joint.child)
        assert (tf.header.stamp.sec, tf.header.stamp.nanosec) == (3, 5)
        t, r = tf.transform.translation, tf.transform.rotation
        assert (t.x, t.y, t.z) == xyz
        assert (r.x, r.y, r.z, r.w) == q
