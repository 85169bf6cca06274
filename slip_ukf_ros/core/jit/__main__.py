"""``python -m slip_ukf_ros.core.jit``: compile every kernel once into the on-disk cache.

``make setup`` runs it, so the first ``slip-ukf-sim`` or test of a machine does not pay the
compile (6–16 s here). Prints the cache directory and the time taken.
"""

from __future__ import annotations

import sys
import time


def main() -> int:
    from slip_ukf_ros.core import jit

    if not jit.HAVE_NUMBA:
        print("numba not installed: the numpy reference runs everywhere")
        return 0
    from slip_ukf_ros.core.jit import warm

    tic = time.perf_counter()
    names = warm.compile_all()
    print(f"numba kernels ready ({len(names)}) in {time.perf_counter() - tic:.1f} s, cache {jit.CACHE_DIR}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
