"""``trajectory`` node: publishes the reference of :mod:`slip_ukf_ros.core.trajectory`.

Driven by ``/clock`` (its own reliable subscription, not the time source's best-effort one), so
it is in lock-step with the plant: for every clock value t_k it publishes ``/reference`` stamped
t_k (pose q_r, twist.linear.x = v_r, twist.angular.z = ω_r). ``/reference_path`` (the whole path,
transient local) is published once, when every endpoint is matched.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from slip_ukf_ros import msgs as M
from slip_ukf_ros.factory import make_reference_from, step_count
from slip_ukf_ros.nodes.common import trace, SlipNode, run

PATH_POSES = 1000  # at most this many poses in /reference_path


class TrajectoryNode(SlipNode):
    NAME = "trajectory"

    def __init__(self) -> None:
        super().__init__()
        self.reference = make_reference_from(self.section)
        self.publisher("/reference", 2)  # controller, recorder
        self.publisher("/reference_path", 1)
        self.subscribe("/clock", self.on_clock)
        self.last_ns = -1
        self.t_last = 0.0
        self.k = -1
        self.rejected = 0
        self.path_sent = False
        self.status_every = max(1, int(round(1.0 / self.dt)))

    def sim_time(self) -> float:
        return self.t_last

    def on_ready(self) -> None:
        if self.path_sent:
            return
        self.path_sent = True
        n = min(step_count(self.config), PATH_POSES) + 1
        poses, _, _ = self.reference.sample(np.linspace(0.0, self.shared["duration"], n))
        self.send("/reference_path", M.path(self.T, 0.0, poses))

    def on_clock(self, msg: Any) -> None:
        trace("T0")
        self.running = True
        stamp = M.stamp_to_ns(msg.clock)
        if stamp <= self.last_ns:
            self.rejected += 1
            return
        self.last_ns = stamp
        t = stamp * 1e-9
        self.t_last = t
        q_r, v_r, w_r = self.reference.at(t)
        self.send("/reference", M.odometry(self.T, t, q_r, (v_r, w_r)))
        trace("T1")
        self.k += 1
        if self.k % self.status_every == 0 and self.k:
            self.diagnose(t, 0, "running", self.final_values())

    def final_values(self) -> dict[str, Any]:
        return {"steps": self.k + 1, "rejected": self.rejected}


def main(args: list[str] | None = None) -> int:
    return run(TrajectoryNode, args)


if __name__ == "__main__":
    sys.exit(main())
