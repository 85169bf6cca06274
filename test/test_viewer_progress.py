"""A run you can watch: tqdm progress on stderr for slip-ukf-sim, slip-ukf-launch and
slip-ukf-reestimate when stderr is a terminal (a pseudo-terminal here), none with ``--quiet`` or
when stderr is a pipe; stdout keeps only the results."""

from __future__ import annotations

import fcntl
import os
import pty
import struct
import subprocess
import termios
import threading
from pathlib import Path

import pytest
import ros_helpers as rh

DURATION = "duration=3.0"


def run_on_pty(args: list[str], cwd: Path) -> tuple[int, str, str]:
    """(exit status, stdout, what the command wrote to its terminal stderr)."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))  # a 120-column terminal
    proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=slave,
                            env=rh.ros_env(), cwd=cwd)
    os.close(slave)
    chunks: list[bytes] = []

    def drain() -> None:
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # EIO: the terminal's last writer closed it
                return
            if not data:
                return
            chunks.append(data)

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    out, _ = proc.communicate(timeout=300)
    reader.join(30)
    os.close(master)
    return proc.returncode, out.decode(), b"".join(chunks).decode(errors="replace")


def cmd(name: str) -> str:
    return str(rh.VENV_BIN / name)


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("progress")


def test_sim_progress_on_a_terminal_only(sim_dir, e2_suite_run):
    rc, out, err = run_on_pty([cmd("slip-ukf-sim"), str(rh.E2), "--set", DURATION, "--out", "a"], sim_dir)
    assert rc == 0, out + err
    assert "slip-ukf-sim" in err and "300/300" in err and "100%" in err, err
    assert "\r" not in out and out.startswith("steps 300"), out
    rc, out, err = run_on_pty([cmd("slip-ukf-sim"), str(rh.E2), "--set", DURATION, "--out", "b", "--quiet"], sim_dir)
    assert rc == 0 and err == "", err
    # stderr a pipe: the session's shared E2 run (conftest.py) ran slip-ukf-sim so, without --quiet
    assert e2_suite_run["sim_stderr"] == "", e2_suite_run["sim_stderr"]


def test_reestimate_progress(sim_dir):
    if not (sim_dir / "a").exists():
        pytest.skip("needs test_sim_progress_on_a_terminal_only's run")
    rc, out, err = run_on_pty([cmd("slip-ukf-reestimate"), str(sim_dir / "a"), str(rh.E2), "--out", "re"], sim_dir)
    assert rc == 0, out + err
    assert "slip-ukf-reestimate" in err and "301/301" in err and "filter-step" in err, err
    rc, out, err = run_on_pty([cmd("slip-ukf-reestimate"), str(sim_dir / "a"), str(rh.E2), "--out", "re2",
                               "--quiet"], sim_dir)
    assert rc == 0 and err == "", err


def test_launch_progress_in_simulated_seconds(tmp_path):
    rc, out, err = run_on_pty([cmd("slip-ukf-launch"), str(rh.E2), "--set", DURATION, "--out", "run"], tmp_path)
    assert rc == 0, out + err
    assert "slip-ukf-launch" in err and "3.0/3.0 s simulated" in err, err
    assert "\r" not in out
