"""Piecewise-linear profiles in time: prescribed slip (SPEC §6, the report's (8), (9)), torso lift."""

from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PiecewiseLinear:
    """``f(t)`` through breakpoints ``(times[k], values[k])``; constant outside them.

    A repeated time is a step: at exactly that time the later value holds (right-continuous).
    ``times`` must not decrease.
    """

    times: tuple[float, ...]
    values: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.times) != len(self.values) or not self.times:
            raise ValueError("PiecewiseLinear needs equally many (≥ 1) times and values")
        if np.any(np.diff(self.times) < 0):
            raise ValueError(f"PiecewiseLinear times must not decrease, got {self.times}")

    def value(self, t: float) -> float:
        """Value at one time ``t`` (s); the scalar fast path of :meth:`__call__`."""
        times, values = self.times, self.values
        k = bisect.bisect_right(times, t) - 1
        if k < 0:
            return float(values[0])
        if k >= len(times) - 1:
            return float(values[-1])
        return float(values[k] + (t - times[k]) / (times[k + 1] - times[k]) * (values[k + 1] - values[k]))

    def __call__(self, t: float | np.ndarray) -> np.ndarray:
        """Value(s) at time(s) ``t`` (s)."""
        times = np.asarray(self.times, dtype=float)
        values = np.asarray(self.values, dtype=float)
        t = np.asarray(t, dtype=float)
        k = np.searchsorted(times, t, side="right") - 1
        inside = (k >= 0) & (k < len(times) - 1)
        k0 = np.clip(k, 0, len(times) - 1)
        k1 = np.clip(k + 1, 0, len(times) - 1)
        span = times[k1] - times[k0]
        frac = np.where(inside & (span > 0), (t - times[k0]) / np.where(span > 0, span, 1.0), 0.0)
        out = values[k0] + frac * (values[k1] - values[k0])
        return np.where(k < 0, values[0], out)
