"""Test configuration: DDS stays on loopback and each test process gets a ROS
domain of its own, before anything can import rclpy."""

import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# Domains 1..100; a pid-derived one keeps concurrent runs from hearing each other.
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
