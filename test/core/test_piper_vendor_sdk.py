"""AgileX's own piper_sdk as the client of the simulated Piper (issue 13).

The vendor's SDK (0.6.2, a test dependency) drives :class:`SimulatedPiper` on a python-can
virtual bus through its public API only (``C_PiperInterface_V2(channel, judge_flag=False,
can_auto_init=False)``, ``CreateCanBus(channel, bustype="virtual", judge_flag=False)``,
``ConnectPort()``), in the order of the vendor's demos (``piper_sdk/demo/V2``): connect, read
status and joints, firmware version, enable until confirmed, MOVE J, joint targets at 200 Hz,
gripper, e-stop 0x01 and reset 0x02, disable, the set-instruction response. Every answer is
checked against the protocol (``actionground_ros/piper/protocol.py``) as the SDK decodes it, so the
simulator cannot drift from what the real SDK expects.

Time: the simulator runs by hand (``start(thread=False)``, one ``step()`` = 5 ms of simulated
time), so "200 Hz" and "within 30 ms" are exact in simulated time. After each step the test
waits until the SDK's receive thread has handled every frame the simulator sent (the SDK's
receive callback is wrapped to count them): an event, not a sleep.

The SDK's receive bus also sees its own commands: piper_sdk 0.6.2's ``C_STD_CAN``
(``can_encapsulation_v0_4_0``) opens separate receive and send buses, and python-can's virtual
bus delivers a frame to every other bus on the channel. So its master-arm getters
(``GetArmModeCtrl``, ``GetArmJointCtrl``) show the commands it sent itself, which on a real
bus in slave mode only a master arm would; the frames from the arm are told apart by ID (and
0x4AF by its data: the query is {0x01, 0, ...}, the answer text).
"""

from __future__ import annotations

import collections
import math
import threading
import uuid

import numpy as np
import pytest

can = pytest.importorskip("can")
sdk = pytest.importorskip("piper_sdk")

from actionground_ros.core.descriptions.piper import FIRMWARE_JOINT_LIMITS_DEG, JOINT_NAMES_ARM  # noqa: E402
from actionground_ros.piper import protocol as P  # noqa: E402
from actionground_ros.piper.sim import SIM_FEEDBACK_IDS, SimulatedPiper  # noqa: E402
from waiting import wait_until  # noqa: E402

pytestmark = pytest.mark.slow  # one of the longest tests (-m "not slow" skips it)

Q0 = (0.0, 1.3, -0.9, 0.0, 1.0, 0.0)
DT = 1.0 / 200.0
FACTOR = 57295.7795  # the vendor demos' rad -> 0.001 deg (1000 * 180 / 3.1415926)
MDEG = math.pi / 180_000.0  # one 0.001 deg step [rad]
#: What the arm sends: periodic feedback and the answers to queries and set instructions.
ARM_IDS = frozenset(SIM_FEEDBACK_IDS) | {P.LIMITS_ANGLE_SPEED_FB, P.LIMITS_ACC_FB, P.SET_INSTRUCTION_RESPONSE,
                                         P.FIRMWARE_VERSION}
FIRMWARE_QUERY = bytes([0x01]) + bytes(7)  # SearchPiperFirmwareVersion's 0x4AF


def from_arm(msg) -> bool:
    return msg.arbitration_id in ARM_IDS and not (msg.arbitration_id == P.FIRMWARE_VERSION
                                                  and bytes(msg.data) == FIRMWARE_QUERY)


class VendorRig:
    """A stepped SimulatedPiper and piper_sdk's ``C_PiperInterface_V2`` on one virtual channel."""

    def __init__(self, **sim_kw) -> None:
        from piper_sdk import C_PiperInterface_V2

        self.channel = f"vendor-sdk-{uuid.uuid4().hex[:12]}"  # the SDK keeps one instance per channel name
        self.sim = SimulatedPiper(channel=self.channel, **sim_kw).start(thread=False)
        self.piper = C_PiperInterface_V2(self.channel, judge_flag=False, can_auto_init=False)
        self.piper.CreateCanBus(self.channel, bustype="virtual", judge_flag=False)
        self._lock = threading.Lock()
        self.frames: list = []  # every frame the SDK's receive thread handled, in order
        self.own: list = []  # ... of them, the SDK's own commands
        bus = self.piper.GetCanBus()
        parse = bus.callback_function

        def handled(msg):
            parse(msg)  # the SDK's own parser first: once counted, its getters show the frame
            with self._lock:
                (self.frames if from_arm(msg) else self.own).append(msg)

        bus.callback_function = handled
        self.piper.ConnectPort()  # starts the SDK's threads and sends its init queries (0x472, 0x4AF)

    def cycle(self, n: int = 1) -> list:
        """Run ``n`` simulator cycles, each followed by the SDK taking all it sent; those frames."""
        start = len(self.frames)
        for _ in range(n):
            self.sim.step()
            sent = sum(self.sim.state().sent.values())
            assert wait_until(lambda: len(self.frames) >= sent, 5.0), \
                f"the SDK handled {len(self.frames)} of {sent} frames the simulator sent"
        with self._lock:
            return self.frames[start:]

    def status(self):
        return self.piper.GetArmStatus().arm_status

    def joints_rad(self) -> np.ndarray:
        js = self.piper.GetArmJointMsgs().joint_state
        return np.array([getattr(js, f"joint_{i}") for i in range(1, 7)]) * MDEG

    def close(self) -> None:
        self.piper.DisconnectPort()
        # DisconnectPort (piper_sdk 0.x) leaves its CanMonitor thread (a 50 ms poll) and the FPS
        # counter's thread running for the rest of the suite (the monitor's join is commented
        # out upstream): stopped here through the SDK's own events, so later timing tests do not
        # share the interpreter with them.
        monitor = getattr(self.piper, "_C_PiperInterface_V2__can_monitor_stop_event", None)
        fps = getattr(self.piper, "_C_PiperInterface_V2__fps_counter", None)
        if monitor is not None:
            monitor.set()
        if fps is not None:
            fps.stop()
        self.sim.stop()


@pytest.fixture
def vendor():
    rigs = []

    def make(**kw) -> VendorRig:
        r = VendorRig(**kw)
        rigs.append(r)
        return r

    yield make
    for r in rigs:
        r.close()


def _assert_nothing_refused(r: VendorRig) -> None:
    st = r.sim.state()
    assert not st.rejected and not st.ignored, (dict(st.rejected), dict(st.ignore_reasons))


def test_the_vendor_demo_sequence_runs_against_the_simulated_piper(vendor):
    r = vendor(firmware_version="S-V1.6-3")
    p = r.piper

    # --- connect (ConnectPort -> PiperInit: 0x472 x 12 and 0x4AF, before the first cycle) -----
    assert p.GetPiperFirmwareVersion() == -0x4AF  # nothing answered yet
    assert p.GetRespInstruction().instruction_response.instruction_index == -1
    first = r.cycle(1)
    st = r.sim.state()
    assert st.received[P.QUERY_LIMITS] == 12 and st.received[P.FIRMWARE_VERSION] == 1
    _assert_nothing_refused(r)
    # piper_read_firmware.py reads it 30 ms after ConnectPort: it is there after one 5 ms cycle
    assert p.GetPiperFirmwareVersion() == "S-V1.6-3"
    ids = collections.Counter(m.arbitration_id for m in first)
    assert ids[P.LIMITS_ANGLE_SPEED_FB] == 6 and ids[P.LIMITS_ACC_FB] == 6
    # Frames as the reference says: standard 11-bit IDs, DLC 8, data frames.
    assert all(not m.is_extended_id and not m.is_remote_frame and not m.is_error_frame and m.dlc == 8
               and len(m.data) == 8 for m in first)

    # --- the limits the arm reports: the firmware's table (0.1 deg, 0.001 rad/s, 0.01 rad/s^2) ---
    for motor, j in enumerate(JOINT_NAMES_ARM, start=1):
        p.SearchMotorMaxAngleSpdAccLimit(motor, 0x01)
        p.SearchMotorMaxAngleSpdAccLimit(motor, 0x02)
        r.cycle(1)
        lim = p.GetCurrentMotorAngleLimitMaxVel().current_motor_angle_limit_max_vel
        acc = p.GetCurrentMotorMaxAccLimit().current_motor_max_acc_limit
        lo, hi = FIRMWARE_JOINT_LIMITS_DEG[j]
        assert (lim.motor_num, lim.max_angle_limit, lim.min_angle_limit, lim.max_joint_spd) == \
            (motor, round(hi * 10), round(lo * 10), 3000), j
        assert (acc.joint_motor_num, acc.max_joint_acc) == (motor, 500), j
    assert (FIRMWARE_JOINT_LIMITS_DEG["joint1"], FIRMWARE_JOINT_LIMITS_DEG["joint3"]) == ((-150.0, 150.0), (-170.0, 0.0))

    # --- read status and joints (piper_read_status.py, piper_read_joint_state.py) --------------
    s = r.status()
    assert (s.ctrl_mode, s.arm_status, s.mode_feed, s.motion_status, s.err_code) == (0x00, 0x00, 0x00, 0x00, 0)
    np.testing.assert_allclose(r.joints_rad(), Q0, atol=MDEG)
    assert p.GetArmEnableStatus() == [False] * 6

    # --- feedback IDs and rates: 200 Hz group every cycle, 0x261-0x266 every 5th (40 Hz) -----
    counts = collections.Counter(m.arbitration_id for m in r.cycle(200))  # 1 s of simulated time
    assert set(counts) == set(SIM_FEEDBACK_IDS)
    assert {i: counts[i] for i in P.FEEDBACK_200HZ_IDS} == {i: 200 for i in P.FEEDBACK_200HZ_IDS}
    assert {i: counts[i] for i in P.LOW_SPEED_FB} == {i: 40 for i in P.LOW_SPEED_FB}

    # --- enable until confirmed (piper_ctrl_enable.py: EnablePiper() in a loop) ---------------
    tries = 0
    while not p.EnablePiper():
        tries += 1
        assert tries <= 40, "not enabled within 0.2 s of simulated time"
        r.cycle(1)
    assert tries >= 2  # confirmed by the low-speed enabled bits, after the enable delay
    assert p.GetArmEnableStatus() == [True] * 6
    # piper_read_resp_instruction.py: the 0x476 answer to 0x471 carries 0x71
    resp = p.GetRespInstruction().instruction_response
    assert (resp.instruction_index, resp.is_set_zero_successfully) == (0x71, 0x00)
    p.ClearRespSetInstruction()
    assert p.GetRespInstruction().instruction_response.instruction_index == -1

    # --- MOVE J (ModeCtrl: CAN control, MOVE J, speed 100 %) -----------------------------------
    p.ModeCtrl(0x01, 0x01, 100, 0x00)
    r.cycle(1)
    s = r.status()
    assert (s.ctrl_mode, s.mode_feed, s.arm_status) == (0x01, 0x01, 0x00)
    mode = p.GetArmModeCtrl().mode_ctrl  # its own 0x151, seen on its receive bus (the module docstring)
    assert (mode.ctrl_mode, mode.move_mode, mode.move_spd_rate_ctrl) == (0x01, 0x01, 100)

    # --- gripper (piper_ctrl_gripper.py: clear error, enable, then 50 mm) ---------------------
    p.GripperCtrl(0, 1000, 0x02, 0)
    p.GripperCtrl(0, 1000, 0x01, 0)
    r.cycle(1)
    for _ in range(100):
        p.GripperCtrl(50_000, 1000, 0x01, 0)  # 0.05 m in 0.001 mm
        r.cycle(1)
    g = p.GetArmGripperMsgs().gripper_state
    assert g.grippers_angle == 50_000 and g.foc_status.driver_enable_status

    # --- joint targets at 200 Hz (piper_ctrl_joint.py: 0x151 + JointCtrl + GripperCtrl a cycle) --
    position = [0.2, 0.2, -0.2, 0.3, -0.2, 0.5, 0.08]
    target = [round(v * FACTOR) for v in position[:6]]
    prev = r.joints_rad()
    for _ in range(300):  # 1.5 s of simulated time
        p.MotionCtrl_2(0x01, 0x01, 100, 0x00)
        p.JointCtrl(*target)
        p.GripperCtrl(abs(round(position[6] * 1000 * 1000)), 1000, 0x01, 0)  # 80 mm: beyond the 70 mm stroke
        r.cycle(1)
        q = r.joints_rad()
        assert np.all(np.abs(q - prev) <= 3.0 * DT + 2 * MDEG)  # never faster than 3 rad/s
        hs = p.GetArmHighSpdInfoMsgs()
        assert max(abs(getattr(hs, f"motor_{i}").motor_speed) for i in range(1, 7)) <= 3000  # 0.001 rad/s
        prev = q
        assert r.status().arm_status == 0x00
    s = r.status()
    assert (s.arm_status, s.motion_status, s.err_code) == (0x00, 0x00, 0)  # reached, no error
    np.testing.assert_allclose(r.joints_rad(), np.array(target) * MDEG, atol=MDEG)
    assert p.GetArmGripperMsgs().gripper_state.grippers_angle == 70_000  # the vendor's 0.08 m, at the stroke's end
    _assert_nothing_refused(r)

    # --- a target beyond the firmware limit: 0x04 and err_code bit 8 (J1), clamped to 150 deg ----
    p.JointCtrl(round(140.0 * 1000), *target[1:])  # 140 deg: within J1's +-150 (it stopped at 124.2 before)
    r.cycle(300)
    assert r.joints_rad()[0] == pytest.approx(math.radians(140.0), abs=MDEG) and r.status().arm_status == 0x00
    p.JointCtrl(round(170.0 * 1000), *target[1:])
    r.cycle(1)
    s = r.status()
    assert s.arm_status == 0x04 and s.err_code == 1 << 8 and s.err_status.joint_1_angle_limit
    r.cycle(100)
    assert r.joints_rad()[0] == pytest.approx(math.radians(150.0), abs=MDEG)
    p.JointCtrl(*target)
    r.cycle(1)
    s = r.status()
    assert (s.arm_status, s.err_code, s.err_status.joint_1_angle_limit) == (0x00, 0, False)

    # --- e-stop 0x01 (piper_ctrl_stop.py), then reset 0x02 (piper_ctrl_reset.py) --------------
    p.MotionCtrl_1(0x01, 0, 0)
    r.cycle(1)
    assert r.status().arm_status == 0x01
    held = r.joints_rad()
    p.JointCtrl(*[round(v * FACTOR) for v in Q0])
    r.cycle(20)
    assert r.sim.state().ignore_reasons["arm_status"] == 3  # the three joint frames: no motion
    assert np.abs(r.joints_rad() - held).max() < 0.05  # decelerated to rest, then a slow damped sag
    p.MotionCtrl_1(0x02, 0, 0)
    r.cycle(5)
    s = r.status()
    assert (s.arm_status, s.ctrl_mode, s.err_code) == (0x00, 0x00, 0)  # errors cleared, back to standby ...
    assert p.GetArmEnableStatus() == [False] * 6  # ... and the power dropped (the reference: it falls)

    # --- enable again, then disable until confirmed (piper_ctrl_disable.py) -------------------
    while not p.EnablePiper():
        r.cycle(1)
    p.ClearRespSetInstruction()
    tries = 0
    while p.DisablePiper():
        tries += 1
        assert tries <= 40, "not disabled within 0.2 s of simulated time"
        r.cycle(1)
    assert p.GetArmEnableStatus() == [False] * 6
    assert p.GetRespInstruction().instruction_response.instruction_index == 0x71  # 0x471 again
    st = r.sim.state()
    assert set(st.ignore_reasons) == {"arm_status"} and not st.rejected  # only the e-stopped targets
