"""The launcher refuses to share a ROS domain. An explicit ROS_DOMAIN_ID is held like one
of the pool (one run per domain), checked for ROS 2 nodes that are not the run's before anything
starts (exit 1, one line naming the domain, nothing written), and a run whose bag holds more
messages than it published fails. Real launches, real DDS."""

from __future__ import annotations

import json
import subprocess
import sys

import faults_peer as fp
import ros_helpers as rh
from faults_peer import Peer

from slip_ukf_ros.app.launch import shared_topics


def _launch(out, env) -> subprocess.Popen:
    cmd = [
        str(rh.VENV_BIN / "slip-ukf-launch"),
        str(rh.E2),
        "--out",
        str(out),
        *rh.set_args("duration=1.0", *rh.NO_ACCIDENTAL_TIMEOUTS),
    ]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _error_line(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


def test_two_launches_on_one_explicit_domain_one_refused_no_bag_mixed(tmp_path):
    domain = fp.domain()  # held by this test, handed down to both launches
    env = rh.ros_env(domain)
    procs = [_launch(tmp_path / name, env) for name in ("a", "b")]
    results = [(p, *p.communicate(timeout=600)) for p in procs]
    refused = [(p, err) for p, _out, err in results if p.returncode != 0]
    assert refused, [r[2] for r in results]
    for p, err in refused:
        assert p.returncode == 1, err
        line = _error_line(err)
        assert f"ROS_DOMAIN_ID={domain}" in line, line
    for name, (p, _out, _err) in zip(("a", "b"), results, strict=True):
        if p.returncode == 0:  # the run that got the domain: every topic exactly as published
            m = json.loads((tmp_path / name / "metrics.json").read_text())
            assert m["messages_complete"] and not shared_topics(m), m["messages"]
        else:
            assert not (tmp_path / name).exists()  # refused before anything was written


def test_explicit_domain_with_foreign_nodes_is_refused(tmp_path):
    """The launcher looks until it finds a node (up to 300 s here: discovery on a loaded machine
    takes what it takes; it stops at the first one found)."""
    domain = fp.domain()
    peer = Peer(domain, "somebody_elses_node")
    try:
        r = rh.run_command(
            [str(rh.VENV_BIN / "slip-ukf-launch"), str(rh.E2), "--out", str(tmp_path / "run"), "--set", "duration=0.5"],
            rh.ros_env(domain, SLIP_UKF_DOMAIN_PROBE_S="300"),
            timeout=600,
        )
    finally:
        peer.close()
    assert r.returncode == 1, r.stdout + r.stderr
    line = _error_line(r.stderr)
    assert f"ROS_DOMAIN_ID={domain}" in line and "/somebody_elses_node" in line, line
    assert not (tmp_path / "run").exists()


def test_explicit_domain_held_by_another_process_is_refused(tmp_path):
    """A process that is not an ancestor of the launch holds the domain's lock (another run)."""
    domain = fp.domain()
    rh.release_domains()  # give it to the holder below
    code = (
        "import sys, time; from slip_ukf_ros import domains\n"
        "fh = domains.lock(int(sys.argv[1])); print('held' if fh else 'busy', flush=True); time.sleep(600)\n"
    )
    holder = subprocess.Popen([sys.executable, "-c", code, str(domain)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        r = rh.run_command(
            [str(rh.VENV_BIN / "slip-ukf-launch"), str(rh.E2), "--out", str(tmp_path / "run"), "--set", "duration=0.5"],
            rh.ros_env(domain),
            timeout=600,
        )
    finally:
        holder.kill()
        holder.wait()
    assert r.returncode == 1, r.stdout + r.stderr
    line = _error_line(r.stderr)
    assert f"ROS_DOMAIN_ID={domain}" in line and f"pid {holder.pid}" in line, line
    assert not (tmp_path / "run").exists()


def test_more_recorded_than_published_is_a_shared_domain() -> None:
    m = {
        "messages": {
            "/odom": {"published": 1001, "recorded": 2002},
            "/clock": {"published": 5, "recorded": 5},
            "/x": {"published": None, "recorded": 3},
        }
    }
    assert shared_topics(m) == ["/odom (2002 recorded, 1001 published)"]
