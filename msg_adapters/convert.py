"""Message <-> core conversions with validation (see package docstring)."""

from __future__ import annotations

import functools
import math
import struct
from typing import Iterable, Mapping, Optional, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory

from actionground_ros.core import InputError
from actionground_ros.core.types import JointStateSample, format_value

#: Names of the 7 action components, in order (the stamped form's joint_names).
ACTION_NAMES = ("dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper")
_N = len(ACTION_NAMES)


class AdapterError(InputError):
    """A message cannot be converted.

    Attributes:
        reason: Short snake_case cause, used as a rejection counter key: one of
            ``actionground_ros.core.types.INPUT_REASONS`` (``wrong_size``, ``bad_layout``,
            ``non_finite``, ``length_mismatch``, ``missing_joint``, ``duplicate_names``,
            ``wrong_frame``, ``bad_names``, ``bad_timing``, ``wrong_type``, ``bad_encoding``;
            a test keeps the two in step).
    """

    def __init__(self, field: str, reason: str, message: str):
        self.reason = reason
        super().__init__(field, message)


def stamp_to_sec(stamp: Time) -> float:
    """ROS time stamp to seconds [s]."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def _finite(values: np.ndarray, field: str) -> None:
    if not np.all(np.isfinite(values)):
        bad = [int(i) for i in np.flatnonzero(~np.isfinite(values.ravel()))[:8]]
        raise AdapterError(field, "non_finite", f"non-finite value(s) at index {bad}")


def _as_float_array(values, field: str) -> np.ndarray:
    try:
        return np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise AdapterError(field, "wrong_type", f"not numbers: {exc}") from None


def _stamp(stamp, field: str) -> float:
    """A header stamp [s], >= 0 (0: unstamped); finite by construction for a real message
    (int32 + uint32).

    A negative stamp (``sec`` < 0, which the message type allows) is no ROS time (rclpy's
    ``Time`` refuses it): rejected here, at the one place every input stamp passes, so that
    no check downstream (ordering, staleness, the republished pose) ever sees one."""
    t = stamp_to_sec(stamp)
    if not math.isfinite(t):
        raise AdapterError(field, "non_finite", f"stamp {t} s")
    if t < 0.0:
        raise AdapterError(field, "bad_timing", f"stamp {t} s is negative: a ROS time is >= 0 "
                                                "(0 = unstamped); fix the publisher's clock")
    if t >= 2.0 ** 31:
        # The last nanoseconds of int32 seconds round up to 2^31 as a float: no stamp derived
        # from it could be written back (time_from_sec), so refuse it here, as an input.
        raise AdapterError(field, "bad_timing", f"stamp {t} s is beyond the int32 seconds of a stamp")
    return t


def _typed(field: str):
    """Guard of an input adapter: a field of the wrong type (a message built in-process,
    which rclpy does not type-check unless ROS_PYTHON_CHECK_FIELDS=1) or no message at all
    gives ``AdapterError('wrong_type')`` instead of whatever numpy or Python raised on it.
    Found by fuzzing (test_fuzz_adapters.py): unhashable or array joint names, a stamp, a
    layout size or a data_offset that is not a number (None, a str, NaN, an int beyond the
    doubles) each escaped as TypeError, ValueError or OverflowError."""
    def wrap(fn):
        @functools.wraps(fn)
        def guarded(*args, **kwargs):
            try:
                return fn(*args, **kwargs)
            except AdapterError:
                raise
            except (TypeError, ValueError, OverflowError, AttributeError) as exc:
                raise AdapterError(field, "wrong_type", f"{type(exc).__name__}: {exc}") from None
        return guarded
    return wrap


def _values(values, field: str, size: Optional[int] = None, reason: str = "wrong_size") -> list:
    """Floats of an output message: the right count and finite, else AdapterError (what
    we publish, a consumer must be able to use)."""
    try:
        out = [float(v) for v in values]
    except (TypeError, ValueError, OverflowError) as exc:
        raise AdapterError(field, "wrong_type", f"not numbers: {exc}") from None
    if size is not None and len(out) != size:
        raise AdapterError(field, reason, f"{len(out)} values, expected {size}")
    if not all(map(math.isfinite, out)):
        bad = [i for i, v in enumerate(out) if not math.isfinite(v)][:8]
        raise AdapterError(field, "non_finite", f"non-finite value(s) at index {bad}")
    return out


def _names(names, field: str) -> list:
    out = list(names)
    if not all(isinstance(n, str) for n in out):
        raise AdapterError(field, "wrong_type", f"joint names must be strings; got {out}")
    if len(set(out)) != len(out):
        raise AdapterError(field, "duplicate_names", f"duplicate joint names in {out}")
    return out


# ------------------------------------------------------------------ actions in
@_typed("action")
def action_chunk_from_array(msg: Float64MultiArray, size: int = _N) -> np.ndarray:
    """Policy action(s) from a ``std_msgs/Float64MultiArray``.

    One action: ``size`` values (7, or the policy's ``action.interface``'s size, N below)
    and an empty layout. A chunk of H actions: a layout with two dimensions ``[H, N]``
    (``dim[1].size == N``, row-major strides ``dim[0].stride == H * N``,
    ``dim[1].stride == N``), ``data_offset`` honoured, and exactly ``data_offset + H * N``
    values.

    Returns:
        Actions, shape (H, N), the interface's units.

    Raises:
        AdapterError: ``wrong_size``, ``bad_layout``, ``wrong_type`` or ``non_finite``.
    """
    _N = int(size)  # (the module's 7 is the default dialect's)
    data = _as_float_array(msg.data, "action.data")
    dims = list(msg.layout.dim)
    off = int(msg.layout.data_offset)
    if not dims:
        if data.size != _N or off != 0:
            raise AdapterError("action.data", "wrong_size",
                               f"an action has {_N} values (or give a [H, {_N}] layout for a chunk); got {data.size}")
        out = data.reshape(1, _N)
    else:
        if len(dims) != 2 or dims[1].size != _N or dims[0].size < 1:
            sizes = [d.size for d in dims]
            raise AdapterError("action.layout", "bad_layout", f"a chunk layout is [H, {_N}]; got sizes {sizes}")
        h = int(dims[0].size)
        if dims[1].stride != _N or dims[0].stride != h * _N:
            raise AdapterError("action.layout", "bad_layout",
                               f"strides must be [{h * _N}, {_N}] (row-major); got [{dims[0].stride}, {dims[1].stride}]")
        # Exactly: values left over mean the layout lies about H (or the data carries junk);
        # taking the first H rows would silently drop actions. Found by fuzzing (a [2, 7]
        # layout over 21 values was accepted as 2 actions).
        if data.size != off + h * _N:
            raise AdapterError("action.data", "wrong_size",
                               f"layout [H={h}, {_N}] at offset {off} needs {off + h * _N} values; got {data.size}")
        out = data[off: off + h * _N].reshape(h, _N)
    _finite(out, "action.data")
    return out.copy()


@_typed("action")
def action_chunk_from_trajectory(msg: JointTrajectory, names: Sequence[str] = ACTION_NAMES
                                 ) -> tuple[float, str, np.ndarray, np.ndarray]:
    """Stamped policy action(s) from a ``trajectory_msgs/JointTrajectory``.

    ``joint_names`` name each point's values: ``names`` (default :data:`ACTION_NAMES`; a
    joint policy's arm joints then ``gripper``, see ``core.interfaces.action_names``) in any
    order, mapped by name, or empty (in ``names``' order); each point's ``positions`` one
    action, ``time_from_start`` its offset from ``header.stamp`` (the observation time the
    policy acted on), strictly increasing. ``header.frame_id`` is the frame of the deltas
    (empty: base).

    Returns:
        (stamp [s], frame_id, actions (H, len(names)) in ``names``' order, offsets (H,) [s]).

    Raises:
        AdapterError: ``bad_names``, ``wrong_size``, ``bad_timing``, ``wrong_type``, ``non_finite``.
    """
    expected = tuple(names)
    _N = len(expected)
    given = tuple(msg.joint_names)
    order = None
    if given and given != expected:
        # By name: every expected one exactly once, nothing else (an unknown or a missing joint
        # would put a value on the wrong joint).
        if sorted(given) != sorted(expected) or len(set(given)) != len(given):
            unknown = sorted(set(given) - set(expected))
            missing = sorted(set(expected) - set(given))
            raise AdapterError("action.joint_names", "bad_names",
                               f"must name {list(expected)} once each, in any order, or be empty; got {list(given)}"
                               + (f" (unknown {unknown})" if unknown else "") + (f" (missing {missing})" if missing else ""))
        order = [given.index(n) for n in expected]
    if not msg.points:
        raise AdapterError("action.points", "wrong_size", "no points")
    rows, offsets = [], []
    for k, p in enumerate(msg.points):
        pos = _as_float_array(p.positions, f"action.points[{k}].positions")
        if pos.size != _N:
            raise AdapterError(f"action.points[{k}].positions", "wrong_size",
                               f"an action has {_N} values; got {pos.size}")
        rows.append(pos)
        offsets.append(float(p.time_from_start.sec) + 1e-9 * float(p.time_from_start.nanosec))
    offsets_a = np.array(offsets)
    if not np.all(np.isfinite(offsets_a)) or offsets_a[0] < 0 or np.any(np.diff(offsets_a) <= 0):
        raise AdapterError("action.points.time_from_start", "bad_timing",
                           f"must be >= 0 and strictly increasing; got {offsets}")
    actions = np.vstack(rows)
    if order is not None:
        actions = actions[:, order]
    _finite(actions, "action.points.positions")
    return _stamp(msg.header.stamp, "action.header.stamp"), msg.header.frame_id, actions, offsets_a


def trajectory_point_count(raw: bytes) -> Optional[int]:
    """How many points a serialized ``trajectory_msgs/JointTrajectory`` carries, read from its
    CDR prefix (header, joint_names, then the points' count) without deserializing it; None
    when ``raw`` is not plain CDR (XCDR1 or XCDR2, either byte order) of such a message.

    Deserializing is what a huge message costs: 10^5 points (9.6 MB) took 1.0 s in rclpy and
    0.37 s more in :func:`action_chunk_from_trajectory`, in actionground_node's control thread,
    no command meanwhile (the Piper bridge e-stops after 0.5 s without one)."""
    try:
        raw = bytes(raw)
        if len(raw) < 16 or raw[0] != 0 or raw[1] not in (0, 1, 6, 7):
            return None
        order = "<" if raw[1] & 1 else ">"
        body, pos = memoryview(raw)[4:], 8  # stamp: sec, nanosec

        def u32(at: int) -> tuple[int, int]:
            at = (at + 3) & ~3
            return struct.unpack_from(order + "I", body, at)[0], at + 4

        length, pos = u32(pos)  # frame_id, NUL included
        pos += length
        names, pos = u32(pos)
        if names > len(body):
            return None
        for _ in range(names):
            length, pos = u32(pos)
            pos += length
        count, pos = u32(pos)
        return int(count) if pos <= len(body) else None
    except (struct.error, TypeError, ValueError):
        return None


# ------------------------------------------------------------------ state in
#: The most joint names a JointState may carry (a whole cell's robots together have far fewer).
MAX_JOINT_STATE_NAMES = 1024


@_typed("joint_states")
def joint_state_sample(msg: JointState, required: Sequence[str], optional: Sequence[str] = (),
                       partial_fields: bool = False) -> JointStateSample:
    """Map a ``sensor_msgs/JointState`` by name.

    Unknown names are ignored; a missing required name is an error; optional
    names (gripper joints) are used only when all are present. ``velocity``
    and ``effort`` may be empty (not measured) or must match ``name``.

    Args:
        partial_fields: Also accept a ``velocity`` / ``effort`` shorter than ``name`` that
            covers every required joint (piper_ros publishes 6 velocities for its 7 names,
            the gripper last); it then holds the required joints only.

    Raises:
        AdapterError: ``length_mismatch``, ``duplicate_names``, ``missing_joint``,
            ``wrong_size`` (more than :data:`MAX_JOINT_STATE_NAMES` names), ``wrong_type`` or
            ``non_finite`` (only the joints used are checked).
    """
    if len(msg.name) > MAX_JOINT_STATE_NAMES:
        # Before any per-name work: a JointState of 10^6 names took 0.6 s here (sets and dicts of
        # them), in actionground_node's control thread, no command meanwhile.
        raise AdapterError("joint_states.name", "wrong_size",
                           f"{len(msg.name)} joint names: more than {MAX_JOINT_STATE_NAMES} is no robot's state")
    names = list(msg.name)
    n = len(names)
    if len(set(names)) != n:
        raise AdapterError("joint_states.name", "duplicate_names", f"duplicate joint names in {names}")
    index = {name: i for i, name in enumerate(names)}
    missing = [j for j in required if j not in index]
    req_idx = [index[j] for j in required if j in index]
    short_ok = partial_fields and not missing
    short = {}
    for field in ("position", "velocity", "effort"):
        size = len(getattr(msg, field))
        if (field == "position" and size != n) or (field != "position" and size not in (0, n)):
            if field != "position" and short_ok and 0 < size < n and max(req_idx) < size:
                short[field] = True
                continue
            raise AdapterError(f"joint_states.{field}", "length_mismatch",
                               f"{size} values for {n} names")
    if missing:
        raise AdapterError("joint_states.name", "missing_joint", f"missing joint(s) {missing}; got {names}")
    has_optional = bool(optional) and all(j in index for j in optional)
    wanted = list(required) + (list(optional) if has_optional else [])
    idx = np.array([index[j] for j in wanted], dtype=np.intp)
    pos = _as_float_array(msg.position, "joint_states.position")[idx]

    def field_values(field):
        if not len(getattr(msg, field)):
            return None
        return _as_float_array(getattr(msg, field), f"joint_states.{field}")[np.array(req_idx, dtype=np.intp)
                                                                             if field in short else idx]

    vel, eff = field_values("velocity"), field_values("effort")
    for field, values in (("position", pos), ("velocity", vel), ("effort", eff)):
        if values is not None:
            _finite(values, f"joint_states.{field}")
    return JointStateSample(_stamp(msg.header.stamp, "joint_states.header.stamp"), pos, vel, eff, has_optional)


@_typed("pose")
def point_from_pose(msg: PoseStamped, frame: str) -> tuple[float, np.ndarray]:
    """Position [m] (3,) and stamp [s] of a ``geometry_msgs/PoseStamped`` in ``frame``.

    Raises:
        AdapterError: ``wrong_frame`` (frame_id differs, empty included) or ``non_finite``.
    """
    if msg.header.frame_id != frame:
        raise AdapterError("pose.header.frame_id", "wrong_frame",
                           f"expected {frame!r} (the robot base frame), got {msg.header.frame_id!r}")
    p = msg.pose.position
    xyz = np.array([p.x, p.y, p.z], dtype=np.float64)
    _finite(xyz, "pose.position")
    return _stamp(msg.header.stamp, "pose.header.stamp"), xyz


def pose_from_pose_stamped(msg: PoseStamped, frame: str) -> tuple[float, np.ndarray, np.ndarray]:
    """Stamp [s], position [m] (3,) and orientation quaternion [x, y, z, w] (4,) of a
    ``geometry_msgs/PoseStamped`` in ``frame`` (an absolute end-effector target).

    Raises:
        AdapterError: ``wrong_frame`` (frame_id differs, empty included), ``non_finite``.
    """
    stamp, xyz = point_from_pose(msg, frame)
    o = msg.pose.orientation
    quat = np.array([o.x, o.y, o.z, o.w], dtype=np.float64)
    _finite(quat, "pose.orientation")
    return stamp, xyz, quat


# ------------------------------------------------------------------ out
# The builders refuse to build what a consumer would have to reject (found by fuzzing: they
# built commands with NaN, a name/position length mismatch or duplicate names, and raised
# TypeError/ValueError on a wrong shape). The nodes treat an exception there as the end of
# their loop, so a bad value stops the commands instead of being published.
_INT32_MAX = (1 << 31) - 1


def time_from_sec(t: float) -> Time:
    """``builtin_interfaces/Time`` of a time in seconds (0 <= t < 2**31 s).

    Raises:
        AdapterError: ``bad_timing`` (negative, non-finite, or beyond the int32 seconds
            field: rclpy would wrap it on the wire) or ``wrong_type``.
    """
    try:
        t = float(t)
    except (TypeError, ValueError, OverflowError):
        raise AdapterError("stamp", "wrong_type", f"time {t!r} is not a number") from None
    # Checked before scaling: 1e300 s overflowed to inf in t * 1e9 (OverflowError in round),
    # and 3e9 s gave sec = 3000000000, which rclpy serializes as -1294967296 (found by fuzzing).
    if not (math.isfinite(t) and 0.0 <= t < 2.0 ** 31):
        raise AdapterError("stamp", "bad_timing", f"time {t} s is not a finite number in [0, 2**31) s")
    sec, nanosec = divmod(round(t * 1e9), 1_000_000_000)
    if sec > _INT32_MAX:  # rounded up to 2**31 s
        raise AdapterError("stamp", "bad_timing", f"time {t} s does not fit the int32 seconds of a stamp")
    return Time(sec=sec, nanosec=nanosec)


def measured_joint_state(names: Sequence[str], position: Iterable[float], velocity: Iterable[float],
                         effort: Iterable[float], stamp: Time) -> JointState:
    """Measured joint state (position [rad or m], velocity, effort [N m or N]) as ``sensor_msgs/JointState``.

    Raises:
        AdapterError: ``duplicate_names``, ``length_mismatch`` (position not one per name,
            velocity or effort neither one per name nor empty), ``non_finite``, ``wrong_type``.
    """
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = _names(names, "joint_states.name")
    n = len(msg.name)
    msg.position = _values(position, "joint_states.position", n, "length_mismatch")
    for field, values in (("velocity", velocity), ("effort", effort)):
        out = _values(values, f"joint_states.{field}")
        if len(out) not in (0, n):
            raise AdapterError(f"joint_states.{field}", "length_mismatch", f"{len(out)} values for {n} names")
        setattr(msg, field, out)
    return msg


def pose_stamped(frame: str, position: Sequence[float], quaternion_wxyz: Sequence[float], stamp: Time) -> PoseStamped:
    """A ``geometry_msgs/PoseStamped`` from a position [m] (3,) and a unit quaternion (w, x, y, z).

    Raises:
        AdapterError: ``wrong_size`` (not 3 and 4 values), ``non_finite``, ``wrong_type``.
    """
    msg = PoseStamped()
    msg.header.stamp, msg.header.frame_id = stamp, frame
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = _values(position, "pose.position", 3)
    w, x, y, z = _values(quaternion_wxyz, "pose.orientation", 4)
    msg.pose.orientation.w, msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z = w, x, y, z
    return msg


def array_from_action(action: np.ndarray, size: int = _N) -> Float64MultiArray:
    """One action of ``size`` values (7, or the policy's ``action.interface``'s size) as a
    ``std_msgs/Float64MultiArray`` (empty layout, as the input).

    Raises:
        AdapterError: ``wrong_size`` (not ``size`` values), ``non_finite``, ``wrong_type``.
    """
    msg = Float64MultiArray()
    msg.data = _values(action, "action", int(size))
    return msg


def joint_command_state(names: Sequence[str], positions: Iterable[float], stamp: Time) -> JointState:
    """Joint position command as ``sensor_msgs/JointState`` (positions only).

    Raises:
        AdapterError: ``duplicate_names``, ``length_mismatch``, ``non_finite``, ``wrong_type``.
    """
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = _names(names, "command.name")
    msg.position = _values(positions, "command.position", len(msg.name), "length_mismatch")
    return msg


def joint_trajectory_command(names: Sequence[str], positions: Iterable[float], velocities: Iterable[float],
                             time_from_start: float, stamp: Time) -> JointTrajectory:
    """A joint position command as a one-point ``trajectory_msgs/JointTrajectory`` for
    ros2_control's joint_trajectory_controller: reach ``positions`` [rad] with
    ``velocities`` [rad/s] ``time_from_start`` [s] after ``stamp`` (zero: on receipt).

    Raises:
        AdapterError: ``duplicate_names``, ``length_mismatch``, ``bad_timing``, ``non_finite``,
            ``wrong_type``.
    """
    msg = JointTrajectory()
    msg.header.stamp = stamp
    msg.joint_names = _names(names, "trajectory.joint_names")
    n = len(msg.joint_names)
    if not (math.isfinite(time_from_start) and time_from_start > 0):
        raise AdapterError("trajectory.time_from_start", "bad_timing", f"{time_from_start} s must be > 0")
    pt = JointTrajectoryPoint()
    pt.positions = _values(positions, "trajectory.positions", n, "length_mismatch")
    pt.velocities = _values(velocities, "trajectory.velocities", n, "length_mismatch")
    sec, nanosec = divmod(round(time_from_start * 1e9), 1_000_000_000)
    pt.time_from_start.sec, pt.time_from_start.nanosec = int(sec), int(nanosec)
    msg.points = [pt]
    return msg


def joint_command_array(positions: Iterable[float]) -> Float64MultiArray:
    """Joint position command for a ros2_control forward position controller
    (``std_msgs/Float64MultiArray``, one value per joint in controller order).

    Raises:
        AdapterError: ``non_finite``, ``wrong_type``.
    """
    msg = Float64MultiArray()
    msg.data = _values(positions, "command")
    n = len(msg.data)
    msg.layout.dim = [MultiArrayDimension(label="joints", size=n, stride=n)]
    return msg


_LEVELS = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN, "error": DiagnosticStatus.ERROR,
           "stale": DiagnosticStatus.STALE}


def diagnostic_status(name: str, hardware_id: str, level: str, message: str,
                      values: Mapping[str, object]) -> DiagnosticStatus:
    """A ``diagnostic_msgs/DiagnosticStatus``; level is ok, warn, error or stale."""
    st = DiagnosticStatus()
    st.level = _LEVELS[level]
    st.name, st.hardware_id, st.message = name, hardware_id, message
    st.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()]
    return st


#: One formatting for the live debug topic and the recorded bags (sim/recording.py).
_fmt = format_value


def debug_status(result, raw: np.ndarray, names: Sequence[str] = ()) -> DiagnosticStatus:
    """Per-step debug record of a :class:`~actionground_ros.core.StepResult`."""
    d = result.diagnostics
    values: dict[str, object] = {"status": result.status.name.lower(), "raw_action": raw,
                                 "refined_action": result.action}
    if d is not None:
        values.update(phase=d.phase.name.lower(), residual_norm=d.residual_norm if d.residual_norm is not None else "",
                      work_energy_residual=d.work_energy_residual if d.work_energy_residual is not None else "",
                      weights=d.weights if d.weights is not None else "", changes=",".join(d.explain()),
                      compute_time_us=d.compute_time_us, d_object_xy=d.d_object_xy, d_target_xy=d.d_target_xy)
    if result.joint_target is not None:
        values["joint_target"] = result.joint_target
    level = "ok" if result.ok else "warn"
    return diagnostic_status("actionground/step", "", level, result.message, values)


def status_values(msg: DiagnosticStatus) -> dict[str, object]:
    """The key/values of a ``DiagnosticStatus`` as Python values: numbers as float,
    ``[a, b]`` lists as numpy arrays, empty strings as None, the rest as str
    (the inverse of :func:`diagnostic_status`'s formatting)."""
    out: dict[str, object] = {}
    for kv in msg.values:
        v = kv.value
        if v == "":
            out[kv.key] = None
            continue
        if v.startswith("[") and v.endswith("]"):
            try:
                out[kv.key] = np.array([float(x) for x in v[1:-1].split(",") if x.strip()], dtype=float)
                continue
            except ValueError:
                pass
        try:
            out[kv.key] = float(v)
        except ValueError:
            out[kv.key] = v
    return out


# ------------------------------------------------------------------ cameras, policy-server chunks
# (policy_client and the MuJoCo bridge's cameras)
from sensor_msgs.msg import CameraInfo, Image  # noqa: E402
from trajectory_msgs.msg import JointTrajectoryPoint  # noqa: E402


def image_rgb8(pixels: np.ndarray, frame: str, stamp: Time) -> Image:
    """An RGB image (uint8, shape (height, width, 3), row 0 at the top) as a
    ``sensor_msgs/Image`` with encoding ``rgb8``.

    Raises:
        AdapterError: ``wrong_size`` (not (H, W, 3) with H, W >= 1) or ``wrong_type`` (not uint8).
    """
    a = np.asarray(pixels)
    if a.ndim != 3 or a.shape[2] != 3 or a.shape[0] < 1 or a.shape[1] < 1:
        raise AdapterError("image", "wrong_size", f"an rgb8 image is (height, width, 3); got {a.shape}")
    if a.dtype != np.uint8:
        raise AdapterError("image", "wrong_type", f"an rgb8 image is uint8; got {a.dtype}")
    msg = Image()
    msg.header.stamp, msg.header.frame_id = stamp, frame
    msg.height, msg.width = int(a.shape[0]), int(a.shape[1])
    msg.encoding, msg.is_bigendian, msg.step = "rgb8", 0, 3 * msg.width
    msg.data = np.ascontiguousarray(a).tobytes()
    return msg


#: Encodings :func:`rgb_from_image` reads: channels and whether they are BGR(A).
_IMAGE_ENCODINGS = {"rgb8": (3, False), "bgr8": (3, True), "rgba8": (4, False), "bgra8": (4, True), "mono8": (1, False)}


@_typed("image")
def rgb_from_image(msg: Image) -> tuple[float, np.ndarray]:
    """Stamp [s] and pixels (uint8, (height, width, 3), RGB) of a ``sensor_msgs/Image``
    in rgb8, bgr8, rgba8, bgra8 or mono8 (``step`` may pad rows).

    Raises:
        AdapterError: ``bad_encoding`` (another encoding), ``wrong_size`` (data shorter than
            height x step, or step shorter than a row), ``wrong_type``.
    """
    if msg.encoding not in _IMAGE_ENCODINGS:
        raise AdapterError("image.encoding", "bad_encoding",
                           f"{msg.encoding!r}: use one of {sorted(_IMAGE_ENCODINGS)}")
    ch, bgr = _IMAGE_ENCODINGS[msg.encoding]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h < 1 or w < 1 or step < w * ch:
        raise AdapterError("image", "wrong_size", f"{w}x{h} px with step {step} B ({ch} B per pixel)")
    data = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    if data.size < h * step:
        raise AdapterError("image.data", "wrong_size", f"{data.size} B for {h} rows of {step} B")
    px = data[: h * step].reshape(h, step)[:, : w * ch].reshape(h, w, ch)
    if ch == 1:
        px = np.repeat(px, 3, axis=2)
    elif bgr:
        px = px[:, :, 2::-1]
    else:
        px = px[:, :, :3]
    return _stamp(msg.header.stamp, "image.header.stamp"), np.ascontiguousarray(px)


def camera_info(width: int, height: int, k: Sequence[float], p: Sequence[float], frame: str, stamp: Time) -> CameraInfo:
    """A ``sensor_msgs/CameraInfo`` of an undistorted pinhole camera (``plumb_bob``, zero
    distortion) with camera matrix ``k`` (9 values, row-major) and projection ``p`` (12).

    Raises:
        AdapterError: ``wrong_size``, ``non_finite``, ``wrong_type``.
    """
    msg = CameraInfo()
    msg.header.stamp, msg.header.frame_id = stamp, frame
    msg.width, msg.height = int(width), int(height)
    msg.distortion_model = "plumb_bob"
    msg.d = [0.0] * 5
    msg.k = _values(k, "camera_info.k", 9)
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.p = _values(p, "camera_info.p", 12)
    return msg


def action_trajectory(actions: np.ndarray, period: float, frame: str, stamp: Time,
                      names: Sequence[str] = ACTION_NAMES) -> JointTrajectory:
    """An action chunk (H, N) as the stamped form :func:`action_chunk_from_trajectory` reads:
    joint_names ``names`` (N of them; default :data:`ACTION_NAMES`, or an interface's
    ``core.interfaces.action_names``), point k at ``k * period`` [s] after ``stamp`` (the
    observation time the policy acted on).

    Raises:
        AdapterError: ``wrong_size`` (not (H >= 1, N)), ``bad_timing`` (period <= 0),
            ``non_finite``, ``wrong_type``.
    """
    names = list(names)
    n = len(names)
    a = np.asarray(actions, dtype=np.float64)
    if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] != n:
        raise AdapterError("action", "wrong_size", f"a chunk is (H, {n}); got {a.shape}")
    if not (math.isfinite(period) and period > 0):
        raise AdapterError("action.period", "bad_timing", f"period {period} s must be > 0")
    msg = JointTrajectory()
    msg.header.stamp, msg.header.frame_id = stamp, frame
    msg.joint_names = names
    for k, row in enumerate(a):
        pt = JointTrajectoryPoint()
        pt.positions = _values(row, f"action[{k}]", n)
        sec, nanosec = divmod(round(k * period * 1e9), 1_000_000_000)
        pt.time_from_start.sec, pt.time_from_start.nanosec = int(sec), int(nanosec)
        msg.points.append(pt)
    return msg
