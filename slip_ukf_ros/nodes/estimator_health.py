"""The estimator node's running NIS check (core/consistency.py): a WARN in its 1 Hz diagnostics
while the filter is overconfident (its window's NIS above the band), and one log line, on
entering that state, naming the likely cause and the ``slip-ukf-tune`` command that fixes it.

Below the band (over-cautious: Q or R larger than the innovations say) the summary stays OK with
``nis_check: low`` among its values and one info line is logged: such a filter's covariance
over-covers its error, so its estimate is honest if slow; the report's own settings (E1–E3, E6,
E7: NIS/dof 0.53; E5: 0.02) and the creep files (E9–E11: 0.56–0.57) are of this kind, against a
band of [0.93, 1.07] for 5 s windows. Above the band the covariance claims more than the filter knows —
the report's E8 filter on PyBullet reads slip 0.5 against 0.03 with NIS/dof in the thousands.

Every published step adds its NIS with its degrees of freedom (the rows it measured; a gated or
predicted-only step adds nothing) to a :class:`~slip_ukf_ros.core.consistency.NisMonitor` with the
``estimator`` section's window and band (``nis_check_window``, ``nis_check_probability``,
``nis_check_min_updates``); a re-initialised filter starts a new window. The simulator and
re-estimation run the same monitor over their NIS series (analysis/run_health.py), so the three
agree on when a run left its band.
"""

from __future__ import annotations

from typing import Any

from slip_ukf_ros.core.consistency import HIGH, LOW, OK, Verdict, monitor_from
from slip_ukf_ros.core.engine import Step

TUNE_HINT = "slip-ukf-tune BAG PARAMS.yaml --tune estimator.q_diag,estimator.r_diag --out DIR"


class EstimatorHealth:
    """The NIS check of one estimator node (``log``: the node's logger)."""

    def __init__(self, section: dict[str, Any], log: Any) -> None:
        self.monitor = monitor_from(section, TUNE_HINT)
        self.log = log
        self.verdict: Verdict = self.monitor.verdict()
        self._reported = OK  # the status the last log line named

    def add(self, result: Step) -> None:
        """One published step (its NIS and rows; NaN or no rows: nothing)."""
        stamp = result.stamp_ns
        self.monitor.add(stamp, float(result.nis[0]), len(result.rows))
        self.verdict = self.monitor.verdict()
        status = self.verdict.status
        if status != self._reported:
            if status == HIGH:
                self.log.warning(f"t = {stamp * 1e-9:.2f} s: {self.verdict.message}")
            elif status == LOW:
                self.log.info(f"t = {stamp * 1e-9:.2f} s: {self.verdict.message}")
            else:
                self.log.info(f"t = {stamp * 1e-9:.2f} s: filter consistent again ({self.verdict.message})")
            self._reported = status

    def clear(self) -> None:
        """A new filter: a new window."""
        self.monitor.clear()
        self.verdict = self.monitor.verdict()

    def warning(self) -> str | None:
        """The 1 Hz summary's WARN message while the window is above its band, else None."""
        return self.verdict.message if self.verdict.status == HIGH else None

    def figures(self) -> dict[str, Any]:
        """The check's values for the summary and the final status."""
        v = self.verdict
        return {
            "nis_check": v.status,
            "nis_per_dof": v.nis_per_dof,
            "nis_band_lo": v.band_per_dof[0],
            "nis_band_hi": v.band_per_dof[1],
            "nis_windows_high": self.monitor.windows_high,
            "nis_windows_low": self.monitor.windows_low,
        }
