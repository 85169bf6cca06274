"""Launcher and recorder faults: SIGINT, SIGTERM and a crashed child leave a readable bag with
every message published until then; an unwritable or full output directory fails at start with
one clear line; ``--out`` never overwrites an earlier run unless ``--overwrite``.

Real ``slip-ukf-launch`` runs (E2, ODE plant), real processes and DDS.
"""

from __future__ import annotations

import contextlib
import json
import signal
import subprocess
from pathlib import Path

import faults_peer as fp
import numpy as np
import pytest
import ros_helpers as rh

from slip_ukf_ros.nodes.common import START_LINE
from slip_ukf_ros.wire import msgs


def _start(out: Path, *sets: str) -> subprocess.Popen:
    return rh.start_launch(rh.E2, out, *sets, env=fp.env())


def _bag_counts(bag: Path) -> dict[str, int]:
    from rosbags.highlevel import AnyReader

    counts: dict[str, int] = {}
    with AnyReader([bag]) as reader:
        for conn, _t, _raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    return counts


def _finish(proc: subprocess.Popen, timeout: float = 600) -> tuple[str, str]:
    try:
        return proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()


def _one_error_line(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    return lines[0]


@pytest.mark.parametrize(
    "sig", [signal.SIGINT, pytest.param(signal.SIGTERM, marks=pytest.mark.slow)], ids=["SIGINT", "SIGTERM"]
)  # SIGTERM: the same path, in make test-slow (suite budget)
def test_signal_leaves_a_complete_readable_bag(tmp_path, sig):
    out = tmp_path / "run"
    proc = _start(out, rh.UNTIL_STOPPED)
    assert rh.wait_for_text(out / "logs" / "plant.log", START_LINE, 600, proc), "the run did not start"
    fp.wait_for_sim_time(fp.domain(), 1.5, proc)  # 150 steps published, however long that took
    proc.send_signal(sig)
    stdout, stderr = _finish(proc)
    assert proc.returncode == 130, (stdout, stderr)
    assert f"interrupted ({sig.name})" in stderr and "every published message recorded" in stderr, stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "interrupted" and m["messages_complete"], m["messages"]
    assert m["nodes_final"] == sorted(rh.NODES)
    assert m["recorded_steps"] >= 150  # stopped after /clock t = 1.5 s (step 150) was published
    counts = _bag_counts(out / "bag")  # rosbags' AnyReader: the bag was closed properly
    assert counts == {t: v["recorded"] for t, v in m["messages"].items() if v["recorded"]}
    for topic, v in m["messages"].items():
        assert v["published"] == v["recorded"], topic
    reasons = {n: f["reason"] for n, f in m["faults"].items() if "reason" in f}
    assert all(r == "interrupted (SIGINT)" for r in reasons.values()), reasons  # the launcher stops them with SIGINT


def test_plant_blow_up_stops_the_run_with_an_error_and_a_complete_bag(tmp_path):
    """Wheel-speed gains of 400/s at 100 Hz make the loop unstable: the ODE state overflows."""
    out = tmp_path / "run"
    proc = _start(
        out,
        "duration=30",
        "controller.k4=400",
        "controller.k5=400",
        "controller.torque_limit=1e308",
        "plant.effort_limit=1e308",
    )
    stdout, stderr = _finish(proc)
    assert proc.returncode == 1, (stdout, stderr)
    assert "node 'plant' died (exit status 1): physics blow-up at t = " in stderr, stderr
    assert "every published message recorded" in stderr, stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "failed" and m["messages_complete"] and m["nodes_final"] == sorted(rh.NODES)
    assert m["faults"]["plant"]["reason"].startswith("error: physics blow-up")
    from slip_ukf_ros.bag.reader import read_series

    series = read_series(out / "bag").series
    assert np.all(np.isfinite(series["/ground_truth/odom"]["pose"]))  # the blow-up was never published
    assert np.all(np.isfinite(series["/odom"]["pose"]))


def test_killed_child_leaves_a_readable_bag_with_everything_the_others_published(tmp_path):
    """A node killed mid-run ends the run naming it, no node of the run is
    left, and the bag (closed by the recorder) has what the others published."""
    out = tmp_path / "run"
    proc = _start(out, rh.UNTIL_STOPPED)
    stdout, stderr = rh.kill_node_mid_run(proc, out, "controller", fp.domain(), 1.5)
    assert proc.returncode == 1 and "node 'controller' died (killed by SIGKILL)" in stderr, stderr
    assert not any(rh.node_pids(name, str(out)) for name in rh.NODES)  # the launcher stopped the others
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "failed" and m["nodes_final"] == ["estimator", "plant", "recorder", "trajectory"]
    for topic, v in m["messages"].items():
        if v["published"] is not None and topic not in ("/diagnostics", msgs.RUN_CONTROL):  # nodes with a final status
            assert v["published"] == v["recorded"], topic
    counts = _bag_counts(out / "bag")
    # the controller left no count; the plant stepped on every torque pair it got: the bag has them
    steps = m["messages"]["/odom"]["recorded"]
    assert counts[msgs.TORQUE_TOPICS[0]] >= steps - 1 and counts[msgs.TORQUE_TOPICS[1]] >= steps - 1


@pytest.mark.slow  # two launches (suite budget); make test-slow
def test_out_is_never_overwritten_without_overwrite(tmp_path):
    out = tmp_path / "run"
    first = fp.launch(rh.E2, out, "duration=0.2")
    assert first.returncode == 0, first.stderr
    before = (out / "metrics.json").read_bytes()
    again = fp.launch(rh.E2, out, "duration=0.2", timeout=300)
    assert again.returncode == 2
    line = _one_error_line(again.stderr)
    assert "directory exists and is not empty" in line and "--overwrite" in line
    assert (out / "metrics.json").read_bytes() == before  # untouched
    cmd = [str(rh.VENV_BIN / "slip-ukf-launch"), str(rh.E2), "--out", str(out), "--set", "duration=0.3", "--overwrite"]
    third = rh.run_command(cmd, rh.launcher_env(fp.env()))
    assert third.returncode == 0, third.stderr
    assert json.loads((out / "metrics.json").read_text())["steps"] == 30


def test_output_that_is_a_file_or_cannot_be_created_fails_at_start(tmp_path):
    afile = tmp_path / "file"
    afile.write_text("x")
    for out, text in (
        (afile, "exists and is not a directory"),
        (afile / "sub", "cannot create directory"),
        (Path("/proc/slip_ukf_ros_test"), "cannot create directory"),
    ):
        r = fp.launch(rh.E2, out, "duration=0.2", timeout=300)
        assert r.returncode == 2, r.stderr
        line = _one_error_line(r.stderr)
        assert str(out) in line and text in line, line


@contextlib.contextmanager
def _tmpfs(path: Path, options: str):
    path.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.strip()})")
    try:
        yield path
    finally:
        subprocess.run(["umount", str(path)], capture_output=True)


def test_read_only_or_full_file_system_fails_at_start(tmp_path):
    with _tmpfs(tmp_path / "ro", "ro,size=1m") as ro:
        r = fp.launch(rh.E2, ro / "run", "duration=0.2", timeout=300)
        assert r.returncode == 2
        line = _one_error_line(r.stderr)
        assert "cannot create directory (Read-only file system)" in line, line
    with _tmpfs(tmp_path / "small", "size=2m") as small:
        r = fp.launch(rh.E2, small / "run", timeout=300)  # 100 s: about 30 MiB of bag
        assert r.returncode == 2
        line = _one_error_line(r.stderr)
        assert "not enough free space" in line and "MiB free" in line, line
        assert not (small / "run" / "logs").exists()
        (small / "run").rmdir()
        (small / "fill").write_bytes(b"\0" * (2 * 2**20 - 64 * 1024))  # nearly full: even the probe fails
        r = fp.launch(rh.E2, small / "run2", "duration=0.2", timeout=300)
        assert r.returncode == 2
        line = _one_error_line(r.stderr)
        assert "No space left on device" in line or "not enough free space" in line, line


def test_recorder_node_with_unwritable_output_exits_2_with_one_line(tmp_path):
    afile = tmp_path / "file"
    afile.write_text("x")
    cmd = [
        str(rh.VENV_BIN / "python"),
        "-m",
        "slip_ukf_ros.nodes.recorder",
        "--ros-args",
        "-p",
        f"out:={afile / 'bag'}",
    ]
    r = rh.run_command(cmd, fp.env(), timeout=300)
    assert r.returncode == 2
    line = _one_error_line(r.stderr)
    assert line.startswith("recorder: error: recorder.out: cannot write") and str(afile) in line, line


def test_room_check_names_what_is_free_and_needed(tmp_path, monkeypatch):
    """The free-space check on its own (the tmpfs test above needs mount permission)."""
    from collections import namedtuple

    from slip_ukf_ros.app import launch
    from slip_ukf_ros.base.cli import UserError

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(launch.shutil, "disk_usage", lambda _p: usage(10 * 2**20, 9 * 2**20, 2**20))
    with pytest.raises(
        UserError,
        match=r"not enough free space: 1\.0 MiB free, the run needs about 37\.5 MiB "
        r"\(10000 steps\)",
    ):
        launch.check_room(tmp_path, 10000)
    monkeypatch.setattr(launch.shutil, "disk_usage", lambda _p: usage(10 * 2**30, 0, 10 * 2**30))
    assert launch.check_room(tmp_path, 10000) < 40 * 2**20


def test_disk_full_while_recording_stops_the_recorder_with_an_error_and_a_readable_bag(tmp_path):
    """The recorder alone on a 300 kB file system, fed a 5 s run at full speed by slip-ukf-replay."""
    from faults_peer import start_node

    from slip_ukf_ros.bag.reader import read_series

    run = fp.sim(rh.E2, tmp_path / "sim", "duration=5")
    assert run.returncode == 0, run.stderr
    with _tmpfs(tmp_path / "tiny", "size=300k") as tiny:
        log = tmp_path / "recorder.log"
        proc = start_node("recorder", fp.domain(), log, "-p", f"out:={tiny / 'bag'}")
        try:
            replay = rh.run_command(
                [
                    str(rh.VENV_BIN / "slip-ukf-replay"),
                    str(tmp_path / "sim"),
                    "--rate",
                    "max",
                    "--wait-subscribers",
                    "1",
                ],
                fp.env(),
                timeout=600,
            )
            assert replay.returncode == 0, replay.stderr
            rc = proc.wait(timeout=300)
        finally:
            if proc.poll() is None:
                proc.kill()
        text = log.read_text()
        assert rc == 1, text
        assert f"cannot write {tiny / 'bag'}: No space left on device; recording stopped" in text
        assert "Traceback" not in text
        with pytest.warns(UserWarning, match="truncated recording"):
            series = read_series(tiny / "bag").series  # readable up to its last complete chunk
        assert len(series["/clock"]["t"]) > 10
