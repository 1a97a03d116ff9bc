"""PiperDriver on python-can's virtual bus: fault cases 38-48 of docs/fault_cases.md at the driver level.

A small scripted 'arm' on the same virtual channel sends feedback frames made
with the codec, so each test controls exactly what the driver receives. Timeouts
are checked on a manual clock; "nothing more arrived" after a marker frame that the
virtual bus delivers behind everything sent before it (no sleeps).
"""

import itertools
import threading
import time

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from actionground_ros.piper import codec
from actionground_ros.piper import protocol as P
from actionground_ros.piper.driver import (CAN_ERR_BUSOFF, LISTEN_CREDIT, RECEIVE_STALL_TIMEOUT, PiperConnectionError,
                                           PiperDriver, PiperFault, check_socketcan)
from waiting import wait_until

Q = (0.0, 1.3, -0.9, 0.0, 1.0, 0.0)
_channels = itertools.count()


class ScriptedArm:
    """Feedback at 200 Hz on a virtual channel; records every command frame."""

    def __init__(self, channel: str, enabled: bool = False, enable_delay: float = 0.02):
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.q = list(Q)
        self.enabled = enabled
        self.enable_delay = enable_delay
        self.status = P.ArmStatusCode.NORMAL
        self.driver_bits = [0] * 6  # extra 0x261-0x266 status bits per motor (faults)
        self.motor_off: set = set()  # motors (1-based) that report disabled whatever happens
        self.ctrl_mode = P.CtrlMode.CAN
        self.sending = True
        self.received: list[can.Message] = []
        self._stop = threading.Event()
        self._enable_at = None
        self.loops = 0  # iterations of the send loop completed
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _send(self, frame):
        self.bus.send(codec.to_message(frame))

    def _run(self):
        k = 0
        while not self._stop.is_set():
            while (msg := self.bus.recv(timeout=0)) is not None:
                self.received.append(msg)
                try:
                    cmd = codec.decode_message(msg)
                except codec.CodecError:
                    continue
                if isinstance(cmd, codec.MotorEnable) and cmd.enable and self._enable_at is None:
                    self._enable_at = time.monotonic() + self.enable_delay
            if self._enable_at is not None and time.monotonic() >= self._enable_at:
                self.enabled = True
            if self.sending:
                f12, f34, f56 = codec.encode_joint_feedback(self.q)
                self._send(f12)
                self._send(f34)
                self._send(f56)
                self._send(codec.encode_arm_status(self.ctrl_mode, self.status))
                for m in range(1, 7):
                    self._send(codec.encode_high_speed(m, 0.0, 0.5, 0.0))
                    if k % 5 == 0:
                        bits = int(P.DriverStatus.ENABLED) if self.enabled and m not in self.motor_off else 0
                        self._send(codec.encode_low_speed(m, 24.0, 30.0, 30.0, bits | self.driver_bits[m - 1], 0.0))
            k += 1
            self.loops += 1
            time.sleep(0.005)

    def pause(self) -> None:
        """Stop sending feedback; on return the arm sends nothing more (the iteration that may
        have been sending when ``sending`` went False has completed)."""
        self.sending = False
        n = self.loops
        assert wait(lambda: self.loops >= n + 2), "the scripted arm's loop stopped"

    def commands(self, can_id):
        return [m for m in self.received if m.arbitration_id == can_id and not m.is_error_frame]

    def close(self):
        self._stop.set()
        self._thread.join()
        self.bus.shutdown()


@pytest.fixture
def rig():
    channel = f"piper_driver_test_{next(_channels)}"
    arm = ScriptedArm(channel)
    driver = PiperDriver(interface="virtual", channel=channel).connect()
    yield arm, driver
    driver.close()
    arm.close()


def wait(pred, timeout=2.0):
    return wait_until(pred, timeout, poll=0.002)


def taken(drv) -> int:
    """Frames the driver has taken: decoded, or refused by the codec (implausible states are not frames)."""
    return drv.frames + sum(v for k, v in drv.rejected.items() if not k.startswith("implausible"))


def sync(drv, bus) -> None:
    """Wait until the driver has taken every frame sent on ``bus`` so far: a marker frame (an ID
    no Piper node sends: refused as unknown) sent now is delivered behind all of them."""
    n = taken(drv)
    bus.send(can.Message(arbitration_id=0x7F0, data=bytes(8), is_extended_id=False))
    assert wait(lambda: taken(drv) > n, 5.0), "the driver did not take the marker frame"


def test_feedback_assembled_per_cycle(rig):
    arm, drv = rig
    assert wait(lambda: drv.latest() is not None)
    s = drv.latest()
    assert s.q == pytest.approx(Q, abs=1e-5) and s.skew <= drv.feedback_window
    assert wait(lambda: drv.latest().effort is not None)
    assert drv.latest().effort == pytest.approx([0.5 * 1.18125] * 3 + [0.5 * 0.95844] * 3)
    assert drv.health() is None


def test_case_21_torn_feedback_gives_no_state(feeder):
    # Every cycle's J5/J6 frame comes 12 ms after its J1-J4 frames (beyond feedback_window), on a
    # manual clock: each cycle is torn by construction, not by how threads were scheduled.
    f, drv = feeder, feeder.drv
    f.state(100.0, Q)
    assert drv.latest() is not None and drv.torn == 0
    f12, f34, f56 = codec.encode_joint_feedback(Q)
    t = 100.0
    while t <= 100.0 + drv.fault_timeout:
        t += 0.020
        f.batch(t, [f12, f34])
        f.batch(t + 0.012, [f56])
        assert drv.latest() is None or drv.latest().stamp == 100.0  # no state from a torn cycle
    assert drv.torn >= 5
    assert drv.latest() is None  # the last consistent state is older than fault_timeout
    assert "lost" in drv.health()


def test_case_43_truncated_rtr_and_error_frames_never_update_the_state(rig):
    arm, drv = rig
    assert wait(lambda: drv.latest() is not None)
    arm.pause()
    sync(drv, arm.bus)  # every feedback frame sent before is taken
    before = drv._state
    arm.bus.send(can.Message(arbitration_id=P.JOINT_FB_12, data=b"\x00\x00\xaf\xc8", is_extended_id=False))
    arm.bus.send(can.Message(arbitration_id=P.JOINT_FB_34, is_remote_frame=True, dlc=8, is_extended_id=False))
    arm.bus.send(can.Message(arbitration_id=P.JOINT_FB_56, is_error_frame=True, is_extended_id=False,
                             data=bytes(8)))
    assert wait(lambda: drv.rejected["dlc"] == 1 and drv.rejected["remote_frame"] == 1
                and drv.rejected["error_frame"] == 1), drv.rejected
    assert drv._state is before


class ManualClock:
    """A monotonic clock the test advances by hand: the driver's timeouts become exact."""

    def __init__(self, t: float = 100.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def clocked_rig():
    channel = f"piper_driver_test_{next(_channels)}"
    arm = ScriptedArm(channel)
    clock = ManualClock()
    driver = PiperDriver(interface="virtual", channel=channel, clock=clock).connect()
    yield arm, driver, clock
    driver.close()
    arm.close()


def test_case_40_bus_off_reported_without_waiting_for_a_timeout(clocked_rig):
    # The error frame itself is the fault: health() reports it while the clock stands still,
    # so the detection latency is the receive thread's wake-up (about 1 ms), not a timeout.
    arm, drv, clock = clocked_rig
    assert wait(lambda: drv.latest() is not None)
    arm.bus.send(can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, data=bytes(8)))
    assert wait(lambda: drv.health() is not None and "bus-off" in drv.health())
    assert drv._bus_off_at == clock.t
    drv.clear_bus_off()
    assert wait(lambda: drv.health() is None)


def test_case_40_bus_off_detected_on_real_threads(rig):
    # End to end on the real clock. The latency is not gated (a benchmark's number): that the
    # frame itself is the fault, with no timeout involved, is the manual-clock test above. Here:
    # reported as bus-off while the feedback is still fresh, i.e. not as lost feedback.
    arm, drv = rig
    assert wait(lambda: drv.latest() is not None)
    arm.bus.send(can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, data=bytes(8)))
    assert wait(lambda: drv.health() is not None and "bus-off" in drv.health(), 5.0), drv.health()
    assert drv.latest() is not None and drv._bus_off_at <= drv.now()


def test_case_41_feedback_loss_is_a_fault_exactly_after_fault_timeout(clocked_rig):
    arm, drv, clock = clocked_rig
    assert wait(lambda: drv.latest() is not None)
    arm.pause()
    sync(drv, arm.bus)  # frames already on the bus are taken: none can refresh the state below
    stamp = drv.latest().stamp
    assert stamp == clock.t
    clock.t = stamp + drv.fault_timeout - 1e-3
    assert drv.health() is None and drv.latest() is not None
    clock.t = stamp + drv.fault_timeout + 1e-3
    assert "lost" in drv.health() and drv.latest() is None
    # feedback coming back clears it (a new stamp at the current clock)
    arm.sending = True
    assert wait(lambda: drv.health() is None)


def test_case_41_feedback_loss_detected_on_the_wall_clock(rig):
    # On the real clock (the exact bound is the manual-clock test above). Each poll brackets
    # health() between two readings of the driver's clock: reported lost => the newest state was
    # older than fault_timeout just after; reported healthy => it was not just before. Both hold
    # however the threads are scheduled; an early or a missing report breaks one of them.
    arm, drv = rig
    assert wait(lambda: drv.health() is None and drv.latest() is not None)
    arm.pause()
    sync(drv, arm.bus)  # the newest state is final
    stamp = drv._state.stamp
    seen = []

    def poll():
        before = drv.now() - stamp
        why = drv.health()
        after = drv.now() - stamp
        seen.append((before, why, after))
        return why is not None

    assert wait(poll, 5.0)
    assert all(before <= drv.fault_timeout for before, why, _ in seen if why is None), seen
    _, why, after = seen[-1]
    assert "lost" in why and after > drv.fault_timeout and drv.latest() is None, seen[-1]


def _came_round(f, t: float) -> None:
    """Wait until the driver's receive thread has finished a pass at clock time ``t``."""
    assert wait(lambda: f.drv._rx_mark == t, 5.0), (f.drv._rx_mark, t)


def test_a_stall_of_this_process_is_not_lost_feedback():
    # Issue 20 (the CI run of stop 25): the simulated bridge faulted on "joint feedback lost for
    # 0.333 s" right after activation. The whole process had stalled (the GIL held), the arm's
    # frames were still to be read, and the tick judged the newest state's age before the
    # receive thread came round. Lost feedback is now the silence the receiver heard.
    f = Feeder(stall_tolerant=True)
    try:
        drv = f.drv
        f.state(100.0, Q)
        assert drv.health() is None
        f.clock.t = 100.333  # the process stalled 333 ms; no frame was read meanwhile
        _came_round(f, 100.333)
        assert drv.health() is None  # 0.333 s old, but only one pass (LISTEN_CREDIT) heard
        assert drv._heard_silence == pytest.approx(LISTEN_CREDIT)
        f.state(100.334, Q)  # the frames sent meanwhile, read now: a fresh state
        assert drv.health() is None and drv._heard_silence == 0.0
        # The same silence heard pass by pass (5 ms steps, the receiver running): lost, at
        # fault_timeout of silence heard.
        t = 100.334
        for k in range(1, 22):
            t = round(100.334 + 0.005 * k, 6)
            f.clock.t = t
            _came_round(f, t)
            why = drv.health()
            if k <= 19:
                assert why is None, (k, why, drv._heard_silence)
        assert why is not None and "feedback lost" in why, (why, drv._heard_silence)
    finally:
        f.close()


def test_a_receive_thread_that_does_not_come_round_is_a_fault_of_its_own(monkeypatch):
    f = Feeder(stall_tolerant=True)
    try:
        drv = f.drv
        f.state(100.0, Q)
        frozen, inside = threading.Event(), threading.Event()
        recv = drv._bus.recv

        def stuck_recv(timeout=None):
            if frozen.is_set():
                inside.set()
                while frozen.is_set():
                    time.sleep(0.001)
            return recv(timeout=timeout)

        monkeypatch.setattr(drv._bus, "recv", stuck_recv)
        _came_round(f, 100.0)
        frozen.set()
        assert wait(inside.is_set, 5.0)
        f.clock.t = 100.0 + RECEIVE_STALL_TIMEOUT - 0.01
        assert drv.health() is None  # not heard silent, not stalled long enough
        f.clock.t = 100.0 + RECEIVE_STALL_TIMEOUT + 0.01
        why = drv.health()
        assert why is not None and "receive thread stalled" in why and "lost" not in why, why
        frozen.clear()
        f.state(100.0 + RECEIVE_STALL_TIMEOUT + 0.02, Q)
        assert drv.health() is None
    finally:
        f.close()


def test_a_stall_of_this_process_is_not_lost_feedback_on_real_threads(rig):
    # End to end: this thread keeps the GIL for 0.3 s (the switch interval raised), so neither
    # the arm's thread nor the driver's receive thread runs meanwhile, as in a process stalled
    # by a blocking call; the health check right after is not a feedback fault.
    import sys
    arm, drv = rig
    assert wait(lambda: drv.health() is None and drv.latest() is not None)
    old = sys.getswitchinterval()
    sys.setswitchinterval(5.0)
    try:
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            pass
        why = drv.health()
    finally:
        sys.setswitchinterval(old)
    assert why is None, why
    assert wait(lambda: drv.health() is None and drv.latest() is not None)


def test_case_42_transmit_failure_counted_and_reported():
    class FailingBus:
        def __init__(self):
            self.fail = True
            self.sent = []

        def send(self, msg, timeout=None):
            if self.fail:
                raise can.CanOperationError("ENOBUFS")
            self.sent.append(msg)

        def recv(self, timeout=None):
            time.sleep(timeout or 0)
            return None

        def shutdown(self):
            pass

    bus = FailingBus()
    clock = ManualClock()
    drv = PiperDriver(bus=bus, fault_timeout=0.05, clock=clock).connect()
    try:
        assert drv.send_command(Q) is False and drv.tx_failures == 1
        fresh = lambda: type("S", (), {"stamp": clock.t})()  # noqa: E731  fresh feedback: only tx is failing
        clock.t += drv.fault_timeout - 1e-3
        assert drv.send_command(Q) is False
        drv._state = fresh()
        assert drv.health() is None  # failing, but not for fault_timeout yet
        clock.t += 2e-3
        assert drv.send_command(Q) is False
        drv._state = fresh()
        assert "transmit" in drv.health()
        bus.fail = False
        assert drv.send_command(Q, gripper=0.03) is True
        ids = [m.arbitration_id for m in bus.sent]
        assert ids == [P.JOINT_CTRL_12, P.JOINT_CTRL_34, P.JOINT_CTRL_56, P.GRIPPER_CTRL]  # a complete set
    finally:
        drv.close()


def test_a_bad_value_sends_nothing(rig):
    arm, drv = rig
    n = len(arm.received)
    with pytest.raises(codec.CodecError):
        drv.send_command([0.0, 0.0, float("nan"), 0.0, 0.0, 0.0])
    assert drv.set_mode()  # a frame after it on the same bus: delivered behind anything it sent
    assert wait(lambda: any(m.arbitration_id == P.MOTION_CTRL_2 for m in arm.received[n:]))
    assert not any(m.arbitration_id in (P.JOINT_CTRL_12, P.JOINT_CTRL_34, P.JOINT_CTRL_56)
                   for m in arm.received[n:])


def test_case_45_46_arm_status_and_mode_reported(rig):
    arm, drv = rig
    assert wait(lambda: drv.health() is None)
    arm.status = P.ArmStatusCode.COLLISION if hasattr(P.ArmStatusCode, "COLLISION") else 0x07
    assert wait(lambda: drv.health() is not None and "arm status" in drv.health())
    arm.status = P.ArmStatusCode.NORMAL
    arm.ctrl_mode = P.CtrlMode.STANDBY if hasattr(P.CtrlMode, "STANDBY") else 0x00
    assert wait(lambda: drv.health() is not None and "CAN control" in drv.health())


def test_a_joint_driver_reporting_a_fault_is_a_fault_naming_the_joint_and_the_bits(rig):
    # Found by an adversarial campaign: the per-driver fault bits (0x261-0x266 B5) were decoded
    # and then dropped; a driver reporting COLLISION | DRIVER_ERROR | STALL | OVER_CURRENT went on
    # being commanded.
    arm, drv = rig
    drv.enable(timeout=2.0)
    assert wait(lambda: drv.health() is None)
    arm.driver_bits[2] = int(P.DriverStatus.COLLISION | P.DriverStatus.STALL)
    assert wait(lambda: drv.health() is not None and "joint driver fault" in drv.health()), drv.health()
    why = drv.health()
    assert "joint3" in why and "COLLISION" in why and "STALL" in why, why
    arm.driver_bits[2] = 0  # cleared by the arm: healthy again
    assert wait(lambda: drv.health() is None), drv.health()


def test_a_joint_driver_dropping_out_after_enable_is_a_fault_and_not_before(rig):
    # Found by an adversarial campaign: one driver switched off (another node's 0x471 {2, off},
    # a driver fault) let its joint fall while the bridge streamed on with no fault.
    arm, drv = rig
    arm.motor_off = {2}
    assert wait(lambda: drv.health() is None)  # motors off before any enable: nothing expected
    arm.motor_off = set()
    drv.enable(timeout=2.0)
    assert wait(lambda: drv.health() is None)
    arm.motor_off = {2}
    assert wait(lambda: drv.health() is not None and "[2] report disabled" in drv.health()), drv.health()
    drv.disable()  # on request: no longer expected enabled
    assert wait(lambda: drv.health() is None), drv.health()


def test_case_47_enable_sets_targets_to_measured_then_confirms(rig):
    arm, drv = rig
    state = drv.enable(timeout=2.0)
    assert all(state.enabled) or all(drv.enabled())
    joint = arm.commands(P.JOINT_CTRL_12)
    enable = arm.commands(P.MOTOR_ENABLE)
    assert joint and enable
    first_joint = arm.received.index(joint[0])
    assert first_joint < arm.received.index(enable[0])  # targets before enable
    decoded = codec.decode_message(joint[0])
    assert decoded.angles == pytest.approx(Q[:2], abs=1e-5)  # the measured position
    assert arm.commands(P.MOTION_CTRL_2)  # mode set: CAN, MOVE J


def test_case_47_slow_enable_faults():
    channel = f"piper_driver_test_{next(_channels)}"
    arm = ScriptedArm(channel, enable_delay=10.0)
    drv = PiperDriver(interface="virtual", channel=channel).connect()
    try:
        with pytest.raises(PiperFault, match="enable failed"):
            drv.enable(timeout=0.3)
    finally:
        drv.close()
        arm.close()


def test_enable_refused_without_feedback():
    channel = f"piper_driver_test_{next(_channels)}"
    drv = PiperDriver(interface="virtual", channel=channel).connect()
    try:
        with pytest.raises(PiperFault, match="no joint feedback"):
            drv.enable(timeout=0.2)
    finally:
        drv.close()


def test_case_48_emergency_stop_is_the_damped_one(rig):
    arm, drv = rig
    assert drv.emergency_stop()
    assert wait(lambda: arm.commands(P.MOTION_CTRL_1))
    data = bytes(arm.commands(P.MOTION_CTRL_1)[-1].data)
    assert data[0] == 0x01 and data[0] != 0x02  # quick stop, never the reset that drops the arm
    assert drv.disable()
    assert wait(lambda: arm.commands(P.MOTOR_ENABLE))
    assert bytes(arm.commands(P.MOTOR_ENABLE)[-1].data)[:2] == bytes([0x07, 0x01])


def test_case_38_missing_socketcan_interface_is_a_clear_error():
    with pytest.raises(PiperConnectionError, match="does not exist"):
        check_socketcan("ag_no_such_can9", 1_000_000)
    with pytest.raises(PiperConnectionError, match="does not exist"):
        PiperDriver(interface="socketcan", channel="ag_no_such_can9").connect()


def test_case_39_interface_down_and_wrong_bitrate(tmp_path, monkeypatch):
    import actionground_ros.piper.driver as d
    real_isdir, real_open = d.os.path.isdir, open

    def fake_sys(state):
        monkeypatch.setattr(d.os.path, "isdir", lambda p: True if p.endswith("fakecan0") else real_isdir(p))
        f = tmp_path / "operstate"
        f.write_text(state)
        monkeypatch.setattr("builtins.open", lambda p, *a, **k: real_open(f if str(p).endswith("operstate") else p, *a, **k))

    fake_sys("down")
    with pytest.raises(PiperConnectionError, match="ip link set fakecan0 up type can bitrate 1000000"):
        check_socketcan("fakecan0", 1_000_000)
    fake_sys("up")
    out = '[{"linkinfo": {"info_data": {"bittiming": {"bitrate": 500000}}}}]'
    monkeypatch.setattr(d.shutil, "which", lambda _: "/sbin/ip")
    monkeypatch.setattr(d.subprocess, "run", lambda *a, **k: type("R", (), {"stdout": out})())
    with pytest.raises(PiperConnectionError, match="runs at 500000"):
        check_socketcan("fakecan0", 1_000_000)
    monkeypatch.setattr(d.shutil, "which", lambda _: None)  # no `ip` in a container: no bitrate check
    check_socketcan("fakecan0", 1_000_000)


# ---------------------------------------------------------------------------------------------
# Plausibility of the feedback (fault cases 19 and 20): a well-formed frame is not a true one.
# ---------------------------------------------------------------------------------------------

HARD_LO = np.array([-2.6179, 0.0, -2.967, -1.745, -1.22, -2.09439])  # the Piper's own limits [rad]
HARD_HI = np.array([2.6179, 3.14, 0.0, 1.745, 1.22, 2.09439])
V_MAX = 3.0  # firmware maximum joint speed [rad/s]
TOL = 0.0087  # ros2_control's out-of-bounds tolerance [rad]
FEEDBACK_IDS = (P.ARM_STATUS, *P.JOINT_FB_IDS, P.GRIPPER_FB, *P.HIGH_SPEED_FB, *P.LOW_SPEED_FB)


class Feeder:
    """Frames onto a manually clocked driver, one batch at a time: every frame of a batch is
    received at the clock's value, and the next batch waits until the driver took them all
    (so the stamps are exact, not thread timing)."""

    def __init__(self, **driver_kwargs):
        self.channel = f"piper_driver_test_{next(_channels)}"
        self.clock = ManualClock()
        # With bus_timestamps the frames carry the bus times the test gives them (batch's stamps).
        self.bus = can.Bus(interface="virtual", channel=self.channel,
                           preserve_timestamps=bool(driver_kwargs.get("bus_timestamps")))
        self.drv = PiperDriver(interface="virtual", channel=self.channel, clock=self.clock,
                               **driver_kwargs).connect()

    def taken(self) -> int:
        # decoded frames plus the frames the codec refused (implausible *states* are not frames)
        return self.drv.frames + sum(v for k, v in self.drv.rejected.items() if not k.startswith("implausible"))

    def batch(self, t: float, frames, stamps=None) -> None:
        """Frames received at clock time ``t``; ``stamps``: their bus timestamps (one per frame)."""
        self.clock.t = t
        n = self.taken()
        k = 0
        for i, f in enumerate(frames):
            msg = f if isinstance(f, can.Message) else codec.to_message(f)
            if stamps is not None:
                msg.timestamp = stamps[i]
            self.bus.send(msg)
            k += 1
        assert wait(lambda: self.taken() >= n + k, 5.0), (self.taken(), n, k, self.drv.rejected)

    def state(self, t: float, q) -> None:
        self.batch(t, codec.encode_joint_feedback(q))

    def close(self):
        self.drv.close()
        self.bus.shutdown()


@pytest.fixture
def feeder():
    f = Feeder()
    yield f
    f.close()


def test_case_19_a_state_beyond_the_hard_limits_is_rejected_and_counted(feeder):
    f, drv = feeder, feeder.drv
    q = list(Q)
    q[0] = 30.0  # J1 = 30 rad: a well-formed frame, no such angle
    f.state(100.0, q)
    assert drv.latest() is None and drv.rejected["implausible_position"] == 1
    q[0] = HARD_HI[0] + 0.8 * TOL  # within ros2_control's tolerance: taken
    f.state(100.005, q)
    assert drv.latest() is not None and drv.latest().q[0] == pytest.approx(q[0], abs=1e-5)
    q[0] = HARD_HI[0] + 1.5 * TOL  # a plausible step, but beyond the limit + tolerance
    f.state(100.010, q)
    assert drv.latest().q[0] == pytest.approx(HARD_HI[0] + 0.8 * TOL, abs=1e-5)
    assert drv.rejected["implausible_position"] == 2


def test_case_20_a_jump_no_motor_can_make_is_rejected_using_the_time_between_states(feeder):
    f, drv = feeder, feeder.drv
    base = np.array(Q)
    f.state(100.0, base)  # the first state has no previous one: bounds only
    assert drv.latest().q == pytest.approx(Q, abs=1e-5)
    f.state(100.005, base + [0.1, 0, 0, 0, 0, 0])  # 0.1 rad in 5 ms = 20 rad/s
    # (the cycle's three frames complete one state: refused once)
    assert drv.latest().q == pytest.approx(Q, abs=1e-5) and drv.rejected["implausible_jump"] == 1
    # 10 ms after the last accepted state: 3 rad/s x 0.01 s + tol = 0.0387 rad allowed
    f.state(100.010, base + [0.035, 0, 0, 0, 0, 0])
    assert drv.latest().q[0] == pytest.approx(0.035, abs=1e-5)
    f.state(100.015, base + [0.035, 0, 0, 0, 0.035, 0])  # J5 0.035 rad in 5 ms: too fast
    assert drv.latest().q[4] == pytest.approx(Q[4], abs=1e-5) and drv.rejected["implausible_jump"] == 2
    # the allowance grows with the time since the last accepted state (100.010), not the last frame
    f.state(100.020, base + [0.035, 0, 0, 0, 0.035, 0])
    assert drv.latest().q[4] == pytest.approx(Q[4] + 0.035, abs=1e-5)
    assert drv.health() is None


def test_case_20_a_burst_of_queued_states_is_not_a_jump(feeder):
    # A receive thread that stalled takes several cycles at once, stamped nearly together: the
    # time between them is at least one feedback period (the arm's), so real motion passes.
    f, drv = feeder, feeder.drv
    q = np.array(Q)
    f.state(100.0, q)
    for k in range(1, 6):
        f.state(100.050 + 1e-5 * k, q + [2.9 * 0.005 * k, 0, 0, 0, 0, 0])  # 2.9 rad/s
    assert drv.latest().q[0] == pytest.approx(2.9 * 0.025, abs=1e-5)
    assert drv.rejected["implausible_jump"] == 0


def test_case_20_persistent_implausibility_is_a_fault_until_recovered(feeder):
    f, drv = feeder, feeder.drv
    q = np.array(Q)
    f.state(100.0, q)
    stuck = q + [0.0, 0.6, 0.0, 0.0, 0.0, 0.0]  # a stuck or offset sensor: inside the limits
    t = 100.0
    while t < 100.0 + drv.fault_timeout - 0.004:
        t += 0.005
        f.state(t, stuck)
        assert drv.health() is None or "lost" not in drv.health()
    assert "implausible" not in (drv.health() or "")
    f.state(t + 0.005, stuck)
    f.state(t + 0.010, stuck)
    why = drv.health()
    assert why is not None and "implausible" in why, why
    # The fault stays until recovered; meanwhile the reference was taken again from the
    # bounds alone (a wrong reference must not reject the true position for ever).
    f.state(t + 0.015, stuck)
    f.state(t + 0.020, stuck)
    assert drv.latest().q == pytest.approx(tuple(stuck), abs=1e-5)
    assert "implausible" in drv.health()
    assert drv.recover() is None
    assert drv.health() is None


def _assert_plausible(states, hard_lo=HARD_LO, hard_hi=HARD_HI):
    qs = np.array([s.q for s in states])
    assert np.all(qs >= hard_lo - TOL) and np.all(qs <= hard_hi + TOL), qs[np.any((qs < hard_lo - TOL) | (qs > hard_hi + TOL), axis=1)][:5]
    for a, b in zip(states, states[1:]):
        # a joint's frame lies within feedback_window (5 ms) before its state's stamp
        dt = max(b.stamp - a.stamp, 0.005) + 0.005
        assert np.all(np.abs(np.subtract(b.q, a.q)) <= V_MAX * dt + TOL + 1e-9), (a, b)


def _fuzz(f: Feeder, rng: np.random.Generator, cycles: int, per_cycle: int):
    """A moving arm's genuine feedback at 200 Hz, random 8-byte payloads on the feedback IDs
    before, between and after its frames; the newest state after each cycle."""
    latest = []
    t = 100.0
    for k in range(cycles):
        t += 0.005
        q = np.array(Q) + 0.4 * np.sin(2.0 * t) * np.array([1, 0.5, -0.5, 1, 0.5, 1])  # <= 0.8 rad/s
        genuine = list(codec.encode_joint_feedback(q))
        frames = [codec.to_message(g) for g in genuine]
        for _ in range(per_cycle):
            can_id = int(rng.choice(FEEDBACK_IDS))
            msg = can.Message(arbitration_id=can_id, data=rng.bytes(8), is_extended_id=False)
            frames.insert(int(rng.integers(0, len(frames) + 1)), msg)
        f.batch(t, frames)
        latest.append(f.drv.latest())
    return latest


def test_case_19_20_random_feedback_payloads_never_give_an_implausible_state():
    # 10^4 random payloads on the feedback IDs (the tester's run gave 755-1304 states with a
    # joint outside its limits, J1 up to 37286 rad).
    accepted = []
    f = Feeder(on_state=accepted.append)
    try:
        latest = _fuzz(f, np.random.default_rng(9), cycles=1000, per_cycle=10)
        seen = [s for s in latest if s is not None]
        qs = np.array([s.q for s in seen])
        assert np.all(qs >= HARD_LO - TOL) and np.all(qs <= HARD_HI + TOL)
        _assert_plausible(accepted)
        rejected = sum(v for k, v in f.drv.rejected.items() if k.startswith("implausible"))
        assert rejected > 300, f.drv.rejected  # the payloads were seen and refused
        assert len(accepted) > 300  # the genuine states still came through (10 junk frames a cycle cost some)
    finally:
        f.close()


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(payloads=st.lists(st.tuples(st.sampled_from(FEEDBACK_IDS), st.binary(min_size=8, max_size=8)),
                         min_size=1, max_size=80),
       near=st.lists(st.tuples(st.integers(0, 2), st.floats(-0.05, 0.05), st.floats(-0.05, 0.05)),
                     max_size=10))
def test_case_19_20_property_random_payloads_and_near_limit_values(payloads, near):
    # Random bytes, plus joint frames just around the hard limits (where the tolerance decides).
    accepted = []
    f = Feeder(on_state=accepted.append)
    try:
        f.state(100.0, Q)
        edge = list(HARD_HI)
        frames = [can.Message(arbitration_id=i, data=d, is_extended_id=False) for i, d in payloads]
        for idx, da, db in near:
            q = list(Q)
            q[2 * idx], q[2 * idx + 1] = edge[2 * idx] + da, edge[2 * idx + 1] + db
            frames.append(codec.to_message(codec.encode_joint_feedback(q)[idx]))
        for k in range(0, len(frames), 8):
            f.batch(100.0 + 0.005 * (k // 8 + 1), frames[k:k + 8])
        _assert_plausible(accepted)
    finally:
        f.close()


def test_default_limits_are_the_piper_envelope_without_its_margin():
    from actionground_ros.core import RobotModel

    hard = RobotModel.piper().envelope(position_margin=0.0, velocity_fraction=1.0, acceleration_fraction=1.0)
    np.testing.assert_allclose(RobotModel.piper().envelope().hard_lower, hard.lower)  # envelope + margin
    drv = PiperDriver(bus=object())
    np.testing.assert_allclose(drv.hard_lower, hard.lower)
    np.testing.assert_allclose(drv.hard_upper, hard.upper)
    np.testing.assert_allclose(drv.velocity_limit, hard.velocity)
    np.testing.assert_allclose(HARD_LO, hard.lower)
    np.testing.assert_allclose(HARD_HI, hard.upper)


def test_case_21_a_lost_frame_never_pairs_two_cycles(feeder):
    """Each joint frame completes at most one state, and the window is shorter than a period:
    when one frame of a cycle is lost, no state mixes that cycle's joints with the next one's
    (found by the reliability campaign: half the states of a plain run paired adjacent cycles)."""
    f, drv = feeder, feeder.drv
    f.state(100.0, Q)
    states = []
    drv.on_state = states.append
    t = 100.0
    for k in range(1, 41):
        t += 0.005
        q = [v + 0.0005 * k for v in Q]  # every cycle its own position (within the velocity limit)
        frames = list(codec.encode_joint_feedback(q))
        if k % 4 == 0:
            del frames[k % 3]  # one frame of this cycle lost
        f.batch(t, frames)
    assert len(states) == 30, len(states)  # one per complete cycle, none from two cycles
    for s in states:
        offsets = {round((a - b) / 0.0005) for a, b in zip(s.q, Q)}
        assert len(offsets) == 1, s.q  # all six joints from the same cycle
    assert drv.torn >= 1  # the cycles that gave no state are counted


def test_a_garbage_frame_inside_a_cycle_is_dropped_alone_and_the_state_survives(feeder):
    # Bus noise on a joint feedback ID between the arm's own frames of a cycle: the frame is
    # rejected by itself (counted), the cycle's genuine frame of that ID stays in its slot, and
    # the state completes; before, the garbage took the slot and the whole cycle was lost.
    f, drv = feeder, feeder.drv
    f.state(100.0, Q)
    for k, idx in enumerate((0, 1, 2)):
        q = np.array(Q) + 0.001 * (k + 1)
        genuine = [codec.to_message(g) for g in codec.encode_joint_feedback(q)]
        bad = list(codec.encode_joint_feedback(np.array(Q)))[idx]
        noise = codec.to_message(bad)
        noise.data = bytearray(b"\x7f\xff\xff\xff\x7f\xff\xff\xff")  # +2147483 deg on both joints
        frames = genuine[:idx + 1] + [noise] + genuine[idx + 1:]
        f.batch(100.0 + 0.005 * (k + 1), frames)
        assert drv.latest().q == pytest.approx(tuple(q), abs=1e-5), idx
        assert drv.rejected["implausible_position"] == k + 1
    assert drv.torn == 0


# ------------------------------------------------------------------ gripper feedback (0x2A8)
def test_gripper_feedback_is_in_the_state_only_while_fresh_and_plausible(feeder):
    # Found by an adversarial campaign: the last 0x2A8 stroke stayed in every state after the
    # gripper feedback stopped (the bridge published it on fresh stamps while the gripper
    # closed), and a stroke of +-1000 m reached joint_states unchecked.
    f = feeder
    q = list(Q)
    f.batch(100.0, [codec.encode_gripper_feedback(0.04, 0.5, 0)])
    f.state(100.0, q)
    assert f.drv.latest().gripper == pytest.approx(0.04, abs=1e-6)
    f.batch(100.05, [codec.encode_gripper_feedback(1000.0, 0.5, 0)])  # implausible: rejected alone
    assert f.drv.rejected["implausible_gripper"] == 1
    f.state(100.05, q)
    assert f.drv.latest().gripper == pytest.approx(0.04, abs=1e-6)  # the last plausible one, still fresh
    f.state(100.0 + f.drv.fault_timeout + 0.01, q)  # no 0x2A8 for longer than fault_timeout
    assert f.drv.latest().gripper is None
    f.batch(100.2, [codec.encode_gripper_feedback(0.01, 0.5, 0)])
    f.state(100.2, q)
    assert f.drv.latest().gripper == pytest.approx(0.01, abs=1e-6)


def test_an_emergency_stop_stands_until_resume_even_when_it_came_before_the_enable(rig):
    # Review finding: enable() cleared the e-stop request when it started, so an e-stop sent
    # just before (or during its wait for feedback) was forgotten and the enable went on
    # sending targets and 0x471 enable frames after the e-stop frame.
    arm, drv = rig
    assert wait(lambda: drv.latest() is not None)
    drv.emergency_stop()
    n = len(arm.commands(P.MOTOR_ENABLE))
    with pytest.raises(PiperFault, match="emergency stop"):
        drv.enable(timeout=0.5)
    sync(drv, arm.bus)
    assert len(arm.commands(P.MOTOR_ENABLE)) == n  # nothing sent after the e-stop
    drv.resume()
    state = drv.enable(timeout=2.0)
    assert state is not None and all(drv.enabled())


def test_driver_reports_sent_before_the_arm_took_a_resume_are_not_an_enable(feeder):
    # CI finding (issue 22): after an e-stop from another node, ~/resume then enable. Low-speed
    # frames that left the arm before it took the resume still said "enabled" (an e-stopped
    # arm keeps its drivers powered); the enable counted them, returned, and the bridge started
    # streaming to drivers that then reported off: "joint driver(s) [1..6] report disabled"
    # at once, a fault the resume could not clear.
    f, drv = feeder, feeder.drv
    on = int(P.DriverStatus.ENABLED)

    def drivers(t, bits):
        f.batch(t, [codec.encode_low_speed(m, 24.0, 30.0, 30.0, bits, 0.0) for m in range(1, 7)])

    estop = codec.encode_arm_status(P.CtrlMode.CAN, P.ArmStatusCode.EMERGENCY_STOP)
    f.batch(100.0, [estop])
    drivers(100.0, on)
    assert all(drv.enabled()) and drv.arm_estopped()
    drv.resume()
    assert drv.resume_pending() and not any(drv.enabled())
    # in flight when the resume was sent: the e-stop status and powered drivers
    f.batch(100.005, [estop])
    drivers(100.005, on)
    assert not any(drv.enabled()) and drv.resume_pending()
    # the arm took the resume: its status says so, and its drivers are off ...
    f.batch(100.010, [codec.encode_arm_status(P.CtrlMode.CAN, P.ArmStatusCode.NORMAL)])
    assert not drv.resume_pending()
    drivers(100.010, 0)
    assert not any(drv.enabled())
    # ... until an enable powers them: these reports count
    drivers(100.015, on)
    assert all(drv.enabled())


def test_a_stale_arm_status_is_no_estop(clocked_rig):
    # Review finding: arm_estopped read the last 0x2A1 at any age; a resume on a stale e-stop
    # would drop power for nothing.
    arm, drv, clock = clocked_rig
    arm.status = P.ArmStatusCode.EMERGENCY_STOP
    assert wait(lambda: drv.arm_estopped())
    arm.pause()  # feedback (0x2A1 too) stops
    clock.t += drv.fault_timeout + 0.01
    assert not drv.arm_estopped()


# ---------------------------------------------------------------------------------------------
# A second sender on the feedback IDs (issue 20, safety round 3, item 3): a misconfigured second
# arm or tool sending 0x2A5-0x2A7 was taken as the arm (joint_states 0.4 rad off, no fault).
# ---------------------------------------------------------------------------------------------

PERIOD = 0.005
SWEEP = np.array([0.3, 0.2, -0.2, 0.3, 0.1, 0.3])  # the arm's sweep amplitude per joint [rad]


def _arm_q(t: float, omega: float = 1.0) -> np.ndarray:
    """The arm's position at time ``t`` [s]: a sweep about Q at up to 0.3 omega rad/s."""
    return np.array(Q) + SWEEP * np.sin(omega * (t - 100.0))


def _cycle(q, t0: float, ids=P.JOINT_FB_IDS):
    """One cycle's joint frames of position ``q`` and their bus stamps (0.1 ms apart from ``t0``)."""
    frames = [f for f in codec.encode_joint_feedback(q) if f.arbitration_id in ids]
    return frames, [t0 + 1e-4 * k for k in range(len(frames))]


@pytest.mark.parametrize("offset, drift", [(0.4, 0.0), (0.0, 1.0)],
                         ids=["a second arm 0.4 rad away", "a second arm drifting away at 1 rad/s"])
def test_a_second_arm_on_the_joint_feedback_ids_is_a_fault_naming_it_and_never_taken_as_the_arm(offset, drift):
    # Each cycle the arm's three frames, then 2 ms later the other arm's (its own cycle). Before,
    # no fault ever: the first drifted state within the jump allowance became the reference and
    # from then the true arm's states were rejected as jumps (the bridge held onto the other arm).
    accepted = []
    f = Feeder(on_state=accepted.append)
    drv = f.drv
    try:
        t = 100.0
        for _ in range(20):  # the arm alone first
            t += PERIOD
            f.state(t, _arm_q(t))
        start, detected = t, None
        while t < start + 0.5:
            t += PERIOD
            f.state(t, _arm_q(t))
            other = np.array(Q) + offset + drift * (t - start)
            other[4] = min(other[4], HARD_HI[4])  # (J5 rests on its limit, as an arm would)
            f.state(t + 0.002, other)
            if detected is None and "second sender" in (drv.health() or ""):
                detected = f.clock.t
                n_accepted = len(accepted)
        assert detected is not None and detected - start < 0.1, (detected, drv.rejected)
        why = drv.health()
        assert "a second sender on the feedback IDs" in why and "0x2A5" in why, why
        # every state taken was the arm's (within the jump allowance of it), none after the fault
        err = max(np.abs(np.subtract(s.q, _arm_q(s.stamp))).max() for s in accepted)
        assert err < 0.05, err
        assert len(accepted) == n_accepted and drv.latest() is None
        assert drv.rejected["implausible_second_sender"] > 50, drv.rejected
        with pytest.raises(PiperFault, match="second sender"):
            drv.enable(timeout=0.2)
        assert "second sender" in drv.recover()  # still there
        # The other arm is switched off: once the bus was free of it for 0.2 s, recover() clears
        # the fault and the arm's own states are taken again.
        for _ in range(50):
            t += PERIOD
            f.state(t, _arm_q(t))
        assert drv.recover() is None
        t += PERIOD
        f.state(t, _arm_q(t))
        assert drv.latest().q == pytest.approx(tuple(_arm_q(t)), abs=1e-5) and drv.health() is None
    finally:
        f.close()


def test_a_second_sender_with_the_arms_own_values_is_told_by_its_rate_in_bus_time():
    # A duplicate of the arm's frames (a second node mirroring them, a bridged bus): no value
    # tells it apart, twice the frames per ID does, on the bus timestamps: the driver runs on the
    # real clock and reads each 50 ms of bus time at once (a burst), as a stalled thread would.
    channel = f"piper_driver_test_{next(_channels)}"
    bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    drv = PiperDriver(interface="virtual", channel=channel).connect()
    try:
        def send(k0, k1, second: bool):
            for k in range(k0, k1):
                t = 1000.0 + PERIOD * k
                q = _arm_q(100.0 + PERIOD * k, omega=0.5)
                for tt in ((t, t + 0.0021) if second else (t,)):
                    frames, stamps = _cycle(q, tt)
                    frames.append(codec.encode_high_speed(1, 0.0, 0.5, 0.0))
                    stamps.append(tt + 3e-4)
                    for fr, st in zip(frames, stamps):
                        msg = codec.to_message(fr)
                        msg.timestamp = st
                        bus.send(msg)
            sync(drv, bus)

        for k in range(0, 200, 10):  # one arm for 1 s of bus time: nothing
            send(k, k + 10, second=False)
        assert "second sender" not in (drv.health() or "") and drv.rejected["implausible_second_sender"] == 0
        detected = None
        for k in range(200, 280, 10):
            send(k, k + 10, second=True)
            if detected is None and "second sender" in (drv.health() or ""):
                detected = PERIOD * (k + 10 - 200)  # bus time since the duplicate began, at most
        assert detected is not None and detected <= 0.2, (detected, drv.health())
        why = drv.health()
        assert "a second sender on the feedback IDs" in why and "0x2A5" in why and "0x251" in why, why
        assert "frames in 0.20 s of bus time" in why, why
        assert drv.latest() is None
    finally:
        drv.close()
        bus.shutdown()


@pytest.mark.parametrize("bus_timestamps", [True, False], ids=["bus timestamps", "read times only"])
def test_one_arm_read_in_bursts_with_jittered_stamps_and_lost_frames_is_no_second_sender(bus_timestamps):
    # No false positive on a loaded machine: one arm moving at up to 2.9 rad/s (J1), its frames
    # stamped with +-0.5 ms of jitter, 3 % of them lost, and every 97 cycles ten cycles sent 50 ms
    # late, back to back (the simulator's late thread catching up: bunched stamps, a cycle of
    # motion apart); read in bursts of 1 to 40 cycles at once (a receive thread stalled for up
    # to 0.2 s), on a manual clock. Without bus timestamps the read times are all there is.
    # (The jump check, on read times, rejects states in the longer bursts: not this test's subject.)
    rng = np.random.default_rng(3)
    accepted = []
    f = Feeder(on_state=accepted.append, bus_timestamps=bus_timestamps)
    drv = f.drv
    amp = np.array([2.9 / (2 * np.pi), 0.2, -0.2, 0.3, 0.1, 0.3])  # J1 at up to 2.9 rad/s (1 Hz)
    try:
        k, lost, cycles = 0, 0, 3000
        while k < cycles:
            frames, stamps = [], []
            for _ in range(int(rng.integers(1, 41))):
                k += 1
                tc = 1000.0 + PERIOD * k  # when the arm's cycle is due (its values are that time's)
                late = k % 97
                if late < 10:  # sent late, back to back, until on schedule again
                    sent = 1000.0 + PERIOD * (k - late) + 0.050 + 2e-5 * late
                else:
                    sent = tc + float(rng.uniform(-5e-4, 5e-4))
                q = np.array(Q) + amp * np.sin(2 * np.pi * (tc - 1000.0))
                cf, cs = _cycle(q, sent)
                cf += [codec.encode_gripper_feedback(0.03 + 0.01 * np.sin(tc), 0.0, 0),
                       codec.encode_high_speed(1, 0.0, 0.5, 0.0)]
                cs += [sent + 3e-4, sent + 4e-4]
                if rng.random() < 0.03 * len(cf):
                    j = int(rng.integers(0, len(cf)))
                    del cf[j], cs[j]
                    lost += 1
                frames += cf
                stamps += cs
            # read all at once when the burst ends (1 ms after its last frame's bus time)
            f.batch(100.0 + (max(stamps) - 1000.0) + 0.001, frames, stamps)
            assert "second sender" not in (drv.health() or ""), (k, drv.health())
        assert drv.rejected["implausible_second_sender"] == 0 and drv._sender_fault is None
        assert not any(drv._senders._returns.values())  # not even one back-and-forth below the bar
        assert lost > 300 and len(accepted) > cycles // 2, (lost, len(accepted), drv.rejected)
    finally:
        f.close()


def test_a_glitch_frame_now_and_then_is_no_second_sender(feeder):
    # One foreign frame within the bounds (A B A: one return) is the jump check's (its state is
    # rejected, counted); a second sender needs three returns within 0.2 s.
    f, drv = feeder, feeder.drv
    t = 100.0
    for k in range(200):
        t += PERIOD
        q = _arm_q(t)
        if k % 50 == 25:
            q = q + np.array([0.3, 0, 0, 0, 0, 0])
        f.state(t, q)
    assert drv._sender_fault is None and drv.rejected["implausible_second_sender"] == 0
    assert drv.rejected["implausible_jump"] == 4 and drv.health() is None


def test_bad_limits_are_the_cores_config_error_naming_the_argument():
    # Issue 22, item 8: the driver's ValueErrors became the core's ConfigError.
    from actionground_ros.core import ConfigError

    for kwargs, name in ((dict(velocity_limit=[0.0] * 6), "velocity_limit"), (dict(hard_lower=[0.0] * 5), "hard_lower"),
                         (dict(fault_timeout=float("nan")), "fault_timeout")):
        with pytest.raises(ConfigError) as err:
            PiperDriver(interface="virtual", channel="typed_errors", **kwargs)
        assert [i.parameter for i in err.value.issues] == [name]
    drv = PiperDriver(interface="virtual", channel="typed_errors")
    with pytest.raises(ConfigError) as err:
        drv.set_limits([1.0] * 6, [0.0] * 6, [1.0] * 6)
    assert err.value.issues[0].parameter == "limits"
