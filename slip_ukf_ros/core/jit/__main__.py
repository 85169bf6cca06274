"""``python -m slip_ukf_ros.core.jit``: compile every kernel once into the on-disk cache.

``make setup`` runs it, so the first ``slip-ukf-sim`` or test of a machine does not pay the
compile (49 s of CPU on the 2-core development VM, 2026-12-19). With two cores or more the two groups of
:data:`slip_ukf_ros.core.warm.GROUPS` compile in two processes at once (numba's cache writes locked:
:func:`warm.lock_cache_saves`), else, or where that cannot be done, one after the other. Prints
the cache directory and the time taken.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor


def main() -> int:
    from slip_ukf_ros.core import jit

    if not jit.HAVE_NUMBA:
        print("numba not installed: the numpy reference runs everywhere")
        return 0
    from slip_ukf_ros.core import warm  # (the entry point: nothing in core/jit imports it)

    tic = time.perf_counter()
    names = None
    if jit.CACHE_DIR is not None and (os.cpu_count() or 1) > 1:
        names = _in_parallel(warm, str(jit.CACHE_DIR / "compile.lock"))
    if names is None:
        names = warm.compile_all()
    print(f"numba kernels ready ({len(names)}) in {time.perf_counter() - tic:.1f} s, cache {jit.CACHE_DIR}")
    return 0


def _in_parallel(warm, lock: str) -> list[str] | None:
    """Every group in a process of its own (spawned: no numba state inherited); None where the
    processes could not run or the lock could not be had (the caller compiles serially)."""
    try:
        with ProcessPoolExecutor(len(warm.GROUPS), mp_context=multiprocessing.get_context("spawn")) as pool:
            parts = list(pool.map(warm.compile_group, range(len(warm.GROUPS)), [lock] * len(warm.GROUPS)))
    except (OSError, RuntimeError) as exc:
        print(f"compiling in one process ({exc})", file=sys.stderr)
        return None
    return [name for part in parts for name in part]


if __name__ == "__main__":
    sys.exit(main())
