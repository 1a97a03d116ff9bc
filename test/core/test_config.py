"""Config dataclasses: faithful defaults, validation that reports everything at once."""

import math

import pytest

from actionground_ros.core import ConfigError, CorrectorConfig, parameter_table
from actionground_ros.core.config import BlendConfig


def test_defaults_are_the_papers_constants():
    cfg = CorrectorConfig()
    assert cfg.mode == "actionground_el"
    assert cfg.phase.grasp_radius == 0.06 and cfg.phase.place_radius == 0.06
    assert cfg.phase.lift_height == 0.01 and cfg.phase.lift_reference == "table"
    assert cfg.phase.phase_memory is False and cfg.phase.hysteresis == 0.0
    assert cfg.correction.grasp_beta == 0.5
    assert cfg.correction.lift_bias == 0.02
    assert cfg.correction.transport_alpha == 0.92
    assert cfg.correction.place_d_thresh == 0.06
    assert cfg.blend.cap == 0.05
    assert cfg.blend.gripper_override == 1.5
    assert cfg.blend.weighting == "inertia" and cfg.blend.gated is False
    assert cfg.blend.residual_eps == 0.05
    assert cfg.blend.temporal_alpha == 0.85


def test_every_error_reported_at_once_with_parameter_value_rule():
    with pytest.raises(ConfigError) as err:
        CorrectorConfig.from_dict({
            "mode": "fast",
            "blend": {"cap": 1.5, "weighting": "softmax"},
            "phase.grasp_radius": -0.01,
            "correction": {"grasp_waypoint_offset": [0.0, 0.0]},
            "action.policy_period": math.nan,
        })
    issues = {i.parameter: i for i in err.value.issues}
    assert set(issues) == {"mode", "blend.cap", "blend.weighting", "phase.grasp_radius",
                           "correction.grasp_waypoint_offset", "action.policy_period"}
    assert "actionground_el" in issues["mode"].rule  # lists the valid choices
    assert issues["blend.cap"].value == 1.5 and "<= 1.0" in issues["blend.cap"].rule
    assert "3 numbers" in issues["correction.grasp_waypoint_offset"].rule
    text = str(err.value)
    assert "6 problem(s)" in text and "blend.cap = 1.5" in text


def test_unknown_keys_reported_with_valid_names_together_with_value_errors():
    with pytest.raises(ConfigError) as err:
        CorrectorConfig.from_dict({"blend": {"capp": 0.1}, "modee": "x", "blend.cap": -1})
    params = [i.parameter for i in err.value.issues]
    assert "blend.capp" in params and "modee" in params and "blend.cap" in params
    capp = next(i for i in err.value.issues if i.parameter == "blend.capp")
    assert "cap" in capp.rule


def test_types_are_checked():
    with pytest.raises(ConfigError) as err:
        CorrectorConfig.from_dict({"blend.gated": "yes", "execution.ik_iterations": 2.5,
                                   "phase.lift_height": True})
    assert {i.parameter for i in err.value.issues} == {
        "blend.gated", "execution.ik_iterations", "phase.lift_height"}


def test_cross_field_rule():
    with pytest.raises(ConfigError, match="gripper_closed"):
        CorrectorConfig.from_dict({"action": {"gripper_open": 1.0, "gripper_closed": 1.0}})


def test_direct_construction_validates_nested_groups():
    with pytest.raises(ConfigError, match="blend.cap"):
        CorrectorConfig(blend=BlendConfig(cap=-0.1))


def test_nested_and_dotted_forms_agree_and_roundtrip():
    a = CorrectorConfig.from_dict({"mode": "temporal", "blend": {"cap": 0.1}})
    b = CorrectorConfig.from_dict({"mode": "temporal", "blend.cap": 0.1})
    assert a == b
    assert CorrectorConfig.from_dict(a.to_dict()) == a
    c = a.replace(**{"phase.hysteresis": 0.01})
    assert c.phase.hysteresis == 0.01 and c.blend.cap == 0.1


def test_parameter_table_documents_every_parameter():
    rows = parameter_table()
    names = [r["name"] for r in rows]
    assert len(names) == len(set(names)) == len(CorrectorConfig().to_dict())
    for r in rows:
        assert r["description"], r["name"]
    units = {r["name"]: r["unit"] for r in rows}
    assert units["phase.grasp_radius"] == "m"
    assert units["blend.residual_eps"] == "N m"
    assert units["action.policy_period"] == "s"


# ---------------------------------------------------------------------- found by an adversarial campaign
# (params files and config values a user can get wrong: each gives a ConfigError / RobotModelError
# naming the parameter, never an OverflowError, a UnicodeDecodeError or a Boost.Python error, and a
# typo in a corrector group is reported, not dropped)
from actionground_ros.core.errors import RobotModelError  # noqa: E402
from actionground_ros.core.params import build_from_params, load_params  # noqa: E402
import actionground_ros.core.descriptions.piper as piper_desc  # noqa: E402

CLEAN = (ConfigError, RobotModelError)



@pytest.mark.parametrize("key,value", [("blend.cap", 10**400), ("smoothing.window", 10**400),
                                        ("correction.grasp_waypoint_offset", [10**400, 0, 0])])
def test_huge_integer_gives_config_error_not_overflow(key, value):
    # YAML parses a long digit string as a Python int; validation must name the parameter.
    with pytest.raises(ConfigError) as exc:
        CorrectorConfig.from_dict({key: value})
    assert key in str(exc.value)


def test_misspelled_corrector_parameter_in_params_file_is_reported(tmp_path):
    p = tmp_path / "p.yaml"
    p.write_text("actionground_node:\n  ros__parameters:\n    robot: piper\n    blend: {caps: 0.5}\n")
    # CorrectorConfig.from_dict reports 'blend.caps' as unknown; build_from_params drops it silently
    # (the demo, sim harness, libero harness and evaluation runner discard the 'rest').
    with pytest.raises(ConfigError, match="blend.caps"):
        build_from_params(load_params(p))


@pytest.mark.parametrize("value", ["one", None, float("nan"), 1.7])
def test_bad_dh_is_offset_is_a_config_error(value):
    with pytest.raises(CLEAN, match="dh_is_offset"):
        build_from_params({"robot": "piper", "dh_is_offset": value})


def _urdf(tmp_path):
    p = tmp_path / "piper.urdf"
    p.write_text(piper_desc.piper_urdf())
    return str(p)


@pytest.mark.parametrize("extra", [{"ee_frame": 7}, {"ee_frame": ["link6"]},
                                   {"ee_frame": piper_desc.EE_FRAME, "arm_joints": 6},
                                   {"ee_frame": piper_desc.EE_FRAME, "gripper_joints": 7}])
def test_bad_robot_key_types_are_clean_errors(tmp_path, extra):
    with pytest.raises(CLEAN):
        build_from_params({"robot_description": _urdf(tmp_path), **extra})


def test_non_utf8_params_file_is_a_config_error(tmp_path):
    p = tmp_path / "bin.yaml"
    p.write_bytes(b"\xff\xfe\x00\x01garbage")
    with pytest.raises(ConfigError, match="params_file"):
        load_params(p)


@pytest.mark.parametrize("key", ["action.position_scale", "action.rotation_scale"])
def test_a_subnormal_action_scale_is_refused(key):
    # 5e-324 passed "> 0" and made 1/scale infinite in the phase guidance: a non-finite action.
    with pytest.raises(ConfigError, match=key):
        CorrectorConfig.from_dict({key: 5e-324})
