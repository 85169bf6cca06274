"""Shared test set-up: ROS 2 discovery stays on this host in every process the tests start."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / "params"

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 60))
os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session")
def params_dir() -> Path:
    return PARAMS


@pytest.fixture(autouse=True)
def _release_ros_domains():
    """Domain ids taken by a test (test/ros_helpers.py) are free again once it ended."""
    yield
    import sys

    helpers = sys.modules.get("ros_helpers")
    if helpers is not None:
        helpers.release_domains()
