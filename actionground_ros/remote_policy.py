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

The protocol has no request id: an answer belongs to an observation only by order (the server
answers each message it receives, one at a time). :meth:`PolicyServerClient.infer` therefore
keeps exactly one request outstanding and pairs it with the first message that arrives after
it: a message already received before the observation is sent was asked by nobody and is
discarded (``unsolicited``), and an inference that times out closes the connection, so its
late answer cannot arrive on a connection with a newer request outstanding. A server that
echoes a request number (``request_id_key``, an extension: openpi's does not) also has an
answer to another number discarded (``wrong_request_id``).

This module implements it with ``websockets`` and ``msgpack`` rather than through PyPI's
``openpi-client``: that package pins ``numpy<2``, which cannot share an environment with
Pinocchio 3/4 (``cmeel-boost`` needs ``numpy>=2``). The encoding is openpi-client's
``msgpack_numpy`` exactly (same map keys, same dtype strings, object/void arrays refused
instead of pickled, and refused on decoding too: an object array built from the wire's bytes
would take them for pointers); :func:`resize_with_pad` is openpi-client's ``image_tools.resize_with_pad``
(PIL, bilinear, zero padding centred). The tests check both against byte and pixel layouts
written from openpi's definitions.

    client = PolicyServerClient("ws://127.0.0.1:8000")
    client.connect()                      # -> client.metadata
    chunk = client.infer(obs)["actions"]  # (H, D)
"""

from __future__ import annotations

import contextlib
import functools
import time
from typing import Any, Callable, Mapping, Optional

import numpy as np

#: openpi's LIBERO example observation keys (``examples/libero/main.py``).
LIBERO_KEYS = {"image": "observation/image", "wrist_image": "observation/wrist_image",
               "state": "observation/state", "prompt": "prompt"}

#: The most columns an answer's action vector may be indexed at (openpi's models are 32 wide).
MAX_ACTION_INDEX = 1023


class PolicyServerError(RuntimeError):
    """The server answered with an error (its traceback), or broke the protocol.

    Attributes:
        reason: short snake_case cause (a counter key): ``server_error``, ``bad_response``.
        detail: what was wrong within ``reason`` (snake_case, a counter key under it; empty for
            ``server_error``): ``undecodable``, ``not_a_map``, ``no_actions``,
            ``actions_not_real``, ``actions_shape``, ``actions_size``, ``actions_not_finite``,
            ``unsolicited_flood``.
    """

    def __init__(self, reason: str, message: str, detail: str = ""):
        self.reason, self.detail = reason, detail
        super().__init__(message)


# ---------------------------------------------------------------------- msgpack-numpy
def pack_array(obj: Any) -> Any:
    """msgpack ``default`` hook: numpy arrays and scalars as openpi's tagged maps.

    Raises:
        ValueError: an object, void or complex array (kinds ``O``, ``V``, ``c``: openpi-client
            refuses the same kinds).
    """
    if isinstance(obj, (np.ndarray, np.generic)) and obj.dtype.kind in ("V", "O", "c"):
        raise ValueError(f"Unsupported dtype: {obj.dtype}")
    if isinstance(obj, np.ndarray):
        return {b"__ndarray__": True, b"data": obj.tobytes(), b"dtype": obj.dtype.str, b"shape": obj.shape}
    if isinstance(obj, np.generic):
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    return obj


def unpack_array(obj: dict) -> Any:
    """msgpack ``object_hook``: the tagged maps back to numpy arrays and scalars.

    Raises:
        ValueError: a dtype holding Python objects (``|O``, or a structured one with an
            object field). An array over the message's bytes with such a dtype takes those
            bytes for object pointers: reading it crashes the process (or worse), so no
            server may make one. (openpi-client's ``unpackb`` builds it.)
    """
    if b"__ndarray__" in obj:
        dtype = np.dtype(obj[b"dtype"])
        if dtype.hasobject:
            raise ValueError(f"Unsupported dtype: {dtype} (object pointers from the wire)")
        return np.ndarray(buffer=obj[b"data"], dtype=dtype, shape=obj[b"shape"])
    if b"__npgeneric__" in obj:
        dtype = np.dtype(obj[b"dtype"])
        if dtype.hasobject:  # harmless here (np.object_(x) is x), refused like the arrays
            raise ValueError(f"Unsupported dtype: {dtype}")
        return dtype.type(obj[b"data"])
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


#: Components :func:`state_vector` can put in a state vector and their sizes (None: per robot):
#: ``gripper_qpos`` the finger joints [m] (LIBERO's ``robot0_gripper_qpos``), ``gripper`` the first
#: one, ``gripper_opening`` its fraction of the stroke, 0 closed .. 1 open (ALOHA's normalized
#: gripper position), ``gripper_closure`` 1 minus that, 0 open .. 1 closed (DROID's
#: ``gripper_position``), ``joint_pos`` the arm joints [rad].
STATE_COMPONENTS = {"eef_pos": 3, "eef_axis_angle": 3, "eef_quat": 4, "gripper_qpos": None,
                    "gripper": 1, "gripper_opening": 1, "gripper_closure": 1, "joint_pos": None}

#: The components read from the gripper joints (an observation waits for them).
GRIPPER_COMPONENTS = frozenset({"gripper_qpos", "gripper", "gripper_opening", "gripper_closure"})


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


def state_length(layout, n_arm: int, n_fingers: int) -> int:
    """Values of a state vector of ``layout`` on a robot of ``n_arm`` arm and ``n_fingers``
    finger joints."""
    per_robot = {"gripper_qpos": n_fingers, "joint_pos": n_arm}
    return sum(STATE_COMPONENTS[c] if STATE_COMPONENTS[c] is not None else per_robot[c] for c in layout)


def parse_indices(text: str) -> tuple[int, ...]:
    """``"0-5,6"`` -> ``(0, 1, 2, 3, 4, 5, 6)``: comma-separated column numbers (from 0) and
    inclusive ranges ``a-b``, in the order given; ``""`` -> ``()``.

    Raises:
        ValueError: not numbers, a range running backwards, an index beyond
            :data:`MAX_ACTION_INDEX`, or one given twice.
    """
    if not text.strip():
        return ()
    out: list[int] = []
    for part in text.split(","):
        a, sep, b = (x.strip() for x in part.partition("-"))
        if not a.isdigit() or (sep and not b.isdigit()):
            raise ValueError(f"{text!r}: {part.strip()!r} is not a column number or a range a-b "
                             f"(comma-separated, from 0, e.g. 0-5,6)")
        lo, hi = int(a), int(b) if sep else int(a)
        if hi < lo:
            raise ValueError(f"{text!r}: range {part.strip()!r} runs backwards")
        if hi > MAX_ACTION_INDEX:
            raise ValueError(f"{text!r}: index {hi} is beyond {MAX_ACTION_INDEX}")
        out.extend(range(lo, hi + 1))
    twice = sorted({i for i in out if out.count(i) > 1})
    if twice:
        raise ValueError(f"{text!r}: column(s) {twice} given twice")
    return tuple(out)


def state_vector(layout, eef_position, eef_rotation, finger_positions, gripper, joint_positions,
                 opening: float = float("nan")) -> np.ndarray:
    """A state vector (float32) in ``layout`` order.

    Args:
        layout: components (:func:`parse_state_layout`).
        eef_position: end-effector position [m] (3,), base frame.
        eef_rotation: its rotation matrix (3, 3).
        finger_positions: measured finger joints [m] (LIBERO's ``robot0_gripper_qpos``).
        gripper: the gripper coordinate [m] (first finger joint, or the opening).
        joint_positions: measured arm joints [rad].
        opening: the gripper's opening as a fraction, 0 closed .. 1 open (``gripper_opening``,
            ``gripper_closure``).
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
        elif c == "gripper_opening":
            parts.append(np.array([float(opening)]))
        elif c == "gripper_closure":
            parts.append(np.array([1.0 - float(opening)]))
        elif c == "joint_pos":
            parts.append(np.asarray(joint_positions, float))
    return np.concatenate(parts).astype(np.float32)


def placed(values: np.ndarray, indices: tuple = (), size: int = 0) -> np.ndarray:
    """``values`` at positions ``indices`` (empty: 0, 1, ...) of a zero vector of ``size``
    (0: the last position + 1), same dtype: one arm's state in a bimanual layout (ALOHA's 14).

    Raises:
        ValueError: as many indices as values, all below ``size``, are needed.
    """
    idx = list(indices) if indices else list(range(len(values)))
    if len(idx) != len(values):
        raise ValueError(f"{len(values)} state values, {len(idx)} state indices")
    n = int(size) or max(idx) + 1
    if max(idx) >= n:
        raise ValueError(f"state index {max(idx)} is beyond a state vector of {n}")
    out = np.zeros(n, dtype=values.dtype)
    out[idx] = values
    return out


def key_problems(keys: Mapping[str, str]) -> list[tuple[str, str]]:
    """What is wrong with observation keys (:func:`put`'s dotted paths), ``{what: key}`` (empty
    keys are not sent): ``(what, problem)`` for an empty segment, a key given twice, one key
    inside another's value."""
    problems = []
    given = [(what, k) for what, k in keys.items() if k]
    for what, k in given:
        if any(not part for part in k.split(".")):
            problems.append((what, f"{k!r} has an empty segment ('.' nests: images.cam_high)"))
    for i, (what, k) in enumerate(given):
        for other, j in given[i + 1:]:
            if k == j:
                problems.append((other, f"{k!r} is {what}'s too"))
            elif j.startswith(k + ".") or k.startswith(j + "."):
                problems.append((other, f"{j!r} and {what}'s {k!r}: one would hold the other"))
    return problems


def put(observation: dict, key: str, value: Any) -> None:
    """``observation[key] = value``, a ``.`` in ``key`` nesting maps: ``"images.cam_high"`` is
    ``observation["images"]["cam_high"]`` (openpi's ALOHA layout). openpi's LIBERO and DROID
    keys (``observation/image``) have no dot: flat, as they are."""
    *path, last = key.split(".")
    d = observation
    for part in path:
        d = d.setdefault(part, {})
    d[last] = value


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


#: numpy's kinds of real numbers: signed and unsigned integers, floats. Not ``b`` (bool),
#: ``c`` (complex), ``O`` (object), ``U``/``S`` (strings), ``V``, ``m``/``M`` (times).
REAL_KINDS = frozenset("iuf")


def _not_real(key: str, what: str) -> PolicyServerError:
    return PolicyServerError("bad_response", f"{key!r} is {what}: actions must be real numbers (int or float); "
                                             f"refused, not cast", "actions_not_real")


def real_array(value: Any, key: str = "actions") -> np.ndarray:
    """``value`` as a float64 array when it holds real numbers only, else an error - never a cast.

    Real numbers are numpy int / float arrays and scalars, and (nested) lists of Python ints
    and floats (or such numpy values). ``np.asarray(x, float)`` would turn ``True`` into 1.0,
    ``1+2j`` into 1.0 (a warning only), ``"0.1"`` into 0.1: a server's bool mask, complex
    output or strings would be executed as motion.

    Raises:
        PolicyServerError: ``bad_response`` / ``actions_not_real`` (a bool, complex, object,
            string, map... anywhere in it), ``actions_shape`` (ragged lists),
            ``actions_not_finite`` (an int beyond float64).
    """
    if isinstance(value, (np.ndarray, np.generic)):
        if value.dtype.kind not in REAL_KINDS:
            raise _not_real(key, f"a {value.dtype} {'array' if isinstance(value, np.ndarray) else 'scalar'}")
        return np.asarray(value, dtype=np.float64)
    if not isinstance(value, (list, tuple)):
        raise _not_real(key, f"a {type(value).__name__}")
    pending = [value]  # every element, iteratively: nesting depth is the server's to choose
    while pending:
        item = pending.pop()
        if isinstance(item, (list, tuple)):
            pending.extend(item)
        elif isinstance(item, (np.ndarray, np.generic)):
            if item.dtype.kind not in REAL_KINDS:
                raise _not_real(key, f"a list holding a {item.dtype} element")
        elif isinstance(item, bool) or not isinstance(item, (int, float)):  # bool is an int subclass
            raise _not_real(key, f"a list holding a {type(item).__name__} ({item!r:.40})")
    try:
        return np.array(value, dtype=np.float64)
    except OverflowError as exc:
        raise PolicyServerError("bad_response", f"{key!r} holds an int beyond float64: {exc}",
                                "actions_not_finite") from None
    except ValueError as exc:
        raise PolicyServerError("bad_response", f"{key!r} is not an array: {exc}", "actions_shape") from None


def action_chunk(result: Mapping, key: str = "actions", size: int = 7, indices: tuple = (),
                 motion_scale: float = 1.0, gripper_scale: float = 1.0, gripper_offset: float = 0.0) -> np.ndarray:
    """The (H, ``size``) float64 chunk of a server result, in our action's layout.

    The answer's ``key`` is an (H, D) array (one action (D,) is a chunk of one). Its columns
    ``indices``, in that order, are our action (an ALOHA server's 14 bimanual values: ``0..6``
    for its left arm); with no ``indices`` all D columns are, and D must be ``size``. An answer
    of another width is refused, never padded or truncated: a column taken from the wrong place
    moves the wrong joint. Then the motion values (all but the last) are multiplied by
    ``motion_scale`` and the gripper value (the last) becomes ``g * gripper_scale +
    gripper_offset`` (another gripper convention: ALOHA's 0 closed .. 1 open is ``-2 g + 1`` in
    ours, -1 open .. +1 closed).

    Raises:
        PolicyServerError: ``bad_response``, its ``detail`` saying why: ``no_actions`` (no
            such key), ``actions_not_real`` (not real numbers: see :func:`real_array`),
            ``actions_shape`` (not (H >= 1, D >= 1) or (D,)), ``actions_size`` (D is not
            ``size`` without ``indices``, or too few columns for them), ``actions_not_finite``
            (in the columns taken, after the scaling).
        ValueError: ``indices`` are not ``size`` column numbers (the caller's configuration).
    """
    if indices and len(indices) != size:
        raise ValueError(f"{len(indices)} action indices for an action of {size} values")
    if not isinstance(result, Mapping) or key not in result:
        keys = sorted(map(str, result)) if isinstance(result, Mapping) else type(result).__name__
        raise PolicyServerError("bad_response", f"the server's answer has no {key!r} (got {keys})", "no_actions")
    a = real_array(result[key], key)
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] < 1:
        raise PolicyServerError("bad_response", f"{key!r} must be (H, D) or (D,); got {a.shape}", "actions_shape")
    d = a.shape[1]
    if indices:
        if max(indices) >= d:
            raise PolicyServerError("bad_response", f"{key!r} has {d} values per step; action_indices "
                                                    f"{list(indices)} need at least {max(indices) + 1}: "
                                                    f"refused, not padded", "actions_size")
        a = a[:, list(indices)]
    elif d != size:
        raise PolicyServerError("bad_response", f"{key!r} has {d} values per step, the action {size}: refused, "
                                                f"not {'truncated' if d > size else 'padded'} (action_indices "
                                                f"picks the columns)", "actions_size")
    out = np.array(a, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        out[:, :-1] *= float(motion_scale)
        out[:, -1] = out[:, -1] * float(gripper_scale) + float(gripper_offset)
    if not np.all(np.isfinite(out)):
        raise PolicyServerError("bad_response", f"{key!r} holds non-finite values", "actions_not_finite")
    return out


# ---------------------------------------------------------------------- the connection
#: Most messages one :meth:`PolicyServerClient.infer` discards before sending (unsolicited)
#: or while waiting (``wrong_request_id``): a server flooding unasked messages is broken,
#: and the caller must not spin on it for ever.
MAX_DISCARDS = 64


def _same_request(echoed: Any, request_id: int) -> bool:
    """An echoed request number matches: an int (not a bool: True == 1) equal to ours."""
    return (isinstance(echoed, (int, np.integer)) and not isinstance(echoed, bool)
            and int(echoed) == request_id)


class PolicyServerClient:
    """One websocket connection to an openpi policy server (blocking; one caller thread).

    Args:
        uri: ``ws://host:port`` (``wss://`` for TLS).
        api_key: sent as ``Authorization: Api-Key <key>`` when not empty.
        open_timeout: connecting and receiving the metadata may take this long [s].
        request_id_key: when not empty, each observation carries this key with a request
            number (1, 2, ... over the client's life, across reconnects), and an answer
            holding the key with another number is discarded (``wrong_request_id``); answers
            without it are taken (openpi's server does not echo it). Set it only for a server
            that tolerates the extra key.
        on_discard: called as ``on_discard(reason, why)`` for each message thrown away
            (``unsolicited``, ``wrong_request_id``), on the caller's thread.

    Attributes:
        metadata: the server's metadata map (after :meth:`connect`).
        discarded: messages thrown away, by reason (as passed to ``on_discard``).
    """

    def __init__(self, uri: str, api_key: str = "", open_timeout: float = 5.0, request_id_key: str = "",
                 on_discard: Optional[Callable[[str, str], None]] = None):
        if not uri.startswith(("ws://", "wss://")):
            raise ValueError(f"server uri {uri!r}: must start with ws:// or wss:// (e.g. ws://127.0.0.1:8000)")
        self.uri, self.api_key, self.open_timeout = uri, api_key, float(open_timeout)
        self.request_id_key, self.on_discard = str(request_id_key), on_discard
        self.metadata: Optional[dict] = None
        self.discarded: dict[str, int] = {}
        self._last_request_id = 0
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
                raise PolicyServerError("bad_response", f"metadata is a {type(meta).__name__}, not a map", "not_a_map")
        except BaseException:
            stack.close()
            raise
        self._ws, self._stack, self.metadata = ws, stack, meta
        return meta

    def infer(self, observation: Mapping, timeout: float) -> dict:
        """Send one observation, wait up to ``timeout`` [s] for its result.

        The result is the first message that arrives after the observation is sent (the
        protocol pairs them by order only): whatever had arrived before is discarded as
        ``unsolicited`` first, and with ``request_id_key`` an answer echoing another request
        number is discarded and the wait goes on.

        Raises:
            TimeoutError: no answer in time (the connection is closed: the late answer would
                otherwise arrive while the next observation is outstanding and be taken for
                its answer).
            PolicyServerError: ``server_error`` (a text frame: the server's traceback) or
                ``bad_response`` (``undecodable``: not msgpack or a refused dtype;
                ``not_a_map``; ``unsolicited_flood``: more than :data:`MAX_DISCARDS` thrown
                away); the connection is closed.
            websockets.exceptions.ConnectionClosed, OSError: the connection broke.
        """
        if self._ws is None:
            raise ConnectionError("not connected")
        try:
            self._drain()
            request = dict(observation)
            request_id = None
            if self.request_id_key:
                self._last_request_id += 1  # never reused: an id from any earlier request is stale
                request_id = self._last_request_id
                request[self.request_id_key] = request_id
            self._ws.send(packb(request))
            deadline = time.monotonic() + timeout
            wrong = 0
            while True:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise TimeoutError(f"no answer to this observation within {timeout} s")
                result = self._decode(self._ws.recv(timeout=remaining))
                if request_id is None or self.request_id_key not in result \
                        or _same_request(result[self.request_id_key], request_id):
                    return result
                wrong += 1
                if wrong > MAX_DISCARDS:
                    raise PolicyServerError("bad_response", f"more than {MAX_DISCARDS} answers to other requests",
                                            "unsolicited_flood")
                self._discard("wrong_request_id", f"an answer to request {result[self.request_id_key]!r:.40} "
                                                  f"arrived while {request_id} was outstanding")
        except BaseException:
            self.close()
            raise

    def _drain(self) -> None:
        """Throw away every message received so far: no request is outstanding, so none of
        them answers the observation about to be sent (taken for its answer, it would be
        executed as the policy's response to what it never saw)."""
        for _ in range(MAX_DISCARDS):
            try:
                stale = self._ws.recv(timeout=0)  # 0: only what has arrived already
            except TimeoutError:
                return
            if isinstance(stale, str):  # openpi sends its traceback, then closes
                raise PolicyServerError("server_error", f"error in the policy server (unasked):\n{stale}")
            self._discard("unsolicited", f"a {len(stale)}-byte message arrived with no observation outstanding")
        raise PolicyServerError("bad_response", f"more than {MAX_DISCARDS} unasked messages queued",
                                "unsolicited_flood")

    @staticmethod
    def _decode(answer: Any) -> dict:
        if isinstance(answer, str):
            raise PolicyServerError("server_error", f"error in the policy server:\n{answer}")
        try:
            result = unpackb(answer)
        except Exception as exc:
            raise PolicyServerError("bad_response", f"not msgpack: {exc}", "undecodable") from None
        if not isinstance(result, dict):
            raise PolicyServerError("bad_response", f"result is a {type(result).__name__}, not a map", "not_a_map")
        return result

    def _discard(self, reason: str, why: str) -> None:
        self.discarded[reason] = self.discarded.get(reason, 0) + 1
        if self.on_discard is not None:
            self.on_discard(reason, why)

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
