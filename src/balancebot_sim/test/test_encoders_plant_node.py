"""Plant node without encoders: imu/data_raw as usual, no joint_states (real rclpy)."""

from __future__ import annotations

import pytest
from balancebot_bringup.testing import Probe, ros_context, spin_for, spin_until, stamp_ns
from balancebot_control.ros_conversions import command_qos, make_wrench
from geometry_msgs.msg import WrenchStamped
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu, JointState

pytestmark = pytest.mark.ros


@pytest.mark.parametrize('encoders', [True, False])
def test_plant_publishes_joint_states_only_with_encoders(tmp_path, encoders):
    from balancebot_sim.plant_node import PlantNode

    scenario = tmp_path / 'sc.yaml'
    scenario.write_text(f'base: case1\nsensors: {{encoders: {str(encoders).lower()}}}\n',
                        encoding='utf-8')
    with ros_context() as (ctx, ex):
        probe = Probe(ctx)
        imu = probe.listen(Imu, 'imu/data_raw')
        joints = probe.listen(JointState, 'joint_states')
        cmd = probe.publisher(WrenchStamped, 'wheel_torque_cmd', command_qos())
        ex.add_node(probe.node)
        plant = PlantNode(context=ctx, parameter_overrides=[
            Parameter('scenario', value=str(scenario)), Parameter('duration_s', value=0.05)])
        ex.add_node(plant)
        for k in range(3):
            assert spin_until(ex, lambda k=k: any(stamp_ns(m.header) == k * 10_000_000
                                                  for m in imu))
            cmd.publish(make_wrench(k * 10_000_000, 0.1))
        spin_for(ex, 0.2)
        assert plant._sim.k >= 3
        assert bool(joints) is encoders
