"""The one ROS_DOMAIN_ID allocator of slip_ukf_ros: ``slip-ukf-launch``, ``slip-ukf-sweep`` (through
the launches it starts) and the test suite all take their domain ids here.

- A domain is held with an exclusive ``flock`` on ``/tmp/slip_ukf_ros_domains/<id>.lock`` for as
  long as the returned file stays open (the lock goes with the process, even when it is killed),
  so two holders on one host never share a domain, whatever program they are.
- The pool is ``SLIP_UKF_DOMAIN_RANGE`` (``"LO-HI"``, inclusive, or a comma-separated list of such
  ranges and single ids; default ``1-101``, the ids whose DDS ports stay below Linux's ephemeral
  port range). The launcher and the tests share it: the locks keep them apart.
- A user's own domain is never handed out: the ``ROS_DOMAIN_ID`` of the environment (or
  ``SLIP_UKF_USER_DOMAIN``, which the sweep and the tests set for their children when they replace
  the user's ``ROS_DOMAIN_ID`` with one of the pool) is excluded from the pool.
- A run on an explicitly given ``ROS_DOMAIN_ID`` (:func:`for_run`) holds it like one of the pool
  (unless a process that started the run holds it and so handed it down), holds its run lock (one
  ``slip-ukf-launch`` per domain) and first looks for ROS 2 nodes already there during
  ``SLIP_UKF_DOMAIN_PROBE_S`` seconds of discovery (default 1).
"""

from __future__ import annotations

import fcntl
import os
import random
import time
from pathlib import Path
from typing import IO

LOCK_DIR = Path("/tmp/slip_ukf_ros_domains")
RANGE_ENV = "SLIP_UKF_DOMAIN_RANGE"
USER_ENV = "SLIP_UKF_USER_DOMAIN"
PROBE_ENV = "SLIP_UKF_DOMAIN_PROBE_S"  # s of discovery when looking for other nodes on a given domain
DEFAULT_PROBE_S = 1.0
DEFAULT_RANGE = "1-101"
MAX_DOMAIN = 232  # the largest ROS_DOMAIN_ID DDS accepts


class DomainError(ValueError):
    """A bad ``SLIP_UKF_DOMAIN_RANGE`` or no free id in it (the message is one line for the user)."""


class DomainBusyError(DomainError):
    """The domain is taken: by another run, or by ROS 2 nodes that are not ours (one line)."""


def parse_range(text: str) -> list[int]:
    """The ids of a range specification (``"1-101"``, ``"5,7,20-29"``), in order, without repeats."""
    ids: list[int] = []
    for part in (p.strip() for p in text.split(",")):
        lo, sep, hi = part.partition("-")
        try:
            first, last = int(lo), int(hi) if sep else int(lo)
        except ValueError:
            raise DomainError(f"{RANGE_ENV}={text!r}: expected ranges like '1-101' or '5,7,20-29'") from None
        if not 0 <= first <= last <= MAX_DOMAIN:
            raise DomainError(f"{RANGE_ENV}={text!r}: ids must satisfy 0 <= LO <= HI <= {MAX_DOMAIN}")
        ids += [d for d in range(first, last + 1) if d not in ids]
    return ids


def user_domain(env: dict[str, str] | None = None) -> int | None:
    """The domain the user chose (``SLIP_UKF_USER_DOMAIN``, else ``ROS_DOMAIN_ID``), if any."""
    env = os.environ if env is None else env
    for name in (USER_ENV, "ROS_DOMAIN_ID"):
        value = env.get(name, "").strip()
        if value.isdigit():
            return int(value)
    return None


def pool(env: dict[str, str] | None = None) -> list[int]:
    """The ids this host's slip_ukf_ros programs may take: the configured range minus the user's."""
    env = os.environ if env is None else env
    mine = user_domain(env)
    return [d for d in parse_range(env.get(RANGE_ENV) or DEFAULT_RANGE) if d != mine]


def lock(domain: int, lock_dir: Path = LOCK_DIR, kind: str = "") -> IO[str] | None:
    """Hold ``domain`` (the open lock file, with this pid written in it), or None if it is held.
    ``kind`` ``""`` is the pool's lock (who may use the id), ``".run"`` the one-run-per-domain lock."""
    lock_dir.mkdir(parents=True, exist_ok=True)
    fh = open(lock_dir / f"{domain}{kind}.lock", "a+")  # noqa: SIM115 - the caller holds it
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.close()
        return None
    fh.seek(0)
    fh.truncate()
    fh.write(f"{os.getpid()}\n")
    fh.flush()
    return fh


def acquire(env: dict[str, str] | None = None, lock_dir: Path = LOCK_DIR) -> tuple[int, IO[str]]:
    """A free id of :func:`pool`, picked at random, and its held lock file (close it to give it back)."""
    ids = pool(env)
    random.shuffle(ids)
    for domain in ids:
        fh = lock(domain, lock_dir)
        if fh is not None:
            return domain, fh
    spec = (os.environ if env is None else env).get(RANGE_ENV) or DEFAULT_RANGE
    raise DomainError(
        f"no free ROS_DOMAIN_ID in {RANGE_ENV}={spec} (locks in {lock_dir}); "
        f"widen the range or wait for other runs to end"
    )


def holder(domain: int, lock_dir: Path = LOCK_DIR, kind: str = "") -> int | None:
    """The pid written in ``domain``'s lock file (the holder, if it is held)."""
    try:
        text = (lock_dir / f"{domain}{kind}.lock").read_text().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def ancestors(pid: int | None = None) -> set[int]:
    """The parent of ``pid`` (default: this process), its parent, ... (from /proc)."""
    out: set[int] = set()
    pid = os.getppid() if pid is None else pid
    while pid > 1 and pid not in out:
        out.add(pid)
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            break
        pid = int(stat.rsplit(")", 1)[1].split()[1])
    return out


def claim(domain: int, lock_dir: Path = LOCK_DIR) -> list[IO[str]]:
    """Hold an explicitly chosen ``domain`` for one run, like one of the pool: its pool lock (unless
    a process that started this one holds it: a test or a script that handed its domain down), and
    its run lock, which one run per domain gets. The held files (close them to give the domain
    back); :class:`DomainError` naming the domain and the holder's pid otherwise."""
    held: list[IO[str]] = []
    fh = lock(domain, lock_dir)
    if fh is not None:
        held.append(fh)
    elif (pid := holder(domain, lock_dir)) not in ancestors():
        raise DomainBusyError(
            f"ROS_DOMAIN_ID={domain} is in use by another slip_ukf_ros process (pid {pid}); "
            f"unset ROS_DOMAIN_ID to get a free one"
        )
    run = lock(domain, lock_dir, kind=".run")
    if run is None:
        for h in held:
            h.close()
        raise DomainBusyError(
            f"ROS_DOMAIN_ID={domain} is in use by another slip-ukf-launch run "
            f"(pid {holder(domain, lock_dir, '.run')}); unset ROS_DOMAIN_ID to get a free one"
        )
    return [*held, run]


def nodes_in(domain: int, window: float = 1.0) -> list[str]:
    """The ROS 2 nodes already on ``domain`` (``/ns/name``), looked for during ``window`` seconds of
    discovery (it ends at the first one found). A participant that is slower to announce itself
    than ``window`` is not seen: the locks above, not this look, keep slip_ukf_ros runs apart."""
    import rclpy

    me = "slip_ukf_domain_probe"
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        node = rclpy.create_node(me, context=ctx, start_parameter_services=False, enable_rosout=False)
        end = time.monotonic() + window
        names: list[str] = []
        while not names and time.monotonic() < end:
            time.sleep(0.05)
            names = sorted(f"{ns.rstrip('/')}/{n}" for n, ns in node.get_node_names_and_namespaces() if n != me)
        node.destroy_node()
        return names
    finally:
        rclpy.try_shutdown(context=ctx)


def for_run(env: dict[str, str]) -> tuple[int, list[IO[str]]]:
    """The domain of one ``slip-ukf-launch`` run and the locks that hold it (close them at the end).

    Without ``ROS_DOMAIN_ID`` in ``env``: a free id of the pool. With it: that id, claimed like one
    of the pool (:func:`claim`) and looked at for ROS 2 nodes already there (:func:`nodes_in`, with
    ``env``'s discovery range). :class:`DomainBusyError` when it is taken, :class:`DomainError` for a
    bad value."""
    given = env.get("ROS_DOMAIN_ID", "").strip()
    if not given:
        domain, fh = acquire(env)
        run = lock(domain, kind=".run")
        if run is None:  # a run on an id handed down to it by the pool lock's holder
            fh.close()
            raise DomainBusyError(
                f"ROS_DOMAIN_ID={domain} is in use by another slip-ukf-launch run (pid {holder(domain, kind='.run')})"
            )
        return domain, [fh, run]
    if not given.isdigit() or int(given) > MAX_DOMAIN:
        raise DomainError(f"ROS_DOMAIN_ID={given!r}: expected an integer in 0-{MAX_DOMAIN}, or unset for a free one")
    domain = int(given)
    held = claim(domain)
    saved = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = env.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    try:
        window = float(env.get(PROBE_ENV) or DEFAULT_PROBE_S)
    except ValueError:
        raise DomainError(f"{PROBE_ENV}={env[PROBE_ENV]!r}: expected seconds") from None
    try:
        names = nodes_in(domain, window)
    finally:
        if saved is None:
            os.environ.pop("ROS_AUTOMATIC_DISCOVERY_RANGE")
        else:
            os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = saved
    if names:
        for h in held:
            h.close()
        shown = ", ".join(names[:5]) + (f" and {len(names) - 5} more" if len(names) > 5 else "")
        raise DomainBusyError(
            f"ROS_DOMAIN_ID={domain} already has ROS 2 nodes that are not this run's ({shown}); "
            f"unset ROS_DOMAIN_ID to get a free one"
        )
    return domain, held
