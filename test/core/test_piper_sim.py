"""Tests for the ROS-free simulated Agilex Piper (actionground_ros.piper.sim).

Most tests drive the simulator by hand (``start(thread=False)`` + ``step()``): virtual-bus
delivery is synchronous, so every frame a test sends is processed in the next cycle and every
check is exact in simulated time. Only the rate test and the end-to-end test run the 200 Hz
thread; they count cycles (and bound motion by simulated time), so a loaded machine makes them
slower, never wrong. How fast the thread keeps up with the wall clock is not gated.

Fault cases (docs/fault_cases.md): 40 bus-off, 41 feedback loss, 43 truncated / RTR /
error frames, 45 arm status / err_code, 46 ctrl_mode / move mode, 47 enable sequence, 48 e-stop.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import threading
import time
import uuid

import numpy as np
import pytest

can = pytest.importorskip("can")

from actionground_ros.core.descriptions.piper import FIRMWARE_JOINT_LIMITS_DEG, JOINT_NAMES_ARM  # noqa: E402
from actionground_ros.piper import protocol as P  # noqa: E402
from actionground_ros.piper.codec import (  # noqa: E402
    ArmStatus, CodecError, GripperFeedback, HighSpeedFeedback, JointFeedback, LowSpeedFeedback,
    decode_message, encode_emergency_stop, encode_gripper, encode_joint_command,
    encode_motion_ctrl_2, encode_motor_enable, encode_query_limits, encode_resume, to_message,
)
from actionground_ros.piper.sim import CAN_ERR_BUSOFF, SimState, SimulatedPiper  # noqa: E402

Q0 = (0.0, 1.3, -0.9, 0.0, 1.0, 0.0)
DT = 1.0 / 200.0
QUANT = math.pi / 180_000.0  # one 0.001 deg step [rad]
# The simulated firmware's own limits (the vendor's degree table), not ActionGround's envelope.
LOWER = np.radians([FIRMWARE_JOINT_LIMITS_DEG[n][0] for n in JOINT_NAMES_ARM])
UPPER = np.radians([FIRMWARE_JOINT_LIMITS_DEG[n][1] for n in JOINT_NAMES_ARM])


class Rig:
    """A simulator on a fresh virtual channel plus a host Bus on the same channel."""

    def __init__(self, thread: bool = False, **kw) -> None:
        self.channel = f"agsim-{uuid.uuid4().hex[:12]}"
        self.sim = SimulatedPiper(channel=self.channel, **kw)
        self.host = can.Bus(interface="virtual", channel=self.channel, receive_own_messages=False)
        self.sim.start(thread=thread)

    def close(self) -> None:
        self.sim.stop()
        self.host.shutdown()

    def send(self, *frames) -> None:
        for f in frames:
            self.host.send(f if isinstance(f, can.Message) else to_message(f))

    def drain(self) -> list:
        out = []
        while (m := self.host.recv(0.0)) is not None:
            out.append(m)
        return out

    def cycles(self, n: int) -> list:
        """Run n cycles; the messages the host received in each."""
        out = []
        for _ in range(n):
            self.sim.step()
            out.append(self.drain())
        return out

    def enable(self, speed: int = 50, move_mode: int = P.MoveMode.MOVE_J) -> None:
        """Enable all six, wait for the drivers, then 0x151 {CAN, move_mode, speed}."""
        self.send(encode_motor_enable(True))
        self.cycles(12)
        assert self.sim.state().all_enabled
        self.send(encode_motion_ctrl_2(P.CtrlMode.CAN, move_mode, speed))
        self.cycles(1)


@pytest.fixture
def rig():
    rigs = []

    def make(**kw) -> Rig:
        r = Rig(**kw)
        rigs.append(r)
        return r

    yield make
    for r in rigs:
        r.close()


def decoded(msgs, cls=None):
    out = []
    for m in msgs:
        try:
            d = decode_message(m)
        except CodecError:
            continue
        if cls is None or isinstance(d, cls):
            out.append(d)
    return out


def joints(msgs):
    """Joint angles of one cycle's 0x2A5-0x2A7 (None if any is missing)."""
    q = [None] * 6
    for d in decoded(msgs, JointFeedback):
        q[2 * d.index], q[2 * d.index + 1] = d.angles
    return None if None in q else np.array(q)


def joint_track(cycles):
    return np.array([joints(c) for c in cycles])


def status(msgs) -> ArmStatus:
    (s,) = decoded(msgs, ArmStatus)
    return s


def low_speed_enabled(msgs):
    """Tuple of six enabled bits, or None if this cycle had no low-speed frames."""
    ls = sorted(decoded(msgs, LowSpeedFeedback), key=lambda d: d.motor)
    if not ls:
        return None
    assert [d.motor for d in ls] == [1, 2, 3, 4, 5, 6]
    return tuple(d.enabled for d in ls)


def speeds(msgs):
    hs = sorted(decoded(msgs, HighSpeedFeedback), key=lambda d: d.motor)
    return np.array([d.speed for d in hs])


def ids(msgs):
    return [m.arbitration_id for m in msgs]


# ---------------------------------------------------------------------------------------------
# Construction, initial state, enable sequence (case 47)
# ---------------------------------------------------------------------------------------------


def test_constructor_validation():
    with pytest.raises(ValueError):
        SimulatedPiper(q0=(0.0, -0.5, -0.9, 0.0, 1.0, 0.0))  # J2 below 0
    with pytest.raises(ValueError):
        SimulatedPiper(q0=(0.0, 1.0))
    with pytest.raises(ValueError):
        SimulatedPiper(gripper0=0.09)
    with pytest.raises(ValueError):
        SimulatedPiper(rate_hz=0.0)
    with pytest.raises(RuntimeError):
        SimulatedPiper().step()  # not started


def test_starts_disabled_in_standby(rig):
    r = rig()
    cyc = r.cycles(5)
    assert len(cyc[0]) == 20 and [len(c) for c in cyc[1:]] == [14, 14, 14, 14]
    s = status(cyc[0])
    assert (s.ctrl_mode, s.arm_status, s.err_code) == (P.CtrlMode.STANDBY, P.ArmStatusCode.NORMAL, 0)
    assert low_speed_enabled(cyc[0]) == (False,) * 6
    (g,) = decoded(cyc[0], GripperFeedback)
    assert not g.enabled and g.stroke == pytest.approx(0.035, abs=1e-6)
    assert np.allclose(joints(cyc[0]), Q0, atol=QUANT)
    ls = decoded(cyc[0], LowSpeedFeedback)
    assert all(23.5 < d.voltage < 24.5 and 10 < d.driver_temp < 80 for d in ls)
    st = r.sim.state()
    assert st.cycle == 5 and st.enabled == (False,) * 6 and st.ctrl_mode == 0 and st.speed_percent == 0


def test_enable_sequence_within_enable_delay(rig):
    r = rig()
    r.cycles(1)
    r.send(encode_motor_enable(True))
    cyc = r.cycles(25)
    # enable_delay 0.05 s = 10 cycles: not before, and visible in a 40 Hz frame by 10 + 5 + 1.
    assert all(low_speed_enabled(c) in (None, (False,) * 6) for c in cyc[:9])
    first = next(k for k, c in enumerate(cyc) if low_speed_enabled(c) == (True,) * 6)
    assert 9 <= first <= 16
    st = r.sim.state()
    assert st.all_enabled and st.received[P.MOTOR_ENABLE] == 1
    assert np.allclose(st.q_target, Q0)  # target seeded at the measured angles: no jump


def test_enable_single_motor_and_disable_one(rig):
    r = rig()
    r.send(encode_motor_enable(True, motor=3))
    r.cycles(12)
    assert r.sim.state().enabled == (False, False, True, False, False, False)
    r.send(encode_motor_enable(True))
    r.cycles(12)
    r.send(encode_motor_enable(False, motor=3))
    cyc = r.cycles(6)
    assert [e for e in map(low_speed_enabled, cyc) if e is not None][-1] == (True, True, False, True, True, True)


def test_slow_enable_delays_enabled_bits(rig):
    r = rig()
    r.sim.slow_enable(0.5)
    assert r.sim.enable_delay == 0.5
    r.send(encode_motor_enable(True))
    cyc = r.cycles(90)  # 0.45 s
    assert all(low_speed_enabled(c) in (None, (False,) * 6) for c in cyc)
    assert r.sim.state().enable_pending == (True,) * 6
    cyc = r.cycles(20)
    assert any(low_speed_enabled(c) == (True,) * 6 for c in cyc)


def test_enable_never_completes_with_infinite_delay(rig):
    r = rig()
    r.sim.slow_enable(math.inf)
    for _ in range(3):  # "enable at least twice" does not help a dead driver
        r.send(encode_motor_enable(True))
        cyc = r.cycles(100)
    assert all(low_speed_enabled(c) in (None, (False,) * 6) for c in cyc)
    assert not any(r.sim.state().enabled)


# ---------------------------------------------------------------------------------------------
# Joint command acceptance (cases 46, 45)
# ---------------------------------------------------------------------------------------------

FAR = (0.6, 1.6, -1.2, 0.3, 0.7, 0.4)


def _not_enabled(r):
    r.send(encode_motion_ctrl_2(P.CtrlMode.CAN, P.MoveMode.MOVE_J, 50))
    r.cycles(1)


def _standby(r):
    r.enable()
    r.send(encode_motion_ctrl_2(P.CtrlMode.STANDBY, P.MoveMode.MOVE_J, 50))
    r.cycles(1)


def _move_p(r):
    r.enable(move_mode=P.MoveMode.MOVE_P)


def _move_l(r):
    r.enable(move_mode=P.MoveMode.MOVE_L)


def _five_of_six(r):
    r.enable()
    r.send(encode_motor_enable(False, motor=4))
    r.cycles(1)


def _estopped(r):
    r.enable()
    r.send(encode_emergency_stop())
    r.cycles(1)


def _collision_status(r):
    r.enable()
    r.sim.set_arm_status(P.ArmStatusCode.COLLISION)
    r.cycles(1)


@pytest.mark.parametrize("setup, reason", [
    (_not_enabled, "not_enabled"), (_standby, "ctrl_mode"), (_move_p, "move_mode"),
    (_move_l, "move_mode"), (_five_of_six, "not_enabled"), (_estopped, "arm_status"),
    (_collision_status, "arm_status"),
], ids=["before_enable", "standby", "move_p", "move_l", "five_of_six", "estop", "collision"])
def test_joint_commands_ignored(rig, setup, reason):
    r = rig()
    setup(r)
    before = r.sim.state()
    r.send(*encode_joint_command(FAR))
    cyc = r.cycles(40)
    st = r.sim.state()
    assert all(st.ignored.get(i, 0) == 1 for i in P.JOINT_CTRL_IDS)
    assert st.ignore_reasons[reason] == 3
    assert np.allclose(st.q_target, before.q_target)
    # joints that are powered do not move toward FAR (J1, J4, J6 never sag)
    q = joint_track(cyc)
    assert np.allclose(q[:, [0, 3, 5]], np.array(Q0)[[0, 3, 5]], atol=QUANT)


def test_joint_commands_accepted_when_enabled_can_movej(rig):
    r = rig()
    r.enable()
    r.send(*encode_joint_command(FAR))
    r.cycles(1)
    st = r.sim.state()
    assert np.allclose(st.q_target, FAR, atol=QUANT) and not st.ignored
    assert all(st.received[i] == 1 for i in P.JOINT_CTRL_IDS)
    assert not st.motion_reached


def test_each_frame_updates_only_its_two_joints(rig):
    r = rig()
    r.enable()
    r.send(encode_joint_command(FAR)[1])  # only 0x156: J3, J4
    r.cycles(1)
    tgt = r.sim.state().q_target
    assert np.allclose(tgt, (Q0[0], Q0[1], FAR[2], FAR[3], Q0[4], Q0[5]), atol=QUANT)


# ---------------------------------------------------------------------------------------------
# Tracking, limits, speed percent
# ---------------------------------------------------------------------------------------------


def test_tracking_within_rate_limits(rig):
    r = rig()
    r.enable(speed=50)
    target = np.array([0.8, 1.8, -1.5, 0.4, 0.5, 0.7])
    r.send(*encode_joint_command(target))
    cyc = r.cycles(300)
    q = joint_track(cyc)
    v = np.diff(q, axis=0) / DT
    vmax = 3.0 * 0.5
    assert np.abs(v).max() <= vmax + 2 * QUANT / DT
    assert np.abs(v[:, 0]).max() >= 0.97 * vmax  # J1 (0.8 rad) really reaches the limit
    hs = np.array([speeds(c) for c in cyc])
    assert np.abs(hs).max() <= vmax + 1e-3
    assert (np.abs(np.diff(hs, axis=0)) / DT).max() <= 5.0 + 0.5  # max_acc
    # monotone approach: no overshoot beyond quantization
    direction = np.sign(target - np.array(Q0))
    assert (np.diff(q, axis=0) * direction >= -2 * QUANT).all()
    assert np.allclose(q[-1], target, atol=2 * QUANT)
    assert status(cyc[10]).motion_status == P.MotionStatus.NOT_REACHED
    assert status(cyc[-1]).motion_status == P.MotionStatus.REACHED
    # powered joints: current balances gravity, nonzero on J2/J3
    (hs2,) = [d for d in decoded(cyc[-1], HighSpeedFeedback) if d.motor == 2]
    assert 0.5 < abs(hs2.current) < 30.0


@pytest.mark.parametrize("speed", [20, 80])
def test_speed_percent_scales_velocity(rig, speed):
    r = rig()
    r.enable(speed=speed)
    r.send(*encode_joint_command((1.6, *Q0[1:])))
    q = joint_track(r.cycles(600))
    peak = np.abs(np.diff(q[:, 0]) / DT).max()
    assert peak == pytest.approx(3.0 * speed / 100.0, rel=0.03, abs=2 * QUANT / DT)
    assert q[-1, 0] == pytest.approx(1.6, abs=2 * QUANT)


def test_speed_zero_holds(rig):
    r = rig()
    r.enable(speed=0)
    r.send(*encode_joint_command(FAR))
    q = joint_track(r.cycles(50))
    assert np.allclose(q, Q0, atol=QUANT)


def test_targets_clamped_to_joint_limits(rig):
    r = rig()
    r.enable(speed=100)
    r.send(*encode_joint_command((0.0, 4.0, -0.9, 0.0, -2.0, 0.0)))
    q = joint_track(r.cycles(300))
    st = r.sim.state()
    assert st.q_target[1] == pytest.approx(UPPER[1]) and st.q_target[4] == pytest.approx(LOWER[4])
    assert st.clamped == 2
    assert (q >= LOWER - QUANT).all() and (q <= UPPER + QUANT).all()
    assert q[-1, 1] == pytest.approx(UPPER[1], abs=QUANT)


def test_mode_resent_every_cycle_like_vendor(rig):
    r = rig()
    r.enable(speed=30)
    target = np.array(Q0) + 0.2
    for _ in range(120):
        r.send(encode_motion_ctrl_2(speed_percent=30), *encode_joint_command(target))
        r.sim.step()
    st = r.sim.state()
    assert st.received[P.MOTION_CTRL_2] == 121 and st.received[P.JOINT_CTRL_12] == 120
    assert np.allclose(st.q, target, atol=2 * QUANT) and st.motion_reached


# ---------------------------------------------------------------------------------------------
# Gripper, e-stop, resume, disable (cases 47, 48)
# ---------------------------------------------------------------------------------------------


def test_gripper_tracks_at_0p1_m_per_s_when_enabled(rig):
    r = rig()
    r.send(encode_gripper(0.06, code=P.GripperCode.DISABLE))
    cyc = r.cycles(10)
    assert all(not g.enabled and g.stroke == pytest.approx(0.035, abs=1e-6)
               for c in cyc for g in decoded(c, GripperFeedback))
    r.send(encode_gripper(0.06, effort_nm=2.0))
    cyc = r.cycles(60)
    g = np.array([decoded(c, GripperFeedback)[0].stroke for c in cyc])
    assert all(decoded(c, GripperFeedback)[0].enabled for c in cyc)
    assert g[19] == pytest.approx(0.035 + 20 * 0.1 * DT, abs=2e-6)
    assert np.abs(np.diff(g)).max() <= 0.1 * DT + 2e-6
    assert g[-1] == pytest.approx(0.06, abs=1e-6)
    assert r.sim.state().gripper_effort == pytest.approx(2.0)


def test_estop_damped_then_ignores_then_resume_drops(rig):
    r = rig()
    r.enable(speed=100)
    r.send(*encode_joint_command((1.6, *Q0[1:])))
    last = r.cycles(60)[-1]  # accelerating at 5 rad/s^2: ~1.5 rad/s
    v0 = r.sim.state().qd[0]
    assert v0 > 1.2 and status(last).arm_status == P.ArmStatusCode.NORMAL
    r.send(encode_emergency_stop())
    cyc = r.cycles(80)
    assert all(status(c).arm_status == P.ArmStatusCode.EMERGENCY_STOP for c in cyc)
    hs = np.array([speeds(c) for c in [last, *cyc]])
    assert (np.diff(np.abs(hs[:, 0])) <= 1e-3).all()  # J1 decelerates monotonically ...
    assert (np.abs(np.diff(hs[:, 0])) / DT <= 5.0 + 0.5).all()  # ... at max_acc, not abruptly
    stop_k = int(np.argmax(hs[:, 0] == 0.0))
    assert hs[stop_k, 0] == 0.0 and v0 / 5.0 / DT - 3 <= stop_k <= v0 / 5.0 / DT + 3
    # still powered (damped), commands refused
    assert [e for e in map(low_speed_enabled, cyc) if e][-1] == (True,) * 6
    r.send(*encode_joint_command(FAR), encode_gripper(0.01))
    cyc = r.cycles(200)
    st = r.sim.state()
    assert st.ignore_reasons["arm_status"] == 4
    q = joint_track(cyc)
    assert np.ptp(q[:, 0]) <= QUANT  # J1 holds
    dq = np.abs(np.diff(q[:, 1:3], axis=0)) / DT
    assert dq.max() <= 0.05 + 2 * QUANT / DT  # slow damped sag only
    assert q[-1, 2] - q[0, 2] > 0.02  # ... but it does sag (J3 toward gravity)
    # resume / reset: errors cleared, arm drops (all motors disabled), standby
    r.send(encode_resume())
    cyc = r.cycles(40)
    s = status(cyc[-1])
    assert s.arm_status == P.ArmStatusCode.NORMAL and s.ctrl_mode == P.CtrlMode.STANDBY
    assert [e for e in map(low_speed_enabled, cyc) if e][-1] == (False,) * 6
    q = joint_track(cyc)
    assert np.abs(np.diff(q[10:, 2]) / DT).max() > 0.3  # falling at ~0.5 rad/s now


def test_disable_makes_the_arm_sag(rig):
    r = rig()
    r.enable()
    r.cycles(20)
    r.send(encode_motor_enable(False))
    cyc = r.cycles(1000)
    first_ls = next(e for e in map(low_speed_enabled, cyc[:5]) if e is not None)
    assert first_ls == (False,) * 6  # immediately (the first 40 Hz frame after the command)
    q = joint_track(cyc)
    v = np.diff(q, axis=0) / DT
    assert np.abs(v).max() <= 0.5 + 2 * QUANT / DT
    assert v[:20, 1].min() > 0.4 and v[:20, 2].min() > 0.4  # gravity pulls J2 and J3 up at q0
    assert np.allclose(q[:, [0, 3, 4, 5]], np.array(Q0)[[0, 3, 4, 5]], atol=QUANT)
    # falls forward: J2 stops at its upper limit, the forearm comes to rest hanging
    assert q[-1, 1] == pytest.approx(UPPER[1], abs=QUANT)
    assert np.ptp(q[-50:], axis=0).max() == 0.0
    assert -1.8 < q[-1, 2] < -1.3
    assert (q >= LOWER - QUANT).all() and (q <= UPPER + QUANT).all()
    # no current in unpowered motors
    assert all(d.current == 0.0 for d in decoded(cyc[-1], HighSpeedFeedback))


# ---------------------------------------------------------------------------------------------
# Feedback rate (threaded)
# ---------------------------------------------------------------------------------------------


def test_feedback_rates_200_and_40_hz(rig):
    # Counted per cycle of the thread, not in a wall-clock window: each cycle sends every
    # 200 Hz frame once and every 5th cycle the 40 Hz ones, whatever the load. The thread keeps
    # an absolute 5 ms schedule, so it never runs ahead of the wall clock: after w seconds at
    # most w / dt + 1 cycles have run (a load can only make it slower; that is not gated).
    t_start = time.perf_counter()
    r = rig(thread=True)
    assert r.sim.wait_cycles(250, timeout=60.0)
    ran = r.sim.state().cycle
    elapsed = time.perf_counter() - t_start
    assert ran <= elapsed / DT + 1, (ran, elapsed)
    r.sim.stop()
    cycles = r.sim.state().cycle
    count = collections.Counter(m.arbitration_id for m in r.drain())
    for can_id in (P.ARM_STATUS, *P.JOINT_FB_IDS, P.GRIPPER_FB, *P.HIGH_SPEED_FB):
        assert count[can_id] == cycles, (hex(can_id), count[can_id], cycles)
    for can_id in P.LOW_SPEED_FB:
        assert count[can_id] == (cycles + 4) // 5, (hex(can_id), count[can_id], cycles)  # cycles 1, 6, 11, ...
    st = r.sim.state()
    assert st.t == pytest.approx(cycles * DT) and st.tx_errors == 0 and r.sim.error is None


# ---------------------------------------------------------------------------------------------
# Fault injection, observed on the host bus (cases 40, 41, 43, 45)
# ---------------------------------------------------------------------------------------------


def test_drop_feedback_ids_until_restore(rig):
    r = rig()
    r.sim.drop_feedback({P.JOINT_FB_12, P.JOINT_FB_34})
    cyc = r.cycles(10)
    assert all(P.JOINT_FB_12 not in ids(c) and P.JOINT_FB_34 not in ids(c) and P.JOINT_FB_56 in ids(c)
               for c in cyc)
    assert r.sim.state().dropped_ids == {P.JOINT_FB_12, P.JOINT_FB_34}
    r.sim.restore_feedback()
    assert all(P.JOINT_FB_12 in ids(c) and P.JOINT_FB_34 in ids(c) for c in r.cycles(3))


def test_drop_all_feedback_for_duration(rig):
    r = rig()
    r.cycles(1)
    r.sim.drop_feedback(duration=0.1)
    cyc = r.cycles(25)
    silent = [len(c) == 0 for c in cyc]
    assert silent[:20] == [True] * 20 and not any(silent[21:])
    assert r.sim.state().dropped_ids == frozenset()


def test_delay_frame_gives_torn_feedback(rig):
    r = rig()
    r.enable(speed=100)
    r.send(*encode_joint_command((0.0, 1.3, -2.0, 0.0, 1.0, 0.0)))
    r.cycles(40)  # J3 moving
    history, cycles = [], []
    r.sim.delay_frame(P.JOINT_FB_34, cycles=3)
    for _ in range(10):
        r.sim.step()
        history.append(r.sim.state().q)
        cycles.append(r.drain())
    for k in range(3, 10):
        fb = {d.index: d.angles for d in decoded(cycles[k], JointFeedback)}
        assert fb[1][0] == pytest.approx(history[k - 3][2], abs=QUANT)  # J3 three cycles old
        assert abs(fb[1][0] - history[k][2]) > 5 * QUANT  # ... and visibly stale
        assert fb[0][1] == pytest.approx(history[k][1], abs=QUANT)  # J2 current
    # bounded delay: `count` cycles, then fresh again
    r.sim.restore_feedback()
    r.sim.delay_frame(P.JOINT_FB_34, cycles=2, count=3)
    stale = []
    for _ in range(6):
        r.sim.step()
        q3 = r.sim.state().q[2]
        (fb,) = [d for d in decoded(r.drain(), JointFeedback) if d.index == 1]
        stale.append(abs(fb.angles[0] - q3) > QUANT)
    assert stale == [True, True, True, False, False, False]
    with pytest.raises(ValueError):
        r.sim.delay_frame(0x123)


def test_inject_truncated_frame_rejected_by_codec(rig):
    r = rig()
    r.cycles(1)
    r.sim.inject_truncated(P.JOINT_FB_12, dlc=4)
    (c,) = r.cycles(1)
    frames = [m for m in c if m.arbitration_id == P.JOINT_FB_12]
    assert len(frames) == 2
    short = [m for m in frames if m.dlc == 4]
    full = [m for m in frames if m.dlc == 8]
    assert len(short) == 1 and len(full) == 1 and bytes(short[0].data) == bytes(full[0].data[:4])
    with pytest.raises(CodecError) as e:
        decode_message(short[0])
    assert e.value.reason == "dlc"
    assert P.JOINT_FB_12 in [m.arbitration_id for m in r.cycles(1)[0]]
    assert all(m.dlc == 8 for c in r.cycles(5) for m in c)  # only one short frame


def test_inject_remote_frame_rejected_by_codec(rig):
    r = rig()
    r.sim.inject_remote(P.JOINT_FB_12)
    (c,) = r.cycles(1)
    rtr = [m for m in c if m.is_remote_frame]
    assert len(rtr) == 1 and rtr[0].arbitration_id == P.JOINT_FB_12
    with pytest.raises(CodecError) as e:
        decode_message(rtr[0])
    assert e.value.reason == "remote_frame"


@pytest.mark.parametrize("error_class", [None, P.JOINT_FB_12])
def test_inject_error_frame_rejected_by_codec(rig, error_class):
    r = rig()
    if error_class is None:
        r.sim.inject_error_frame()
    else:  # error-class bits that collide with a Piper ID
        r.sim.inject_error_frame(error_class)
    (c,) = r.cycles(1)
    err = [m for m in c if m.is_error_frame]
    assert len(err) == 1
    with pytest.raises(CodecError) as e:
        decode_message(err[0])
    assert e.value.reason == "error_frame"
    assert len(decoded(c)) == 20  # normal feedback still decodes


def test_bus_off_silence_both_directions(rig):
    r = rig()
    r.cycles(1)
    r.sim.bus_off(duration=0.1)
    (c,) = r.cycles(1)
    assert len(c) == 1 and c[0].is_error_frame and c[0].arbitration_id == CAN_ERR_BUSOFF
    with pytest.raises(CodecError) as e:
        decode_message(c[0])
    assert e.value.reason == "error_frame"
    r.send(encode_motor_enable(True))  # lost in the bus-off
    cyc = r.cycles(18)
    assert all(len(c) == 0 for c in cyc) and r.sim.state().bus_off
    cyc = r.cycles(20)
    assert all(len(c) >= 14 for c in cyc[2:])
    st = r.sim.state()
    assert not st.bus_off and not any(st.enabled) and not any(st.enable_pending)
    assert st.ignored[P.MOTOR_ENABLE] == 1 and st.ignore_reasons["bus_off"] == 1
    # indefinite bus-off until bus_recover()
    r.sim.bus_off()
    cyc = r.cycles(100)
    assert sum(len(c) for c in cyc) == 1
    r.sim.bus_recover()
    assert len(r.cycles(1)[0]) >= 14


def test_inject_second_sender_sends_drifting_joint_feedback_after_the_arms(rig):
    r = rig()
    r.cycles(2)
    q_arm = np.array(r.sim.state().q)
    r.sim.inject_second_sender(offset=[0.1, 0.0, 0.0, 0.0, 0.0, 0.0], rate=1.0, duration=0.05)
    assert r.sim.state().second_sender
    cyc = r.cycles(12)
    for k, c in enumerate(cyc[:10], start=1):
        fb = [(m.arbitration_id, decode_message(m).angles) for m in c if m.arbitration_id in P.JOINT_FB_IDS]
        assert [i for i, _ in fb] == [*P.JOINT_FB_IDS, *P.JOINT_FB_IDS]  # the arm's, then the other's
        arm = np.array([a for _, pair in fb[:3] for a in pair])
        other = np.array([a for _, pair in fb[3:] for a in pair])
        np.testing.assert_allclose(arm, q_arm, atol=QUANT)  # the arm is not affected
        expect = np.clip(q_arm + [0.1, 0, 0, 0, 0, 0] + 1.0 * k * DT, LOWER, UPPER)
        np.testing.assert_allclose(other, expect, atol=QUANT)
    assert all(len([m for m in c if m.arbitration_id == P.JOINT_FB_12]) == 1 for c in cyc[10:])  # 0.05 s: over
    assert not r.sim.state().second_sender
    # one ID only, until stopped; J5 drifting into its limit rests there
    r.sim.inject_second_sender(rate=[0.0, 0.0, 0.0, 0.0, 1.0, 0.0], ids=[P.JOINT_FB_56])
    cyc = r.cycles(60)
    last = [m for m in cyc[-1] if m.arbitration_id in P.JOINT_FB_IDS]
    assert [m.arbitration_id for m in last] == [*P.JOINT_FB_IDS, P.JOINT_FB_56]
    assert decode_message(last[-1]).angles[0] == pytest.approx(UPPER[4], abs=QUANT)
    r.sim.stop_second_sender()
    assert len([m for m in r.cycles(1)[0] if m.arbitration_id == P.JOINT_FB_56]) == 1
    for bad in (dict(ids=[P.GRIPPER_FB]), dict(ids=[]), dict(offset=float("nan")), dict(rate=[1.0, 2.0]),
                dict(duration=0.0)):
        with pytest.raises(ValueError):
            r.sim.inject_second_sender(**bad)


class _Clock:
    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def second_sender_run(r, kwargs: dict) -> dict:
    """The driver on the stepped simulator ``r`` (a Rig), its clock at the simulated time (read
    times only: the virtual bus stamps a stepped cycle's frames all together, so the rate is not
    judged here; test_piper_driver judges it on bus time). The arm rests (never enabled) at Q0;
    a second sender is injected with ``kwargs`` for 0.3 s, then stopped for 0.225 s. Returns the
    figures (also scripts/reliability's row)."""
    from actionground_ros.piper.driver import PiperDriver

    clock = _Clock()
    accepted = []
    drv = PiperDriver(interface="virtual", channel=r.channel, clock=clock, on_state=accepted.append).connect()
    out: dict = {}
    try:
        def step() -> None:
            clock.t = 100.0 + r.sim.state().t + DT  # each cycle's frames read at its time
            markers = drv.rejected["unknown_id"]
            r.sim.step()
            # a marker (an ID no Piper node sends) delivered behind the cycle's frames
            r.send(can.Message(arbitration_id=0x7F0, data=bytes(8), is_extended_id=False))
            deadline = time.monotonic() + 5.0
            while drv.rejected["unknown_id"] == markers:
                assert time.monotonic() < deadline, "the driver did not take the marker"
                time.sleep(0.0005)
            r.drain()

        for _ in range(20):
            step()
        out["healthy_before"] = bool(accepted) and "second sender" not in (drv.health() or "")
        r.sim.inject_second_sender(**kwargs)
        t0, detected = clock.t, None
        while clock.t < t0 + 0.3:
            step()
            if detected is None and "second sender" in (drv.health() or ""):
                detected = clock.t - t0
        out.update(detected=detected, health=drv.health(), rejected=dict(drv.rejected),
                   worst=max(np.abs(np.subtract(s.q, Q0)).max() for s in accepted),
                   latest_during=drv.latest())
        r.sim.stop_second_sender()
        for _ in range(45):  # 0.2 s without it: recoverable, and the arm's states come again
            step()
        out["recover"] = drv.recover()
        step()
        out["latest_after"] = drv.latest()
    finally:
        drv.close()
    return out


def second_sender_detection(offset: float, rate: float) -> tuple:
    """(seconds to the fault or None, worst accepted state's distance from the arm [rad]) of a
    second sender ``offset`` rad off on joint 1, drifting at ``rate`` rad/s (scripts/reliability)."""
    r = Rig()
    try:
        o = second_sender_run(r, {"offset": [offset, 0.0, 0.0, 0.0, 0.0, 0.0], "rate": rate})
    finally:
        r.close()
    return o["detected"], float(o["worst"])


@pytest.mark.parametrize("kwargs", [{}, {"offset": [0.4, 0.0, 0.0, 0.0, 0.0, 0.0], "rate": 0.0}],
                         ids=["drifting away at 1 rad/s", "0.4 rad away"])
def test_a_driver_faults_on_the_injected_second_sender_and_never_takes_it_for_the_arm(rig, kwargs):
    o = second_sender_run(rig(), kwargs)
    assert o["healthy_before"]
    assert o["detected"] is not None and o["detected"] < 0.1, (o["detected"], o["rejected"])
    assert "a second sender on the feedback IDs 0x2A5" in o["health"], o["health"]
    assert o["worst"] < 0.05, o["worst"]  # 0.3 rad away by the end: never reported
    assert o["latest_during"] is None and o["rejected"]["implausible_second_sender"] > 30
    assert o["recover"] is None
    assert o["latest_after"].q == pytest.approx(Q0, abs=1e-5)


def test_set_arm_status_and_err_code(rig):
    r = rig()
    r.enable()
    r.sim.set_arm_status(P.ArmStatusCode.JOINT_COMM_ERROR, err_code=(1 << 9) | (1 << 2))
    r.send(*encode_joint_command(FAR))
    (c,) = r.cycles(1)
    s = status(c)
    assert s.arm_status == P.ArmStatusCode.JOINT_COMM_ERROR and not s.ok
    assert s.angle_limit_joints == (2,) and s.comm_error_joints == (3,)
    assert r.sim.state().ignore_reasons["arm_status"] == 3
    r.sim.set_arm_status(P.ArmStatusCode.NORMAL)
    r.send(*encode_joint_command(FAR))
    r.cycles(1)
    assert np.allclose(r.sim.state().q_target, FAR, atol=QUANT)
    with pytest.raises(ValueError):
        r.sim.set_arm_status(300)


def test_malformed_commands_rejected_and_counted(rig):
    r = rig()
    r.enable()
    good = to_message(encode_joint_command(FAR)[0])
    bad = [
        can.Message(arbitration_id=P.JOINT_CTRL_12, data=bytes(good.data[:4]), dlc=4, is_extended_id=False),
        can.Message(arbitration_id=P.JOINT_CTRL_12, is_remote_frame=True, dlc=8, is_extended_id=False),
        can.Message(arbitration_id=P.JOINT_CTRL_12, is_error_frame=True, data=bytes(8), is_extended_id=False),
        can.Message(arbitration_id=P.JOINT_CTRL_12, data=bytes(good.data), is_extended_id=True),
    ]
    r.send(*bad)
    r.cycles(20)
    st = r.sim.state()
    assert st.rejected[P.JOINT_CTRL_12] == 4
    assert {k: st.reject_reasons[k] for k in ("dlc", "remote_frame", "error_frame", "extended_id")} == \
        {"dlc": 1, "remote_frame": 1, "error_frame": 1, "extended_id": 1}
    assert np.allclose(st.q_target, Q0) and P.JOINT_CTRL_12 not in st.received


def test_query_limits_replies(rig):
    r = rig()
    r.send(encode_query_limits(2), encode_query_limits(2, P.QueryContent.MAX_ACC))
    (c,) = r.cycles(1)
    lim = [decode_message(m) for m in c if m.arbitration_id == P.LIMITS_ANGLE_SPEED_FB]
    acc = [decode_message(m) for m in c if m.arbitration_id == P.LIMITS_ACC_FB]
    assert len(lim) == 1 and len(acc) == 1
    assert lim[0].max_angle == pytest.approx(UPPER[1], abs=math.radians(0.1))
    assert lim[0].min_angle == pytest.approx(LOWER[1], abs=math.radians(0.1))
    assert lim[0].max_speed == pytest.approx(3.0) and acc[0].max_acc == pytest.approx(5.0)


def test_query_limits_report_the_firmware_table(rig):
    """0x473 carries the vendor's degree table in 0.1 deg (J1 +-150, J3 [-170, 0], ...), not
    ActionGround's envelope (issue 13: it reported 124.2 / -154.5 deg, two third-party typos)."""
    r = rig()
    r.send(*[encode_query_limits(m) for m in range(1, 7)])
    (c,) = r.cycles(1)
    raw = {m.data[0]: (int.from_bytes(m.data[1:3], "big", signed=True), int.from_bytes(m.data[3:5], "big", signed=True))
           for m in c if m.arbitration_id == P.LIMITS_ANGLE_SPEED_FB}
    assert raw == {1: (1500, -1500), 2: (1800, 0), 3: (0, -1700), 4: (1000, -1000), 5: (700, -700), 6: (1200, -1200)}


def test_target_beyond_the_limit_is_clamped_and_reported_as_0x04(rig):
    r = rig()
    r.enable(speed=100)
    r.send(*encode_joint_command((math.radians(170.0), 1.3, -0.9, 0.0, 1.0, 0.0)))
    c = r.cycles(400)
    s = status(c[0])
    assert s.arm_status == P.ArmStatusCode.TARGET_EXCEEDS_LIMIT and s.err_code == 1 << 8  # J1 angle limit
    assert joints(c[-1])[0] == pytest.approx(math.radians(150.0), abs=QUANT)  # went to the limit, not beyond
    assert np.all(joint_track(c)[:, 0] <= math.radians(150.0) + QUANT)
    r.send(*encode_joint_command(Q0))  # a target within the limits clears it
    (c,) = r.cycles(1)
    assert (status(c).arm_status, status(c).err_code) == (P.ArmStatusCode.NORMAL, 0)
    assert r.sim.state().q_target == pytest.approx(Q0, abs=QUANT)


def test_enable_answers_0x476_and_0x4af_the_firmware_version(rig):
    r = rig(firmware_version="S-V1.6-3")
    r.send(encode_motor_enable(True), can.Message(arbitration_id=P.FIRMWARE_VERSION, data=bytes([1]) + bytes(7),
                                                  is_extended_id=False))
    (c,) = r.cycles(1)
    resp = [bytes(m.data) for m in c if m.arbitration_id == P.SET_INSTRUCTION_RESPONSE]
    assert resp == [bytes([0x71]) + bytes(7)]
    assert b"".join(bytes(m.data) for m in c if m.arbitration_id == P.FIRMWARE_VERSION) == b"S-V1.6-3"
    r.send(can.Message(arbitration_id=P.FIRMWARE_VERSION, data=bytes(4), is_extended_id=False))  # truncated
    (c,) = r.cycles(1)
    assert not [m for m in c if m.arbitration_id in (P.FIRMWARE_VERSION, P.SET_INSTRUCTION_RESPONSE)]
    assert r.sim.state().reject_reasons["dlc"] == 1


# ---------------------------------------------------------------------------------------------
# Snapshot, determinism, threaded end-to-end
# ---------------------------------------------------------------------------------------------


def _script(r):
    out = []
    r.send(encode_motor_enable(True))
    out += r.cycles(12)
    r.send(encode_motion_ctrl_2(speed_percent=40), *encode_joint_command(FAR), encode_gripper(0.05))
    out += r.cycles(60)
    r.send(encode_emergency_stop())
    out += r.cycles(20)
    return [[(m.arbitration_id, bytes(m.data)) for m in c] for c in out]


def test_deterministic_for_the_same_seed(rig):
    a, b, c = _script(rig(seed=7)), _script(rig(seed=7)), _script(rig(seed=8))
    assert a == b
    assert a != c  # current / voltage noise differs ...
    joint_ids = set(P.JOINT_FB_IDS)
    assert [[f for f in cy if f[0] in joint_ids] for cy in a] == \
        [[f for f in cy if f[0] in joint_ids] for cy in c]  # ... the kinematics do not


def test_state_snapshot_is_frozen(rig):
    r = rig()
    r.enable()
    st = r.sim.state()
    assert isinstance(st, SimState)
    with pytest.raises(dataclasses.FrozenInstanceError):
        st.arm_status = 1  # type: ignore[misc]
    with pytest.raises(TypeError):
        st.received[0x155] = 3  # type: ignore[index]
    r.send(*encode_joint_command(FAR))
    r.cycles(5)
    assert st.q_target == pytest.approx(Q0) and r.sim.state().q_target != st.q_target


def test_threaded_end_to_end_and_thread_safety(rig):
    r = rig(thread=True)
    errors, snaps = [], []

    def reader():
        try:
            for _ in range(300):
                snaps.append(r.sim.state())
        except Exception as e:  # pragma: no cover - reported below
            errors.append(e)

    readers = [threading.Thread(target=reader) for _ in range(3)]
    for t in readers:
        t.start()
    with pytest.raises(RuntimeError):
        r.sim.step()  # manual stepping is refused while the thread runs
    c_send = r.sim.state().cycle
    r.host.send(to_message(encode_motor_enable(True)))
    enabled_at = None  # the cycle count when the host saw J6 report enabled
    while enabled_at is None and r.sim.state().cycle < c_send + 200:  # 1 s of simulated time
        m = r.host.recv(0.1)
        if m is not None and m.arbitration_id == P.LOW_SPEED_FB[5] and decode_message(m).enabled:
            enabled_at = r.sim.state().cycle
    assert enabled_at is not None and r.sim.state().all_enabled
    target = np.array(Q0) + np.array([0.3, 0.2, -0.2, 0.1, -0.1, 0.2])
    c0 = r.sim.state().cycle
    while r.sim.state().cycle < c0 + 600:  # within 3 s of simulated time, however slow the machine
        st = r.sim.state()
        if st.motion_reached and np.allclose(st.q, target, atol=2 * QUANT):
            break
        r.host.send(to_message(encode_motion_ctrl_2(speed_percent=60)))
        for f in encode_joint_command(target):
            r.host.send(to_message(f))
        assert r.sim.wait_cycles(2, timeout=10.0)  # paced by the simulator's cycles
        r.drain()
    for t in readers:
        t.join(5.0)
    assert not errors and len(snaps) == 900
    assert all(len(s.q) == 6 for s in snaps)
    assert np.allclose(r.sim.state().q, target, atol=2 * QUANT)
    assert r.sim.error is None and r.sim.running
    assert r.sim.wait_cycles(5, timeout=10.0)
    r.sim.stop()
    assert not r.sim.running
    r.sim.stop()  # idempotent


def test_full_receiver_queue_never_blocks_the_sim():
    ch = f"agsim-{uuid.uuid4().hex[:12]}"
    stuck = can.Bus(interface="virtual", channel=ch, rx_queue_size=5)  # never read
    try:
        sim = SimulatedPiper(channel=ch).start(thread=False)
        sim.step(10)
        st = sim.state()
        assert st.cycle == 10 and st.tx_errors == 14 * 10 + 6 * 2 - 5
        sim.stop()
    finally:
        stuck.shutdown()


def test_context_manager():
    ch = f"agsim-{uuid.uuid4().hex[:12]}"
    host = can.Bus(interface="virtual", channel=ch)
    try:
        with SimulatedPiper(channel=ch) as sim:
            assert sim.running
            assert host.recv(1.0) is not None
        assert not sim.running
    finally:
        host.shutdown()


def _lumped_finger_gravity(oracle, q):
    """-G(q) of the arm joints [N m] with each finger's mass moved from its COM to its frame origin
    (the simulated firmware's lumping), from the full model's G(q) and frame Jacobians:
    a point mass m at c adds J_c^T (m g), J_c = J_o[:3] - [c - o]x J_o[3:]."""
    import pinocchio as pin

    model, data = oracle.model, oracle.data
    tau = -pin.computeGeneralizedGravity(model, data, q)[:6].copy()
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    for finger in ("link7", "link8"):
        fid = model.getFrameId(finger)
        inertia = model.inertias[model.frames[fid].parentJoint]
        oMf = data.oMf[fid]
        offset = oMf.rotation @ inertia.lever  # COM - frame origin, world axes
        jac = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        j_com = jac[:3] - pin.skew(offset) @ jac[3:]
        force = inertia.mass * model.gravity.linear
        tau += (jac[:3] - j_com)[:, :6].T @ force
    return tau


def test_plant_flange_pose_and_gravity_are_the_corrector_model():
    # The plant uses the corrector's Pinocchio model (RobotModel.piper(), gripper locked closed):
    # the pose it reports in 0x2A2-0x2A4 is the flange (link6, not the TCP) and its gravity is
    # G(q) with the fingers' mass at their frames, both checked here against the full model by an
    # independent route (frame Jacobians), on the firmware's whole joint range.
    import pinocchio as pin

    from actionground_ros.core import DynamicsOracle, RobotModel
    from actionground_ros.core.descriptions.piper import FLANGE_FRAME
    from actionground_ros.piper.sim.plant import _PiperModel

    plant, robot = _PiperModel(), RobotModel.piper()
    oracle = DynamicsOracle(robot)
    rng = np.random.default_rng(3)
    full_gap = 0.0
    for _ in range(300):
        q = np.zeros(robot.model.nq)  # fingers closed
        q[:6] = rng.uniform(LOWER, UPPER)
        xyz, rpy = plant.flange_pose([float(v) for v in q[:6]])
        pose = oracle.fk(q, frame=FLANGE_FRAME)
        np.testing.assert_allclose(xyz, pose.translation, rtol=0, atol=1e-9)
        np.testing.assert_allclose(pin.rpy.rpyToMatrix(*rpy), pose.rotation, rtol=0, atol=1e-9)
        assert plant.flange_pose(q[:6], plant.forward(q[:6])) == (xyz, rpy)
        tau = plant.gravity_torque(q[:6])
        np.testing.assert_allclose(tau, _lumped_finger_gravity(oracle, q), rtol=0, atol=1e-9)
        full_gap = max(full_gap, float(np.abs(tau + oracle.gravity(q)[:6]).max()))
    assert 5e-3 < full_gap < 0.05  # the lumping is what the Jacobian route checks, and it is small


def test_reported_end_pose_and_effort_are_the_models(rig):
    # On the wire: 0x2A2-0x2A4 carry the link6 pose (0.001 mm, 0.001 deg), the powered arm's
    # effort (0x251-0x256, current x the SDK's factor) balances the plant's gravity.
    import pinocchio as pin

    from actionground_ros.core import DynamicsOracle, RobotModel
    from actionground_ros.core.descriptions.piper import FLANGE_FRAME
    from actionground_ros.piper.codec import EndPoseFeedback

    robot = RobotModel.piper()
    oracle = DynamicsOracle(robot)
    rng = np.random.default_rng(5)
    for _ in range(3):
        q = np.zeros(robot.model.nq)
        q[:6] = rng.uniform(LOWER + 0.1, UPPER - 0.1)
        r = rig(q0=tuple(q[:6]))
        r.enable()
        msgs = r.cycles(1)[0]
        state = r.sim.state()
        assert state.all_enabled and not any(state.qd)
        np.testing.assert_allclose(joints(msgs), q[:6], atol=QUANT)  # held where it started
        q[:6] = state.q
        ep = {d.index: d.values for d in decoded(msgs, EndPoseFeedback)}
        x, y, z, roll, pitch, yaw = (*ep[0], *ep[1], *ep[2])
        pose = oracle.fk(q, frame=FLANGE_FRAME)
        np.testing.assert_allclose((x, y, z), pose.translation, rtol=0, atol=1e-6)
        np.testing.assert_allclose(pin.rpy.rpyToMatrix(roll, pitch, yaw), pose.rotation, rtol=0, atol=1e-4)
        effort = np.array([d.effort for d in sorted(decoded(msgs, HighSpeedFeedback), key=lambda d: d.motor)])
        np.testing.assert_allclose(effort, -_lumped_finger_gravity(oracle, q), rtol=0, atol=0.02)
