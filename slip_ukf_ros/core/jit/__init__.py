"""Compiled (numba) kernels of the hot paths, and the switch between them and the numpy reference.

The numpy code in ``core/`` stays the reference; the kernels here compute the same numbers in
another order of floating-point operations (tests: ``test/test_jit*.py`` hold them to it).

- ``SLIP_UKF_JIT=0`` (or numba missing) runs the numpy reference everywhere; anything else, or
  unset, uses the kernels. :func:`enabled` reads the variable at each call, so objects built
  after a change follow it.
- Compiled machine code is cached on disk (``cache=True``), compiled once per machine (``make
  setup`` runs ``python -m slip_ukf_ros.core.jit``). The cache directory is ``NUMBA_CACHE_DIR``
  when it is set and writable, else ``$XDG_CACHE_HOME/slip_ukf_ros/numba`` (``~/.cache/…``),
  else a per-user folder in the temp directory; when none is writable the kernels compile in
  memory at each start (never an error). :data:`CACHE_DIR` tells which was taken (None: none).
- ``OMP_WAIT_POLICY`` defaults to ``PASSIVE`` (below): idle OpenMP threads do not spin.
"""

from __future__ import annotations

import importlib.util
import os
import tempfile
from pathlib import Path

ENV = "SLIP_UKF_JIT"


def _writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path):
            pass
        return True
    except OSError:
        return False


def _choose_cache_dir() -> Path | None:
    candidates = []
    if os.environ.get("NUMBA_CACHE_DIR"):
        candidates.append(Path(os.environ["NUMBA_CACHE_DIR"]))
    xdg = os.environ.get("XDG_CACHE_HOME") or (Path.home() / ".cache" if Path.home().name else None)
    if xdg:
        candidates.append(Path(xdg) / "slip_ukf_ros" / "numba")
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    candidates.append(Path(tempfile.gettempdir()) / f"slip_ukf_ros-numba-{uid}")
    for path in candidates:
        if _writable(path):
            return path
    return None


def _safe_home_cache() -> Path | None:
    try:
        return _choose_cache_dir()
    except (RuntimeError, KeyError):  # Path.home() without a home: temp only
        path = Path(tempfile.gettempdir()) / "slip_ukf_ros-numba"
        return path if _writable(path) else None


CACHE_DIR: Path | None = _safe_home_cache()
if CACHE_DIR is not None:
    os.environ["NUMBA_CACHE_DIR"] = str(CACHE_DIR)  # numba reads it when first imported

#: The parallel kernels' OpenMP threads sleep when a parallel region ends instead of spinning
#: (a user's own ``OMP_WAIT_POLICY`` is kept). GNU OpenMP's default spin kept a core busy between
#: the steps of a batch: 200 steps of 100 filters with 5 ms of other work between them used
#: 1.10 CPU s in 1.06 s wall, 0.07–0.11 CPU s passive. Back-to-back steps pay a wake-up: N = 1000
#: 0.83–0.94M against 0.85–0.90M filter-steps/s spinning (alternating runs, idle), N = 100
#: 0.47–0.59M against 0.75–0.77M (2-core VM, 2026-12-19; docs/performance.md, batched filters).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

#: numba is installed. It is imported only when a kernel module is (``_numba``): importing it
#: costs ~0.3 s and a process that never steps a filter, plant or controller (the trajectory
#: node, the recorder, a pure bag reader) does not pay it.
HAVE_NUMBA = importlib.util.find_spec("numba") is not None
numba = None

CACHE = CACHE_DIR is not None


def _numba():
    """The numba module, imported at the first call with the cache directory chosen here."""
    global numba
    if numba is None:
        import numba as module

        if CACHE_DIR is not None:
            module.config.CACHE_DIR = str(CACHE_DIR)  # numba may have been imported before us
        _import_arraymath_without_scipy_linalg()
        numba = module
    return numba


def _import_arraymath_without_scipy_linalg() -> None:
    """Import ``numba.np.arraymath`` (numba imports it at the first kernel load of a process) with
    ``scipy.linalg`` unimportable, unless something imported it already.

    At import that module calls ``numba.np.linalg.ensure_blas()``, which imports ``scipy.linalg``
    (0.3–0.6 s here, numpy's f2py and scipy's array-API layer with it) only to set the flag
    ``_HAVE_BLAS``. No kernel here calls BLAS or LAPACK; the flag only picks the inner product of
    ``np.correlate``/``np.convolve`` in kernels (a plain loop instead of BLAS, the same sums).
    ``scipy.linalg`` stays importable for everything else: the block lasts for this one import.
    """
    import sys

    if "scipy.linalg" in sys.modules or "numba.np.arraymath" in sys.modules:
        return
    sys.modules["scipy.linalg"] = None  # type: ignore[assignment]  # import of it: ImportError
    try:
        import numba.np.arraymath  # noqa: F401
    finally:
        if sys.modules.get("scipy.linalg", 0) is None:
            del sys.modules["scipy.linalg"]


def enabled() -> bool:
    """True when the compiled kernels are to be used (numba present, ``SLIP_UKF_JIT`` not 0)."""
    return HAVE_NUMBA and os.environ.get(ENV, "1").strip().lower() not in ("0", "false", "no", "off")


def njit(*args, **kwargs):
    """``numba.njit`` with the cache decided here (fastmath never: IEEE semantics as numpy)."""
    kwargs.setdefault("cache", CACHE)
    if not HAVE_NUMBA:  # the kernels are never called then (enabled() is False)
        return (lambda f: f) if not args or not callable(args[0]) else args[0]
    return _numba().njit(*args, **kwargs)
