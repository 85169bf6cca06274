"""``trajectory`` node: publishes the reference of :mod:`slip_ukf_ros.core.trajectory`.

Driven by the plant's step times, so it is in lock-step with the plant: for every step time t_k
it publishes ``/reference`` stamped t_k (pose q_r, twist.linear.x = v_r, twist.angular.z = ω_r),
on whichever comes first of ``/odom`` stamped t_k (read raw: only the header stamp is taken; the
plant sends it first, so the reference is ready before the estimate reaches the controller) and
``/clock`` = t_k (the plant sends it last, every step: a lost measurement does not cost the
reference). The second of the two is the expected repeat; a stamp older than the newest (a
measurement delivered late) is rejected and counted. The reference starts at the first stamp
seen: t_k is evaluated as ``t_k − t_first`` (0 in lock-step, where the first step is t = 0; on a
real robot the stamps are wall-clock times), and ``/reference`` keeps the stamps t_k.
``/reference_path`` (the whole path, transient local) is published once, when every endpoint
is matched.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from slip_ukf_ros.compose.factory import make_reference_from, step_count
from slip_ukf_ros.nodes.common import SlipNode
from slip_ukf_ros.nodes.messaging import cdr_stamp_ns
from slip_ukf_ros.nodes.runner import run
from slip_ukf_ros.wire import msgs

PATH_POSES = 1000  # at most this many poses in /reference_path


class TrajectoryNode(SlipNode):
    NAME = "trajectory"

    def __init__(self) -> None:
        super().__init__()
        self.reference = make_reference_from(self.section)
        self.publisher("/reference", 2)  # controller, recorder
        self.publisher("/reference_path", 1)
        self.subscribe("/odom", self.on_step, decode=False)
        # readiness waits for /clock on sim time only (lock-step); a robot's drivers publish none
        self.subscribe("/clock", self.on_step, publishers=int(self.params["use_sim_time"]), decode=False)
        self.last_ns = -1
        self.first_ns: int | None = None  # the reference's time 0
        self.t_last = 0.0
        self.k = -1
        self.rejected = 0
        self.path_sent = False

    def sim_time(self) -> float:
        return self.t_last

    def on_ready(self) -> None:
        if self.path_sent:
            return
        self.path_sent = True
        n = min(step_count(self.config), PATH_POSES) + 1
        poses, _, _ = self.reference.sample(np.linspace(0.0, self.shared["duration"], n))
        self.send("/reference_path", msgs.path(self.T, 0.0, poses))

    def on_step(self, raw: bytes) -> None:
        self.running = True
        stamp = cdr_stamp_ns(raw)
        if stamp <= self.last_ns:
            self.rejected += stamp < self.last_ns  # equal: the same step seen on the other topic
            return
        self.last_ns = stamp
        if self.first_ns is None:
            self.first_ns = stamp
        t = stamp * 1e-9
        self.t_last = t
        q_r, v_r, w_r = self.reference.at((stamp - self.first_ns) * 1e-9)
        self.send("/reference", self.wire.odometry(msgs.Nanoseconds(stamp), q_r, (v_r, w_r)))
        self.k += 1

    def final_values(self) -> dict[str, Any]:
        return {"steps": self.k + 1, "rejected": self.rejected}


def main(args: list[str] | None = None) -> int:
    return run(TrajectoryNode, args)


if __name__ == "__main__":
    sys.exit(main())
