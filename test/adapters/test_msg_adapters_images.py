"""msg_adapters for cameras and policy-server chunks: image_rgb8 / rgb_from_image,
camera_info, action_trajectory (the inverse of action_chunk_from_trajectory)."""

import numpy as np
import pytest
from sensor_msgs.msg import Image

from msg_adapters import (ACTION_NAMES, AdapterError, action_chunk_from_trajectory, action_trajectory, camera_info,
                          image_rgb8, rgb_from_image, time_from_sec)

PX = np.arange(4 * 5 * 3, dtype=np.uint8).reshape(4, 5, 3)


def test_rgb8_round_trip_keeps_rows_top_first():
    msg = image_rgb8(PX, "front_camera_optical_frame", time_from_sec(2.5))
    assert (msg.encoding, msg.width, msg.height, msg.step, msg.is_bigendian) == ("rgb8", 5, 4, 15, 0)
    stamp, back = rgb_from_image(msg)
    assert stamp == 2.5 and np.array_equal(back, PX)


@pytest.mark.parametrize("encoding, make", [
    ("bgr8", lambda p: p[:, :, ::-1]),
    ("rgba8", lambda p: np.concatenate([p, np.full(p.shape[:2] + (1,), 255, np.uint8)], axis=2)),
    ("bgra8", lambda p: np.concatenate([p[:, :, ::-1], np.zeros(p.shape[:2] + (1,), np.uint8)], axis=2)),
])
def test_other_encodings_and_padded_rows_read_as_rgb(encoding, make):
    raw = make(PX)
    ch = raw.shape[2]
    padded = np.zeros((4, 5 * ch + 3), np.uint8)  # step longer than a row: 3 bytes of padding
    padded[:, : 5 * ch] = raw.reshape(4, -1)
    msg = Image(height=4, width=5, encoding=encoding, step=5 * ch + 3, data=padded.tobytes())
    assert np.array_equal(rgb_from_image(msg)[1], PX)


def test_mono8_becomes_grey_rgb():
    msg = Image(height=2, width=2, encoding="mono8", step=2, data=bytes([0, 10, 20, 30]))
    assert rgb_from_image(msg)[1][1, 1].tolist() == [30, 30, 30]


@pytest.mark.parametrize("msg, reason", [
    (Image(height=2, width=2, encoding="16UC1", step=4, data=bytes(8)), "bad_encoding"),
    (Image(height=2, width=2, encoding="rgb8", step=6, data=bytes(11)), "wrong_size"),
    (Image(height=2, width=2, encoding="rgb8", step=5, data=bytes(12)), "wrong_size"),
    (Image(height=0, width=2, encoding="rgb8", step=6, data=bytes()), "wrong_size"),
])
def test_bad_images_are_refused_with_a_reason(msg, reason):
    with pytest.raises(AdapterError) as e:
        rgb_from_image(msg)
    assert e.value.reason == reason


def test_image_builder_refuses_what_a_consumer_could_not_read():
    for bad, reason in ((PX[..., :2], "wrong_size"), (PX.astype(np.float32), "wrong_type")):
        with pytest.raises(AdapterError) as e:
            image_rgb8(bad, "f", time_from_sec(0.0))
        assert e.value.reason == reason


def test_camera_info_and_chunk_round_trip():
    ci = camera_info(64, 48, [50, 0, 31.5, 0, 50, 23.5, 0, 0, 1], [50, 0, 31.5, 0, 0, 50, 23.5, 0, 0, 0, 1, 0],
                     "wrist_camera_optical_frame", time_from_sec(1.0))
    assert (ci.width, ci.height, list(ci.d), ci.distortion_model) == (64, 48, [0.0] * 5, "plumb_bob")
    with pytest.raises(AdapterError):
        camera_info(64, 48, [50.0] * 8, [0.0] * 12, "f", time_from_sec(1.0))
    chunk = np.random.default_rng(1).normal(size=(6, 7))
    msg = action_trajectory(chunk, 0.05, "base_link", time_from_sec(12.25))
    stamp, frame, actions, offsets = action_chunk_from_trajectory(msg)
    assert tuple(msg.joint_names) == ACTION_NAMES and (stamp, frame) == (12.25, "base_link")
    np.testing.assert_array_equal(actions, chunk)
    np.testing.assert_allclose(offsets, 0.05 * np.arange(6), atol=1e-9)
    for bad in (np.zeros((0, 7)), np.zeros((2, 6)), np.full((2, 7), np.inf)):
        with pytest.raises(AdapterError):
            action_trajectory(bad, 0.05, "base_link", time_from_sec(1.0))
    with pytest.raises(AdapterError) as e:
        action_trajectory(chunk, 0.0, "base_link", time_from_sec(1.0))
    assert e.value.reason == "bad_timing"


def test_a_chunk_of_another_interface_carries_its_names_and_size():
    from actionground_ros.core.interfaces import action_names

    names = action_names("joint_velocity", "rotvec", [f"panda_joint{i}" for i in range(1, 8)])
    chunk = np.random.default_rng(2).normal(size=(4, 8))
    msg = action_trajectory(chunk, 1 / 15, "panda_link0", time_from_sec(3.5), names)
    assert list(msg.joint_names) == list(names) and all(len(p.positions) == 8 for p in msg.points)
    _, _, actions, offsets = action_chunk_from_trajectory(msg, names)
    np.testing.assert_array_equal(actions, chunk)
    np.testing.assert_allclose(offsets, np.arange(4) / 15, atol=1e-9)
    with pytest.raises(AdapterError) as e:  # 7 values named by 8
        action_trajectory(chunk[:, :7], 1 / 15, "panda_link0", time_from_sec(3.5), names)
    assert e.value.reason == "wrong_size"
