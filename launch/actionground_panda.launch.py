"""actionground_node for the Franka Panda (needs a full ROS 2 install with launch_ros).

    ros2 launch actionground_ros actionground_panda.launch.py [params_file:=/path/to/my_panda.yaml]

Commands stream at the Panda's 1 kHz; feedback is read from the topic set by
joint_states_topic in config/panda.yaml.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory("actionground_ros"), "config", "panda.yaml")
    params_file = LaunchConfiguration("params_file")
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=default_params,
                              description="ROS 2 params file of actionground_node (default: the installed config/panda.yaml)"),
        Node(
            package="actionground_ros",
            executable="actionground_node",
            name="actionground_node",
            output="screen",
            emulate_tty=True,
            parameters=[params_file],
        ),
    ])
