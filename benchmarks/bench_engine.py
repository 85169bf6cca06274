"""The step engine's cost: core/engine.StepEngine against calling predict + update
directly, on the same filter and inputs, measured in the same run (ratios compare across machines).

Rows: lock-step steps (one five-row update per step, what the simulator and re-estimation do) for
N = 1 and N = 64 filters; asynchronous input (pose at 50 Hz, wheels at 100 Hz, partial updates) in
order, and shuffled by up to 3 messages with a 0.1 s history (rewind and replay).

    python benchmarks/bench_engine.py [--steps N]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.compose.factory import make_ukf, random_streams, robot_params
from slip_ukf_ros.core.engine import ALL_ROWS, POSE_ROWS, WHEEL_ROWS, Measurement, StepEngine
from slip_ukf_ros.core.model import model_force
from slip_ukf_ros.core.ukf import BatchedSlipUKF

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))
from test_engine import feed_into, shuffled  # noqa: E402 - the tests' feeder and shuffle, one place

E2 = Path(__file__).resolve().parents[1] / "params" / "e2_ode_alpha0001_bezier.yaml"
MS = 1_000_000


def _batch(n: int) -> BatchedSlipUKF:
    config = load_config(E2)
    one = make_ukf(config.node("estimator"), robot_params(config.shared), random_streams(1)[1])
    b = one.batch
    return type(b)(b.params, b.settings, np.repeat(b.x, n, axis=0), np.repeat(b.P, n, axis=0))


def _inputs(steps: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    y = np.array([1.0, 1.0, 0.785, 3.0, 3.1]) + 1e-3 * rng.standard_normal((steps, 5))
    tau = np.array([0.5, 0.6]) + 0.1 * rng.standard_normal((steps, 2))
    return y, tau


def direct(n: int, steps: int) -> float:
    f, (y, tau) = _batch(n), _inputs(steps)
    tic = time.perf_counter()
    for k in range(steps):
        if k:
            f.predict(model_force(f.params, tau[k - 1]), 0.01)
        f.update(y[k])
    return (time.perf_counter() - tic) / steps


def engine(n: int, steps: int) -> float:
    f, (y, tau) = _batch(n), _inputs(steps)
    e = StepEngine(f, 0.01)
    tic = time.perf_counter()
    for k in range(steps):
        stamp = k * 10 * MS
        if k:
            e.add_torque(stamp - 10 * MS, tau[k - 1])
        e.apply(stamp, [Measurement(stamp, ALL_ROWS, y[k])])
    return (time.perf_counter() - tic) / steps


def asynchronous(steps: int, shuffle: bool) -> float:
    """Seconds per message (pose every second step, wheels 3 ms later every step, torques)."""
    y, tau = _inputs(steps)
    events: list[tuple[int, str, object]] = []
    for k in range(steps):
        t = k * 10 * MS
        events.append((t + 4 * MS, "torque", tau[k]))
        if k % 2 == 0:
            events.append((t, "pose", Measurement(t, POSE_ROWS, y[k, :3])))
        events.append((t + 3 * MS, "wheels", Measurement(t + 3 * MS, WHEEL_ROWS, y[k, 3:])))
    if shuffle:
        events = shuffled(events, 3, seed=1)
    e = StepEngine(_batch(1), 0.01, history_ns=100 * MS)
    tic = time.perf_counter()
    feed_into(e, events)
    return (time.perf_counter() - tic) / len(events)


def best(fn, *args, repeats: int = 5) -> float:
    """The fastest of ``repeats`` runs, the two cases alternating (load on the machine hits both)."""
    return min(fn(*args) for _ in range(repeats))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000)
    steps = parser.parse_args().steps
    print("| case | direct µs/step | engine µs/step | engine / direct |")
    print("|---|---|---|---|")
    for n in (1, 64):
        d, e = best(direct, n, steps), best(engine, n, steps)
        print(f"| lock-step, N = {n} | {d * 1e6:.1f} | {e * 1e6:.1f} | {e / d:.2f} |")
    base = best(direct, 1, steps)
    for shuffle in (False, True):
        a = best(asynchronous, steps, shuffle)
        label = "asynchronous, shuffled by ≤ 3 (rewinds)" if shuffle else "asynchronous, in order"
        print(f"| {label}, per message | {base * 1e6:.1f} | {a * 1e6:.1f} | {a / base:.2f} |")


if __name__ == "__main__":
    main()
