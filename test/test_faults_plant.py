"""Plant node faults: a NaN/inf torque is ignored and counted, a torque beyond the effort limit
is clamped and counted, a physics blow-up stops the run with an error and is never published.

One real ``plant`` process (ODE backend) per test; the test plays the four other nodes (ready
statuses, torques answering each step) over real DDS and replays the expected torques on the
same ODE plant in the test to check what was applied.
"""

from __future__ import annotations

import math

import faults_peer as fp
import numpy as np
import ros_helpers as rh
from faults_peer import Peer, start_node

from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.compose.factory import make_plant, random_streams, robot_params
from slip_ukf_ros.nodes.common import RUN_NODES
from slip_ukf_ros.wire import msgs

DT = 0.01
GT = ("/ground_truth/odom", "/ground_truth/slip", "/ground_truth/joint_states")


class Rig:
    def __init__(self, tmp_path, **plant: object):
        self.domain = fp.domain()
        self.peer = p = Peer(self.domain)
        for topic in msgs.TORQUE_TOPICS:
            p.publisher(topic)
        p.publisher(msgs.RUN_CONTROL, copies=len(RUN_NODES))  # one per node the plant waits for
        p.subscriber("/clock")
        p.subscriber("/odom", copies=3)
        p.subscriber("/joint_states", copies=2)
        for topic in GT:
            p.subscriber(topic)
        p.subscriber("/diagnostics", copies=2)
        p.subscriber(msgs.RUN_CONTROL, copies=2)
        self.log = tmp_path / "plant.log"
        args = [a for k, v in plant.items() for a in ("-p", f"plant:{k}:={v}")]  # node-specific: beats the file
        self.proc = start_node("plant", self.domain, self.log, *args)
        sets = [f"plant.{k}={v}" if k != "duration" else f"{k}={v}" for k, v in plant.items()]
        self.config = load_config(rh.E2, sets)
        self.T = p.T

    def start(self) -> None:
        """Announce the four nodes as ready (once the peer sees the plant's endpoints) until the
        plant publishes step 0."""
        topics = ["/clock", "/odom", "/joint_states", *GT]
        self.peer.wait(
            lambda: self.peer.matched([*msgs.TORQUE_TOPICS, msgs.RUN_CONTROL], topics), rh.HANG_GUARD, "plant endpoints"
        )
        while not self.peer.got["/clock"]:
            for copy, name in enumerate(RUN_NODES):
                self.peer.send(msgs.RUN_CONTROL, msgs.diagnostics(self.T, 0.0, name, 0, "ready", {"node": name}), copy)
            self.peer.spin(0.1)
            assert self.proc.poll() is None, self.log.read_text()

    def clock_stamps(self) -> list[int]:
        return [msgs.stamp_to_ns(m.clock) for m in self.peer.got["/clock"]]

    def run(self, torque_at, steps: int) -> None:
        """Answer each /clock t_k with the torques ``torque_at(k)`` (k = 0 … steps)."""
        for k in range(steps + 1):
            stamp = msgs.to_ns(k * DT)
            self.peer.wait(
                lambda s=stamp: s in self.clock_stamps() or self.proc.poll() is not None, rh.HANG_GUARD, f"step {k}"
            )
            if self.proc.poll() is not None:
                return
            left, right = msgs.wheel_torques(self.T, k * DT, np.asarray(torque_at(k), dtype=float))
            self.peer.send(msgs.TORQUE_TOPICS[0], left)
            self.peer.send(msgs.TORQUE_TOPICS[1], right)

    def ground_truth(self) -> tuple[list[int], np.ndarray]:
        got = self.peer.got["/ground_truth/odom"]
        return self.peer.stamps("/ground_truth/odom"), np.array([msgs.odometry_to_arrays(m)[1] for m in got])

    def close(self) -> int:
        try:
            return self.proc.wait(timeout=300)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
            self.peer.close()


def test_nonfinite_torque_ignored_and_out_of_range_clamped(tmp_path):
    r = Rig(tmp_path, effort_limit=2.0, duration=1.05, step_timeout=600.0)  # a miss only if the peer hangs
    commanded = {5: (math.nan, 0.4), 8: (0.5, math.inf), 9: (-math.inf, math.nan), 10: (100.0, 0.4), 11: (0.5, -50.0)}

    def torque_at(k):
        return commanded.get(k, (0.5, 0.4))

    try:
        r.start()
        r.run(torque_at, 105)
        # the plant's last figures are in its final status, which it publishes on leaving
        r.peer.wait(
            lambda: (
                bool(r.peer.statuses("plant", "final"))
                and len(r.peer.got["/ground_truth/odom"]) >= 106
                or r.proc.poll() not in (None, 0)
            ),
            600,
            "the plant's final status",
        )
    finally:
        rc = r.close()
    assert rc == 0, r.log.read_text()
    # what the plant must have applied: the last torque of a wheel for NaN/inf, ±2 N·m beyond it
    applied, last = [], np.zeros(2)
    for k in range(105):
        tau = np.array(torque_at(k), dtype=float)
        tau = np.where(np.isfinite(tau), np.clip(tau, -2.0, 2.0), last)
        applied.append(tau)
        last = tau
    plant = make_plant(r.config, robot_params(r.config.shared), random_streams(r.config.shared["seed"])[0])
    want = [plant.reset().pose]
    want += [plant.step(tau).pose for tau in applied]
    stamps, poses = r.ground_truth()
    assert stamps == [msgs.to_ns(k * DT) for k in range(106)]
    np.testing.assert_allclose(poses[:, :2], np.asarray(want)[:, :2], rtol=0, atol=1e-12)
    final = r.peer.statuses("plant", "final")[-1]["values"]
    assert final["rejected_torques"] == "4" and final["clamped_torques"] == "2"
    assert final["missed_steps"] == "0"  # ignoring a NaN does not stall the loop


def test_physics_blow_up_stops_the_run_and_is_never_published(tmp_path):
    r = Rig(tmp_path, effort_limit=1.79e308, duration=1.0)
    try:
        r.start()
        r.run(lambda k: (1.7e308, -1.7e308) if k >= 5 else (0.5, 0.4), 100)  # finite, but F = τ/r is not
        r.peer.spin(0.5)
    finally:
        rc = r.close()
    log = r.log.read_text()
    assert rc == 1, log
    assert "physics blow-up at t = 0.060 s" in log and "Traceback" not in log
    stamps, poses = r.ground_truth()
    assert stamps == [msgs.to_ns(k * DT) for k in range(6)]  # nothing of t = 0.06 s went out
    assert np.all(np.isfinite(poses))
    for topic in ("/odom", "/joint_states", *GT[1:]):
        assert all(msgs.stamp_to_ns(m.header.stamp) <= msgs.to_ns(0.05) for m in r.peer.got[topic]), topic
    assert "'/ground_truth/odom': 6" in log  # the final status counts what went out
