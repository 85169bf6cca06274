"""Bags a viewer understands: /tf, /tf_static, /robot_description, paths, the slip band.

A ``slip-ukf-sim`` run.mcap and a node-suite bag (``slip-ukf-launch``, the recorder derives the
viewer topics from what it recorded) are read back with the ``mcap`` reader and the ``mcap_ros2``
decoder (an implementation independent of rosbags, which wrote them). The transforms are
compared for equality with the odometry poses: both are the same floats (slip-ukf-sim: the same
``msgs.yaw_to_quaternion`` of the same θ; the recorder: the bytes of ``/slip_ukf/odom`` copied),
not two float computations. Wheel angles (a sum) get 1e-9 rad.
"""

from __future__ import annotations

import glob
import importlib.util
import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
import ros_helpers as rh
import yaml

from slip_ukf_ros.bag import viewer
from slip_ukf_ros.bag.track import planar_pose7
from slip_ukf_ros.wire import msgs

URDF = rh.ROOT / "urdf" / "tiago_like.urdf"
DURATION = rh.E2_SUITE_DURATION  # s of run (the suite's shared node-suite run, conftest.py)
TOL = 1e-12


def read_bag(path: Path) -> tuple[dict[str, list[tuple[int, object]]], dict[str, dict[str, str]]]:
    """({topic: [(log time ns, decoded message)]}, {topic: channel metadata}) by mcap + mcap_ros2."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list[tuple[int, object]]] = defaultdict(list)
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        meta = {ch.topic: dict(ch.metadata) for ch in reader.get_summary().channels.values()}
        for _schema, channel, message, decoded in reader.iter_decoded_messages():
            out[channel.topic].append((message.log_time, decoded))
    return out, meta


def stamp(m: object) -> int:
    return m.sec * 1_000_000_000 + m.nanosec


def by_child(tf_msgs: list[tuple[int, object]]) -> dict[str, dict[int, object]]:
    """{child frame: {stamp: TransformStamped}} of every /tf message."""
    out: dict[str, dict[int, object]] = defaultdict(dict)
    for _t, m in tf_msgs:
        for tr in m.transforms:
            out[tr.child_frame_id][stamp(tr.header.stamp)] = tr
    return out


def assert_pose_equals(tr: object, pose: object) -> None:
    a, b = tr.transform, pose
    assert (a.translation.x, a.translation.y, a.translation.z) == (b.position.x, b.position.y, b.position.z)
    assert [getattr(a.rotation, f) for f in "xyzw"] == [getattr(b.orientation, f) for f in "xyzw"]


def check_viewer_topics(topics: dict, meta: dict) -> None:
    """What a viewer needs of either kind of bag (docs/viewer.md)."""
    odom = {stamp(m.header.stamp): m for _t, m in topics["/slip_ukf/odom"]}
    truth = {stamp(m.header.stamp): m for _t, m in topics["/ground_truth/odom"]}
    assert len(odom) == int(DURATION * 100) + 1
    frames = by_child(topics["/tf"])
    # /tf chains odom → base_link at every step, and that transform is the estimated pose
    for t, m in odom.items():
        tr = frames["base_link"][t]
        assert tr.header.frame_id == "odom"
        assert_pose_equals(tr, m.pose.pose)
        true_tr = frames[viewer.TRUE_BASE_FRAME][t]
        assert true_tr.header.frame_id == "odom"
        assert_pose_equals(true_tr, truth[t].pose.pose)
    # the wheels turn by the estimated wheel speeds: φ_{k+1} − φ_k = ω̂_k dt about the axle (y)
    omega = {stamp(m.header.stamp): m.velocity for _t, m in topics["/slip_ukf/joint_states"]}
    stamps = sorted(odom)
    for side, name in enumerate(("wheel_left_link", "wheel_right_link")):
        phi = np.array(
            [2 * math.atan2(frames[name][t].transform.rotation.y, frames[name][t].transform.rotation.w) for t in stamps]
        )
        assert all(frames[name][t].header.frame_id == "base_link" for t in stamps)
        assert abs(frames[name][stamps[0]].transform.translation.y) == pytest.approx(0.2022)
        dphi = np.angle(np.exp(1j * np.diff(phi)))
        expect = np.array([omega[t][side] for t in stamps[:-1]]) * 0.01
        assert np.max(np.abs(dphi - expect)) < 1e-9, name
        assert np.ptp(np.unwrap(phi)) > 1.0  # it did turn (v ≈ 0.3 m/s, r ≈ 0.1 m for 5 s)
    # /tf_static: the URDF's fixed joints; /robot_description: the URDF; both transient local
    static = {tr.child_frame_id: tr.header.frame_id for tr in topics["/tf_static"][0][1].transforms}
    assert static["caster_front_left_link"] == "base_link" and static["head_link"] == "torso_lift_link"
    assert "wheel_left_link" not in static
    assert topics["/robot_description"][0][1].data == URDF.read_text()
    for topic in viewer.LATCHED:
        assert len(topics[topic]) == 1
        assert "durability: transient_local" in meta[topic]["offered_qos_profiles"], topic
    # the paths exist, at a viewer's rate, and end at the last pose
    for topic, poses in (("/slip_ukf/path", odom), ("/ground_truth/path", truth)):
        paths = topics[topic]
        assert len(paths) == round(DURATION / viewer.PATH_PERIOD) + 1, topic
        last = paths[-1][1]
        assert last.header.frame_id == "odom" and stamp(last.header.stamp) == stamps[-1]
        assert len(last.poses) == round(DURATION / viewer.PATH_POSE_PERIOD) + 1
        end = poses[stamps[-1]].pose.pose.position
        assert (last.poses[-1].pose.position.x, last.poses[-1].pose.position.y) == (end.x, end.y)
        assert [len(p.poses) for _t, p in paths] == sorted(len(p.poses) for _t, p in paths)
    # the ±2σ band around the slip estimate
    slip = {stamp(m.header.stamp): m for _t, m in topics["/slip_ukf/slip"]}
    for _t, b in topics["/slip_ukf/slip_bounds"][::50]:
        s = slip[stamp(b.header.stamp)]
        assert list(b.name) == list(viewer.BOUND_NAMES)
        sd = np.sqrt(s.velocity)
        np.testing.assert_allclose(
            b.position,
            [
                s.position[0] - 2 * sd[0],
                s.position[0] + 2 * sd[0],
                s.position[1] - 2 * sd[1],
                s.position[1] + 2 * sd[1],
            ],
            rtol=0,
            atol=TOL,
        )


@pytest.fixture(scope="module")
def sim_bag(tmp_path_factory) -> Path:
    from slip_ukf_ros.app.sim import main

    out = tmp_path_factory.mktemp("sim") / "e2"
    assert main([str(rh.E2), "--set", f"duration={DURATION}", "--out", str(out)]) == 0
    return out / "run.mcap"


@pytest.fixture(scope="module")
def suite_run(e2_suite_run) -> Path:
    """The suite's shared E2 node-suite run (conftest.py): its run directory."""
    return e2_suite_run["dir"]


def test_run_mcap_has_viewer_topics(sim_bag):
    topics, meta = read_bag(sim_bag)
    check_viewer_topics(topics, meta)


def test_node_suite_bag_has_viewer_topics(suite_run):
    topics, meta = read_bag(Path(glob.glob(str(suite_run / "bag" / "*.mcap"))[0]))
    check_viewer_topics(topics, meta)
    metrics = json.loads((suite_run / "metrics.json").read_text())
    assert metrics["messages_complete"]  # the derived topics count as the recorder's own
    for topic in viewer.VIEWER_TOPICS:
        assert metrics["messages"][topic]["published"] == metrics["messages"][topic]["recorded"] > 0, topic
    meta_yaml = yaml.safe_load((suite_run / "bag" / "metadata.yaml").read_text())
    assert meta_yaml["rosbag2_bagfile_information"]["ros_distro"] == "jazzy"


@pytest.mark.skipif(
    importlib.util.find_spec("tf2_msgs") is None,
    reason="tf2_msgs does not import (no ROS 2 install; no ros-jazzy wheel has it): no live /tf",
)
def test_live_tf_of_the_estimate():
    """Where tf2_msgs imports: nodes/tf_live.py publishes odom → base_link of the estimate and the
    URDF (transient local), received here by a real subscription over DDS."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile

    from slip_ukf_ros.nodes import tf_live

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=rh.domain_id())
    try:
        node = rclpy.create_node("tf_live_test", context=context)
        T = msgs.rclpy_resolver()
        got: dict[str, list] = {"/tf": [], "/robot_description": []}
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(T(viewer.TF_TYPE), "/tf", got["/tf"].append, 10)
        node.create_subscription(
            T("std_msgs/msg/String"), "/robot_description", got["/robot_description"].append, latched
        )
        live = tf_live.LiveTf(node)
        x = np.array([1.5, -0.5, 0.3, 2.0, 3.0, 0.1, 0.2])
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        for _ in range(3000):  # until received (each spin waits at most 10 ms)
            if got["/tf"] and got["/robot_description"]:
                break
            if node.count_subscribers("/tf") and not live.sent["/tf"]:
                live.send(0.01, x)
            executor.spin_once(timeout_sec=0.01)
        tr = {t.child_frame_id: t for t in got["/tf"][0].transforms}
        base = tr["base_link"].transform
        assert (base.translation.x, base.translation.y) == (1.5, -0.5)
        assert (base.rotation.z, base.rotation.w) == msgs.yaw_to_quaternion(0.3)[2:]
        assert {"wheel_left_link", "wheel_right_link"} <= set(tr)
        assert got["/robot_description"][0].data == URDF.read_text()
    finally:
        rclpy.try_shutdown(context=context)


def test_templates_match_rosbags_serialisation():
    """The byte templates give rosbags' own bytes (same floats copied: exact, not a float path)."""
    rng = np.random.default_rng(3)
    t_ns = np.arange(40) * 10_000_000 + 1_234_500_000_000
    track = viewer.Track(
        t_ns=t_ns,
        pose=planar_pose7(rng.normal(size=(40, 3))),
        wheel_speed=rng.normal(size=(40, 2)),
        pose_true=planar_pose7(rng.normal(size=(40, 3))),
        slip=rng.normal(size=(40, 2)) * 0.1,
        slip_var=rng.random((40, 2)) * 1e-3,
    )
    T = msgs.rosbags_resolver()
    store = T.typestore
    out = viewer.viewer_messages(track, URDF.read_text())
    for topic, typename, t_ns, data in out:
        m = store.deserialize_cdr(data, typename)
        assert bytes(store.serialize_cdr(m, typename)) == data, topic
        if topic == "/tf":
            assert stamp(m.transforms[0].header.stamp) == t_ns
    assert {m[0] for m in out} == set(viewer.VIEWER_TOPICS)


def test_non_finite_estimate_gets_no_frame():
    pose = planar_pose7(np.zeros((10, 3)))
    pose[4] = np.nan
    out = viewer.viewer_messages(
        viewer.Track(t_ns=np.arange(10) * 100_000_000, pose=pose, wheel_speed=np.ones((10, 2))), URDF.read_text()
    )
    tf_stamps = [m[2] for m in out if m[0] == "/tf"]
    assert len(tf_stamps) == 9 and msgs.to_ns(0.4) not in tf_stamps


def test_urdf_joints_and_wheel_rotation():
    joints = {j.name: j for j in viewer.urdf_joints(URDF.read_text())}
    left = joints["wheel_left_joint"]
    assert (left.parent, left.child, left.xyz, left.axis) == ("base_link", "wheel_left_link", (0, 0.2022, 0), (0, 1, 0))
    q = viewer.joint_rotation(left, np.array([math.pi / 2]))[0]
    np.testing.assert_allclose(q, [0, math.sin(math.pi / 4), 0, math.cos(math.pi / 4)], atol=1e-15)
    # rpy → quaternion: a roll of π/2 is (sin π/4, 0, 0, cos π/4)
    np.testing.assert_allclose(
        viewer.rpy_to_quaternion(math.pi / 2, 0, 0), [math.sin(math.pi / 4), 0, 0, math.cos(math.pi / 4)], atol=1e-15
    )


def test_foxglove_layout_names_only_recorded_topics(sim_bag):
    """docs/foxglove_layout.json: a 3D panel following base_link, the slip plot with its band,
    the NIS plot; every topic it names is in a run.mcap."""
    layout = json.loads((rh.ROOT / "docs" / "foxglove_layout.json").read_text())
    topics, _meta = read_bag(sim_bag)
    panels = layout["configById"]
    three_d = [c for k, c in panels.items() if k.startswith("3D!")]
    assert three_d and three_d[0]["followTf"] == "base_link"
    named = set(three_d[0]["topics"])
    plots = {c.get("title", k): c for k, c in panels.items() if k.startswith("Plot!")}
    paths = [p["value"] for c in plots.values() for p in c["paths"]]
    assert any("/slip_ukf/slip_bounds" in p for p in paths) and any("nis" in p for p in paths)
    named |= {p.split(".")[0] for p in paths}
    assert named <= set(topics), named - set(topics)
