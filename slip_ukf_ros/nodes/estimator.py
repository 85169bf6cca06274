"""``estimator`` node: the slip UKF of :mod:`slip_ukf_ros.core.ukf` behind ROS 2 topics.

Step k: ``/odom`` and ``/joint_states`` stamped t_k give y_k = (x, y, θ, ω_L, ω_R); the
torques stamped t_{k−1} (``/wheel_left/torque``, ``/wheel_right/torque``) are the ones applied over
[t_{k−1}, t_k]. Messages are paired by header stamp only. The step is the in-process
:class:`~slip_ukf_ros.core.loop.EstimatorStep` (predict with τ_{k−1} except at k = 0, update with
y_k), with the filter built by :func:`factory.make_ukf` from the *second* random stream of
:func:`factory.random_streams` (the plant draws its noise from the first), so the numbers equal
``slip-ukf-sim``'s. If the torques of t_{k−1} never come (the plant timed out and moved on, seen
as y_{k+1} arriving first) the newest torque pair up to t_{k−1} is used and counted.

Publishes, stamped t_k: ``/slip_ukf/odom`` (pose, body twist and their covariances),
``/slip_ukf/joint_states`` (ω̂), ``/slip_ukf/slip`` (î and variances), ``/slip_ukf/covariance``
(full P), and one ``/diagnostics`` status per step (message ``step``, stamped t_k; values
``step``, ``nis``, ``repairs``, ``missing_torques``, ``rejected``, ``ukf_step_us``): the NIS series
of the run is in the bag (measured: no visible cost against a once-per-second digest).
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np

from slip_ukf_ros import msgs
from slip_ukf_ros.core.loop import EstimatorStep
from slip_ukf_ros.factory import make_ukf, random_streams
from slip_ukf_ros.nodes.common import ModelTracker, SlipNode, body_twist, run

OUTPUTS = ("/slip_ukf/odom", "/slip_ukf/joint_states", "/slip_ukf/slip")


class EstimatorNode(SlipNode):
    NAME = "estimator"

    def __init__(self) -> None:
        super().__init__()
        _, filter_rng = random_streams(self.shared["seed"])
        self.model = ModelTracker(self.shared)
        self.est = EstimatorStep(make_ukf(self.section, self.model.base, filter_rng), self.dt)
        for topic in OUTPUTS:
            self.publisher(topic, 2)  # controller, recorder
        self.publisher("/slip_ukf/covariance", 1)
        self.subscribe("/odom", self.on_odom)
        self.subscribe("/joint_states", self.on_joints)
        self.subscribe(msgs.TORQUE_TOPICS[0], lambda m: self.on_torque(0, m))
        self.subscribe(msgs.TORQUE_TOPICS[1], lambda m: self.on_torque(1, m))
        self.meas: dict[int, dict[str, Any]] = {}  # stamp → {'pose': , 'omega': , 'torso': }
        self.torques: dict[int, list[float | None]] = {}
        self.last_ns: int | None = None  # stamp of the last processed measurement
        self.t_last = 0.0
        self.k = -1
        self.missing_torques = 0
        self.rejected = 0
        self.nis: list[float] = []

    def sim_time(self) -> float:
        return self.t_last

    # ---- inputs
    def on_odom(self, msg: Any) -> None:
        t, pose, _tw, _cov = msgs.odometry_to_arrays(msg)
        self.add_measurement(msgs.stamp_to_ns(msg.header.stamp), "pose", pose)

    def on_joints(self, msg: Any) -> None:
        joints = msgs.joint_state_to_dict(msg)
        omega = msgs.wheel_arrays(msg, "velocity")
        torso = joints.get(msgs.TORSO_JOINT, (math.nan,))[0]
        self.add_measurement(msgs.stamp_to_ns(msg.header.stamp), "omega", (omega, torso))

    def add_measurement(self, stamp: int, part: str, value: Any) -> None:
        self.running = True
        if self.last_ns is not None and stamp <= self.last_ns:
            self.rejected += 1  # older than what was processed: cannot be used any more
            return
        self.meas.setdefault(stamp, {})[part] = value
        self.process()

    def on_torque(self, side: int, msg: Any) -> None:
        stamp = msgs.stamp_to_ns(msg.header.stamp)
        pair = self.torques.setdefault(stamp, [None, None])
        pair[side] = msgs.wrench_axle_torque(msg)
        self.process()

    # ---- the step
    def torque_for(self, stamp: int, force: bool) -> np.ndarray | None:
        pair = self.torques.get(stamp)
        if pair is not None and None not in pair:
            return np.array(pair, dtype=float)
        if not force:
            return None
        self.missing_torques += 1
        done = [s for s, p in self.torques.items() if s <= stamp and None not in p]
        return np.array(self.torques[max(done)], dtype=float) if done else np.zeros(2)

    def process(self) -> None:
        while True:
            complete = sorted(s for s, m in self.meas.items() if len(m) == 2)
            if not complete:
                return
            stamp = complete[0]
            if self.last_ns is None:
                axle = np.zeros(2)  # not used: no prediction at k = 0
            else:
                later = len(complete) > 1 or any(s > stamp for s in self.meas)
                axle = self.torque_for(self.last_ns, force=later)
                if axle is None:
                    return  # wait for τ_{k−1}
            self.step(stamp, self.meas.pop(stamp), axle)
            for s in [s for s in self.meas if s < stamp]:
                del self.meas[s]
                self.rejected += 1
            for s in [s for s in self.torques if s < stamp - 10 * int(self.dt * 1e9)]:
                del self.torques[s]

    def step(self, stamp: int, m: dict[str, Any], axle: np.ndarray) -> None:
        omega, torso = m["omega"]
        y = np.concatenate([m["pose"], omega])
        params = self.model.at(torso)
        nis = self.est(y, axle, params)
        self.k += 1
        self.last_ns = stamp
        t = stamp * 1e-9
        self.t_last = t
        self.nis.append(nis)
        ukf = self.est.ukf
        x, P = ukf.x, ukf.P
        twist, twist_cov = body_twist(params, x, P)
        T = self.T
        self.send("/slip_ukf/odom", msgs.odometry(T, t, x[:3], twist, P[:3, :3], twist_cov))
        self.send("/slip_ukf/joint_states", msgs.joint_state(T, t, msgs.WHEEL_JOINTS, velocity=x[3:5]))
        self.send("/slip_ukf/slip", msgs.slip_estimate(T, t, x[5:7], np.diag(P)[5:7]))
        self.send("/slip_ukf/covariance", msgs.covariance_array(T, P))
        self.diagnose(t, 1 if self.missing_torques else 0, "step", {
            "step": self.k,
            "nis": nis,
            "repairs": ukf.repairs,
            "missing_torques": self.missing_torques,
            "rejected": self.rejected,
            "ukf_step_us": self.est.step_times[-1] * 1e6,
        })

    def final_values(self) -> dict[str, Any]:
        times = np.asarray(self.est.step_times)
        nis = np.asarray(self.nis)
        return {
            "steps": self.k + 1,
            "repairs": self.est.ukf.repairs,
            "missing_torques": self.missing_torques,
            "rejected": self.rejected,
            "ukf_step_us_median": float(np.median(times) * 1e6) if times.size else math.nan,
            "anis": float(nis.mean()) if nis.size else math.nan,
        }


def main(args: list[str] | None = None) -> int:
    return run(EstimatorNode, args)


if __name__ == "__main__":
    sys.exit(main())
