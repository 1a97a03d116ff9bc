"""A policy server for the tests that speaks openpi's websocket protocol, serving a scripted
policy (one per openpi layout: :class:`ScriptedPolicy` LIBERO's delta end effector,
:class:`AlohaPolicy` ALOHA's 14 bimanual joint positions, :class:`DroidPolicy` DROID's 8 joint
velocities and gripper). Written from openpi's server (``openpi/serving/websocket_policy_server.py``) and
openpi-client's ``msgpack_numpy``, independently of ``actionground_ros.remote_policy``, so a
mistake in the client's encoding is not mirrored here:

* on connect: the metadata map, packed;
* per message: unpack the observation, ``infer``, add ``server_timing``, send it packed;
* on an exception in the policy: the traceback as a text frame, then close with 1011.

Fault switches for the tests: ``latency`` (seconds before each answer), ``stall`` (never
answer), ``fail`` (raise in the policy: the error path), ``refuse`` (close every new
connection at once), ``unsolicited`` (messages sent after the next answer, unasked: then
``unsolicited_sent`` is set once the client has received them), ``preface`` (messages sent
just before the next answer: in flight when the client's request went out). A policy may answer with
:func:`tagged` arrays of dtypes openpi's encoder refuses (a non-conforming server). Runs on a
thread (``websockets.sync.server``) on 127.0.0.1, port 0.
"""

from __future__ import annotations

import threading
import time
import traceback
from typing import Callable, Optional

import msgpack
import numpy as np
from websockets.sync.server import serve


def _encode(obj):
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind in "VOc":
            raise ValueError(f"Unsupported dtype: {obj.dtype}")
        return {b"__ndarray__": True, b"data": obj.tobytes(), b"dtype": obj.dtype.str, b"shape": obj.shape}
    if isinstance(obj, np.generic):
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    return obj


def _decode(obj):
    if b"__ndarray__" in obj:
        return np.ndarray(buffer=obj[b"data"], dtype=np.dtype(obj[b"dtype"]), shape=obj[b"shape"])
    if b"__npgeneric__" in obj:
        return np.dtype(obj[b"dtype"]).type(obj[b"data"])
    return obj


def tagged(array: np.ndarray, data: Optional[bytes] = None) -> dict:
    """The wire map of any array, ``data`` its bytes (default: the array's) - also of the
    complex, bool or object arrays openpi's encoder would not send. (An object array's own
    bytes are pointers into this process: give ``bytes(n)``, NULL pointers, instead.)"""
    return {b"__ndarray__": True, b"data": array.tobytes() if data is None else data,
            b"dtype": array.dtype.str, b"shape": array.shape}


def pack(obj) -> bytes:
    return msgpack.Packer(default=_encode).pack(obj)


def unpack(data: bytes):
    return msgpack.unpackb(data, object_hook=_decode)


class ScriptedPolicy:
    """A stand-in for a VLA behind the server (NOT a model): an (H, 7) chunk of delta-EE
    actions toward a fixed Cartesian goal from ``observation/state`` (eef position first),
    the gripper command constant. Each chunk row k carries the same step, so a client that
    executes the rows in order moves straight to the goal."""

    def __init__(self, goal=(0.25, 0.05, 0.12), horizon: int = 10, scale: float = 0.05, max_step: float = 0.4,
                 gripper: float = 1.0, state_key: str = "observation/state"):
        self.goal, self.horizon, self.scale, self.max_step = np.asarray(goal, float), horizon, scale, max_step
        self.gripper, self.state_key = gripper, state_key

    def __call__(self, obs: dict) -> dict:
        p = np.asarray(obs[self.state_key], float)[:3]
        step = np.clip((self.goal - p) / self.scale / self.horizon, -self.max_step, self.max_step)
        chunk = np.zeros((self.horizon, 7))
        chunk[:, :3] = step
        chunk[:, 6] = self.gripper
        return {"actions": chunk}


class AlohaPolicy:
    """A stand-in for an openpi ALOHA server (NOT a model), one Piper as ALOHA's left arm.

    It reads the observation as openpi's ``AlohaInputs`` does (``src/openpi/policies/aloha_policy.py``)
    and raises where that would fail or misread: ``state`` (14,); ``images`` a map of cameras
    from ``cam_high``, ``cam_low``, ``cam_left_wrist``, ``cam_right_wrist`` with ``cam_high``
    among them, each uint8 [channel, height, width] (it rearranges "c h w -> h w c"
    unconditionally: an (H, W, 3) image would be read as garbage); ``prompt``. It answers an
    (H, 14) chunk of absolute joint positions as ALOHA's runtime takes them
    (``examples/aloha_real/real_env.py``): [left 6 joints, left gripper, right 6 joints, right
    gripper], grippers 0 closed .. 1 open. The left arm steps from the state's left joints to
    ``target`` over the chunk, its gripper ``gripper``; the right arm is :data:`RIGHT`
    throughout (never ours). ``width``: answer only that many columns (a broken server)."""

    EXPECTED_CAMERAS = ("cam_high", "cam_low", "cam_left_wrist", "cam_right_wrist")
    RIGHT = (-0.321, 0.654, -0.987, 0.123, -0.456, 0.789, 0.333)

    def __init__(self, target=(0.1, 1.2, -0.8, 0.1, 0.9, 0.1), gripper: float = 0.25, horizon: int = 50,
                 width: int = 14):
        self.target, self.gripper, self.horizon, self.width = np.asarray(target, float), gripper, horizon, width

    def __call__(self, obs: dict) -> dict:
        state = np.asarray(obs["state"])
        if state.shape != (14,):
            raise ValueError(f"state must be (14,), got {state.shape}")
        images = obs["images"]
        if set(images) - set(self.EXPECTED_CAMERAS):
            raise ValueError(f"Expected images to contain {self.EXPECTED_CAMERAS}, got {tuple(images)}")
        images["cam_high"]  # noqa: B018  AlohaInputs: "Assume that base image always exists."
        for name, img in images.items():
            img = np.asarray(img)
            if img.ndim != 3 or img.shape[0] != 3 or img.dtype != np.uint8:
                raise ValueError(f"{name}: a uint8 [channel, height, width] image expected, got {img.dtype} {img.shape}")
        str(obs["prompt"])
        left = state[:6].astype(float)
        k = np.arange(1, self.horizon + 1)[:, None] / self.horizon
        chunk = np.zeros((self.horizon, 14))
        chunk[:, :6] = left + (self.target - left) * k
        chunk[:, 6] = self.gripper
        chunk[:, 7:] = self.RIGHT
        return {"actions": chunk[:, : self.width]}


class DroidPolicy:
    """A stand-in for an openpi DROID server (NOT a model) on the Panda.

    It reads the observation as openpi's ``DroidInputs`` does (``src/openpi/policies/droid_policy.py``)
    with the shapes openpi's DROID example sends (``examples/droid/main.py``), raising otherwise:
    ``observation/exterior_image_1_left`` and ``observation/wrist_image_left`` uint8 (224, 224, 3),
    ``observation/joint_position`` (7,), ``observation/gripper_position`` (1,) (0 open .. 1
    closed), ``prompt``. It answers an (H, 8) chunk as DROID's
    ``RobotEnv(action_space="joint_velocity", gripper_action_space="position")`` takes it:
    7 normalized joint velocities (0.2 rad per unit per 1/15 s step) toward ``goal``, reaching it
    at the chunk's end (clipped to [-1, 1]), then the gripper position ``gripper``. ``width``:
    answer only that many columns (a broken server)."""

    KEYS = {"observation/exterior_image_1_left", "observation/wrist_image_left", "observation/joint_position",
            "observation/gripper_position", "prompt"}

    def __init__(self, goal=(0.1, -0.3, 0.1, -2.1, 0.1, 2.0, 0.9), gripper: float = 1.0, horizon: int = 10,
                 width: int = 8):
        self.goal, self.gripper, self.horizon, self.width = np.asarray(goal, float), gripper, horizon, width

    def __call__(self, obs: dict) -> dict:
        if set(obs) != self.KEYS:
            raise ValueError(f"DROID's keys are {sorted(self.KEYS)}, got {sorted(obs)}")
        for key in ("observation/exterior_image_1_left", "observation/wrist_image_left"):
            img = np.asarray(obs[key])
            if img.shape != (224, 224, 3) or img.dtype != np.uint8:
                raise ValueError(f"{key}: uint8 (224, 224, 3) expected, got {img.dtype} {img.shape}")
        q = np.asarray(obs["observation/joint_position"], float)
        g = np.asarray(obs["observation/gripper_position"], float)
        if q.shape != (7,) or g.shape != (1,):
            raise ValueError(f"joint_position (7,) and gripper_position (1,) expected, got {q.shape}, {g.shape}")
        str(obs["prompt"])
        chunk = np.zeros((self.horizon, 8))
        chunk[:, :7] = np.clip((self.goal - q) / (0.2 * self.horizon), -1.0, 1.0)
        chunk[:, 7] = self.gripper
        return {"actions": chunk[:, : self.width]}


class PolicyServer:
    """The server on a background thread (see the module docstring)."""

    def __init__(self, policy: Callable[[dict], dict], metadata: Optional[dict] = None):
        self.policy = policy
        self.metadata = metadata if metadata is not None else {"policy": "scripted test policy", "action_horizon": 10}
        self.latency = 0.0
        self.stall = threading.Event()
        self.fail = False
        self.refuse = False
        self.unsolicited: list = []  # packed messages to send, unasked, after the next answer
        self.unsolicited_sent = threading.Event()
        self.preface: list = []  # packed messages to send just before the next answer
        self.observations: list = []  # what each inference received, decoded
        self.received_at: list = []  # and when [s, wall clock]
        self.connections = 0
        self.answers = 0
        self._lock = threading.Lock()
        self._stopped = threading.Event()
        self._server = serve(self._handler, "127.0.0.1", 0, compression=None, max_size=None)
        self.port = self._server.socket.getsockname()[1]
        self.uri = f"ws://127.0.0.1:{self.port}"
        self._thread = threading.Thread(target=self._server.serve_forever, name="policy_server", daemon=True)
        self._thread.start()

    def _handler(self, ws) -> None:
        with self._lock:
            self.connections += 1
        if self.refuse:
            ws.close()
            return
        ws.send(pack(self.metadata))
        prev_total = None
        while not self._stopped.is_set():
            try:
                data = ws.recv()
            except Exception:
                return  # the client went away
            t0 = time.monotonic()
            try:
                obs = unpack(data)
                with self._lock:
                    self.observations.append(obs)
                    self.received_at.append(time.time())
                if self.fail:
                    raise RuntimeError("scripted policy failure (test)")
                action = dict(self.policy(obs))
                infer_ms = (time.monotonic() - t0) * 1e3
                while self.stall.is_set() and not self._stopped.is_set():
                    time.sleep(0.01)  # a server that hangs (GPU stuck, deadlock): no answer
                if self.latency:
                    time.sleep(self.latency)
                action["server_timing"] = {"infer_ms": infer_ms}
                if prev_total is not None:
                    action["server_timing"]["prev_total_ms"] = prev_total * 1e3
                with self._lock:
                    self.answers += 1  # before the send: a client may look as soon as it has the answer
                    before, self.preface = self.preface, []
                for message in before:
                    ws.send(message)
                ws.send(pack(action))
                prev_total = time.monotonic() - t0
                with self._lock:
                    extra, self.unsolicited = self.unsolicited, []
                if extra:
                    for message in extra:
                        ws.send(message)
                    # Received by the client once it answered two pings: its websockets answers
                    # a ping while reading, before it queues the messages read with it; the
                    # second ping is read after those are queued.
                    if all(ws.ping().wait(timeout=5.0) for _ in range(2)):
                        self.unsolicited_sent.set()
            except Exception:
                try:
                    ws.send(traceback.format_exc())
                    ws.close(code=1011, reason="Internal server error. Traceback included in previous frame.")
                except Exception:
                    pass
                return

    def stop(self) -> None:
        self._stopped.set()
        self.stall.clear()
        self._server.shutdown()
        self._thread.join(timeout=5.0)
