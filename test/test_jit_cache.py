"""The kernels' disk cache is keyed on every source they are compiled from (core/jit/__init__.py):
an edit to a core module the kernels import (core/constraints.py, compiled into the filter
kernels) gives freshly compiled kernels, not the machine code cached before the edit."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from slip_ukf_ros.core import jit

PACKAGE = Path(jit.__file__).resolve().parents[2]


def _copy_core(tmp_path: Path) -> Path:
    """A copy of the package tree under ``tmp_path``; returns its ``core/jit`` folder."""
    shutil.copytree(PACKAGE, tmp_path / PACKAGE.name, ignore=shutil.ignore_patterns("__pycache__"))
    return tmp_path / PACKAGE.name / "core" / "jit"


def _append(path: Path, text: str) -> None:
    path.write_text(path.read_text(encoding="utf-8") + text, encoding="utf-8")


def test_kernel_sources_are_core_jit_and_the_core_modules_it_imports():
    names = [p.relative_to(jit.JIT_DIR.parent).as_posix() for p in jit.kernel_sources()]
    assert {"jit/__init__.py", "jit/filters.py", "jit/constraints.py", "jit/layout.py", "constraints.py"} <= set(names)
    assert "jit/__main__.py" not in names and "kalman.py" not in names and "ukf.py" not in names


def test_an_edited_dependency_gives_another_kernel_cache(tmp_path):
    """The key of a copy is the key of the tree; an edit to core/constraints.py or to a kernel
    module changes it; an edit to a module no kernel imports (core/kalman.py) does not."""
    jit_dir = _copy_core(tmp_path)
    base = tmp_path / "cache"
    key = jit.kernel_cache_dir(base, jit_dir)
    assert key.parent == base and key.name == jit.kernel_cache_dir(base).name
    _append(jit_dir.parent / "kalman.py", "\n# not compiled into a kernel\n")
    assert jit.kernel_cache_dir(base, jit_dir) == key
    _append(jit_dir.parent / "constraints.py", "\n# edited\n")
    edited = jit.kernel_cache_dir(base, jit_dir)
    assert edited != key
    _append(jit_dir / "layout.py", "\n# edited\n")
    assert jit.kernel_cache_dir(base, jit_dir) not in (key, edited)


#: one compiled update (it calls the slip bounds of core/constraints.py) in the copy at argv[1];
#: prints the update kernel's cache hits and misses and where its cache is
UPDATE = textwrap.dedent("""
    import sys
    sys.meta_path[:] = [f for f in sys.meta_path if not getattr(f, "__module__", "").startswith("__editable__")]
    sys.path.insert(0, sys.argv[1])
    import numpy as np
    from slip_ukf_ros.core import jit
    from slip_ukf_ros.core.jit import filters
    assert filters.__file__.startswith(sys.argv[1]), filters.__file__
    x, P, y, R = np.array([0, 0, 0, 1, 1, 0.5, 0.5]), np.eye(7), np.zeros(5), np.eye(5)
    out = np.empty(7), np.empty((7, 7)), np.empty((5, 5)), np.empty((7, 5)), np.empty(5)
    nis = filters.update_one(x, P, y, R, True, 0.0, 0.3, *out)
    assert out[0][5] == 0.3, out[0]  # the slip bound imposed
    stats = filters.update_one.stats
    print(sum(stats.cache_hits.values()), sum(stats.cache_misses.values()), jit.KERNEL_CACHE_DIR)
""")


def _update(tmp_path: Path) -> tuple[int, int, str]:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"), jit.ENV: "1"}
    out = subprocess.run(
        [sys.executable, "-c", UPDATE, str(tmp_path)], capture_output=True, text=True, env=env, timeout=900
    )
    assert out.returncode == 0, out.stderr
    hits, misses, where = out.stdout.split()
    return int(hits), int(misses), where


@pytest.mark.slow  # three processes, two of them compiling the update kernel (the key alone: above)
@pytest.mark.skipif(not jit.HAVE_NUMBA, reason="numba not installed")
def test_an_edited_dependency_gives_recompiled_kernels(tmp_path):
    _copy_core(tmp_path)
    first = _update(tmp_path)
    assert first[:2] == (0, 1), "compiled in a fresh copy"
    again = _update(tmp_path)
    assert again == (1, 0, first[2]), "loaded from the cache when nothing changed"
    _append(tmp_path / PACKAGE.name / "core" / "constraints.py", "\n# edited\n")
    edited = _update(tmp_path)
    assert edited[:2] == (0, 1) and edited[2] != first[2], "compiled again after core/constraints.py changed"
