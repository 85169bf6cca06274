"""The module paths from before the layer folders still work for users' scripts and commands
(``python -m slip_ukf_ros.sim``, ``from slip_ukf_ros import msgs``), and the package itself never
uses them."""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

from slip_ukf_ros.base import legacy_paths

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("slip_ukf_ros", "test", "benchmarks", "docs", "launch")


@pytest.mark.parametrize("old", sorted(legacy_paths.OLD_PATHS))
def test_old_path_is_the_module_at_its_new_home(old):
    new = importlib.import_module(f"slip_ukf_ros.{legacy_paths.OLD_PATHS[old]}")
    assert importlib.import_module(f"slip_ukf_ros.{old}") is new
    assert getattr(importlib.import_module("slip_ukf_ros"), old) is new


def test_old_package_path_does_not_load_a_submodule_twice():
    import slip_ukf_ros.campaign.engine as old

    from slip_ukf_ros.app.campaign import engine

    assert old is engine
    assert sys.modules["slip_ukf_ros.campaign.engine"] is sys.modules["slip_ukf_ros.app.campaign.engine"]


@pytest.mark.parametrize("module", ["slip_ukf_ros.sim", "slip_ukf_ros.campaign.cli", "slip_ukf_ros.replay"])
def test_python_m_old_path_runs_the_command(module):
    out = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("usage: "), out.stdout


def test_an_unknown_name_is_still_an_import_error():
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("slip_ukf_ros.no_such_module")


def old_path_uses(path: Path) -> list[str]:
    """Imports in ``path`` that name a module by its old path (one line each)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        found += [f"{path.relative_to(ROOT)}:{node.lineno} {n}" for n in names if legacy_paths.new_path(n)]
    return found


def test_the_sources_use_the_new_paths():
    files = [p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py")) if p != Path(__file__).resolve()]
    found = [u for p in files for u in old_path_uses(p)]
    assert not found, "old module paths used (write the layer folder's path):\n" + "\n".join(found)
