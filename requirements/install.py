"""Install requirements into the running Python's environment: with uv when it can be had, else pip.

``make setup`` runs it with the venv's Python::

    .venv/bin/python requirements/install.py -r requirements/ros.txt -r requirements/dev.txt -e .

uv installs the same packages as pip (``--index-strategy unsafe-best-match``: the best version
across every index, as pip chooses) in parallel: the project's ~190 packages (1.5 GB unpacked)
took 21 s here against 94 s for pip (docs/performance.md §5). uv does not read pip's
configuration, so the indexes, find-links, constraints and trusted hosts pip would use (``pip
config list``: files and ``PIP_*`` variables) are passed to it. When uv cannot be installed or
fails, pip installs everything as before (one line on stderr says why). ``SLIP_UKF_INSTALLER=pip``
skips uv.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys

#: pip option → uv option (both take the value; several values are separated by spaces)
OPTIONS = {
    "index-url": "--index-url",
    "extra-index-url": "--extra-index-url",
    "find-links": "--find-links",
    "constraint": "--constraint",
    "trusted-host": "--allow-insecure-host",
}
#: pip's configuration scopes, weakest first (a later scope overrides an earlier one)
SCOPES = ("global", "user", "site", ":env:")
LINE = re.compile(r"^(?P<scope>[^.]*)\.(?P<key>[\w-]+)='(?P<value>.*)'$")


def pip(*args: str) -> list[str]:
    return [sys.executable, "-m", "pip", *args]


def pip_config() -> dict[str, str]:
    """pip's effective options (key → value) as ``pip config list`` prints them."""
    out = subprocess.run(pip("config", "list"), capture_output=True, text=True, check=False).stdout
    found: dict[str, tuple[int, str]] = {}
    for line in out.splitlines():
        m = LINE.match(line.strip())
        if m is None:
            continue
        rank = SCOPES.index(m["scope"]) if m["scope"] in SCOPES else 0
        if m["key"] not in found or rank >= found[m["key"]][0]:
            found[m["key"]] = (rank, m["value"])
    return {key: value for key, (_, value) in found.items()}


def uv_options(config: dict[str, str]) -> list[str]:
    """The uv arguments that make it use pip's indexes and constraints."""
    args = ["--index-strategy", "unsafe-best-match"]
    for key, option in OPTIONS.items():
        for value in shlex.split(config.get(key, "")):
            args += [option, value]
    if config.get("no-index", "").lower() in ("1", "true", "yes", "on"):
        args.append("--no-index")
    return args


def with_uv(requirements: list[str]) -> bool:
    """True when uv installed every requirement."""
    if subprocess.run(pip("install", "-q", "uv"), check=False).returncode != 0:
        print("install.py: uv could not be installed: installing with pip", file=sys.stderr)
        return False
    # --compile-bytecode: as pip does (uv does not by default); without the .pyc files every process
    # compiled numba's, numpy's and rclpy's sources again at import (PYTHONDONTWRITEBYTECODE=1 here)
    command = [sys.executable, "-m", "uv", "pip", "install", "-q", "--compile-bytecode", "--python", sys.executable]
    if subprocess.run(command + uv_options(pip_config()) + requirements, check=False).returncode != 0:
        print("install.py: uv failed (its message above): installing with pip", file=sys.stderr)
        return False
    return True


def main(requirements: list[str]) -> int:
    if os.environ.get("SLIP_UKF_INSTALLER", "uv") != "pip" and with_uv(requirements):
        return 0
    subprocess.run(pip("install", "-q", "--upgrade", "pip"), check=False)  # an old venv pip may lack features
    return subprocess.run(pip("install", "-q", *requirements), check=False).returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
