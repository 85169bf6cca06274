"""Per-step figures of a node kept in bounded memory: a node runs for days at 100 Hz.

- :class:`StepTimes`: wall times of the steps (s) in a ring of :data:`RING` samples (the 1 Hz
  summary's median of the last second) and a histogram of the whole run (its median): exact while
  the run has at most :data:`RING` steps, else to a bin's width (0.6 %);
- :class:`RunningMean`: the mean of the finite values (the run's ANIS) without keeping them;
- :class:`Cadence`: the steps' usual interval (median of the last :data:`CADENCE_KEPT`), so
  that a *gap* (an interval over twice it) is told apart from an input rate below 1/dt, whose
  intervals are predicted in sub-steps as normal operation.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

RING = 65536  # samples kept exactly (≈ 11 min at 100 Hz)
_BINS_PER_DECADE = 400
_LO, _HI = -8.0, 2.0  # log10 s: 10 ns … 100 s
_EDGES = np.logspace(_LO, _HI, int((_HI - _LO) * _BINS_PER_DECADE) + 1)
CADENCE_KEPT = 15


class StepTimes:
    """Wall times (s) of the steps: bounded whatever the run's length."""

    def __init__(self) -> None:
        self._ring = np.zeros(RING)
        self._n = 0
        self._hist = np.zeros(len(_EDGES) + 1, dtype=np.int64)

    def append(self, seconds: float) -> None:
        self._ring[self._n % RING] = seconds
        self._n += 1
        self._hist[np.searchsorted(_EDGES, seconds)] += 1

    def __len__(self) -> int:
        return self._n

    @property
    def nbytes(self) -> int:
        """Memory of what is kept (bytes): the ring of the last :data:`RING` samples and the
        histogram, the same whatever the run's length."""
        return self._ring.nbytes + self._hist.nbytes

    @property
    def last(self) -> float:
        return float(self._ring[(self._n - 1) % RING]) if self._n else math.nan

    def since(self, n: int) -> np.ndarray:
        """The samples appended after the first ``n`` (at most the last :data:`RING`)."""
        k = min(self._n - n, RING)
        if k <= 0:
            return np.zeros(0)
        idx = np.arange(self._n - k, self._n) % RING
        return self._ring[idx]

    def median(self) -> float:
        """The run's median (s): exact up to :data:`RING` steps, else the histogram's bin centre."""
        if self._n == 0:
            return math.nan
        if self._n <= RING:
            return float(np.median(self._ring[: self._n]))
        k = int(np.searchsorted(np.cumsum(self._hist), (self._n + 1) / 2))
        lo = _EDGES[max(0, k - 1)]
        hi = _EDGES[min(len(_EDGES) - 1, k)]
        return float(math.sqrt(lo * hi))


class RunningMean:
    """Mean of the finite values appended (NaN: skipped; none: NaN)."""

    def __init__(self) -> None:
        self.total = 0.0
        self.n = 0

    def append(self, value: float) -> None:
        if math.isfinite(value):
            self.total += value
            self.n += 1

    def mean(self) -> float:
        return self.total / self.n if self.n else math.nan


class Cadence:
    """Intervals (ns) between steps: whether one is a gap in the input rather than its rate."""

    def __init__(self) -> None:
        self._intervals: deque[int] = deque(maxlen=CADENCE_KEPT)
        self._last: int | None = None

    def reset(self) -> None:
        self._intervals.clear()
        self._last = None

    def gap(self, stamp_ns: int) -> bool:
        """Record the step at ``stamp_ns``; True when its interval is over twice the usual one."""
        last, self._last = self._last, stamp_ns
        if last is None or stamp_ns <= last:
            return False
        interval = stamp_ns - last
        usual = sorted(self._intervals)[len(self._intervals) // 2] if self._intervals else None
        self._intervals.append(interval)
        return usual is not None and interval > 2 * usual
