"""Files the package ships (``urdf/``, ``params/``, ``launch/``): in the source tree or installed.

A source checkout (``pip install -e .``) has them beside the package; an install (``colcon build``,
a wheel's ``data_files``) has them in ``share/slip_ukf_ros/`` of its prefix, found through the
ament index when there is one, else under ``sys.prefix``.
"""

from __future__ import annotations

import sys
from pathlib import Path

PACKAGE = "slip_ukf_ros"
SOURCE_ROOT = Path(__file__).resolve().parents[2]  # base/ -> package -> source tree


def package_file(relative: str) -> Path:
    """The shipped file ``relative`` (e.g. ``'urdf/tiago_like.urdf'``); the source-tree path if
    it is nowhere (so the caller's error names the expected place)."""
    here = SOURCE_ROOT / relative
    if here.is_file():
        return here
    shares = [Path(sys.prefix) / "share" / PACKAGE]
    try:  # a colcon / ament install tree
        from ament_index_python.packages import get_package_share_directory

        shares.insert(0, Path(get_package_share_directory(PACKAGE)))
    except Exception:  # noqa: BLE001 - no ament index, or the package is not in it
        pass
    for share in shares:
        if (share / relative).is_file():
            return share / relative
    return here


def default_urdf_path() -> Path:
    """The packaged TIAGo-like URDF."""
    return package_file("urdf/tiago_like.urdf")
