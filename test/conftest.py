"""Test configuration: DDS stays on loopback and each test process gets a ROS
domain of its own, before anything can import rclpy."""

import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# A domain no other process on this machine uses now (found by the DDS ports bound), so that
# concurrent runs never hear each other (a pid-derived one alone collided with another run:
# its commands interleaved with the node's under test).
if not os.environ.get("ROS_DOMAIN_ID"):
    from actionground_ros.processes import free_domain_id  # no ROS import

    os.environ["ROS_DOMAIN_ID"] = str(free_domain_id())

# Headless offscreen rendering for the camera tests: MuJoCo picks its GL backend when it is
# first imported, so it is chosen here, before any test module imports it (Mesa's EGL when
# installed, as actionground_ros.sim.cameras.ensure_gl_backend does for the bridge).
import ctypes.util  # noqa: E402

if not os.environ.get("MUJOCO_GL"):
    os.environ["MUJOCO_GL"] = "egl" if ctypes.util.find_library("EGL") else "osmesa"
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])


# ---------------------------------------------------------------------- layers (pytest -m)
# A test file's directory is its layer and its pytest marker, so one layer runs alone
# (``scripts/test -m core``):
#   core/     the ROS-free library: core, sim, piper protocol/driver/simulator, evaluation
#   adapters/ msg_adapters and the messages it builds (no node)
#   node/     one process: nodes over real DDS, their parameters and launch files
#   system/   several processes or an installed workspace: sim_demo, ros2 run
# ``slow`` marks what takes longest: the whole system layer, and a file of another layer that
# says so itself (``pytestmark = pytest.mark.slow``): ``-m "not slow"`` skips them.
# support/ holds the helpers the tests import as plain modules (``from node_harness import
# Harness``) and their data; test_package checks that every test file is in one layer.
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

HERE = Path(__file__).resolve().parent
LAYER_DIRS = ("core", "adapters", "node", "system")
SLOW_LAYERS = ("system",)
if str(HERE / "support") not in sys.path:
    sys.path.insert(0, str(HERE / "support"))


def layer_of(path) -> str | None:
    """The layer of a test file: the directory under test/ it lives in (None outside them)."""
    try:
        top = Path(path).resolve().relative_to(HERE).parts[0]
    except (ValueError, IndexError):
        return None
    return top if top in LAYER_DIRS else None


def pytest_collection_modifyitems(config, items):
    import pytest

    for item in items:
        layer = layer_of(item.path)
        if layer is not None:
            item.add_marker(getattr(pytest.mark, layer))
            if layer in SLOW_LAYERS:
                item.add_marker(pytest.mark.slow)
