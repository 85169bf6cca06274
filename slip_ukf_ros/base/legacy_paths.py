"""The module paths the package had before its layer folders, still importable and runnable.

``slip_ukf_ros.sim``, ``slip_ukf_ros.msgs``, ``slip_ukf_ros.config`` ... were modules at the package
root; they now live in layer folders (``app/``, ``wire/``, ``base/`` ...). Scripts written against
the old paths keep working: ``import slip_ukf_ros.msgs``, ``from slip_ukf_ros import sim`` and
``python -m slip_ukf_ros.sim`` give the module at its new home (the same module object, so its state
is not duplicated). The package's own code uses the new paths only (``test/test_layers.py``).
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
from types import CodeType, ModuleType

PACKAGE = "slip_ukf_ros"

#: old dotted name below the package -> new dotted name below the package (a package maps its
#: submodules too: ``campaign.cli`` -> ``app.campaign.cli``).
OLD_PATHS: dict[str, str] = {
    "config": "base.config",
    "param_file": "base.param_file",
    "cli": "base.cli",
    "progress": "base.progress",
    "resources": "base.resources",
    "msgs": "wire.msgs",
    "robot_msgs": "wire.robot_msgs",
    "factory": "compose.factory",
    "launch": "app.launch",
    "launch_metrics": "app.launch_metrics",
    "sim": "app.sim",
    "sweep": "app.sweep",
    "demo": "app.demo",
    "domains": "app.domains",
    "replay": "app.replay",
    "processes": "app.processes",
    "campaign": "app.campaign",
}


def new_path(fullname: str) -> str | None:
    """The module's current dotted name for an old one (``slip_ukf_ros.sim`` -> ``slip_ukf_ros.app.sim``),
    or None when ``fullname`` is not an old path."""
    prefix = PACKAGE + "."
    if not fullname.startswith(prefix):
        return None
    rel = fullname[len(prefix) :]
    for old, new in OLD_PATHS.items():
        if rel == old or rel.startswith(old + "."):
            return prefix + new + rel[len(old) :]
    return None


class _AliasLoader(importlib.abc.Loader):
    """Loads an old path as the module at its new path; ``get_code`` serves ``python -m``."""

    def __init__(self, target: str) -> None:
        self.target = target

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        return importlib.import_module(self.target)

    def exec_module(self, module: ModuleType) -> None:
        """Nothing to run: the module at the new path is already executed."""

    def get_code(self, fullname: str) -> CodeType | None:
        spec = importlib.util.find_spec(self.target)
        return spec.loader.get_code(self.target)  # type: ignore[union-attr]

    def is_package(self, fullname: str) -> bool:
        spec = importlib.util.find_spec(self.target)
        return spec is not None and spec.submodule_search_locations is not None


class _AliasFinder(importlib.abc.MetaPathFinder):
    """Finds the old paths (first on ``sys.meta_path``, so a submodule of an old package path is
    not loaded a second time from the new folder under its old name)."""

    def find_spec(
        self, fullname: str, path: object = None, target: object = None
    ) -> importlib.machinery.ModuleSpec | None:
        new = new_path(fullname)
        if new is None:
            return None
        found = importlib.util.find_spec(new)
        if found is None:
            return None
        spec = importlib.machinery.ModuleSpec(
            fullname, _AliasLoader(new), origin=found.origin, is_package=found.submodule_search_locations is not None
        )
        spec.has_location = found.has_location
        return spec


def install() -> None:
    """Put the finder first on ``sys.meta_path`` (once)."""
    if not any(isinstance(f, _AliasFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, _AliasFinder())
