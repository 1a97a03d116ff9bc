"""The sim-in-the-loop demo (the README's main command).

Three separate ROS 2 processes talk over real DDS, exactly as on a robot:

    stand_in_policy --policy/action--> actionground_node --actionground/joint_command--> mujoco_bridge
          ^                                   ^                                              |
          +------ joint_states, scene/object_pose, scene/target_pose, /clock ----------------+

This runner is a fourth node: per episode it resets the scene (layout, seed),
re-activates actionground_node in the episode's mode, starts the stand-in
policy (NOT a VLA: a scripted expert with the paper's failure modes), and
watches the topics until the bridge reports success, the policy gives up, or
the step budget is spent. It prints progress, then a table (success,
stability, precision, efficiency with 95% CIs, per-step overhead), and writes
PNG plots, a JSON summary and a rosbag2 (MCAP) recording of the first episode
of every mode into ``--out``.

    python -m actionground_ros.sim_demo                       # Piper, 4 modes, 3 episodes each
    python -m actionground_ros.sim_demo --modes baseline,actionground_el --episodes 3 --failures noise=0.3
    python -m actionground_ros.sim_demo --fast                # the same episodes in-process (no DDS)
    python -m actionground_ros.sim_demo --policy ws://HOST:8000 --modes baseline,actionground_el

``--policy ws://HOST:PORT`` puts a policy server in the loop instead of the stand-in: any
server speaking openpi's websocket protocol (openpi's LIBERO pi0 / pi0-FAST, or your own).
The bridge then renders its front and wrist cameras (``--camera-rate``) and ``policy_client``
sends them with the end-effector state and ``--prompt``; its chunks reach actionground_node
on ``policy/action_stamped``, stamped with the observation. The scene poses still flow (the
bridge is the scene's perception), so every mode has the inputs it needs.

DDS stays on this machine (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``)
unless the environment says otherwise.

Layout: :mod:`.cli` (the command line and the report), :mod:`.runner` (:class:`RosRunner`,
the ROS client that drives the episodes), :mod:`.recorder` (the recorded topics and the
episode's bag); the processes are started by :class:`actionground_ros.processes.NodeProcesses`,
the launcher the benchmarks share.
"""

from .cli import main
from ..processes import NodeProcesses
from .recorder import RECORDED, RECORDED_POLICY_SERVER
from .runner import RosRunner

__all__ = ["NodeProcesses", "RECORDED", "RECORDED_POLICY_SERVER", "RosRunner", "main"]
