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
"""

from __future__ import annotations

import fcntl
import os
import random
from pathlib import Path
from typing import IO

LOCK_DIR = Path("/tmp/slip_ukf_ros_domains")
RANGE_ENV = "SLIP_UKF_DOMAIN_RANGE"
USER_ENV = "SLIP_UKF_USER_DOMAIN"
DEFAULT_RANGE = "1-101"
MAX_DOMAIN = 232  # the largest ROS_DOMAIN_ID DDS accepts


class DomainError(ValueError):
    """A bad ``SLIP_UKF_DOMAIN_RANGE`` or no free id in it (the message is one line for the user)."""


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


def lock(domain: int, lock_dir: Path = LOCK_DIR) -> IO[str] | None:
    """Hold ``domain`` (the open lock file, with this pid written in it), or None if it is held."""
    lock_dir.mkdir(parents=True, exist_ok=True)
    fh = open(lock_dir / f"{domain}.lock", "a+")  # noqa: SIM115 - the caller holds it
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
    raise DomainError(f"no free ROS_DOMAIN_ID in {RANGE_ENV}={spec} (locks in {lock_dir}); "
                      f"widen the range or wait for other runs to end")
