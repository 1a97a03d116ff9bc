"""The core is a library: importing it loads neither ROS nor MuJoCo."""

import subprocess
import sys


def test_core_import_loads_no_rclpy_and_no_mujoco():
    code = (
        "import sys, actionground_ros.core, actionground_ros.core.descriptions.piper, "
        "actionground_ros.core.descriptions.panda\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'mujoco', 'rosidl_runtime_py'))\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"core imported {out.stdout.strip()}"


def test_demo_import_loads_no_rclpy_and_no_mujoco():
    code = ("import sys, actionground_ros.demo\n"
            "print(','.join(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'mujoco')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_the_isolation_check_can_fail():
    # Guard against a vacuous test: the same probe does see a module we import on purpose.
    code = "import sys, json\nprint('json' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True"
