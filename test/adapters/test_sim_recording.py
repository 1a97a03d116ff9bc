"""actionground_ros.sim.recording: rosbag2 (MCAP) bags written, then read back with rosbags'
AnyReader and with the mcap library (a second, independent standard reader)."""

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

pytest.importorskip("rosbags")

from actionground_ros.sim.episode import EpisodeLog  # noqa: E402
from actionground_ros.sim.recording import (EPISODE_TOPICS, PHASE_NAMES, BagWriter, debug_values,  # noqa: E402
                                            read_bag, write_episode_bag)

DT = 0.05
K = 30


def make_log(mode="actionground_el", steps=K, residual=True) -> EpisodeLog:
    rng = np.random.default_rng(7)
    t = 1.5 + np.arange(steps) * DT  # sim time does not start at 0
    raw = rng.normal(size=(steps, 7))
    ref = raw * 0.95 + 0.01
    tcp = np.stack([0.1 * np.cos(2 * t), 0.1 * np.sin(2 * t), 0.1 + 0.02 * t], axis=1)
    return EpisodeLog(
        robot="piper", mode=mode, layout=3, seed=11, policy="noise0.2", policy_period=DT, t=t,
        raw_action=raw, refined_action=ref, tcp=tcp, tcp_raw_goal=tcp + 0.05 * raw[:, :3],
        tcp_refined_goal=tcp + 0.05 * ref[:, :3],
        phase=np.minimum(np.arange(steps) * 4 // steps, 3).astype(int),
        residual_norm=(0.5 + rng.random(steps)) if residual else np.full(steps, np.nan),
        overhead_us=20 + rng.random(steps), object_position=tcp - [0.0, 0.0, 0.04],
        target_position=np.array([0.0, 0.3, 0.0]), success=True, steps=steps, completed_step=steps - 2,
        metrics={"success": 1.0, "stability": 0.9, "precision": 0.8, "efficiency": 0.7})


def _ns(t):
    return int(round(t * 1e9))


@pytest.fixture(scope="module")
def episode_bag(tmp_path_factory):
    log = make_log()
    path = write_episode_bag(log, tmp_path_factory.mktemp("bags") / "episode")
    return log, path


def test_episode_bag_round_trip_field_by_field(episode_bag):
    log, path = episode_bag
    topics = read_bag(path)
    assert set(topics) == {name for name, _ in EPISODE_TOPICS.values()}
    for name, msgs in topics.items():
        assert len(msgs) == K, name
        assert [s for s, _ in msgs] == [_ns(t) for t in log.t], name
    for k in range(K):
        stamp = _ns(log.t[k])
        (_, raw), (_, ref) = topics["/policy/action"][k], topics["/actionground/refined_action"][k]
        assert raw.__msgtype__ == "std_msgs/msg/Float64MultiArray"
        np.testing.assert_array_equal(raw.data, log.raw_action[k])  # float64: bit-exact
        np.testing.assert_array_equal(ref.data, log.refined_action[k])
        for topic, arr in (("/eval/tcp", log.tcp), ("/eval/tcp_raw_goal", log.tcp_raw_goal),
                           ("/eval/tcp_refined_goal", log.tcp_refined_goal)):
            _, m = topics[topic][k]
            assert m.__msgtype__ == "geometry_msgs/msg/PointStamped"
            assert (m.point.x, m.point.y, m.point.z) == tuple(arr[k])
            assert m.header.frame_id == "base_link"
            assert m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec == stamp
        _, obj = topics["/scene/object_pose"][k]
        p = obj.pose.position
        assert (p.x, p.y, p.z) == tuple(log.object_position[k])
        assert obj.pose.orientation.w == 1.0
        _, tgt = topics["/scene/target_pose"][k]
        assert (tgt.pose.position.x, tgt.pose.position.y, tgt.pose.position.z) == tuple(log.target_position)
        _, dbg = topics["/actionground/debug"][k]
        v = debug_values(dbg)
        assert dbg.name == "actionground/step" and dbg.level == 0
        assert v["phase"] == PHASE_NAMES[int(log.phase[k])]
        assert float(v["residual_norm"]) == pytest.approx(log.residual_norm[k], rel=1e-5)
        assert float(v["compute_time_us"]) == pytest.approx(log.overhead_us[k], rel=1e-5)
        np.testing.assert_allclose(json.loads(v["raw_action"]), log.raw_action[k], rtol=1e-5)


def test_metadata_lists_topics_counts_and_types(episode_bag):
    log, path = episode_bag
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap"
    assert meta["version"] == 9
    assert meta["message_count"] == K * len(EPISODE_TOPICS)
    (rel,) = meta["relative_file_paths"]
    assert rel.endswith(".mcap") and (path / rel).is_file()
    listed = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    assert set(listed) == {name for name, _ in EPISODE_TOPICS.values()}
    for name, msgtype in EPISODE_TOPICS.values():
        assert listed[name]["message_count"] == K
        assert listed[name]["topic_metadata"]["type"] == msgtype
        assert listed[name]["topic_metadata"]["serialization_format"] == "cdr"
        assert listed[name]["topic_metadata"]["type_description_hash"].startswith("RIHS01_")
    assert meta["starting_time"]["nanoseconds_since_epoch"] == _ns(log.t[0])
    assert meta["duration"]["nanoseconds"] == _ns(log.t[-1]) - _ns(log.t[0])
    episode = json.loads(meta["custom_data"]["actionground/episode"])
    assert episode["mode"] == "actionground_el" and episode["label"] == log.label
    assert episode["metrics"]["precision"] == 0.8


def test_mcap_library_reads_the_bag(episode_bag):
    mcap_reader = pytest.importorskip("mcap.reader")
    log, path = episode_bag
    (mcap_file,) = path.glob("*.mcap")
    with mcap_file.open("rb") as f:
        reader = mcap_reader.make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == {name for name, _ in EPISODE_TOPICS.values()}
        for name, msgtype in EPISODE_TOPICS.values():
            schema = summary.schemas[channels[name].schema_id]
            assert schema.name == msgtype and schema.encoding == "ros2msg" and schema.data
            assert channels[name].message_encoding == "cdr"
        assert summary.statistics.message_count == K * len(EPISODE_TOPICS)
        n = sum(1 for _ in reader.iter_messages())
    assert n == K * len(EPISODE_TOPICS)

    decoder = pytest.importorskip("mcap_ros2.decoder")
    with mcap_file.open("rb") as f:
        reader = mcap_reader.make_reader(f, decoder_factories=[decoder.DecoderFactory()])
        raw = [(m.log_time, d) for _, _, m, d in reader.iter_decoded_messages(topics=["/policy/action"])]
        tcp = [d for _, _, _, d in reader.iter_decoded_messages(topics=["/eval/tcp"])]
    assert [s for s, _ in raw] == [_ns(t) for t in log.t]
    for k, (_, d) in enumerate(raw):
        assert list(d.data) == list(log.raw_action[k])
    assert [(d.point.x, d.point.y, d.point.z) for d in tcp] == [tuple(p) for p in log.tcp]


def test_topic_selection_and_nan_residual(tmp_path):
    log = make_log(mode="baseline", residual=False, steps=5)
    path = write_episode_bag(log, tmp_path / "b", topics={"tcp": "/my/tcp", "debug": "", "target_pose": None})
    topics = read_bag(path)
    assert "/my/tcp" in topics and "/eval/tcp" not in topics
    assert "/actionground/debug" not in topics and "/scene/target_pose" not in topics
    with pytest.raises(KeyError):
        write_episode_bag(log, tmp_path / "c", topics={"nope": "/x"})
    # NaN residual: empty value, as the live debug topic writes it
    path = write_episode_bag(log, tmp_path / "d")
    v = debug_values(read_bag(path)["/actionground/debug"][0][1])
    assert v["residual_norm"] == ""


def test_one_step_and_empty_episodes(tmp_path):
    one = write_episode_bag(make_log(steps=1), tmp_path / "one")
    assert all(len(m) == 1 for m in read_bag(one).values())
    empty = EpisodeLog(robot="piper", mode="baseline", layout=0, seed=0, policy="expert", policy_period=DT)
    path = write_episode_bag(empty, tmp_path / "empty")
    topics = read_bag(path)
    assert set(topics) == {name for name, _ in EPISODE_TOPICS.values()}
    assert all(m == [] for m in topics.values())


def test_rclpy_joint_state_round_trip(tmp_path):
    """Bytes from rclpy.serialization (as the live system records them) through BagWriter and
    back into an equal rclpy message; no rclpy context is started."""
    serialization = pytest.importorskip("rclpy.serialization")
    sensor_msgs = pytest.importorskip("sensor_msgs.msg")
    JointState = sensor_msgs.JointState

    msgs = []
    for i in range(5):
        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = 100 + i, 250_000_000
        m.header.frame_id = "base_link"
        m.name = [f"joint{j}" for j in range(1, 7)] + ["gripper"]
        m.position = [0.1 * i + 0.01 * j for j in range(7)]
        m.velocity = [0.5 * j for j in range(7)]
        m.effort = [] if i % 2 else [1.0] * 7
        msgs.append(m)
    blobs = [serialization.serialize_message(m) for m in msgs]
    stamps = [(100 + i) * 10 ** 9 + 250_000_000 for i in range(5)]

    path = tmp_path / "js"
    with BagWriter(path) as bag:
        bag.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        for blob, stamp in zip(blobs, stamps):
            bag.write("/joint_states", blob, stamp)
        assert bag.counts == {"/joint_states": 5}

    raw = read_bag(path, raw=True)["/joint_states"]
    assert [s for s, _ in raw] == stamps
    for (_, data), blob, m in zip(raw, blobs, msgs):
        assert blob.startswith(data)  # the message's bytes as given (only a size-estimate tail cut)
        back = serialization.deserialize_message(data, JointState)
        assert back == m
    decoded = read_bag(path)["/joint_states"]
    for (_, d), m in zip(decoded, msgs):
        assert list(d.name) == list(m.name)
        np.testing.assert_array_equal(d.position, m.position)
        np.testing.assert_array_equal(d.velocity, m.velocity)
        np.testing.assert_array_equal(d.effort, m.effort)
        assert (d.header.stamp.sec, d.header.stamp.nanosec) == (m.header.stamp.sec, m.header.stamp.nanosec)


def test_untrimmed_writes_bytes_exactly(tmp_path):
    serialization = pytest.importorskip("rclpy.serialization")
    std_msgs = pytest.importorskip("std_msgs.msg")
    m = std_msgs.Float64MultiArray(data=[1.0, 2.5, -3.0])
    blob = serialization.serialize_message(m)
    with BagWriter(tmp_path / "x", trim_cdr=False) as bag:
        bag.add_topic("/policy/action", "std_msgs/msg/Float64MultiArray")
        bag.write("/policy/action", blob, 5)
    ((stamp, data),) = read_bag(tmp_path / "x", raw=True)["/policy/action"]
    assert (stamp, data) == (5, blob)
    assert serialization.deserialize_message(data, std_msgs.Float64MultiArray) == m


def test_custom_message_type_is_readable_from_the_embedded_schema(tmp_path):
    path = tmp_path / "custom"
    with BagWriter(path) as bag:
        bag.add_topic("/eval/score", "actionground_eval/msg/Score",
                      msgdef="string mode\nfloat64 value\nstd_msgs/Header header\n")
        Score = bag.typestore.types["actionground_eval/msg/Score"]
        Header = bag.typestore.types["std_msgs/msg/Header"]
        Time = bag.typestore.types["builtin_interfaces/msg/Time"]
        bag.write_message("/eval/score", Score(mode="temporal", value=0.25,
                                               header=Header(stamp=Time(sec=1, nanosec=2), frame_id="f")), 7)
    ((stamp, msg),) = read_bag(path)["/eval/score"]  # AnyReader decodes with the bag's own schema
    assert stamp == 7 and msg.mode == "temporal" and msg.value == 0.25 and msg.header.frame_id == "f"


def test_writer_errors_and_close_on_exception(tmp_path):
    path = tmp_path / "e"
    with pytest.raises(RuntimeError, match="boom"):
        with BagWriter(path) as bag:
            bag.add_topic("/a", "std_msgs/msg/String")
            bag.write_message("/a", bag.typestore.types["std_msgs/msg/String"](data="kept"), 1)
            raise RuntimeError("boom")
    assert read_bag(path)["/a"][0][1].data == "kept"  # closed, not aborted
    with pytest.raises(FileExistsError):
        BagWriter(path).open()
    with BagWriter(path, overwrite=True) as bag:  # replaces a bag
        bag.add_topic("/b", "std_msgs/msg/String")
        with pytest.raises(KeyError):
            bag.write("/nope", b"\x00\x01\x00\x00", 0)
        with pytest.raises(ValueError, match="do not decode"):
            bag.write("/b", b"\x00\x01\x00\x00\xff\xff", 0)
        with pytest.raises(ValueError, match="not CDR"):
            bag.write("/b", b"xy", 0)
        with pytest.raises(ValueError, match="negative"):
            bag.write("/b", b"\x00\x01\x00\x00\x01\x00\x00\x00\x00\x00\x00\x00", -1)
        with pytest.raises(ValueError):
            bag.add_topic("/b", "std_msgs/msg/Float64")
        with pytest.raises(KeyError):
            bag.add_topic("/c", "no_pkg/msg/Missing")
    with pytest.raises(RuntimeError, match="closed"):
        bag.write_message("/b", bag.typestore.types["std_msgs/msg/String"](data="late"), 1)
    assert set(read_bag(path)) == {"/b"}
    other = tmp_path / "not_a_bag"
    other.mkdir()
    (other / "important.txt").write_text("x")
    with pytest.raises(FileExistsError):
        BagWriter(other, overwrite=True).open()
    assert (other / "important.txt").exists()


def test_compressed_bag_reads_back(tmp_path):
    log = make_log(steps=10)
    path = write_episode_bag(log, tmp_path / "z", compress=True)
    topics = read_bag(path)
    np.testing.assert_array_equal(topics["/policy/action"][9][1].data, log.raw_action[9])


def test_episode_bag_needs_no_rclpy(tmp_path):
    code = ("import sys, numpy as np\n"
            "from actionground_ros.sim.episode import EpisodeLog\n"
            "from actionground_ros.sim.recording import write_episode_bag, read_bag\n"
            "log = EpisodeLog(robot='piper', mode='baseline', layout=0, seed=0, policy='expert', "
            "policy_period=0.05, t=np.arange(3) * 0.05, tcp=np.zeros((3, 3)), phase=np.zeros(3, int))\n"
            f"p = write_episode_bag(log, {str(tmp_path / 'n')!r})\n"
            "assert len(read_bag(p)['/eval/tcp']) == 3\n"
            "sys.exit(1 if 'rclpy' in sys.modules else 0)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr


def test_writes_from_several_threads(tmp_path):
    import threading

    path = tmp_path / "threads"
    with BagWriter(path) as bag:
        String = bag.typestore.types["std_msgs/msg/String"]
        for i in range(4):
            bag.add_topic(f"/t{i}", "std_msgs/msg/String")

        def run(i):
            for k in range(50):
                bag.write(f"/t{i}", bytes(bag.typestore.serialize_cdr(String(data=f"{i}:{k}"), "std_msgs/msg/String")),
                          1000 * k + i)

        threads = [threading.Thread(target=run, args=(i,)) for i in range(4)]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        assert bag.counts == {f"/t{i}": 50 for i in range(4)}
    topics = read_bag(path)
    for i in range(4):
        assert [m.data for _, m in topics[f"/t{i}"]] == [f"{i}:{k}" for k in range(50)]


def test_type_hashes_match_the_installed_jazzy_interfaces(episode_bag):
    """metadata.yaml's RIHS01 hashes equal those rosidl generated for the installed ROS 2
    Jazzy messages (share/<pkg>/msg/<Type>.json), so ros2 bag sees the types it knows."""
    from pathlib import Path

    _, path = episode_bag
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    checked = 0
    for t in meta["topics_with_message_count"]:
        msgtype = t["topic_metadata"]["type"]
        pkg, _, name = msgtype.split("/")
        desc = Path(sys.prefix) / "share" / pkg / "msg" / f"{name}.json"
        if not desc.is_file():
            continue
        hashes = {h["type_name"]: h["hash_string"] for h in json.loads(desc.read_text())["type_hashes"]}
        assert t["topic_metadata"]["type_description_hash"] == hashes[msgtype], msgtype
        checked += 1
    if not checked:
        pytest.skip("no ROS 2 interface descriptions installed in this environment")


def test_episode_debug_values_are_formatted_as_the_live_node_formats_them():
    # sim.recording stays below msg_adapters (the 'sim' extra has no ROS messages), so it keeps a
    # copy of the debug record's number format; this keeps the copy equal to msg_adapters' own.
    convert = pytest.importorskip("msg_adapters.convert")
    from actionground_ros.sim import recording

    for v in (0.1, 1e-7, -123456.789, float("nan"), float("inf"), 3, "ok", "",
              np.array([0.1, -2.5e-9, 1e6]), np.zeros(0)):
        assert recording._fmt(v) == convert._fmt(v), v
