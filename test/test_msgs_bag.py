"""Message conventions (both resolvers), CDR interop rosbags <-> rclpy, MCAP writing and reading.

Values are compared after decoding, never as bytes: Fast CDR leaves alignment padding
uninitialised.
"""

from __future__ import annotations

import array
import dataclasses
import math
import os
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from slip_ukf_ros.bag import mcap_scan
from slip_ukf_ros.bag import reader as rd  # noqa: E402
from slip_ukf_ros.bag.writer import BagWriter, McapFileWriter  # noqa: E402
from slip_ukf_ros.wire import msgs  # noqa: E402

rclpy_serialization = pytest.importorskip("rclpy.serialization")

RB = msgs.rosbags_resolver()
RC = msgs.rclpy_resolver()


# --------------------------------------------------------------------------- helpers


def plain(m):
    """Decoded field values of any message kind (rosbags, rclpy, mcap_ros2) as plain Python."""
    if isinstance(m, (bytes, bytearray)) and len(m) == 1:  # rclpy 'byte'
        return m[0]
    if isinstance(m, (bool, np.bool_)):
        return bool(m)
    if isinstance(m, (int, np.integer)):
        return int(m)
    if isinstance(m, (float, np.floating)):
        return "nan" if math.isnan(m) else float(m)
    if isinstance(m, str):
        return m
    if isinstance(m, (np.ndarray, array.array, list, tuple)):
        return [plain(x) for x in m]
    if hasattr(type(m), "get_fields_and_field_types"):  # rclpy
        names = list(m.get_fields_and_field_types())
    elif dataclasses.is_dataclass(m):  # rosbags
        # (rosbags declares constants and __msgtype__ as string 'ClassVar[...]' annotations)
        names = [f.name for f in dataclasses.fields(m) if not (f.name.startswith("__") or f.name.isupper())]
    elif hasattr(type(m), "__slots__"):  # mcap_ros2 dynamic classes
        names = list(type(m).__slots__)
    else:
        raise TypeError(f"cannot take apart {type(m)}")
    return {n: plain(getattr(m, n)) for n in names}


def sample_messages(T, t: float = 12.345678901):
    """One message of every topic, edge cases included (torso NaN, masks, negative angles)."""
    P = np.arange(49.0).reshape(7, 7) * 1e-3
    P = P + P.T
    return [
        ("/clock", msgs.clock(T, t)),
        ("/odom", msgs.odometry(T, t, (1.0, -2.0, -3.0), pose_cov3x3=np.diag([1e-4, 2e-4, 3e-4]))),
        ("/joint_states", msgs.measured_joint_states(T, t, (4.5, -4.25), torso=0.15)),
        ("/wheel_left/torque", msgs.wheel_torques(T, t, (1.5, -2.5))[0]),
        ("/wheel_right/torque", msgs.wheel_torques(T, t, (1.5, -2.5))[1]),
        ("/reference", msgs.odometry(T, t, (0.5, 0.25, 3.0), (0.4, -0.1))),
        ("/reference_path", msgs.path(T, 0.0, np.array([[0, 0, 0], [1, 0.5, 0.1], [2, 1, -0.2]]))),
        ("/slip_ukf/odom", msgs.odometry(T, t, (1, 2, 0.3), (0.5, 0.05), P[:3, :3], np.eye(2) * 1e-3)),
        ("/slip_ukf/slip", msgs.slip_estimate(T, t, (0.1, -0.2), (1e-3, 2e-3))),
        ("/slip_ukf/joint_states", msgs.joint_state(T, t, msgs.WHEEL_JOINTS, velocity=(5.0, 5.1))),
        ("/slip_ukf/covariance", msgs.covariance_array(T, P)),
        ("/ground_truth/odom", msgs.odometry(T, t, (1, 2, 0.3), (0.5, 0.05))),
        ("/ground_truth/slip", msgs.true_slip(T, t, (0.1, 0.3), (False, True))),
        (
            "/ground_truth/joint_states",
            msgs.joint_state(T, t, msgs.WHEEL_JOINTS, velocity=(5.0, 5.1), effort=(0.01, -0.02)),
        ),
        (
            "/diagnostics",
            msgs.diagnostics(T, t, "estimator", 1, "NIS high", {"nis": 7.25, "misses": 3, "mode": "lock-step"}),
        ),
    ]


def step_messages(T, k: int, dt: float = 0.01):
    """The per-step messages of a synthetic run; values are functions of k (checked later)."""
    t = k * dt
    q = (0.5 * t, 0.1 * math.sin(t), 0.05 * t)
    yield "/clock", msgs.clock(T, t)
    yield "/odom", msgs.odometry(T, t, q, pose_cov3x3=np.eye(3) * 1e-4)
    yield "/joint_states", msgs.measured_joint_states(T, t, (5.0 + t, 5.1))
    left, right = msgs.wheel_torques(T, t, (1.0 + t, -1.0 - t))
    yield "/wheel_left/torque", left
    yield "/wheel_right/torque", right
    yield "/reference", msgs.odometry(T, t, q, (0.5, 0.05))
    yield "/slip_ukf/odom", msgs.odometry(T, t, q, (0.5, 0.05), np.eye(3) * k, np.eye(2))
    yield "/slip_ukf/slip", msgs.slip_estimate(T, t, (0.1, 0.001 * k), (1e-3, 2e-3))
    yield "/slip_ukf/joint_states", msgs.joint_state(T, t, msgs.WHEEL_JOINTS, velocity=(5.0, 5.1))
    yield "/slip_ukf/covariance", msgs.covariance_array(T, np.eye(7) * k)
    yield "/ground_truth/odom", msgs.odometry(T, t, q, (0.5, 0.05))
    yield "/ground_truth/slip", msgs.true_slip(T, t, (0.2, 0.3), (k % 3 != 0, True))
    yield (
        "/ground_truth/joint_states",
        msgs.joint_state(T, t, msgs.WHEEL_JOINTS, velocity=(5.0, 5.1), effort=(0.01, 0.02)),
    )
    if k % 100 == 0:
        yield "/diagnostics", msgs.diagnostics(T, t, "plant", 0, "ok", {"step": k})


def write_run(writer, steps: int, T=RB) -> dict[str, int]:
    counts: dict[str, int] = {}
    with writer as w:
        for topic in msgs.TOPICS:
            w.add_topic(topic)
        w.write("/reference_path", 0, msgs.path(T, 0.0, np.zeros((10, 3))))
        counts["/reference_path"] = 1
        for k in range(steps):
            for topic, msg in step_messages(T, k):
                w.write(topic, msgs.to_ns(k * 0.01), msg)
                counts[topic] = counts.get(topic, 0) + 1
    assert w.message_counts() == {**{t: 0 for t in msgs.TOPICS}, **counts}
    return counts


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The same 400-step run (several chunks) as a rosbag2 directory with zstd chunks, one
    with plain chunks, and a bare file: (bag, bare, counts, bag_plain)."""
    base = tmp_path_factory.mktemp("runs")
    bag, bare, plain_bag = base / "bag", base / "run.mcap", base / "plain"
    counts = write_run(BagWriter(bag), 400)
    assert write_run(BagWriter(plain_bag, compression=""), 400) == counts
    assert write_run(McapFileWriter(bare, chunk_size=128 * 1024), 400) == counts
    return bag, bare, counts, plain_bag


# --------------------------------------------------------------------------- messages


def test_topic_table_is_complete():
    assert msgs.TOPICS["/slip_ukf/covariance"] == "std_msgs/msg/Float64MultiArray"
    assert len(msgs.TOPICS) == 19
    assert msgs.TOPICS["/slip_ukf/applied_torque"] == "sensor_msgs/msg/JointState"  # the plant's
    assert msgs.TOPICS["/slip_ukf/nis"] == "geometry_msgs/msg/Vector3Stamped"  # NIS on its own topic
    assert msgs.TOPICS[msgs.RUN_CONTROL] == "diagnostic_msgs/msg/DiagnosticArray"  # run control off /diagnostics
    for typename in msgs.TOPICS.values():
        assert RB(typename).__msgtype__ == typename
        assert RC(typename).__name__ == typename.rsplit("/", 1)[1]


def test_builders_identical_for_both_resolvers():
    for (topic, a), (_, b) in zip(sample_messages(RB), sample_messages(RC), strict=True):
        assert type(a).__msgtype__ == msgs.TOPICS[topic]
        assert plain(a) == plain(b), topic


def test_conventions():
    T = RB
    odo = msgs.odometry(T, 1.25, (1.0, 2.0, -3.0), (0.5, 0.1), np.diag([1.0, 2.0, 3.0]), np.eye(2))
    t, pose, twist, pcov = msgs.odometry_to_arrays(odo)
    assert t == 1.25 and np.allclose(pose, (1, 2, -3)) and np.allclose(twist, (0.5, 0.1))
    assert np.allclose(pcov, np.diag([1.0, 2.0, 3.0]))
    cov = np.asarray(odo.pose.covariance).reshape(6, 6)
    assert cov[5, 5] == 3.0 and cov[2, 2] == cov[3, 3] == cov[4, 4] == msgs.UNOBSERVED_VARIANCE
    assert odo.header.frame_id == "odom" and odo.child_frame_id == "base_link"
    assert np.all(np.asarray(msgs.odometry(T, 0, (0, 0, 0)).pose.covariance) == 0)
    # stamps: integer-ns rounding, nanosec in [0, 1e9)
    assert (msgs.stamp(T, 0.3).sec, msgs.stamp(T, 0.3).nanosec) == (0, 300_000_000)
    assert (msgs.stamp(T, 1.9999999999).sec, msgs.stamp(T, 1.9999999999).nanosec) == (2, 0)
    st = msgs.stamp(T, -0.25)
    assert (st.sec, st.nanosec) == (-1, 750_000_000) and msgs.stamp_to_sec(st) == -0.25
    # wrench: torque.y only
    w = msgs.wrench(T, 0, "wheel_left_link", 2.5)
    assert msgs.wrench_axle_torque(w) == 2.5 and w.header.frame_id == "wheel_left_link"
    assert plain(w.wrench)["force"] == {"x": 0.0, "y": 0.0, "z": 0.0}
    # slip: position = i, velocity = variance; ground-truth mask = name list, never NaN
    s = msgs.slip_estimate(T, 0, (0.1, 0.2), (0.01, 0.02))
    d = msgs.joint_state_to_dict(s)
    assert d["wheel_left_joint"][:2] == (0.1, 0.01) and math.isnan(d["wheel_left_joint"][2])
    g = msgs.true_slip(T, 0, (0.1, 0.2), (True, False))
    assert list(g.name) == ["wheel_left_joint"] and list(g.position) == [0.1]
    assert len(g.velocity) == len(g.effort) == 0
    assert np.isnan(msgs.wheel_arrays(g, "position")).tolist() == [False, True]
    none = msgs.true_slip(T, 0, (0.1, 0.2), (False, False))
    assert list(none.name) == [] and len(none.position) == 0
    # covariance round trip and layout
    P = np.random.default_rng(1).normal(size=(7, 7))
    c = msgs.covariance_array(T, P)
    assert [(d.label, d.size, d.stride) for d in c.layout.dim] == [("row", 7, 49), ("col", 7, 7)]
    assert np.array_equal(msgs.covariance_from_array(c), P)
    with pytest.raises(ValueError):
        msgs.joint_state(T, 0, msgs.WHEEL_JOINTS, velocity=(1.0,))


def test_yaw_quaternion_round_trip():
    for yaw in np.linspace(-math.pi + 1e-9, math.pi, 13):
        odo = msgs.odometry(RC, 0, (0, 0, yaw))
        assert msgs.odometry_to_arrays(odo)[1][2] == pytest.approx(yaw, abs=1e-12)


# --------------------------------------------------------------------------- CDR interop


def test_cdr_rosbags_to_rclpy_and_back():
    ts = RB.typestore
    for (topic, rb), (_, rc) in zip(sample_messages(RB), sample_messages(RC), strict=True):
        typename = msgs.TOPICS[topic]
        from_rosbags = rclpy_serialization.deserialize_message(bytes(ts.serialize_cdr(rb, typename)), RC(typename))
        assert plain(from_rosbags) == plain(rb), topic
        from_rclpy = rd.deserialize_cdr(ts, rclpy_serialization.serialize_message(rc), typename)
        assert plain(from_rclpy) == plain(rc), topic


def test_rclpy_joint_state_padding_is_tolerated_and_trimmed(tmp_path):
    """rclpy's serialize_message leaves trailing bytes after a JointState with empty float64[]
    fields; rosbags' strict deserialize_cdr rejects them, our reader accepts them and BagWriter
    cuts them, so that any rosbags reader of our bags works."""
    from rosbags.highlevel import AnyReader
    from rosbags.serde import SerdeError

    ts = RB.typestore
    msg = msgs.joint_state(RC, 1.0, msgs.WHEEL_JOINTS, velocity=(4.5, -4.25))
    raw = rclpy_serialization.serialize_message(msg)
    clean = bytes(
        ts.serialize_cdr(
            msgs.joint_state(RB, 1.0, msgs.WHEEL_JOINTS, velocity=(4.5, -4.25)), "sensor_msgs/msg/JointState"
        )
    )
    assert len(raw) > len(clean) + 3
    with pytest.raises(SerdeError):
        ts.deserialize_cdr(raw, "sensor_msgs/msg/JointState")
    decoded, end = rd.decode_cdr(ts, raw, "sensor_msgs/msg/JointState")
    assert end == len(clean) and plain(decoded) == plain(msg)
    with BagWriter(tmp_path / "bag") as w:
        w.write("/joint_states", 1, raw)
        with pytest.raises(TypeError):
            w.write("/joint_states", 2, raw[:20])
        with pytest.raises(TypeError):
            w.write("/joint_states", 2, msgs.clock(RC, 0.0))
    with AnyReader([tmp_path / "bag"]) as r:
        ((conn, _t, data),) = r.messages()
        assert plain(r.deserialize(data, conn.msgtype)) == plain(msg)


def test_rclpy_raw_bytes_in_bag_read_by_anyreader_and_mcap(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    written = sample_messages(RC)
    with BagWriter(tmp_path / "bag") as w:
        for k, (topic, msg) in enumerate(written):
            # raw CDR as a raw=True subscription delivers it; every other one as an rclpy object
            data = rclpy_serialization.serialize_message(msg) if k % 2 == 0 else msg
            w.write(topic, 1000 + k, data)
    expected = {topic: plain(msg) for topic, msg in written}

    for reader in ("rosbags", "scan"):
        got = {topic: plain(msg) for topic, _t, msg in rd.open_messages(tmp_path / "bag", reader=reader)}
        assert got == expected, reader

    with mcap_scan.mcap_file(tmp_path / "bag").open("rb") as f:
        mr = make_reader(f, decoder_factories=[DecoderFactory()])
        header = mr.get_header()
        assert header.profile == "ros2"
        summary = mr.get_summary()
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        got = {ch.topic: plain(msg) for _s, ch, _m, msg in mr.iter_decoded_messages()}
    assert got == expected


# --------------------------------------------------------------------------- bags


def test_bag_layout_and_counts(runs):
    from rosbags.highlevel import AnyReader
    from ruamel.yaml import YAML

    bag, bare, counts, plain_bag = runs
    meta = YAML(typ="safe").load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap" and meta["version"] == 9
    assert meta["relative_file_paths"] == ["bag.mcap"] and (bag / "bag.mcap").exists()
    assert {
        x["topic_metadata"]["name"]: x["message_count"] for x in meta["topics_with_message_count"] if x["message_count"]
    } == counts
    assert meta["message_count"] == sum(counts.values())
    for path in (bag, bare, plain_bag):  # AnyReader opens directories and bare .mcap alike
        assert rd.is_complete(path)
        with AnyReader([path]) as r:
            assert {t: i.msgcount for t, i in r.topics.items() if i.msgcount} == counts
            assert all(c.msgdef.data for c in r.connections)  # definitions embedded
            assert (
                r.topics["/reference_path"].connections[0].ext.offered_qos_profiles[0].durability.name
                == "TRANSIENT_LOCAL"
            )
        assert mcap_scan.message_counts(path) == counts
        series = rd.read_series(path)
        assert {t: n for t, n in series.counts.items() if n} == counts and not series.truncated


def test_read_series_values(runs):
    bag, bare, counts, plain_bag = runs
    for path in (bag, bare, plain_bag):
        for reader in ("scan", "rosbags"):
            s = rd.read_series(path, reader=reader)
            k = np.arange(400)
            t = k * 0.01
            assert np.array_equal(s["/odom"]["stamp_ns"], [msgs.to_ns(x) for x in t])
            assert np.allclose(s["/odom"]["t"], t) and np.allclose(s["/clock"]["t"], t)
            assert np.allclose(s["/odom"]["pose"][:, 0], 0.5 * t)
            assert np.allclose(s["/odom"]["pose_cov"], np.eye(3) * 1e-4)
            assert np.allclose(s["/slip_ukf/odom"]["pose_cov"][:, 2, 2], k)
            assert np.allclose(s["/slip_ukf/odom"]["twist"], (0.5, 0.05))
            assert np.allclose(s["/joint_states"]["omega"][:, 0], 5.0 + t)
            assert np.all(np.isnan(s["/joint_states"]["torso"]))
            assert np.allclose(s["/wheel_right/torque"]["tau"], -1.0 - t)
            assert np.allclose(s["/slip_ukf/slip"]["i"][:, 1], 0.001 * k)
            assert np.allclose(s["/slip_ukf/slip"]["var"], (1e-3, 2e-3))
            assert np.allclose(s["/slip_ukf/covariance"]["P"][:, 3, 3], k)
            i = s["/ground_truth/slip"]["i"]
            assert np.array_equal(np.isnan(i[:, 0]), k % 3 == 0) and np.all(i[:, 1] == 0.3)
            assert np.allclose(s["/ground_truth/joint_states"]["slip_velocity"], (0.01, 0.02))
            assert s["/reference_path"]["poses"].shape == (10, 3)
            assert s["/diagnostics"]["status"][1]["plant"]["values"] == {"step": "100"}
            assert list(s["/diagnostics"]["level"]) == [0, 0, 0, 0]


def test_iter_raw_matches_deserialised(runs):
    bag, _bare, counts, _plain = runs
    raw = list(mcap_scan.iter_raw(bag))
    decoded = list(rd.open_messages(bag, reader="rosbags"))
    assert len(raw) == len(decoded) == sum(counts.values())
    assert [(t, n) for t, n, _ in raw] == [(t, n) for t, n, _ in decoded]
    ts = RB.typestore
    assert plain(ts.deserialize_cdr(raw[5][2], msgs.TOPICS[raw[5][0]])) == plain(decoded[5][2])


def _truncated_copy(src: Path, dst: Path, fraction: float, keep_metadata: bool) -> Path:
    """What a killed writer leaves: the MCAP file cut short (and, for a directory, no
    metadata.yaml unless ``keep_metadata``)."""
    f = mcap_scan.mcap_file(src)
    data = f.read_bytes()
    data = data[: int(len(data) * fraction)]
    if src.is_dir():
        dst.mkdir()
        if keep_metadata:
            shutil.copy(src / "metadata.yaml", dst / "metadata.yaml")
        (dst / f.name).write_bytes(data)
        return dst
    dst.write_bytes(data)
    return dst


@pytest.mark.parametrize(
    "which,fraction,keep_metadata",
    [("bag", 0.6, False), ("plain", 0.8, False), ("plain", 0.9, True), ("bare", 0.5, False)],
)
def test_truncated_reads_partially_with_one_warning(runs, tmp_path, which, fraction, keep_metadata):
    bag, bare, counts, plain_bag = runs
    src = {"bag": bag, "plain": plain_bag, "bare": bare}[which]
    cut = _truncated_copy(src, tmp_path / ("cut.mcap" if which == "bare" else "cut"), fraction, keep_metadata)
    assert not rd.is_complete(cut)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        s = rd.read_series(cut)
    truncation = [w for w in caught if issubclass(w.category, rd.TruncatedBagWarning)]
    assert len(truncation) == 1 and "truncated" in str(truncation[0].message)
    assert [w for w in caught if not issubclass(w.category, DeprecationWarning)] == truncation
    assert s.truncated
    n = s.counts["/odom"]
    assert 0 < n < counts["/odom"]
    # what was read is the beginning of what was written
    assert np.allclose(s["/odom"]["t"], np.arange(n) * 0.01)
    assert np.allclose(s["/slip_ukf/covariance"]["P"][:, 3, 3], np.arange(s.counts["/slip_ukf/covariance"]))
    with pytest.warns(rd.TruncatedBagWarning):
        assert sum(1 for _ in mcap_scan.iter_raw(cut)) == sum(s.counts.values())


def test_killed_writer_leaves_a_readable_bag(tmp_path):
    """SIGKILL a process writing a BagWriter bag after its first chunks reached the disk."""
    import signal
    import subprocess
    import sys
    import time

    bag = tmp_path / "bag"
    code = (
        "import sys, numpy as np\n"
        "sys.path.insert(0, sys.argv[2]); sys.path.insert(0, sys.argv[3])\n"
        "from test_msgs_bag import step_messages, RB, msgs\n"
        "from slip_ukf_ros.bag.writer import BagWriter\n"
        "with BagWriter(sys.argv[1]) as w:\n"
        "    for k in range(10**7):\n"
        "        for topic, msg in step_messages(RB, k):\n"
        "            w.write(topic, msgs.to_ns(k * 0.01), msg)\n"
    )
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.Popen([sys.executable, "-c", code, str(bag), str(root), str(root / "test")])
    try:
        deadline = time.monotonic() + 600  # a hang guard only: the kill waits for the bytes, not a time
        f = bag / "bag.mcap"
        while not (f.exists() and f.stat().st_size > 250_000):  # a few zstd chunks
            assert proc.poll() is None, "writer died on its own"
            assert time.monotonic() < deadline, "hang guard: the writer wrote nothing in 10 minutes"
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=10)
    assert not (bag / "metadata.yaml").exists()
    with pytest.warns(rd.TruncatedBagWarning):
        s = rd.read_series(bag)
    n = s.counts["/odom"]
    assert n > 200 and np.allclose(s["/odom"]["t"], np.arange(n) * 0.01)
    assert abs(s.counts["/clock"] - n) <= 1


def test_missing_topics_raise_bag_error(tmp_path):
    with BagWriter(tmp_path / "bag") as w:
        for topic, msg in sample_messages(RB)[:3]:
            w.write(topic, 0, msg)
    s = rd.read_series(tmp_path / "bag")
    rd.require_topics(s, ["/clock", "/odom"])
    with pytest.raises(rd.BagError) as err:
        rd.require_topics(s, ["/clock", "/slip_ukf/slip", "/ground_truth/odom"])
    assert isinstance(err.value, ValueError)
    assert "/slip_ukf/slip" in str(err.value) and "/ground_truth/odom" in str(err.value)
    assert "/clock," not in str(err.value)
    assert s["/slip_ukf/slip"]["i"].shape == (0, 2) and s.counts["/slip_ukf/slip"] == 0
    with pytest.raises(rd.BagError):
        rd.read_series(tmp_path / "nothing-here")


def test_writer_refuses_to_overwrite_and_checks_types(tmp_path):
    McapFileWriter(tmp_path / "run.mcap").__enter__().close()
    with pytest.raises(FileExistsError):
        McapFileWriter(tmp_path / "run.mcap")
    with McapFileWriter(tmp_path / "run.mcap", overwrite=True) as w:
        with pytest.raises(TypeError):
            w.write("/odom", 0, msgs.clock(RB, 0.0))
        with pytest.raises(KeyError):
            w.add_topic("/unknown")
        w.add_topic("/custom", "std_msgs/msg/Float64MultiArray")
        w.write("/custom", 5, msgs.covariance_array(RB, np.eye(2)))
    ((topic, t_ns, msg),) = rd.open_messages(tmp_path / "run.mcap")
    assert topic == "/custom" and t_ns == 5 and np.array_equal(msgs.covariance_from_array(msg), np.eye(2))


def test_rclpy_run_reads_as_the_rosbags_run(tmp_path):
    """The nodes' way (rclpy messages) and the simulator's way (rosbags messages) give the same
    series, bit for bit."""
    write_run(BagWriter(tmp_path / "nodes"), 100, T=RC)
    write_run(McapFileWriter(tmp_path / "sim.mcap"), 100, T=RB)
    a, b = rd.read_series(tmp_path / "nodes"), rd.read_series(tmp_path / "sim.mcap")
    assert a.counts == b.counts
    for topic in msgs.TOPICS:
        assert a[topic].keys() == b[topic].keys(), topic
        for key, value in a[topic].items():
            if key == "status":
                assert value == b[topic][key]
            else:
                np.testing.assert_array_equal(value, b[topic][key], err_msg=f"{topic} {key}")
