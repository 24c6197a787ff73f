"""The real robot: ``ros2 launch balancebot_bringup robot.launch.py port:=/dev/ttyACM0``.

Same graph as balancebot.launch.py with ``source:=serial`` and ``mode:=realtime`` preset: the
serial bridge (balancebot_bridge serial_bridge) replaces the simulated plant.
"""

from balancebot_bringup.graph import build_graph, config_from_launch_values, launch_node_kwargs
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGUMENTS = {'controller': 'controller name (default: bringup.yaml)',
             'scenario': 'scenario giving the model constants (e.g. experiment)',
             'port': 'serial port of the board'}


def _nodes(context, *args, **kwargs):
    values = {k: LaunchConfiguration(k).perform(context) for k in ARGUMENTS}
    values.update(source='serial', mode='realtime')
    return [Node(**launch_node_kwargs(spec)) for spec in build_graph(
        config_from_launch_values(values))]


def generate_launch_description():
    """Launch arguments and the robot graph's nodes."""
    args = [DeclareLaunchArgument(k, default_value='', description=d)
            for k, d in ARGUMENTS.items()]
    return LaunchDescription([*args, OpaqueFunction(function=_nodes)])
