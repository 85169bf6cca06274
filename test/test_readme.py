"""The README's quick start works as written, from a fresh clone.

- default suite: the quick-start block holds only make targets, ``source .venv/bin/activate`` and
  the package's console scripts; every file the README (and docs/) names or links is tracked by
  git; nothing points outside the repository; runs are made before they are compared.
- ``make test-slow``: ``git clone`` of this repository's HEAD, then every line of the block in
  order in one bash shell, with 3 s runs instead of 30 s. The one liberty: ``make demo``'s set-up
  (a new .venv from PyPI, minutes and a network) is replaced by this checkout's ready .venv
  (``.venv`` a symlink to it, ``make -o .venv/.installed``), with the clone first on PYTHONPATH so
  the clone's own package, parameter files and URDF are the ones that run.
"""

from __future__ import annotations

import re
import shlex
import subprocess
from pathlib import Path

import pytest
import ros_helpers as rh

ROOT = rh.ROOT
README = ROOT / "README.md"
SHORT = "duration=3"


def quick_start() -> list[str]:
    """The command lines of the README's quick-start block (comments stripped)."""
    text = README.read_text()
    section = text[text.index("## Quick start") :]
    block = re.search(r"```bash\n(.*?)```", section, re.S)
    assert block, "no ```bash block in the quick start"
    lines = [ln.split("  #", 1)[0].strip() for ln in block.group(1).splitlines()]
    return [ln for ln in lines if ln and not ln.startswith("#")]


def console_scripts() -> set[str]:
    setup = (ROOT / "setup.py").read_text()
    return set(re.findall(r'"(slip-ukf-[a-z]+)":', setup))


def tracked() -> set[str]:
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return set(out.split())


def test_quick_start_uses_only_what_the_repository_provides():
    lines = quick_start()
    assert lines[0] == "make demo" and lines[1] == "source .venv/bin/activate"
    scripts, files = console_scripts(), tracked()
    made: set[str] = set()
    for line in lines[2:]:
        words = shlex.split(line)
        assert words[0] in scripts, f"{words[0]}: not a console script of setup.py"
        for w in words[1:]:
            if w.startswith(("params/", "docs/", "urdf/")):
                assert w in files, f"{line}: {w} is not in the repository"
        # a run is made (--out) before anything reads it (--out and --plots name outputs)
        outputs = {words[i + 1] for i, w in enumerate(words[:-1]) if w in ("--out", "--plots")}
        for w in words[1:]:
            if w.startswith("runs/") and w not in outputs:
                assert any(w == m or w.startswith(m + "/") for m in made), f"{line}: {w} is read before it is made"
        made |= {w for w in outputs if "--out" in words and w == words[words.index("--out") + 1]}
    assert {"runs/e1", "runs/e2"} <= made


def test_readme_and_docs_point_only_inside_the_repository():
    files = tracked()
    for doc in [README, *sorted((ROOT / "docs").glob("*.md"))]:
        text = doc.read_text()
        assert "../shared" not in text and "/work/" not in text and "SPEC" not in text, doc.name
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text):
            if target.startswith(("http://", "https://")):
                continue
            path = (doc.parent / target).resolve().relative_to(ROOT)
            assert str(path) in files, f"{doc.name}: link to {target}, not in the repository"


@pytest.fixture(scope="module")
def clone(tmp_path_factory) -> Path:
    dst = tmp_path_factory.mktemp("fresh") / "slip_ukf_ros"
    subprocess.run(["git", "clone", "--quiet", str(ROOT), str(dst)], check=True, timeout=120)
    (dst / ".venv").symlink_to(ROOT / ".venv")
    return dst


@pytest.mark.slow
def test_quick_start_runs_in_a_fresh_clone(clone):
    script = ["set -euo pipefail", f"export PYTHONPATH={shlex.quote(str(clone))}"]
    for line in quick_start():
        line = line.replace("duration=30", SHORT)
        if line == "make demo":
            line = "make -o .venv/.installed demo"  # the .venv is ready (see the module docstring)
        script += [f"echo '+ {line}'", line]
    script.append('python -c "import slip_ukf_ros; print(slip_ukf_ros.__file__)"')
    run = subprocess.run(
        ["bash", "-c", "\n".join(script)], cwd=clone, env=rh.ros_env(), capture_output=True, text=True, timeout=1800
    )
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-4000:]
    assert run.stdout.strip().splitlines()[-1].startswith(str(clone))  # the clone's package ran
    runs = clone / "runs"
    assert list(runs.glob("demo-*/0_launch/metrics.json")) and list(runs.glob("demo-*/0_launch/plots/*.png"))
    assert list(runs.glob("demo-*/demo.png"))  # the side-by-side figure of the three runs
    for d in ("e1", "e2", "e2_suite", "e2_alpha05"):
        assert (runs / d / "metrics.json").is_file(), d
    assert (runs / "e2_suite" / "bag" / "metadata.yaml").is_file()
    assert list((runs / "compare").iterdir()) and list((runs / "e2_suite" / "plots").glob("*.png"))
