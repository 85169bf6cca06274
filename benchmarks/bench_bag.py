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

from slip_ukf_ros.bag import mcap_scan
from slip_ukf_ros.bag import reader as rd  # noqa: E402
from slip_ukf_ros.bag.writer import BagWriter, McapFileWriter  # noqa: E402
from slip_ukf_ros.wire import msgs  # noqa: E402

TARGET = 200_000.0


def step_messages(T, t: float, k: int, rng: np.random.Generator):
    """The ~13 messages of one control step at time t (plus diagnostics at 1 Hz)."""
    q = np.array([0.5 * t, 0.1 * np.sin(t), 0.05 * t])
    P = np.diag(rng.uniform(1e-4, 1e-2, 7))
    yield "/clock", msgs.clock(T, t)
    yield "/odom", msgs.odometry(T, t, q + rng.normal(0, 0.01, 3), pose_cov3x3=np.eye(3) * 1e-4)
    yield "/joint_states", msgs.measured_joint_states(T, t, (5.0, 5.1))
    tl, tr = msgs.wheel_torques(T, t, (1.0, 1.2))
    yield "/wheel_left/torque", tl
    yield "/wheel_right/torque", tr
    yield "/reference", msgs.odometry(T, t, q, (0.5, 0.05))
    yield "/slip_ukf/odom", msgs.odometry(T, t, q, (0.5, 0.05), P[:3, :3], np.eye(2) * 1e-3)
    yield "/slip_ukf/slip", msgs.slip_estimate(T, t, (0.1, 0.12), (1e-3, 1e-3))
    yield "/slip_ukf/joint_states", msgs.joint_state(T, t, msgs.WHEEL_JOINTS, velocity=(5.0, 5.1))
    yield "/slip_ukf/covariance", msgs.covariance_array(T, P)
    yield "/ground_truth/odom", msgs.odometry(T, t, q, (0.5, 0.05))
    yield "/ground_truth/slip", msgs.true_slip(T, t, (0.1, 0.12), (True, k % 50 != 0))
    yield (
        "/ground_truth/joint_states",
        msgs.joint_state(T, t, msgs.WHEEL_JOINTS, velocity=(5.0, 5.1), effort=(0.01, 0.02)),
    )
    if k % 100 == 0:
        yield "/diagnostics", msgs.diagnostics(T, t, "estimator", 0, "ok", {"nis": 2.9, "misses": 0})


def write_run(writer, duration: float, rate: float) -> tuple[int, float]:
    T = msgs.rosbags_resolver()
    rng = np.random.default_rng(0)
    n = 0
    t0 = time.perf_counter()
    with writer as w:
        for topic in msgs.TOPICS:
            w.add_topic(topic)
        w.write("/reference_path", 0, msgs.path(T, 0.0, np.zeros((200, 3))))
        n += 1
        for k in range(int(round(duration * rate))):
            t = k / rate
            for topic, msg in step_messages(T, t, k, rng):
                w.write(topic, msgs.to_ns(t), msg)
                n += 1
    return n, time.perf_counter() - t0


def timed(label: str, n_expected: int, fn, target: float | None = None) -> float:
    t0 = time.perf_counter()
    n = fn()
    dt = time.perf_counter() - t0
    rate = n / dt
    extra = f"  ({rate / target:.2f}x of {target:,.0f} msg/s)" if target else ""
    ok = "" if n == n_expected else f"  COUNT MISMATCH {n} != {n_expected}"
    print(f"  {label:<42} {n:>8} msgs {dt:7.3f} s {rate:>11,.0f} msg/s{extra}{ok}")
    return rate


def count_anyreader_raw(path: Path) -> int:
    from rosbags.highlevel import AnyReader

    with AnyReader([path]) as reader:
        return sum(1 for _ in reader.messages())


def count_mcap(path: Path, decoded: bool) -> int:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with mcap_scan.mcap_file(path).open("rb") as f:
        if not decoded:
            return sum(1 for _ in make_reader(f).iter_messages())
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return sum(1 for _ in reader.iter_decoded_messages())


def bench(path: Path, n: int) -> None:
    timed("iter_raw (linear MCAP scan)", n, lambda: sum(1 for _ in mcap_scan.iter_raw(path)), TARGET)
    timed("rosbags AnyReader raw", n, lambda: count_anyreader_raw(path), TARGET)
    timed("mcap make_reader raw", n, lambda: count_mcap(path, False), TARGET)
    for backend in ("rosbags", "scan"):
        timed(
            f"open_messages(reader={backend!r}) deserialised",
            n,
            lambda b=backend: sum(1 for _ in rd.open_messages(path, reader=b)),
        )
    timed("mcap_ros2 DecoderFactory decoded", n, lambda: count_mcap(path, True))
    timed("read_series (scan + deserialise + numpy)", n, lambda: sum(rd.read_series(path).counts.values()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=100.0)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--keep", type=Path, help="write into this directory and keep the files")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        base = args.keep or Path(tmp)
        base.mkdir(parents=True, exist_ok=True)
        for label, writer in (
            ("rosbag2 dir (BagWriter)", BagWriter(base / "bag", overwrite=True)),
            ("bare file (McapFileWriter)", McapFileWriter(base / "run.mcap", overwrite=True)),
        ):
            n, dt = write_run(writer, args.duration, args.rate)
            size = writer.mcap_path.stat().st_size
            print(f"{label}: wrote {n} msgs in {dt:.2f} s ({n / dt:,.0f} msg/s), {size / 1e6:.1f} MB")
            bench(writer.path, n)
        # what the recorder does: raw CDR bytes in (each checked by a decode and trimmed)
        raw = [(topic, t_ns, bytes(data)) for topic, t_ns, data in mcap_scan.iter_raw(base / "bag")]
        t0 = time.perf_counter()
        with BagWriter(base / "bag_raw", overwrite=True) as w:
            for topic, t_ns, data in raw:
                w.write(topic, t_ns, data)
        dt = time.perf_counter() - t0
        print(f"raw CDR bytes into BagWriter: {len(raw)} msgs in {dt:.2f} s ({len(raw) / dt:,.0f} msg/s)")


if __name__ == "__main__":
    main()
