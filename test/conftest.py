"""Shared test set-up: ROS 2 discovery stays on this host in every process the tests start, and
every ROS_DOMAIN_ID the suite uses comes from :mod:`slip_ukf_ros.app.domains` (the launcher's allocator).

A user's own ``ROS_DOMAIN_ID`` is kept out of the suite: it is remembered as
``SLIP_UKF_USER_DOMAIN`` (never handed out by the allocator, here or in the launches and sweeps the
tests start) and this process gets a domain of the pool instead, held for the whole test run.
"""

from __future__ import annotations

import atexit
import os
from pathlib import Path

import pytest

from slip_ukf_ros.app import domains

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / "params"

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("MPLBACKEND", "Agg")
if os.environ.get("ROS_DOMAIN_ID", "").strip() and domains.USER_ENV not in os.environ:
    os.environ[domains.USER_ENV] = os.environ["ROS_DOMAIN_ID"].strip()
_SESSION_DOMAIN, _SESSION_LOCK = domains.acquire()  # the test process's own, for the session
atexit.register(_SESSION_LOCK.close)
os.environ["ROS_DOMAIN_ID"] = str(_SESSION_DOMAIN)


#: test modules that read the suite's shared node-suite run (:func:`e2_suite_run`): with
#: pytest-xdist (``make test``: ``-n 2 --dist loadgroup``) they run in one worker, so it runs once
E2_SUITE_MODULES = ("test_nodes", "test_viewer", "test_analysis", "test_viewer_progress")
#: the modules that read the suite's shared free-run launch with the estimator stopped (:func:`freerun_stall`)
FREERUN_STALL_MODULES = ("test_applied_torque", "test_diagnostics")
#: groups that take longest after the shared run's (CPU s measured in a two-worker pass, 2-core VM
#: under load, 2026-12-19: e2_suite 123, test_tune 128, test_sweep 75, test_faults_launch 71, test_creep_scenarios 56,
#: freerun_stall 41; the next, test_faults_estimator, 34): handed out first, so no worker is left
#: with a long group at the end while the other idles; the rest keep their order
LONGEST_FIRST = ("test_tune", "test_sweep", "test_faults_launch", "test_creep_scenarios", "freerun_stall")


def pytest_collection_modifyitems(config, items):
    """Each module one xdist group (its module-scoped fixtures are computed once, in one worker),
    the modules of a shared run one group, the longest groups first."""

    def group(item) -> str:
        module = item.path.stem
        if module in E2_SUITE_MODULES:
            return "e2_suite"
        return "freerun_stall" if module in FREERUN_STALL_MODULES else module

    rank = {name: k for k, name in enumerate(("e2_suite", *LONGEST_FIRST))}
    for item in items:
        item.add_marker(pytest.mark.xdist_group(group(item)))
    items.sort(key=lambda item: rank.get(group(item), len(rank)))  # stable: collection order otherwise


@pytest.fixture(scope="session")
def params_dir() -> Path:
    return PARAMS


@pytest.fixture(scope="session")
def e2_suite_run(tmp_path_factory) -> dict:
    """E2 shortened to ``ros_helpers.E2_SUITE_DURATION`` in-process and through the node suite, once
    per test run (one launch feeds test_nodes, test_viewer and test_analysis):
    :func:`ros_helpers.e2_sim_and_launch`'s dict. Read it; write nothing into its directories."""
    import ros_helpers as rh

    return rh.e2_sim_and_launch(tmp_path_factory.mktemp("e2_suite"))


@pytest.fixture(scope="session")
def freerun_stall(tmp_path_factory) -> dict:
    """One free-run E2 launch whose estimator is SIGSTOPped for 3 s of its clock, once per test run
    (test_applied_torque's free-run case and test_diagnostics' levels read it):
    :func:`faults_peer.estimator_stall_run`'s dict. Read it; write nothing into its directory."""
    import faults_peer as fp

    return fp.estimator_stall_run(tmp_path_factory.mktemp("freerun_stall") / "run", "freerun")


@pytest.fixture(autouse=True)
def _release_ros_domains():
    """Domain ids taken by a test (test/ros_helpers.py) are free again once it ended."""
    yield
    import sys

    helpers = sys.modules.get("ros_helpers")
    if helpers is not None:
        helpers.release_domains()


# ---------------------------------------------------------------------------- CPU cost per test
# SLIP_UKF_TEST_CPU=FILE: write each test's CPU seconds (this process + every child process it waited
# for, and their children: user + system) to FILE, most expensive first. CPU time, unlike wall time,
# hardly depends on how loaded the machine is: the measure of what a test costs (docs/test_suite.md).
_CPU_FILE = os.environ.get("SLIP_UKF_TEST_CPU", "")
_cpu_costs: dict[str, float] = {}


def _cpu_seconds() -> float:
    import resource

    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    if not _CPU_FILE:
        yield
        return
    before = _cpu_seconds()
    yield
    _cpu_costs[item.nodeid] = _cpu_seconds() - before


def pytest_sessionfinish(session, exitstatus):
    if _CPU_FILE and _cpu_costs:
        rows = sorted(_cpu_costs.items(), key=lambda kv: -kv[1])
        worker = os.environ.get("PYTEST_XDIST_WORKER", "")
        path = Path(f"{_CPU_FILE}.{worker}" if worker else _CPU_FILE)
        total = sum(_cpu_costs.values())
        path.write_text("".join(f"{s:8.2f} {nodeid}\n" for nodeid, s in rows) + f"{total:8.2f} total\n")
