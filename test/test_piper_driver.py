"""PiperDriver on python-can's virtual bus: fault cases 38-48 of fault_cases.md at the driver level.

A small scripted 'arm' on the same virtual channel sends feedback frames made
with the codec, so each test controls exactly what the driver receives.
"""

import itertools
import threading
import time

import can
import pytest

from actionground_ros.piper import codec
from actionground_ros.piper import protocol as P
from actionground_ros.piper.driver import (CAN_ERR_BUSOFF, PiperConnectionError, PiperDriver, PiperFault,
                                           check_socketcan)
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
        self.ctrl_mode = P.CtrlMode.CAN
        self.sending = True
        self.torn = False
        self.received: list[can.Message] = []
        self._stop = threading.Event()
        self._enable_at = None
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
                if self.torn:
                    time.sleep(0.012)  # J5/J6 from a later cycle than J1-J4
                self._send(f56)
                self._send(codec.encode_arm_status(self.ctrl_mode, self.status))
                for m in range(1, 7):
                    self._send(codec.encode_high_speed(m, 0.0, 0.5, 0.0))
                    if k % 5 == 0:
                        bits = int(P.DriverStatus.ENABLED) if self.enabled else 0
                        self._send(codec.encode_low_speed(m, 24.0, 30.0, 30.0, bits, 0.0))
            k += 1
            time.sleep(0.005)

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


def test_feedback_assembled_per_cycle(rig):
    arm, drv = rig
    assert wait(lambda: drv.latest() is not None)
    s = drv.latest()
    assert s.q == pytest.approx(Q, abs=1e-5) and s.skew <= drv.feedback_window
    assert wait(lambda: drv.latest().effort is not None)
    assert drv.latest().effort == pytest.approx([0.5 * 1.18125] * 3 + [0.5 * 0.95844] * 3)
    assert drv.health() is None


def test_case_21_torn_feedback_gives_no_state(rig):
    arm, drv = rig
    assert wait(lambda: drv.latest() is not None)
    arm.torn = True
    assert wait(lambda: drv.torn >= 5)
    assert wait(lambda: drv.latest() is None, 1.0)  # no fresh consistent state from torn cycles
    assert "lost" in drv.health()


def test_case_43_truncated_rtr_and_error_frames_never_update_the_state(rig):
    arm, drv = rig
    assert wait(lambda: drv.latest() is not None)
    arm.sending = False
    time.sleep(0.05)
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


def test_case_40_bus_off_detected_fast_on_the_wall_clock(rig):
    # End to end on real threads; the bound is loose because CI shares two cores.
    arm, drv = rig
    assert wait(lambda: drv.latest() is not None)
    t0 = time.monotonic()
    arm.bus.send(can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, data=bytes(8)))
    assert wait(lambda: drv.health() is not None and "bus-off" in drv.health(), 1.0)
    assert time.monotonic() - t0 < 0.5


def test_case_41_feedback_loss_is_a_fault_exactly_after_fault_timeout(clocked_rig):
    arm, drv, clock = clocked_rig
    assert wait(lambda: drv.latest() is not None)
    arm.sending = False
    time.sleep(0.03)  # frames already on the bus are taken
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
    arm, drv = rig
    assert wait(lambda: drv.latest() is not None)
    arm.sending = False
    t0 = time.monotonic()
    assert wait(lambda: drv.health() is not None, 1.0)
    assert drv.fault_timeout - 0.01 < time.monotonic() - t0 < drv.fault_timeout + 0.5
    assert "lost" in drv.health() and drv.latest() is None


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
    drv = PiperDriver(bus=bus, fault_timeout=0.05).connect()
    try:
        assert drv.send_command(Q) is False and drv.tx_failures == 1
        time.sleep(0.06)
        assert drv.send_command(Q) is False
        drv._state = type("S", (), {"stamp": time.monotonic()})()  # fresh feedback: only tx is failing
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
    time.sleep(0.03)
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
