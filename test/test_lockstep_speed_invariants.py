"""The nodes' fast wire (wire.Encoder, wire.decoder, wire.cdr_end) against the msgs builders and rosbags.

Every encoder gives, byte for byte, what ``serialize_cdr`` of the builder's message gives, for
many random messages of each shape (the template of a shape is made from its first message, so
the later ones are the test); every decoder gives what the msgs readers read from rosbags'
message. NaN and ±inf included (the plant's faults), torso and masked-slip shapes included.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from slip_ukf_ros.wire import Encoder, cdr_end, decoder, msgs

T = msgs.rosbags_resolver()
SER = T.typestore.serialize_cdr
JOINTS = ("wheel_left_joint", "wheel_right_joint")
FRAMES = {"frame": "odom", "child": "base_link"}


def _values(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=n) * 10.0 ** rng.integers(-6, 4, size=n)
    special = rng.random(n)
    v[special < 0.05] = math.nan
    v[(special >= 0.05) & (special < 0.08)] = math.inf
    v[(special >= 0.08) & (special < 0.1)] = -math.inf
    return v


def _cases(rng: np.random.Generator):
    """(name, fast bytes, reference message, type) for one random draw of every builder."""
    W = ENC
    t = msgs.Nanoseconds(int(rng.integers(0, 2**40)))
    ts = float(rng.random() * 100)
    v = _values(rng, 20)
    v[2] = rng.normal() * 4  # a yaw: the builders' quaternion needs a finite one (broken poses go through rosbags)
    P = rng.normal(size=(7, 7))
    torso = float(v[6]) if rng.random() < 0.5 else None
    valid = (bool(rng.random() < 0.8), bool(rng.random() < 0.8))
    yield (
        "odometry",
        W.odometry(t, v[:3], v[3:5], P[:3, :3], P[:2, :2], **FRAMES),
        msgs.odometry(T, t, v[:3], v[3:5], P[:3, :3], P[:2, :2], **FRAMES),
        "nav_msgs/msg/Odometry",
    )
    yield ("reference", W.odometry(ts, v[:3], v[3:5]), msgs.odometry(T, ts, v[:3], v[3:5]), "nav_msgs/msg/Odometry")
    yield (
        "measured",
        W.measured_joint_states(t, v[7:9], torso, JOINTS),
        msgs.measured_joint_states(T, t, v[7:9], torso, JOINTS),
        "sensor_msgs/msg/JointState",
    )
    yield (
        "truth slip",
        W.true_slip(t, v[9:11], valid, JOINTS),
        msgs.true_slip(T, t, v[9:11], valid, JOINTS),
        "sensor_msgs/msg/JointState",
    )
    yield (
        "joints",
        W.joint_state(t, JOINTS, velocity=v[11:13], effort=v[13:15]),
        msgs.joint_state(T, t, JOINTS, velocity=v[11:13], effort=v[13:15]),
        "sensor_msgs/msg/JointState",
    )
    yield (
        "slip",
        W.joint_state(t, JOINTS, position=v[15:17], velocity=np.diag(P)[5:7]),
        msgs.slip_estimate(T, t, v[15:17], np.diag(P)[5:7], JOINTS),
        "sensor_msgs/msg/JointState",
    )
    left, right = W.wheel_torques(t, v[17:19])
    ref_l, ref_r = msgs.wheel_torques(T, t, v[17:19])
    yield "wrench left", left, ref_l, "geometry_msgs/msg/WrenchStamped"
    yield "wrench right", right, ref_r, "geometry_msgs/msg/WrenchStamped"
    yield "covariance", W.covariance_array(P), msgs.covariance_array(T, P), "std_msgs/msg/Float64MultiArray"
    yield "clock", W.clock(t), msgs.clock(T, t), "rosgraph_msgs/msg/Clock"
    gated, rows, level = bool(rng.random() < 0.5), int(rng.integers(0, 6)), int(rng.integers(0, 3))
    yield "nis", W.nis(t, v[19], rows, gated), msgs.nis(T, t, v[19], rows, gated), "geometry_msgs/msg/Vector3Stamped"
    values = {
        "step": int(rng.integers(0, 10_000)),
        "nis": float(v[19]),
        "updated": int(gated),
        "flag": gated,
        "name": f"n{rows}",
    }
    yield (
        "diagnostics",
        W.diagnostics(t, "estimator", level, "step", values),
        msgs.diagnostics(T, t, "estimator", level, "step", values),
        "diagnostic_msgs/msg/DiagnosticArray",
    )


ENC = Encoder(T)


@pytest.mark.parametrize("seed", range(40))
def test_every_encoder_gives_the_bytes_of_serialize_cdr(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for name, fast, ref, typename in _cases(rng):
        assert fast == bytes(SER(ref, typename)), name


def _same(a, b) -> bool:
    return np.array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float), equal_nan=True)


@pytest.mark.parametrize("seed", range(20))
def test_decoders_read_what_the_msgs_readers_read(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    deser = T.typestore.deserialize_cdr
    for name, fast, _, typename in _cases(rng):
        if typename not in ("nav_msgs/msg/Odometry", "sensor_msgs/msg/JointState", "geometry_msgs/msg/WrenchStamped"):
            continue
        ours, ref = decoder(T.typestore, typename)(fast), deser(fast, typename)
        assert msgs.stamp_to_ns(ours.header.stamp) == msgs.stamp_to_ns(ref.header.stamp), name
        assert ours.header.frame_id == ref.header.frame_id, name
        if typename == "nav_msgs/msg/Odometry":
            for a, b in zip(msgs.odometry_to_arrays(ours), msgs.odometry_to_arrays(ref), strict=True):
                assert _same(a, b), name
            assert ours.child_frame_id == ref.child_frame_id
            assert _same(ours.twist.covariance, ref.twist.covariance)
        elif typename == "sensor_msgs/msg/JointState":
            assert list(ours.name) == list(ref.name), name
            d_ours, d_ref = msgs.joint_state_to_dict(ours), msgs.joint_state_to_dict(ref)
            assert d_ours.keys() == d_ref.keys()
            assert all(_same(d_ours[k], d_ref[k]) for k in d_ref), name
            for field in ("position", "velocity", "effort"):
                assert _same(msgs.wheel_arrays(ours, field, JOINTS), msgs.wheel_arrays(ref, field, JOINTS))
        else:
            assert _same(msgs.wrench_axle_torque(ours), msgs.wrench_axle_torque(ref)), name


def test_a_wrong_template_value_is_refused() -> None:
    enc = Encoder(T)
    with pytest.raises(AssertionError):
        enc.encode("rosgraph_msgs/msg/Clock", ("clock",), (1, 2), lambda: msgs.clock(T, 3.0))


@pytest.mark.parametrize("seed", range(10))
def test_cdr_end_is_the_end_rosbags_decodes_to(seed: int) -> None:
    from slip_ukf_ros.bag.reader import decode_cdr

    rng = np.random.default_rng(200 + seed)
    for name, fast, _, typename in _cases(rng):
        for raw in (fast, fast + b"\0" * int(rng.integers(1, 9))):  # with rclpy's trailing padding too
            assert cdr_end(raw, typename) == decode_cdr(T.typestore, raw, typename)[1], name
        assert cdr_end(fast[:-1], typename) in (None, len(fast) - 1), name  # cut: not past the bytes
    assert cdr_end(b"\0\1\0\0", "rosgraph_msgs/msg/Clock") is None
    assert cdr_end(ENC.clock(1.0), "nav_msgs/msg/Path") is None
