"""The running NIS check and the adaptive filter in the node suite: real nodes in real processes
over DDS (slow: each a PyBullet launch).

- The report's E8 filter on the creep plant at μ = 0.15, without adaptation: the estimator's
  1 Hz /diagnostics summary goes WARN within 5 s of the filter leaving its band (the first
  inconsistent window is at 0.19 s, as the in-process run's NIS check finds it), its message and
  the estimator's log name the cause and the slip-ukf-tune command.
- The same with ``estimator.adaptive: innovation``: the node suite gives the in-process run's
  numbers (one engine adapts in both).
"""

from __future__ import annotations

import json

import pytest
import ros_helpers as rh

from slip_ukf_ros.bag.reader import read_series

E8_LOW = rh.PARAMS / "e8_bullet_low_friction.yaml"
CREEP_LOW = ("plant.contact_model=creep", "plant.physics_rate=0", "plant.mu=0.15", "plant.mu2=0.075")

pytestmark = pytest.mark.slow


def _estimator_summaries(bag) -> list[tuple[float, dict]]:
    """(stamp s, status) of the estimator's 1 Hz summaries on /diagnostics."""
    s = read_series(bag, ["/diagnostics"])["/diagnostics"]
    return [
        (ns * 1e-9, st)
        for ns, d in zip(s["stamp_ns"], s["status"], strict=True)
        for name, st in d.items()
        if name == "slip_ukf/estimator" and "period_s" in st["values"]
    ]


def test_inconsistent_filter_warns_within_5_s(tmp_path):
    out = tmp_path / "run"
    r = rh.launch(E8_LOW, out, "duration=6.0", *CREEP_LOW)
    assert r.returncode == 0, r.stdout + r.stderr + rh.logs(out)
    metrics = json.loads((out / "metrics.json").read_text())
    summaries = _estimator_summaries(out / "bag")
    warned = [(t, st) for t, st in summaries if st["level"] == 1 and "filter inconsistent" in st["message"]]
    assert warned, [(t, st["level"], st["message"]) for t, st in summaries]
    t_warn, status = warned[0]
    ref = rh.sim(E8_LOW, tmp_path / "sim", "duration=6.0", *CREEP_LOW)
    assert ref.returncode == 0, ref.stderr
    first = json.loads((tmp_path / "sim" / "metrics.json").read_text())["nis_check"]["first_inconsistent_s"]
    assert first is not None and t_warn - first <= 5.0, (first, t_warn)
    print(f"first inconsistent window at {first:.2f} s, first WARN summary at {t_warn:.2f} s")
    assert "slip-ukf-tune" in status["message"] and status["values"]["nis_check"] == "high"
    log = (out / "logs" / "estimator.log").read_text(errors="replace")
    assert "filter inconsistent" in log and "slip-ukf-tune" in log
    assert metrics["steps"] == 600 and metrics["missed_steps"] == 0


def test_adaptive_node_suite_reproduces_the_simulator(tmp_path):
    got, ref = rh.launch_and_sim(E8_LOW, tmp_path, "duration=4.0", "estimator.adaptive=innovation", *CREEP_LOW)
    rh.assert_suite_reproduces_sim(got, ref, rel=1e-6)
