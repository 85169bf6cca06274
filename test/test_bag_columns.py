"""bag/columns.read_run (the fast column reader) against an independent reference: the ``mcap``
library's reader with ``mcap_ros2``'s decoder, message by message, on a real slip-ukf-sim run.

Two decoders of one recording: compared with test/tolerance.py's ``assert_same_decoded`` (a few
ulp; θ goes through the package's one yaw function on both sides, the rest is a byte copy).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from tolerance import assert_same_decoded

from slip_ukf_ros.bag.columns import read_run
from slip_ukf_ros.core.angles import yaw_of
from slip_ukf_ros.wire import msgs

ROOT = Path(__file__).resolve().parents[1]
E2 = ROOT / "params" / "e2_ode_alpha0001_bezier.yaml"


@pytest.fixture(scope="module")
def sim_bag(tmp_path_factory) -> Path:
    from slip_ukf_ros.app.sim import main

    out = tmp_path_factory.mktemp("columns") / "e2"
    assert main([str(E2), "--set", "duration=3.0", "--out", str(out), "--quiet"]) == 0
    return out / "run.mcap"


def reference(path: Path) -> dict[str, list]:
    """{topic: [(log ns, decoded message)]} by mcap + mcap_ros2, in file order."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list] = {}
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out


def stamp_ns(m) -> int:
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


def test_odometry_topics_equal_the_reference(sim_bag):
    fast, ref = read_run(sim_bag), reference(sim_bag)
    for topic in ("/odom", "/slip_ukf/odom", "/ground_truth/odom", "/reference"):
        rows = ref[topic]
        assert fast.counts[topic] == len(rows) > 250, topic
        s = fast.series[topic]
        np.testing.assert_array_equal(s["log_ns"], [t for t, _ in rows])
        np.testing.assert_array_equal(s["stamp_ns"], [stamp_ns(m) for _, m in rows])
        p = [m.pose.pose for _, m in rows]
        pose = [
            (q.position.x, q.position.y, yaw_of(q.orientation.x, q.orientation.y, q.orientation.z, q.orientation.w))
            for q in p
        ]
        assert_same_decoded(s["pose"], np.array(pose), topic)
        twist = [(m.twist.twist.linear.x, m.twist.twist.angular.z) for _, m in rows]
        assert_same_decoded(s["twist"], np.array(twist), topic)
        cov = np.array([np.reshape(m.twist.covariance, (6, 6))[np.ix_([0, 5], [0, 5])] for _, m in rows])
        assert_same_decoded(s["twist_cov"], cov, topic)


def test_joint_states_slip_and_covariance_equal_the_reference(sim_bag):
    fast, ref = read_run(sim_bag), reference(sim_bag)
    by_name = lambda m, values: dict(zip(m.name, values, strict=True))  # noqa: E731
    for topic, key, attr in (
        ("/joint_states", "omega", "velocity"),
        ("/slip_ukf/slip", "i", "position"),
        ("/slip_ukf/slip", "var", "velocity"),
        ("/ground_truth/slip", "i", "position"),
    ):
        rows = ref[topic]
        want = np.array([[by_name(m, getattr(m, attr)).get(j, np.nan) for j in msgs.WHEEL_JOINTS] for _, m in rows])
        assert_same_decoded(fast.series[topic][key], want, f"{topic} {key}")
    P = np.array([np.reshape(m.data, (7, 7)) for _, m in ref["/slip_ukf/covariance"]])
    assert_same_decoded(fast.series["/slip_ukf/covariance"]["P"], P, "/slip_ukf/covariance")
    tau = np.array([m.wrench.torque.y for _, m in ref[msgs.TORQUE_TOPICS[0]]])
    assert_same_decoded(fast.series[msgs.TORQUE_TOPICS[0]]["tau"], tau, msgs.TORQUE_TOPICS[0])


def test_sim_bag_carries_the_estimators_twist_covariance(sim_bag):
    """The simulator's /slip_ukf/odom has the twist covariance the estimator node sends
    (core.twist.body_twist of the recorded estimate and P), not zeros; one builder for both.
    Same formula on other floats (a batched matmul vs the node's one-state one): 1e-12 relative."""
    from slip_ukf_ros.base.config import load_config
    from slip_ukf_ros.compose.factory import robot_params
    from slip_ukf_ros.core.twist import body_twist

    run = read_run(sim_bag)
    params = robot_params(load_config(E2).shared)
    S = run.series
    x = np.concatenate(
        [S["/slip_ukf/odom"]["pose"], S["/slip_ukf/joint_states"]["omega"], S["/slip_ukf/slip"]["i"]], axis=1
    )
    P = S["/slip_ukf/covariance"]["P"]
    want = np.array([body_twist(params, xk, Pk)[1] for xk, Pk in zip(x, P, strict=True)])
    got = S["/slip_ukf/odom"]["twist_cov"]
    assert np.all(got[:, 0, 0] > 0) and np.all(got[:, 1, 1] > 0)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-300)
