"""LIBERO-Spatial, the paper's own benchmark, as an optional extra (``scripts/install_libero``).

* :mod:`.env`      one task as a scene: official init states, paired resets, state read-out in
                   the robot base frame, task status and true phase (imports libero/robosuite).
* :mod:`.policy`   the stand-in expert (our scene's ``ScriptedExpert`` on the bowl rim).
* :mod:`.harness`  :class:`~.harness.LiberoHarness` (same ``EpisodeLog`` as ``sim.harness``)
                   and the command line ``python -m actionground_ros.libero``.

``libero`` and ``robosuite`` load only when a scene is built (in the venv ``.venv-libero``:
MuJoCo 3.3.7; the main venv's MuJoCo 4 lets a bowl slide off), so this imports anywhere.
"""

from .harness import LiberoHarness

__all__ = ["LiberoHarness"]
