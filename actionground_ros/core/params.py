"""Read a ROS 2 parameters file (YAML) into a robot and a corrector config.

The same files the node loads with ``--ros-args --params-file`` are usable
without ROS (the demo, the fast harness, tests). Layout::

    actionground_node:
      ros__parameters:
        robot: piper            # or panda, or robot_description: <URDF path or text>
        mode: actionground_el
        action: {position_scale: 0.05, ...}
        ...

Nested groups and dotted names are equivalent (ROS flattens both to dots).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import yaml

from .config import CorrectorConfig
from .errors import ConfigError, ConfigIssue
from .robot import BUILTIN_ROBOTS, DEFAULT_ARMATURE, RobotModel

#: Keys that select and build the robot rather than configure the corrector.
ROBOT_KEYS = ("robot", "dh_is_offset", "robot_description", "ee_frame", "arm_joints", "gripper_joints")
_CORRECTOR_KEYS = tuple(CorrectorConfig().to_dict())


def load_params(path: str | Path, node: str = "actionground_node") -> dict[str, Any]:
    """The flat ``{dotted_name: value}`` parameters of ``node`` in a params file.

    Matches the node name, ``/node`` and the ``/**`` wildcard like ROS does
    (a node-specific entry wins over the wildcard).

    Raises:
        ConfigError: the file is missing, is not YAML, or has no section for the node.
    """
    p = Path(path)
    if not p.is_file():
        raise ConfigError([ConfigIssue("params_file", str(p), "file does not exist")])
    try:
        doc = yaml.safe_load(p.read_text(encoding="utf-8")) or {}
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise ConfigError([ConfigIssue("params_file", str(p), f"is not valid YAML (UTF-8): {exc}")]) from exc
    flat: dict[str, Any] = {}
    found = False
    for key in ("/**", node, "/" + node):
        section = doc.get(key) if isinstance(doc, Mapping) else None
        if isinstance(section, Mapping) and isinstance(section.get("ros__parameters"), Mapping):
            flat.update(_flatten(section["ros__parameters"]))
            found = True
    if not found:
        raise ConfigError([ConfigIssue("params_file", str(p),
                                       f"has no '{node}: ros__parameters:' section (or '/**')")])
    return flat


#: The corrector's parameter groups (the part of its keys before the dot).
_CORRECTOR_GROUPS = frozenset(k.split(".", 1)[0] for k in _CORRECTOR_KEYS if "." in k)


def _flatten(values: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in values.items():
        if isinstance(v, Mapping):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def split_params(params: Mapping[str, Any]) -> tuple[dict, dict, dict]:
    """Split flat parameters into (robot keys, corrector keys, the rest).

    A key in a corrector group (``blend.caps``) that is no corrector key goes with the
    corrector keys, so that CorrectorConfig reports it as unknown: no node parameter lives in
    those groups, so it is a typo, and "the rest" would drop it silently (the harnesses and
    the evaluation take the config and ignore the rest)."""
    robot = {k: v for k, v in params.items() if k in ROBOT_KEYS}
    corr = {k: v for k, v in params.items() if k in _CORRECTOR_KEYS or k.split(".", 1)[0] in _CORRECTOR_GROUPS}
    rest = {k: v for k, v in params.items() if k not in robot and k not in corr}
    return robot, corr, rest


def robot_from_params(params: Mapping[str, Any], armature: str = DEFAULT_ARMATURE) -> RobotModel:
    """Build the robot named by ``robot`` (built-in) or ``robot_description`` (URDF).

    Args:
        params: The robot keys (:data:`ROBOT_KEYS`).
        armature: ``dynamics.armature`` (one of ``ARMATURE_SOURCES``). A URDF
            robot has no Menagerie values: with ``"menagerie"`` it keeps the
            URDF's (none, source "urdf").
    """
    desc = params.get("robot_description") or ""
    if desc:
        if not params.get("ee_frame"):
            raise ConfigError([ConfigIssue("ee_frame", params.get("ee_frame"),
                                           "required with robot_description: the end-effector frame name")])
        return RobotModel.from_urdf(desc, ee_frame=params["ee_frame"],
                                    arm_joints=_names(params.get("arm_joints")) or None,
                                    gripper_joints=_names(params.get("gripper_joints")),
                                    armature=None if armature == "menagerie" else armature)
    name = params.get("robot", "piper")
    if name not in BUILTIN_ROBOTS:
        raise ConfigError([ConfigIssue("robot", name, f"must be one of {list(BUILTIN_ROBOTS)} "
                                                      "or set robot_description to a URDF")])
    if name == "piper":
        dh = params.get("dh_is_offset", 1)
        if isinstance(dh, bool) or dh not in (0, 1):
            raise ConfigError([ConfigIssue("dh_is_offset", dh, "must be 0 or 1 (the firmware's joint-zero convention, "
                                                               "piper_sdk's dh_is_offset; 1 for current firmware)")])
        return RobotModel.piper(dh_is_offset=int(dh), armature=armature)
    return RobotModel.builtin(name, armature=armature)


def _names(value) -> tuple[str, ...]:
    """Joint names from a list or a comma-separated string (ROS parameters)."""
    if not value:
        return ()
    if not isinstance(value, (str, list, tuple)):
        raise ConfigError([ConfigIssue("arm_joints / gripper_joints", value,
                                       "must be a list of joint names or a comma-separated string")])
    items = value.split(",") if isinstance(value, str) else value
    return tuple(str(v).strip() for v in items if str(v).strip())


def build_from_params(params: Mapping[str, Any]) -> tuple[RobotModel, CorrectorConfig, dict]:
    """(robot, corrector config, node-only parameters) from flat parameters."""
    robot_p, corr_p, rest = split_params(params)
    config = CorrectorConfig.from_dict(corr_p)
    return robot_from_params(robot_p, armature=config.dynamics.armature), config, rest
