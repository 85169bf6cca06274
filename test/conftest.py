"""Shared test set-up: ROS 2 discovery stays on this host in every process the tests start, and
every ROS_DOMAIN_ID the suite uses comes from :mod:`slip_ukf_ros.domains` (the launcher's allocator).

A user's own ``ROS_DOMAIN_ID`` is kept out of the suite: it is remembered as
``SLIP_UKF_USER_DOMAIN`` (never handed out by the allocator, here or in the launches and sweeps the
tests start) and this process gets a domain of the pool instead, held for the whole session.
"""

from __future__ import annotations

import atexit
import os
from pathlib import Path

import pytest

from slip_ukf_ros import domains

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / "params"

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("MPLBACKEND", "Agg")
if os.environ.get("ROS_DOMAIN_ID", "").strip() and domains.USER_ENV not in os.environ:
    os.environ[domains.USER_ENV] = os.environ["ROS_DOMAIN_ID"].strip()
_SESSION_DOMAIN, _SESSION_LOCK = domains.acquire()  # the test process's own, for the session
atexit.register(_SESSION_LOCK.close)
os.environ["ROS_DOMAIN_ID"] = str(_SESSION_DOMAIN)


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
