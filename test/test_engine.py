"""The estimator step engine (core/engine.py) on asynchronous, shuffled and late input.

The stream is what a real base gives: pose at 50 Hz, wheel speeds at 100 Hz 3 ms after the
pose, torques at 100 Hz 1 ms after that, all measured on a robot driving a gentle arc with slip
(truth from the filter's own process model, noise added). "The same" means the final state and
covariance agree within 1e-9: a replay repeats the in-order arithmetic, the tolerance only leaves
room for a different summation order of an equal sequence should numpy choose one.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.compose.factory import make_ukf, random_streams, robot_params
from slip_ukf_ros.core.engine import ALL_ROWS, POSE_ROWS, WHEEL_ROWS, Measurement, StepEngine
from slip_ukf_ros.core.kalman import process_model
from slip_ukf_ros.core.model import model_force

DT = 0.01
MS = 1_000_000  # ns


def new_filter(slip_bounds: str | None = None):
    sets = ["duration=2.0"] + ([f"estimator.slip_bounds={slip_bounds}"] if slip_bounds else [])
    config = load_config(None, sets)
    params = robot_params(config.shared)
    return make_ukf(config.node("estimator"), params, random_streams(1)[1]), params


def stream(seconds: float = 1.0, seed: int = 3) -> list[tuple[int, str, object]]:
    """(stamp ns, kind, payload) events in stamp order: 'pose' / 'wheels' Measurements, 'torque' pairs."""
    rng = np.random.default_rng(seed)
    _, params = new_filter()
    x = np.array([1.0, 1.0, math.pi / 4, 2.0, 2.2, 0.05, 0.1])
    events: list[tuple[int, str, object]] = []
    h = 1e-3
    for k in range(int(seconds / h)):
        t_ns = k * MS
        tau = np.array([1.0 + 0.5 * math.sin(k * h), 1.2])
        if k % 10 == 4:
            events.append((t_ns, "torque", tau))
        if k % 20 == 0:
            y = x[:3] + 1e-3 * rng.standard_normal(3)
            events.append((t_ns, "pose", Measurement(t_ns, POSE_ROWS, y)))
        if k % 10 == 3:
            y = x[3:5] + 1e-2 * rng.standard_normal(2)
            events.append((t_ns, "wheels", Measurement(t_ns, WHEEL_ROWS, y)))
        x = process_model(params, x, model_force(params, tau), h)
    return events


def shuffled(events: list, reach: int, seed: int) -> list:
    """Each event moved by at most ``reach`` places (sorted by index + U[0, reach])."""
    rng = np.random.default_rng(seed)
    keys = np.arange(len(events)) + rng.uniform(0.0, reach + 0.999, len(events))
    return [events[i] for i in np.argsort(keys, kind="stable")]


def feed_into(engine: StepEngine, events: list[tuple[int, str, object]]) -> StepEngine:
    """Each (stamp ns, kind, payload) event into ``engine`` as a node hands it over: a torque pair
    ('torque') or a Measurement (any other kind), then processed (benchmarks/bench_engine.py too)."""
    for stamp, kind, payload in events:
        if kind == "torque":
            engine.add_torque(stamp, payload)
        else:
            engine.add(payload)
        engine.process()
    return engine


def feed(events: list, history_s: float, slip_bounds: str | None = None) -> StepEngine:
    ukf, _ = new_filter(slip_bounds)
    return feed_into(StepEngine(ukf.batch, DT, history_ns=int(history_s * 1e9)), events)


def assert_same(a: StepEngine, b: StepEngine) -> None:
    np.testing.assert_allclose(a.filter.x, b.filter.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.filter.P, b.filter.P, rtol=0, atol=1e-9)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_shuffled_by_up_to_three_gives_the_in_order_estimate(seed) -> None:
    events = stream()
    ordered = feed(events, history_s=0.1)
    mixed = shuffled(events, 3, seed)
    assert mixed != events
    out = feed(mixed, history_s=0.1)
    assert out.count["rejected_old"] == 0 and out.count["late_torques"] == 0
    assert out.count["rewinds"] > 10 and out.count["replayed"] > 0  # the shuffle did make late input
    assert out.stamp_ns == ordered.stamp_ns == max(s for s, k, _ in events if k != "torque")
    assert_same(out, ordered)


def test_without_history_late_measurements_are_rejected_counted_never_misapplied() -> None:
    """History 0: a late measurement is rejected and counted; the estimate is exactly that of the
    in-order stream without the rejected ones (torques left in order: they are not shuffled)."""
    events = stream()
    meas = [e for e in events if e[1] != "torque"]
    torques = [e for e in events if e[1] == "torque"]
    mixed_meas = shuffled(meas, 3, 5)
    mixed, ti = [], 0  # measurements shuffled, each torque just before the first one after it
    for e in mixed_meas:
        while ti < len(torques) and torques[ti][0] <= e[0]:
            mixed.append(torques[ti])
            ti += 1
        mixed.append(e)
    mixed += torques[ti:]
    out = feed(mixed, history_s=0.0)
    rejected = {(m.stamp_ns, m.rows) for m in out.rejected}
    assert out.count["rejected_old"] == len(rejected) > 5
    kept = [e for e in events if e[1] == "torque" or (e[2].stamp_ns, e[2].rows) not in rejected]
    assert_same(out, feed(kept, history_s=0.0))


def test_a_late_torque_rewinds_and_replays() -> None:
    """Torques stamped before measurements already used, delivered 2 messages late."""
    events = stream(0.5)
    mixed = list(events)
    for i in range(len(mixed) - 3, 0, -1):
        if mixed[i][1] == "torque":
            mixed.insert(i + 3, mixed.pop(i))
    out = feed(mixed, history_s=0.05)
    assert out.count["rewinds"] > 10 and out.count["late_torques"] == 0
    assert_same(out, feed(events, history_s=0.05))


def test_same_stamp_halves_are_one_update_of_five_rows() -> None:
    """Lock-step: pose and wheel halves sharing a stamp are one five-row update, the filter's own
    full update; with slip bounds off (no clamp between halves) two sequential partial updates
    equal it too (block-diagonal R: sequential and batch Kalman updates are the same map)."""
    ukf, params = new_filter("[-1.0,0.999]")
    ref, _ = new_filter("[-1.0,0.999]")
    engine = StepEngine(ukf.batch, DT)
    y = np.array([1.01, 0.99, 0.8, 2.0, 2.1])
    for k in range(3):
        stamp = k * 10 * MS
        if k:
            engine.add_torque(stamp - 10 * MS, [0.5, 0.6])
            ref.predict(model_force(params, np.array([0.5, 0.6])), DT)
        engine.add(Measurement(stamp, WHEEL_ROWS, y[3:]))
        engine.add(Measurement(stamp, POSE_ROWS, y[:3]))
        (step,) = engine.process()
        assert step.rows == ALL_ROWS and step.predictions == (1 if k else 0)
        ref.update(y)
    np.testing.assert_allclose(ukf.x, ref.x, rtol=0, atol=1e-12)
    seq, _ = new_filter("[-1.0,0.999]")
    seq.batch.update(y[:3], rows=POSE_ROWS)
    seq.batch.update(y[3:], rows=WHEEL_ROWS)
    joint, _ = new_filter("[-1.0,0.999]")
    joint.update(y)
    np.testing.assert_allclose(seq.x, joint.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(seq.P, joint.P, rtol=0, atol=1e-9)


def test_duplicates_dropped_and_gaps_predicted_in_steps_of_dt() -> None:
    ukf, _ = new_filter()
    engine = StepEngine(ukf.batch, DT)
    engine.add(Measurement(0, ALL_ROWS, np.ones(5)))
    engine.process()
    engine.add(Measurement(0, POSE_ROWS, np.ones(3)))  # a repeat of rows already used at 0
    engine.add(Measurement(70 * MS, WHEEL_ROWS, np.ones(2)))  # 7 steps later
    steps = engine.process()
    assert engine.count["rejected_duplicate"] == 1 and [s.predictions for s in steps] == [7]
    engine.add(Measurement(75 * MS, POSE_ROWS, np.ones(3)))  # half a step: one prediction of 5 ms
    assert [s.predictions for s in engine.process()] == [1]
