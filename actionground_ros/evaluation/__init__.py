"""The evaluation: protocols from a YAML file, run in parallel (process pool or Ray),
resumable, reported with intervals (``scripts/evaluate``; docs/evaluation.md).

No ROS: episodes run in the fast in-process harness (``sim.harness``) or on LIBERO-Spatial
(``actionground_ros.libero``, an optional extra).
"""

from .protocols import Episode, Plan, ProtocolError, load

__all__ = ["Episode", "Plan", "ProtocolError", "load"]
