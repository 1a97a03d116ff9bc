"""piper_can_bridge safety over real DDS, python-can's virtual bus and the simulated Piper
(issue 9: a tester recording every frame the bridge emits).

Every joint command set the bridge sends is decoded from the bus and checked against the
envelope and the per-cycle limiter's bounds (``piper_rig.limit_violations``); the lifecycle,
parameter and bridge services are called from a client node over DDS. Time comes from the bus
timestamps and from event waits (a number of frames, a state of the simulated arm), never from
counting after a sleep.
"""

from __future__ import annotations

import threading
import time

import can
import numpy as np
import pytest
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rcl_interfaces.srv import GetParameters, ListParameters
from std_srvs.srv import Trigger

from actionground_ros.piper import protocol as P
from piper_rig import HARD, Rig, decode_sets, limit_violations, now_offset, rate_of, tap_states, wait

Q0 = np.array([0.0, 1.3, -0.9, 0.0, 1.0, 0.0])
TOL = 0.0087  # ros2_control's out-of-bounds tolerance [rad]
NODE = "/piper_can_bridge"


def change_state(r: Rig, transition_id: int) -> bool:
    req = ChangeState.Request()
    req.transition.id = transition_id
    return r.call(ChangeState, f"{NODE}/change_state", req).success


def lifecycle_label(r: Rig) -> str:
    return r.call(GetState, f"{NODE}/get_state").current_state.label


def trigger(r: Rig, name: str) -> Trigger.Response:
    return r.call(Trigger, f"{NODE}/{name}")


def resets(r: Rig):
    return [m for _, m in list(r.frames) if m.arbitration_id == P.MOTION_CTRL_1 and bytes(m.data)[0] == 0x02]


def ramp(q0, speed=0.9, joint=0):
    """Commands moving one joint at ``speed`` [rad/s] (the tester's 0.9 rad/s)."""
    def q(t):
        out = np.array(q0, dtype=float)
        out[joint] += speed * t
        return out
    return q


@pytest.fixture
def rig():
    r = Rig().start()
    yield r
    r.close()


# ------------------------------------------------------------------ 2: plausibility
#: [s] how long a stage of the flood below may take: a deadline, not a pace (wait returns early).
FLOOD_DEADLINE = 90.0


def test_case_19_20_random_feedback_payloads_never_reach_the_topic_or_the_commands():
    # The tester's run: 10^4 random payloads on the feedback IDs gave 755-1304 states with a
    # joint outside its limits, and an enable then sent J1 = 30 rad.
    # The feedback-loss fault after 2 s (the rig's default, once 0.5 s): what is checked here is that no
    # garbage reaches the topic or the commands. On a machine loaded six-fold the flood's frames
    # inside the arm's bursts cost whole cycles for more than 0.5 s on end (0.52 s measured) and
    # the bridge rightly faulted; the loss timing itself is tested on an injected clock
    # (test_piper_supervisor, test_piper_driver). Likewise the command watchdogs: the test's own
    # stream thread stalled 0.53 s at load 13 and the bridge (rightly) e-stopped.
    r = Rig(fault_timeout=2.0, command_hold_timeout=2.0, command_estop_timeout=5.0).start()
    accepted = []
    tap_states(r.bridge, accepted.append)
    inject = can.Bus(interface="virtual", channel=r.channel)
    rng = np.random.default_rng(20)
    sent = [0]
    done = threading.Event()

    def flood():  # 10^4 random 8-byte payloads on the joint feedback IDs, at most ~1600 frames/s
        # (as many as the arm's own joint feedback). 8000 frames/s passed on a quiet machine but
        # not on a loaded one: the arm's three joint frames of a cycle are sent as a burst, and
        # a garbage frame landing inside the burst spoils that cycle's state (it completes with
        # the garbage and is rejected); with the burst stretched by preemption that happened
        # for 0.5 s on end and the bridge (rightly) faulted on lost feedback. Pacing by the
        # arm's cycle was worse: it woke the flood exactly when the arm sent its burst. Since the
        # driver drops an out-of-bounds frame alone (before it takes its slot), a garbage frame
        # in the burst no longer costs the cycle (test_piper_driver, garbage_frame_inside_a_cycle).
        try:
            while sent[0] < 10_000:
                for _ in range(4):
                    inject.send(can.Message(arbitration_id=int(rng.choice(P.JOINT_FB_IDS)), data=rng.bytes(8),
                                            is_extended_id=False))
                    sent[0] += 1
                time.sleep(0.0025)
        finally:
            done.set()

    def moving(t):
        return Q0 + 0.3 * np.sin(2.0 * t) * np.array([1.0, 0.3, -0.3, 1.0, 0.3, 1.0])

    def n_sets():
        return len(decode_sets(r.joint_frames(sync=True)))

    try:
        stream = r.stream(moving)
        assert wait(lambda: r.bridge.counters["commands"] > 5), r.bridge.counters
        threading.Thread(target=flood, daemon=True).start()
        # While the garbage flows: a lifecycle round trip (the stream goes on from the last
        # command), motors off and on again (enable from the measured position, which must be
        # a plausible one), and a pause of the commands (brake to rest and hold).
        # The flood's progress is awaited with a deadline far beyond its pace (1.25 s per 2000):
        # on a machine loaded four-fold (a CI run beside a fresh-clone check) its thread got
        # 2000 frames out in more than 10 s, a slower flood, not a fault.
        assert wait(lambda: sent[0] >= 2000, FLOOD_DEADLINE)
        assert change_state(r, Transition.TRANSITION_DEACTIVATE)
        assert change_state(r, Transition.TRANSITION_ACTIVATE)
        assert wait(lambda: sent[0] >= 4000, FLOOD_DEADLINE)
        stream.set()
        assert trigger(r, "disable").success
        assert r.bridge.sim.wait_cycles(10)
        before = n_sets()
        res = trigger(r, "enable")
        assert res.success, res.message
        after = n_sets()
        held = r.bridge.counters["sent_sets"]
        assert wait(lambda: r.bridge.counters["sent_sets"] >= held + 40, 5.0)  # no commands: holding
        assert wait(lambda: sent[0] >= 7000, FLOOD_DEADLINE)
        stream = r.stream(moving)
        assert done.wait(FLOOD_DEADLINE) and sent[0] >= 10_000
        n = len(r.joint_frames())
        assert wait(lambda: len(r.joint_frames()) >= n + 60), (r.bridge.fault, r.bridge.status(), r.bridge.counters)
        stream.set()
        frames = r.joint_frames(sync=True)
        js = np.array([s[:6] for s in r.states])
        beyond = np.any((js < HARD.lower - TOL) | (js > HARD.upper + TOL), axis=1)
        assert not beyond.any(), f"{beyond.sum()} of {len(js)} joint_states beyond the limits, e.g. {js[beyond][:2]}"
        qs = np.array([s.q for s in accepted])
        assert len(qs) > 100
        assert np.all(qs >= HARD.lower - TOL) and np.all(qs <= HARD.upper + TOL)
        # every set the enable sent (target = measured, motors off) starts a stream
        assert after > before
        assert limit_violations(decode_sets(frames), restarts=range(before, after)) == []
        assert sum(v for k, v in r.bridge.driver.rejected.items() if k.startswith("implausible")) > 1000
        assert r.bridge.fault is None, r.bridge.fault
    finally:
        inject.shutdown()
        r.close()


# ------------------------------------------------------------------ 3: every path through the limiter
def test_case_57_deactivate_mid_motion_halts_smoothly_through_the_limiter(rig):
    stream = rig.stream(ramp(Q0))
    assert wait(lambda: rig.bridge.sim.state().qd[0] > 0.85, 5.0), rig.bridge.sim.state().qd
    assert change_state(rig, Transition.TRANSITION_DEACTIVATE)
    stream.set()
    assert lifecycle_label(rig) == "inactive"
    sets = decode_sets(rig.joint_frames(sync=True))
    assert limit_violations(sets) == []
    np.testing.assert_allclose(sets[-1], sets[-2], atol=2e-5)  # streamed to rest
    # then it holds: the arm settles at the last command, and nothing more is sent
    n = len(rig.joint_frames(sync=True))
    assert wait(lambda: np.abs(np.array(rig.bridge.sim.state().q) - sets[-1]).max() < 1e-4, 3.0)
    assert rig.bridge.sim.wait_cycles(20)
    assert len(rig.joint_frames(sync=True)) == n
    assert all(rig.bridge.sim.state().enabled)  # motors stay enabled


def test_enable_of_an_arm_resting_on_its_stop_beyond_the_hard_limit_commands_the_limit_and_holds(rig):
    # Found by an adversarial campaign: disabled, the arm falls until J2 rests on the
    # firmware's stop at 180 deg (pi), 1.6 mrad beyond the envelope's hard limit 3.14 but within
    # feedback_tolerance, so the state is accepted. The enable then sent that measured pi raw:
    # beyond the hard limit (the arm answered TARGET_EXCEEDS_LIMIT now and then), and the
    # stream, which starts clamped, stepped 1.6 mrad from it in one cycle (64 rad/s^2).
    assert trigger(rig, "disable").success
    hi = HARD.hard_upper[1]
    assert wait(lambda: rig.bridge.sim.state().q[1] > hi + 1e-3 and np.abs(rig.bridge.sim.state().qd).max() < 1e-9,
                15.0), rig.bridge.sim.state()
    measured = np.array(rig.bridge.sim.state().q)  # at rest on the stop
    n = rig.mark()
    res = trigger(rig, "enable")
    assert res.success, res.message
    k = len(rig.joint_frames(sync=True))
    assert wait(lambda: len(rig.joint_frames()) >= k + 60)  # holding
    sets = decode_sets(rig.joint_frames(n, sync=True))[1:]  # the enable's sets, then the stream
    assert len(sets) > 20
    assert np.all(sets <= HARD.hard_upper + 1e-5), f"J2 commanded up to {sets[:, 1].max():.6f} > {hi}"
    np.testing.assert_allclose(sets[0][1], hi, atol=1e-5)  # the enable's target: the limit itself
    # One stream from rest at that target: the enable's sets, then the streamer's (back inside
    # the envelope's margin at limited rate): no step anywhere.
    assert limit_violations(sets, restarts=[0], measured=[measured]) == []
    assert rig.bridge.fault is None


def test_case_47_enable_while_streaming_continues_from_the_last_command(rig):
    stream = rig.stream(ramp(Q0))
    assert wait(lambda: rig.bridge.sim.state().qd[0] > 0.85, 5.0)
    res = trigger(rig, "enable")
    assert res.success, res.message
    n = len(rig.joint_frames())
    assert wait(lambda: len(rig.joint_frames()) >= n + 60)
    stream.set()
    assert limit_violations(decode_sets(rig.joint_frames(sync=True))) == []


# ------------------------------------------------------------------ 6: lifecycle entities
def test_lifecycle_and_parameter_services_answer_after_configure():
    r = Rig().start(activate=False)
    try:
        assert lifecycle_label(r) == "inactive"
        names = r.call(ListParameters, f"{NODE}/list_parameters").result.names
        assert {"channel", "rate", "command_hold_timeout"} <= set(names)
        req = GetParameters.Request()
        req.names = ["rate"]
        assert r.call(GetParameters, f"{NODE}/get_parameters", req).values[0].double_value == 200.0
        assert change_state(r, Transition.TRANSITION_ACTIVATE)
        assert lifecycle_label(r) == "active"
        assert all(r.bridge.sim.state().enabled)
    finally:
        r.close()


def _command_rate(r: Rig, sets: int = 200) -> float:
    n = len(r.joint_frames())
    assert wait(lambda: len(r.joint_frames()) >= n + 3 * sets, 10.0)
    _, times = decode_sets(r.joint_frames(n), with_time=True)
    return rate_of(times[1:sets + 1])


def test_cleanup_then_configure_runs_one_command_stream(rig):
    first = _command_rate(rig)
    assert change_state(rig, Transition.TRANSITION_DEACTIVATE)
    assert change_state(rig, Transition.TRANSITION_CLEANUP)
    assert lifecycle_label(rig) == "unconfigured"
    assert change_state(rig, Transition.TRANSITION_CONFIGURE)
    assert change_state(rig, Transition.TRANSITION_ACTIVATE)
    again = _command_rate(rig)
    # One 200 Hz timer cannot send faster (late timers skip, they do not catch up; a loaded
    # machine only makes it slower); two of them did 360-393 Hz.
    assert first < 250.0 and again < 250.0, (first, again)
    assert len(list(rig.bridge.watch.timers)) == 1  # /diagnostics, on the watch node
    assert len(list(rig.bridge._command_node.timers)) == 1  # the command tick, on the command loop's node
    n = rig.mark()
    stream = rig.stream(ramp(rig.bridge.driver.latest().q, speed=2.5, joint=3))
    assert wait(lambda: len(rig.joint_frames()) >= n + 150)
    stream.set()
    assert limit_violations(decode_sets(rig.joint_frames(n, sync=True))) == []


def test_cleanup_destroys_its_entities_and_services_refuse_when_unconfigured(rig):
    assert change_state(rig, Transition.TRANSITION_DEACTIVATE)
    assert change_state(rig, Transition.TRANSITION_CLEANUP)
    services = lambda: dict(rig.peer.get_service_names_and_types())  # noqa: E731
    assert wait(lambda: f"{NODE}/enable" not in services(), 5.0), sorted(services())
    assert f"{NODE}/get_state" in services()  # the lifecycle's own services stay
    assert wait(lambda: rig.pub_cmd.get_subscription_count() == 0, 5.0)
    for name in ("enable", "disable", "estop", "resume"):
        res = getattr(rig.bridge, f"_srv_{name}")(Trigger.Request(), Trigger.Response())
        assert not res.success and "not configured" in res.message, (name, res.message)


# ------------------------------------------------------------------ 7: services follow intent
def test_resume_without_an_estop_is_refused_and_never_drops_power(rig):
    q = rig.bridge.sim.state().q
    res = trigger(rig, "resume")
    assert not res.success and "not e-stopped" in res.message, res.message
    assert rig.bridge.sim.wait_cycles(20)
    assert resets(rig) == []
    assert all(rig.bridge.sim.state().enabled)
    assert abs(rig.bridge.sim.state().q[1] - q[1]) < 1e-4  # no sag


def test_an_estop_the_arm_kept_through_cleanup_and_configure_is_cleared_by_resume():
    # Found by an adversarial campaign: the e-stop latch was the bridge's own flag, which
    # configure resets; the arm (outliving the bridge, as a real one does) stayed e-stopped,
    # activate failed on it and ~/resume was refused ("not e-stopped"): no way out.
    from actionground_ros.piper.sim import SimulatedPiper

    r = Rig(simulated=False, interface="virtual")  # the arm is ours: it outlives cleanup
    arm = SimulatedPiper(channel=r.channel, interface="virtual").start()
    try:
        r.start()
        assert trigger(r, "emergency_stop").success
        assert wait(lambda: arm.state().arm_status == P.ArmStatusCode.EMERGENCY_STOP, 2.0)
        for t in (Transition.TRANSITION_DEACTIVATE, Transition.TRANSITION_CLEANUP, Transition.TRANSITION_CONFIGURE):
            assert change_state(r, t)
        assert not r.bridge.estopped and r.bridge.driver.arm_estopped()  # the flag is new, the arm is not
        assert not change_state(r, Transition.TRANSITION_ACTIVATE)  # refused: e-stopped
        res = trigger(r, "resume")
        assert res.success and "activate to enable" in res.message, res.message
        assert wait(lambda: not r.bridge.driver.arm_estopped(), 2.0)
        # power dropped: the (unsupported, simulated) arm falls; enable once it lies still
        assert wait(lambda: np.abs(arm.state().qd).max() < 1e-9, 15.0), arm.state().qd
        measured = np.array(arm.state().q)
        n = r.mark()
        assert change_state(r, Transition.TRANSITION_ACTIVATE)
        assert all(arm.state().enabled)
        k = len(r.joint_frames(sync=True))
        assert wait(lambda: len(r.joint_frames()) >= k + 60)
        assert limit_violations(decode_sets(r.joint_frames(n, sync=True))[1:], restarts=[0], measured=[measured]) == []
    finally:
        r.close()
        arm.stop()


def test_an_estop_from_another_node_faults_and_resume_clears_it():
    r = Rig().start()
    other = can.Bus(interface="virtual", channel=r.channel)
    try:
        from actionground_ros.piper import codec

        other.send(codec.to_message(codec.encode_emergency_stop()))
        assert wait(lambda: r.bridge.fault is not None and "e-stop" in r.bridge.fault, 2.0), r.bridge.fault
        res = trigger(r, "enable")
        assert not res.success and "~/resume" in res.message and "elsewhere" in res.message, res.message
        res = trigger(r, "resume")
        assert res.success, res.message
        assert wait(lambda: r.bridge.fault is None and all(r.bridge.sim.state().enabled), 3.0), r.bridge.fault
    finally:
        other.shutdown()
        r.close()


def test_a_joint_driver_switched_off_by_another_node_faults_the_bridge_and_enable_recovers(rig):
    from actionground_ros.piper import codec

    other = can.Bus(interface="virtual", channel=rig.channel)
    try:
        other.send(codec.to_message(codec.encode_motor_enable(False, motor=2)))
        assert wait(lambda: rig.bridge.fault is not None and "report disabled" in rig.bridge.fault, 2.0), \
            rig.bridge.fault
        k = len(rig.joint_frames(sync=True))
        assert rig.bridge.sim.wait_cycles(20)
        assert len(rig.joint_frames(sync=True)) == k  # nothing more is sent to the falling arm
        assert wait(lambda: abs(rig.bridge.sim.state().qd[1]) < 1e-9 and not rig.bridge.sim.state().enabled[1], 10.0)
        res = trigger(rig, "enable")
        assert res.success, res.message
        assert wait(lambda: rig.bridge.fault is None and all(rig.bridge.sim.state().enabled), 3.0), rig.bridge.fault
    finally:
        other.shutdown()


def test_emergency_stop_is_answered_at_once_while_an_enable_blocks(rig):
    # Found by an adversarial campaign: the e-stop service waited behind a blocking ~/enable
    # (3 s here: the drivers are slow to report enabled) on the bridge's one executor thread,
    # and no joint_states were published meanwhile. The watch node (e-stop, diagnostics) and
    # the command loop (commands, tick) have threads of their own.
    assert trigger(rig, "disable").success
    assert rig.bridge.sim.wait_cycles(5)
    rig.bridge.sim.slow_enable(3.0)
    c_en = rig.peer.create_client(Trigger, f"{NODE}/enable")
    assert c_en.wait_for_service(5.0)
    t_call = time.monotonic()
    enabling = c_en.call_async(Trigger.Request())
    # the enable is under way: its 0x471 frames (the disable's came before t_call)
    assert wait(lambda: any(m.arbitration_id == P.MOTOR_ENABLE and t >= t_call for t, m in list(rig.frames)[-50:]), 3.0)
    n_js = len(rig.js)
    t0, t0_wall = time.monotonic(), time.time()
    res = trigger(rig, "emergency_stop")
    answered = time.monotonic() - t0
    assert res.success  # (the enable, 3 s without it, gives up on it at once: checked below)
    rig.sync()  # every frame sent so far recorded
    # the virtual bus stamps a frame (wall clock) when it is sent
    estops = [m.timestamp - t0_wall for _, m in list(rig.frames)
              if m.arbitration_id == P.MOTION_CTRL_1 and bytes(m.data)[0] == 0x01 and m.timestamp >= t0_wall]
    assert estops and estops[0] < 1.0 and answered < 1.0, (answered, estops[:1])
    assert wait(lambda: len(rig.js) >= n_js + 20, 2.0)  # joint_states go on meanwhile
    assert wait(lambda: enabling.done(), 5.0)
    assert not enabling.result().success and "emergency stop" in enabling.result().message, enabling.result().message
    k = len(rig.joint_frames(sync=True))
    assert rig.bridge.sim.wait_cycles(20)
    assert len(rig.joint_frames(sync=True)) == k  # the enable gave up: nothing more is commanded
    assert rig.bridge.estopped
    rig.peer.destroy_client(c_en)


def test_enable_is_refused_unless_active():
    r = Rig().start(activate=False)
    try:
        res = trigger(r, "enable")
        assert not res.success and "inactive" in res.message, res.message
        assert r.bridge.sim.wait_cycles(20)
        assert not any(r.bridge.sim.state().enabled)
        assert not [m for _, m in list(r.frames) if m.arbitration_id == P.MOTOR_ENABLE]
    finally:
        r.close()


def test_case_40_bus_off_recovers_through_enable_without_dropping_power(rig):
    q = np.array(rig.bridge.sim.state().q)
    rig.bridge.sim.bus_off()
    assert wait(lambda: rig.bridge.fault is not None and "bus-off" in rig.bridge.fault, 2.0), rig.bridge.fault
    res = trigger(rig, "enable")  # the bus is still off: no fresh feedback since
    assert not res.success and "bus" in res.message, res.message
    fresh = []
    tap_states(rig.bridge, fresh.append)
    rig.bridge.sim.bus_recover()
    assert wait(lambda: len(fresh) > 20, 2.0)  # feedback for 0.1 s after the bus-off: a quiet bus
    res = trigger(rig, "enable")
    assert res.success, res.message
    n = rig.bridge.counters["sent_sets"]
    assert wait(lambda: rig.bridge.counters["sent_sets"] >= n + 50, 5.0), (rig.bridge.fault, rig.bridge.counters)
    assert rig.bridge.fault is None
    # and the arm follows commands again, having never lost power
    target = q + np.array([0.0, 0.0, 0.0, 0.2, 0.0, 0.0])
    stream = rig.stream(lambda t: target)
    assert wait(lambda: abs(rig.bridge.sim.state().q[3] - target[3]) < 1e-3, 5.0)
    stream.set()
    assert resets(rig) == []
    assert all(rig.bridge.sim.state().enabled)
    assert abs(rig.bridge.sim.state().q[1] - q[1]) < 1e-3  # no sag
    assert limit_violations(decode_sets(rig.joint_frames(sync=True))) == []


# ------------------------------------------------------------------ a second sender on the feedback IDs
def test_a_second_arm_on_the_feedback_ids_faults_the_bridge_and_is_never_published(rig):
    # Issue 20: a misconfigured second arm (or tool) sending 0x2A5-0x2A7, drifting away at
    # 1 rad/s, was taken as the arm: joint_states_single went 0.4 rad off with no fault, and the
    # bridge's hold followed it. Now: a fault naming it, nothing more commanded, no state of it
    # published, ~/enable refused while it sends and recovering once it is gone.
    q = np.array(rig.bridge.sim.state().q)  # holding at rest (no commands)
    n_js = len(rig.js)
    rig.bridge.sim.inject_second_sender()  # from where the arm is, away at 1 rad/s on every joint
    assert wait(lambda: rig.bridge.fault is not None and "second sender" in rig.bridge.fault, 2.0), rig.bridge.fault
    assert "0x2A5" in rig.bridge.fault, rig.bridge.fault
    k = len(rig.joint_frames(sync=True))
    assert rig.bridge.sim.wait_cycles(80)  # 0.4 s: the other arm is 0.4 rad away by now
    assert len(rig.joint_frames(sync=True)) == k  # nothing more is commanded
    js = np.array([p[:6] for _, p, _ in rig.js[n_js:]])
    assert len(js) > 0 and np.abs(js - q).max() < 0.05, np.abs(js - q).max(axis=0)
    res = trigger(rig, "enable")
    assert not res.success and "second sender" in res.message, res.message
    rig.bridge.sim.stop_second_sender()
    assert rig.bridge.sim.wait_cycles(100)  # the bus free of it for 0.2 s (and more)
    res = trigger(rig, "enable")
    assert res.success, res.message
    n = len(rig.js)
    assert wait(lambda: len(rig.js) >= n + 20, 2.0)
    assert rig.bridge.fault is None and np.abs(np.array([p[:6] for _, p, _ in rig.js[n:]]) - q).max() < 1e-3
    assert all(rig.bridge.sim.state().enabled) and resets(rig) == []


# ------------------------------------------------------------------ 11: joint_states stamps
def test_joint_states_carry_the_feedback_receive_time(rig):
    accepted = []
    tap_states(rig.bridge, accepted.append)
    n = len(rig.js)
    assert wait(lambda: len(rig.js) >= n + 40, 5.0)
    offset = now_offset()
    rig.bridge.sim.drop_feedback()
    assert wait(lambda: rig.bridge.driver.latest() is None, 3.0)  # stale: nothing new to publish
    assert wait(lambda: rig.bridge.fault is not None, 4.0)  # the rig's fault_timeout is 2 s
    last_rx = rig.bridge.driver._state.stamp + offset  # the last feedback's receive time, ROS time
    js = rig.js[n:]
    stamps = np.array([s for s, _, _ in js])
    assert stamps.max() <= last_rx + 2e-3, f"published {stamps.max() - last_rx:.3f} s after the last feedback"
    assert np.all(np.diff(stamps) > 0)  # each state once
    rx = np.array([s.stamp for s in accepted]) + offset
    assert len(rx) > 20
    # each published stamp is the receive time of an accepted state (ms: clock read-out order)
    error = np.array([np.abs(rx - s).min() for s in stamps if s >= rx[0] - 1e-3])
    assert len(error) > 20 and np.all(error < 1e-3), np.round(error * 1e3, 3)
    # and every accepted state is published, as it arrives (published from the 200 Hz tick, a
    # state went out only when a tick came after it: 121 of 200 a second under load)
    rig.sync()
    assert wait(lambda: len([s for s, _, _ in rig.js[n:] if s >= rx[0] - 1e-3]) >= len(rx) - 1, 2.0), \
        (len(rx), len([s for s, _, _ in rig.js[n:] if s >= rx[0] - 1e-3]))


# ------------------------------------------------------------------ the runtime monitor
@pytest.mark.parametrize("monitor", [True, False])
def test_monitor_limits_faults_before_a_violating_set_is_sent(monitor):
    r = Rig(monitor_limits=monitor).start()
    try:
        n = len(r.joint_frames(sync=True))
        with r.bridge._lock:  # a limiter defect: every step 50 mrad further on J1 (v_max dt: 13.5)
            step = r.bridge.streamer.step
            r.bridge.streamer.step = lambda: step() + np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.0])
        if monitor:
            assert wait(lambda: r.bridge.fault is not None and "limit monitor" in r.bridge.fault), r.bridge.fault
            assert r.bridge.counters["limit_violations"] == 1
            assert limit_violations(decode_sets(r.joint_frames(sync=True))) == []  # it never left
            k = len(r.joint_frames(sync=True))
            assert r.bridge.sim.wait_cycles(20)
            assert len(r.joint_frames(sync=True)) == k  # and nothing more is sent
        else:  # without the monitor the broken sets reach the arm: the check above can fail
            assert wait(lambda: len(r.joint_frames()) >= n + 30)
            assert limit_violations(decode_sets(r.joint_frames(sync=True))) != []
    finally:
        r.close()
