"""The running NIS check: silent on a consistent filter, loud on a mistuned one, bounded in memory."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from slip_ukf_ros.app.sim import run_experiment
from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.core.consistency import HIGH, LOW, OK, NisMonitor, stderr_line

PARAMS = Path(__file__).resolve().parents[1] / "params"
STEP_NS = 10_000_000  # 100 Hz


def _feed(monitor: NisMonitor, nis: np.ndarray, dof: np.ndarray) -> list[str]:
    statuses = []
    for k, (value, m) in enumerate(zip(nis, dof, strict=True)):
        monitor.add(k * STEP_NS, float(value), int(m))
        statuses.append(monitor.verdict().status)
    return statuses


def _mixed_draws(rng: np.random.Generator, n: int, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """χ² draws of an asynchronous run: 2-row (wheel speeds), 3-row (pose) and 5-row updates."""
    dof = rng.choice([2, 3, 5], size=n)
    return scale * rng.chisquare(dof), dof


def test_consistent_mixed_rows_stay_ok():
    rng = np.random.default_rng(4)
    nis, dof = _mixed_draws(rng, 20_000)
    statuses = _feed(NisMonitor(window_s=5.0, probability=0.99), nis, dof)
    # windows overlap, so verdicts are correlated; a consistent filter is outside the 99 % band rarely
    assert statuses.count(OK) / len(statuses) > 0.95


@pytest.mark.parametrize(("scale", "expected"), [(10.0, HIGH), (0.2, LOW)])
def test_mistuned_is_named(scale, expected):
    rng = np.random.default_rng(5)
    nis, dof = _mixed_draws(rng, 2_000, scale)
    monitor = NisMonitor(window_s=2.0)
    statuses = _feed(monitor, nis, dof)
    assert statuses[-1] == expected
    verdict = monitor.verdict()
    assert "slip-ukf-tune" in verdict.message
    assert not verdict.band_per_dof[0] <= verdict.nis_per_dof <= verdict.band_per_dof[1]


def test_no_verdict_before_enough_updates_and_skips_gated():
    monitor = NisMonitor(window_s=1.0, min_updates=20)
    for k in range(19):
        monitor.add(k * STEP_NS, 1e6, 5)
    assert monitor.verdict().status == OK  # a start-up transient raises nothing
    monitor.add(19 * STEP_NS, float("nan"), 5)  # a gated update is not counted
    assert monitor.verdict().updates == 19
    monitor.add(20 * STEP_NS, 1e6, 5)
    assert monitor.verdict().status == HIGH


def test_memory_is_bounded_by_the_window():
    monitor = NisMonitor(window_s=1.0)
    for k in range(100_000):
        monitor.add(k * STEP_NS, 5.0, 5)
    assert len(monitor) == 100  # one window of 100 Hz updates, not 10⁵
    assert monitor.verdict().dof == 500


def test_a_real_filter_with_r_too_small_is_flagged():
    """The tuning scenario on the ODE plant, in-process, before its first slip step: R matched to
    the noise the plant adds passes; the file's R (100× too small) is flagged high."""
    matched = "estimator.r_diag=[2.5e-5, 2.5e-5, 4.0e-6, 4.0e-4, 4.0e-4]"
    verdicts, checks = {}, {}
    for name, sets in (("matched", [matched]), ("small", [])):
        config = load_config(PARAMS / "tune_ode_known_noise.yaml", ["duration=9.0", *sets])
        log, metrics = run_experiment(config)
        checks[name] = metrics["nis_check"]  # the simulator's own scan of the same series
        monitor = NisMonitor(window_s=5.0)
        for t, nis in zip(log.t, log.nis, strict=True):
            monitor.add(int(round(t * 1e9)), float(nis), 5)
        verdicts[name] = monitor.verdict()
    assert verdicts["matched"].status == OK, verdicts["matched"].message
    assert verdicts["small"].status == HIGH
    assert verdicts["small"].nis_per_dof > 10.0
    assert checks["small"]["final_nis_per_dof"] == pytest.approx(verdicts["small"].nis_per_dof, rel=1e-12)
    assert checks["matched"]["first_high_s"] is None and stderr_line(checks["matched"], "slip-ukf-sim") is None
    line = stderr_line(checks["small"], "slip-ukf-sim")
    assert checks["small"]["first_high_s"] < 1.0 and "slip-ukf-tune" in line and "\n" not in line
