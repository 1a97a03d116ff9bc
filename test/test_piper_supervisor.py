"""BridgeSupervisor (actionground_ros.piper.supervisor): the Piper bridge's watchdog, hold,
e-stop, enable and fault logic on an injected clock, without ROS, a bus or threads.

The timeouts, the tick period (1/256 s) and the times are binary fractions, so "at the timeout"
is exact: a command exactly command_hold_timeout old still counts, the first tick past it holds.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from actionground_ros.core import RobotModel
from actionground_ros.piper.supervisor import (COUNTERS, STATUS, STOPPED, BridgeConfig, BridgeStatus,
                                               BridgeSupervisor, BridgeTick)

ENV = RobotModel.piper().envelope()
PERIOD = 1.0 / 256.0  # binary-exact tick period [s]
HOLD, ESTOP = 0.125, 0.5  # command_hold_timeout, command_estop_timeout [s]
Q0 = np.array([0.0, 1.3, -0.9, 0.0, 1.0, 0.0])


def state(q=Q0):
    return SimpleNamespace(q=tuple(float(v) for v in q))


def enabled_sup(q=Q0, monitor=True, **config) -> BridgeSupervisor:
    """Active, enabled at ``q`` (as the node's activate leaves it)."""
    sup = BridgeSupervisor(BridgeConfig(**{"command_hold_timeout": HOLD, "command_estop_timeout": ESTOP, **config}))
    sup.active = True
    sup.enabled(sup.start_stream(ENV, PERIOD, q, q, monitor=monitor))
    return sup


def run(sup, t0, t1, st=None, health=None):
    """Ticks from t0 to t1 (inclusive, PERIOD apart); the outputs."""
    st = st or state()
    n = int(round((t1 - t0) / PERIOD))
    return [sup.tick(t0 + k * PERIOD, st, health) for k in range(n + 1)]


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
    out = sup.tick(0.0, state(), None)
    assert out == BridgeTick(status=BridgeStatus.INACTIVE)
    sup.take_command(Q0, None, 0.0)
    sup.active = True  # active but never enabled: no stream
    assert sup.tick(0.0, state(), None).command is None
    assert sup.counters == dict.fromkeys(COUNTERS, 0) | {"commands": 1}


def test_after_enable_it_holds_the_enable_target_waiting_for_a_command():
    sup = enabled_sup()
    assert sup.status() is BridgeStatus.WAITING_FOR_COMMAND
    outs = run(sup, 1.0, 3.0, st=state(Q0 + 0.01))  # a measured position elsewhere is not latched
    assert all(o.command is not None and o.estop is False for o in outs)
    np.testing.assert_allclose(outs[-1].command, Q0)
    assert sup.status() is BridgeStatus.WAITING_FOR_COMMAND
    assert sup.counters["holds"] == 0  # no e-stop without a first command either


def test_command_timeout_holds_exactly_at_command_hold_timeout_then_estops_at_command_estop_timeout():
    sup = enabled_sup()
    target = Q0 + np.array([0.0, 0.0, 0.0, 0.02, 0.0, 0.0])
    t0 = 1.0
    sup.take_command(target, 0.03, t0)
    out = sup.tick(t0, state(), None)
    assert sup.status() is BridgeStatus.OK and out.gripper == 0.03 and out.age == 0.0
    # at exactly the hold timeout the command still counts
    for o in run(sup, t0 + PERIOD, t0 + HOLD):
        assert o.gripper == 0.03 and o.status is BridgeStatus.OK
    measured = Q0 + 0.004
    out = sup.tick(t0 + HOLD + 1e-9, state(measured), None)  # the first tick past it: hold
    assert out.status is BridgeStatus.HOLDING and out.gripper is None and out.command is not None
    assert sup.counters["holds"] == 1
    for o in run(sup, t0 + HOLD + PERIOD, t0 + ESTOP, st=state(Q0 - 0.01)):  # the arm sags: the latch stands
        assert o.status is BridgeStatus.HOLDING and not o.estop and o.command is not None
    np.testing.assert_allclose(sup.streamer.target, measured)
    assert sup.counters["holds"] == 1 and sup.counters["estops"] == 0
    out = sup.tick(t0 + ESTOP + 1e-9, state(), None)  # past the e-stop timeout: once
    assert out.estop and out.command is None and out.status is BridgeStatus.ESTOP
    assert out.age == pytest.approx(ESTOP)
    assert sup.estopped and sup.counters["estops"] == 1
    assert all(o == BridgeTick(status=BridgeStatus.ESTOP) for o in run(sup, t0 + 0.6, t0 + 2.0))
    assert sup.counters["estops"] == 1


def test_the_stream_is_limited_and_reaches_the_command():
    sup = enabled_sup()
    target = Q0 + np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0])
    qs = []
    for k in range(400):
        t = 1.0 + k * PERIOD
        sup.take_command(target, None, t)
        qs.append(sup.tick(t, state(), None).command)
    qs = np.array(qs)
    assert np.all(np.abs(np.diff(qs, axis=0)) <= ENV.velocity * PERIOD + 1e-12)
    np.testing.assert_allclose(qs[-1], target, atol=1e-9)
    assert sup.counters["limit_violations"] == 0


def test_hold_latch_is_renewed_only_by_a_fresh_command_and_not_from_a_missing_state():
    sup = enabled_sup()
    sup.take_command(Q0, None, 1.0)
    sup.tick(1.0, state(), None)
    sup.tick(1.25, None, None)  # stale, and no fresh state to latch: the last latch (the enable's) stands
    assert sup.counters["holds"] == 0 and sup.status() is BridgeStatus.HOLDING
    np.testing.assert_allclose(sup.streamer.target, Q0)
    a = Q0 + 0.002
    sup.tick(1.2578125, state(a), None)  # a state again: latched once
    assert sup.counters["holds"] == 1
    sup.tick(1.26171875, state(Q0 - 0.1), None)
    np.testing.assert_allclose(sup.streamer.target, a)
    sup.take_command(Q0 + 0.01, None, 1.265625)  # a fresh command, then stale again: a new latch
    assert sup.tick(1.265625, state(), None).status is BridgeStatus.OK
    b = Q0 - 0.003
    sup.tick(1.5, state(b), None)
    assert sup.counters["holds"] == 2
    np.testing.assert_allclose(sup.streamer.target, b)


def test_driver_health_faults_and_nothing_is_commanded_until_an_enable():
    sup = enabled_sup()
    sup.take_command(Q0, None, 1.0)
    assert sup.tick(1.0, state(), None).command is not None
    out = sup.tick(1.00390625, None, "joint feedback lost for 0.101 s")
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
    out = sup.tick(3.5, state(), None)  # the old command is gone: holding the enable target, no e-stop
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
    out = sup.tick(1.0, state(), None)
    assert out.command is None and out.fault.startswith("limit monitor:")
    assert sup.counters["limit_violations"] == 1 and sup.status() is BridgeStatus.FAULT
    assert sup.tick(1.00390625, state(), None).command is None
    assert sup.counters["limit_violations"] == 1


def test_without_the_monitor_the_set_goes_out():
    sup = enabled_sup(monitor=False)
    step = sup.streamer.step
    sup.streamer.step = lambda: step() + np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert sup.tick(1.0, state(), None).command is not None and sup.monitor is None


def test_requested_estop_stands_until_resume_then_motors_off_until_enable():
    sup = enabled_sup()
    sup.estop()
    assert sup.estopped and sup.status() is BridgeStatus.ESTOP and sup.counters["estops"] == 1
    assert sup.status_level_message()[0] == "error" and "~/resume" in sup.status_level_message()[1]
    assert sup.tick(1.0, state(), None).command is None
    assert sup.can_continue(True) is None  # an enable never goes on with the old stream
    sup.resume()
    assert not sup.estopped and sup.status() is BridgeStatus.RESUMED and not sup.commanding
    assert sup.stop_message() == STATUS[BridgeStatus.RESUMED][1] and sup.fault is None
    assert sup.tick(1.1, state(), None).command is None
    sup.enabled(sup.start_stream(ENV, PERIOD, Q0, Q0))
    assert sup.commanding and sup.status() is BridgeStatus.WAITING_FOR_COMMAND


def test_disable_and_reenable_transitions():
    sup = enabled_sup()
    sup.disable()
    assert sup.status() is BridgeStatus.DISABLED and sup.fault is None and sup.stop_message() is not None
    assert sup.tick(1.0, state(), None) == BridgeTick(status=BridgeStatus.DISABLED)
    sup.begin_enable()  # the disable stands until the enable succeeds
    assert sup.status() is BridgeStatus.DISABLED
    sup.enabled(sup.start_stream(ENV, PERIOD, Q0, Q0))
    assert sup.status() is BridgeStatus.WAITING_FOR_COMMAND
    sup.begin_enable()  # a re-enable while streaming: stop first
    assert sup.status() is BridgeStatus.ENABLING and not sup.commanding
    assert sup.tick(1.0, state(), None).command is None


def test_an_enable_goes_on_with_the_stream_only_at_rest_and_powered():
    sup = enabled_sup()
    assert sup.can_continue(False) is None  # motors not all enabled
    np.testing.assert_allclose(sup.can_continue(True), Q0)  # at rest on the last command
    sup.take_command(Q0 + 0.2, None, 1.0)
    sup.tick(1.0, state(), None)
    assert sup.can_continue(True) is None  # moving
    sup.set_fault("x")
    assert sup.can_continue(True) is None


def test_deactivate_halt_steps_to_rest_then_stops():
    sup = enabled_sup()
    for k in range(40):
        t = 1.0 + k * PERIOD
        sup.take_command(Q0 + 0.3, None, t)
        sup.tick(t, state(), None)
    assert not sup.at_rest()
    sup.active = False
    sup.streamer.halt()
    assert sup.tick(2.0, state(), None).command is None  # the tick commands nothing meanwhile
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
    sup.tick(1.0, state(), None)
    sup.tick(1.25, state(), None)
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
    sup.tick(1.0, state(), None)
    sup.tick(1.00390625, state(), "CAN bus-off (error frame)")  # the driver's health, in a tick
    sup.tick(1.0078125, state(), "CAN bus-off (error frame)")  # (no tick while it stands)
    sup.set_fault("CAN bus-off (error frame)")  # the same again: not news
    sup.set_fault("encoding failed: x")  # the node's
    assert heard == ["CAN bus-off (error frame)", "encoding failed: x"]
    sup.disable()  # a disable, a resume, a re-enable are no faults
    sup.resume()
    sup.begin_enable()
    assert len(heard) == 2 and sup.fault is None
