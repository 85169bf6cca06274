"""Write a 100 s x 100 Hz run with the full topic set, then time reading it back.

    .venv/bin/python benchmarks/bench_bag.py [--duration 100] [--rate 100] [--keep DIR]

Prints write time, file sizes and messages/s of raw and deserialised reading (and of
read_series) for the rosbag2 directory (BagWriter) and the bare file (McapFileWriter), with the
ratio against the 200,000 msg/s target for raw reading.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from slip_ukf_ros import msgs as M  # noqa: E402
from slip_ukf_ros.bag import reader as R  # noqa: E402
from slip_ukf_ros.bag.writer import BagWriter, McapFileWriter  # noqa: E402

TARGET = 200_000.0


def step_messages(T, t: float, k: int, rng: np.random.Generator):
    """The ~13 messages of one control step at time t (plus diagnostics at 1 Hz)."""
    q = np.array([0.5 * t, 0.1 * np.sin(t), 0.05 * t])
    P = np.diag(rng.uniform(1e-4, 1e-2, 7))
    yield '/clock', M.clock(T, t)
    yield '/odom', M.odometry(T, t, q + rng.normal(0, 0.01, 3), pose_cov3x3=np.eye(3) * 1e-4)
    yield '/joint_states', M.measured_joint_states(T, t, (5.0, 5.1))
    tl, tr = M.wheel_torques(T, t, (1.0, 1.2))
    yield '/wheel_left/torque', tl
    yield '/wheel_right/torque', tr
    yield '/reference', M.odometry(T, t, q, (0.5, 0.05))
    yield '/slip_ukf/odom', M.odometry(T, t, q, (0.5, 0.05), P[:3, :3], np.eye(2) * 1e-3)
    yield '/slip_ukf/slip', M.slip_estimate(T, t, (0.1, 0.12), (1e-3, 1e-3))
    yield '/slip_ukf/joint_states', M.joint_state(T, t, M.WHEEL_JOINTS, velocity=(5.0, 5.1))
    yield '/slip_ukf/covariance', M.covariance_array(T, P)
    yield '/ground_truth/odom', M.odometry(T, t, q, (0.5, 0.05))
    yield '/ground_truth/slip', M.true_slip(T, t, (0.1, 0.12), (True, k % 50 != 0))
    yield '/ground_truth/joint_states', M.joint_state(
        T, t, M.WHEEL_JOINTS, velocity=(5.0, 5.1), effort=(0.01, 0.02))
    if k % 100 == 0:
        yield '/diagnostics', M.diagnostics(T, t, 'estimator', 0, 'ok', {'nis': 2.9, 'misses': 0})


def write_run(writer, duration: float, rate: float) -> tuple[int, float]:
    T = M.rosbags_resolver()
    rng = np.random.default_rng(0)
    n = 0
    t0 = time.perf_counter()
    with writer as w:
        for topic in M.TOPICS:
            w.add_topic(topic)
        w.write('/reference_path', 0, M.path(T, 0.0, np.zeros((200, 3))))
        n += 1
        for k in range(int(round(duration * rate))):
            t = k / rate
            for topic, msg in step_messages(T, t, k, rng):
                w.write(topic, M.to_ns(t), msg)
                n += 1
    return n, time.perf_counter() - t0


def timed(label: str, n_expected: int, fn, target: float | None = None) -> float:
    t0 = time.perf_counter()
    n = fn()
    dt = time.perf_counter() - t0
    rate = n / dt
    extra = f'  ({rate / target:.2f}x of {target:,.0f} msg/s)' if target else ''
    ok = '' if n == n_expected else f'  COUNT MISMATCH {n} != {n_expected}'
    print(f'  {label:<42} {n:>8} msgs {dt:7.3f} s {rate:>11,.0f} msg/s{extra}{ok}')
    return rate


def bench(path: Path, n: int) -> None:
    timed('iter_raw (linear MCAP scan)', n, lambda: sum(1 for _ in R.iter_raw(path)), TARGET)
    timed('rosbags AnyReader raw', n, lambda: R.count_anyreader_raw(path), TARGET)
    timed('mcap make_reader raw', n, lambda: R.count_mcap_raw(path), TARGET)
    timed('open_messages (rosbags deserialize_cdr)', n, lambda: sum(1 for _ in R.open_messages(path)))
    timed('mcap_ros2 DecoderFactory decoded', n, lambda: R.count_mcap_decoded(path))
    timed('read_series (deserialise + numpy)', n,
          lambda: sum(R.read_series(path).counts.values()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=100.0)
    ap.add_argument('--rate', type=float, default=100.0)
    ap.add_argument('--keep', type=Path, help='write into this directory and keep the files')
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        base = args.keep or Path(tmp)
        base.mkdir(parents=True, exist_ok=True)
        for label, writer in (
            ('rosbag2 dir (BagWriter)', BagWriter(base / 'bag', overwrite=True)),
            ('bare file (McapFileWriter)', McapFileWriter(base / 'run.mcap', overwrite=True)),
        ):
            n, dt = write_run(writer, args.duration, args.rate)
            size = writer.mcap_path.stat().st_size
            print(f'{label}: wrote {n} msgs in {dt:.2f} s ({n / dt:,.0f} msg/s), '
                  f'{size / 1e6:.1f} MB')
            bench(writer.path, n)


if __name__ == '__main__':
    main()
