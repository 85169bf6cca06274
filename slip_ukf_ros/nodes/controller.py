"""``controller`` node: the backstepping torque controller of :mod:`slip_ukf_ros.core.control`.

Step k: the estimate stamped t_k (``/slip_ukf/odom`` pose, ``/slip_ukf/joint_states`` ω̂,
``/slip_ukf/slip`` î) and ``/reference`` stamped t_k (q_r, v_r, ω_r), paired by header stamp; the
torso height for the model comes with the estimate (``/slip_ukf/joint_states``, the height the estimator used), so a
measurement the plant lost does not hold the controller up; ``/odom`` and ``/joint_states``
stamped t_k with ``feedback: measurement``; ``/ground_truth/slip`` when ``slip_compensation`` is
``truth``. The step is the in-process :class:`~slip_ukf_ros.core.loop.ControllerStep` with the
reference taken from the wire; it publishes ``/wheel_left/torque`` and ``/wheel_right/torque``
stamped t_k (axle torques, N·m).

Faults (docs/faults.md), each counted in the ``running`` and ``final`` statuses:
- torques are saturated at ``torque_limit`` (``saturated_steps``) and slip estimates clamped to
  ``[0, slip_clamp]`` before ``1/(1 − i)`` (the core does both); a reference jump gives a bounded
  demand (filtered ξ̇_d) and in any case no torque beyond the limit;
- an input with NaN/inf, or a non-finite torque out of the law, gives zero torques for that step
  and an ERROR status (``rejected_nonfinite``, ``nonfinite_torques``);
- watchdog: with no estimate for ``estimate_timeout`` seconds of sim time while ``/clock``
  advances it sends zero torques stamped with the current sim time (``watchdog_zero_torques``)
  and an ERROR status (message ``no estimate``), repeated every second of sim time, until
  estimates return (an OK status ``estimates back``).
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np

from slip_ukf_ros import msgs
from slip_ukf_ros.core.loop import ControllerStep
from slip_ukf_ros.factory import make_controller_step
from slip_ukf_ros.nodes.common import ModelTracker, SlipNode, run


def _reference(msg: Any) -> tuple[np.ndarray, float, float]:
    _, q_r, eta_r, _ = msgs.odometry_to_arrays(msg)
    return q_r, float(eta_r[0]), float(eta_r[1])


def _joints(msg: Any) -> tuple[np.ndarray, float]:
    return msgs.wheel_arrays(msg, "velocity"), msgs.joint_state_to_dict(msg).get(msgs.TORSO_JOINT, (np.nan,))[0]


#: what the controller takes from each input message
READERS = {
    "/slip_ukf/odom": lambda m: msgs.odometry_to_arrays(m)[1],
    "/slip_ukf/joint_states": _joints,  # estimated wheel speeds and the torso height the estimator used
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
        self.ctl: ControllerStep = make_controller_step(c, self.reference)
        self.estimate_timeout_ns = int(c["estimate_timeout"] * 1e9)
        for topic in msgs.TORQUE_TOPICS:
            self.publisher(topic, 3)  # plant, estimator, recorder
        self.parts = {"/slip_ukf/odom", "/slip_ukf/joint_states", "/slip_ukf/slip", "/reference"}
        if c["feedback"] == "measurement":
            self.parts |= {"/odom", "/joint_states"}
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
        self.nonfinite_inputs = 0
        self.nonfinite_torques = 0
        self.timed_out_since: int | None = None  # sim ns of the last estimate when the watchdog fired
        self._next_watchdog_status = 0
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
        omega_hat, torso = m["/slip_ukf/joint_states"]
        x_hat = np.concatenate([m["/slip_ukf/odom"], omega_hat, m["/slip_ukf/slip"]])
        self.reference.sample = m["/reference"]
        params = self.model.at(torso)
        y = np.concatenate([m["/odom"], m["/joint_states"][0]]) if "/odom" in m else x_hat[:5]
        slip_true = m.get("/ground_truth/slip")
        q_r, v_r, w_r = m["/reference"]
        if self.timed_out_since is not None:
            self.log.info(f"estimates back at t = {t:.3f} s")
            self.diagnose(t, 0, "estimates back", {"after_s": (stamp - self.timed_out_since) * 1e-9})
            self.timed_out_since = None
        finite_in = np.all(np.isfinite(x_hat)) and np.all(np.isfinite(y)) and np.all(np.isfinite(q_r)) and (
            math.isfinite(v_r) and math.isfinite(w_r)) and (slip_true is None or np.all(np.isfinite(slip_true)))
        if not finite_in:
            self.nonfinite_inputs += 1
            self.diagnose(t, 2, "non-finite input: zero torques", self.final_values())
            axle, saturated = np.zeros(2), False
        else:
            out = self.ctl(t, x_hat, y, slip_true, params)
            axle, saturated = out.axle, bool(out.saturated)
            if not np.all(np.isfinite(axle)):
                self.nonfinite_torques += 1
                self.diagnose(t, 2, "non-finite torque: zero torques", self.final_values())
                axle = np.zeros(2)
        self.publish_torques(t, axle)
        self.last_ns = stamp
        self.t_last = t
        self.k += 1
        self.saturated += saturated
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
            first = self.timed_out_since is None
            if first:
                self.timed_out_since = self.last_ns
                self.log.error(f"no estimate for {(sim_ns - self.last_ns) * 1e-9:.3f} s of sim time: zero torques")
            self.publish_torques(sim_ns * 1e-9, np.zeros(2))
            if first or sim_ns >= self._next_watchdog_status:
                self._next_watchdog_status = sim_ns + 1_000_000_000
                self.diagnose(sim_ns * 1e-9, 2, "no estimate", {
                    "since_s": (sim_ns - self.last_ns) * 1e-9, "timeout_s": self.estimate_timeout_ns * 1e-9,
                    **self.final_values()})

    def final_values(self) -> dict[str, Any]:
        return {
            "steps": self.k + 1,
            "saturated_steps": self.saturated,
            "dropped": self.dropped,
            "rejected": self.rejected,
            "watchdog_zero_torques": self.watchdog,
            "rejected_nonfinite": self.nonfinite_inputs,
            "nonfinite_torques": self.nonfinite_torques,
        }


def main(args: list[str] | None = None) -> int:
    return run(ControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
