"""A running check that the filter is consistent: is the NIS of its recent updates what it claims?

For a consistent filter the normalised innovation squared of an update with ``m`` measured rows,
``ν = yᵀ S⁻¹ y``, follows χ²(m), and the sum of the NIS over a window of independent updates
follows χ²(Σm) (Bar-Shalom, Li & Kirubarajan, *Estimation with Applications to Tracking and
Navigation*, 2001, §5.4). :class:`NisMonitor` keeps the last ``window_s`` seconds of updates in a
bounded deque and compares their sum with the two-sided band of χ²(Σm) at the configured
probability: above the band, the innovations are larger than the filter expects (R or Q too
small, or a force the model lacks, such as a load, a slope or a contact that differs from the
model); below it, the filter is too cautious (R or Q too large). A verdict is held until the
window has ``min_updates`` updates, so a start-up transient does not raise it.

The band is the Wilson–Hilferty quantile of :func:`~slip_ukf_ros.core.metrics.chi2_quantile`,
exact to < 1 % for the tens to thousands of degrees of freedom a window holds.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from slip_ukf_ros.core.metrics import chi2_quantile

OK, LOW, HIGH = "ok", "low", "high"


@dataclass(frozen=True)
class Verdict:
    """The window's state: ``status`` ok/low/high (``ok`` also while too few updates), the
    window's mean NIS per degree of freedom (1 when consistent), its band per degree of freedom,
    the number of updates and degrees of freedom in it, and a one-line cause and remedy."""

    status: str
    nis_per_dof: float
    band_per_dof: tuple[float, float]
    updates: int
    dof: int
    message: str


def _quantile_z(probability: float) -> float:
    """Standard-normal quantile of (1 + probability)/2 (the two-sided band's upper z)."""
    from statistics import NormalDist

    return NormalDist().inv_cdf(0.5 + probability / 2.0)


class NisMonitor:
    """Sliding-window NIS consistency check with bounded memory.

    Args:
        window_s: length of the window, s (stamps of the updates).
        probability: two-sided probability of the band (0.99: a consistent filter leaves it on
            about 1 % of windows).
        min_updates: updates needed before a verdict other than ``ok``.
        tune_hint: the command a user runs to fix a mistuned filter (named in the message).
    """

    def __init__(
        self,
        window_s: float = 5.0,
        probability: float = 0.99,
        min_updates: int = 20,
        tune_hint: str = "slip-ukf-tune BAG PARAMS.yaml --tune estimator.q_diag,estimator.r_diag",
    ) -> None:
        if not window_s > 0 or not 0 < probability < 1 or min_updates < 1:
            raise ValueError("NisMonitor: window_s > 0, 0 < probability < 1 and min_updates ≥ 1 are required")
        self.window_ns = int(round(window_s * 1e9))
        self.z = _quantile_z(probability)
        self.min_updates = min_updates
        self.tune_hint = tune_hint
        self.suggest_adaptive = True  # name estimator.adaptive as a fix (False: the filter adapts already)
        self._entries: deque[tuple[int, float, int]] = deque()
        self._sum = 0.0
        self._dof = 0
        self.windows_high = 0
        self.windows_low = 0
        self._last_status = OK

    def __len__(self) -> int:
        """Updates in the window."""
        return len(self._entries)

    def clear(self) -> None:
        """Forget every update (after a filter reset)."""
        self._entries.clear()
        self._sum, self._dof, self._last_status = 0.0, 0, OK

    def add(self, stamp_ns: int, nis: float, dof: int) -> None:
        """Add one update's NIS with its ``dof`` measured rows; a non-finite NIS (a gated or
        declined update) or ``dof`` 0 is skipped. Updates older than the window are dropped."""
        if dof <= 0 or not math.isfinite(nis):
            return
        self._entries.append((stamp_ns, nis, dof))
        self._sum += nis
        self._dof += dof
        while self._entries and self._entries[0][0] <= stamp_ns - self.window_ns:
            _, old, m = self._entries.popleft()
            self._sum -= old
            self._dof -= m
        if not self._entries:
            self._sum, self._dof = 0.0, 0

    def verdict(self) -> Verdict:
        """The current window's :class:`Verdict` (counts a transition into low/high once)."""
        n, dof = len(self._entries), self._dof
        if n < self.min_updates or dof <= 0:
            return Verdict(OK, math.nan, (math.nan, math.nan), n, dof, f"NIS check: {n} updates in the window")
        lo, hi = chi2_quantile(-self.z, dof) / dof, chi2_quantile(self.z, dof) / dof
        per_dof = max(self._sum, 0.0) / dof
        status = HIGH if per_dof > hi else LOW if per_dof < lo else OK
        if status != self._last_status:
            self.windows_high += status == HIGH
            self.windows_low += status == LOW
            self._last_status = status
        return Verdict(status, per_dof, (lo, hi), n, dof, self._message(status, per_dof, lo, hi))

    def _message(self, status: str, per_dof: float, lo: float, hi: float) -> str:
        band = f"NIS/dof {per_dof:.3g} outside [{lo:.3g}, {hi:.3g}]"
        if status == HIGH:
            return (
                f"filter inconsistent: {band}: innovations larger than Q and R allow (R or Q too small, "
                f"or a force the model lacks: load, slope, contact); fix: {self.tune_hint}"
                + (", or estimator.adaptive: innovation" if self.suggest_adaptive else "")
            )
        if status == LOW:
            return f"filter over-cautious: {band}: R or Q too large; fix: {self.tune_hint}"
        return f"NIS/dof {per_dof:.3g} inside [{lo:.3g}, {hi:.3g}]"


def monitor_from(est: dict, tune_hint: str | None = None) -> NisMonitor:
    """The :class:`NisMonitor` of an ``estimator`` section (``nis_check_window``,
    ``nis_check_probability``, ``nis_check_min_updates``)."""
    kw = {} if tune_hint is None else {"tune_hint": tune_hint}
    monitor = NisMonitor(
        float(est.get("nis_check_window", 5.0)),
        float(est.get("nis_check_probability", 0.99)),
        int(est.get("nis_check_min_updates", 20)),
        **kw,
    )
    monitor.suggest_adaptive = est.get("adaptive", "none") == "none"
    return monitor


def scan(monitor: NisMonitor, t: np.ndarray, nis: np.ndarray, dof: np.ndarray | int) -> dict:
    """Run ``monitor`` over a whole NIS series (times ``t`` s, NIS, rows per update) as the node
    runs it step by step; returns the figures of metrics.json's ``nis_check``: the first time the
    verdict left ``ok`` (s, None if never) with its status and message, the first time it was
    ``high`` (overconfident: what the node WARNs about) with its message, the fraction of the steps
    with a verdict that were out of the band, the transitions into high/low, the final verdict."""
    dof = np.broadcast_to(np.asarray(dof, dtype=int), np.shape(t))
    first: tuple[float, Verdict] | None = None
    high: tuple[float, Verdict] | None = None
    judged = out = 0
    verdict = monitor.verdict()
    for tk, value, m in zip(
        np.asarray(t, dtype=float).tolist(), np.asarray(nis, dtype=float).tolist(), dof.tolist(), strict=True
    ):
        monitor.add(int(round(tk * 1e9)), value, int(m))
        verdict = monitor.verdict()
        if math.isfinite(verdict.nis_per_dof):
            judged += 1
            out += verdict.status != OK
        if first is None and verdict.status != OK:
            first = (tk, verdict)
        if high is None and verdict.status == HIGH:
            high = (tk, verdict)
    lo, hi = verdict.band_per_dof
    return {
        "window_s": monitor.window_ns * 1e-9,
        "first_inconsistent_s": None if first is None else first[0],
        "first_status": None if first is None else first[1].status,
        "first_message": None if first is None else first[1].message,
        "first_high_s": None if high is None else high[0],
        "first_high_message": None if high is None else high[1].message,
        "fraction_out": out / judged if judged else None,
        "windows_high": monitor.windows_high,
        "windows_low": monitor.windows_low,
        "final_status": verdict.status,
        "final_nis_per_dof": None if not math.isfinite(verdict.nis_per_dof) else verdict.nis_per_dof,
        "final_band_per_dof": None if not math.isfinite(lo) else [lo, hi],
    }


def stderr_line(figures: dict, where: str) -> str | None:
    """The one line a command prints when its filter was overconfident at some point (its NIS check
    high, as the node WARNs); None otherwise (an over-cautious run is in metrics.json only)."""
    if figures.get("first_high_s") is None:
        return None
    frac = figures["fraction_out"]
    share = "" if frac is None else f", {100 * frac:.0f} % of the run out of band"
    return (
        f"{where}: NIS check at t = {figures['first_high_s']:.2f} s: {figures['first_high_message']}"
        f" (final {figures['final_status']}{share})"
    )
