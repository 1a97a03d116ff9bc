"""The workspace between targets: the streamed commands' tool point kept inside the box and above
the table plane.

The execution layer clamps every step's *target* into the workspace (``workspace.*``), but the
streamer moves each joint on its own toward it (each limited in velocity and acceleration), so
the commands between two targets leave the joint-space line, and near a reversal (a policy
scrubbing along the table, the sign of dx flipping at full speed) the tool point went 2.9 cm
(Piper) and 4.3 cm (Panda) below the table while every target was above it.

:class:`WorkspaceBounds` is what the streamer checks each command against
(:class:`~actionground_ros.core.streaming.JointCommandStreamer`, ``bounds=``): a command is
taken only if the arm could still brake to rest from it at the full rate without its tool point
leaving the box or going below ``table + table_margin / 2`` (plus a held object's hang); else
that control period brakes instead. Braking from an accepted command was checked when that
command was taken, so the invariant holds by induction, and the commands themselves are checked
exactly (the braking path is sampled). Half the margin is the stream's: targets are kept
``table_margin`` above the table, so the motion between them has room before it must stop.

The check is cheap where it cannot matter: the tool point moves at most ``lever_j |dq_j|`` for a
joint step ``dq_j`` (``lever_j`` bounds the distance of the tool point from joint ``j``'s axis),
so a command whose braking path stays within the clearance last measured by forward kinematics
is taken without another.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from .robot import RobotModel


def lever_arms(robot: RobotModel) -> np.ndarray:
    """Per arm joint, an upper bound [m] on the tool point's distance from the joint's axis, for
    any configuration: the lengths of the chain from that joint to ``ee_frame`` summed (the
    frame's own placement and every later joint's). The tool point moves at most
    ``sum_j lever_j |dq_j|`` [m] for a joint step ``dq`` [rad] (revolute joints)."""
    m = robot.model
    frame = m.frames[robot.ee_frame_id]
    length = float(np.linalg.norm(frame.placement.translation))
    below: dict[int, float] = {}
    j = frame.parentJoint
    while j > 0:
        below[j] = length  # joint j's origin to the tool point, along the chain
        length += float(np.linalg.norm(m.jointPlacements[j].translation))
        j = m.parents[j]
    levers = []
    for idx in robot.arm_q_index:
        jid = next((k for k in range(1, m.njoints) if m.joints[k].idx_q == int(idx)), None)
        # A joint not on the chain to the tool (none on the built-in arms) does not move it.
        levers.append(below.get(jid, 0.0) if jid is not None else 0.0)
    return np.array(levers)


class WorkspaceBounds:
    """The workspace box and the table plane, as the stream checks its commands.

    Args:
        robot: The robot (forward kinematics of its ``ee_frame``, the tool point).
        box_min: Lower corner (x, y, z) [m], base frame (``workspace.box_min``).
        box_max: Upper corner (x, y, z) [m], base frame (``workspace.box_max``).
        slack: How far above the table plane [m] the commands' tool point stays
            (``workspace.table_margin / 2``: the targets keep the whole margin).
    """

    def __init__(self, robot: RobotModel, box_min, box_max, slack: float):
        self.robot = robot
        self._model = robot.model
        self._data = robot.model.createData()
        self._fid = robot.ee_frame_id
        self._q = robot.neutral_q()
        n = robot.n_arm
        arm = robot.arm_q_index
        self._arm = slice(0, n) if np.array_equal(arm, np.arange(n)) else arm
        self._lo = tuple(float(v) for v in box_min)
        self._hi = tuple(float(v) for v in box_max)
        self.slack = float(slack)
        #: :func:`lever_arms` (n_arm,) [m].
        self.lever = lever_arms(robot)
        #: The lowest height [m] of a command's tool point (base frame): table + slack + hang.
        self.floor = -math.inf
        #: Incremented whenever the bounds change (the stream re-reads what it may keep).
        self.version = 0
        #: Forward kinematics evaluated (for the benchmarks and tests).
        self.evaluations = 0

    def set_floor(self, table: float, hang: float = 0.0) -> None:
        """The table plane [m] and how far a held object hangs below the tool point [m] (0 when
        none is held), for the commands from now on."""
        floor = float(table) + self.slack + max(0.0, float(hang))
        if floor != self.floor:
            self.floor = floor
            self.version += 1

    def clearance(self, q_arm: np.ndarray) -> float:
        """The least clearance [m] of the tool point over the rows of ``q_arm`` (k, n_arm)
        [rad]: its distance inside the box and above the floor, negative outside."""
        model, data, fid, q, arm = self._model, self._data, self._fid, self._q, self._arm
        l0, l1, h0, h1 = self._lo[0], self._lo[1], self._hi[0], self._hi[1]
        l2 = max(self._lo[2], self.floor)
        h2 = max(self._hi[2], l2)
        least = math.inf
        for row in np.atleast_2d(q_arm):
            q[arm] = row
            pin.forwardKinematics(model, data, q)
            x, y, z = pin.updateFramePlacement(model, data, fid).translation.tolist()
            least = min(least, x - l0, y - l1, z - l2, h0 - x, h1 - y, h2 - z)
        self.evaluations += len(np.atleast_2d(q_arm))
        return least


def stream_bounds(robot: RobotModel, workspace, table: float) -> "WorkspaceBounds | None":
    """The bounds a stream of ``robot`` checks its commands against under ``workspace`` (a
    :class:`~actionground_ros.core.config.WorkspaceConfig`), its floor at ``table`` [m]; None
    with ``workspace.enabled`` false. One definition for the node's supervisor and the
    evaluation's in-process loop: half the table margin is the stream's."""
    if not workspace.enabled:
        return None
    bounds = WorkspaceBounds(robot, workspace.box_min, workspace.box_max, 0.5 * workspace.table_margin)
    bounds.set_floor(table)
    return bounds
