"""``controller`` node: the backstepping torque controller of :mod:`slip_ukf_ros.core.control`.

Step k: the estimate stamped t_k (``/slip_ukf/odom`` pose, ``/slip_ukf/joint_states`` ω̂,
``/slip_ukf/slip`` î) and ``/reference`` stamped t_k (q_r, v_r, ω_r), paired by header stamp;
``/joint_states`` stamped t_k too (the torso height, for the model, and the measurement for
``feedback: measurement``, with ``/odom``); ``/ground_truth/slip`` when ``slip_compensation`` is
``truth``. The step is the in-process :class:`~slip_ukf_ros.core.loop.ControllerStep` with the
reference taken from the wire; it publishes ``/wheel_left/torque`` and ``/wheel_right/torque``
stamped t_k (axle torques, N·m).

Watchdog: with no estimate for ``estimate_timeout`` seconds of sim time while ``/clock`` advances
(free-run with a dead estimator) it sends zero torques stamped with the current sim time.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from slip_ukf_ros import msgs
from slip_ukf_ros.core.loop import ControllerStep
from slip_ukf_ros.factory import make_controller
from slip_ukf_ros.nodes.common import ModelTracker, SlipNode, run


def _reference(msg: Any) -> tuple[np.ndarray, float, float]:
    _, q_r, eta_r, _ = msgs.odometry_to_arrays(msg)
    return q_r, float(eta_r[0]), float(eta_r[1])


def _joints(msg: Any) -> tuple[np.ndarray, float]:
    return msgs.wheel_arrays(msg, "velocity"), msgs.joint_state_to_dict(msg).get(msgs.TORSO_JOINT, (np.nan,))[0]


#: what the controller takes from each input message
READERS = {
    "/slip_ukf/odom": lambda m: msgs.odometry_to_arrays(m)[1],
    "/slip_ukf/joint_states": lambda m: msgs.wheel_arrays(m, "velocity"),
    "/slip_ukf/slip": lambda m: msgs.wheel_arrays(m, "position"),
    "/reference": _reference,
    "/joint_states": _joints,  # measured wheel speeds and the torso height (model)
    "/odom": lambda m: msgs.odometry_to_arrays(m)[1],
    "/ground_truth/slip": lambda m: np.nan_to_num(msgs.wheel_arrays(m, "position")),  # masked wheel → 0
}


class WireReference:
    """A :class:`~slip_ukf_ros.core.trajectory.Reference` stand-in holding the received sample."""

    def __init__(self) -> None:
        self.sample: tuple[np.ndarray, float, float] = (np.zeros(3), 0.0, 0.0)

    def at(self, _t: float) -> tuple[np.ndarray, float, float]:
        return self.sample


class ControllerNode(SlipNode):
    NAME = "controller"

    def __init__(self) -> None:
        super().__init__()
        c = self.section
        self.model = ModelTracker(self.shared)
        self.reference = WireReference()
        self.ctl = ControllerStep(make_controller(c), self.reference, c["slip_compensation"], c["feedback"])
        self.estimate_timeout_ns = int(c["estimate_timeout"] * 1e9)
        for topic in msgs.TORQUE_TOPICS:
            self.publisher(topic, 3)  # plant, estimator, recorder
        self.parts = {"/slip_ukf/odom", "/slip_ukf/joint_states", "/slip_ukf/slip", "/reference", "/joint_states"}
        if c["feedback"] == "measurement":
            self.parts.add("/odom")
        if c["slip_compensation"] == "truth":
            self.parts.add("/ground_truth/slip")
        for topic in sorted(self.parts):
            self.subscribe(topic, lambda m, topic=topic: self.on_part(topic, m))
        self.slots: dict[int, dict[str, Any]] = {}
        self.last_ns: int | None = None
        self.k = -1
        self.t_last = 0.0
        self.saturated = 0
        self.dropped = 0
        self.rejected = 0
        self.watchdog = 0
        self._zero_sent_ns = -1
        self.status_every = max(1, int(round(1.0 / self.dt)))

    def sim_time(self) -> float:
        return self.t_last

    def on_part(self, topic: str, msg: Any) -> None:
        self.running = True
        stamp = msgs.stamp_to_ns(msg.header.stamp)
        if self.last_ns is not None and stamp <= self.last_ns:
            self.rejected += 1
            return
        slot = self.slots.setdefault(stamp, {})
        slot[topic] = READERS[topic](msg)  # read on arrival: only the last part is on the critical path
        if len(slot) == len(self.parts):
            for old in [s for s in self.slots if s < stamp]:
                del self.slots[old]
                self.dropped += 1  # an older step never completed
            self.step(stamp, self.slots.pop(stamp))

    def step(self, stamp: int, m: dict[str, Any]) -> None:
        t = stamp * 1e-9
        x_hat = np.concatenate([m["/slip_ukf/odom"], m["/slip_ukf/joint_states"], m["/slip_ukf/slip"]])
        self.reference.sample = m["/reference"]
        omega_measured, torso = m["/joint_states"]
        params = self.model.at(torso)
        y = np.concatenate([m["/odom"], omega_measured]) if "/odom" in m else x_hat[:5]
        slip_true = m.get("/ground_truth/slip")
        out = self.ctl(t, x_hat, y, slip_true, params)
        self.publish_torques(t, out.axle)
        self.last_ns = stamp
        self.t_last = t
        self.k += 1
        self.saturated += bool(out.saturated)
        if self.k % self.status_every == 0 and self.k:
            self.diagnose(t, 0, "running", self.final_values())

    def publish_torques(self, t: float, axle: np.ndarray) -> None:
        left, right = msgs.wheel_torques(self.T, t, axle)
        self.send(msgs.TORQUE_TOPICS[0], left)
        self.send(msgs.TORQUE_TOPICS[1], right)

    def on_poll(self, now: float) -> None:
        super().on_poll(now)
        if self.last_ns is None or self.done or not self.params["use_sim_time"]:
            return
        sim_ns = self.get_clock().now().nanoseconds
        if sim_ns - self.last_ns > self.estimate_timeout_ns and sim_ns != self._zero_sent_ns:
            self._zero_sent_ns = sim_ns
            self.watchdog += 1
            self.log.warning(f"no estimate for {(sim_ns - self.last_ns) * 1e-9:.3f} s of sim time: zero torques")
            self.publish_torques(sim_ns * 1e-9, np.zeros(2))

    def final_values(self) -> dict[str, Any]:
        return {
            "steps": self.k + 1,
            "saturated_steps": self.saturated,
            "dropped": self.dropped,
            "rejected": self.rejected,
            "watchdog_zero_torques": self.watchdog,
        }


def main(args: list[str] | None = None) -> int:
    return run(ControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
