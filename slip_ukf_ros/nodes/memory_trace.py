"""Opt-in memory trace of one node process: where its resident memory grows on a long run
(``benchmarks/bench_soak.py chaos --memory-trace``; docs/faults.md "The chaos run").

With ``SLIP_UKF_MEMORY_TRACE_DIR`` set, :mod:`tracemalloc` traces every Python allocation (numpy's
array buffers included; one frame: the line that allocated), and a daemon thread samples, every
:data:`PERIOD_S` wall seconds, the process's RSS and the memory tracemalloc holds traced. The
snapshot of the first sample at or after :data:`BASE_S` is kept, and each later sample rewrites
``DIR/<node>.json``: the samples and the lines whose traced memory grew most from that snapshot
(the allocations still held), so the file is complete whenever the process ends. RSS that grows
while the traced memory stays flat is memory Python's allocator never saw: the C/C++ layers
(rclpy, rcl, the DDS implementation). Without the variable nothing is installed. tracemalloc
slows allocation and costs memory of its own (its traces are in
the RSS, not in the traced total): compare growths, not levels.
"""

from __future__ import annotations

import json
import os
import threading
import time
import tracemalloc
from pathlib import Path
from typing import Any

MEMORY_TRACE_ENV = "SLIP_UKF_MEMORY_TRACE_DIR"
PERIOD_S = 60.0  # wall s between two samples
BASE_S = 120.0  # wall s after the start of the snapshot the end is compared with (start-up left out)
FRAMES = 1
TOP = 25  # lines reported


def rss_mb() -> float:
    """This process's resident set size (MB), from /proc."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


class MemoryTrace:
    """Samples and the base snapshot of one process (see the module notes)."""

    def __init__(self, path: Path, period_s: float = PERIOD_S, base_s: float = BASE_S) -> None:
        self.path, self.period, self.base_s = path, period_s, base_s
        tracemalloc.start(FRAMES)
        self.t0 = time.monotonic()
        self.samples: list[tuple[float, float, float]] = []  # (wall s, RSS MB, traced MB)
        self.base: tuple[float, Any] | None = None  # (wall s, snapshot)
        threading.Thread(target=self._run, name="memory_trace", daemon=True).start()

    def sample(self) -> None:
        """One sample (the base snapshot once :data:`BASE_S` passed), and the file rewritten."""
        t = time.monotonic() - self.t0
        self.samples.append((round(t, 1), round(rss_mb(), 3), round(tracemalloc.get_traced_memory()[0] / 2**20, 3)))
        if self.base is None and t >= self.base_s:
            self.base = (t, tracemalloc.take_snapshot())
        out = {"samples": self.samples, "base_s": self.base[0] if self.base else None, "growth": self.growth()}
        self.path.write_text(json.dumps(out, indent=1))

    def _run(self) -> None:
        while True:
            time.sleep(self.period)
            self.sample()

    def growth(self) -> list[dict[str, Any]]:
        """The :data:`TOP` source lines whose traced memory grew most since the base snapshot."""
        if self.base is None:
            return []
        stats = tracemalloc.take_snapshot().compare_to(self.base[1], "lineno")
        return [
            {
                "where": str(s.traceback[0]),
                "growth_kb": round(s.size_diff / 1024, 1),
                "size_kb": round(s.size / 1024, 1),
                "blocks_growth": s.count_diff,
            }
            for s in stats[:TOP]
        ]


def open_memory_trace(node_name: str) -> MemoryTrace | None:
    """This process's memory trace when :data:`MEMORY_TRACE_ENV` names a folder, else None."""
    folder = os.environ.get(MEMORY_TRACE_ENV)
    if not folder:
        return None
    return MemoryTrace(Path(folder) / f"{node_name}.json")
