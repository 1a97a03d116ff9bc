"""Coverage-guided fuzzing of the Piper CAN codec and msg_adapters with atheris (by hand, not CI).

The same oracles as the property tests (``test/core/test_fuzz_codec.py``, ``test/adapters/test_fuzz_adapters.py``),
driven by libFuzzer's coverage feedback instead of hypothesis' strategies: the fuzzer's bytes
become an arbitration ID, flags, a DLC field and a payload (``codec``), encoder arguments
(``encoders``), or a Float64MultiArray / JointState / JointTrajectory (``adapters``). Only the
codec and msg_adapters are instrumented.

    .venv/bin/pip install atheris          # 3.x has a wheel for CPython 3.12; not a project dependency
    .venv/bin/python benchmarks/fuzz_atheris.py codec -max_total_time=300
    .venv/bin/python benchmarks/fuzz_atheris.py encoders -atheris_runs=200000
    .venv/bin/python benchmarks/fuzz_atheris.py adapters -max_total_time=300 corpus_dir/

Everything after the target name goes to libFuzzer (``-help=1`` lists the options; a directory
is a corpus it reads and grows; a file path replays that input). An input that breaks an
oracle stops the run and is written to ``crash-<sha1>``; replay it with the file as argument,
and put the decoded case into the regression corpus as an ``@example`` on the property.
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path[:0] = [ROOT] + [os.path.join(ROOT, "test", d) for d in ("support", "core", "adapters")]

import atheris  # noqa: E402

with atheris.instrument_imports(include=["actionground_ros.piper", "msg_adapters"]):
    from actionground_ros.piper import codec as C  # noqa: E402
    from actionground_ros.piper import protocol as P  # noqa: E402
    import msg_adapters as A  # noqa: E402

from builtin_interfaces.msg import Duration, Time  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: E402

import test_fuzz_adapters as TA  # noqa: E402  (the oracles)
import test_fuzz_codec as TC  # noqa: E402

TC.event = TA.event = lambda *a, **k: None  # hypothesis' event() only works inside a @given test

IDS = sorted(C.DECODABLE_IDS) + TC.UNDECODED


def _id(fdp) -> int:
    k = fdp.ConsumeIntInRange(0, 3)
    if k < 2:
        return IDS[fdp.ConsumeIntInRange(0, len(IDS) - 1)]
    return fdp.ConsumeIntInRange(0, P.MAX_STANDARD_ID) if k == 2 else fdp.ConsumeIntInRange(-(1 << 31), 1 << 32)


def fuzz_codec(data: bytes) -> None:
    fdp = atheris.FuzzedDataProvider(data)
    can_id = _id(fdp)
    flags = {f for f in ("extended", "remote", "error", "fd") if fdp.ConsumeIntInRange(0, 7) == 0}
    dlc = fdp.ConsumeIntInRange(-1, 16) if fdp.ConsumeBool() else None
    payload = fdp.ConsumeBytes(fdp.ConsumeIntInRange(0, 12))
    d, reason = TC.reason_of(C.decode_frame, can_id, payload, is_remote="remote" in flags,
                             is_error="error" in flags, is_extended="extended" in flags)
    assert reason == TC.expected_decode_reason(can_id, payload, "remote" in flags, "error" in flags,
                                               "extended" in flags), (reason, can_id, payload, flags)
    if reason is None:
        TC.check_decoded(can_id, payload, d)
    msg = TC.build_message(can_id, payload, dlc, "extended" in flags, "remote" in flags, "error" in flags,
                           "fd" in flags)
    d, reason = TC.reason_of(C.decode_message, msg)
    assert reason == TC.expected_decode_reason(can_id, bytes(msg.data), "remote" in flags, "error" in flags,
                                               "extended" in flags, "fd" in flags, msg.dlc), (reason, msg)
    if reason is None:
        TC.check_decoded(can_id, bytes(msg.data), d)


def _value(fdp):
    k = fdp.ConsumeIntInRange(0, 5)
    if k == 0:
        return fdp.ConsumeInt(fdp.ConsumeIntInRange(1, 160))  # up to 2**1280: beyond the doubles
    if k == 1:
        return fdp.ConsumeFloat()  # NaN, inf, subnormals, anything
    if k == 2:
        return fdp.ConsumeIntInRange(-300, 70_000)
    return fdp.ConsumeFloatInRange(-40_000.0, 40_000.0) if k == 3 else fdp.ConsumeFloatInRange(-2.0, 2.0)


def fuzz_encoders(data: bytes) -> None:
    fdp = atheris.FuzzedDataProvider(data)
    encoders = sorted(TC.GOOD_ARGS, key=lambda f: f.__name__)
    fn = encoders[fdp.ConsumeIntInRange(0, len(encoders) - 1)]
    args = [([_value(fdp) for _ in a] if isinstance(a, list) else _value(fdp)) if fdp.ConsumeBool() else a
            for a in TC.GOOD_ARGS[fn]]
    TC.test_any_encoder_argument_gives_frames_or_codec_error.hypothesis.inner_test((fn, args))
    name = sorted(TC.SCALED)[fdp.ConsumeIntInRange(0, len(TC.SCALED) - 1)]
    TC.test_scaled_field_round_trip_or_range_error.hypothesis.inner_test((name, _value(fdp)))
    name = sorted(TC.CLAMPED)[fdp.ConsumeIntInRange(0, len(TC.CLAMPED) - 1)]
    TC.test_clamped_field.hypothesis.inner_test((name, _value(fdp)))


def _floats(fdp, n: int) -> list:
    return [fdp.ConsumeFloat() if fdp.ConsumeIntInRange(0, 9) == 0 else fdp.ConsumeFloatInRange(-5.0, 5.0)
            for _ in range(n)]


def fuzz_adapters(data: bytes) -> None:
    fdp = atheris.FuzzedDataProvider(data)
    u32 = (lambda: fdp.ConsumeIntInRange(0, 20) if fdp.ConsumeBool() else fdp.ConsumeIntInRange(0, 2 ** 32 - 1))
    dims = [(u32(), u32()) for _ in range(fdp.ConsumeIntInRange(0, 3))]
    if fdp.ConsumeBool() and dims:  # often a row-major [H, 7], so that the data checks are reached
        h = fdp.ConsumeIntInRange(1, 6)
        dims = [(h, 7 * h), (7, 7)] + dims[2:]
    off = fdp.ConsumeIntInRange(0, 3) if fdp.ConsumeBool() else u32()
    values = _floats(fdp, fdp.ConsumeIntInRange(0, 50))
    TA.test_action_array.hypothesis.inner_test((values, dims, off), fdp.ConsumeBool(), {})

    universe = TA.joint_universe
    names = [universe[fdp.ConsumeIntInRange(0, len(universe) - 1)] for _ in range(fdp.ConsumeIntInRange(0, 11))]
    if fdp.ConsumeBool():
        names = list(TA.ARM) + [n for n in names if n not in TA.ARM]
    n = len(names)
    sizes = [n if fdp.ConsumeBool() else fdp.ConsumeIntInRange(0, 12) for _ in range(3)]
    js = JointState(name=names, position=_floats(fdp, sizes[0]), velocity=_floats(fdp, sizes[1]),
                    effort=_floats(fdp, sizes[2]))
    js.header.stamp = Time(sec=fdp.ConsumeIntInRange(-(1 << 31), (1 << 31) - 1),
                           nanosec=fdp.ConsumeIntInRange(0, 2 ** 32 - 1))
    TA.test_joint_state.hypothesis.inner_test(js, TA.JOINT_SETS[fdp.ConsumeIntInRange(0, 2)], fdp.ConsumeBool())

    tr = JointTrajectory()
    tr.joint_names = list(A.ACTION_NAMES) if fdp.ConsumeBool() else names
    ns = 0
    for _ in range(fdp.ConsumeIntInRange(0, 5)):
        ns += fdp.ConsumeIntInRange(-1, 200_000_000)
        ns = max(ns, 0) if fdp.ConsumeBool() else ns
        if fdp.ConsumeBool():
            d = Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        else:  # anything the wire type holds
            d = Duration(sec=fdp.ConsumeIntInRange(-(1 << 31), (1 << 31) - 1),
                         nanosec=fdp.ConsumeIntInRange(0, 2 ** 32 - 1))
        n = 7 if fdp.ConsumeBool() else fdp.ConsumeIntInRange(0, 9)
        tr.points.append(JointTrajectoryPoint(positions=_floats(fdp, n), time_from_start=d))
    TA.test_action_trajectory.hypothesis.inner_test(tr, fdp.ConsumeBool())

    t = fdp.ConsumeFloat() if fdp.ConsumeBool() else fdp.ConsumeFloatInRange(0.0, 2.0 ** 32)
    TA.test_time_from_sec.hypothesis.inner_test(t)


TARGETS = {"codec": fuzz_codec, "encoders": fuzz_encoders, "adapters": fuzz_adapters}


def main() -> None:
    if len(sys.argv) < 2 or sys.argv[1] not in TARGETS:
        sys.exit(f"usage: {sys.argv[0]} {{{','.join(TARGETS)}}} [libFuzzer options] [corpus dirs or input files]")
    target = TARGETS[sys.argv.pop(1)]
    atheris.Setup(sys.argv, target)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
