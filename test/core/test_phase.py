"""Branch A: the phase FSM transition table and each correction rule's formula."""

import numpy as np
import pytest

from actionground_ros.core import Change, CorrectorConfig, Phase
from actionground_ros.core.config import ActionConfig, CorrectionConfig, PhaseConfig
from actionground_ros.core.phase import PhaseCorrection, PhaseDetector

TABLE = 0.75  # table top [m]; z_lift = 0.76 by default
R = 0.06


def detect(d_obj, d_tgt, obj_z, cfg=None, prev=None):
    det = PhaseDetector(cfg or PhaseConfig())
    if prev is not None:
        det.phase = prev
    return det.detect(d_obj, d_tgt, obj_z, TABLE)


# Paper Eq. (phase-detect), checked in order, one row per region and boundary.
@pytest.mark.parametrize("d_obj, d_tgt, obj_z, expected", [
    (0.20, 0.30, TABLE, Phase.APPROACH),           # far from the object
    (R, 0.30, TABLE, Phase.APPROACH),              # d_obj == 6 cm is still approach (>=)
    (R - 1e-9, 0.30, TABLE, Phase.GRASP),          # just inside
    (0.01, 0.30, TABLE + 0.0099, Phase.GRASP),     # below z_lift
    (0.01, 0.30, TABLE + 0.01, Phase.TRANSPORT),   # z == z_lift counts as lifted (>=)
    (0.01, R, TABLE + 0.05, Phase.TRANSPORT),      # d_tgt == 6 cm is still transport
    (0.01, R - 1e-9, TABLE + 0.05, Phase.PLACE),
    (0.01, 0.0, TABLE + 0.05, Phase.PLACE),
    (0.20, 0.0, TABLE + 0.05, Phase.APPROACH),     # lifted but hand far away: approach wins (order)
])
def test_transition_table(d_obj, d_tgt, obj_z, expected):
    assert detect(d_obj, d_tgt, obj_z) == expected


def test_faithful_detector_is_memoryless():
    det = PhaseDetector(PhaseConfig())
    assert det.detect(0.01, 0.01, TABLE + 0.05, TABLE) == Phase.PLACE
    # The same geometry after any history gives the same phase.
    assert det.detect(0.20, 0.30, TABLE, TABLE) == Phase.APPROACH
    assert det.detect(0.01, 0.30, TABLE, TABLE) == Phase.GRASP


def test_elevated_object_is_misread_by_the_table_reference_and_fixed_by_object_rest():
    # Paper T4/T9: the object rests 5 cm above the table top; reaching it is read as transport.
    z_rest = TABLE + 0.05
    assert detect(0.01, 0.30, z_rest) == Phase.TRANSPORT
    det = PhaseDetector(PhaseConfig(lift_reference="object_rest"))
    assert det.detect(0.30, 0.30, z_rest, TABLE) == Phase.APPROACH  # records the resting height
    assert det.detect(0.01, 0.30, z_rest, TABLE) == Phase.GRASP
    assert det.detect(0.01, 0.30, z_rest + 0.02, TABLE) == Phase.TRANSPORT
    det.reset()
    assert det.object_rest_z is None


def test_hysteresis_delays_leaving_and_entering():
    cfg = PhaseConfig(hysteresis=0.01)
    # Entering grasp needs d_obj < 6 - 1 cm.
    assert detect(0.055, 0.3, TABLE, cfg, prev=Phase.APPROACH) == Phase.APPROACH
    assert detect(0.045, 0.3, TABLE, cfg, prev=Phase.APPROACH) == Phase.GRASP
    # Leaving grasp needs d_obj >= 6 + 1 cm.
    assert detect(0.065, 0.3, TABLE, cfg, prev=Phase.GRASP) == Phase.GRASP
    assert detect(0.075, 0.3, TABLE, cfg, prev=Phase.GRASP) == Phase.APPROACH
    # Leaving place needs d_tgt >= 7 cm.
    assert detect(0.01, 0.065, TABLE + 0.05, cfg, prev=Phase.PLACE) == Phase.PLACE
    assert detect(0.01, 0.075, TABLE + 0.05, cfg, prev=Phase.PLACE) == Phase.TRANSPORT


def test_phase_memory_only_advances_unless_the_object_drops():
    cfg = PhaseConfig(phase_memory=True)
    assert detect(0.30, 0.30, TABLE, cfg, prev=Phase.GRASP) == Phase.GRASP  # no regression to approach
    assert detect(0.01, 0.30, TABLE + 0.05, cfg, prev=Phase.PLACE) == Phase.PLACE
    # The object fell: back to what the geometry says.
    assert detect(0.01, 0.30, TABLE, cfg, prev=Phase.TRANSPORT) == Phase.GRASP
    assert detect(0.30, 0.30, TABLE, cfg, prev=Phase.PLACE) == Phase.APPROACH


# -- corrections -----------------------------------------------------------------

ACTION = ActionConfig()  # position_scale 0.05 m/unit, gripper -1 open / +1 closed
EE = np.array([0.40, 0.00, 0.80])
OBJ = np.array([0.42, 0.01, 0.75])


def correction(**kw):
    return PhaseCorrection(CorrectionConfig(**kw), ACTION)


def raw(*pos, g=1.0):
    a = np.zeros(7)
    a[:len(pos)] = pos
    a[3:6] = (0.1, -0.2, 0.3)
    a[6] = g
    return a


def test_approach_veto_opens_a_closing_gripper_only():
    c = correction()
    a, ch = c.apply(Phase.APPROACH, raw(0.1, 0.2, 0.3, g=0.8), EE, OBJ, 0.2, 0.3)
    assert a[6] == ACTION.gripper_open and ch & Change.GRIPPER_VETO
    np.testing.assert_array_equal(a[:6], raw(0.1, 0.2, 0.3)[:6])
    a, ch = c.apply(Phase.APPROACH, raw(0.1, g=-1.0), EE, OBJ, 0.2, 0.3)
    assert a[6] == -1.0 and ch == 0


def test_approach_veto_literal_zero_variant():
    c = correction(approach_veto="zero")
    a, ch = c.apply(Phase.APPROACH, raw(g=-1.0), EE, OBJ, 0.2, 0.3)
    assert a[6] == 0.0 and ch & Change.GRIPPER_VETO


def test_approach_veto_follows_an_inverted_gripper_convention():
    inverted = ActionConfig(gripper_open=1.0, gripper_closed=0.0)
    c = PhaseCorrection(CorrectionConfig(), inverted)
    a, _ = c.apply(Phase.APPROACH, raw(g=0.2), EE, OBJ, 0.2, 0.3)
    assert a[6] == 1.0


def test_grasp_guidance_formula_in_policy_units():
    c = correction(grasp_waypoint_offset=(0.0, 0.0, 0.02))
    a_raw = raw(0.3, -0.2, 0.1, g=0.5)
    a, ch = c.apply(Phase.GRASP, a_raw, EE, OBJ, 0.02, 0.3)
    p_star = OBJ + (0.0, 0.0, 0.02)
    expected = 0.5 * (p_star - EE) / ACTION.position_scale + 0.5 * a_raw[:3]
    np.testing.assert_allclose(a[:3], expected, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(a[3:], a_raw[3:])  # rotation and gripper untouched
    assert ch & Change.GRASP_GUIDANCE


def test_transport_ema_with_lift_bias_and_reset_on_leaving():
    c = correction()
    bias = np.array([0.0, 0.0, 0.02 / ACTION.position_scale])
    a1_raw, a2_raw = raw(0.2, 0.0, 0.1), raw(-0.4, 0.6, 0.0)
    a1, ch = c.apply(Phase.TRANSPORT, a1_raw, EE, OBJ, 0.0, 0.3)
    np.testing.assert_allclose(a1[:3], a1_raw[:3] + bias)  # EMA starts at the first input
    # ... so on that step the EMA changed nothing and is not flagged (issue 20, item 5)
    assert ch == Change.LIFT_BIAS
    a2, ch = c.apply(Phase.TRANSPORT, a2_raw, EE, OBJ, 0.0, 0.3)
    assert ch == Change.LIFT_BIAS | Change.TRANSPORT_EMA
    np.testing.assert_allclose(a2[:3], 0.92 * a1[:3] + 0.08 * (a2_raw[:3] + bias), atol=1e-15)
    np.testing.assert_array_equal(a2[3:], a2_raw[3:])
    c.apply(Phase.PLACE, a2_raw, EE, OBJ, 0.0, 0.01)  # leaving transport clears the EMA
    a3, _ = c.apply(Phase.TRANSPORT, a2_raw, EE, OBJ, 0.0, 0.3)
    np.testing.assert_allclose(a3[:3], a2_raw[:3] + bias)


def test_place_deceleration_ramp():
    c = correction(place_d_thresh=0.06)
    a_raw = raw(0.5, -0.5, -0.25)
    a, ch = c.apply(Phase.PLACE, a_raw, EE, OBJ, 0.0, 0.015)
    np.testing.assert_allclose(a[:3], 0.25 * a_raw[:3])
    np.testing.assert_array_equal(a[3:], a_raw[3:])
    assert ch & Change.PLACE_DECEL
    a, ch = c.apply(Phase.PLACE, a_raw, EE, OBJ, 0.0, 0.09)  # min(1, d/d_thresh) = 1
    np.testing.assert_array_equal(a, a_raw)
    assert ch == 0


def test_corrections_never_modify_the_raw_action():
    c = correction()
    a_raw = raw(0.1, 0.2, 0.3, g=0.9)
    before = a_raw.copy()
    for phase in Phase:
        c.apply(phase, a_raw, EE, OBJ, 0.01, 0.01)
    np.testing.assert_array_equal(a_raw, before)


def test_phase_config_reaches_the_corrector():
    cfg = CorrectorConfig.from_dict({"phase.grasp_radius": 0.1})
    assert PhaseDetector(cfg.phase).detect(0.08, 0.3, TABLE, TABLE) == Phase.GRASP


# ------------------------------------------------------------ lift_reference: grasp
GRIP = (0.0, 0.035)  # (closed, open) finger position [m], the Piper's


def grasp_detector(**kw):
    return PhaseDetector(PhaseConfig(lift_reference="grasp", **kw), GRIP)


@pytest.mark.parametrize("rest_z", [0.0175, 0.0575, 0.0275, 0.003, 0.2])
def test_grasp_reference_a_resting_object_never_reads_as_lifted(rest_z):
    det = grasp_detector()
    # Open, then closing (fingers moving), then stalled on the object: grasp throughout.
    assert det.detect(0.01, 0.3, rest_z, TABLE, False, 0.035, 0.3) == Phase.GRASP
    for opening in (0.035, 0.030, 0.025, 0.020, 0.0175, 0.0175, 0.0175):
        assert det.detect(0.01, 0.3, rest_z, TABLE, True, opening, 0.3) == Phase.GRASP
    # Lifted 1 cm above where the gripper closed: transport; then place near the target.
    assert det.detect(0.0, 0.3, rest_z + 0.011, TABLE, True, 0.0175, 0.3) == Phase.TRANSPORT
    # Lowered below its start height while held (a cube from a box onto a lower plate).
    assert det.detect(0.0, 0.01, rest_z - 0.04, TABLE, True, 0.018, 0.01) == Phase.PLACE
    # Released (command open) at the target, and retreating: place, never grasp.
    for opening in (0.018, 0.025, 0.035, 0.035):
        assert det.detect(0.0, 0.01, rest_z - 0.04, TABLE, False, opening, 0.01) == Phase.PLACE
    assert det.detect(0.01, 0.05, rest_z - 0.04, TABLE, False, 0.035, 0.07) == Phase.PLACE  # hand near target


def test_grasp_reference_fingers_that_close_fully_hold_nothing():
    det = grasp_detector()
    det.detect(0.01, 0.3, 0.0175, TABLE, False, 0.035, 0.3)
    for opening in (0.03, 0.02, 0.01, 0.001, 0.0, 0.0):  # premature close: nothing between the fingers
        assert det.detect(0.01, 0.3, 0.0175, TABLE, True, opening, 0.3) == Phase.GRASP
    assert not det.carrying
    assert det.detect(0.0, 0.3, 0.05, TABLE, True, 0.0, 0.3) == Phase.GRASP  # object pushed up, not held
    assert det.detect(0.2, 0.3, 0.0175, TABLE, True, 0.0, 0.3) == Phase.APPROACH


def test_grasp_reference_without_a_measured_opening_the_command_decides():
    det = PhaseDetector(PhaseConfig(lift_reference="grasp"))  # no gripper range
    assert det.detect(0.01, 0.3, 0.0575, TABLE, False, None, 0.3) == Phase.GRASP
    assert det.detect(0.01, 0.3, 0.0575, TABLE, True, None, 0.3) == Phase.GRASP
    assert det.detect(0.0, 0.3, 0.07, TABLE, True, None, 0.3) == Phase.TRANSPORT
    # A hold that slips away mid-transport (fingers close fully) is no longer lifted.
    det2 = grasp_detector()
    for opening in (0.035, 0.02, 0.0175, 0.0175):
        det2.detect(0.01, 0.3, 0.0175, TABLE, True, opening, 0.3)
    assert det2.detect(0.0, 0.3, 0.05, TABLE, True, 0.0175, 0.3) == Phase.TRANSPORT
    assert det2.detect(0.1, 0.3, 0.0175, TABLE, True, 0.0, 0.3) == Phase.APPROACH


def test_table_reference_is_the_papers_literal_rule():
    # Kept as the default: the resting cube's centre 17.5 mm above the table reads as lifted.
    det = PhaseDetector(PhaseConfig())
    assert det.detect(0.01, 0.3, TABLE + 0.0175, TABLE) == Phase.TRANSPORT
