"""Issue 8, user mistakes: a malformed parameter file, URDF or bag, an unknown or out-of-range
parameter give exit status 2 and one line naming the file (or parameter) and the problem, for
every console command and for the nodes themselves; no traceback unless ``--debug``.
"""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import faults_peer as fp
import pytest
import ros_helpers as rh

E2 = str(rh.E2)


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("inputs")
    f = {
        "yaml": d / "unclosed.yaml", "binary": d / "binary.yaml", "dir": d / "adir.yaml", "list": d / "list.yaml",
        "urdf": d / "broken.urdf", "nourdf": d / "missing.urdf", "mcap": d / "garbage.mcap",
        "magic": d / "magic.mcap", "trunc": d / "cut.mcap", "bagdir": d / "badbag",
    }
    f["yaml"].write_text("plant:\n  ros__parameters:\n    backend: [ode\n")
    f["binary"].write_bytes(b"\xff\xfe\x00\x01garbage")
    f["dir"].mkdir()
    f["list"].write_text("- a\n- b\n")
    f["urdf"].write_text('<robot name="x"><link name="a"></robot>')
    f["mcap"].write_text("not a bag")
    f["magic"].write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 2)
    f["bagdir"].mkdir()
    (f["bagdir"] / "metadata.yaml").write_text("rosbag2_bagfile_information: {")
    sim = fp.sim(rh.E2, d / "sim", "duration=0.5")
    assert sim.returncode == 0, sim.stderr
    f["trunc"].write_bytes((d / "sim" / "run.mcap").read_bytes()[:3000])
    f["out"] = d / "out"
    return f


def _run(args: list[str]):
    exe = args[0]
    cmd = [str(rh.VENV_BIN / exe), *args[1:]] if exe.startswith("slip-ukf") else [str(rh.VENV_BIN / "python"), *args]
    return rh.run_command(cmd, fp.env(), timeout=600)


def _check_one_line(result, prog: str, *needles: str) -> None:
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert result.returncode == 2, (result.returncode, result.stderr)
    assert "Traceback" not in result.stderr and "Traceback" not in result.stdout, result.stderr
    errors = [ln for ln in lines if ln.startswith(f"{prog}: error: ")]
    assert len(errors) == 1, result.stderr
    assert all(ln.startswith(f"{prog}: ") for ln in lines), result.stderr  # warnings are one line too
    for needle in needles:
        assert needle in errors[0], (needle, errors[0])


CASES = {
    # command line → (program, what the one line must name)
    "sim-yaml": (["slip-ukf-sim", "{yaml}", "--out", "{out}/a"], "{yaml}", "not valid YAML at line 4"),
    "sim-binary": (["slip-ukf-sim", "{binary}", "--out", "{out}/b"], "{binary}", "not a text (UTF-8) file"),
    "sim-urdf": (["slip-ukf-sim", E2, "--set", "urdf={urdf}", "--out", "{out}/c"], "{urdf}", "not valid XML"),
    "sim-unknown": (["slip-ukf-sim", E2, "--set", "estimator.alpah=0.5", "--out", "{out}/d"],
                    "estimator.alpah", "did you mean 'alpha'"),
    "sim-range": (["slip-ukf-sim", E2, "--set", "plant.fault_drop_fraction=1.5", "--out", "{out}/e"],
                  "plant.fault_drop_fraction", "allowed a number in [0, 1]"),
    "launch-dir": (["slip-ukf-launch", "{dir}", "--out", "{out}/f"], "{dir}", "is a directory"),
    "launch-urdf": (["slip-ukf-launch", E2, "--set", "urdf={nourdf}", "--out", "{out}/g"], "{nourdf}", "no such file"),
    "launch-gate": (["slip-ukf-launch", E2, "--set", "estimator.nis_gate=1", "--out", "{out}/h"],
                    "estimator.nis_gate", "allowed a number in [0, 1)"),
    "sweep-yaml": (["slip-ukf-sweep", "{yaml}", "--set-grid", "seed=1,2", "--out", "{out}/i"],
                   "{yaml}", "not valid YAML"),
    "sweep-urdf": (["slip-ukf-sweep", E2, "--set", "urdf={urdf}", "--set-grid", "seed=1,2", "--out", "{out}/j"],
                   "{urdf}", "not valid XML"),
    "reestimate-list": (["slip-ukf-reestimate", "{trunc}", "{list}", "--out", "{out}/k"],
                        "{list}", "expected a mapping"),
    "reestimate-bag": (["slip-ukf-reestimate", "{mcap}", E2, "--out", "{out}/l"], "{mcap}", "not an MCAP file"),
    "reestimate-magic": (["slip-ukf-reestimate", "{magic}", E2, "--out", "{out}/m"],
                         "{magic}", "missing required topics"),
    "analyze-bag": (["slip-ukf-analyze", "{mcap}"], "{mcap}", "not an MCAP file"),
    "analyze-cut": (["slip-ukf-analyze", "{trunc}"], "{trunc}", "missing required topics"),
    "analyze-bagdir": (["slip-ukf-analyze", "{bagdir}"], "{bagdir}", "expected one .mcap file"),
    "replay-bag": (["slip-ukf-replay", "{mcap}"], "{mcap}", "not an MCAP file"),
    "replay-magic": (["slip-ukf-replay", "{magic}"], "{magic}", "nothing to replay"),
    "replay-bagdir": (["slip-ukf-replay", "{bagdir}"], "{bagdir}", "expected one .mcap file"),
    # the nodes, as ros2 run starts them
    "node-yaml": (["-m", "slip_ukf_ros.nodes.estimator", "--ros-args", "--params-file", "{yaml}"],
                  "{yaml}", "not valid YAML"),
    "node-list": (["-m", "slip_ukf_ros.nodes.plant", "--ros-args", "--params-file", "{list}"],
                  "{list}", "expected a mapping"),
    "node-missing": (["-m", "slip_ukf_ros.nodes.controller", "--ros-args", "--params-file", "{out}/none.yaml"],
                     "none.yaml", "no such parameter file"),
    "node-unknown": (["-m", "slip_ukf_ros.nodes.estimator", "--ros-args", "-p", "nis_gat:=0.99"],
                     "estimator.nis_gat", "did you mean 'nis_gate'"),
    "node-range": (["-m", "slip_ukf_ros.nodes.plant", "--ros-args", "-p", "fault_outlier_fraction:=-0.1"],
                   "plant.fault_outlier_fraction", "out of range"),
    "node-urdf": (["-m", "slip_ukf_ros.nodes.controller", "--ros-args", "-p", "urdf:={urdf}"],
                  "{urdf}", "not valid XML"),
}


def _prog(args: list[str]) -> str:
    if args[0] == "-m":
        return args[1].rsplit(".", 1)[-1]
    return args[0]


def test_user_mistakes_exit_2_with_one_line_for_every_command(files):
    subs = {k: str(v) for k, v in files.items()}
    jobs = {name: ([a.format(**subs) for a in args], prog_needles) for name, (args, *prog_needles) in CASES.items()}
    with ThreadPoolExecutor(max_workers=3) as pool:
        results = dict(zip(jobs, pool.map(lambda j: _run(j[0]), jobs.values()), strict=True))
    failures = []
    for name, (args, needles) in jobs.items():
        try:
            _check_one_line(results[name], _prog(args), *(n.format(**subs) for n in needles))
        except AssertionError as exc:
            failures.append(f"{name}: {exc}")
    assert not failures, "\n".join(failures)
    assert not any((files["out"] / x).exists() for x in "abcdefghij")  # nothing ran, nothing was written


def test_debug_shows_the_traceback(files):
    r = _run(["slip-ukf-sim", str(files["yaml"]), "--out", str(files["out"] / "z"), "--debug"])
    assert r.returncode != 0 and "Traceback" in r.stderr


def test_every_new_parameter_is_off_by_default_and_validated():
    from slip_ukf_ros.config import NODE_SCHEMA, ConfigError, load_config

    config = load_config(rh.E2)
    plant, est = config.node("plant"), config.node("estimator")
    for k in ("drop", "delay", "outlier", "nonfinite"):
        assert plant[f"fault_{k}_fraction"] == 0.0
    assert est["nis_gate"] == 0.0
    for name, bad in (("plant.fault_delay_steps", 0), ("plant.fault_outlier_std", 0.0), ("estimator.nis_gate", -0.1),
                      ("estimator.measurement_timeout", -1.0), ("plant.fault_delay_fraction", "x")):
        with pytest.raises(ConfigError, match=name.replace(".", r"\.")):
            load_config(rh.E2, [f"{name}={json.dumps(bad) if isinstance(bad, str) else bad}"])
    assert set(NODE_SCHEMA["plant"]) >= {"fault_drop_fraction", "fault_delay_fraction", "fault_delay_steps",
                                        "fault_outlier_fraction", "fault_outlier_std", "fault_nonfinite_fraction"}
