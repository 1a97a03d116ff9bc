"""Sim-in-the-loop: mujoco_bridge, actionground_node and the stand-in policy (needs a full ROS 2
install with launch_ros; without one, scripts/demo runs the same three nodes as processes).

    ros2 launch actionground_ros sim_in_the_loop.launch.py [robot:=piper] [layout:=4] [failures:="noise=0.2"]
        [action_interface:=joint_absolute] [rotation_format:=rotvec]

action_interface / rotation_format set the action space both sides speak: the stand-in
publishes in it and actionground_node reads it (its action.interface / action.rotation_format),
so the two cannot disagree.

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
        DeclareLaunchArgument("action_interface", default_value="ee_delta_normalized",
                              description="the policy's action space (actionground_node action.interface)"),
        DeclareLaunchArgument("rotation_format", default_value="rotvec",
                              description="ee_absolute's rotation layout: rotvec, rpy or quaternion"),
        Node(package="actionground_ros", executable="mujoco_bridge", name="mujoco_bridge", output="screen",
             # the plant's armature: actionground_node's dynamics.armature, from the same file
             parameters=[{"robot": robot, "layout": LaunchConfiguration("layout"), "node_params_file": params_file}]),
        Node(package="actionground_ros", executable="actionground_node", name="actionground_node", output="screen",
             parameters=[params_file, {"use_sim_time": True,
                                       "action.interface": LaunchConfiguration("action_interface"),
                                       "action.rotation_format": LaunchConfiguration("rotation_format")}]),
        Node(package="actionground_ros", executable="stand_in_policy", name="stand_in_policy", output="screen",
             parameters=[{"robot": robot, "failures": LaunchConfiguration("failures"), "autostart": True,
                          "use_sim_time": True, "action_interface": LaunchConfiguration("action_interface"),
                          "rotation_format": LaunchConfiguration("rotation_format")}]),
    ])
