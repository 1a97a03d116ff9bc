"""Client side of the openpi policy-server protocol (websocket + msgpack-numpy), ROS-free.

An openpi server (``scripts/serve_policy.py`` of Physical Intelligence's openpi, or any
server speaking the same protocol) answers one observation with one action chunk:

1. the client opens a websocket (no compression, no message size limit; optional header
   ``Authorization: Api-Key <key>``);
2. the server's first message is its metadata: a msgpack map (binary frame);
3. per inference the client sends the observation, a msgpack map whose numpy arrays are
   packed as maps ``{b"__ndarray__": True, b"data": raw bytes, b"dtype": dtype.str,
   b"shape": shape}`` (numpy scalars as ``{b"__npgeneric__": True, b"data": item,
   b"dtype": dtype.str}``), and receives the result the same way: a map whose ``actions``
   is an (H, D) array (openpi also adds ``server_timing``);
4. a server-side exception arrives as a *text* frame holding the traceback, after which the
   server closes the connection (code 1011).

This module implements it with ``websockets`` and ``msgpack`` rather than through PyPI's
``openpi-client``: that package pins ``numpy<2``, which cannot share an environment with
Pinocchio 3/4 (``cmeel-boost`` needs ``numpy>=2``). The encoding is openpi-client's
``msgpack_numpy`` exactly (same map keys, same dtype strings, object/void arrays refused
instead of pickled); :func:`resize_with_pad` is openpi-client's ``image_tools.resize_with_pad``
(PIL, bilinear, zero padding centred). The tests check both against byte and pixel layouts
written from openpi's definitions.

    client = PolicyServerClient("ws://127.0.0.1:8000")
    client.connect()                      # -> client.metadata
    chunk = client.infer(obs)["actions"]  # (H, D)
"""

from __future__ import annotations

import contextlib
import functools
from typing import Any, Mapping, Optional

import numpy as np

#: openpi's LIBERO example observation keys (``examples/libero/main.py``).
LIBERO_KEYS = {"image": "observation/image", "wrist_image": "observation/wrist_image",
               "state": "observation/state", "prompt": "prompt"}


class PolicyServerError(RuntimeError):
    """The server answered with an error (its traceback), or broke the protocol.

    Attributes:
        reason: short snake_case cause (a counter key): ``server_error``, ``bad_response``.
    """

    def __init__(self, reason: str, message: str):
        self.reason = reason
        super().__init__(message)


# ---------------------------------------------------------------------- msgpack-numpy
def pack_array(obj: Any) -> Any:
    """msgpack ``default`` hook: numpy arrays and scalars as openpi's tagged maps.

    Raises:
        ValueError: an object, void or character array (openpi-client refuses them too:
            they would need pickle).
    """
    if isinstance(obj, (np.ndarray, np.generic)) and obj.dtype.kind in ("V", "O", "c"):
        raise ValueError(f"Unsupported dtype: {obj.dtype}")
    if isinstance(obj, np.ndarray):
        return {b"__ndarray__": True, b"data": obj.tobytes(), b"dtype": obj.dtype.str, b"shape": obj.shape}
    if isinstance(obj, np.generic):
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    return obj


def unpack_array(obj: dict) -> Any:
    """msgpack ``object_hook``: the tagged maps back to numpy arrays and scalars."""
    if b"__ndarray__" in obj:
        return np.ndarray(buffer=obj[b"data"], dtype=np.dtype(obj[b"dtype"]), shape=obj[b"shape"])
    if b"__npgeneric__" in obj:
        return np.dtype(obj[b"dtype"]).type(obj[b"data"])
    return obj


def packb(obj: Any) -> bytes:
    """msgpack bytes of ``obj`` with numpy support (openpi-client's ``msgpack_numpy.packb``)."""
    import msgpack

    return msgpack.packb(obj, default=pack_array)


def unpackb(data: bytes) -> Any:
    """The inverse of :func:`packb` (openpi-client's ``msgpack_numpy.unpackb``)."""
    import msgpack

    return msgpack.unpackb(data, object_hook=unpack_array)


# ---------------------------------------------------------------------- images and state
def resize_with_pad(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """openpi-client's ``image_tools.resize_with_pad`` for one image (H, W, C) uint8: scaled
    to fit ``height`` x ``width`` keeping its aspect ratio (PIL bilinear), centred on zeros."""
    from PIL import Image

    if image.shape[:2] == (height, width):
        return image
    pil = Image.fromarray(image)
    cur_w, cur_h = pil.size
    ratio = max(cur_w / width, cur_h / height)
    # At least one pixel each way: a 1 x 300 image scales to 0.7 px high (PIL refuses 0).
    rh, rw = max(1, int(cur_h / ratio)), max(1, int(cur_w / ratio))
    resized = pil.resize((rw, rh), resample=Image.BILINEAR)
    canvas = Image.new(resized.mode, (width, height), 0)
    canvas.paste(resized, (max(0, int((width - rw) / 2)), max(0, int((height - rh) / 2))))
    return np.asarray(canvas)


def axis_angle(rotation: np.ndarray) -> np.ndarray:
    """Axis-angle vector [rad] (3,) of a rotation matrix (the log map; LIBERO's
    ``_quat2axisangle`` of the end-effector quaternion gives the same vector)."""
    r = np.asarray(rotation, dtype=float)
    cos = float(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))
    angle = float(np.arccos(cos))
    if angle < 1e-9:
        return np.zeros(3)
    if np.pi - angle < 1e-6:  # near pi the antisymmetric part vanishes: R + I = 2 n n^T
        m = r + np.eye(3)
        i = int(np.argmax(np.linalg.norm(m, axis=0)))
        return m[:, i] / np.linalg.norm(m[:, i]) * angle
    v = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    return v / (2.0 * np.sin(angle)) * angle


#: Components :func:`state_vector` can put in ``observation/state`` and their sizes (None: per robot).
STATE_COMPONENTS = {"eef_pos": 3, "eef_axis_angle": 3, "eef_quat": 4, "gripper_qpos": None,
                    "gripper": 1, "joint_pos": None}


def parse_state_layout(text: str) -> tuple[str, ...]:
    """``"eef_pos,eef_axis_angle,gripper_qpos"`` -> its components, checked.

    Raises:
        ValueError: an unknown or empty component (the message lists the valid ones).
    """
    parts = tuple(p.strip() for p in text.split(",") if p.strip())
    bad = [p for p in parts if p not in STATE_COMPONENTS]
    if not parts or bad:
        raise ValueError(f"state layout {text!r}: unknown component(s) {bad or '(none given)'}; "
                         f"choose from {list(STATE_COMPONENTS)}")
    return parts


def state_vector(layout, eef_position, eef_rotation, finger_positions, gripper, joint_positions) -> np.ndarray:
    """The ``observation/state`` vector (float32) in ``layout`` order.

    Args:
        layout: components (:func:`parse_state_layout`).
        eef_position: end-effector position [m] (3,), base frame.
        eef_rotation: its rotation matrix (3, 3).
        finger_positions: measured finger joints [m] (LIBERO's ``robot0_gripper_qpos``).
        gripper: the gripper coordinate [m] (first finger joint, or the opening).
        joint_positions: measured arm joints [rad].
    """
    parts = []
    for c in layout:
        if c == "eef_pos":
            parts.append(np.asarray(eef_position, float))
        elif c == "eef_axis_angle":
            parts.append(axis_angle(eef_rotation))
        elif c == "eef_quat":  # x, y, z, w (robosuite's order)
            w, x, y, z = _quat_wxyz(np.asarray(eef_rotation, float))
            parts.append(np.array([x, y, z, w]))
        elif c == "gripper_qpos":
            parts.append(np.asarray(finger_positions, float))
        elif c == "gripper":
            parts.append(np.array([float(gripper)]))
        elif c == "joint_pos":
            parts.append(np.asarray(joint_positions, float))
    return np.concatenate(parts).astype(np.float32)


def _quat_wxyz(r: np.ndarray) -> tuple[float, float, float, float]:
    t = np.trace(r)
    if t > 0:
        s = 2.0 * np.sqrt(t + 1.0)
        return 0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s
    i = int(np.argmax(np.diag(r)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
    q = [0.0, 0.0, 0.0]
    q[i] = 0.25 * s
    q[j] = (r[j, i] + r[i, j]) / s
    q[k] = (r[k, i] + r[i, k]) / s
    w = (r[k, j] - r[j, k]) / s
    return (w, *q) if w >= 0 else (-w, *(-np.array(q)))


def action_chunk(result: Mapping, key: str = "actions", dims: int = 7) -> np.ndarray:
    """The (H, dims) float64 chunk of a server result.

    A result of more than ``dims`` columns keeps the first ``dims`` (openpi's raw model
    output is padded to the model's action width); one action (D,) is a chunk of one.

    Raises:
        PolicyServerError: ``bad_response`` (no such key, not numbers, wrong shape, non-finite).
    """
    if not isinstance(result, Mapping) or key not in result:
        keys = sorted(map(str, result)) if isinstance(result, Mapping) else type(result).__name__
        raise PolicyServerError("bad_response", f"the server's answer has no {key!r} (got {keys})")
    try:
        a = np.array(result[key], dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise PolicyServerError("bad_response", f"{key!r} is not numbers: {exc}") from None
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] < dims:
        raise PolicyServerError("bad_response", f"{key!r} must be (H, >= {dims}); got {a.shape}")
    a = a[:, :dims]
    if not np.all(np.isfinite(a)):
        raise PolicyServerError("bad_response", f"{key!r} holds non-finite values")
    return a


# ---------------------------------------------------------------------- the connection
class PolicyServerClient:
    """One websocket connection to an openpi policy server (blocking; one caller thread).

    Args:
        uri: ``ws://host:port`` (``wss://`` for TLS).
        api_key: sent as ``Authorization: Api-Key <key>`` when not empty.
        open_timeout: connecting and receiving the metadata may take this long [s].

    Attributes:
        metadata: the server's metadata map (after :meth:`connect`).
    """

    def __init__(self, uri: str, api_key: str = "", open_timeout: float = 5.0):
        if not uri.startswith(("ws://", "wss://")):
            raise ValueError(f"server uri {uri!r}: must start with ws:// or wss:// (e.g. ws://127.0.0.1:8000)")
        self.uri, self.api_key, self.open_timeout = uri, api_key, float(open_timeout)
        self.metadata: Optional[dict] = None
        self._ws = None
        self._stack: Optional[contextlib.ExitStack] = None

    @property
    def connected(self) -> bool:
        return self._ws is not None

    def connect(self) -> dict:
        """Open the connection and read the metadata.

        Raises:
            OSError, TimeoutError, websockets exceptions: the server is unreachable or silent.
            PolicyServerError: the first message is not a msgpack map.
        """
        from websockets.sync.client import connect

        headers = {"Authorization": f"Api-Key {self.api_key}"} if self.api_key else None
        # Entered as a context manager: websockets >= 17.1 deprecates a bare connect(); the
        # stack closes it in :meth:`close`.
        stack = contextlib.ExitStack()
        ws = stack.enter_context(connect(self.uri, compression=None, max_size=None,
                                         open_timeout=self.open_timeout, additional_headers=headers))
        try:
            first = ws.recv(timeout=self.open_timeout)
            if isinstance(first, str):
                raise PolicyServerError("server_error", f"server error instead of metadata:\n{first}")
            meta = unpackb(first)
            if not isinstance(meta, dict):
                raise PolicyServerError("bad_response", f"metadata is a {type(meta).__name__}, not a map")
        except BaseException:
            stack.close()
            raise
        self._ws, self._stack, self.metadata = ws, stack, meta
        return meta

    def infer(self, observation: Mapping, timeout: float) -> dict:
        """Send one observation, wait up to ``timeout`` [s] for the result.

        Raises:
            TimeoutError: no answer in time (the connection is closed: a late answer would
                be taken for the next observation's).
            PolicyServerError: ``server_error`` (a text frame: the server's traceback) or
                ``bad_response`` (not a msgpack map); the connection is closed.
            websockets.exceptions.ConnectionClosed, OSError: the connection broke.
        """
        if self._ws is None:
            raise ConnectionError("not connected")
        try:
            self._ws.send(packb(dict(observation)))
            answer = self._ws.recv(timeout=timeout)
            if isinstance(answer, str):
                raise PolicyServerError("server_error", f"error in the policy server:\n{answer}")
            try:
                result = unpackb(answer)
            except Exception as exc:
                raise PolicyServerError("bad_response", f"not msgpack: {exc}") from None
            if not isinstance(result, dict):
                raise PolicyServerError("bad_response", f"result is a {type(result).__name__}, not a map")
            return result
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        stack, self._ws, self._stack = self._stack, None, None
        if stack is not None:
            try:
                stack.close()
            except Exception:  # already broken: nothing to tell the server
                pass


@functools.lru_cache(maxsize=1)
def protocol_available() -> Optional[str]:
    """None when ``websockets``, ``msgpack`` and ``PIL`` import, else what to install."""
    missing = []
    for mod, pkg in (("websockets", "websockets"), ("msgpack", "msgpack"), ("PIL", "pillow")):
        try:
            __import__(mod)
        except ImportError:
            missing.append(pkg)
    return None if not missing else f"pip install {' '.join(missing)} (or the extra: pip install -e '.[policy]')"
