"""requirements/install.py hands pip's configuration to uv (the set-up's installer)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "requirements" / "install.py"
spec = importlib.util.spec_from_file_location("install", SCRIPT)
install = importlib.util.module_from_spec(spec)
spec.loader.exec_module(install)


def test_pip_options_become_uv_options():
    config = {
        "extra-index-url": "file:///a/simple https://b/simple",
        "find-links": "/opt/wheels",
        "constraint": "/etc/c.txt",
        "no-index": "true",
        "cert": "/ignored.pem",
    }
    assert install.uv_options(config) == [
        "--index-strategy",
        "unsafe-best-match",
        "--extra-index-url",
        "file:///a/simple",
        "--extra-index-url",
        "https://b/simple",
        "--find-links",
        "/opt/wheels",
        "--constraint",
        "/etc/c.txt",
        "--no-index",
    ]


def test_the_strongest_pip_scope_wins(monkeypatch):
    listing = (
        "global.find-links='/global'\n:env:.find-links='/from-env'\nuser.find-links='/user'\n"
        "global.extra-index-url='file:///x/simple'\nnot a config line\n"
    )
    monkeypatch.setattr(subprocess, "run", lambda *a, **k: subprocess.CompletedProcess(a, 0, listing, ""))
    assert install.pip_config() == {"find-links": "/from-env", "extra-index-url": "file:///x/simple"}


def test_pip_config_of_this_interpreter_is_read():
    """The real ``pip config list`` of the running Python parses (whatever this machine sets)."""
    out = subprocess.run([sys.executable, "-m", "pip", "config", "list"], capture_output=True, text=True)
    assert out.returncode == 0
    config = install.pip_config()
    assert all(install.LINE.match(line.strip()) for line in out.stdout.splitlines() if "=" in line)
    assert set(config) <= {m["key"] for m in map(install.LINE.match, out.stdout.splitlines()) if m}
