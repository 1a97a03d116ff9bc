"""Sim-in-the-loop: mujoco_bridge, actionground_node and the stand-in policy (needs a full ROS 2
install with launch_ros; without one, scripts/demo runs the same three nodes as processes).

    ros2 launch actionground_ros sim_in_the_loop.launch.py [robot:=piper] [layout:=4] [failures:="noise=0.2"]

The bridge publishes /clock; the other two run with use_sim_time. The policy starts
publishing at once (autostart); episodes: ros2 service call /mujoco_bridge/reset std_srvs/srv/Trigger.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node


def generate_launch_description():
    share = get_package_share_directory("actionground_ros")
    robot = LaunchConfiguration("robot")
    params_file = LaunchConfiguration("params_file")
    return LaunchDescription([
        DeclareLaunchArgument("robot", default_value="piper", description="piper or panda"),
        DeclareLaunchArgument("params_file",
                              default_value=PythonExpression(["'" + os.path.join(share, "config") + "/' + '", robot,
                                                              "' + '.yaml'"]),
                              description="params file of actionground_node (default: the installed config/<robot>.yaml)"),
        DeclareLaunchArgument("layout", default_value="0", description="scene layout T0..T9"),
        DeclareLaunchArgument("failures", default_value="noise=0.2", description="stand-in policy failure modes"),
        Node(package="actionground_ros", executable="mujoco_bridge", name="mujoco_bridge", output="screen",
             # the plant's armature: actionground_node's dynamics.armature, from the same file
             parameters=[{"robot": robot, "layout": LaunchConfiguration("layout"), "node_params_file": params_file}]),
        Node(package="actionground_ros", executable="actionground_node", name="actionground_node", output="screen",
             parameters=[params_file, {"use_sim_time": True}]),
        Node(package="actionground_ros", executable="stand_in_policy", name="stand_in_policy", output="screen",
             parameters=[{"robot": robot, "failures": LaunchConfiguration("failures"), "autostart": True,
                          "use_sim_time": True}]),
    ])
