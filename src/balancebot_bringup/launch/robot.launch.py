"""The real robot: ``ros2 launch balancebot_bringup robot.launch.py port:=/dev/ttyACM0``.

Same graph as balancebot.launch.py with ``source:=serial`` and ``mode:=realtime`` preset: the
serial bridge (balancebot_bridge serial_bridge) replaces the simulated plant. The robot
description and the estimated odometry run too (``describe:=false`` drops them);
``live_view:=true`` serves the graph to Foxglove on ``ws://127.0.0.1:8765``; ``drive:=true`` adds
the drive node, so ``cmd_vel`` (teleop_twist_keyboard, or this package's ``teleop_keyboard``)
drives the robot (docs/driving.md).
"""

from balancebot_bringup.graph import build_graph, config_from_launch_values, launch_node_kwargs
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGUMENTS = {'controller': 'controller name (default: bringup.yaml)',
             'scenario': 'scenario giving the model constants (e.g. experiment)',
             'port': 'serial port of the board',
             'describe': 'true (default): robot_description, odom and /tf',
             'live_view': 'true: Foxglove WebSocket live view on 127.0.0.1',
             'live_view_port': 'TCP port of the live view (default 8765)',
             'drive': 'true: the drive node (cmd_vel from teleop_twist_keyboard or '
                      'teleop_keyboard)'}
DEFAULTS = {'describe': 'true'}


def _nodes(context, *args, **kwargs):
    values = {k: LaunchConfiguration(k).perform(context) for k in ARGUMENTS}
    values.update(source='serial', mode='realtime')
    return [Node(**launch_node_kwargs(spec)) for spec in build_graph(
        config_from_launch_values(values))]


def generate_launch_description():
    """Launch arguments and the robot graph's nodes."""
    args = [DeclareLaunchArgument(k, default_value=DEFAULTS.get(k, ''), description=d)
            for k, d in ARGUMENTS.items()]
    return LaunchDescription([*args, OpaqueFunction(function=_nodes)])
