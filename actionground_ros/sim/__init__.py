"""Sim-in-the-loop pieces, ROS-free.

* :mod:`.scene`     MuJoCo pick-and-place scene built from the corrector's own robot
                    description (imports mujoco).
* :mod:`.policies`  stand-in frozen policies (scripted expert with the paper's failure
                    modes, replay) - clearly NOT a VLA (numpy only).
* :mod:`.interface_out` the stand-ins' actions written in every action interface
                    (ee_delta, ee_absolute, joint_absolute, joint_velocity; numpy, Pinocchio).
* :mod:`.layouts`   the scene's tables: layouts T0-T9, default servo gains, start poses
                    (numpy only).
* :mod:`.cameras`   offscreen rendering of the scene's cameras.
* :mod:`.episode`   the per-episode log every runner fills, the rule that ends and judges an
                    episode (EpisodeJudge) and the constants the runners and nodes share
                    (numpy only; nodes import it, never the harness).
* :mod:`.harness`   the fast in-process lockstep loop (no DDS).
* :mod:`.report`    tables, PNG plots; :mod:`.recording` rosbag2 (MCAP) files.

Nothing is imported here so that ``import actionground_ros.sim.policies`` does not
pull in MuJoCo.
"""
