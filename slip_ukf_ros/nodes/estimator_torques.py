"""The estimator's torque inputs: a mixin of :class:`~slip_ukf_ros.nodes.estimator.EstimatorNode`.

``estimator.torque_source`` ``applied`` takes the plant's ``/slip_ukf/applied_torque`` (what it
integrated over [t_k, t_{k+1}], stamped t_k), ``wrench`` the commands (``/wheel_left/torque``,
``/wheel_right/torque``), ``joint_states`` the wheels' effort (read with the measurement, in
:meth:`~slip_ukf_ros.nodes.estimator.EstimatorNode.on_joints`); ``auto`` resolves to ``applied`` or
``wrench`` at the first measurement by :func:`slip_ukf_ros.core.torques.resolve_source`. A
non-finite torque is counted and replaced by the one in force before it (core/torques.py's rule).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from slip_ukf_ros.core.torques import resolve_source
from slip_ukf_ros.wire import APPLIED_TORQUE_TOPIC, msgs


class TorqueInputs:
    """Where the prediction's torques come from (attributes are the estimator node's)."""

    checks: Any
    clock_ns: int | None
    engine: Any
    torque_source: str

    def resolve_source(self) -> None:
        """``auto`` by core/torques.py: ``applied`` if a plant publishes its applied torques (created before its
        measurements: matched by now), else ``wrench``; said once. ``applied``: the command subscriptions go."""
        if self.torque_source == "auto":
            applied = self._subs[APPLIED_TORQUE_TOPIC].get_publisher_count() > 0
            self.torque_source = resolve_source("auto", applied)  # the simulator's rule too
            self.log.info(
                f"torque source: {self.torque_source} ("
                f"{APPLIED_TORQUE_TOPIC if applied else 'no applied torque published: the commands'})"
            )
            if not applied:
                self.unsubscribe(APPLIED_TORQUE_TOPIC)
        if self.torque_source == "applied" and msgs.TORQUE_TOPICS[0] in self._subs:
            for topic in msgs.TORQUE_TOPICS:
                self.unsubscribe(topic)

    def on_applied(self, msg: Any) -> None:
        """The plant's axle torques integrated over [t_k, t_{k+1}], stamped t_k: the prediction's input."""
        self.resolve_source()
        if self.torque_source != "applied":
            return
        stamp = msgs.stamp_to_ns(msg.header.stamp)
        if self.checks.future(APPLIED_TORQUE_TOPIC, stamp, self.clock_ns):
            return
        tau = msgs.wheel_arrays(msg, "effort", self.joints)
        if not np.all(np.isfinite(tau)):
            self.count["rejected_torques"] += 1
            tau = np.where(np.isfinite(tau), tau, self.engine.torque_at(stamp - 1))
        self.engine.add_torque(stamp, tau)
        self.applied_ns = max(self.applied_ns, stamp)
        if self.paired is False:
            self.run_engine()
        else:
            self.process()

    def on_torque(self, side: int, msg: Any) -> None:
        if self.torque_source == "applied":
            return  # the plant's applied pair is used instead of the command
        stamp = msgs.stamp_to_ns(msg.header.stamp)
        if self.checks.future(msgs.TORQUE_TOPICS[side], stamp, self.clock_ns):
            return
        value = msgs.wrench_axle_torque(msg)
        if not math.isfinite(value):
            self.count["rejected_torques"] += 1
        pair = self.torques.setdefault(stamp, [None, None])
        pair[side] = value
        if None not in pair:
            self.engine.add_torque(stamp, self.usable(pair, stamp))
        if self.paired is False:
            self.run_engine()  # a late pair rewinds the filter
        else:
            self.process()

    def usable(self, pair: list[float | None], stamp: int) -> np.ndarray:
        """A complete torque pair with non-finite values replaced by those in force before it."""
        tau = np.array(pair, dtype=float)
        bad = ~np.isfinite(tau)
        if bad.any():
            tau[bad] = self.engine.torque_at(stamp - 1)[bad]
        return tau

    def torques_ready(self, stamp: int, gap: int, n: int, expired: bool) -> bool:
        """Whether the step to ``stamp`` (``n`` predictions over ``gap`` ns from the last one) may
        be taken now. ``applied``: once the plant's pair of the last prediction's stamp is in (the
        plant sends each one before the next measurement, in order: it always comes); only an
        expired ``measurement_timeout`` goes on without it. ``wrench``: the answer to the last
        estimate published (τ_{k−1} when there is no gap) is on its way unless time has moved on;
        torques inside a gap answer no estimate of ours and are used if they are there."""
        if expired or self.torque_source == "joint_states":
            return True
        if self.torque_source == "applied":
            return self.applied_ns >= self.last_ns + round((n - 1) * gap / n)
        later = any(s > stamp for s in self.meas) or (self.clock_ns is not None and self.clock_ns > stamp)
        return later or self.engine.has_torque(self.last_ns)
