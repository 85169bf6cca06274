"""The one ROS_DOMAIN_ID allocator: a shared pool configurable by SLIP_UKF_DOMAIN_RANGE,
exclusive across processes, never the user's own domain; a bad range stops the launcher with exit
2 and one line before anything starts."""

from __future__ import annotations

import subprocess
import sys

import pytest
import ros_helpers as rh

from slip_ukf_ros.app import domains


def test_range_specifications() -> None:
    assert domains.parse_range("1-101") == list(range(1, 102))
    assert domains.parse_range("5, 7,20-22,7") == [5, 7, 20, 21, 22]
    for bad in ("", "a-b", "10-5", "0-233", "-3"):
        with pytest.raises(domains.DomainError, match=domains.RANGE_ENV):
            domains.parse_range(bad)


def test_pool_leaves_out_the_users_domain() -> None:
    env = {domains.RANGE_ENV: "10-14", "ROS_DOMAIN_ID": "12"}
    assert domains.pool(env) == [10, 11, 13, 14]
    env[domains.USER_ENV] = "14"  # the user's, handed down by a sweep or the tests: it wins
    assert domains.pool(env) == [10, 11, 12, 13]
    assert domains.pool({}) == list(range(1, 102))


def test_a_held_domain_is_not_handed_out_again_by_another_process(tmp_path) -> None:
    """Three ids in the pool: this process holds two, a second process gets the third, then none."""
    env = {domains.RANGE_ENV: "40-42", "ROS_DOMAIN_ID": ""}
    held = [domains.acquire(env, tmp_path), domains.acquire(env, tmp_path)]
    code = (
        "import sys; from pathlib import Path; from slip_ukf_ros import domains\n"
        "env = {domains.RANGE_ENV: '40-42'}\n"
        "d, fh = domains.acquire(env, Path(sys.argv[1])); print(d)\n"
        "try:\n    domains.acquire(env, Path(sys.argv[1]))\nexcept domains.DomainError as e:\n    print(e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, check=True)
    first, second = out.stdout.splitlines()
    assert {int(first), *(d for d, _ in held)} == {40, 41, 42}
    assert "no free ROS_DOMAIN_ID" in second and "40-42" in second
    for _, fh in held:
        fh.close()
    assert domains.lock(40, tmp_path) is not None  # given back with the file


def test_launcher_with_a_bad_range_exits_2_with_one_line(tmp_path) -> None:
    env = rh.ros_env(SLIP_UKF_DOMAIN_RANGE="1-999")
    env.pop("ROS_DOMAIN_ID")  # the launcher picks its own from the (bad) range
    r = rh.run_command(
        [str(rh.VENV_BIN / "slip-ukf-launch"), str(rh.E2), "--out", str(tmp_path / "run"), "--set", "duration=0.1"],
        env,
        timeout=300,
    )
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "SLIP_UKF_DOMAIN_RANGE" in lines[0], r.stderr
    assert "Traceback" not in r.stderr
