"""EpisodeJudge: the one end-of-episode rule of the harness, the bridge and the ROS runner."""

import pytest

from actionground_ros.sim.harness import EpisodeJudge, completed_step


def test_success_counts_once_it_has_held_for_the_hold_time():
    j = EpisodeJudge(max_steps=100, hold_time=0.3)
    assert not j.scene(1.0, True, False)
    assert not j.scene(1.2, True, False)
    assert not j.scene(1.25, False, False)  # a bounce: the clock restarts
    assert not j.scene(1.3, True, False) and not j.scene(1.55, True, False)
    assert j.scene(1.6, True, False) and j.success and j.reason == "success" and j.success_since == 1.3


def test_a_dropped_object_ends_the_episode_as_a_failure():
    j = EpisodeJudge(max_steps=100)
    assert j.scene(0.5, False, True) and not j.success and j.reason == "object_dropped"
    assert j.scene(0.6, True, False) and not j.success  # over is over


def test_policy_done_without_success_ends_after_the_settle_steps():
    j = EpisodeJudge(max_steps=1000, settle_steps=3)
    assert not any(j.policy_step(k, True) for k in range(1, 4))
    assert j.policy_step(4, True) and j.reason == "policy_done" and not j.success


def test_step_budget():
    j = EpisodeJudge(max_steps=5)
    assert not any(j.policy_step(k, False) for k in range(1, 5))
    assert j.policy_step(5, False) and j.reason == "max_steps"


@pytest.mark.parametrize("since, expected", [(0.0, 0), (0.12, 2), (0.1, 1), (0.26, 5), (None, None)])
def test_completed_step_is_the_last_step_before_the_onset(since, expected):
    assert completed_step([0.0, 0.05, 0.1, 0.15, 0.2, 0.25], since) == expected


def test_a_verdict_from_elsewhere_ends_the_episode_once():
    j = EpisodeJudge(max_steps=100)
    j.end(True, "success", success_since=2.5)
    assert j.over and j.success and j.success_since == 2.5 and j.reason == "success"
    j.end(False, "wall_clock_timeout")  # the first verdict stands
    assert j.success and j.reason == "success"
    k = EpisodeJudge()
    k.end(False, "object_dropped", success_since=1.0)
    assert k.over and not k.success and k.success_since is None
