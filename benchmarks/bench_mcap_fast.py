"""Raw CDR messages into a bare ``.mcap`` file: the fast message paths against the mcap library's.

    .venv/bin/python benchmarks/bench_mcap_fast.py [--duration 100] [--rate 100] [--repeat 3]

Makes a run's messages once (the ~14 topics of a control step at ``--rate`` Hz for
``--duration`` s, serialised), then writes them with :class:`~slip_ukf_ros.bag.writer.McapFileWriter`
three ways: the library's ``Writer.add_message`` one message at a time (``fast=False``, the
reference), the fast path one message at a time (``write``) and all at once (``write_many``).
Prints the best of ``--repeat`` wall times of each, its messages/s, its speed-up over the
library in the same run, and whether the three files are byte-identical.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_bag import step_messages  # noqa: E402

from slip_ukf_ros.bag.writer import McapFileWriter  # noqa: E402
from slip_ukf_ros.wire import msgs  # noqa: E402


def run_messages(duration: float, rate: float) -> list[tuple[str, int, bytes]]:
    """(topic, log time ns, CDR bytes) of a run, in step order."""
    T = msgs.rosbags_resolver()
    rng = np.random.default_rng(0)
    out = []
    for k in range(int(round(duration * rate))):
        t = k / rate
        for topic, msg in step_messages(T, t, k, rng):
            out.append((topic, msgs.to_ns(t), bytes(T.typestore.serialize_cdr(msg, msgs.TOPICS[topic]))))
    return out


def write(path: Path, messages: list[tuple[str, int, bytes]], how: str) -> float:
    """Seconds to write ``messages`` into ``path`` the way ``how`` names."""
    topics = list(msgs.TOPICS)
    t0 = time.perf_counter()
    with McapFileWriter(path, overwrite=True, fast=how != "library") as bag:
        for topic in topics:
            bag.add_topic(topic)
        if how == "write_many":
            index = {t: j for j, t in enumerate(topics)}
            bag.write_many(
                topics, [index[t] for t, _, _ in messages], [s for _, s, _ in messages], [d for _, _, d in messages]
            )
        else:
            for topic, t_ns, data in messages:
                bag.write(topic, t_ns, data, trusted=True)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=100.0)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    messages = run_messages(args.duration, args.rate)
    n = len(messages)
    with tempfile.TemporaryDirectory() as tmp:
        best: dict[str, float] = {}
        files: dict[str, bytes] = {}
        for _ in range(args.repeat):
            for how in ("library", "write", "write_many"):
                path = Path(tmp) / f"{how}.mcap"
                best[how] = min(best.get(how, float("inf")), write(path, messages, how))
                files[how] = path.read_bytes()
    print(f"{n} messages, {len(files['library']) / 1e6:.1f} MB (zstd), best of {args.repeat}:")
    for how, dt in best.items():
        print(f"  {how:<11} {dt:7.3f} s {n / dt:>11,.0f} msg/s  {best['library'] / dt:5.2f}x the library")
    same = files["library"] == files["write"] == files["write_many"]
    print(f"files byte-identical: {same}")


if __name__ == "__main__":
    main()
