"""The estimator's outputs: a mixin of :class:`~slip_ukf_ros.nodes.estimator.EstimatorNode`.

Each engine step publishes, stamped with its measurement's stamp: ``/slip_ukf/odom``,
``/slip_ukf/joint_states``, ``/slip_ukf/slip``, ``/slip_ukf/covariance``, ``/slip_ukf/nis`` and
one ``/slip_ukf/step_status``; with the load states (``estimator.model: load``) also
``/slip_ukf/load`` (:data:`~slip_ukf_ros.wire.robot_msgs.LOAD_TOPIC`: F and M, their variances in
``/slip_ukf/covariance``, which then is the full 9 × 9 P, the load's rows last). The 1 Hz
summary and the final values are built here from the node's counters (their meaning: the
estimator rows of docs/faults.md) and its running NIS check (nodes/estimator_health.py: WARN
while the filter is inconsistent).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from slip_ukf_ros.core.engine import Step
from slip_ukf_ros.core.fusion_loop import step_nis
from slip_ukf_ros.core.load_filter import load_slice
from slip_ukf_ros.core.twist import body_twist
from slip_ukf_ros.nodes.common import yield_cpu
from slip_ukf_ros.wire import msgs, robot_msgs

STEP_STATUS = "/slip_ukf/step_status"  # one status per step: the counters, for tests and analysis


class EstimatorOutputs:
    """Publishing an estimate and summarising the run (attributes are the estimator node's)."""

    NAME: str
    load_where: slice | None
    count: dict[str, int]
    engine: Any

    def load_output(self) -> slice | None:
        """Where the filter keeps the load (F, M), and its topic's publisher (recorder, and the
        controller with ``load_compensation``); None (no topic) for a filter without load states."""
        where = load_slice(self.ukf.batch)
        if where is not None:
            self.publisher(robot_msgs.LOAD_TOPIC, 1)
        return where

    def publish_step(self, result: Step, tic: float, repairs: int) -> None:
        """Publish the estimate of one engine step and its status."""
        ukf, params, stamp = self.ukf, result.params, result.stamp_ns
        nis = float(result.nis[0])
        gated = bool(result.gated[0])
        self.count["gated"] += gated
        self.step_times.append(time.perf_counter() - tic)
        gap = self.cadence.gap(stamp)
        self.k += 1
        self.last_ns = stamp
        updated = bool(result.rows) and not gated
        level = 0 if (updated and not gap and self.repairs == repairs) else 1  # sub-steps are no gap
        self.last_updated = updated
        t = stamp * 1e-9
        self.t_last = t
        self.nis.append(nis)
        self.health.add(result)  # the running NIS check (nodes/estimator_health.py)
        x, P = result.x[0], result.P[0]
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
            self.reinitialise(f"non-finite filter state at t = {t:.3f} s", level=2)  # ERROR: in the summary too
            fresh = self.ukf.batch if self.load_where is not None else None  # (the load UKF's x is the seven)
            x, P, level = (fresh.x[0], fresh.P[0], 2) if fresh is not None else (self.ukf.x, self.ukf.P, 2)
        twist, twist_cov = body_twist(params, x, P)
        W, t = self.wire, msgs.Nanoseconds(stamp)  # the measurement's stamp, exactly
        self.send("/slip_ukf/odom", W.odometry(t, x[:3], twist, P[:3, :3], twist_cov, **self.frames))
        torso = self.last_torso if math.isfinite(self.last_torso) else None  # as /joint_states carries it
        self.send("/slip_ukf/joint_states", W.measured_joint_states(t, x[3:5], torso, self.joints))
        self.send("/slip_ukf/slip", W.joint_state(t, self.joints, position=x[5:7], velocity=np.diag(P)[5:7]))
        if self.load_where is not None:  # estimator.model: load (F, M) in the base frame
            wrench = robot_msgs.load_wrench(self.T, t, x[self.load_where], self.frames["child"])
            self.send(robot_msgs.LOAD_TOPIC, wrench)
        yield_cpu()  # the controller has what it needs
        self.send("/slip_ukf/covariance", W.covariance_array(P))
        self.live_tf and self.live_tf.send(t, x)  # /tf where tf2_msgs imports (nodes/tf_live.py)
        nis_rows = step_nis(result) if result.parts else (nis, len(result.rows))  # fused: every update of the step
        self.send("/slip_ukf/nis", W.nis(t, *nis_rows, gated))
        values: dict[str, Any] = {"step": self.k, "nis": nis, "updated": int(self.last_updated)}
        if gated:
            values["nis_rejected"] = float(ukf.batch.nis_raw[0])
        values.update(self.figures())
        values["ukf_step_us"] = self.step_times.last * 1e6
        self.send(STEP_STATUS, W.diagnostics(t, self.NAME, level, "step", values))

    def figures(self) -> dict[str, Any]:
        count = dict(self.count)
        engine = self.engine.figures()  # late input of the asynchronous path (rewound or rejected)
        for key in ("rejected_old", "rejected_duplicate"):
            count[key] += engine.pop(key)
        rejected = (
            sum(count[k] for k in ("rejected_nonfinite", "rejected_old", "rejected_duplicate", "rejected_incomplete"))
            + self.checks.rejections.rejected
        )
        count.update(self.checks.figures())
        openings = self.openings_before + int(self.ukf.batch.gate_openings[0])
        return {"repairs": self.repairs, "rejected": rejected, **count, **engine, "gate_suspensions": openings}

    def summary(self) -> tuple[int, str, dict[str, Any]]:
        """WARN while ``sensor_timeout`` has passed without a measurement or when steps were
        predicted only (measurement missing past ``measurement_timeout``) since the last summary;
        a re-initialisation since then is an ERROR (an event status, see :meth:`diagnose`)."""
        values = self.figures()
        n_times, n_pred = self._summary_at
        self._summary_at = (len(self.step_times), self.count["predicted_only"])
        times = self.step_times.since(n_times)
        values["steps"] = self.k + 1
        values["ukf_step_us"] = float(np.median(times) * 1e6) if times.size else math.nan
        values.update(self.health.figures())
        if self.silent:
            return 1, "no measurements: predicting", values
        if self.count["predicted_only"] > n_pred:
            return 1, f"measurements missing: {self.count['predicted_only'] - n_pred} step(s) predicted only", values
        inconsistent = self.health.warning()
        return (0, "running", values) if inconsistent is None else (1, inconsistent, values)

    def final_values(self) -> dict[str, Any]:
        return {
            "steps": self.k + 1,
            **self.figures(),
            "ukf_step_us_median": self.step_times.median() * 1e6,
            "anis": self.nis.mean(),
            **self.health.figures(),
        }
