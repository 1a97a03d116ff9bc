"""Conversions between ROS 2 messages and ActionGround core types.

The only code that knows both ``sensor_msgs`` / ``std_msgs`` / ``geometry_msgs``
and :mod:`actionground_ros.core`. Pure functions, joints mapped by name, with
validation (see the node issue for the conversions it holds).
"""
