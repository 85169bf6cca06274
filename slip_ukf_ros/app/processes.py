"""Child processes and their DDS settings: what the launcher, the sweep and the replay share.

- :class:`Child`: one node process with its log file; :func:`stop_processes` the one escalation
  SIGINT → SIGTERM → SIGKILL (each after a grace period, seconds) for any process-like object.
- :func:`heartbeat_profile` / :func:`install_heartbeat_profile`: the Fast DDS writer profile with a
  short heartbeat period. Reliable readers acknowledge on heartbeats (Fast DDS default: every 3 s),
  so a writer's final ``wait_for_all_acked`` returns within one period instead of seconds. A
  profile file of the user's own (``FASTRTPS_DEFAULT_PROFILES_FILE`` / ``FASTDDS_...``) is never
  replaced.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
from collections.abc import Iterable, MutableMapping
from pathlib import Path
from typing import IO, Any

from slip_ukf_ros.app import domains
from slip_ukf_ros.base.cli import UserError

PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def heartbeat_profile(period_s: float, name: str = "slip_ukf_ros_writer") -> str:
    """Fast DDS XML profile making every data writer of the process send a heartbeat each ``period_s`` (s)."""
    return f"""<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="{name}" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>{int(round(period_s * 1e9))}</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
"""


def has_user_profile(env: MutableMapping[str, str]) -> bool:
    """True when ``env`` already names a Fast DDS profile file."""
    return any(env.get(v) for v in PROFILE_VARIABLES)


def install_heartbeat_profile(
    env: MutableMapping[str, str], path: Path, period_s: float, name: str = "slip_ukf_ros_writer"
) -> bool:
    """Write :func:`heartbeat_profile` to ``path`` and point ``env`` at it, unless ``env`` has a
    profile of the user's; True when installed."""
    if has_user_profile(env):
        return False
    path.write_text(heartbeat_profile(period_s, name))
    for var in PROFILE_VARIABLES:
        env[var] = str(path)
    return True


#: Fast DDS writer profile of the node suite: heartbeats every 50 ms instead of 3 s, so a node's
#: final ``wait_for_all_acked`` returns in milliseconds instead of seconds
FASTDDS_PROFILE = heartbeat_profile(0.05)


def acquire_domain_id(lock_dir: Path = domains.LOCK_DIR) -> tuple[int, IO[str]]:
    """A ROS_DOMAIN_ID of the shared pool (:mod:`slip_ukf_ros.app.domains`) and its held lock file."""
    try:
        return domains.acquire(lock_dir=lock_dir)
    except domains.DomainError as exc:
        raise UserError(str(exc)) from None


def node_environment(
    base: dict[str, str] | None = None, fastdds_profile: Path | None = None, domain: int | None = None
) -> tuple[dict[str, str], IO[str] | None]:
    """Environment for the children: LOCALHOST discovery and ``domain`` (else the given id, else a
    free one: its lock is returned); the Fast DDS profile (:data:`FASTDDS_PROFILE`) unless the user
    has one."""
    env = dict(os.environ if base is None else base)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["PYTHONUNBUFFERED"] = "1"
    if domain is not None:
        env["ROS_DOMAIN_ID"] = str(domain)
    if fastdds_profile is not None:
        install_heartbeat_profile(env, fastdds_profile, 0.05)
    lock = None
    if not env.get("ROS_DOMAIN_ID"):
        domain, lock = acquire_domain_id()
        env["ROS_DOMAIN_ID"] = str(domain)
    return env, lock


def stop_processes(procs: Iterable[Any], grace: float, tick: float = 0.02) -> None:
    """SIGINT, then SIGTERM, then SIGKILL to the processes still running, each after ``grace`` s.

    ``procs``: objects with ``poll()`` (None while running) and ``send_signal(sig)``
    (:class:`subprocess.Popen`, :class:`Child`)."""
    procs = list(procs)
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        alive = [p for p in procs if p.poll() is None]
        if not alive:
            return
        for p in alive:
            with contextlib.suppress(ProcessLookupError):
                p.send_signal(sig)
        deadline = time.monotonic() + grace
        while time.monotonic() < deadline and any(p.poll() is None for p in alive):
            time.sleep(tick)


class Child:
    """One child process in its own session, stdout and stderr to ``log_path``."""

    def __init__(self, name: str, cmd: list[str], env: dict[str, str], log_path: Path):
        self.name = name
        self.log_path = log_path
        self._log = log_path.open("wb")
        self.proc = subprocess.Popen(
            cmd,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=env,
            start_new_session=True,
        )
        self.exited_at: float | None = None

    @property
    def returncode(self) -> int | None:
        rc = self.proc.poll()
        if rc is not None and self.exited_at is None:
            self.exited_at = time.monotonic()
        return rc

    def poll(self) -> int | None:
        return self.returncode

    def signal(self, sig: int) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.proc.send_signal(sig)

    send_signal = signal

    def log_text(self) -> str:
        self._log.flush()
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def close(self) -> None:
        self._log.close()


def log_error_line(text: str) -> str | None:
    """The last error a node logged (rclpy ``[ERROR]`` line or ``NAME: error:``), without prefixes."""
    lines = text.splitlines()
    for line in reversed(lines):
        if "[ERROR]" in line:
            return line.split("]: ", 1)[-1].strip()
    for line in reversed(lines):
        if ": error: " in line and not line.startswith("["):
            return line.split(": error: ", 1)[-1].strip()
    return None


def describe_exit(rc: int) -> str:
    """``exit status N`` or ``killed by SIGNAME`` of a return code."""
    if rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    return f"exit status {rc}"


def stop_children(children: list[Child], grace: float) -> None:
    """SIGINT → SIGTERM → SIGKILL; the recorder last, so it records what the others sent."""
    stop_processes([c for c in children if c.name != "recorder"], grace)
    stop_processes([c for c in children if c.name == "recorder"], grace)
    for c in children:
        with contextlib.suppress(subprocess.TimeoutExpired):
            c.proc.wait(timeout=grace)
