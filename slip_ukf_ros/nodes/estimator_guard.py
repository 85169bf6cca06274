"""The estimator's answers to time that jumps and to ``~/reset`` (docs/faults.md): a mixin of
:class:`~slip_ukf_ros.nodes.estimator.EstimatorNode` that keeps the node's own module to its steps.

A measurement's stamp is first put to :class:`~slip_ukf_ros.nodes.validation.InputChecks`: off the
stream's time it is rejected (counted, an ERROR status for the first one). The first stamp of a
clock that jumped (forward or back, confirmed by ``time_jump_confirm`` of agreeing stamps)
*re-anchors* the filter: the robot moved on, only its clock jumped, so the state and covariance
are kept (the slips with them) and the next measurement, whatever its stamp, is an update
without a prediction; nothing queued or held on the old time is kept. A ``/clock`` that went
back (a replay restarted, a sim reset) and ``~/reset`` start a new filter.
"""

from __future__ import annotations

from typing import Any


class GuardedInputs:
    """Stamp admission and restarts of the estimator (attributes are the estimator node's)."""

    checks: Any
    clock_ns: int | None

    def admit(self, topic: str, stamp: int) -> bool:
        """Whether a measurement stamped ``stamp`` (ns) is on the stream's time; the first one of
        a clock that jumped re-anchors the filter (the checks' ERROR status, and a log line)."""
        verdict = self.checks.stamp(topic, stamp, self.clock_ns)
        if verdict == "jump":
            self.forget_time()
            self.engine.reset(self.ukf.batch)  # its time forgotten, its state kept
            self.log.warning(
                f"filter re-anchored: time jumped by {self.checks.time.jump_ns * 1e-9:.3f} s on "
                f"{topic}; its state kept, the next measurement updates it"
            )
        return verdict != "rejected"

    def clock_back(self, t_ns: int) -> None:
        """``/clock`` went back to ``t_ns`` (a replay restarted, a sim reset): start again there."""
        assert self.clock_ns is not None
        self.checks.reset()
        self.checks.count["time_jumps"] += 1
        self.restart(f"time jump: /clock went back from {self.clock_ns * 1e-9:.3f} s to {t_ns * 1e-9:.3f} s")

    def restart(self, reason: str, level: int = 2) -> None:
        """A new filter started by the next measurement, whatever its stamp; nothing queued or
        held from before (measurements, torques, deadlines, the newest stamps) is kept."""
        self.forget_time()
        self.reinitialise(reason, level)

    def forget_time(self) -> None:
        """Drop everything queued or held on the stream's time (measurements, torques, deadlines,
        the newest stamps)."""
        self.meas.clear()
        self.torques.clear()
        self.applied_ns = -1
        self.engine.clear()
        self.due.clear()
        self.last_ns = None
        self.rx_stamp = 0
        self.cadence.reset()

    def on_reset(self, _request: Any, response: Any) -> Any:
        """``~/reset`` (std_srvs/Trigger): always works, whatever stamps came before."""
        self.checks.reset()
        self.restart("~/reset service", level=1)
        response.success = True
        response.message = f"filter re-initialised at t = {self.t_last:.3f} s; the next measurement starts it"
        return response
