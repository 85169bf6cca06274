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
- The kernels' entries sit in a sub-folder of it named by the sources they are compiled from
  (:func:`kernel_cache_dir`): every module of ``core/jit`` and the ``core`` modules they import.
  numba itself re-compiles a kernel only when the file that defines it changes, not when a
  function it calls from another file does (``core/constraints.py``'s slip bounds, compiled
  into the filter kernels): with the folder keyed on all of them, an edit anywhere there gives
  freshly compiled kernels. Other code compiled with numba keeps ``CACHE_DIR`` itself.
- ``OMP_WAIT_POLICY`` defaults to ``PASSIVE`` (below): idle OpenMP threads do not spin.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import os
import re
import tempfile
from pathlib import Path

ENV = "SLIP_UKF_JIT"


def is_writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path):
            pass
        return True
    except OSError:
        return False


def choose_cache_dir() -> Path | None:
    """The first writable of ``NUMBA_CACHE_DIR``, ``$XDG_CACHE_HOME/slip_ukf_ros/numba`` (or
    ``~/.cache/…``) and a per-user folder of the temp directory; None: none is."""
    candidates = []
    if os.environ.get("NUMBA_CACHE_DIR"):
        candidates.append(Path(os.environ["NUMBA_CACHE_DIR"]))
    xdg = os.environ.get("XDG_CACHE_HOME") or (Path.home() / ".cache" if Path.home().name else None)
    if xdg:
        candidates.append(Path(xdg) / "slip_ukf_ros" / "numba")
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    candidates.append(Path(tempfile.gettempdir()) / f"slip_ukf_ros-numba-{uid}")
    for path in candidates:
        if is_writable(path):
            return path
    return None


def _safe_home_cache() -> Path | None:
    try:
        return choose_cache_dir()
    except (RuntimeError, KeyError):  # Path.home() without a home: temp only
        path = Path(tempfile.gettempdir()) / "slip_ukf_ros-numba"
        return path if is_writable(path) else None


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

#: numba is installed. It is imported only when a kernel module is (``numba_module``): importing it
#: costs ~0.3 s and a process that never steps a filter, plant or controller (the trajectory
#: node, the recorder, a pure bag reader) does not pay it.
HAVE_NUMBA = importlib.util.find_spec("numba") is not None
numba = None

CACHE = CACHE_DIR is not None


#: a ``core`` module imported by a kernel module: ``from slip_ukf_ros.core[.X] import Y``
_CORE_IMPORT = re.compile(r"^\s*from slip_ukf_ros\.core(?:\.(\w+))? import (\w+)", re.MULTILINE)


#: this folder (core/jit)
JIT_DIR = Path(__file__).resolve().parent


def kernel_sources(jit_dir: Path = JIT_DIR) -> list[Path]:
    """The sources the kernels are compiled from: every module of ``jit_dir`` (``core/jit``; not
    the entry point ``__main__``) and each ``core`` module outside it that one of them imports
    (``core/constraints.py``)."""
    own = sorted(p for p in jit_dir.glob("*.py") if p.name != "__main__.py")
    core = jit_dir.parent
    used: set[Path] = set()
    for path in own:
        for sub, name in _CORE_IMPORT.findall(path.read_text(encoding="utf-8")):
            module = sub or name  # (from slip_ukf_ros.core import constraints: the module is the name)
            if module != "jit" and (core / f"{module}.py").is_file():
                used.add(core / f"{module}.py")
    return own + sorted(used)


def kernel_cache_dir(base: Path, jit_dir: Path = JIT_DIR) -> Path:
    """``base/src-<hash>``: the cache folder of the kernels of ``jit_dir``, by the SHA-256 of the
    names and bytes of :func:`kernel_sources` (any edit to one of them gives another folder)."""
    digest = hashlib.sha256()
    for path in kernel_sources(jit_dir):
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return base / f"src-{digest.hexdigest()[:16]}"


#: where the kernels of this tree are cached (None: not cached); set at the first :func:`numba_module`
KERNEL_CACHE_DIR: Path | None = None


def numba_module():
    """The numba module, imported at the first call with the cache directory chosen here."""
    global numba, KERNEL_CACHE_DIR
    if numba is None:
        import numba as module

        if CACHE_DIR is not None:
            module.config.CACHE_DIR = str(CACHE_DIR)  # numba may have been imported before us
            KERNEL_CACHE_DIR = kernel_cache_dir(CACHE_DIR)
        _import_arraymath_without_scipy_linalg()
        numba = module
    return numba


@contextlib.contextmanager
def _kernel_cache():
    """numba's cache directory set to :data:`KERNEL_CACHE_DIR` while a kernel is made (numba
    reads it when a cached function is created, at decoration), restored after."""
    config = numba_module().config
    saved = config.CACHE_DIR
    if KERNEL_CACHE_DIR is not None:
        config.CACHE_DIR = str(KERNEL_CACHE_DIR)
    try:
        yield
    finally:
        config.CACHE_DIR = saved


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
    """``numba.njit`` with the cache decided here, in :data:`KERNEL_CACHE_DIR` (fastmath never:
    IEEE semantics as numpy). ``@njit``, ``njit(f)`` and ``njit(**options)(f)`` as numba's."""
    kwargs.setdefault("cache", CACHE)
    if not HAVE_NUMBA:  # the kernels are never called then (enabled() is False)
        return (lambda f: f) if not args or not callable(args[0]) else args[0]
    function = args[0] if args and callable(args[0]) else None
    decorate = numba_module().njit(*(args[1:] if function else args), **kwargs)

    def make(f):
        with _kernel_cache():
            return decorate(f)

    return make(function) if function is not None else make
