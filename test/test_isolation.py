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


# ---------------------------------------------------------------------- who imports whom
# A node may import the core, msg_adapters, sim/piper pieces and the shared node modules
# (parameters, runtime, control_loop); never another node or a runner (the harness, the demo,
# the evaluation).
_SHARED_STEMS = ("parameters", "runtime", "control_loop")
_NODE_SHARED = {f"actionground_ros.nodes.{m}" for m in _SHARED_STEMS}
_RUNNERS = ("actionground_ros.sim.harness", "actionground_ros.sim_demo", "actionground_ros.evaluation",
            "actionground_ros.libero", "actionground_ros.demo")


def _imports(path) -> set:
    """Every module a file imports, at any depth (function-level imports too), absolute."""
    import ast

    pkg = "actionground_ros.nodes"
    out = set()
    for n in ast.walk(ast.parse(path.read_text())):
        if isinstance(n, ast.Import):
            out |= {a.name for a in n.names}
        elif isinstance(n, ast.ImportFrom):
            base = n.module or ""
            if n.level:
                base = ".".join(pkg.split(".")[: len(pkg.split(".")) - n.level + 1] + ([base] if base else []))
            out.add(base)
            out |= {f"{base}.{a.name}" for a in n.names}
    return out


def _bad_imports(path) -> list:
    own = f"actionground_ros.nodes.{path.stem}"
    bad = []
    for m in sorted(_imports(path)):
        shared = any(m == s or m.startswith(s + ".") for s in _NODE_SHARED | {own})
        if m.startswith("actionground_ros.nodes.") and not shared:
            bad.append(m)
        elif m.startswith(_RUNNERS):
            bad.append(m)
    return bad


def test_no_node_imports_another_node_or_a_runner():
    from pathlib import Path

    nodes = sorted(p for p in (Path(__file__).resolve().parents[1] / "actionground_ros" / "nodes").glob("*.py")
                   if p.stem not in ("__init__", *_SHARED_STEMS))
    assert len(nodes) >= 5
    found = {p.stem: _bad_imports(p) for p in nodes}
    assert not any(found.values()), found


def test_the_import_check_can_fail(tmp_path):
    f = tmp_path / "some_node.py"
    f.write_text("def f():\n    from .mujoco_bridge import X\n    from actionground_ros.sim.harness import PHYSICS_DT\n"
                 "from .parameters import NodeParam\n")
    assert _bad_imports(f) == ["actionground_ros.nodes.mujoco_bridge", "actionground_ros.nodes.mujoco_bridge.X",
                               "actionground_ros.sim.harness", "actionground_ros.sim.harness.PHYSICS_DT"]
