"""Full ROS 2 installs: ``ros2 launch balancebot_bringup balancebot.launch.py controller:=lqr``.

Builds the graph from the one description (balancebot_bringup.graph.build_graph) with the same
parameters as the pip-only runners; ``record:=<dir>`` adds ``ros2 bag record`` (mcap) of the
graph topics; ``tuner:=true`` adds the ``balancebot_tuner tuner`` node (tune_service.tuner_spec,
scenario and seed of the graph, plant without autostart) for
``ros2 service call /tuner/tune std_srvs/srv/Trigger``; ``source:=none play:=<bag>`` replays the
bag's ``/imu/data_raw`` and ``/joint_states`` into the controllers-only graph with
``ros2 bag play --clock`` (the nodes run on ``use_sim_time``; docs/ros-interface.md, "Bags").
``describe:=true`` (the default here) adds the robot description (latched ``robot_description``,
URDF transforms on ``/tf_static`` and ``/tf``) and the estimated odometry (``odom``, ``/tf``
``odom -> base_link``) for RViz (``config/balancebot.rviz`` of balancebot_description);
``live_view:=true`` also serves the graph to Foxglove on ``ws://127.0.0.1:8765``
(``live_view_port:=``). ``drive:=true`` adds the ``drive`` node: drive the robot with
``ros2 run teleop_twist_keyboard teleop_twist_keyboard`` (``cmd_vel``); ``scenario:=drive`` plays
the scripted drive by itself (docs/driving.md).
"""

from balancebot_bringup.graph import (
    LAUNCH_ARGUMENTS,
    bag_play_command,
    build_graph,
    config_from_launch_values,
    launch_node_kwargs,
    recorded_topics,
    tuner_graph_config,
)
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

DEFAULTS = {'source': '', 'mode': '', 'controller': '', 'scenario': '', 'seed': '', 'port': '',
            'record': '', 'tuner': 'false', 'play': '', 'describe': 'true', 'live_view': 'false',
            'live_view_port': '', 'drive': ''}


def _nodes(context, *args, **kwargs):
    values = {k: LaunchConfiguration(k).perform(context) for k in LAUNCH_ARGUMENTS}
    config = config_from_launch_values(values)
    extra = []
    if values.get('tuner', '').strip().lower() in ('true', '1', 'yes', 'on'):
        from balancebot_bringup.tune_service import tuner_spec

        config = tuner_graph_config(config)
        seeds = [config.seed] if config.seed >= 0 else None
        extra.append(tuner_spec(scenario=config.scenario, seeds=seeds))
    actions = [Node(**launch_node_kwargs(spec)) for spec in build_graph(config, extra)]
    if values.get('record'):
        topics = [t if t.startswith('/') else '/' + t for t in recorded_topics(config)]
        actions.append(ExecuteProcess(
            cmd=['ros2', 'bag', 'record', '-s', 'mcap', '-o', values['record'], *topics],
            output='screen'))
    if values.get('play'):
        actions.append(ExecuteProcess(cmd=bag_play_command(values['play'], config),
                                      output='screen'))
    return actions


def generate_launch_description():
    """Launch arguments (empty = bringup.yaml defaults) and the graph's nodes."""
    args = [DeclareLaunchArgument(k, default_value=DEFAULTS[k], description=d)
            for k, d in LAUNCH_ARGUMENTS.items()]
    return LaunchDescription([*args, OpaqueFunction(function=_nodes)])
