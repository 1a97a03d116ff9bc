<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>actionground_ros</name>
  <version>0.1.0</version>
  <description>
    ActionGround: training-free runtime refinement of frozen robot policies (VLA) for ROS 2.
    A phase-aware finite-state machine and an inertia-weighted Euler-Lagrange blend refine each
    7-D delta end-effector action before it becomes limit-safe joint commands (Agilex Piper, Franka Panda).
  </description>
  <maintainer email="team@actionground.dev">ActionGround team</maintainer>
  <license>MIT</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <!-- rosdep keys -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>pinocchio</exec_depend>            <!-- ros-jazzy-pinocchio; or pip: pin -->
  <exec_depend>python3-can</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>   <!-- sim demo plots -->
  <!-- pip only (no rosdep key resolves to these versions):
       mujoco>=3.2 (simulation bridge; the core never imports it),
       rosbags>=0.11 (the sim demo's rosbag2 MCAP recordings; mcap and mcap-ros2-support to read them in tests),
       example-robot-data (built-in Panda description),
       piper-sdk (tests only: cross-check against the vendor's FK). -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
