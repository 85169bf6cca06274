"""``python -m slip_ukf_ros.core.jit`` compiles its two groups in two processes at once: numba's cache
writes are locked (:func:`warm.lock_cache_saves`) so every signature keeps its own machine code."""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

KERNEL = "from numba import njit\n\n@njit(cache=True)\ndef f(x):\n    return x * 2 + 1\n"
#: each process compiles its own signatures (dtype, ndim) of the one function, all into one index
TYPES = {"a": (("int64", 1), ("float32", 2)), "b": (("float64", 1), ("int32", 2))}


def _compile(tmp: Path, types: tuple[str, ...], lock: Path) -> subprocess.Popen:
    code = textwrap.dedent(f"""
        import sys, numpy as np
        sys.path.insert(0, {str(tmp)!r})
        from slip_ukf_ros.core import warm
        assert warm.lock_cache_saves({str(lock)!r})
        import kernel
        for name, ndim in {types!r}:
            kernel.f(np.full((2,) * ndim, 3, dtype=name))
    """)
    return subprocess.Popen([sys.executable, "-c", code], env={**os.environ, "NUMBA_CACHE_DIR": str(tmp / "cache")})


@pytest.mark.slow  # (the lock itself: test_a_cache_save_waits_for_the_lock, default suite)
def test_two_processes_saving_one_function_keep_every_signature_right(tmp_path):
    (tmp_path / "kernel.py").write_text(KERNEL)
    procs = [_compile(tmp_path, types, tmp_path / "compile.lock") for types in TYPES.values()]
    assert [p.wait(timeout=600) for p in procs] == [0, 0]
    every = TYPES["a"] + TYPES["b"]
    check = textwrap.dedent(f"""
        import sys, numpy as np
        sys.path.insert(0, {str(tmp_path)!r})
        import numba, kernel
        fresh = numba.njit(kernel.f.py_func)  # compiled here, uncached: the oracle
        for name, ndim in {every!r}:
            a = np.full((2,) * ndim, 3, dtype=name)
            value, expected = kernel.f(a), fresh(a)
            assert value.dtype == expected.dtype and (value == expected).all(), (name, value, expected)
        print(len(kernel.f.stats.cache_hits), sum(kernel.f.stats.cache_misses.values()))
    """)
    out = subprocess.run(
        [sys.executable, "-c", check],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")},
    )
    assert out.returncode == 0, out.stderr
    hits, misses = map(int, out.stdout.split())
    assert (hits, misses) == (len(every), 0), "every signature loaded from the cache, none compiled again"


def _blocked_on(lock: Path) -> bool:
    """Whether some process waits for an flock on ``lock`` (``/proc/locks``: a waiter's line has ``->``)."""
    inode = f":{os.stat(lock).st_ino} "
    return any("->" in line and inode in line for line in Path("/proc/locks").read_text().splitlines())


@pytest.mark.skipif(not Path("/proc/locks").exists(), reason="needs Linux's /proc/locks")
def test_a_cache_save_waits_for_the_lock(tmp_path):
    """While the lock is held, a compiling process stops at its save: nothing reaches the cache."""
    (tmp_path / "kernel.py").write_text(KERNEL)
    lock = tmp_path / "compile.lock"
    with open(lock, "a") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        proc = _compile(tmp_path, (("float64", 1),), lock)
        while not _blocked_on(lock):  # until its compile is done and its save waits (pytest-timeout guards)
            assert proc.poll() is None, "the process ended without waiting for the lock"
            time.sleep(0.01)
        assert not list((tmp_path / "cache").rglob("*.nbi")), "an index was written under the lock"
    assert proc.wait(timeout=600) == 0
    assert list((tmp_path / "cache").rglob("*.nbi")), "no index after the lock was released"


@pytest.mark.slow
def test_parallel_compile_leaves_nothing_to_compile(tmp_path):
    """The whole command on an empty cache, then every kernel of ``compile_all`` loads from it."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    subprocess.run([sys.executable, "-m", "slip_ukf_ros.core.jit"], env=env, check=True, timeout=1800)
    out = subprocess.run(
        [sys.executable, "-c", "from slip_ukf_ros.core import warm; warm.compile_all()"],
        env={**env, "NUMBA_DEBUG_CACHE": "1"},
        capture_output=True,
        text=True,
        timeout=1800,
    )
    assert out.returncode == 0, out.stderr
    assert "data saved" not in out.stdout, "a kernel was compiled again after the parallel compile"
