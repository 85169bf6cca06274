"""A run you can watch: tqdm progress on stderr for slip-ukf-sim, slip-ukf-launch and
slip-ukf-reestimate when stderr is a terminal (a pseudo-terminal here), none with ``--quiet`` or
when stderr is a pipe; stdout keeps only the results."""

from __future__ import annotations

from pathlib import Path

import pytest
import ros_helpers as rh

DURATION = "duration=3.0"


def cmd(name: str) -> str:
    return str(rh.VENV_BIN / name)


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("progress")


def test_sim_progress_on_a_terminal_only(sim_dir, e2_suite_run):
    rc, out, err = rh.run_on_pty([cmd("slip-ukf-sim"), str(rh.E2), "--set", DURATION, "--out", "a"], sim_dir)
    assert rc == 0, out + err
    assert "slip-ukf-sim" in err and "300/300" in err and "100%" in err, err
    assert "\r" not in out and out.startswith("steps 300"), out
    rc, out, err = rh.run_on_pty([cmd("slip-ukf-sim"), str(rh.E2), "--set", DURATION, "--out", "b", "--quiet"], sim_dir)
    assert rc == 0 and err == "", err
    # stderr a pipe: the suite's shared E2 run (conftest.py) ran slip-ukf-sim so, without --quiet
    assert e2_suite_run["sim_stderr"] == "", e2_suite_run["sim_stderr"]


def test_reestimate_progress(sim_dir):
    if not (sim_dir / "a").exists():
        pytest.skip("needs test_sim_progress_on_a_terminal_only's run")
    rc, out, err = rh.run_on_pty([cmd("slip-ukf-reestimate"), str(sim_dir / "a"), str(rh.E2), "--out", "re"], sim_dir)
    assert rc == 0, out + err
    assert "slip-ukf-reestimate" in err and "301/301" in err and "filter-step" in err, err
    rc, out, err = rh.run_on_pty(
        [cmd("slip-ukf-reestimate"), str(sim_dir / "a"), str(rh.E2), "--out", "re2", "--quiet"], sim_dir
    )
    assert rc == 0 and err == "", err


def test_launch_progress_in_simulated_seconds(e2_suite_run):
    """The suite's shared node-suite run (conftest.py) ran slip-ukf-launch with its stderr a terminal."""
    out, err = e2_suite_run["stdout"], e2_suite_run["terminal"]
    seconds = f"{rh.E2_SUITE_DURATION:.1f}"
    assert "slip-ukf-launch" in err and f"{seconds}/{seconds} s simulated" in err, err
    assert "\r" not in out
