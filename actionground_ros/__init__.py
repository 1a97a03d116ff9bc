"""ActionGround for ROS 2: runtime refinement of frozen robot policies.

The library lives in :mod:`actionground_ros.core` (no ROS, no MuJoCo); the ROS
nodes are thin adapters around it.
"""

__version__ = "0.1.0"
