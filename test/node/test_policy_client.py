"""policy_client and the openpi protocol: the encoding against openpi-client's layout, the
connection against a real websocket server speaking the protocol (test/support/policy_server.py),
and the node over real DDS: observations in, stamped chunks out, a stalled, failing or dead
server -> no new chunks, counted and on /diagnostics. Answers that are not real numbers, and
messages that answer no outstanding observation (unsolicited, late, another request's), are
never executed: counted with their reason."""

import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest

pytest.importorskip("websockets")

from actionground_ros.remote_policy import (PolicyServerClient, PolicyServerError, action_chunk, axis_angle,  # noqa: E402
                                            key_problems, packb, parse_indices, parse_state_layout, placed, put,
                                            resize_with_pad, state_length, state_vector, unpackb)
from policy_server import AlohaPolicy, DroidPolicy, PolicyServer, ScriptedPolicy, pack, tagged, unpack  # noqa: E402
from waiting import wait_until  # noqa: E402


# ---------------------------------------------------------------------- encoding
def test_arrays_are_packed_as_openpi_clients_tagged_maps_byte_for_byte():
    a = np.arange(6, dtype=np.float32).reshape(2, 3)
    expected = msgpack.packb({"x": {b"__ndarray__": True, b"data": a.tobytes(), b"dtype": "<f4", b"shape": [2, 3]}})
    assert packb({"x": a}) == expected
    s = np.int64(7)
    assert packb(s) == msgpack.packb({b"__npgeneric__": True, b"data": 7, b"dtype": "<i8"})
    # and both ways with the server's independent implementation
    obs = {"observation/image": np.random.default_rng(0).integers(0, 255, (4, 5, 3), dtype=np.uint8),
           "observation/state": np.linspace(0, 1, 8, dtype=np.float32), "prompt": "pick", "n": np.float64(0.5)}
    back = unpack(packb(obs))
    for k, v in obs.items():
        assert np.array_equal(back[k], v) and getattr(back[k], "dtype", None) == getattr(v, "dtype", None), k
    mine = unpackb(pack({"actions": np.ones((10, 7))}))
    assert mine["actions"].shape == (10, 7) and mine["actions"].dtype == np.float64


def test_object_arrays_are_refused_not_pickled():
    with pytest.raises(ValueError, match="Unsupported dtype"):
        packb({"x": np.array([object()], dtype=object)})


def test_resize_with_pad_keeps_the_aspect_ratio_and_centres_on_zeros():
    img = np.full((100, 200, 3), 200, dtype=np.uint8)
    out = resize_with_pad(img, 224, 224)
    assert out.shape == (224, 224, 3) and out.dtype == np.uint8
    # 200 x 100 -> 224 x 112, padded by 56 rows above and below (tf.image.resize_with_pad's rule)
    rows = np.flatnonzero(out[:, 112, 0] > 0)
    assert (rows[0], rows[-1]) == (56, 167)
    assert np.all(out[:56] == 0) and np.all(out[168:] == 0)
    assert resize_with_pad(out, 224, 224) is out  # already the size: untouched


@pytest.mark.parametrize("shape", [(1, 300), (300, 1), (2, 1000)])
def test_resize_with_pad_takes_extreme_aspect_ratios(shape):
    # Found by an adversarial campaign: a 1 x 300 image scaled to 0 px high and PIL's error
    # stopped policy_client's executor.
    out = resize_with_pad(np.full((*shape, 3), 9, dtype=np.uint8), 224, 224)
    assert out.shape == (224, 224, 3) and out.dtype == np.uint8 and out.max() == 9


def test_axis_angle_and_state_layout():
    import pinocchio as pin

    v = np.array([0.3, -1.2, 0.5])
    assert np.allclose(axis_angle(pin.exp3(v)), v)
    assert np.allclose(axis_angle(pin.exp3(np.array([0, math.pi, 0]))), [0, math.pi, 0])
    assert parse_state_layout("eef_pos, eef_axis_angle,gripper_qpos") == ("eef_pos", "eef_axis_angle", "gripper_qpos")
    with pytest.raises(ValueError, match="choose from"):
        parse_state_layout("eef_pos,velocity")


def test_action_chunk_checks_the_answer():
    assert action_chunk({"actions": np.zeros((10, 7))}).shape == (10, 7)
    assert action_chunk({"actions": np.zeros((10, 32))}, indices=tuple(range(7))).shape == (10, 7)  # padded: say so
    assert action_chunk({"actions": np.zeros(7)}).shape == (1, 7)
    for bad in ({"action": np.zeros((2, 7))}, {"actions": np.zeros((2, 6))}, {"actions": np.full((2, 7), np.nan)},
                {"actions": "x"}):
        with pytest.raises(PolicyServerError) as e:
            action_chunk(bad)
        assert e.value.reason == "bad_response"


def test_action_indices_are_columns_and_ranges_in_order():
    assert parse_indices("") == () and parse_indices("  ") == ()
    assert parse_indices("0-5,6") == (0, 1, 2, 3, 4, 5, 6)
    assert parse_indices("7-12, 13") == tuple(range(7, 14))
    assert parse_indices("3,1,2") == (3, 1, 2)  # the order given is the action's
    for bad, match in (("0-6,6", "twice"), ("-1", "not a column"), ("a", "not a column"), ("5-3", "backwards"),
                       ("0,,1", "not a column"), ("0-", "not a column"), ("0-100000", "beyond"),
                       ("1.5", "not a column")):
        with pytest.raises(ValueError, match=match):
            parse_indices(bad)


def test_action_chunk_takes_the_indexed_columns_never_pads_or_truncates():
    aloha = np.arange(14.0)[None, :] + np.arange(3.0)[:, None] * 100  # (3, 14), each value its place
    left = action_chunk({"actions": aloha}, size=7, indices=tuple(range(7)))
    np.testing.assert_array_equal(left, aloha[:, :7])
    right = action_chunk({"actions": aloha}, size=7, indices=tuple(range(7, 14)))
    np.testing.assert_array_equal(right, aloha[:, 7:])
    np.testing.assert_array_equal(action_chunk({"actions": aloha}, size=3, indices=(5, 0, 13)), aloha[:, [5, 0, 13]])
    # the wrong width: refused with the reason, whichever way it is wrong
    for value, size, indices, says in ((aloha, 7, (), "14 values per step, the action 7: refused, not truncated"),
                                       (np.zeros((2, 7)), 8, (), "7 values per step, the action 8: refused, not padded"),
                                       (np.zeros((2, 32)), 7, (), "not truncated"),
                                       (np.zeros((2, 6)), 7, tuple(range(7)), "need at least 7: refused, not padded"),
                                       (np.zeros(13), 7, tuple(range(7, 14)), "13 values per step")):
        with pytest.raises(PolicyServerError) as e:
            action_chunk({"actions": value}, size=size, indices=indices)
        assert (e.value.reason, e.value.detail) == ("bad_response", "actions_size"), str(e.value)
        assert says in str(e.value), str(e.value)
    with pytest.raises(ValueError, match="7 action indices for an action of 8"):
        action_chunk({"actions": aloha}, size=8, indices=tuple(range(7)))
    # a NaN in a column not taken is not ours; one in a column taken is refused
    padded = np.zeros((2, 32))
    padded[:, 20] = np.nan
    assert np.all(action_chunk({"actions": padded}, indices=tuple(range(7))) == 0)
    padded[:, 3] = np.nan
    with pytest.raises(PolicyServerError, match="non-finite"):
        action_chunk({"actions": padded}, indices=tuple(range(7)))


def test_action_chunk_converts_motion_units_and_the_gripper_convention():
    droid = np.array([[0.5, -0.5, 0.1, 0.0, 0.2, -1.0, 1.0, 1.0], [0.0] * 7 + [0.0]])
    a = action_chunk({"actions": droid}, size=8, motion_scale=3.0, gripper_scale=2.0, gripper_offset=-1.0)
    np.testing.assert_allclose(a[:, :7], 3.0 * droid[:, :7])
    np.testing.assert_allclose(a[:, 7], [1.0, -1.0])  # DROID closed (1) -> +1, open (0) -> -1
    aloha = np.zeros((2, 14))
    aloha[:, 6] = [0.0, 1.0]  # ALOHA: 0 closed, 1 open
    a = action_chunk({"actions": aloha}, indices=tuple(range(7)), gripper_scale=-2.0, gripper_offset=1.0)
    np.testing.assert_allclose(a[:, 6], [1.0, -1.0])
    assert np.all(a[:, :6] == 0.0)
    with pytest.raises(PolicyServerError) as e:  # scaled beyond float64
        action_chunk({"actions": np.full((1, 7), 1e308)}, motion_scale=1000.0)
    assert e.value.detail == "actions_not_finite"


def test_state_components_placement_and_nested_keys():
    import pinocchio as pin

    r = pin.exp3(np.array([0.1, 0.2, 0.3]))
    q = np.arange(6) * 0.1
    v = state_vector(("joint_pos", "gripper_opening"), np.zeros(3), r, [0.01, -0.01], 0.01, q, opening=0.25)
    np.testing.assert_allclose(v, list(q) + [0.25], atol=1e-7)
    assert v.dtype == np.float32
    assert state_vector(("gripper_closure",), np.zeros(3), r, [], 0.0, q, opening=0.25)[0] == 0.75
    assert state_length(("joint_pos", "gripper_opening"), 6, 2) == 7
    assert state_length(("eef_pos", "eef_axis_angle", "gripper_qpos"), 7, 2) == 8
    # one arm of ALOHA's 14: ours at 0..6, the other arm 0
    out = placed(v, tuple(range(7)), 14)
    assert out.shape == (14,) and out.dtype == np.float32
    np.testing.assert_array_equal(out[:7], v)
    assert np.all(out[7:] == 0)
    np.testing.assert_array_equal(placed(v, tuple(range(7, 14)), 14)[7:], v)
    assert placed(v) is not v and np.array_equal(placed(v), v)
    with pytest.raises(ValueError):
        placed(v, (0, 1), 14)
    obs = {}
    put(obs, "images.cam_high", 1)
    put(obs, "images.cam_left_wrist", 2)
    put(obs, "observation/state", 3)  # openpi's flat keys stay flat
    assert obs == {"images": {"cam_high": 1, "cam_left_wrist": 2}, "observation/state": 3}
    assert key_problems({"a": "images.cam_high", "b": "images.cam_left_wrist", "c": "state", "d": ""}) == []
    assert [w for w, _ in key_problems({"a": "images", "b": "images.cam_high"})] == ["b"]
    assert [w for w, _ in key_problems({"a": "state", "b": "state"})] == ["b"]
    assert [w for w, _ in key_problems({"a": "images..x"})] == ["a"]


#: Answers that are not real numbers, as a policy of test/support/policy_server.py returns them (tagged:
#: dtypes openpi's encoder would not send; a non-conforming server may). Each of them was
#: executed as motion by a float64 cast before: the complex ones as their real part (a warning
#: only), the bools as 0/1, the strings parsed.
NOT_REAL = {
    "complex_zero_imaginary": tagged(np.full((10, 7), 0.777 + 0j)),
    "complex": tagged(np.full((10, 7), 0.777 + 0.5j, dtype=np.complex64)),
    "bool_array": tagged(np.ones((10, 7), dtype=bool)),
    "python_bools": [[True] * 7] * 10,
    "a_bool_among_floats": [[0.777] * 6 + [True]] * 10,
    "numeric_strings": [["0.777"] * 7] * 10,
    "string_array": tagged(np.full((10, 7), "0.777")),
    "timedelta_array": tagged(np.ones((10, 7), dtype="m8[s]")),
    "a_map": {"x": tagged(np.full((10, 7), 0.777))},
    "bool_scalar": True,
}


@pytest.mark.parametrize("value", [
    pytest.param(np.full((10, 7), 0.777 + 0j), id="complex_zero_imaginary"),
    pytest.param(np.full((2, 7), 1 - 1j, dtype=np.complex64), id="complex64"),
    pytest.param(np.ones((2, 7), dtype=bool), id="bool_array"),
    pytest.param(np.bool_(True), id="numpy_bool"),
    pytest.param([[True] * 7] * 2, id="python_bools"),
    pytest.param([[0.1] * 6 + [True]], id="a_bool_among_floats"),
    pytest.param([[0.1] * 6 + [np.bool_(False)]], id="a_numpy_bool_among_floats"),
    pytest.param([[0.1] * 6 + [1j]], id="a_complex_among_floats"),
    pytest.param([["0.1"] * 7], id="numeric_strings"),
    pytest.param(np.full((2, 7), "0.1"), id="unicode_array"),
    pytest.param(np.full((2, 7), b"0.1"), id="bytes_array"),
    pytest.param([[None] * 7], id="nones"),
    pytest.param(np.array([[0.1] * 7], dtype=object), id="object_array_of_floats"),
    pytest.param([np.ones(7, dtype=bool)], id="list_of_bool_arrays"),
    pytest.param(np.ones((2, 7), dtype="m8[s]"), id="timedelta_array"),
    pytest.param({"x": np.zeros((2, 7))}, id="a_map"),
    pytest.param("0.1", id="a_string"),
    pytest.param(None, id="none"),
])
def test_action_chunk_refuses_what_is_not_real_numbers_never_casting(value):
    with pytest.raises(PolicyServerError) as e:
        action_chunk({"actions": value})
    assert (e.value.reason, e.value.detail) == ("bad_response", "actions_not_real"), str(e.value)
    assert "actions must be real numbers" in str(e.value)


def test_action_chunk_takes_real_int_and_float_arrays_and_lists():
    for value in (np.full((3, 7), 0.5, dtype=np.float32), np.full((3, 7), 0.5), np.ones((3, 7), dtype=np.int64),
                  np.ones((3, 7), dtype=np.uint8), np.full((3, 7), 0.5, dtype=">f8"), [[1, 2.5, 3, 4, 5, 6, 7]] * 3,
                  [np.full(7, 0.5, dtype=np.float32)] * 3, [[np.float32(0.5)] * 7] * 3):
        a = action_chunk({"actions": value})
        assert a.shape == (3, 7) and a.dtype == np.float64 and np.all(a > 0), value
    # the other faults keep their reason, now with the detail
    for bad, detail in (({"action": np.zeros((2, 7))}, "no_actions"), ({"actions": np.zeros((2, 6))}, "actions_size"),
                        ({"actions": [[0.1] * 7, [0.1] * 6]}, "actions_shape"),
                        ({"actions": np.zeros((2, 0))}, "actions_shape"),
                        ({"actions": np.full((2, 7), np.inf)}, "actions_not_finite"),
                        ({"actions": [[10 ** 400] * 7]}, "actions_not_finite")):
        with pytest.raises(PolicyServerError) as e:
            action_chunk(bad)
        assert (e.value.reason, e.value.detail) == ("bad_response", detail), str(e.value)


def test_object_arrays_from_the_wire_are_refused_on_decoding():
    # NULL pointers (read as None) here; any other bytes are taken for object pointers: the
    # subprocess below reads 0x41414141... as one, and died of it (SIGSEGV) before
    wire = msgpack.packb({"actions": tagged(np.empty((2, 7), dtype=object), bytes(8 * 14))})
    with pytest.raises(ValueError, match="Unsupported dtype"):
        unpackb(wire)
    structured = msgpack.packb({"a": {b"__ndarray__": True, b"data": bytes(16), b"dtype": "O,f8", b"shape": [1]}})
    with pytest.raises(ValueError, match="Unsupported dtype"):
        unpackb(structured)
    code = ("import msgpack\n"
            "from actionground_ros.remote_policy import action_chunk, unpackb\n"
            "wire = msgpack.packb({'actions': {b'__ndarray__': True, b'data': b'A' * 56, b'dtype': '|O',\n"
            "                                  b'shape': [1, 7]}})\n"
            "try:\n"
            "    action_chunk(unpackb(wire))\n"
            "except ValueError as exc:\n"
            "    print('refused:', exc)\n")
    root = str(Path(__file__).resolve().parents[2])  # this tree's code, not an installed copy
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env, cwd=root)
    assert run.returncode == 0 and "refused: Unsupported dtype" in run.stdout, (run.returncode, run.stdout, run.stderr)


# ---------------------------------------------------------------------- the connection
@pytest.fixture
def server():
    s = PolicyServer(ScriptedPolicy())
    yield s
    s.stop()


class MarkedPolicy:
    """Answers each observation with actions all equal to its state's first value (its mark),
    and any extra keys ``echo`` names copied back: which observation an answer belongs to is
    in the answer."""

    def __init__(self, echo=()):
        self.echo = tuple(echo)

    def __call__(self, obs: dict) -> dict:
        out = {"actions": np.full((10, 7), float(obs["observation/state"][0]))}
        out.update({k: obs[k] for k in self.echo if k in obs})
        return out


def _marked(mark: float) -> dict:
    return {"observation/state": np.full(8, mark, dtype=np.float32), "prompt": "x"}


def _mark_of(result: dict) -> float:
    a = action_chunk(result)
    assert np.all(a == a[0, 0]), a
    return float(np.float32(a[0, 0]))


POISON = {"actions": np.full((10, 7), 0.777)}  # answers nothing: must never be executed


def test_client_refuses_answers_that_are_not_real_numbers_over_the_wire():
    answers = list(NOT_REAL.values())
    server = PolicyServer(lambda obs: {"actions": answers.pop(0)})
    try:
        c = PolicyServerClient(server.uri)
        c.connect()
        for name in list(NOT_REAL):
            with pytest.raises(PolicyServerError) as e:
                action_chunk(c.infer(_marked(0.1), timeout=5.0))
            assert e.value.detail == "actions_not_real", (name, str(e.value))
        assert c.connected  # a bad answer is the answer's fault, not the connection's
        # an object array: refused while decoding (the bytes would be pointers), reconnect
        answers.append(tagged(np.empty((10, 7), dtype=object), bytes(8 * 70)))
        with pytest.raises(PolicyServerError) as e:
            c.infer(_marked(0.1), timeout=5.0)
        assert (e.value.reason, e.value.detail) == ("bad_response", "undecodable")
        assert "Unsupported dtype" in str(e.value)
        assert not c.connected
        c.connect()  # and genuine float32 / int arrays are taken
        answers.extend([np.full((10, 7), 0.5, dtype=np.float32), np.full((10, 7), 2, dtype=np.int16)])
        assert action_chunk(c.infer(_marked(0.1), timeout=5.0))[0, 0] == 0.5
        assert action_chunk(c.infer(_marked(0.1), timeout=5.0))[0, 0] == 2.0
        c.close()
    finally:
        server.stop()


def test_an_unsolicited_message_is_discarded_not_taken_for_the_next_answer():
    server = PolicyServer(MarkedPolicy())
    seen = []
    try:
        c = PolicyServerClient(server.uri, on_discard=lambda reason, why: seen.append((reason, why)))
        c.connect()
        server.unsolicited = [pack(POISON), pack({"note": "status"})]  # sent after the next answer
        assert _mark_of(c.infer(_marked(0.125), timeout=5.0)) == 0.125
        assert server.unsolicited_sent.wait(5.0)  # both received by the client, no request outstanding
        assert _mark_of(c.infer(_marked(0.25), timeout=5.0)) == 0.25  # the answer, not the unasked poison
        assert c.discarded == {"unsolicited": 2} and [r for r, _ in seen] == ["unsolicited"] * 2
        assert "no observation outstanding" in seen[0][1]
        assert _mark_of(c.infer(_marked(0.5), timeout=5.0)) == 0.5 and c.discarded == {"unsolicited": 2}
        assert c.connected and server.connections == 1
        c.close()
    finally:
        server.stop()


def test_an_answer_after_the_timeout_is_never_taken_for_the_next_observation():
    server = PolicyServer(MarkedPolicy())
    try:
        c = PolicyServerClient(server.uri)
        c.connect()
        server.stall.set()
        with pytest.raises(TimeoutError):
            c.infer(_marked(0.125), timeout=0.2)
        assert not c.connected  # so the late answer has no connection to arrive on
        server.stall.clear()  # the late answer goes out now, after the client gave up
        assert wait_until(lambda: server.answers == 1, 5.0)
        c.connect()
        assert _mark_of(c.infer(_marked(0.25), timeout=5.0)) == 0.25
        assert c.discarded == {} and server.connections == 2
        c.close()
    finally:
        server.stop()


def test_with_a_request_id_an_answer_to_another_request_is_discarded():
    server = PolicyServer(MarkedPolicy(echo=["request_id"]))
    seen = []
    try:
        c = PolicyServerClient(server.uri, request_id_key="request_id",
                               on_discard=lambda reason, why: seen.append((reason, why)))
        c.connect()
        assert _mark_of(c.infer(_marked(0.125), timeout=5.0)) == 0.125
        # messages already in flight when the next observation goes out: without an id they are
        # indistinguishable from its answer; with one, stale ids (and True, which == 1) are not it
        server.preface = [pack({"actions": POISON["actions"], "request_id": 1}),
                          pack({"actions": POISON["actions"], "request_id": True}),
                          pack({"actions": POISON["actions"], "request_id": "2"})]
        assert _mark_of(c.infer(_marked(0.25), timeout=5.0)) == 0.25
        assert c.discarded == {"wrong_request_id": 3} and "while 2 was outstanding" in seen[0][1]
        assert [o["request_id"] for o in server.observations] == [1, 2]
        c.close()
    finally:
        server.stop()
    # a server that does not echo the id (openpi's) is answered as before
    plain = PolicyServer(MarkedPolicy())
    try:
        c = PolicyServerClient(plain.uri, request_id_key="request_id")
        c.connect()
        assert _mark_of(c.infer(_marked(0.5), timeout=5.0)) == 0.5 and c.discarded == {}
        c.close()
    finally:
        plain.stop()


def test_client_reads_the_metadata_then_gets_a_chunk_per_observation(server):
    c = PolicyServerClient(server.uri, open_timeout=5.0)
    assert c.connect() == server.metadata
    for _ in range(3):
        out = c.infer({"observation/state": np.zeros(8, dtype=np.float32), "prompt": "x"}, timeout=5.0)
        assert out["actions"].shape == (10, 7) and "infer_ms" in out["server_timing"]
    assert server.answers == 3 and server.connections == 1
    c.close()


def test_client_turns_a_server_error_and_a_stall_into_errors_and_drops_the_connection(server):
    c = PolicyServerClient(server.uri)
    c.connect()
    server.fail = True
    with pytest.raises(PolicyServerError) as e:
        c.infer({"observation/state": np.zeros(8)}, timeout=5.0)
    assert e.value.reason == "server_error" and "scripted policy failure" in str(e.value)
    assert not c.connected
    server.fail = False
    c.connect()
    server.stall.set()
    t0 = time.monotonic()
    with pytest.raises(TimeoutError):
        c.infer({"observation/state": np.zeros(8)}, timeout=0.3)
    assert time.monotonic() - t0 < 3.0 and not c.connected
    with pytest.raises(ValueError, match="ws://"):
        PolicyServerClient("http://127.0.0.1:1")


# ---------------------------------------------------------------------- the node over DDS
pytest.importorskip("rclpy")


class ClientRig:
    """policy_client on a private context, a peer publishing joint_states and images."""

    def __init__(self, uri, **params):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter

        from actionground_ros.nodes.policy_client import PolicyClient
        from actionground_ros.nodes.runtime import SpinThread

        self.ctx = Context()
        rclpy.init(context=self.ctx)
        overrides = [Parameter("server_uri", value=uri), Parameter("inference_timeout", value=0.5),
                     Parameter("reconnect_backoff_min", value=0.05), Parameter("reconnect_backoff_max", value=0.2),
                     Parameter("diagnostics_period", value=0.1)]
        overrides += [Parameter(k, value=v) for k, v in params.items()]
        self.node = PolicyClient(context=self.ctx, parameter_overrides=overrides)
        self.peer = rclpy.create_node("test_peer", context=self.ctx)
        self.executors = []
        for n in (self.node, self.peer):
            ex = SingleThreadedExecutor(context=self.ctx)
            ex.add_node(n)
            self.executors.append(SpinThread(ex).start())

    def record(self, cls, topic, qos=10):
        out = []
        self.peer.create_subscription(cls, topic, out.append, qos)
        return out

    def close(self):
        import rclpy

        self.node.shutdown()
        for spin in self.executors:
            spin.stop()
        self.node.destroy_node()
        self.peer.destroy_node()
        rclpy.shutdown(context=self.ctx)


Q = np.array([0.1, 1.2, -0.9, 0.0, 1.0, 0.05])
FINGERS = [0.02, -0.02]
#: The Panda's measured joints and fingers in the DROID tests.
PANDA_Q = np.array([0.0, -0.4, 0.0, -2.2, 0.0, 1.9, 0.785])
PANDA_FINGERS = [0.03, 0.03]
#: Each robot's joint_states as the feed publishes them: topic, names, positions.
FEEDS = {"piper": ("joint_states_single", [f"joint{i}" for i in range(1, 9)], Q.tolist() + FINGERS),
         "panda": ("joint_states",
                   [f"panda_joint{i}" for i in range(1, 8)] + ["panda_finger_joint1", "panda_finger_joint2"],
                   PANDA_Q.tolist() + PANDA_FINGERS)}


def _feed(rig, stop, image_lag=0.0, robot="piper", joint_states=True):
    """joint_states at ~200 Hz (of `robot`; not with joint_states=False: another node
    publishes them) and two cameras at ~20 Hz, stamped with the node's clock (the images
    `image_lag` [s] older), until `stop` is set."""
    from sensor_msgs.msg import Image, JointState
    from std_msgs.msg import Header

    from msg_adapters import image_rgb8, time_from_sec

    topic, names, position = FEEDS[robot]
    js = rig.peer.create_publisher(JointState, topic, 10)
    cams = {c: rig.peer.create_publisher(Image, f"camera/{c}/image_raw", 10) for c in ("front", "wrist")}
    front = np.zeros((96, 128, 3), np.uint8)
    front[:, :64] = 255  # left half white: the resized image must keep it on the left
    k = 0
    while not stop.is_set():
        now = rig.node.get_clock().now().nanoseconds * 1e-9
        if joint_states:
            js.publish(JointState(header=Header(stamp=time_from_sec(now)), name=names, position=position))
        if k % 10 == 0:
            for c, pub in cams.items():
                pub.publish(image_rgb8(front if c == "front" else front[:, ::-1].copy(), f"{c}_camera_optical_frame",
                                       time_from_sec(now - image_lag)))
        k += 1
        time.sleep(0.005)  # paces the feed only; nothing asserts on its rate


@pytest.fixture
def fed():
    import threading

    server = PolicyServer(ScriptedPolicy(horizon=10))
    rigs = []
    stop = threading.Event()

    def make(image_lag=0.0, **params):
        rig = ClientRig(server.uri, **params)
        rigs.append(rig)
        threading.Thread(target=_feed, args=(rig, stop, image_lag), daemon=True).start()
        return rig

    yield server, make
    stop.set()
    for r in rigs:
        r.close()
    server.stop()


def _diag(msgs):
    from msg_adapters import status_values

    st = [s for m in msgs for s in m.status if s.name == "policy_client"]
    return (st[-1].level, st[-1].message, status_values(st[-1])) if st else (None, "", {})


def test_node_sends_the_libero_observation_and_publishes_the_chunk_stamped_with_it(fed):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from trajectory_msgs.msg import JointTrajectory

    from actionground_ros.core import DynamicsOracle, RobotModel
    from msg_adapters import ACTION_NAMES, action_chunk_from_trajectory

    server, make = fed
    rig = make(image_lag=0.02)
    chunks = rig.record(JointTrajectory, "policy/action_stamped")
    diags = rig.record(DiagnosticArray, "/diagnostics")
    assert wait_until(lambda: len(chunks) >= 3, 20.0), rig.node.counters
    obs = server.observations[0]
    assert set(obs) == {"observation/image", "observation/wrist_image", "observation/state", "prompt"}
    for key in ("observation/image", "observation/wrist_image"):
        assert obs[key].shape == (224, 224, 3) and obs[key].dtype == np.uint8
    img = obs["observation/image"]
    # 128 x 96 -> 224 x 168, 28 rows of padding above and below; white stays on the left
    assert np.all(img[:28] == 0) and np.all(img[196:] == 0)
    assert img[112, 50].min() > 200 and img[112, 170].max() < 30
    assert obs["prompt"] == "put the red cube on the plate"
    robot = RobotModel.builtin("piper")
    q_full = robot.neutral_q()
    q_full[robot.arm_q_index] = Q
    pose = DynamicsOracle(robot).fk(q_full)
    state = obs["observation/state"]
    assert state.dtype == np.float32 and state.shape == (8,)
    np.testing.assert_allclose(state[:3], pose.translation, atol=1e-6)
    np.testing.assert_allclose(state[3:6], axis_angle(pose.rotation), atol=1e-5)
    np.testing.assert_allclose(state[6:], FINGERS, atol=1e-7)

    stamp, frame, actions, offsets = action_chunk_from_trajectory(chunks[0])
    assert tuple(chunks[0].joint_names) == ACTION_NAMES and frame == "base_link"
    np.testing.assert_allclose(actions, ScriptedPolicy(horizon=10)(obs)["actions"], atol=1e-12)
    np.testing.assert_allclose(offsets, 0.05 * np.arange(10), atol=1e-9)
    # stamped with the observation: its oldest input, the images 20 ms before the joint state
    now = rig.node.get_clock().now().nanoseconds * 1e-9
    assert now - 5.0 < stamp < now
    # a new inference only once replan_steps (5) steps of the last chunk have come due: step 4
    # at stamp + 4 periods (the node's clock is the wall clock here)
    stamps = [action_chunk_from_trajectory(c)[0] for c in chunks]
    asked = server.received_at[1: len(stamps)]
    assert np.all(np.array(asked) - stamps[: len(asked)] >= 4 * 0.05 - 1e-3), (asked, stamps)
    assert np.all(np.diff(stamps) > 0)
    assert server.connections == 1 and rig.node.counters["chunks_published"] >= 3
    assert wait_until(lambda: _diag(diags)[0] == DiagnosticStatus.OK, 5.0), _diag(diags)


def test_node_stops_publishing_on_a_stalled_server_and_resumes_after(fed):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from trajectory_msgs.msg import JointTrajectory

    server, make = fed
    rig = make()
    chunks = rig.record(JointTrajectory, "policy/action_stamped")
    diags = rig.record(DiagnosticArray, "/diagnostics")
    assert wait_until(lambda: len(chunks) >= 2, 20.0)
    server.stall.set()
    assert wait_until(lambda: rig.node.counters["timeouts"] >= 1, 10.0)
    n = len(chunks)
    assert wait_until(lambda: rig.node.counters["timeouts"] >= 2, 10.0)  # still stalled, reconnected, timed out again
    assert len(chunks) == n  # nothing new while the server hangs
    level, text, values = _diag(diags)
    assert wait_until(lambda: _diag(diags)[0] == DiagnosticStatus.ERROR, 5.0), _diag(diags)
    assert "stalled" in _diag(diags)[1] or "connect" in _diag(diags)[1]
    server.stall.clear()
    assert wait_until(lambda: len(chunks) >= n + 2, 20.0), rig.node.counters
    assert rig.node.counters["connects"] >= 2
    assert wait_until(lambda: _diag(diags)[0] == DiagnosticStatus.OK, 5.0), _diag(diags)


def test_node_counts_server_errors_and_a_dead_server_as_unreachable(fed):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from trajectory_msgs.msg import JointTrajectory

    server, make = fed
    rig = make()
    chunks = rig.record(JointTrajectory, "policy/action_stamped")
    diags = rig.record(DiagnosticArray, "/diagnostics")
    assert wait_until(lambda: len(chunks) >= 1, 20.0)
    server.fail = True
    assert wait_until(lambda: rig.node.counters["server_error"] >= 1, 10.0)
    server.refuse = True  # and then it accepts nobody
    server.fail = False
    n = len(chunks)
    server.stop()
    assert wait_until(lambda: rig.node.counters["connect_failures"] >= 2, 10.0), rig.node.counters
    assert len(chunks) == n
    assert wait_until(lambda: _diag(diags)[0] == DiagnosticStatus.ERROR and "unreachable" in _diag(diags)[1], 5.0), \
        _diag(diags)


@pytest.fixture
def fed_by():
    """``make(policy, **params)``: a rig fed as in :func:`fed`, against a server of its own."""
    stop = threading.Event()
    made = []

    def make(policy, robot="piper", joint_states=True, **params):
        server = PolicyServer(policy)
        rig = ClientRig(server.uri, robot=robot, **params)
        made.append((server, rig))
        threading.Thread(target=_feed, args=(rig, stop), kwargs={"robot": robot, "joint_states": joint_states},
                         daemon=True).start()
        return server, rig

    yield make
    stop.set()
    for server, rig in made:
        rig.close()
        server.stop()


def _chunk_actions(msg) -> np.ndarray:
    from msg_adapters import action_chunk_from_trajectory

    return action_chunk_from_trajectory(msg)[2]


def _poisoned(chunks) -> list:
    """The published chunks holding the 0.777 of an answer that must not be executed."""
    return [c for c in chunks if np.any(np.isclose(_chunk_actions(c), 0.777))]


def test_node_refuses_actions_that_are_not_real_numbers_and_counts_why(fed_by):
    from diagnostic_msgs.msg import DiagnosticArray
    from trajectory_msgs.msg import JointTrajectory

    # the first answers are not real numbers (then an object array, refused on decoding); a
    # cast would have executed each as 0.777 or 1.0 (complex: real part; bool: 0/1; "0.777")
    bad = list(NOT_REAL.values()) + [tagged(np.empty((10, 7), dtype=object), bytes(8 * 70))]
    good = ScriptedPolicy()
    server, rig = fed_by(lambda obs: {"actions": bad.pop(0)} if bad else good(obs))
    chunks = rig.record(JointTrajectory, "policy/action_stamped")
    diags = rig.record(DiagnosticArray, "/diagnostics")
    assert wait_until(lambda: len(chunks) >= 1, 20.0), (rig.node.counters, rig.node.bad_responses)
    n = len(NOT_REAL)
    assert server.answers >= n + 2  # the first chunk is the first good answer's
    np.testing.assert_allclose(_chunk_actions(chunks[0]), good(server.observations[n + 1])["actions"], atol=1e-12)
    assert rig.node.bad_responses == {"actions_not_real": n, "undecodable": 1}
    assert rig.node.counters["bad_response"] == n + 1 and rig.node.counters["connects"] >= 2  # undecodable: closed
    assert wait_until(lambda: _diag(diags)[2].get("bad_response.actions_not_real") == n, 5.0), _diag(diags)
    assert _diag(diags)[2]["bad_response.undecodable"] == 1


def test_node_discards_an_unsolicited_message_and_takes_the_next_answer(fed_by):
    from diagnostic_msgs.msg import DiagnosticArray
    from trajectory_msgs.msg import JointTrajectory

    server, rig = fed_by(ScriptedPolicy())
    chunks = rig.record(JointTrajectory, "policy/action_stamped")
    diags = rig.record(DiagnosticArray, "/diagnostics")
    server.unsolicited = [pack(POISON)]  # right after the first answer: next inference ~0.2 s later
    assert server.unsolicited_sent.wait(20.0)
    assert wait_until(lambda: len(chunks) >= 3, 20.0), rig.node.counters
    assert _poisoned(chunks) == [] and rig.node.counters["unsolicited"] == 1
    assert rig.node.counters["bad_response"] == 0 and server.connections == 1  # one stray message: kept on
    assert wait_until(lambda: _diag(diags)[2].get("unsolicited") == 1, 5.0), _diag(diags)


def test_node_never_publishes_an_answer_that_came_after_its_timeout(fed_by):
    from trajectory_msgs.msg import JointTrajectory

    poison = threading.Event()
    good = ScriptedPolicy()
    server, rig = fed_by(lambda obs: POISON if poison.is_set() else good(obs))
    chunks = rig.record(JointTrajectory, "policy/action_stamped")
    assert wait_until(lambda: len(chunks) >= 1, 20.0)
    poison.set()
    server.stall.set()  # every answer from now on is poison and held back
    c = rig.node.counters
    assert wait_until(lambda: c["timeouts"] >= 2, 10.0), c  # so at least one poison request timed out
    server.refuse = True  # no new connection: once a connect fails, every held request has timed out
    failures = c["connect_failures"]
    assert wait_until(lambda: c["connect_failures"] > failures, 10.0), c
    held = c["timeouts"]
    answered = server.answers
    server.stall.clear()  # the held answers go out now, after their timeouts
    assert wait_until(lambda: server.answers >= answered + held, 5.0), (server.answers, answered, held)
    poison.clear()
    server.refuse = False
    n = len(chunks)
    assert wait_until(lambda: len(chunks) >= n + 2, 20.0), c
    assert _poisoned(chunks) == [] and c["unsolicited"] == 0 and c["bad_response"] == 0


# ---------------------------------------------------------------------- openpi's layouts
ROOT = Path(__file__).resolve().parents[2]
PIPER_ARM = [f"joint{i}" for i in range(1, 7)]
PANDA_ARM = [f"panda_joint{i}" for i in range(1, 8)]


def _layout(name: str, node: str = "policy_client") -> dict:
    """A node's section of config/openpi_<name>.yaml, flat (the file users give both nodes)."""
    from actionground_ros.core.params import load_params

    return load_params(ROOT / "config" / f"openpi_{name}.yaml", node=node)


def _client_params(name: str) -> tuple[str, dict]:
    params = _layout(name)
    return params.pop("robot", "piper"), params


@pytest.mark.parametrize("name, robot, interface, n", [("libero", "piper", "ee_delta_normalized", 7),
                                                        ("aloha_piper", "piper", "joint_absolute", 7),
                                                        ("droid_panda", "panda", "joint_velocity", 8)])
def test_layout_files_pair_the_client_with_the_node_interface(name, robot, interface, n):
    import rclpy
    from rclpy.context import Context

    from actionground_ros.core.params import build_from_params, load_params
    from actionground_ros.nodes.policy_client import PolicyClient

    client, node = _layout(name), _layout(name, node="actionground_node")
    assert client["action_interface"] == node["action.interface"] == interface
    assert client["policy_period"] == node["action.policy_period"]
    assert client.get("robot", "piper") == robot
    # the node's section on top of the robot's file is a valid corrector configuration
    _, config, _ = build_from_params({**load_params(ROOT / "config" / f"{robot}.yaml"), **node})
    assert config.action.interface == interface and config.action.policy_period == client["policy_period"]
    # and the client's, read by rcl from the file as `--params-file` gives it
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        path = str(ROOT / "config" / f"openpi_{name}.yaml")
        pc = PolicyClient(context=ctx, cli_args=["--ros-args", "--params-file", path,
                                                 "-p", "server_uri:=ws://127.0.0.1:9", "-p", "autostart:=false"])
        try:
            assert pc.robot.name == robot and pc.interface == interface and pc.action_size == n
            assert len(pc.action_names) == n and pc.action_names[-1] == "gripper"
        finally:
            pc.shutdown()
            pc.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def test_node_speaks_openpi_aloha_to_one_piper(fed_by):
    from trajectory_msgs.msg import JointTrajectory

    from msg_adapters import action_chunk_from_trajectory

    robot, params = _client_params("aloha_piper")
    policy = AlohaPolicy()
    server, rig = fed_by(policy, robot=robot, **params)
    chunks = rig.record(JointTrajectory, "policy/action_stamped")
    assert wait_until(lambda: len(chunks) >= 2, 20.0), (rig.node.counters, rig.node.bad_responses)
    obs = server.observations[0]
    # openpi's ALOHA observation: state (14), images {camera: (3, H, W)}, prompt
    assert set(obs) == {"state", "images", "prompt"} and set(obs["images"]) == {"cam_high", "cam_left_wrist"}
    for img in obs["images"].values():
        assert img.shape == (3, 224, 224) and img.dtype == np.uint8
    hwc = obs["images"]["cam_high"].transpose(1, 2, 0)  # the same pixels as LIBERO's (H, W, 3)
    assert np.all(hwc[:28] == 0) and np.all(hwc[196:] == 0)
    assert hwc[112, 50].min() > 200 and hwc[112, 170].max() < 30
    state = obs["state"]
    assert state.shape == (14,) and state.dtype == np.float32
    np.testing.assert_allclose(state[:6], Q, atol=1e-7)
    assert state[6] == pytest.approx(0.02 / 0.035, abs=1e-6)  # ALOHA's normalized gripper: 0 closed .. 1 open
    assert np.all(state[7:] == 0)  # the arm we do not have
    # published: the left arm's 7 of the 14, named for the node, its gripper in our convention
    msg = chunks[0]
    assert list(msg.joint_names) == PIPER_ARM + ["gripper"] and msg.header.frame_id == "base_link"
    _, _, actions, offsets = action_chunk_from_trajectory(msg, PIPER_ARM + ["gripper"])
    answer = policy(obs)["actions"]
    assert actions.shape == (50, 7)
    np.testing.assert_allclose(actions[:, :6], answer[:, :6], atol=1e-12)
    np.testing.assert_allclose(actions[:, 6], 1.0 - 2.0 * answer[:, 6], atol=1e-12)  # 0.25 open-ish -> 0.5
    np.testing.assert_allclose(offsets, 0.02 * np.arange(50), atol=1e-9)
    assert not np.any(np.isclose(actions[..., None], np.array(AlohaPolicy.RIGHT), atol=1e-9))  # nothing of the right arm
    assert rig.node.bad_responses == {} and rig.node.counters["bad_response"] == 0


def test_node_speaks_openpi_droid_to_the_panda(fed_by):
    from trajectory_msgs.msg import JointTrajectory

    from msg_adapters import action_chunk_from_trajectory

    robot, params = _client_params("droid_panda")
    policy = DroidPolicy()
    server, rig = fed_by(policy, robot=robot, **params)
    chunks = rig.record(JointTrajectory, "policy/action_stamped")
    assert wait_until(lambda: len(chunks) >= 2, 20.0), (rig.node.counters, rig.node.bad_responses)
    obs = server.observations[0]
    assert set(obs) == DroidPolicy.KEYS
    for key in ("observation/exterior_image_1_left", "observation/wrist_image_left"):
        assert obs[key].shape == (224, 224, 3) and obs[key].dtype == np.uint8
    np.testing.assert_allclose(obs["observation/joint_position"], PANDA_Q, atol=1e-7)
    # DROID's gripper position: 0 open .. 1 closed (the Panda's fingers: 0 .. 0.04 m open)
    np.testing.assert_allclose(obs["observation/gripper_position"], [1.0 - 0.03 / 0.04], atol=1e-6)
    msg = chunks[0]
    assert list(msg.joint_names) == PANDA_ARM + ["gripper"] and msg.header.frame_id == "panda_link0"
    _, _, actions, offsets = action_chunk_from_trajectory(msg, PANDA_ARM + ["gripper"])
    answer = policy(obs)["actions"]
    assert actions.shape == (10, 8)
    np.testing.assert_allclose(actions[:, :7], 3.0 * answer[:, :7], atol=1e-12)  # rad/s: 0.2 rad per 1/15 s
    np.testing.assert_allclose(actions[:, 7], 2.0 * answer[:, 7] - 1.0, atol=1e-12)  # closed: +1
    np.testing.assert_allclose(offsets, np.arange(10) / 15.0, atol=1e-8)
    assert rig.node.bad_responses == {}


@pytest.mark.parametrize("layout, policy, narrow", [
    pytest.param("aloha_piper", AlohaPolicy, 6, id="aloha_6_of_14"),  # fewer columns than action_indices 0-6 need
    pytest.param("droid_panda", DroidPolicy, 7, id="droid_7_not_8"),  # no indices: exactly 8
])
def test_node_refuses_an_answer_of_the_wrong_width_and_counts_it(fed_by, layout, policy, narrow):
    from diagnostic_msgs.msg import DiagnosticArray
    from trajectory_msgs.msg import JointTrajectory

    robot, params = _client_params(layout)
    bad, good = policy(width=narrow), policy()
    answered = []

    def serve(obs):
        answered.append(len(answered))
        return bad(obs) if len(answered) <= 2 else good(obs)

    server, rig = fed_by(serve, robot=robot, **params)
    chunks = rig.record(JointTrajectory, "policy/action_stamped")
    diags = rig.record(DiagnosticArray, "/diagnostics")
    assert wait_until(lambda: len(chunks) >= 1, 20.0), (rig.node.counters, rig.node.bad_responses)
    n = rig.node.action_size
    assert all(len(p.positions) == n for c in chunks for p in c.points)  # never padded or truncated
    assert rig.node.bad_responses == {"actions_size": 2} and rig.node.counters["bad_response"] == 2
    assert rig.node.counters["connects"] == 1  # the connection is kept: the next answer may be fine
    assert wait_until(lambda: _diag(diags)[2].get("bad_response.actions_size") == 2, 5.0), _diag(diags)


@pytest.mark.parametrize("layout", ["aloha_piper", "droid_panda"])
def test_actionground_node_executes_what_policy_client_publishes(layout):
    """policy_client and actionground_node, each given the layout's file, over DDS: the node
    takes every chunk (by name, in the interface's size) and commands the arm toward the
    server's target."""
    from trajectory_msgs.msg import JointTrajectory

    from node_harness import Harness

    robot, params = _client_params(layout)
    h = Harness(config=f"{robot}.yaml", overrides=_layout(layout, node="actionground_node"))
    if robot == "panda":
        _, h.names, position = FEEDS["panda"]
        h.q = np.array(position)
        h.velocity, h.effort = [0.0] * 9, [0.0] * 9
    h.scene = False  # the server's target alone
    policy = AlohaPolicy() if robot == "piper" else DroidPolicy()
    server = PolicyServer(policy)
    stop = threading.Event()
    rig = None
    try:
        node = h.node
        assert node.counters.received == 0
        h.configure_and_activate()
        assert node.sup.corrector.reader.interface == params["action_interface"]
        rig = ClientRig(server.uri, robot=robot, **params)
        chunks = rig.record(JointTrajectory, "policy/action_stamped")
        threading.Thread(target=_feed, args=(rig, stop), kwargs={"robot": robot, "joint_states": False},
                         daemon=True).start()  # the cameras; the harness publishes joint_states
        c = node.counters
        assert h.wait_for(lambda: len(chunks) >= 3 and c.executed >= 30, 30.0), (c.as_dict(), rig.node.counters)
        assert sum(c.rejected.values()) == 0, c.as_dict()
        assert rig.node.bad_responses == {}
        n = node.robot.n_arm
        q0 = h.q[:n]
        cmds, _ = h.stamped_commands()
        cmd = np.array(cmds[-1][:n])
        if robot == "piper":  # absolute targets: the command closes on the target from the measured joints
            toward = policy.target - q0
        else:  # velocities at the fixed measured joints: the command leads by qd * policy_period
            toward = policy.goal - q0
        assert np.dot(cmd - q0, toward) > 0.2 * np.linalg.norm(cmd - q0) * np.linalg.norm(toward), (cmd, q0, toward)
        assert np.linalg.norm(cmd - q0) > 1e-3, (cmd, q0)
        finger = cmds[-1][n]  # the gripper closes: ALOHA 0.25 open (ours 0.5), DROID 1.0 closed
        assert finger < h.q[n] - 1e-3, (finger, h.q[n])
    finally:
        stop.set()
        if rig is not None:
            rig.close()
        server.stop()
        h.close()


def test_node_waits_for_missing_images_and_stops_on_stop(fed):
    from std_srvs.srv import Trigger
    from trajectory_msgs.msg import JointTrajectory

    server, make = fed
    rig = make(image_topic="camera/nowhere/image_raw")
    chunks = rig.record(JointTrajectory, "policy/action_stamped")
    assert wait_until(lambda: rig.node.waiting.get("observation/image", 0) >= 3, 10.0), rig.node.waiting
    assert chunks == [] and server.observations == []
    cli = rig.peer.create_client(Trigger, "policy_client/stop")
    assert cli.wait_for_service(timeout_sec=5.0)
    fut = cli.call_async(Trigger.Request())
    assert wait_until(fut.done, 5.0) and not rig.node.running


def test_node_refuses_bad_parameters_with_the_name():
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from actionground_ros.nodes.policy_client import PolicyClient

    ctx = Context()
    rclpy.init(context=ctx)
    try:
        for name, value, match in (("state_layout", "eef_pos,speed", "state_layout"),
                                   ("server_uri", "127.0.0.1:8000", "server_uri"),
                                   ("action_indices", "0-7", "names 8 columns; an action of action_interface "
                                                             "ee_delta_normalized on the piper has 7"),
                                   ("action_indices", "0-5,5", "given twice"),
                                   ("action_interface", "joint_torque", "choose one of"),
                                   ("state_indices", "0-3", "state_layout gives 8 values"),
                                   ("state_size", 5, "too short for the 8 state values"),
                                   ("image_layout", "whc", "choose one of hwc, chw"),
                                   ("gripper_scale", 0.0, "must not be 0"),
                                   ("extra_state_layout", "force", "extra_state_layout"),
                                   ("wrist_image_key", "observation/image", "'observation/image' is image_key's too"),
                                   ("image_key", "observation/state.x", "one would hold the other"),
                                   ("image_key", "images..cam_high", "empty segment")):
            with pytest.raises(ValueError, match=match) as err:
                PolicyClient(context=ctx, parameter_overrides=[Parameter(name, value=value)])
            assert [i.parameter for i in err.value.issues] == [name], (name, err.value)
        # with the joint interfaces the size is the robot's: ALOHA's 7 columns are the Piper's, not the Panda's
        with pytest.raises(ValueError, match="joint_velocity on the panda has 8 .panda_joint1, .*gripper"):
            PolicyClient(context=ctx, parameter_overrides=[Parameter("robot", value="panda"),
                                                           Parameter("action_interface", value="joint_velocity"),
                                                           Parameter("action_indices", value="0-6")])
        with pytest.raises(ValueError, match="must be 1 with action_interface ee_absolute"):
            PolicyClient(context=ctx, parameter_overrides=[Parameter("action_interface", value="ee_absolute"),
                                                           Parameter("motion_scale", value=2.0)])
        # several at once: one error names them all (a range, a cross-check, the robot's choice)
        with pytest.raises(ValueError) as err:
            PolicyClient(context=ctx, parameter_overrides=[
                Parameter("robot", value="ur5"), Parameter("server_uri", value="127.0.0.1:8000"),
                Parameter("reconnect_backoff_min", value=1000.0)])
        assert [i.parameter for i in err.value.issues] == ["reconnect_backoff_min", "robot", "server_uri"]
    finally:
        rclpy.shutdown(context=ctx)
