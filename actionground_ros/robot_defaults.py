"""The built-in robots' ROS defaults (base frame, feedback topic), in one place: ``config/<robot>.yaml``.

The bridges, the policy nodes and the demo runner need the frame the poses carry and the
topic the robot's feedback arrives on before any actionground_node is configured; they read
them from the robot's params file, the same file actionground_node runs with, so that a
second table cannot drift from it. No ROS import.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

from .core.errors import ConfigError, ConfigIssue
from .core.params import load_params
from .core.robot import BUILTIN_ROBOTS  # the robots with a description, a params file and a scene
from .paths import config_path

__all__ = ["BUILTIN_ROBOTS", "RobotDefaults", "robot_defaults"]


@dataclass(frozen=True)
class RobotDefaults:
    """What a built-in robot's params file says about its ROS surroundings.

    Attributes:
        base_frame: frame_id of the robot base (poses and stamped actions carry it).
        joint_states_topic: topic of the robot's measured joint states (the Piper
            driver's is ``joint_states_single``: its ``/joint_states`` carries commands).
    """

    base_frame: str
    joint_states_topic: str


@functools.lru_cache(maxsize=None)
def robot_defaults(robot: str) -> RobotDefaults:
    """The defaults of a built-in robot, read from ``config/<robot>.yaml``.

    Raises:
        ConfigError: ``robot`` is not one of :data:`BUILTIN_ROBOTS` (parameter ``robot``).
    """
    if robot not in BUILTIN_ROBOTS:
        raise ConfigError([ConfigIssue("robot", robot, f"choose one of {', '.join(BUILTIN_ROBOTS)}")])
    params = load_params(config_path(f"{robot}.yaml"))
    return RobotDefaults(base_frame=str(params["base_frame"]), joint_states_topic=str(params["joint_states_topic"]))
