"""Fault injection through the node suite: E2 still meets its slip bound.

E2 (``params/e2_ode_alpha0001_bezier.yaml``) with the plant's fault injection: 10 % of the
measurements dropped, or 1 % outliers (1 m / 1 rad / 1 rad/s std) with the NIS gate on
(``estimator.nis_gate: 0.999``). The slip RMSE after onset must stay within 1.5× the E2 bound
(0.03) and within 1.5× the fault-free run; no message may be lost. The default runs are 30 s
(the slip profiles start at 10 s and 20 s; measured: 30 s of E2 takes ~16 s through the suite);
the full 100 s runs are marked ``slow``. Every injected fault must show up in the counters.
"""

from __future__ import annotations

import json

import faults_peer as fp
import pytest
import ros_helpers as rh

BOUND = 0.03  # E2's slip RMSE after onset (the report's Fig. 4 quality)
FACTOR = 1.5
# lost measurements need the estimator's own timeout (10 ms after /clock: predict), which the test
# launches otherwise raise to 10 s (ros_helpers.NO_ACCIDENTAL_TIMEOUTS); its races are accounted for
LOSSY = "estimator.measurement_timeout=0.01"
DROP = ("plant.fault_drop_fraction=0.1", LOSSY)
OUTLIERS = ("plant.fault_outlier_fraction=0.01", "plant.fault_outlier_std=1.0", "estimator.nis_gate=0.999")
ALL = (
    "plant.fault_drop_fraction=0.1",
    "plant.fault_delay_fraction=0.02",
    "plant.fault_delay_steps=5",
    "plant.fault_outlier_fraction=0.01",
    "plant.fault_nonfinite_fraction=0.01",
    "estimator.nis_gate=0.999",
    LOSSY,
)


def _sim(tmp_path, duration: float) -> dict:
    r = fp.sim(rh.E2, tmp_path / "sim", f"duration={duration}")
    assert r.returncode == 0, r.stderr
    return json.loads((tmp_path / "sim" / "metrics.json").read_text())


def _launch(tmp_path, duration: float, sets: tuple[str, ...]) -> dict:
    out = tmp_path / "launch"
    r = fp.launch(rh.E2, out, f"duration={duration}", *sets, timeout=600)
    assert r.returncode == 0, f"{r.stdout}\n{r.stderr}"
    m = json.loads((out / "metrics.json").read_text())
    print(f"{sets}: slip RMSE after onset {m['slip_rmse']}; faults {json.dumps(m['faults'])}")
    return m


def _check_survived(m: dict, base: dict, steps: int) -> None:
    assert m["status"] == "completed" and m["steps"] == steps and m["recorded_steps"] == steps + 1
    assert m["messages_complete"], {t: v for t, v in m["messages"].items() if v["published"] != v["recorded"]}
    assert m["missed_steps"] == 0
    for side in ("left", "right"):
        got, ref = m["slip_rmse"][f"{side}_after_onset"], base["slip_rmse"][f"{side}_after_onset"]
        assert got <= FACTOR * BOUND, (side, got)
        assert got <= FACTOR * ref, (side, got, ref)


def _late_steps(est: dict, delayed: int = 0) -> int:
    """Steps whose measurement came after the estimator's ``measurement_timeout`` (10 ms of wall time
    after their /clock) had made them a prediction. How many depends on the machine's load; each
    leaves exactly two traces: its halves are counted as ``rejected_old`` (came after the step) or
    ``rejected_incomplete`` (the half that was there when the step was taken without the other).
    The plant's delayed measurements (``fault_delayed``) leave two ``rejected_old`` each."""
    traces = est["rejected_old"] - 2 * delayed + est["rejected_incomplete"]
    assert traces >= 0 and traces % 2 == 0, est
    return traces // 2


def _check_dropped(m: dict, steps: int) -> None:
    plant, est = m["faults"]["plant"], m["faults"]["estimator"]
    assert 0.07 * steps < plant["fault_dropped"] < 0.13 * steps
    late = _late_steps(est)
    print(f"measurements later than the estimator's timeout (machine load): {late}")
    # every prediction-only step is a dropped measurement or one that came too late (counted)
    assert est["predicted_only"] == plant["fault_dropped"] + late
    assert m["messages"]["/odom"]["published"] == steps + 1 - plant["fault_dropped"]


def _check_gated(m: dict) -> None:
    plant, est = m["faults"]["plant"], m["faults"]["estimator"]
    assert plant["fault_outliers"] > 0
    # every outlier, plus the gate's 0.1 % false alarms, plus at most 10 rejections before each
    # suspension of the gate (a slip step is a lasting change, not an outlier)
    suspended = 10 * est["gate_suspensions"]
    assert plant["fault_outliers"] - 1 <= est["gated"] <= plant["fault_outliers"] + 2 + suspended


@pytest.mark.slow  # 30 s of E2 through the node suite (suite budget); make test-slow
def test_e2_with_10_percent_of_measurements_dropped(tmp_path):
    base = _sim(tmp_path, 30.0)
    m = _launch(tmp_path, 30.0, DROP)
    _check_survived(m, base, 3000)
    _check_dropped(m, 3000)


@pytest.mark.slow  # 30 s of E2 through the node suite (suite budget); make test-slow
def test_e2_with_1_percent_outliers_and_the_nis_gate(tmp_path):
    base = _sim(tmp_path, 30.0)
    m = _launch(tmp_path, 30.0, OUTLIERS)
    _check_survived(m, base, 3000)
    _check_gated(m)


def test_every_fault_kind_is_counted_where_it_lands(tmp_path):
    """5 s (500 steps): each fault kind lands at least once (fixed seed) and the accounting is exact
    at any length, so the run needs no more."""
    m = _launch(tmp_path, 5.0, ALL)
    p, e, c, t = (m["faults"][n] for n in ("plant", "estimator", "controller", "trajectory"))
    assert m["status"] == "completed" and m["messages_complete"] and m["missed_steps"] == 0
    assert min(p["fault_dropped"], p["fault_delayed"], p["fault_outliers"], p["fault_nonfinite"]) > 0
    late = _late_steps(e, p["fault_delayed"])  # /odom and /joint_states of a delayed step: both late
    print(f"measurements later than the estimator's timeout (machine load): {late}")
    assert e["predicted_only"] == p["fault_dropped"] + p["fault_delayed"] + p["fault_nonfinite"] + late
    assert e["rejected_nonfinite"] == p["fault_nonfinite"]  # one broken message per step
    assert t["rejected"] == p["fault_delayed"]  # the late /odom
    assert 0 < e["gated"] <= p["fault_outliers"] + 2 + 10 * e["gate_suspensions"]
    assert c["rejected_nonfinite"] == 0 and c["watchdog_zero_torques"] == 0 and e["repairs"] == 0
    assert m["messages"]["/odom"]["published"] == 501 - p["fault_dropped"]


@pytest.mark.slow
@pytest.mark.parametrize("sets", [DROP, OUTLIERS, ALL], ids=["drop10", "outliers1_gate", "all"])
def test_e2_full_length_with_faults(tmp_path, sets):
    base = _sim(tmp_path, 100.0)
    m = _launch(tmp_path, 100.0, sets)
    _check_survived(m, base, 10000)
    if "plant.fault_drop_fraction=0.1" in sets:
        assert m["faults"]["plant"]["fault_dropped"] > 0.07 * 10000
    if sets == DROP:
        _check_dropped(m, 10000)
    if sets in (OUTLIERS, ALL):
        _check_gated(m)
