"""Test configuration: DDS stays on loopback and each test process gets a ROS
domain of its own, before anything can import rclpy."""

import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# Domains 1..100; a pid-derived one keeps concurrent runs from hearing each other.
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))

# Headless offscreen rendering for the camera tests: MuJoCo picks its GL backend when it is
# first imported, so it is chosen here, before any test module imports it (Mesa's EGL when
# installed, as actionground_ros.sim.cameras.ensure_gl_backend does for the bridge).
import ctypes.util  # noqa: E402

if not os.environ.get("MUJOCO_GL"):
    os.environ["MUJOCO_GL"] = "egl" if ctypes.util.find_library("EGL") else "osmesa"
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
