"""Diagnostics as ROS users expect them, with real nodes over DDS.

(a) a lock-step run: on ``/diagnostics`` only the 1 Hz summaries (one per node and second of sim
time, named ``slip_ukf/<node>``, level OK in a clean run) and no run protocol; the protocol
(ready / final / recorded) on ``/slip_ukf/run_control``; ``/slip_ukf/nis`` has every step and
equals the NIS that re-estimation computes from the bag; (b) the same bag rewritten in the layout
bags had before (protocol and per-step NIS on ``/diagnostics``) still gives the same finals and
metrics; (c) free-run with the estimator SIGSTOPped for a while: the controller's summary goes
WARN then ERROR (watchdog), the plant's WARN (torques late), and both come back to OK.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import ros_helpers as rh

from slip_ukf_ros.analysis import series as ser
from slip_ukf_ros.analysis.reestimate import reestimate_nis
from slip_ukf_ros.analysis.report import final_statuses
from slip_ukf_ros.bag import mcap_scan
from slip_ukf_ros.bag.reader import read_series
from slip_ukf_ros.bag.writer import BagWriter
from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.wire import msgs

DURATION = 3.0
NEW_TOPICS = (msgs.RUN_CONTROL, "/slip_ukf/nis", "/slip_ukf/step_status")


@pytest.fixture(scope="module")
def lockstep(tmp_path_factory):
    out = tmp_path_factory.mktemp("diag") / "run"
    r = rh.launch(rh.E2, out, f"duration={DURATION}")
    assert r.returncode == 0, r.stdout + r.stderr
    return out


def _statuses(bag, topic: str) -> list[tuple[int, str, dict]]:
    """(stamp ns, status name, status dict) of every status on ``topic``."""
    s = read_series(bag, [topic])[topic]
    return [(int(ns), name, st) for ns, d in zip(s["stamp_ns"], s["status"], strict=True) for name, st in d.items()]


def test_diagnostics_holds_one_summary_per_node_and_second(lockstep) -> None:
    got = _statuses(lockstep / "bag", "/diagnostics")
    names = {f"slip_ukf/{n}" for n in rh.NODES}
    assert {name for _, name, _ in got} == names
    assert not {st["message"] for _, _, st in got} & {"ready", "final", "recorded", "step"}
    for name in names:
        seconds = [ns // 1_000_000_000 for ns, n, _ in got if n == name]  # stamped when taken (sim time)
        assert seconds and seconds[0] >= 1 and seconds[-1] <= DURATION, (name, seconds)
        assert np.all(np.diff(seconds) >= 1), (name, seconds)  # never two in one second of sim time
        if name != "slip_ukf/recorder":  # in the lock-step loop: no second is skipped (the recorder may lag)
            assert np.all(np.diff(seconds) == 1), (name, seconds)
    assert all(st["level"] == 0 and st["hardware_id"] == msgs.HARDWARE_ID for _, _, st in got)
    est = [st["values"] for _, n, st in got if n == "slip_ukf/estimator"]
    assert all(v["predicted_only"] == "0" and float(v["ukf_step_us"]) > 0 for v in est)


def test_run_protocol_is_on_its_own_topic(lockstep) -> None:
    got = _statuses(lockstep / "bag", msgs.RUN_CONTROL)
    by_message = {m: {n for _, n, st in got if st["message"] == m} for m in ("ready", "final", "recorded")}
    assert by_message["final"] == set(rh.NODES)
    assert by_message["ready"] == set(rh.NODES) - {"plant"}  # the plant waits for the others' ready
    assert by_message["recorded"] == {"recorder"}
    metrics = json.loads((lockstep / "metrics.json").read_text())
    assert metrics["messages_complete"] and metrics["nodes_final"] == sorted(rh.NODES)


def test_nis_topic_equals_reestimated_nis(lockstep) -> None:
    """The NIS the estimator published, step by step, against the NIS re-estimation computes from
    the bag's inputs with the run's parameters: the same filter on the same numbers (re-estimation
    reproduces the recorded estimates to 1e-9, test_analysis), so 1e-9 relative holds here too."""
    nis = read_series(lockstep / "bag", ["/slip_ukf/nis"])["/slip_ukf/nis"]
    steps = int(DURATION / 0.01) + 1
    assert len(nis["nis"]) == steps and np.all(nis["rows"] == 5) and not nis["gated"].any()
    config = load_config(lockstep / "params.yaml", [])
    _, run = ser.load_run(lockstep)
    again = reestimate_nis(run, config, nis["stamp_ns"])
    assert np.isfinite(again).all() and np.isfinite(nis["nis"]).all()
    np.testing.assert_allclose(nis["nis"], again, rtol=1e-9, atol=0)


def _old_layout(bag, out) -> None:
    """``bag`` rewritten as bags were before the run control and NIS topics: every status on
    /diagnostics (the per-step estimator statuses carry the NIS), the new topics gone."""
    types, raw = mcap_scan.raw_messages(bag)
    with BagWriter(out) as w:
        for topic in types:
            if topic not in NEW_TOPICS:
                w.add_topic(topic, types[topic])
        for topic, t_ns, data in raw:
            if topic in (msgs.RUN_CONTROL, "/slip_ukf/step_status"):
                topic = "/diagnostics"
            if topic != "/slip_ukf/nis":
                w.write(topic, t_ns, data, trusted=True)


def test_a_bag_of_the_old_layout_still_analyses(lockstep, tmp_path) -> None:
    old = tmp_path / "old"
    _old_layout(lockstep / "bag", old)
    new_series, old_series = read_series(lockstep / "bag"), read_series(old)
    assert not set(NEW_TOPICS) & {t for t, n in old_series.counts.items() if n}
    assert final_statuses(old_series.series) == final_statuses(new_series.series)
    m_new, m_old = ser.run_metrics(lockstep / "bag"), ser.run_metrics(old)
    assert m_old["nis_source"].startswith("diagnostics (estimator)")
    for key in ("tracking_error", "slip_rmse", "consistency"):
        assert m_old[key] == m_new[key], key  # the same numbers read from other places: equal


# --------------------------------------------------------------------------- (c) levels


def _levels(bag, name: str) -> list[tuple[float, int, str]]:
    """(t, level, message) of the summaries of ``name`` (not its event statuses)."""
    return [
        (ns * 1e-9, st["level"], st["message"])
        for ns, n, st in _statuses(bag, "/diagnostics")
        if n == name and "period_s" in st["values"]
    ]


def test_levels_when_the_estimator_stops_in_free_run(freerun_stall) -> None:
    """The estimator SIGSTOPped for 3 s of a free-run (wall-clock paced) run's clock (conftest.py's
    ``freerun_stall``, shared with test_applied_torque): the controller's watchdog (estimate_timeout
    0.5 s) zeroes the torques (ERROR), the plant misses deadlines (WARN); once the estimator has
    worked off its backlog the controller is OK again (the run is stopped after two OK summaries
    of the controller; the plant may keep missing deadlines a while: it says so). Every wait is on
    the run's own /clock or logs, none is asserted against the wall clock."""
    out, t_stop, t_cont = freerun_stall["out"], freerun_stall["t_stop"], freerun_stall["t_cont"]
    ctl, plant = _levels(out / "bag", "slip_ukf/controller"), _levels(out / "bag", "slip_ukf/plant")
    assert any(t < t_stop for t, _, _ in ctl), ctl  # summaries before the stop
    assert all(lvl == 0 for t, lvl, _ in ctl if t < t_stop), ctl  # before the stop
    assert any(lvl == 2 and "watchdog" in m for t, lvl, m in ctl if t_stop <= t <= t_cont + 1), ctl
    assert any(lvl == 1 and "torques missing" in m for t, lvl, m in plant if t_stop <= t <= t_cont + 1), plant
    assert ctl[-1][1] == 0, ctl  # OK again
    assert all(lvl != 3 for _, lvl, _ in ctl + plant)  # STALE is not used
