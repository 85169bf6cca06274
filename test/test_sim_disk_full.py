"""``slip-ukf-sim`` on a full disk names the file and leaves what was written readable.

A full disk is made with the file size limit of the child process (``RLIMIT_FSIZE`` = 250 kB: no
root, no loop device needed; Python ignores SIGXFSZ, so the write fails with EFBIG exactly where a
full disk fails with ENOSPC, and both take the same path). Real ``slip-ukf-sim`` (E2, ODE plant).
"""

from __future__ import annotations

import json
import resource
import subprocess
import warnings

import numpy as np
import ros_helpers as rh

from slip_ukf_ros.bag import reader as rd
from slip_ukf_ros.wire import msgs

LIMIT = 250_000  # bytes a file of the run may have: ~250 of the 500 steps


def _limited() -> None:
    resource.setrlimit(resource.RLIMIT_FSIZE, (LIMIT, LIMIT))


def test_full_disk_names_the_file_and_keeps_the_steps_written(tmp_path):
    out = tmp_path / "run"
    cmd = [str(rh.VENV_BIN / "slip-ukf-sim"), str(rh.E2), "--out", str(out), "--set", "duration=5", "--quiet"]
    r = subprocess.run(cmd, env=rh.ros_env(), capture_output=True, text=True, timeout=600, preexec_fn=_limited)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[0].startswith(f"slip-ukf-sim: error: {out / 'run.mcap'}: File too large after {LIMIT} bytes")
    assert f"slip-ukf-analyze {out} --repair" in lines[0]
    assert "incomplete" in json.loads((out / "metrics.json").read_text())["run_mcap"]

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", rd.TruncatedBagWarning)
        before = rd.read_series(out / "run.mcap")
    assert before.truncated and any(issubclass(w.category, rd.TruncatedBagWarning) for w in caught)
    steps = before.counts["/odom"]
    assert steps >= 100
    stamps = msgs.to_ns(0.01) * np.arange(steps)
    assert (before.series["/odom"]["stamp_ns"] == stamps).all()  # the first steps, none lost between

    fix = rh.run_command([str(rh.VENV_BIN / "slip-ukf-analyze"), str(out), "--repair", "--json"], rh.ros_env())
    assert fix.returncode == 0, fix.stderr
    from mcap.reader import make_reader

    with open(out / "run.mcap", "rb") as fh:  # the independent reader, after the documented repair
        odom = sum(1 for _s, ch, _m in make_reader(fh).iter_messages() if ch.topic == "/odom")
    assert odom == steps
