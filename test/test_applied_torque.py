"""The torque the plant actually applied, and a controller that answers each stamp once.

A real ``slip-ukf-launch`` run (E2, ODE plant, real processes over DDS) whose estimator is stopped
with SIGSTOP and continued (``faults_peer.estimator_stall_run``), in lock-step for 0.6 s of sim time
(``plant.step_timeout`` 0.05 s: the plant moves on with the held pair; ~3 s of wall time) and in
free-run for 3 s of sim time (the plant goes on in real time; the controller's watchdog sends zero
torques; the estimator's backlog arrives late; the suite's shared run, with test_diagnostics). Then:

- the bag's ``/slip_ukf/applied_torque`` is what the plant integrated: the ODE plant re-integrated
  in this process from those torques reproduces the recorded ground truth of every step (1e-9: the
  same code path in another process; the truth goes through a quaternion and back, ~1e-16), and it
  differs from the commands on the held steps (what the bag alone used to say);
  (free-run in the default suite, lock-step in ``make test-slow``)
- re-estimation on the bag reproduces the node's recorded estimates to 1e-9: the node rejected
  none of its input (a stall's backlog is no fault: a torque backlog taken before /clock's was once
  refused as "future", and the node then predicted with pairs the bag did not show); with the
  commands instead it does not (lock-step: once the controller answers again it is also stopped
  until the plant held 4 more steps, whose commands then come late; free-run: 0.13 in slip,
  measured);
- the controller sent one torque pair per stamp (the issue saw 44 stamps answered twice after a
  stall), and in free-run no stamp inside the watchdog window got a non-zero pair; in lock-step it
  answers estimates again within 3 s of sim time of the estimator's return (measured: its
  'estimates back' stamped 2.45-2.67 s, the estimator continued at a /clock of about 2.6 s; before,
  3.8-40.8 s, while its watchdog's zeros let the plant run ahead of the estimator's backlog).
"""

from __future__ import annotations

import faults_peer as fp
import numpy as np
import pytest
import ros_helpers as rh

from slip_ukf_ros.analysis import reestimate as rees
from slip_ukf_ros.analysis import series as ser
from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.compose.factory import make_plant, random_streams, robot_params
from slip_ukf_ros.wire import APPLIED_TORQUE_TOPIC, msgs

TRUTH_TOL = 1e-9  # m, rad, rad/s: one code path, two processes; the yaw through a quaternion (~1e-16)
REESTIMATE_TOL = 1e-9  # the brief's bound: the node and re-estimation run the same engine on the same inputs


@pytest.fixture(scope="module", params=["freerun", pytest.param("lockstep", marks=pytest.mark.slow)])
def stalled(request, tmp_path_factory):
    """The free-run case is the suite's shared run (conftest.py: ``freerun_stall``)."""
    if request.param == "freerun":
        return request.getfixturevalue("freerun_stall")
    return fp.estimator_stall_run(tmp_path_factory.mktemp(request.param) / "run", request.param)


def _pairs(run, topic_l: str, topic_r: str) -> tuple[np.ndarray, np.ndarray]:
    sl, sr = ser.topic_ns(run, topic_l), ser.topic_ns(run, topic_r)
    assert np.array_equal(np.sort(sl), np.sort(sr)), "left and right torques stamped differently"
    ol, orr = np.argsort(sl, kind="stable"), np.argsort(sr, kind="stable")
    tau = np.stack([run.series[topic_l]["tau"][ol], run.series[topic_r]["tau"][orr]], axis=1)
    return sl[ol], tau


def test_applied_torques_are_what_the_plant_integrated(stalled):
    run = stalled["run"]
    plant = stalled["metrics"]["faults"]["plant"]
    if stalled["mode"] == "lockstep":
        assert plant["missed_steps"] >= 1, plant  # the stall made the plant move on with the held pair
    applied_ns = ser.topic_ns(run, APPLIED_TORQUE_TOPIC)
    applied = np.asarray(run.series[APPLIED_TORQUE_TOPIC]["tau"])
    K = len(applied_ns)
    dt_ns = msgs.to_ns(0.01)
    assert K > 100 and np.array_equal(applied_ns, np.arange(K) * dt_ns)  # one per step taken, stamped t_k
    truth_ns = ser.topic_ns(run, "/ground_truth/odom")
    assert np.array_equal(truth_ns[: K + 1], np.arange(K + 1) * dt_ns)
    pose = run.series["/ground_truth/odom"]["pose"]
    twist = run.series["/ground_truth/odom"]["twist"]
    omega = run.series["/ground_truth/joint_states"]["omega"]

    config = load_config(rh.E2, list(stalled["sets"]))
    model = make_plant(config, robot_params(config.shared), random_streams(config.shared["seed"])[0])
    s = model.reset()
    worst = 0.0
    for k in range(K):
        s = model.step(applied[k])
        got = np.concatenate([pose[k + 1], twist[k + 1], omega[k + 1]])
        want = np.concatenate([s.pose, s.twist, s.wheel_speed])
        d = got - want
        d[2] = (d[2] + np.pi) % (2 * np.pi) - np.pi  # the model's yaw is unwrapped, the message's is not
        worst = max(worst, float(np.abs(d).max()))
    assert worst <= TRUTH_TOL, worst

    cmd_ns, commanded = _pairs(run, *msgs.TORQUE_TOPICS)
    i = np.searchsorted(cmd_ns, applied_ns)
    found = (i < len(cmd_ns)) & (cmd_ns[np.minimum(i, len(cmd_ns) - 1)] == applied_ns)
    differs = ~found | (np.abs(commanded[np.minimum(i, len(cmd_ns) - 1)] - applied).max(axis=1) > 1e-12)
    assert differs.any()  # held steps: the command of t_k (late, or none) is not what was applied
    misses = plant["missed_steps"] + stalled["metrics"]["deadline_misses"]
    assert differs.sum() <= misses, (int(differs.sum()), misses)  # nowhere else


def test_reestimation_reproduces_the_node(stalled):
    """What ``slip-ukf-reestimate BAG params.yaml`` does (in this process: the same functions)."""
    configs, _ = rees.grid_configs(stalled["out"] / "params.yaml", [], [])
    inputs, _ = rees.load_inputs(stalled["out"] / "bag", applied=rees.uses_applied(configs[0]))
    assert inputs.torque_topic == APPLIED_TORQUE_TOPIC
    faults = stalled["metrics"]["faults"]["estimator"]
    refused = {k: v for k, v in faults.items() if k.startswith("rejected") and v}
    assert not refused and faults["missing_torques"] == 0, faults  # the bag's inputs are the node's
    est = rees.reestimate(inputs, configs)[0]
    agree = rees.agreement(est.x, est.P, *inputs.recorded)
    assert agree["steps"] >= 100, agree
    assert agree["x"] <= REESTIMATE_TOL, agree
    commanded = rees.reestimate(rees.load_inputs(stalled["out"] / "bag", applied=False)[0], configs)[0]
    off = rees.agreement(commanded.x, None, *inputs.recorded)["slip"]
    assert off > 1e-3, (off, stalled["held"])  # the commands alone: not the node


def test_controller_answers_each_stamp_once(stalled):
    run = stalled["run"]
    for topic in msgs.TORQUE_TOPICS:
        stamps = ser.topic_ns(run, topic)
        _, counts = np.unique(stamps, return_counts=True)
        assert (counts == 1).all(), f"{topic}: {int((counts > 1).sum())} stamps answered more than once"
    ctl = stalled["metrics"]["faults"]["controller"]
    assert ctl["watchdog_zero_torques"] >= 1, ctl  # the stall was longer than estimate_timeout in sim time
    assert ctl["stale_estimates"] >= 1, ctl  # the backlog's estimates of stamps answered by it: not sent
    if stalled["mode"] == "lockstep":  # answering again within 3 s of the estimator's return (sim time)
        assert stalled["back"] - stalled["t_cont"] <= 3.0, (stalled["t_cont"], stalled["back"])


def test_fault_counters_from_the_node_logs_equal_the_bags(stalled):
    """Without the final statuses in the bag (a recorder killed: test_recorder_killed.py) metrics.json
    takes the fault counters from the nodes' own logs: the same numbers as their final statuses."""
    from slip_ukf_ros.app.launch_metrics import FAULT_KEYS, fill_faults

    recorded = stalled["metrics"]["faults"]
    bare = {"faults": {n: dict.fromkeys(keys) for n, keys in FAULT_KEYS.items()}}
    fill_faults(bare, stalled["out"] / "logs")
    assert bare["faults"] == recorded
    assert bare["faults_source"].startswith("node logs for controller, estimator, plant, trajectory")
