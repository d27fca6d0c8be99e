"""The closed loop on one robot's namespace: policy_node drives sim_node (needs launch_ros).

    ros2 launch coghp_ros closed_loop.launch.py namespace:=robot1 \
        policy_path:=/path/to/exported/policy env:=pointmaze-medium-navigate-v0 use_sim_time:=true

Defaults: the shipped pointmaze policy and the installed parameter files (config/*.yaml, keyed
`/**` so they apply under any namespace). sim_node runs lockstep, so policy_node stays in event
mode (a timer-mode policy on sim time would wait for a clock that waits for it). RViz's
"2D Goal Pose" tool publishes the absolute `/goal_pose`, remapped here onto policy_node's
`coghp/goal_pose` in whatever namespace (give `goal_pose_topic:=goal_pose` for a per-robot topic).
Two robots side by side on sim time: `clock_topic:=clock` gives each namespace its own clock
(sim_node publishes it there, policy_node's /clock is remapped onto it).
Without launch_ros (the pip-only venv), docs/ros.md gives the same two commands by hand.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory("coghp_ros")
    arguments = [
        DeclareLaunchArgument("namespace", default_value="", description="namespace of both nodes, e.g. robot1"),
        DeclareLaunchArgument("policy_path", description="exported policy directory",
                              default_value=os.path.join(share, "policies", "pointmaze-medium-navigate")),
        DeclareLaunchArgument("env", default_value="pointmaze-medium-navigate-v0",
                              description="OGBench environment of sim_node; must match the policy"),
        DeclareLaunchArgument("use_sim_time", default_value="false", description="both nodes follow /clock"),
        DeclareLaunchArgument("policy_params_file", description="policy_node's parameters",
                              default_value=os.path.join(share, "config", "policy_node.yaml")),
        DeclareLaunchArgument("sim_params_file", description="sim_node's parameters",
                              default_value=os.path.join(share, "config", "sim_node.yaml")),
        DeclareLaunchArgument("goal_pose_topic", default_value="/goal_pose",
                              description="where goal poses come from (RViz's 2D Goal Pose tool: /goal_pose)"),
        DeclareLaunchArgument("clock_topic", default_value="/clock",
                              description="sim time's topic; `clock` (relative) for one clock per namespace"),
    ]
    namespace = LaunchConfiguration("namespace")
    use_sim_time = LaunchConfiguration("use_sim_time")
    clock = LaunchConfiguration("clock_topic")
    policy = Node(
        package="coghp_ros", executable="policy_node", name="policy_node", namespace=namespace, output="screen",
        parameters=[LaunchConfiguration("policy_params_file"),
                    {"policy_path": LaunchConfiguration("policy_path"), "control_mode": "event",
                     "use_sim_time": use_sim_time}],
        remappings=[("coghp/goal_pose", LaunchConfiguration("goal_pose_topic")), ("/clock", clock)],
    )
    sim = Node(
        package="coghp_ros", executable="sim_node", name="sim_node", namespace=namespace, output="screen",
        parameters=[LaunchConfiguration("sim_params_file"),
                    {"env": LaunchConfiguration("env"), "use_sim_time": use_sim_time, "clock_topic": clock}],
        remappings=[("/clock", clock)],  # its own use_sim_time clock: the one it publishes
    )
    return LaunchDescription([*arguments, policy, sim])
