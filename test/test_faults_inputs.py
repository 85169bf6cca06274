"""User mistakes: a malformed parameter file, URDF or bag, an unknown or out-of-range
parameter give exit status 2 and one line naming the file (or parameter) and the problem, for
every console command and for the nodes themselves; no traceback unless ``--debug``.
"""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import faults_peer as fp
import numpy as np
import pytest
import ros_helpers as rh

E2 = str(rh.E2)


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("inputs")
    f = {
        "yaml": d / "unclosed.yaml",
        "binary": d / "binary.yaml",
        "dir": d / "adir.yaml",
        "list": d / "list.yaml",
        "urdf": d / "broken.urdf",
        "nourdf": d / "missing.urdf",
        "mcap": d / "garbage.mcap",
        "magic": d / "magic.mcap",
        "trunc": d / "cut.mcap",
        "bagdir": d / "badbag",
        "empty": d / "empty.yaml",
        "comments": d / "comments.yaml",
        "foreign": d / "foreign.mcap",
    }
    f["empty"].write_text("")
    f["comments"].write_text("# only a comment\n")
    _foreign_bag(f["foreign"])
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


def _foreign_bag(path: Path) -> None:
    """A bag whose /odom is std_msgs/msg/String (with a /clock beside it)."""
    from slip_ukf_ros.bag.writer import McapFileWriter
    from slip_ukf_ros.wire import msgs

    T = msgs.rosbags_resolver()
    with McapFileWriter(path) as w:
        w.add_topic("/odom", "std_msgs/msg/String")
        w.add_topic("/clock")
        for k in range(5):
            w.write("/clock", k * 10_000_000, msgs.clock(T, k * 0.01))
            w.write("/odom", k * 10_000_000, T("std_msgs/msg/String")(data="not odometry"))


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
    "sim-unknown": (
        ["slip-ukf-sim", E2, "--set", "estimator.alpah=0.5", "--out", "{out}/d"],
        "estimator.alpah",
        "did you mean 'alpha'",
    ),
    "sim-range": (
        ["slip-ukf-sim", E2, "--set", "plant.fault_drop_fraction=1.5", "--out", "{out}/e"],
        "plant.fault_drop_fraction",
        "allowed a number in [0, 1]",
    ),
    "launch-dir": (["slip-ukf-launch", "{dir}", "--out", "{out}/f"], "{dir}", "is a directory"),
    "launch-urdf": (["slip-ukf-launch", E2, "--set", "urdf={nourdf}", "--out", "{out}/g"], "{nourdf}", "no such file"),
    "launch-gate": (
        ["slip-ukf-launch", E2, "--set", "estimator.nis_gate=1", "--out", "{out}/h"],
        "estimator.nis_gate",
        "allowed a number in [0, 1)",
    ),
    "sweep-yaml": (
        ["slip-ukf-sweep", "{yaml}", "--set-grid", "seed=1,2", "--out", "{out}/i"],
        "{yaml}",
        "not valid YAML",
    ),
    "sweep-urdf": (
        ["slip-ukf-sweep", E2, "--set", "urdf={urdf}", "--set-grid", "seed=1,2", "--out", "{out}/j"],
        "{urdf}",
        "not valid XML",
    ),
    "reestimate-list": (
        ["slip-ukf-reestimate", "{trunc}", "{list}", "--out", "{out}/k"],
        "{list}",
        "expected a mapping",
    ),
    "reestimate-bag": (["slip-ukf-reestimate", "{mcap}", E2, "--out", "{out}/l"], "{mcap}", "not an MCAP file"),
    "reestimate-magic": (
        ["slip-ukf-reestimate", "{magic}", E2, "--out", "{out}/m"],
        "{magic}",
        "MCAP magic, then no valid MCAP record",
    ),
    "analyze-magic": (["slip-ukf-analyze", "{magic}"], "{magic}", "MCAP magic, then no valid MCAP record"),
    "analyze-bag": (["slip-ukf-analyze", "{mcap}"], "{mcap}", "not an MCAP file"),
    "analyze-cut": (["slip-ukf-analyze", "{trunc}"], "{trunc}", "missing required topics"),
    "analyze-bagdir": (["slip-ukf-analyze", "{bagdir}"], "{bagdir}", "expected one .mcap file"),
    "replay-bag": (["slip-ukf-replay", "{mcap}"], "{mcap}", "not an MCAP file"),
    "replay-magic": (["slip-ukf-replay", "{magic}"], "{magic}", "MCAP magic, then no valid MCAP record"),
    "replay-bagdir": (["slip-ukf-replay", "{bagdir}"], "{bagdir}", "expected one .mcap file"),
    # limits a user can understand, empty files, foreign message types
    "sim-inf": (
        ["slip-ukf-sim", E2, "--set", "duration=.inf", "--out", "{out}/n"],
        "duration inf s",
        "cap of 10000000 steps",
    ),
    "launch-huge": (
        ["slip-ukf-launch", E2, "--set", "duration=1e308", "--out", "{out}/o"],
        "duration 1e+308 s",
        "cap of 10000000 steps",
    ),
    "sweep-inf": (
        ["slip-ukf-sweep", E2, "--set", "duration=.inf", "--set-grid", "seed=1,2", "--out", "{out}/p"],
        "duration inf s",
        "cap of 10000000 steps",
    ),
    "sim-empty": (["slip-ukf-sim", "{empty}", "--out", "{out}/q"], "{empty}", "empty parameter file"),
    "launch-comments": (["slip-ukf-launch", "{comments}", "--out", "{out}/r"], "{comments}", "empty parameter file"),
    "analyze-foreign": (
        ["slip-ukf-analyze", "{foreign}"],
        "{foreign}",
        "topic /odom has message type std_msgs/msg/String, expected nav_msgs/msg/Odometry",
    ),
    "reestimate-foreign": (
        ["slip-ukf-reestimate", "{foreign}", E2, "--out", "{out}/s"],
        "{foreign}",
        "topic /odom has message type std_msgs/msg/String, expected nav_msgs/msg/Odometry",
    ),
    "replay-foreign": (
        ["slip-ukf-replay", "{foreign}"],
        "{foreign}",
        "topic /odom has message type std_msgs/msg/String, expected nav_msgs/msg/Odometry",
    ),
    # the nodes, as ros2 run starts them
    "node-yaml": (
        ["-m", "slip_ukf_ros.nodes.estimator", "--ros-args", "--params-file", "{yaml}"],
        "{yaml}",
        "not valid YAML",
    ),
    "node-list": (
        ["-m", "slip_ukf_ros.nodes.plant", "--ros-args", "--params-file", "{list}"],
        "{list}",
        "expected a mapping",
    ),
    "node-missing": (
        ["-m", "slip_ukf_ros.nodes.controller", "--ros-args", "--params-file", "{out}/none.yaml"],
        "none.yaml",
        "no such parameter file",
    ),
    "node-unknown": (
        ["-m", "slip_ukf_ros.nodes.estimator", "--ros-args", "-p", "nis_gat:=0.99"],
        "estimator.nis_gat",
        "did you mean 'nis_gate'",
    ),
    "node-range": (
        ["-m", "slip_ukf_ros.nodes.plant", "--ros-args", "-p", "fault_outlier_fraction:=-0.1"],
        "plant.fault_outlier_fraction",
        "out of range",
    ),
    "node-urdf": (
        ["-m", "slip_ukf_ros.nodes.controller", "--ros-args", "-p", "urdf:={urdf}"],
        "{urdf}",
        "not valid XML",
    ),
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
    assert not any((files["out"] / x).exists() for x in "abcdefghijklmnopqrs")  # nothing ran, nothing was written


def test_debug_shows_the_traceback(files):
    r = _run(["slip-ukf-sim", str(files["yaml"]), "--out", str(files["out"] / "z"), "--debug"])
    assert r.returncode != 0 and "Traceback" in r.stderr


def test_every_new_parameter_is_off_by_default_and_validated():
    from slip_ukf_ros.base.config import load_config
    from slip_ukf_ros.base.param_file import ConfigError
    from slip_ukf_ros.base.schema import NODE_SCHEMA

    config = load_config(rh.E2)
    plant, est = config.node("plant"), config.node("estimator")
    for k in ("drop", "delay", "outlier", "nonfinite"):
        assert plant[f"fault_{k}_fraction"] == 0.0
    assert est["nis_gate"] == 0.0
    for name, bad in (
        ("plant.fault_delay_steps", 0),
        ("plant.fault_outlier_std", 0.0),
        ("estimator.nis_gate", -0.1),
        ("estimator.measurement_timeout", -1.0),
        ("plant.fault_delay_fraction", "x"),
    ):
        with pytest.raises(ConfigError, match=name.replace(".", r"\.")):
            load_config(rh.E2, [f"{name}={json.dumps(bad) if isinstance(bad, str) else bad}"])
    assert set(NODE_SCHEMA["plant"]) >= {
        "fault_drop_fraction",
        "fault_delay_fraction",
        "fault_delay_steps",
        "fault_outlier_fraction",
        "fault_outlier_std",
        "fault_nonfinite_fraction",
    }


def test_slip_rmse_after_an_onset_at_the_last_step_is_null():
    """One sample after the onset is no RMSE: null (analyze prints n/a and says why)."""
    from slip_ukf_ros.core.metrics import slip_scores

    true = np.zeros((100, 2))
    true[-1, 0] = 0.2  # onset at the last step on the left
    true[-2:, 1] = 0.2  # two steps on the right
    est = np.full((100, 2), 0.1)
    rmse = slip_scores(est, true, np.ones((100, 2), bool))["slip_rmse"]
    assert rmse["left_after_onset"] is None and rmse["right_after_onset"] == pytest.approx(0.1)
    assert rmse["left"] == pytest.approx(np.sqrt((99 * 0.01 + 0.01) / 100))
