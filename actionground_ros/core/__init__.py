"""ActionGround core library: imports numpy and Pinocchio only (no ROS, no MuJoCo).

Public API::

    from actionground_ros.core import (ActionGroundCorrector, CorrectorConfig,
                                       RobotModel, SceneState)

    robot = RobotModel.piper()                       # or .panda(), .from_urdf(...)
    corrector = ActionGroundCorrector(robot, CorrectorConfig(mode="actionground_el"))
    corrector.reset()                                 # once per episode
    result = corrector.step(a_raw, scene)             # once per policy step
"""

from .config import (ActionConfig, BlendConfig, CorrectionConfig, CorrectorConfig, DynamicsConfig,
                     ExecutionConfig, MODE_FEATURES, MODES, ModeFeatures, PhaseConfig, parameter_table)
from .corrector import ActionGroundCorrector, softmax
from .dynamics import DynamicsOracle, work_energy_residual
from .errors import (ActionGroundError, ConfigError, ConfigIssue, InputError,
                     RobotModelError)
from .limits import LimitEnvelope, LimitSource
from .metrics import EpisodeMetrics, efficiency, precision, stability, success
from .robot import ARMATURE_SOURCES, BUILTIN_ROBOTS, RobotModel
from .safety import CommandMonitor, MotionLimitChecker
from .streaming import JointCommandStreamer
from .supervisor import ActionCounters, ExecutionSupervisor, TickOutput, WatchdogConfig
from .workspace import WorkspaceBounds
from .types import (REJECTION_REASONS, SUPERVISOR_STATUS_MESSAGES, Change, Diagnostics, JointStateSample, Phase,
                    ReceivedJointState, RefinedStep, SceneState, STATUS_MESSAGES, StatusReport, StepResult, StepStatus, SupervisorStatus,
                    describe_changes)

__all__ = [
    "ARMATURE_SOURCES", "ActionConfig", "ActionCounters", "ActionGroundCorrector", "CommandMonitor", "ExecutionSupervisor", "MotionLimitChecker",
    "TickOutput", "WatchdogConfig", "ActionGroundError", "BUILTIN_ROBOTS", "BlendConfig",
    "Change", "ConfigError", "ConfigIssue", "CorrectionConfig", "CorrectorConfig", "Diagnostics",
    "DynamicsConfig", "DynamicsOracle", "EpisodeMetrics", "ExecutionConfig", "InputError", "JointCommandStreamer", "JointStateSample",
    "LimitEnvelope", "LimitSource", "MODE_FEATURES", "MODES", "ModeFeatures", "Phase", "PhaseConfig", "RobotModel", "RobotModelError",
    "REJECTION_REASONS", "ReceivedJointState", "RefinedStep", "STATUS_MESSAGES", "StatusReport", "SUPERVISOR_STATUS_MESSAGES", "SceneState", "SupervisorStatus", "StepResult", "StepStatus", "describe_changes", "efficiency",
    "parameter_table", "precision", "softmax", "stability", "success", "work_energy_residual", "WorkspaceBounds",
]
