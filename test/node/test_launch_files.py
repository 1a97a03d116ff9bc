"""The ROS 2 launch files, checked statically (``launch`` / ``launch_ros`` are not installed here).

Each ``launch/*.launch.py`` is parsed with ``ast``: every ``Node(...)`` it starts
must name a console_scripts entry of setup.py, a params file that exists in
config/ and is installed to share/, the node name the params files are keyed on,
and only parameters the node declares. setup.py is evaluated with ``setup()``
stubbed, so the checks see the data_files and entry points it really computes.
"""

from __future__ import annotations

import ast
import runpy
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PKG = "actionground_ros"
LAUNCH_FILES = sorted((ROOT / "launch").glob("*.launch.py"))
ROBOT_LAUNCH_FILES = [p for p in LAUNCH_FILES if p.name.startswith("actionground_")]
EXTRA_PARAMS = {"autostart", "use_sim_time"}


# ---------------------------------------------------------------------------- setup.py, evaluated
@pytest.fixture(scope="module")
def setup_kwargs():
    import setuptools

    captured = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(ROOT)  # setup.py globs relative to its folder, as colcon runs it
        mp.setattr(setuptools, "setup", lambda **kw: captured.update(kw))
        runpy.run_path(str(ROOT / "setup.py"), run_name="__main__")
    assert captured, "setup.py did not call setup()"
    return captured


def console_scripts(kw) -> set[str]:
    return {e.split("=")[0].strip() for e in kw["entry_points"]["console_scripts"]}


def installed_files(kw) -> dict[str, set[str]]:
    """{destination folder: {repository-relative source files}}."""
    out: dict[str, set[str]] = {}
    for dest, files in kw["data_files"]:
        out.setdefault(dest, set()).update(files)
    return out


# ---------------------------------------------------------------------------- launch files, parsed
def _const(node):
    return node.value if isinstance(node, ast.Constant) else None


def _call_name(call: ast.Call) -> str:
    f = call.func
    return f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")


def analyse(source: str) -> dict:
    """What a launch file starts: Node(...) calls, the yaml names it mentions, launch arguments."""
    tree = ast.parse(source)
    nodes, yamls, arguments = [], set(), {}
    for n in ast.walk(tree):
        if isinstance(n, ast.Constant) and isinstance(n.value, str) and n.value.endswith(".yaml"):
            yamls.add(n.value)
        if not isinstance(n, ast.Call):
            continue
        name = _call_name(n)
        kw = {k.arg: k.value for k in n.keywords if k.arg}
        if name == "Node":
            params, param_names = kw.get("parameters"), []
            if isinstance(params, (ast.List, ast.Tuple)):
                for item in params.elts:
                    if isinstance(item, ast.Dict):
                        param_names += [_const(k) for k in item.keys]
            nodes.append(dict(package=_const(kw.get("package")), executable=_const(kw.get("executable")),
                              name=_const(kw.get("name")), parameters=params, parameter_names=param_names))
        elif name == "DeclareLaunchArgument":
            arg = _const(n.args[0]) if n.args else _const(kw.get("name"))
            arguments[arg] = kw.get("default_value")
        elif name == "LaunchConfiguration" and n.args:
            arguments.setdefault(_const(n.args[0]), None)
    return dict(tree=tree, nodes=nodes, yamls=yamls, arguments=arguments)


def problems(info: dict, executables: set[str], installed_configs: set[str], declared: dict) -> list[str]:
    """Every reason a launch file would fail on a ROS install (empty: fine).

    ``declared``: executable -> (the node name its params files / services expect, its parameters).
    """
    out = []
    if not info["nodes"]:
        out.append("starts no Node")
    for node in info["nodes"]:
        if node["package"] != PKG:
            out.append(f"package {node['package']!r} is not {PKG}")
        if node["executable"] not in executables:
            out.append(f"executable {node['executable']!r} is not a console_scripts entry of setup.py")
        # an unknown executable (already reported) is checked as if it were actionground_node
        name, params = declared.get(node["executable"], declared["actionground_node"])
        if node["name"] != name:
            out.append(f"node name {node['name']!r}: {node['executable']}'s params files and services are keyed on {name}")
        if node["parameters"] is None:
            out.append("Node without parameters=")
        for p in node["parameter_names"]:
            if p not in params:
                out.append(f"parameter {p!r} is not declared by {name}")
    for y in info["yamls"]:
        if not (ROOT / "config" / y).is_file():
            out.append(f"params file config/{y} does not exist")
        elif f"config/{y}" not in installed_configs:
            out.append(f"config/{y} is not installed by setup.py's data_files")
    return out


@pytest.fixture(scope="module")
def declared_parameters():
    pytest.importorskip("rclpy")  # nodes.parameters imports rcl_interfaces
    from actionground_ros.core import parameter_table
    from actionground_ros.nodes.parameters import NODE_PARAMS

    return {p.name for p in NODE_PARAMS} | {r["name"] for r in parameter_table()} | EXTRA_PARAMS


@pytest.fixture(scope="module")
def declared_by_executable(declared_parameters):
    out = {"actionground_node": ("actionground_node", declared_parameters)}
    try:
        from actionground_ros.nodes.mujoco_bridge import BRIDGE_PARAMS
        from actionground_ros.nodes.stand_in_policy import POLICY_PARAMS
    except ImportError:  # no mujoco: the sim launch file is not checked
        return out
    out["mujoco_bridge"] = ("mujoco_bridge", {p.name for p in BRIDGE_PARAMS} | EXTRA_PARAMS)
    out["stand_in_policy"] = ("stand_in_policy", {p.name for p in POLICY_PARAMS} | EXTRA_PARAMS)
    return out


@pytest.fixture(scope="module")
def context(setup_kwargs, declared_by_executable):
    files = installed_files(setup_kwargs)
    return dict(executables=console_scripts(setup_kwargs),
                installed_configs=files.get(f"share/{PKG}/config", set()),
                declared=declared_by_executable)


def test_there_is_a_launch_file_per_robot():
    assert {p.name for p in LAUNCH_FILES} >= {"actionground_piper.launch.py", "actionground_panda.launch.py"}


def test_setup_installs_the_launch_files_and_every_config(setup_kwargs):
    files = installed_files(setup_kwargs)
    launch = files.get(f"share/{PKG}/launch", set())
    assert launch == {str(p.relative_to(ROOT)) for p in (ROOT / "launch").glob("*.py")}
    assert {f"launch/{p.name}" for p in LAUNCH_FILES} <= launch
    assert files.get(f"share/{PKG}/config", set()) == {str(p.relative_to(ROOT)) for p in (ROOT / "config").glob("*.yaml")}
    assert f"resource/{PKG}" in files.get("share/ament_index/resource_index/packages", set())


@pytest.mark.parametrize("path", ROBOT_LAUNCH_FILES, ids=lambda p: p.name)
def test_launch_file_names_only_what_the_package_installs_and_declares(path, context):
    info = analyse(path.read_text())
    assert problems(info, **context) == []
    robot = path.name.split("_")[1].split(".")[0]  # actionground_<robot>.launch.py
    assert info["yamls"] == {f"{robot}.yaml"}
    # params_file argument, defaulting to the installed config (get_package_share_directory).
    assert "params_file" in info["arguments"] and info["arguments"]["params_file"] is not None
    src = ast.unparse(info["tree"])
    assert f"get_package_share_directory('{PKG}')" in src
    assert "generate_launch_description" in {f.name for f in ast.walk(info["tree"]) if isinstance(f, ast.FunctionDef)}
    params = info["nodes"][0]["parameters"]
    assert "LaunchConfiguration('params_file')" in src and isinstance(params, ast.List)


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=lambda p: p.name)
def test_params_file_of_each_launch_file_sets_only_declared_parameters(path, declared_parameters):
    from actionground_ros.core.params import load_params

    for y in analyse(path.read_text())["yamls"]:
        unknown = set(load_params(ROOT / "config" / y)) - declared_parameters
        assert not unknown, f"{y}: {sorted(unknown)}"


def test_sim_launch_file_starts_the_three_sim_nodes_with_sim_time(context):
    pytest.importorskip("mujoco")
    info = analyse((ROOT / "launch" / "sim_in_the_loop.launch.py").read_text())
    assert problems(info, **context) == []
    assert {n["executable"] for n in info["nodes"]} == {"mujoco_bridge", "actionground_node", "stand_in_policy"}
    for n in info["nodes"]:
        if n["executable"] != "mujoco_bridge":  # the clock's source runs on wall time
            assert "use_sim_time" in n["parameter_names"], n["executable"]


def test_piper_launch_file_says_feedback_is_joint_states_single():
    text = (ROOT / "launch" / "actionground_piper.launch.py").read_text()
    assert "joint_states_single" in text


def test_the_checks_can_fail(context):
    # Guard against vacuous checks: a launch file with every mistake is caught on each.
    bad = (
        "from launch_ros.actions import Node\n"
        "def generate_launch_description():\n"
        "    return [Node(package='actionground_ros', executable='actionground_nod', name='ag',\n"
        "                 parameters=['config/no_such.yaml', {'mode': 'baseline', 'joint_state_priod': 0.1}])]\n"
    )
    found = problems(analyse(bad), **context)
    assert any("'actionground_nod'" in p for p in found)
    assert any("'ag'" in p for p in found)
    assert any("'joint_state_priod'" in p for p in found)
    assert not any("'mode'" in p for p in found)
    assert any("config/no_such.yaml" in p for p in found)
    assert len(found) == 4, found


def test_the_demo_starts_what_the_sim_launch_file_starts(setup_kwargs):
    """scripts/demo runs the sim-in-the-loop nodes as processes (no ``launch`` here): the same
    executables, each as the module its console script names, on sim time where the launch
    file gives it use_sim_time (sim_demo.runner.SIM_IN_THE_LOOP is the one table)."""
    pytest.importorskip("rclpy")
    from actionground_ros.sim_demo.runner import POLICY_CLIENT, SIM_IN_THE_LOOP

    info = analyse((ROOT / "launch" / "sim_in_the_loop.launch.py").read_text())
    launched = {n["executable"]: "use_sim_time" in n["parameter_names"] for n in info["nodes"]}
    assert launched == {exe: sim_time for exe, (_, sim_time) in SIM_IN_THE_LOOP.items()}
    scripts = dict(e.replace(" ", "").split("=") for e in setup_kwargs["entry_points"]["console_scripts"])
    for exe, (module, _) in {**SIM_IN_THE_LOOP, "policy_client": POLICY_CLIENT}.items():
        assert scripts[exe].split(":")[0] == module, exe


def test_sim_launch_file_gives_the_node_and_the_stand_in_one_action_interface(context):
    # Set apart, the stand-in could publish joint targets the node reads as end-effector deltas.
    pytest.importorskip("mujoco")
    from actionground_ros.core import parameter_table
    from actionground_ros.nodes.stand_in_policy import POLICY_PARAMS

    info = analyse((ROOT / "launch" / "sim_in_the_loop.launch.py").read_text())
    assert problems(info, **context) == []
    by_exe = {n["executable"]: n for n in info["nodes"]}
    pairs = {"action_interface": ("action.interface", "action_interface"),
             "rotation_format": ("action.rotation_format", "rotation_format")}
    corrector_defaults = {r["name"]: r["default"] for r in parameter_table()}
    policy_defaults = {p.name: p.default for p in POLICY_PARAMS}
    for argument, (node_param, policy_param) in pairs.items():
        for exe, param in (("actionground_node", node_param), ("stand_in_policy", policy_param)):
            given = [item for item in by_exe[exe]["parameters"].elts if isinstance(item, ast.Dict)]
            values = {_const(k): ast.unparse(v) for d in given for k, v in zip(d.keys, d.values)}
            assert values.get(param) == f"LaunchConfiguration('{argument}')", (exe, param, values)
        default = _const(info["arguments"][argument])
        assert default == corrector_defaults[node_param] == policy_defaults[policy_param], argument
