"""Package layout that colcon and `ros2 run` rely on, and the params files."""

import configparser
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from actionground_ros.core import ConfigError, CorrectorConfig
from actionground_ros.core.params import build_from_params, load_params

ROOT = Path(__file__).resolve().parents[2]


def test_package_xml_format3_and_dependencies():
    root = ET.parse(ROOT / "package.xml").getroot()
    assert root.get("format") == "3"
    assert root.findtext("name") == "actionground_ros"
    deps = {e.text for e in root.iter("exec_depend")}
    for d in ("rclpy", "std_msgs", "sensor_msgs", "geometry_msgs", "trajectory_msgs", "diagnostic_msgs",
              "std_srvs", "lifecycle_msgs", "python3-numpy", "pinocchio", "python3-can"):
        assert d in deps, d
    assert root.find("export/build_type").text == "ament_python"


def test_setup_cfg_installs_executables_where_ros2_run_looks():
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    assert cfg["develop"]["script_dir"] == "$base/lib/actionground_ros"
    assert cfg["install"]["install_scripts"] == "$base/lib/actionground_ros"
    assert (ROOT / "resource" / "actionground_ros").is_file()


def test_console_scripts_point_at_real_functions():
    text = (ROOT / "setup.py").read_text()
    entries = re.findall(r'"(\w+) = ([\w.]+):(\w+)"', text)
    assert entries
    import importlib
    for _, module, func in entries:
        assert callable(getattr(importlib.import_module(module), func))


@pytest.mark.parametrize("name, robot", [("piper.yaml", "piper"), ("panda.yaml", "panda")])
def test_params_files_load_into_a_robot_and_a_valid_config(name, robot):
    params = load_params(ROOT / "config" / name)
    r, cfg, rest = build_from_params(params)
    assert r.name == robot and isinstance(cfg, CorrectorConfig)
    # The corrector's grasp point is the one the scene's grasp and the stand-in expert use.
    from actionground_ros.sim.policies import GRASP_OFFSET
    assert cfg.correction.grasp_waypoint_offset == (0.0, 0.0, GRASP_OFFSET[robot])


def test_params_errors_name_the_parameter(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("actionground_node:\n  ros__parameters:\n    mode: turbo\n    blend:\n      cap: 2.0\n")
    with pytest.raises(ConfigError) as err:
        build_from_params(load_params(bad))
    assert {i.parameter for i in err.value.issues} == {"mode", "blend.cap"}
    with pytest.raises(ConfigError, match="no 'other_node"):
        load_params(bad, node="other_node")
    with pytest.raises(ConfigError, match="robot"):
        build_from_params({"robot": "ur5"})
    wildcard = tmp_path / "w.yaml"
    wildcard.write_text("/**:\n  ros__parameters:\n    mode: baseline\n")
    assert load_params(wildcard)["mode"] == "baseline"


def test_docs_parameter_table_is_generated_from_the_config():
    from actionground_ros.core.config import parameter_markdown
    text = (ROOT / "docs" / "parameters.md").read_text()
    block = text.split("<!-- parameters:start -->\n")[1].split("\n<!-- parameters:end -->")[0]
    assert block == parameter_markdown(), "regenerate docs/parameters.md's table from parameter_markdown()"


def test_readme_gives_the_two_commands_and_ci_runs_the_test_one():
    text = (ROOT / "README.md").read_text()
    assert "scripts/demo" in text and "scripts/test" in text
    assert "scripts/test" in (ROOT / ".ci" / "run").read_text()


def test_docs_node_parameter_table_is_generated_from_the_declarations():
    from actionground_ros.nodes.parameters import node_parameter_markdown
    text = (ROOT / "docs" / "parameters.md").read_text()
    block = text.split("<!-- node-parameters:start -->\n")[1].split("\n<!-- node-parameters:end -->")[0]
    assert block == node_parameter_markdown(), "regenerate docs/parameters.md's table from node_parameter_markdown()"


@pytest.mark.parametrize("marker, module, name", [
    ("bridge-parameters", "actionground_ros.nodes.mujoco_bridge", "BRIDGE_PARAMS"),
    ("policy-parameters", "actionground_ros.nodes.stand_in_policy", "POLICY_PARAMS"),
    ("client-parameters", "actionground_ros.nodes.policy_client", "CLIENT_PARAMS"),
])
def test_docs_sim_node_parameter_tables_are_generated_from_the_declarations(marker, module, name):
    import importlib

    from actionground_ros.nodes.parameters import node_parameter_markdown
    pytest.importorskip("mujoco")
    params = getattr(importlib.import_module(module), name)
    text = (ROOT / "docs" / "nodes.md").read_text()
    block = text.split(f"<!-- {marker}:start -->\n")[1].split(f"\n<!-- {marker}:end -->")[0]
    assert block == node_parameter_markdown(params), f"regenerate docs/nodes.md's table from node_parameter_markdown({name})"


def test_every_test_file_has_one_layer():
    # A test file's directory under test/ is its pytest marker (core, adapters, node, system;
    # conftest.layer_of): a test file anywhere else would get none, and `pytest -m <layer>`
    # would silently leave it out.
    from conftest import LAYER_DIRS, layer_of

    test = ROOT / "test"
    files = sorted(str(p.relative_to(test)) for p in test.rglob("test_*.py"))
    assert len(files) >= 50
    outside = [f for f in files if f.split("/")[0] not in LAYER_DIRS or f.count("/") != 1]
    assert outside == [], f"move these test files into one of test/{{{','.join(LAYER_DIRS)}}}/"
    assert all(layer_of(test / f) == f.split("/")[0] for f in files)
    names = [f.split("/")[1] for f in files]
    assert sorted(names) == sorted(set(names)), "two test files of one name (pytest imports them by name)"
