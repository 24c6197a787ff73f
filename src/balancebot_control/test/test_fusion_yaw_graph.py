"""Lockstep graph (plant, imu_filter, DFLC branches, fusion) turning through yaw_torque_cmd.

A stand-in for the drive node (a yaw-rate P loop on the wheel encoders, publishing
``yaw_torque_cmd`` stamped with each sample) runs in the same executor: the fusion passes its
torque.z to the plant, which turns while the fuzzy controller keeps it upright.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

YAW_RATE_REF = math.radians(45.0)
KP = 0.02   # N*m per rad/s of yaw-rate error (a P loop: a steady error is expected)


@pytest.mark.parametrize('paired', [False, True])
def test_graph_turns_under_yaw_torque_without_falling(paired):
    from balancebot_bringup.graph import GraphConfig, build_graph
    from balancebot_bringup.runners import OneProcessRunner
    from balancebot_bringup.testing import ros_context, spin_until
    from balancebot_control.drive import yaw_rate_from_wheels
    from balancebot_control.ros_conversions import (
        command_qos,
        joint_arrays,
        latched_qos,
        make_wrench,
        stamp_key,
    )
    from balancebot_sim.plant_node import TRUTH_QOS, odometry_yaw
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    config = GraphConfig(controller='mjaya-dflc', scenario='case1', seed=1, duration_s=4.0,
                         overrides={'fusion': {'yaw_paired': paired}})
    specs = build_graph(config)
    with ros_context() as (ctx, ex):
        probe = Node('yaw_driver', context=ctx)
        pub = probe.create_publisher(WrenchStamped, 'yaw_torque_cmd', command_qos())
        truth: dict[int, tuple[float, float]] = {}
        commands: dict[int, float] = {}
        sent: dict[int, float] = {}
        status: list[str] = []

        def on_joints(msg):
            left, right = joint_arrays(msg)[1]
            rate = yaw_rate_from_wheels(float(left), float(right), 0.04, 0.14)
            dtau = max(-0.2, min(0.2, KP * (YAW_RATE_REF - rate)))
            sent.setdefault(stamp_key(msg.header), dtau)
            pub.publish(make_wrench(stamp_key(msg.header), 0.0, torque_z=dtau))

        probe.create_subscription(JointState, 'joint_states', on_joints, qos_profile_sensor_data)
        probe.create_subscription(Odometry, 'plant/ground_truth',
                                  lambda m: truth.__setitem__(stamp_key(m.header),
                                                              odometry_yaw(m)), TRUTH_QOS)
        probe.create_subscription(WrenchStamped, 'wheel_torque_cmd',
                                  lambda m: commands.__setitem__(stamp_key(m.header),
                                                                 m.wrench.torque.z),
                                  command_qos())
        probe.create_subscription(String, 'plant/episode_status',
                                  lambda m: status.append(json.loads(m.data)['state']),
                                  latched_qos())
        ex.add_node(probe)
        runner = OneProcessRunner(specs).start(ctx, ex)
        try:
            assert spin_until(ex, lambda: status and status[-1] in ('finished', 'fallen'),
                              240.0)
        finally:
            runner.stop()
    assert status[-1] == 'finished'                 # no fall while turning
    rates = np.array([truth[k][1] for k in sorted(truth)])
    assert len(rates) == 401
    # The last second: turning left at a steady rate near the reference (P loop: below it).
    late = rates[-100:]
    assert 0.5 * YAW_RATE_REF < late.mean() <= 1.05 * YAW_RATE_REF, np.degrees(late.mean())
    # torque.z of every command is the yaw torque sent for that sample (paired), or for it or
    # the one before (unpaired: the newest that had arrived); the clamp never bound here.
    keys = sorted(commands)
    assert len(keys) == 400
    late_answers = 0
    for i, k in enumerate(keys):
        if paired:
            assert commands[k] == sent[k], k
        else:
            assert commands[k] in (sent[k], sent[keys[i - 1]] if i else 0.0), k
            late_answers += commands[k] != sent[k]
    print(f'paired={paired}: {late_answers} of {len(keys)} commands used the previous '
          f"sample's yaw torque; late yaw rate {math.degrees(late.mean()):.1f} deg/s")
    assert np.mean([commands[k] for k in keys[:50]]) > 0.0     # spinning up: turning left
