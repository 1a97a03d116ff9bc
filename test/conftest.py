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
# Every test file belongs to one layer, so one layer runs alone (``scripts/test -m core``):
#   core     the ROS-free library: core, sim, piper protocol/driver/simulator, evaluation
#   adapters msg_adapters and the messages it builds (no node)
#   node     one process: nodes over real DDS, their parameters and launch files
#   system   several processes or an installed workspace: sim_demo, ros2 run
# ``slow`` marks what takes longest (the system layer and the longest DDS tests): ``-m "not slow"``.
# test_package checks that every test file is in this table.
LAYERS = {
    "core": ("test_chunks", "test_config", "test_corrector", "test_lockstep", "test_demo", "test_dynamics", "test_evaluation",
             "test_fuzz_codec", "test_isolation", "test_libero", "test_limits", "test_metrics",
             "test_phase", "test_piper_codec", "test_piper_description", "test_piper_driver", "test_piper_supervisor",
             "test_piper_sim", "test_piper_vendor_sdk", "test_robot", "test_safety", "test_sim_judge",
             "test_sim_phases", "test_sim_policies", "test_sim_report", "test_sim_scene",
             "test_smoothing", "test_streaming", "test_supervisor", "test_supervisor_parts", "test_workspace", "test_interfaces",
             "test_sim_interfaces", "test_corrector_corpus",
             "test_core_types", "test_campaign", "test_learned"),
    "adapters": ("test_msg_adapters", "test_msg_adapters_images", "test_fuzz_adapters", "test_sim_recording"),
    "node": ("test_lockstep_node", "test_node", "test_node_outputs", "test_node_safety", "test_review_supervisor",
             "test_piper_bridge", "test_piper_safety", "test_policy_client", "test_sim_nodes",
             "test_sim_cameras", "test_readme_policy", "test_package", "test_launch_files", "test_runtime", "test_learned_node"),
    "system": ("test_sim_e2e", "test_sim_no_scene", "test_sim_policy_server", "test_ros2_run", "test_readme_commands"),
}
SLOW = frozenset(LAYERS["system"]) | {"test_piper_bridge", "test_node_safety", "test_piper_vendor_sdk"}
_LAYER_OF = {name: layer for layer, names in LAYERS.items() for name in names}


def pytest_collection_modifyitems(config, items):
    import pytest

    for item in items:
        name = item.path.stem
        layer = _LAYER_OF.get(name)
        if layer is not None:
            item.add_marker(getattr(pytest.mark, layer))
        if name in SLOW:
            item.add_marker(pytest.mark.slow)
