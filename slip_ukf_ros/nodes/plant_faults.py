"""Fault injection on the plant node's measurements (all off by default; docs/faults.md).

Per step, drawn from a third child of the seed's SeedSequence (:func:`factory.fault_stream`, so the
plant noise and the filter do not change): ``fault_drop_fraction`` of the measurements (``/odom``
and ``/joint_states`` of a step) are not published; ``fault_delay_fraction`` go out
``fault_delay_steps`` steps late with their own stamp; ``fault_outlier_fraction`` get
N(0, ``fault_outlier_std``²) added to each of the five values; ``fault_nonfinite_fraction`` get one
value replaced by NaN, +inf or −inf. At most one fault per measurement, in that order: drop, delay,
non-finite, outlier, so every count downstream is exact.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from slip_ukf_ros.compose.factory import fault_stream

#: The counters, as the plant's ``running`` and ``final`` statuses name them.
COUNTS = ("fault_dropped", "fault_delayed", "fault_outliers", "fault_nonfinite")


class MeasurementFaults:
    """The faults of the plant node's section (``fault_*``) and what they did: :attr:`counts`, and
    the delayed measurements still held (:attr:`delayed`: (release step, /odom, /joint_states))."""

    def __init__(self, section: dict[str, Any], seed: int) -> None:
        self.fractions = {k: float(section[f"fault_{k}_fraction"]) for k in ("drop", "delay", "outlier", "nonfinite")}
        self.outlier_std = section["fault_outlier_std"]
        self.delay_steps = int(section["fault_delay_steps"])
        self.rng = fault_stream(seed) if any(self.fractions.values()) else None
        self.counts = dict.fromkeys(COUNTS, 0)
        self.delayed: list[tuple[int, Any, Any]] = []

    @property
    def on(self) -> bool:
        """Whether any fault is drawn at all (every fraction 0: no random stream, nothing to do)."""
        return self.rng is not None

    def draw(self, y: np.ndarray) -> tuple[np.ndarray, str | None, tuple[int, float] | None]:
        """Faults for this step's measurement ``y`` (x, y, θ, ω_L, ω_R): (the values to send,
        'drop' / 'delay' / None, the value to break: (index in y, NaN or ±inf) or None)."""
        rng, f = self.rng, self.fractions
        u = rng.random(6)  # a fixed number of draws per step: each kind keeps its own sequence
        z = rng.standard_normal(5)
        if u[0] < f["drop"]:
            self.counts["fault_dropped"] += 1
            return y, "drop", None
        if u[1] < f["delay"]:
            self.counts["fault_delayed"] += 1
            return y, "delay", None
        if u[3] < f["nonfinite"]:
            self.counts["fault_nonfinite"] += 1
            return y, None, (min(4, int(u[4] * 5)), (math.nan, math.inf, -math.inf)[min(2, int(u[5] * 3))])
        if u[2] < f["outlier"]:
            self.counts["fault_outliers"] += 1
            return y + self.outlier_std * z, None, None
        return y, None, None

    def hold(self, k: int, odom: Any, joints: Any) -> None:
        """Keep step ``k``'s messages for ``fault_delay_steps`` steps."""
        self.delayed.append((k + self.delay_steps, odom, joints))

    def due(self, k: int, everything: bool = False) -> list[tuple[Any, Any]]:
        """The held (/odom, /joint_states) pairs due at step ``k`` (all of them: ``everything``),
        in the order they were held; they are no longer held."""
        out = [(odom, joints) for release, odom, joints in self.delayed if everything or release <= k]
        self.delayed = [item for item in self.delayed if not (everything or item[0] <= k)]
        return out


def break_value(odom: Any, joints: Any, broken: tuple[int, float]) -> None:
    """Put the non-finite value into the message field of y[index] (θ: the quaternion's z)."""
    index, value = broken
    if index == 0:
        odom.pose.pose.position.x = value
    elif index == 1:
        odom.pose.pose.position.y = value
    elif index == 2:
        odom.pose.pose.orientation.z = value
    else:
        joints.velocity[index - 3] = value
