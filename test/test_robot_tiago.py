"""Issue 13, the real-robot case: the node suite pointed at a TIAGo-shaped plant.

``plant.interface: tiago`` publishes as a TIAGo's drivers do (odometry on
``mobile_base_controller/odom`` at 50 Hz, ``joint_states`` with every movable joint at 100 Hz 3 ms
later with the wheels' efforts, stamps jittered, the wall clock, no ``/clock``); estimator and
trajectory are remapped onto it (``-r odom:=mobile_base_controller/odom``), the estimator takes
its torques from the efforts (``torque_source: joint_states``). Real processes over real DDS;
a test peer listens. The same scenario through ``slip-ukf-launch`` (lock-step) is the reference.

Slip RMSE of both: the true slip (piecewise constant steps here, from the plant's
``/ground_truth/slip``) taken at each estimate's stamp (the newest truth at or before it), from
1 s on (the first second is the filter's start from x0 = 0, the same in both runs).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys

import faults_peer as fp
import numpy as np
import pytest
import ros_helpers as rh
import yaml
from faults_peer import Peer, stop_node

from slip_ukf_ros import msgs, robot_msgs
from slip_ukf_ros.bag.reader import read_series
from slip_ukf_ros.config import load_config
from slip_ukf_ros.nodes.messaging import STEP_QOS, qos_for
from slip_ukf_ros.nodes.runner import UP_LINE

SETS = ("duration=12.0", "plant.slip_right.times=[0.0,3.0,3.0,12.0]", "plant.slip_right.values=[0.0,0.0,0.3,0.3]",
        "plant.slip_left.times=[0.0,5.0,5.0,12.0]", "plant.slip_left.values=[0.0,0.0,0.2,0.2]")
REMAP = ("-r", "odom:=mobile_base_controller/odom")
LISTEN = ("/slip_ukf/odom", "/slip_ukf/joint_states", "/slip_ukf/slip", "/slip_ukf/covariance", "/reference",
          "/reference_path", "/ground_truth/odom", "/ground_truth/slip", "/ground_truth/joint_states",
          "/diagnostics", msgs.RUN_CONTROL, *msgs.TORQUE_TOPICS, "/mobile_base_controller/odom", "/joint_states")


def slip_rmse(t_est: np.ndarray, i_est: np.ndarray, t_true: np.ndarray, i_true: np.ndarray, t0: float) -> float:
    """RMSE over both wheels of the estimate against the newest truth at or before each stamp."""
    j = np.searchsorted(t_true, t_est, side="right") - 1
    ok = (j >= 0) & (t_est - t_est[0] >= t0)
    truth = np.nan_to_num(i_true[np.maximum(j, 0)])
    return float(np.sqrt(np.mean((i_est[ok] - truth[ok]) ** 2)))


def _listen(peer: Peer, topic: str) -> None:
    typename, store = robot_msgs.topic_type(topic), peer.T.typestore

    def on_raw(raw: bytes) -> None:
        peer.got[topic].append(store.deserialize_cdr(raw, typename))

    qos = qos_for(topic) if topic in msgs.TOPICS else STEP_QOS
    for k in range(2):  # two: the node suite's readiness counts a recorder as well
        cb = on_raw if k == 0 else (lambda _r: None)
        peer.subs[topic].append(peer.node.create_subscription(peer._types(typename), topic, cb, qos, raw=True))


def _start(name: str, domain: int, log, params, *args: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", f"slip_ukf_ros.nodes.{name}", "--ros-args", "--params-file", str(params), *args]
    proc = subprocess.Popen(cmd, env=fp.env(0), stdout=log.open("w"), stderr=subprocess.STDOUT, cwd=rh.ROOT)
    assert rh.wait_for_text(log, UP_LINE, rh.HANG_GUARD, proc), log.read_text()
    return proc


def _series(peer: Peer, topic: str) -> tuple[np.ndarray, np.ndarray]:
    t = np.array([msgs.stamp_to_sec(m.header.stamp) for m in peer.got[topic]])
    return t, np.array([msgs.wheel_arrays(m, "position") for m in peer.got[topic]])


@pytest.mark.slow
def test_estimator_on_a_tiago_shaped_plant(tmp_path) -> None:
    config = load_config(rh.E2, SETS)
    doc = config.to_param_file()
    doc["/**"]["ros__parameters"]["use_sim_time"] = False
    doc["plant"]["ros__parameters"]["interface"] = "tiago"
    doc["estimator"]["ros__parameters"].update(torque_source="joint_states", history_length=0.05)
    for section in doc.values():
        for key in [k for k, v in section["ros__parameters"].items() if isinstance(v, list) and not v]:
            del section["ros__parameters"][key]
    params = tmp_path / "tiago.yaml"
    params.write_text(yaml.safe_dump(doc))
    domain = fp.domain(0)
    peer = Peer(domain, name="listener")
    for topic in LISTEN:
        _listen(peer, topic)
    procs = {}
    try:
        for name, args in (("estimator", REMAP), ("controller", ()), ("trajectory", REMAP), ("plant", ())):
            procs[name] = (_start(name, domain, tmp_path / f"{name}.log", params, *args), tmp_path / f"{name}.log")
        plant = procs["plant"][0]
        peer.wait(lambda: plant.poll() is not None, rh.HANG_GUARD, "the plant's end")  # spinning: nothing is lost
        assert plant.returncode == 0, procs["plant"][1].read_text()
        for name in ("estimator", "controller", "trajectory"):  # a robot's run ends by SIGINT
            proc, log = procs.pop(name)
            proc.send_signal(signal.SIGINT)
            peer.wait(lambda p=proc: p.poll() is not None, rh.HANG_GUARD, f"{name} to exit")
            assert proc.returncode == 0 and "Traceback" not in log.read_text(), log.read_text()
    finally:
        for proc, log in procs.values():
            if proc.poll() is None:
                stop_node(proc, log)
        peer.close()
    final = {name: peer.statuses(name, "final")[-1]["values"] for name in ("plant", "estimator")}
    sent = sum(int(final["plant"][f"published:{t}"]) for t in ("/mobile_base_controller/odom", "/joint_states"))
    est = final["estimator"]
    estimates = len(peer.got["/slip_ukf/slip"])
    # an estimate for every measurement; one delivered after a newer one (two DDS topics) is in
    # the estimate by rewinding instead, counted; none rejected
    assert estimates + int(est["merged_late"]) == sent, est
    assert est["rejected"] == "0" and est["rejected_torques"] == "0" and int(est["partial_updates"]) == estimates
    stamps = [msgs.stamp_to_ns(m.header.stamp) for m in peer.got["/slip_ukf/slip"]]
    assert stamps == sorted(stamps) and stamps[0] > 1.5e18  # the wall clock's stamps, echoed

    t_e, i_e = _series(peer, "/slip_ukf/slip")
    t_t, i_t = _series(peer, "/ground_truth/slip")
    tiago = slip_rmse(t_e, i_e, t_t, i_t, 1.0)

    out = tmp_path / "lockstep"
    run = rh.launch(rh.E2, out, *SETS, env=fp.env(0))
    assert run.returncode == 0, run.stderr
    series = read_series(out / "bag")
    lock = slip_rmse(series["/slip_ukf/slip"]["t"], series["/slip_ukf/slip"]["i"],
                     series["/ground_truth/slip"]["t"], series["/ground_truth/slip"]["i"], 1.0)
    print(json.dumps({"slip_rmse_tiago": tiago, "slip_rmse_lockstep": lock, "ratio": tiago / lock,
                      "estimates": estimates, "measurements": sent, "merged_late": est["merged_late"]}))
    assert tiago <= 1.5 * lock, (tiago, lock)
