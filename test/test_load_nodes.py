"""The load model in the node suite: ``estimator.model: load`` and ``controller.load_compensation``.

E11 with the load model (PyBullet creep contact, an 80 N tow, the load estimated and fed forward:
params/e11_creep_towing_circle_load.yaml) shortened to 3 s runs through ``slip-ukf-launch`` (five
real processes over DDS) and ``slip-ukf-sim``; then:

- the two are one experiment: the same steps, mean/max/final/RMS ‖e‖ and slip RMSE within 1e-6
  relative (test_equivalence.py's tolerance for the 7-state filter) and every step topic both
  record within 1e-9 (measured: 5e-17; the node's 9 × 9 covariance on the seven states the
  simulator's bag carries);
- the bag holds ``/slip_ukf/load`` (read back with mcap + mcap_ros2): one WrenchStamped per step in
  ``base_link``, stamped as ``/slip_ukf/odom``, force.x the estimated F, which has found the tow
  by the end (measured: −80.1 N against the plant's −80 N), and ``/slip_ukf/covariance`` is 9 × 9
  with the load's variances in its last rows;
- re-estimating the bag reproduces the node's recorded seven states and their covariance to 1e-9
  (measured: 0);
- a 7-state run's bag has no load topic and a 7 × 7 covariance (the suite's shared E2 run).

``make test-slow``: the same file with ``controller.load_compensation: false`` parts from the
compensated run (measured mean ‖e‖ 0.0356 against 0.0243 m over 3 s), so the agreement above is the
node controller feeding the load forward, not a load too small to matter.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import ros_helpers as rh

from slip_ukf_ros.analysis import compare
from slip_ukf_ros.analysis import reestimate as rees
from slip_ukf_ros.base.config import ConfigError
from slip_ukf_ros.nodes.parameters import node_config
from slip_ukf_ros.wire import LOAD_TOPIC

E11_LOAD = rh.PARAMS / "e11_creep_towing_circle_load.yaml"
SHORT = ("duration=3.0",)
REL = 1e-6  # metrics, launch vs sim (test_equivalence.py)
STEP_TOL = 1e-9  # every step topic, launch vs sim
TOW = 80.0  # N, the file's plant.tow_force (pulls against the heading)


def rel_diff(a: float, b: float) -> float:
    return abs(a - b) / max(abs(a), abs(b), 1e-300)


def decoded(bag: Path, topics: tuple[str, ...]) -> dict[str, list]:
    """{topic: [decoded message]} of the bag's MCAP file, by mcap + mcap_ros2 (not the suite's reader)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list] = {t: [] for t in topics}
    (path,) = sorted(bag.glob("*.mcap"))
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, msg in reader.iter_decoded_messages(topics=list(topics)):
            out[channel.topic].append(msg)
    return out


def channels(bag: Path) -> set[str]:
    from mcap.reader import make_reader

    (path,) = sorted(bag.glob("*.mcap"))
    with path.open("rb") as f:
        return {c.topic for c in make_reader(f).get_summary().channels.values()}


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


@pytest.fixture(scope="module")
def load_run(tmp_path_factory) -> dict:
    base = tmp_path_factory.mktemp("load_nodes")
    launch, sim = rh.launch_and_sim(E11_LOAD, base, *SHORT)
    return {"launch": launch, "sim": sim, "launch_dir": base / "launch", "sim_dir": base / "sim"}


def test_launch_and_sim_are_one_experiment_with_the_load(load_run):
    launch, sim = load_run["launch"], load_run["sim"]
    assert launch["steps"] == sim["steps"] == 300 and launch["missed_steps"] == 0 and launch["messages_complete"]
    for key in ("mean", "max", "final", "rms"):
        assert rel_diff(launch["tracking_error"][key], sim["tracking_error"][key]) < REL, key
    for side, value in sim["slip_rmse"].items():
        assert value is not None and rel_diff(launch["slip_rmse"][side], value) < REL, side
    result = compare.compare_runs(load_run["sim_dir"], load_run["launch_dir"], STEP_TOL)
    assert result.first is None, compare.report(result)
    steps = {f.topic: f.steps for f in result.fields}
    assert {"/slip_ukf/slip", "/slip_ukf/covariance", "/wheel_left/torque", "/wheel_right/torque"} <= steps.keys()


def test_the_bag_has_the_load_estimate(load_run):
    bag = load_run["launch_dir"] / "bag"
    got = decoded(bag, (LOAD_TOPIC, "/slip_ukf/odom", "/slip_ukf/covariance"))
    load, odom, cov = got[LOAD_TOPIC], got["/slip_ukf/odom"], got["/slip_ukf/covariance"]
    assert len(load) == len(odom) == len(cov) == load_run["sim"]["steps"] + 1
    assert [stamp_ns(m) for m in load] == [stamp_ns(m) for m in odom]
    assert {m.header.frame_id for m in load} == {"base_link"}
    F = np.array([m.wrench.force.x for m in load])
    M = np.array([m.wrench.torque.z for m in load])
    assert np.all(np.isfinite(F)) and np.all(np.isfinite(M)) and F[0] == 0.0
    assert F[-1] == pytest.approx(-TOW, rel=0.1)  # measured: −80.1 N
    P = np.array([np.asarray(m.data).reshape(m.layout.dim[0].size, m.layout.dim[1].size) for m in cov])
    assert P.shape[1:] == (9, 9)
    prior = np.array([50.0, 5.0]) ** 2  # the file's load_std0
    assert np.all(P[-1, 7:, 7:].diagonal() > 0) and np.all(P[-1, 7:, 7:].diagonal() < prior)


def test_the_sim_bag_and_the_node_bag_carry_the_same_topics(load_run):
    """``slip-ukf-sim``'s run.mcap records ``/slip_ukf/load`` and the 9 × 9 covariance as the node
    suite's bag does (both read back by mcap + mcap_ros2): the same set of topics, and the same
    F̂, M̂ and 9 × 9 P at every step (to 1e-9)."""
    sim_bag, node_bag = load_run["sim_dir"], load_run["launch_dir"] / "bag"
    sim_topics, node_topics = channels(sim_bag), channels(node_bag)
    assert LOAD_TOPIC in sim_topics and LOAD_TOPIC in node_topics
    assert sim_topics == node_topics, sim_topics ^ node_topics
    topics = (LOAD_TOPIC, "/slip_ukf/covariance")
    sim, node = decoded(sim_bag, topics), decoded(node_bag, topics)
    assert len(sim[LOAD_TOPIC]) == len(node[LOAD_TOPIC]) == load_run["sim"]["steps"] + 1
    assert [stamp_ns(m) for m in sim[LOAD_TOPIC]] == [stamp_ns(m) for m in node[LOAD_TOPIC]]
    for got, ref in zip(sim[LOAD_TOPIC], node[LOAD_TOPIC], strict=True):
        assert got.header.frame_id == ref.header.frame_id == "base_link"
        assert abs(got.wrench.force.x - ref.wrench.force.x) < 1e-9
        assert abs(got.wrench.torque.z - ref.wrench.torque.z) < 1e-9
    for got, ref in zip(sim["/slip_ukf/covariance"], node["/slip_ukf/covariance"], strict=True):
        assert [d.size for d in got.layout.dim] == [d.size for d in ref.layout.dim] == [9, 9]
        np.testing.assert_allclose(np.asarray(got.data), np.asarray(ref.data), rtol=1e-9, atol=1e-12)


def test_reestimation_reproduces_the_load_node(load_run):
    out = load_run["launch_dir"]
    configs, _ = rees.grid_configs(out / "params.yaml", [], [])
    inputs, _ = rees.load_inputs(out / "bag", applied=rees.uses_applied(configs[0]))
    est = rees.reestimate(inputs, configs)[0]
    agreement = rees.agreement(est.x, est.P, *inputs.recorded)
    assert agreement["steps"] == load_run["sim"]["steps"] + 1
    assert max(agreement["x"], agreement["slip"], agreement["P"]) < 1e-9, agreement


def test_a_seven_state_bag_has_no_load_topic(e2_suite_run):
    bag = e2_suite_run["dir"] / "bag"
    assert LOAD_TOPIC not in channels(bag) and "/slip_ukf/odom" in channels(bag)
    (first, *_) = decoded(bag, ("/slip_ukf/covariance",))["/slip_ukf/covariance"]
    assert [d.size for d in first.layout.dim] == [7, 7]


def test_nodes_started_by_hand_take_the_load_model():
    assert node_config("estimator", {"model": "load"}).node("estimator")["model"] == "load"
    assert node_config("controller", {"load_compensation": True}).node("controller")["load_compensation"]
    with pytest.raises(ConfigError, match="method: ukf"):
        node_config("estimator", {"model": "load", "method": "ekf"})


@pytest.mark.slow
def test_without_the_feed_forward_the_run_parts(load_run, tmp_path):
    ref = rh.sim(E11_LOAD, tmp_path / "off", *SHORT, "controller.load_compensation=false")
    assert ref.returncode == 0, ref.stderr
    import json

    off = json.loads((tmp_path / "off" / "metrics.json").read_text())
    # measured: 0.0356 against 0.0243 m
    assert off["tracking_error"]["mean"] > 1.2 * load_run["launch"]["tracking_error"]["mean"]
