"""ROS parameter declarations of every node: one mechanism, each parameter declared once.

A :class:`NodeParam` carries type (its default's), unit, bounds, choices and a
description. actionground_node's corrector parameters come from the core's config
metadata (:func:`actionground_ros.core.parameter_table`), its watchdogs from the core's
:class:`~actionground_ros.core.WatchdogConfig` (:func:`watchdog_params`), its own (robot,
topics, rates) are listed here; the other nodes list theirs beside their code.
Declaration never stops at the first problem: a value from a params file with the
wrong type, out of range or not one of the choices, and an override of a parameter
the node does not have (a typo), are each recorded as a :class:`ConfigIssue` and the
default is kept. actionground_node reports them all at ``configure``
(:func:`declare_all`); the other nodes raise one :class:`ConfigError` listing them
all, with the node's own cross-checks (:func:`declare_params`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Optional

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

from actionground_ros.core import ConfigError, ConfigIssue, WatchdogConfig, parameter_table


@dataclass(frozen=True)
class NodeParam:
    """One node parameter: default (its type is the parameter's), unit, bounds, description,
    read-only; ``live=False``: a safety figure that cannot change while the node is active
    (applies at activation); ``choices``: the only values a string parameter may take."""

    name: str
    default: Any
    description: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    read_only: bool = False
    live: bool = True
    choices: tuple = ()


def config_params(cls) -> tuple[NodeParam, ...]:
    """The node parameters of a core config dataclass whose fields are declared with
    :func:`actionground_ros.core.config.param` (bounds: the inclusive ROS range from ge/gt
    and le/lt; a tuple default becomes a list, a ROS array)."""
    rows = []
    for f in dataclasses.fields(cls):
        meta = f.metadata
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        low = meta.get("ge") if meta.get("ge") is not None else meta.get("gt")
        high = meta.get("le") if meta.get("le") is not None else meta.get("lt")
        rows.append(NodeParam(f.name, list(default) if isinstance(default, tuple) else default,
                              meta["description"], meta.get("unit", ""), low, high,
                              live=meta.get("live", True), choices=tuple(meta.get("choices") or ())))
    return tuple(rows)


def watchdog_params() -> tuple[NodeParam, ...]:
    """actionground_node's watchdog parameters, from :class:`WatchdogConfig`'s fields."""
    return config_params(WatchdogConfig)


#: Node-level parameters (not corrector ones). Topic names are relative: remap or set them.
NODE_PARAMS = (
    NodeParam("autostart", True, "configure at startup, then activate as soon as fresh joint_states arrive (no lifecycle manager needed)", read_only=True),
    NodeParam("robot", "piper", "built-in robot: piper or panda (ignored when robot_description is set)", read_only=True),
    NodeParam("dh_is_offset", 1, "Piper joint-zero convention of the firmware (piper_sdk dh_is_offset)", low=0, high=1, read_only=True),
    NodeParam("robot_description", "", "URDF path or text of a custom robot (then ee_frame is required)", read_only=True),
    NodeParam("ee_frame", "", "end-effector frame of robot_description", read_only=True),
    NodeParam("arm_joints", "", "comma-separated arm joints of robot_description (empty: all non-gripper joints)", read_only=True),
    NodeParam("gripper_joints", "", "comma-separated gripper joints of robot_description (first: the gripper coordinate)", read_only=True),
    NodeParam("base_frame", "base_link", "frame_id that object/target poses and stamped actions must carry", read_only=True),
    NodeParam("action_topic", "policy/action", "policy action in: std_msgs/Float64MultiArray, 7 values or an [H, 7] chunk", read_only=True),
    NodeParam("action_stamped_topic", "policy/action_stamped", "stamped policy action(s) in: trajectory_msgs/JointTrajectory", read_only=True),
    NodeParam("pose_target_topic", "policy/pose_target", "absolute end-effector target in (action.interface ee_absolute): geometry_msgs/PoseStamped in base_frame, stamped with its observation's time; the gripper keeps its last command", read_only=True),
    NodeParam("joint_states_topic", "joint_states", "robot feedback in: sensor_msgs/JointState (the Piper driver's is joint_states_single)", read_only=True),
    NodeParam("object_pose_topic", "scene/object_pose", "object pose in: geometry_msgs/PoseStamped, base frame", read_only=True),
    NodeParam("target_pose_topic", "scene/target_pose", "placement target pose in: geometry_msgs/PoseStamped, base frame", read_only=True),
    NodeParam("refined_action_topic", "actionground/refined_action", "refined action out: std_msgs/Float64MultiArray", read_only=True),
    NodeParam("joint_command_topic", "actionground/joint_command", "joint position command out: sensor_msgs/JointState", read_only=True),
    NodeParam("joint_command_array_topic", "actionground/joint_position_command", "joint position command out for a forward position controller: std_msgs/Float64MultiArray", read_only=True),
    NodeParam("arm_command_topic", "actionground/arm_position_command", "arm-only joint position command out (6 values on the Piper, 7 on the Panda, arm joint order): std_msgs/Float64MultiArray for a forward_position_controller of the arm joints", read_only=True),
    NodeParam("gripper_command_topic", "actionground/gripper_command", "gripper position command out: std_msgs/Float64MultiArray, 1 value (finger 0 [m], or the stroke [m] with gripper_interface stroke)", read_only=True),
    NodeParam("joint_trajectory_topic", "actionground/joint_trajectory", "arm command out as trajectory_msgs/JointTrajectory, one point per control period (positions, velocities), for joint_trajectory_controller", read_only=True),
    NodeParam("trajectory_time_from_start", 0.01, "time_from_start of the streamed trajectory point: the controller reaches it this long after receipt", "s", 0.0001, 1.0, read_only=True),
    NodeParam("ee_pose_topic", "actionground/ee_pose", "measured end-effector pose out (forward kinematics of joint_states): geometry_msgs/PoseStamped in base_frame", read_only=True),
    NodeParam("ee_pose_command_topic", "actionground/ee_pose_command", "commanded end-effector pose out (of each joint command): geometry_msgs/PoseStamped in base_frame", read_only=True),
    NodeParam("gripper_interface", "fingers", "fingers: the gripper joints of the robot description (Piper joint7, joint8); stroke: one joint gripper_stroke_joint carrying the opening in metres of stroke, in and out (piper_ros: 'gripper', 0 .. 0.07 m)", read_only=True),
    NodeParam("gripper_stroke_joint", "gripper", "name of the stroke joint for gripper_interface stroke", read_only=True),
    NodeParam("joint_states_partial_fields", False, "accept joint_states whose velocity/effort are shorter than name but cover the arm joints (piper_ros publishes 6 velocities for 7 names)", read_only=True),
    NodeParam("debug_topic", "actionground/debug", "per-step debug out: diagnostic_msgs/DiagnosticStatus", read_only=True),
    NodeParam("command_rate", 0.0, "joint command rate; 0 = the robot's (Piper 200, Panda 1000)", "Hz", 0.0, 2000.0, read_only=True),
    NodeParam("activation_timeout", 2.0, "activate waits this long for fresh joint_states, else fails", "s", 0.0, 60.0),
    # The supervisor's figures: declared once, on the core's WatchdogConfig.
    *watchdog_params(),
    NodeParam("diagnostics_period", 1.0, "period of /diagnostics", "s", 0.05, 60.0, read_only=True),
    NodeParam("shadow", False, "dry run: compute and publish everything except joint commands"),
    NodeParam("hold", False, "hold the current position; new actions are rejected with reason 'hold'"),
)


#: The corrector parameters that cannot change while active (declared ``live=False`` in
#: core/config.py): the envelope, the workspace guard (safety limits), and the action interface
#: (queued chunk steps are read in it at their time).
ENVELOPE_PARAMS = frozenset(row["name"] for row in parameter_table() if not row["live"])


def _descriptor(description: str, unit: str, low, high, value, read_only: bool, live: bool = True) -> ParameterDescriptor:
    text = f"{description} [{unit}]" if unit else description
    d = ParameterDescriptor(description=text, read_only=read_only,
                            additional_constraints="" if live else "cannot change while active")
    if isinstance(value, bool):
        d.type = ParameterType.PARAMETER_BOOL
    elif isinstance(value, int):
        d.type = ParameterType.PARAMETER_INTEGER
        if low is not None and high is not None:
            d.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=0)]
    elif isinstance(value, float):
        d.type = ParameterType.PARAMETER_DOUBLE
        if low is not None and high is not None:
            d.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
    elif isinstance(value, str):
        d.type = ParameterType.PARAMETER_STRING
    elif isinstance(value, (list, tuple)):
        d.type = (ParameterType.PARAMETER_STRING_ARRAY if value and isinstance(value[0], str)
                  else ParameterType.PARAMETER_DOUBLE_ARRAY)
    return d


def declare_all(node) -> tuple[list[ConfigIssue], list[str]]:
    """Declare every node and corrector parameter on ``node``.

    Returns:
        (issues with values from the params file, corrector parameter names).
    """
    issues: list[ConfigIssue] = []
    overrides = dict(getattr(node, "_parameter_overrides", {}))
    specs = [(p.name, p.default, _descriptor(p.description, p.unit, p.low, p.high, p.default, p.read_only, p.live))
             for p in NODE_PARAMS]
    corrector_names = []
    for row in parameter_table():
        default = list(row["default"]) if isinstance(row["default"], tuple) else row["default"]
        low = row.get("ge") if row.get("ge") is not None else row.get("gt")
        high = row.get("le") if row.get("le") is not None else row.get("lt")
        desc = row["description"]
        if row.get("choices"):
            desc += f" (one of {', '.join(row['choices'])})"
        # Ranges only where both ends exist; open bounds are checked by the config.
        live = row["name"] not in ENVELOPE_PARAMS
        specs.append((row["name"], default, _descriptor(desc, row["unit"], low, high, default, False, live)))
        corrector_names.append(row["name"])
    issues.extend(_declare(node, specs))
    issues.extend(_unknown_overrides(node, {name for name, _, _ in specs}, "docs/parameters.md"))
    return issues, corrector_names


#: Parameters rclpy declares on every node itself: a params file may set them.
_RCLPY_PARAMS = frozenset({"use_sim_time", "qos_overrides", "start_type_description_service"})


def _declare(node, specs: Iterable[tuple[str, Any, ParameterDescriptor]]) -> list[ConfigIssue]:
    """Declare ``(name, default, descriptor)`` on ``node``; a rejected override becomes an
    issue (the default is declared instead), so every one is found in one pass."""
    issues: list[ConfigIssue] = []
    overrides = dict(getattr(node, "_parameter_overrides", {}))
    for name, default, desc in specs:
        try:
            node.declare_parameter(name, default, desc)
        except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
            raw = overrides.get(name)
            value = raw.value if raw is not None else None
            kind = "type" if isinstance(exc, InvalidParameterTypeException) else "range"
            rule = (f"must be of type {type(default).__name__} (e.g. {default!r})" if kind == "type"
                    else f"out of range: {desc.description}")
            issues.append(ConfigIssue(name, value, rule))
            node.declare_parameter(name, default, desc, ignore_override=True)
    return issues


def _unknown_overrides(node, known: set, where: str) -> list[ConfigIssue]:
    overrides = dict(getattr(node, "_parameter_overrides", {}))
    return [ConfigIssue(name, overrides[name].value, f"unknown parameter (typo?); see {where}")
            for name in overrides
            if name not in known and name not in _RCLPY_PARAMS and not name.startswith("qos_overrides.")]


def descriptor(p: NodeParam) -> ParameterDescriptor:
    """The ROS descriptor (type, range, description with unit) of one :class:`NodeParam`."""
    return _descriptor(p.description, p.unit, p.low, p.high, p.default, p.read_only, p.live)


def declare_params(node, params, check: Optional[Callable[[dict], Iterable[ConfigIssue]]] = None,
                   where: str = "docs/parameters.md") -> dict:
    """Declare each :class:`NodeParam` on ``node``; returns ``{name: value}``.

    Every problem is collected before anything is raised: an override of the wrong type,
    out of range or not one of ``choices``, an override of an unknown parameter, and what
    ``check(values)`` (the node's cross-checks, e.g. one value must divide another) finds.

    Raises:
        ConfigError: listing every problem, each naming its parameter and the fix.
    """
    issues = _declare(node, [(p.name, p.default, descriptor(p)) for p in params])
    issues.extend(_unknown_overrides(node, {p.name for p in params}, where))
    values = {p.name: node.get_parameter(p.name).value for p in params}
    bad = {i.parameter for i in issues}
    for p in params:
        if p.choices and p.name not in bad and values[p.name] not in p.choices:
            issues.append(ConfigIssue(p.name, values[p.name], f"choose one of {', '.join(map(str, p.choices))}"))
    if check is not None:
        issues.extend(check(values))
    if issues:
        raise ConfigError(issues, where=f"parameters of {node.get_name()}")
    return values


def node_parameter_markdown(params=None) -> str:
    """Node parameters as Markdown (docs/parameters.md, docs/nodes.md; a test keeps them so).

    Args:
        params: the :class:`NodeParam` list (default: actionground_node's own).
    """
    lines = ["| parameter | default | unit | range | description |", "|---|---|---|---|---|"]
    for p in NODE_PARAMS if params is None else params:
        rng = f"{p.low:g} .. {p.high:g}" if p.low is not None and p.high is not None else ""
        ro = " (read-only)" if p.read_only else ("" if p.live else " (not while active)")
        lines.append(f"| `{p.name}` | `{p.default!r}` | {p.unit} | {rng} | {p.description}{ro} |")
    return "\n".join(lines)
