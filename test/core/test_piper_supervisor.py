"""BridgeSupervisor (actionground_ros.piper.supervisor): the Piper bridge's watchdog, hold,
e-stop, enable and fault logic on an injected clock, without ROS, a bus or threads.

The timeouts, the tick period (1/256 s) and the times are binary fractions, so "at the timeout"
is exact: a command exactly command_hold_timeout old still counts, the first tick past it holds.
"""

from __future__ import annotations

import numpy as np
import pytest

from actionground_ros.core import RobotModel
from actionground_ros.piper.supervisor import (COUNTERS, STATUS, STOPPED, BridgeConfig, BridgeStatus,
                                               BridgeSupervisor, BridgeTick)

ENV = RobotModel.piper().envelope()
PERIOD = 1.0 / 256.0  # binary-exact tick period [s]
HOLD, ESTOP = 0.125, 0.5  # command_hold_timeout, command_estop_timeout [s]
Q0 = np.array([0.0, 1.3, -0.9, 0.0, 1.0, 0.0])


def enabled_sup(q=Q0, monitor=True, **config) -> BridgeSupervisor:
    """Active, enabled at ``q`` (as the node's activate leaves it)."""
    sup = BridgeSupervisor(BridgeConfig(**{"command_hold_timeout": HOLD, "command_estop_timeout": ESTOP, **config}))
    sup.active = True
    sup.enabled(sup.start_stream(ENV, PERIOD, q, q, monitor=monitor))
    return sup


def run(sup, t0, t1, health=None):
    """Ticks from t0 to t1 (inclusive, PERIOD apart); the outputs."""
    n = int(round((t1 - t0) / PERIOD))
    return [sup.tick(t0 + k * PERIOD, health) for k in range(n + 1)]


def test_every_status_has_a_level_and_a_message():
    assert set(STATUS) == set(BridgeStatus)
    assert all(level in ("ok", "warn", "error") and msg for level, msg in STATUS.values())
    assert set(STOPPED) <= set(BridgeStatus)


def test_config_refuses_an_estop_timeout_not_longer_than_the_hold():
    assert BridgeConfig(0.1, 0.5).issue() is None
    assert "command_estop_timeout" in BridgeConfig(0.5, 0.5).issue()


def test_inactive_commands_nothing_and_counts_nothing():
    sup = BridgeSupervisor()
    assert sup.status() is BridgeStatus.INACTIVE
    out = sup.tick(0.0, None)
    assert out == BridgeTick(status=BridgeStatus.INACTIVE)
    sup.take_command(Q0, None, 0.0)
    sup.active = True  # active but never enabled: no stream
    assert sup.tick(0.0, None).command is None
    assert sup.counters == dict.fromkeys(COUNTERS, 0) | {"commands": 1}


def test_after_enable_it_holds_the_enable_target_waiting_for_a_command():
    sup = enabled_sup()
    assert sup.status() is BridgeStatus.WAITING_FOR_COMMAND
    outs = run(sup, 1.0, 3.0)
    assert all(o.command is not None and o.estop is False for o in outs)
    np.testing.assert_allclose(outs[-1].command, Q0)
    assert sup.status() is BridgeStatus.WAITING_FOR_COMMAND
    assert sup.counters["holds"] == 0  # no e-stop without a first command either


def test_command_timeout_holds_exactly_at_command_hold_timeout_then_estops_at_command_estop_timeout():
    sup = enabled_sup()
    target = Q0 + np.array([0.0, 0.0, 0.0, 0.02, 0.0, 0.0])
    t0 = 1.0
    sup.take_command(target, 0.03, t0)
    out = sup.tick(t0, None)
    assert sup.status() is BridgeStatus.OK and out.gripper == 0.03 and out.age == 0.0
    # at exactly the hold timeout the command still counts
    for o in run(sup, t0 + PERIOD, t0 + HOLD):
        assert o.gripper == 0.03 and o.status is BridgeStatus.OK
    out = sup.tick(t0 + HOLD + 1e-9, None)  # the first tick past it: hold
    assert out.status is BridgeStatus.HOLDING and out.gripper is None and out.command is not None
    assert sup.counters["holds"] == 1
    outs = run(sup, t0 + HOLD + PERIOD, t0 + ESTOP)
    for o in outs:  # the hold stands, braked once (not once per cycle)
        assert o.status is BridgeStatus.HOLDING and not o.estop and o.command is not None
    np.testing.assert_allclose(outs[-1].command, outs[-2].command)  # at rest
    assert sup.counters["holds"] == 1 and sup.counters["estops"] == 0
    out = sup.tick(t0 + ESTOP + 1e-9, None)  # past the e-stop timeout: once
    assert out.estop and out.command is None and out.status is BridgeStatus.ESTOP
    assert out.age == pytest.approx(ESTOP)
    assert sup.estopped and sup.counters["estops"] == 1
    assert all(o == BridgeTick(status=BridgeStatus.ESTOP) for o in run(sup, t0 + 0.6, t0 + 2.0))
    assert sup.counters["estops"] == 1


def test_commands_stale_mid_motion_brake_to_rest_inside_the_envelope_without_reversal():
    # Issue 22, item 7: the hold used to latch the measured position, a target behind the
    # command by the tracking lag: the arm reversed. Now the last command brakes to rest.
    for direction, start in ((1.0, Q0), (-1.0, Q0), (1.0, ENV.upper - np.array([0.15, 0.1, 0.1, 0.2, 0.15, 0.2]))):
        sup = enabled_sup(q=start)
        far = start + direction * 3.0  # beyond the envelope: clipped, moving at the limits
        qs, t = [], 1.0
        for _ in range(60):  # accelerating toward it, then the commands stop
            sup.take_command(far, None, t)
            qs.append(sup.tick(t, None).command)
            t += PERIOD
        moving = np.array(sup.streamer.velocity)
        assert np.all(np.abs(moving) > 0.1), moving
        while True:  # stale from t_last + HOLD on; hold until the e-stop timeout
            out = sup.tick(t, None)
            if out.estop:
                break
            assert out.command is not None and out.fault is None, out
            qs.append(out.command)
            t += PERIOD
        qs = np.array(qs)
        v = np.diff(qs, axis=0) / PERIOD
        assert sup.counters["limit_violations"] == 0 and sup.counters["holds"] == 1
        # judged independently: inside the envelope, within its velocity and acceleration
        assert np.all(qs >= ENV.lower - 1e-12) and np.all(qs <= ENV.upper + 1e-12)
        assert np.all(np.abs(v) <= ENV.velocity + 1e-9)
        assert np.all(np.abs(np.diff(v, axis=0)) / PERIOD <= ENV.acceleration + 1e-6)
        # no reversal: each joint's velocity never changes sign, and it comes to rest
        assert np.all(v * np.sign(moving) >= -1e-12), (v * np.sign(moving)).min()
        np.testing.assert_allclose(v[-5:], 0.0, atol=1e-12)


def test_the_stream_is_limited_and_reaches_the_command():
    sup = enabled_sup()
    target = Q0 + np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0])
    qs = []
    for k in range(400):
        t = 1.0 + k * PERIOD
        sup.take_command(target, None, t)
        qs.append(sup.tick(t, None).command)
    qs = np.array(qs)
    assert np.all(np.abs(np.diff(qs, axis=0)) <= ENV.velocity * PERIOD + 1e-12)
    np.testing.assert_allclose(qs[-1], target, atol=1e-9)
    assert sup.counters["limit_violations"] == 0


def test_hold_brakes_once_per_stale_spell_and_a_fresh_command_ends_it():
    sup = enabled_sup()
    sup.take_command(Q0, None, 1.0)
    sup.tick(1.0, None)
    sup.tick(1.25, None)  # stale: one brake
    assert sup.counters["holds"] == 1 and sup.status() is BridgeStatus.HOLDING
    assert sup.streamer.halting
    np.testing.assert_allclose(sup.streamer.target, Q0)  # at rest on the last command already
    sup.tick(1.2578125, None)
    assert sup.counters["holds"] == 1  # not again in the same spell
    a = Q0 + 0.01
    sup.take_command(a, None, 1.265625)  # a fresh command ends the hold ...
    assert sup.tick(1.265625, None).status is BridgeStatus.OK and not sup.streamer.halting
    np.testing.assert_allclose(sup.streamer.target, a)
    for k in range(1, 100):  # (0.39 s: short of the e-stop timeout)
        sup.tick(1.265625 + k * PERIOD, None)  # ... it is reached, then stale again: a new brake
    assert sup.counters["holds"] == 2 and sup.status() is BridgeStatus.HOLDING
    np.testing.assert_allclose(sup.streamer.command, a, atol=1e-9)


def test_driver_health_faults_and_nothing_is_commanded_until_an_enable():
    sup = enabled_sup()
    sup.take_command(Q0, None, 1.0)
    assert sup.tick(1.0, None).command is not None
    out = sup.tick(1.00390625, "joint feedback lost for 0.101 s")
    assert out.fault == "joint feedback lost for 0.101 s" and out.command is None
    assert sup.status() is BridgeStatus.FAULT and sup.fault == out.fault and sup.stop_message() == out.fault
    assert sup.status_level_message() == ("error", out.fault)
    # the fault stands when the health comes back, and no e-stop follows it
    assert all(o.command is None and not o.estop and o.fault is None for o in run(sup, 1.01, 3.0))
    assert sup.fault == out.fault and sup.counters["estops"] == 0
    sup.begin_enable()  # a fault that stands stays while re-enabling
    assert sup.status() is BridgeStatus.FAULT
    first = sup.start_stream(ENV, PERIOD, Q0 + 0.01, Q0 + 0.01)
    sup.enabled(first)
    assert sup.fault is None and sup.status() is BridgeStatus.WAITING_FOR_COMMAND
    out = sup.tick(3.5, None)  # the old command is gone: holding the enable target, no e-stop
    assert not out.estop
    np.testing.assert_allclose(out.command, Q0 + 0.01)


def test_the_same_fault_is_recorded_once():
    sup = enabled_sup()
    assert sup.set_fault("bus-off") and not sup.set_fault("bus-off") and sup.set_fault("other")
    assert sup.fault == "other"


def test_a_limit_monitor_violation_faults_before_the_set_is_returned():
    sup = enabled_sup()
    step = sup.streamer.step
    sup.streamer.step = lambda: step() + np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.0])  # a limiter defect
    out = sup.tick(1.0, None)
    assert out.command is None and out.fault.startswith("limit monitor:")
    assert sup.counters["limit_violations"] == 1 and sup.status() is BridgeStatus.FAULT
    assert sup.tick(1.00390625, None).command is None
    assert sup.counters["limit_violations"] == 1


def test_without_the_monitor_the_set_goes_out():
    sup = enabled_sup(monitor=False)
    step = sup.streamer.step
    sup.streamer.step = lambda: step() + np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert sup.tick(1.0, None).command is not None and sup.monitor is None


def test_requested_estop_stands_until_resume_then_motors_off_until_enable():
    sup = enabled_sup()
    sup.estop()
    assert sup.estopped and sup.status() is BridgeStatus.ESTOP and sup.counters["estops"] == 1
    assert sup.status_level_message()[0] == "error" and "~/resume" in sup.status_level_message()[1]
    assert sup.tick(1.0, None).command is None
    assert sup.can_continue(True) is None  # an enable never goes on with the old stream
    sup.resume()
    assert not sup.estopped and sup.status() is BridgeStatus.RESUMED and not sup.commanding
    assert sup.stop_message() == STATUS[BridgeStatus.RESUMED][1] and sup.fault is None
    assert sup.tick(1.1, None).command is None
    sup.enabled(sup.start_stream(ENV, PERIOD, Q0, Q0))
    assert sup.commanding and sup.status() is BridgeStatus.WAITING_FOR_COMMAND


def test_disable_and_reenable_transitions():
    sup = enabled_sup()
    sup.disable()
    assert sup.status() is BridgeStatus.DISABLED and sup.fault is None and sup.stop_message() is not None
    assert sup.tick(1.0, None) == BridgeTick(status=BridgeStatus.DISABLED)
    sup.begin_enable()  # the disable stands until the enable succeeds
    assert sup.status() is BridgeStatus.DISABLED
    sup.enabled(sup.start_stream(ENV, PERIOD, Q0, Q0))
    assert sup.status() is BridgeStatus.WAITING_FOR_COMMAND
    sup.begin_enable()  # a re-enable while streaming: stop first
    assert sup.status() is BridgeStatus.ENABLING and not sup.commanding
    assert sup.tick(1.0, None).command is None


def test_an_enable_goes_on_with_the_stream_only_at_rest_and_powered():
    sup = enabled_sup()
    assert sup.can_continue(False) is None  # motors not all enabled
    np.testing.assert_allclose(sup.can_continue(True), Q0)  # at rest on the last command
    sup.take_command(Q0 + 0.2, None, 1.0)
    sup.tick(1.0, None)
    assert sup.can_continue(True) is None  # moving
    sup.set_fault("x")
    assert sup.can_continue(True) is None


def test_deactivate_halt_steps_to_rest_then_stops():
    sup = enabled_sup()
    for k in range(40):
        t = 1.0 + k * PERIOD
        sup.take_command(Q0 + 0.3, None, t)
        sup.tick(t, None)
    assert not sup.at_rest()
    sup.active = False
    sup.streamer.halt()
    assert sup.tick(2.0, None).command is None  # the tick commands nothing meanwhile
    sets = []
    for _ in range(500):
        out = sup.halt_step(None)
        assert out.fault is None
        sets.append(out.command)
        if sup.at_rest():
            break
    assert sup.at_rest() and len(sets) > 2
    assert np.all(np.abs(np.diff(np.array(sets), axis=0)) <= ENV.velocity * PERIOD + 1e-12)
    assert sup.status() is BridgeStatus.INACTIVE


def test_halt_step_faults_on_health():
    sup = enabled_sup()
    out = sup.halt_step("CAN bus-off (error frame)")
    assert out.command is None and out.fault.startswith("CAN bus-off") and sup.status() is BridgeStatus.FAULT
    assert sup.halt_step(None).command is None


def test_reset_keeps_the_counters_and_clears_the_rest():
    sup = enabled_sup()
    sup.take_command(Q0, None, 1.0)
    sup.estop()
    sup.set_fault("x")
    counters = sup.counters
    sup.reset()
    assert sup.counters is counters and counters["commands"] == 1 and counters["estops"] == 1
    assert not sup.estopped and sup.fault is None and sup.streamer is None and sup.stopped is None


def test_sent_counts_sets_and_transmission_failures():
    sup = BridgeSupervisor()
    sup.sent(True)
    sup.sent(False)
    assert sup.counters["sent_sets"] == 1 and sup.counters["tx_failures"] == 1


def test_a_replaced_counter_mapping_sees_every_change():
    class Recording(dict):
        def __init__(self, *a):
            super().__init__(*a)
            self.keys_set = []

        def __setitem__(self, k, v):
            self.keys_set.append(k)
            super().__setitem__(k, v)

    sup = enabled_sup()
    sup.counters = Recording(sup.counters)
    sup.take_command(Q0, None, 1.0)
    sup.tick(1.0, None)
    sup.tick(1.25, None)
    assert sup.counters.keys_set == ["commands", "holds"]


def test_the_supervisor_imports_no_ros():
    import subprocess
    import sys

    code = ("import sys, actionground_ros.piper.supervisor\n"
            "print(','.join(sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'mujoco', 'can'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"piper.supervisor imported {out.stdout.strip()}"


def test_each_new_fault_reaches_the_listeners_once_whoever_raised_it():
    sup = enabled_sup()
    heard = []
    sup.fault_listeners.append(heard.append)
    sup.take_command(Q0, None, 1.0)
    sup.tick(1.0, None)
    sup.tick(1.00390625, "CAN bus-off (error frame)")  # the driver's health, in a tick
    sup.tick(1.0078125, "CAN bus-off (error frame)")  # (no tick while it stands)
    sup.set_fault("CAN bus-off (error frame)")  # the same again: not news
    sup.set_fault("encoding failed: x")  # the node's
    assert heard == ["CAN bus-off (error frame)", "encoding failed: x"]
    sup.disable()  # a disable, a resume, a re-enable are no faults
    sup.resume()
    sup.begin_enable()
    assert len(heard) == 2 and sup.fault is None
