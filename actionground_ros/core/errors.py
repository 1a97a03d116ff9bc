"""Exceptions of the ActionGround core.

Two error channels (docs/python_api.md, "Errors, two channels"): exceptions for configuration and
programming errors (this module), and per-step status codes for expected
degraded conditions at run time (:class:`actionground_ros.core.types.StepStatus`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence


class ActionGroundError(Exception):
    """Base class of every exception the core raises on purpose."""


@dataclass(frozen=True)
class ConfigIssue:
    """One violated rule of a configuration.

    Attributes:
        parameter: Dotted parameter name, e.g. ``"blend.cap"``.
        value: The offending value.
        rule: What the value must satisfy, phrased as the fix.
    """

    parameter: str
    value: Any
    rule: str

    def __str__(self) -> str:
        return f"{self.parameter} = {self.value!r}: {self.rule}"


class ConfigError(ActionGroundError, ValueError):
    """A configuration is invalid. Lists every violated rule at once.

    Attributes:
        issues: All problems found, in declaration order.
    """

    def __init__(self, issues: Sequence[ConfigIssue], where: str = "configuration"):
        self.issues = tuple(issues)
        lines = "\n".join(f"  - {i}" for i in self.issues)
        super().__init__(f"invalid {where} ({len(self.issues)} problem(s)):\n{lines}")


class RobotModelError(ActionGroundError, ValueError):
    """A robot description cannot be used (missing joint or frame, bad URDF)."""


class InputError(ActionGroundError, ValueError):
    """A per-step input has the wrong structure (shape, type, joint names).

    Non-finite *values* are not raised: they give a hold result with a status,
    because they are an expected run-time condition. Structure errors are
    programming errors and are raised.

    Attributes:
        field: The input field at fault, e.g. ``"scene.q"`` or ``"action"``.
    """

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(f"{field}: {message}")
