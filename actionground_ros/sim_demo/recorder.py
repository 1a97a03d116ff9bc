"""What the demo records: the topics of one episode per mode into a rosbag2 (MCAP) bag."""

from __future__ import annotations

import shutil
import threading
import time
from pathlib import Path
from typing import Mapping, Optional

#: Topics recorded in the MCAP bag of one episode per mode: name -> type (with --policy also
#: :data:`RECORDED_POLICY_SERVER`).
RECORDED = {
    "policy/action": "std_msgs/msg/Float64MultiArray",
    "actionground/refined_action": "std_msgs/msg/Float64MultiArray",
    "actionground/joint_command": "sensor_msgs/msg/JointState",
    "actionground/debug": "diagnostic_msgs/msg/DiagnosticStatus",
    "scene/object_pose": "geometry_msgs/msg/PoseStamped",
    "scene/target_pose": "geometry_msgs/msg/PoseStamped",
    "/clock": "rosgraph_msgs/msg/Clock",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}
#: What a policy-server run records besides: the chunks and the images the policy saw.
RECORDED_POLICY_SERVER = {
    "policy/action_stamped": "trajectory_msgs/msg/JointTrajectory",
    **{f"camera/{c}/{t}": f"sensor_msgs/msg/{m}" for c in ("front", "wrist")
       for t, m in (("image_raw", "Image"), ("camera_info", "CameraInfo"))},
}


class EpisodeBag:
    """The bag of the episode being recorded, if any.

    Opened and closed by the runner's main thread between episodes; written from the executor
    thread (the raw subscriptions' callbacks). A message that cannot be written is counted in
    :attr:`errors`, never raised into the executor.
    """

    def __init__(self) -> None:
        self._bag = None
        self._lock = threading.Lock()
        self.errors = 0

    def open(self, path: Path, topics: Mapping[str, str]) -> None:
        """Start a new bag at ``path`` (replacing one from an earlier run) with ``topics``
        (name -> message type)."""
        from ..sim.recording import BagWriter

        path.parent.mkdir(parents=True, exist_ok=True)
        if path.exists():
            shutil.rmtree(path)
        writer = BagWriter(path)
        writer.__enter__()
        for topic, msgtype in topics.items():
            writer.add_topic(topic, msgtype)
        with self._lock:
            self._bag = writer

    def write(self, topic: str, data: bytes) -> None:
        """One serialized message, stamped with the wall clock [ns]; dropped while no bag is open."""
        with self._lock:  # the main thread closes the bag between episodes
            if self._bag is None:
                return
            try:
                self._bag.write(topic, data, time.time_ns())
            except (RuntimeError, ValueError):
                self.errors += 1

    def close(self) -> Optional[object]:
        """Finish the bag being written, if any."""
        with self._lock:
            bag, self._bag = self._bag, None
        if bag is not None:
            bag.__exit__(None, None, None)
        return bag
