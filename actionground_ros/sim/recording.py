"""rosbag2 recordings in MCAP: a directory with ``metadata.yaml`` and ``<name>.mcap`` that
``ros2 bag info/play``, Foxglove, PlotJuggler, the ``mcap`` CLI and rosbags open.

Written with rosbags (pure Python, no rclpy, no ROS install): ``rosbags.rosbag2.Writer``
with its MCAP storage plugin, rosbag2 metadata version 9 (ROS 2 Jazzy's). Each topic's
message definition and RIHS01 type hash come from rosbags' ROS 2 Jazzy typestore, so the
MCAP file carries ``ros2msg`` schemas and any reader can decode it without the message
packages installed.

* :class:`BagWriter`          serialized CDR in, as the live system produces it
                              (``rclpy.serialization.serialize_message`` or a raw subscription);
* :func:`write_episode_bag`   an :class:`~.episode.EpisodeLog` as the messages the live system
                              publishes (serialized with the rosbags typestore: no rclpy);
* :func:`read_bag`            everything back, with rosbags' ``AnyReader``.

Trailing bytes: ``rclpy.serialization.serialize_message`` (rmw_fastrtps) returns a buffer
sized by Fast-CDR's size estimate, which can be longer than the encoded message (for
``sensor_msgs/JointState`` 8 uninitialised bytes after the last field). rosbags' reader
rejects more than 3 bytes past the end (the CDR final alignment), so by default
:meth:`BagWriter.write` decodes each message once with the typestore (which also checks the
bytes are of the topic's type) and cuts the buffer to the encoded length rounded up to 4.
Every byte of the message itself is kept as it came.

The rosbags API used (``Writer(path, version=, storage_plugin=)``, ``add_connection(...,
typestore=)``, ``AnyReader``) is that of rosbags >= 0.10; tested with 0.11.
"""

from __future__ import annotations

import shutil
import threading
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence

import numpy as np

from .episode import EpisodeLog
from .report import PHASE_NAMES

#: Topics of :func:`write_episode_bag`: key -> (default name, message type). Names and
#: types are those of the live system (``actionground_node`` defaults in the root
#: namespace); the ``/eval/*`` TCP topics are the evaluation runner's.
EPISODE_TOPICS: dict[str, tuple[str, str]] = {
    "raw_action": ("/policy/action", "std_msgs/msg/Float64MultiArray"),
    "refined_action": ("/actionground/refined_action", "std_msgs/msg/Float64MultiArray"),
    "debug": ("/actionground/debug", "diagnostic_msgs/msg/DiagnosticStatus"),
    "object_pose": ("/scene/object_pose", "geometry_msgs/msg/PoseStamped"),
    "target_pose": ("/scene/target_pose", "geometry_msgs/msg/PoseStamped"),
    "tcp": ("/eval/tcp", "geometry_msgs/msg/PointStamped"),
    "tcp_raw_goal": ("/eval/tcp_raw_goal", "geometry_msgs/msg/PointStamped"),
    "tcp_refined_goal": ("/eval/tcp_refined_goal", "geometry_msgs/msg/PointStamped"),
}



def jazzy_typestore():
    """rosbags' typestore of ROS 2 Jazzy's standard messages (a new instance)."""
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


class BagWriter:
    """Write a rosbag2 (MCAP) directory from serialized CDR messages.

    Use as a context manager (or call :meth:`open` / :meth:`close`)::

        with BagWriter("run1") as bag:
            bag.add_topic("/joint_states", "sensor_msgs/msg/JointState")
            bag.write("/joint_states", serialize_message(msg), stamp_ns)

    The bag is closed (metadata written) on leaving the block, also after an exception, so
    a recording interrupted by an error keeps what it had. :meth:`write` is thread-safe
    (callbacks of a multi-threaded executor may share one writer).

    Args:
        path: Bag directory to create (must not exist, unless ``overwrite``).
        typestore: rosbags typestore with the message types (default ROS 2 Jazzy's).
        trim_cdr: Cut buffers to the encoded message length (see the module docstring);
            False writes the bytes exactly as given, unchecked.
        overwrite: Replace an existing bag directory (one holding ``metadata.yaml`` or
            empty); anything else at ``path`` is an error.
        compress: zstd-compress the MCAP chunks (rosbag2 "storage" compression, which
            ros2 bag, Foxglove and the mcap tools read transparently).
    """

    def __init__(self, path, *, typestore=None, trim_cdr: bool = True, overwrite: bool = False,
                 compress: bool = False):
        self.path = Path(path)
        self.typestore = typestore if typestore is not None else jazzy_typestore()
        self.trim_cdr = trim_cdr
        self.overwrite = overwrite
        self.compress = compress
        self._writer = None
        self._connections: dict[str, Any] = {}
        self._types: dict[str, str] = {}
        self._counts: dict[str, int] = {}
        self._lock = threading.Lock()

    # -- lifecycle
    def open(self) -> "BagWriter":
        from rosbags.rosbag2 import Writer
        from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin

        if self._writer is not None:
            raise RuntimeError(f"BagWriter({self.path}): already open")
        if self.path.exists():
            if not self.overwrite:
                raise FileExistsError(f"{self.path} exists (pass overwrite=True to replace a bag)")
            if not self.path.is_dir() or not (
                    (self.path / "metadata.yaml").exists() or not any(self.path.iterdir())):
                raise FileExistsError(f"{self.path} exists and is not a rosbag2 directory; not replacing it")
            shutil.rmtree(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        writer = Writer(self.path, version=Writer.VERSION_LATEST, storage_plugin=StoragePlugin.MCAP)
        if self.compress:
            writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        writer.open()
        self._writer = writer
        return self

    def close(self) -> None:
        """Finish the MCAP file and write ``metadata.yaml`` (idempotent)."""
        with self._lock:
            writer, self._writer = self._writer, None
            if writer is not None:
                writer.close()

    def __enter__(self) -> "BagWriter":
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    @property
    def is_open(self) -> bool:
        return self._writer is not None

    # -- content
    def add_topic(self, name: str, msgtype: str, *, msgdef: Optional[str] = None,
                  offered_qos_profiles: Sequence = ()) -> None:
        """Declare a topic before writing to it.

        Args:
            name: Topic name (e.g. ``/joint_states``).
            msgtype: ROS 2 type name, ``pkg/msg/Type``.
            msgdef: ``.msg`` text for a type the typestore lacks (a custom message); its
                nested types must be known to the typestore.
            offered_qos_profiles: rosbags ``Qos`` objects to store (default none: players
                use their defaults).
        """
        if self._writer is None:
            raise RuntimeError("BagWriter.add_topic: open the bag first")
        if name in self._connections:
            if self._types[name] != msgtype:
                raise ValueError(f"topic {name} already added as {self._types[name]}, not {msgtype}")
            return
        if msgtype not in self.typestore.types:
            if msgdef is None:
                raise KeyError(f"{msgtype} is not in the typestore; pass msgdef= (its .msg text)")
            from rosbags.typesys import get_types_from_msg
            self.typestore.register(get_types_from_msg(msgdef, msgtype))
        with self._lock:
            conn = self._writer.add_connection(name, msgtype, typestore=self.typestore,
                                               offered_qos_profiles=list(offered_qos_profiles))
            self._connections[name] = conn
            self._types[name] = msgtype
            self._counts[name] = 0

    def set_custom_data(self, key: str, value: str) -> None:
        """A string stored under ``custom_data`` in ``metadata.yaml``."""
        if self._writer is None:
            raise RuntimeError("BagWriter.set_custom_data: open the bag first")
        self._writer.set_custom_data(key, str(value))

    def _trimmed(self, topic: str, data: bytes) -> bytes:
        msgtype = self._types[topic]
        if len(data) < 4 or data[:2] not in (b"\x00\x00", b"\x00\x01"):
            raise ValueError(f"{topic}: not CDR (bad encapsulation header)")
        md = self.typestore.get_msgdef(msgtype)
        fn = md.deserialize_cdr_le if data[1] else md.deserialize_cdr_be
        try:
            _, pos = fn(memoryview(data)[4:], 0, md.cls, self.typestore)
        except Exception as exc:  # struct.error, UnicodeDecodeError, ValueError, IndexError
            raise ValueError(f"{topic}: bytes do not decode as {msgtype}: {exc}") from exc
        end = 4 + pos
        end = min(len(data), (end + 3) // 4 * 4)
        return data if end == len(data) else data[:end]

    def write(self, topic: str, serialized_cdr: bytes, stamp_ns: int) -> None:
        """Write one serialized message received at ``stamp_ns`` [ns] (the bag's log time;
        rosbag2 uses the receive time, sim time under ``use_sim_time``)."""
        self._write(topic, serialized_cdr, stamp_ns, self.trim_cdr)

    def write_message(self, topic: str, msg: Any, stamp_ns: int) -> None:
        """Serialize a rosbags message object with the typestore and write it."""
        if topic not in self._types:
            raise KeyError(f"BagWriter.write_message: topic {topic} not added (add_topic first)")
        # rosbags' own serialization is exact: nothing to trim
        self._write(topic, self.typestore.serialize_cdr(msg, self._types[topic]), stamp_ns, False)

    def _write(self, topic: str, serialized_cdr, stamp_ns: int, trim: bool) -> None:
        if topic not in self._connections:
            raise KeyError(f"BagWriter.write: topic {topic} not added (add_topic first)")
        stamp = int(stamp_ns)
        if stamp < 0:
            raise ValueError(f"BagWriter.write: negative stamp {stamp_ns}")
        data = bytes(serialized_cdr)
        if trim:
            data = self._trimmed(topic, data)
        with self._lock:
            if self._writer is None:
                raise RuntimeError("BagWriter.write: the bag is closed")
            self._writer.write(self._connections[topic], stamp, data)
            self._counts[topic] += 1

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        return dict(self._counts)

    @property
    def topics(self) -> dict[str, str]:
        """Message type per topic."""
        return dict(self._types)


# ----------------------------------------------------------------------------- episodes


def _fmt(v: Any) -> str:
    """The live debug topic's number formatting (``core.types.format_value``, which
    msg_adapters' diagnostic_status uses too); imported here, on the first bag written, so
    that importing this module stays cheap (no Pinocchio through ``core``)."""
    from ..core.types import format_value

    return format_value(v)


class _Msgs:
    """rosbags message constructors for the episode topics."""

    def __init__(self, ts, frame_id: str):
        t = ts.types
        self.Time, self.Header = t["builtin_interfaces/msg/Time"], t["std_msgs/msg/Header"]
        self.F64A, self.Layout = t["std_msgs/msg/Float64MultiArray"], t["std_msgs/msg/MultiArrayLayout"]
        self.Point, self.PointStamped = t["geometry_msgs/msg/Point"], t["geometry_msgs/msg/PointStamped"]
        self.Pose, self.PoseStamped = t["geometry_msgs/msg/Pose"], t["geometry_msgs/msg/PoseStamped"]
        self.Quat = t["geometry_msgs/msg/Quaternion"]
        self.Status, self.KV = t["diagnostic_msgs/msg/DiagnosticStatus"], t["diagnostic_msgs/msg/KeyValue"]
        self.frame_id = frame_id

    def header(self, ns: int):
        return self.Header(stamp=self.Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000),
                           frame_id=self.frame_id)

    def array(self, a) -> Any:
        return self.F64A(layout=self.Layout(dim=[], data_offset=0),
                         data=np.asarray(a, dtype=np.float64).ravel().copy())

    def point(self, ns: int, p) -> Any:
        return self.PointStamped(header=self.header(ns),
                                 point=self.Point(x=float(p[0]), y=float(p[1]), z=float(p[2])))

    def pose(self, ns: int, p) -> Any:
        return self.PoseStamped(header=self.header(ns), pose=self.Pose(
            position=self.Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
            orientation=self.Quat(x=0.0, y=0.0, z=0.0, w=1.0)))

    def debug(self, raw, refined, phase: int, residual: float, overhead_us: float) -> Any:
        values = {"status": "ok", "raw_action": np.asarray(raw, dtype=float),
                  "refined_action": np.asarray(refined, dtype=float),
                  "phase": PHASE_NAMES.get(int(phase), str(int(phase))),
                  "residual_norm": float(residual) if np.isfinite(residual) else "",
                  "compute_time_us": float(overhead_us)}
        return self.Status(level=self.Status.OK, name="actionground/step", message="", hardware_id="",
                           values=[self.KV(key=k, value=_fmt(v)) for k, v in values.items()])


def _rows(a, k: int, width: int) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[0] < k or a.shape[1] < width:
        return np.full((k, width), np.nan)
    return a[:k]


def write_episode_bag(log: EpisodeLog, path, *, topics: Optional[Mapping[str, str]] = None,
                      start_ns: int = 0, frame_id: str = "base_link", overwrite: bool = False,
                      compress: bool = False) -> Path:
    """Record one episode of the fast harness as a rosbag2 (MCAP) bag, one message per
    topic of :data:`EPISODE_TOPICS` per policy step, stamped (log time and header) at
    ``start_ns + t[k]`` (sim time). No rclpy: messages are built and serialized with rosbags'
    ROS 2 Jazzy typestore. The debug topic carries the live node's keys (status, raw_action,
    refined_action, phase, residual_norm, compute_time_us). The episode header, verdict and
    metrics go to ``custom_data`` in ``metadata.yaml`` (key ``actionground/episode``, JSON).

    Args:
        log: The episode.
        path: Bag directory to create.
        topics: Topic names to use instead of the defaults, by :data:`EPISODE_TOPICS` key;
            a key mapped to "" (or None) is left out.
        start_ns: Time of step 0 [ns].
        frame_id: Header frame of the stamped messages (the robot base frame).
        overwrite: Replace an existing bag at ``path``.
        compress: zstd chunk compression.

    Returns:
        The bag directory.
    """
    import json

    from .report import episode_record, _jsonable

    names = {k: v[0] for k, v in EPISODE_TOPICS.items()}
    for k, v in (topics or {}).items():
        if k not in names:
            raise KeyError(f"write_episode_bag: unknown topic key {k!r} (known: {sorted(names)})")
        names[k] = v or ""
    t = np.asarray(log.t, dtype=float).ravel()
    k_steps = int(t.size) if t.size else max(int(log.steps), 0)
    if t.size != k_steps:
        t = np.arange(k_steps) * float(log.policy_period)
    raw, ref = _rows(log.raw_action, k_steps, 7), _rows(log.refined_action, k_steps, 7)
    tcp, g_raw, g_ref = (_rows(a, k_steps, 3) for a in (log.tcp, log.tcp_raw_goal, log.tcp_refined_goal))
    obj = _rows(log.object_position, k_steps, 3)
    phase = np.asarray(log.phase).ravel()
    phase = phase if phase.size == k_steps else np.full(k_steps, -1)
    res = np.asarray(log.residual_norm, dtype=float).ravel()
    res = res if res.size == k_steps else np.full(k_steps, np.nan)
    oh = np.asarray(log.overhead_us, dtype=float).ravel()
    oh = oh if oh.size == k_steps else np.full(k_steps, np.nan)
    target = np.asarray(log.target_position, dtype=float).ravel()

    bag = BagWriter(path, overwrite=overwrite, compress=compress)
    with bag:
        m = _Msgs(bag.typestore, frame_id)
        for key, (_, msgtype) in EPISODE_TOPICS.items():
            if names[key]:
                bag.add_topic(names[key], msgtype)
        bag.set_custom_data("actionground/episode", json.dumps(_jsonable(episode_record(log))))
        start = int(start_ns)

        def put(key: str, msg) -> None:
            if names[key]:
                bag.write_message(names[key], msg, ns)

        for k in range(k_steps):
            ns = start + int(round(float(t[k]) * 1e9))
            put("raw_action", m.array(raw[k]))
            put("refined_action", m.array(ref[k]))
            put("debug", m.debug(raw[k], ref[k], int(phase[k]), float(res[k]), float(oh[k])))
            put("tcp", m.point(ns, tcp[k]))
            put("tcp_raw_goal", m.point(ns, g_raw[k]))
            put("tcp_refined_goal", m.point(ns, g_ref[k]))
            put("object_pose", m.pose(ns, obj[k]))
            if target.size >= 3:
                put("target_pose", m.pose(ns, target))
    return Path(path)


# ----------------------------------------------------------------------------- reading


def read_bag(path, *, raw: bool = False) -> dict[str, list[tuple[int, Any]]]:
    """All messages of a rosbag2 bag (MCAP or SQLite) by topic, in log-time order, as
    ``(log_time_ns, message)``: rosbags message objects decoded with the bag's own
    message definitions, or the serialized CDR bytes with ``raw=True``. Every topic in the
    bag has a key, also those without messages."""
    from rosbags.highlevel import AnyReader

    out: dict[str, list[tuple[int, Any]]] = {}
    with AnyReader([Path(path)]) as reader:
        for conn in reader.connections:
            out.setdefault(conn.topic, [])
        for conn, stamp, data in reader.messages():
            out[conn.topic].append((int(stamp), bytes(data) if raw else reader.deserialize(data, conn.msgtype)))
    return out


def debug_values(msg) -> dict[str, str]:
    """KeyValue pairs of a (rosbags or rclpy) ``diagnostic_msgs/DiagnosticStatus``."""
    return {kv.key: kv.value for kv in msg.values}
