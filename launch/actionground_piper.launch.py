"""actionground_node for the Agilex Piper (needs a full ROS 2 install with launch_ros).

    ros2 launch actionground_ros actionground_piper.launch.py [params_file:=/path/to/my_piper.yaml]

Feedback: the official Piper driver publishes the measured joints on
joint_states_single (and takes commands on /joint_states), so config/piper.yaml
sets joint_states_topic: joint_states_single; never feed /joint_states back.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory("actionground_ros"), "config", "piper.yaml")
    params_file = LaunchConfiguration("params_file")
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=default_params,
                              description="ROS 2 params file of actionground_node (default: the installed config/piper.yaml)"),
        Node(
            package="actionground_ros",
            executable="actionground_node",
            name="actionground_node",
            output="screen",
            emulate_tty=True,
            parameters=[params_file],
        ),
    ])
