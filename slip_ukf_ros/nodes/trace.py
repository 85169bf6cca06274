"""Opt-in event trace of one node process, for finding which process is late and when
(``benchmarks/profile_nodes.py --trace``; docs/performance.md §6).

With ``SLIP_UKF_TRACE_DIR`` set, every message a node receives or publishes, every garbage
collection and a few named events (the plant's deadline misses) are appended to a list as
``(perf_counter_ns, kind, topic, stamp_ns)`` — ``perf_counter`` is CLOCK_MONOTONIC, one clock for
every process of the machine, so the lists of the five nodes line up — and written to
``DIR/<node>.json`` when the process exits. Without the variable nothing is installed: the
nodes' hot paths do not pay for it.
"""

from __future__ import annotations

import atexit
import gc
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from slip_ukf_ros.nodes.messaging import cdr_stamp_ns

TRACE_ENV = "SLIP_UKF_TRACE_DIR"
RECEIVED, PUBLISHED, GC_START, GC_STOP, EVENT = "rx", "tx", "gc0", "gc1", "ev"


class Trace:
    """The event list of one process (see the module notes); times in ns of CLOCK_MONOTONIC."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.rows: list[tuple[int, str, str, int]] = []
        gc.callbacks.append(self._gc)
        atexit.register(self.dump)

    def _gc(self, phase: str, info: dict[str, Any]) -> None:
        kind = GC_START if phase == "start" else GC_STOP
        self.rows.append((time.perf_counter_ns(), kind, f"gen{info.get('generation', -1)}", 0))

    def message(self, kind: str, topic: str, raw: bytes) -> None:
        """One message received or published with its header stamp (ns): the first field read as a
        Time, so meaningless for a type without one (the covariance array); -1 if too short."""
        try:
            stamp = cdr_stamp_ns(raw)
        except Exception:  # noqa: BLE001 - fewer than 12 bytes
            stamp = -1
        self.rows.append((time.perf_counter_ns(), kind, topic, stamp))

    def event(self, name: str, stamp_ns: int = -1) -> None:
        self.rows.append((time.perf_counter_ns(), EVENT, name, stamp_ns))

    def wrap(self, topic: str, handler: Callable[[bytes], None]) -> Callable[[bytes], None]:
        """``handler`` with its arrival traced (before it runs)."""

        def traced(raw: bytes) -> None:
            self.message(RECEIVED, topic, raw)
            handler(raw)

        return traced

    def dump(self) -> None:
        self.path.write_text(json.dumps(self.rows))


def open_trace(node_name: str) -> Trace | None:
    """This process's trace when :data:`TRACE_ENV` names a folder, else None."""
    folder = os.environ.get(TRACE_ENV)
    if not folder:
        return None
    return Trace(Path(folder) / f"{node_name}.json")
