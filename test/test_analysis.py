"""Analysis, figures, replay and re-estimation of recorded runs.

Runs on a 5 s E2 run (501 steps). The ROS tests start real processes (estimator node, recorder
node, slip-ukf-replay, a probe subscriber), each test in a ROS_DOMAIN_ID of its own (181-230,
held with the launcher's lock files), and compare decoded values, never bytes.
"""

from __future__ import annotations

import json
import shutil
import signal
import struct
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import ros_helpers as rh
import yaml
from tolerance import assert_same_decoded

from slip_ukf_ros.analysis import figures as fig
from slip_ukf_ros.analysis import reestimate as rees
from slip_ukf_ros.analysis import reestimate_grid
from slip_ukf_ros.analysis import series as ser
from slip_ukf_ros.bag import mcap_scan
from slip_ukf_ros.bag import reader as rd
from slip_ukf_ros.bag.writer import McapFileWriter
from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.core import angles
from slip_ukf_ros.wire import msgs

ROOT = Path(__file__).resolve().parents[1]
E2 = ROOT / "params" / "e2_ode_alpha0001_bezier.yaml"
BIN = Path(sys.executable).parent
DURATION = "duration=5.0"


# --------------------------------------------------------------------------- helpers


def ros_env() -> dict[str, str]:
    """A process environment on a domain of its own (test/ros_helpers.py holds the domain locks)."""
    return rh.ros_env(MPLBACKEND="Agg")


def cli(cmd: str, *args: str, env: dict[str, str] | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(BIN / cmd), *map(str, args)], capture_output=True, text=True, timeout=timeout, env=env or ros_env()
    )


class Procs:
    """Processes a test started; stopped (by pid) at the end whatever happens."""

    def __init__(self, tmp: Path):
        self.tmp = tmp
        self.procs: list[tuple[subprocess.Popen, Path]] = []

    def start(self, name: str, args: list[str], env: dict[str, str]) -> tuple[subprocess.Popen, Path]:
        log = self.tmp / f"{name}.log"
        fh = open(log, "w")  # noqa: SIM115 - closed with the process
        p = subprocess.Popen(args, stdout=fh, stderr=subprocess.STDOUT, env=env, cwd=self.tmp)
        self.procs.append((p, log))
        return p, log

    def wait_text(self, log: Path, text: str, timeout: float = rh.HANG_GUARD) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in log.read_text():
                return
            time.sleep(0.05)
        raise AssertionError(f"{log.name}: no {text!r} within {timeout} s:\n{log.read_text()}")

    def stop(self) -> None:
        for p, _ in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p, _ in self.procs:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.fixture
def procs(tmp_path):
    p = Procs(tmp_path)
    yield p
    p.stop()


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory) -> Path:
    """``slip-ukf-sim`` E2, 5 s: the run directory (run.mcap, metrics.json)."""
    from slip_ukf_ros.app.sim import main

    out = tmp_path_factory.mktemp("sim") / "e2"
    assert main([str(E2), "--set", DURATION, "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def wire_run(tmp_path_factory) -> tuple[Path, object]:
    """An in-process E2 run whose estimator sees θ exactly as it is on the wire (decoded from the
    /odom quaternion, as the estimator node sees it), written as run.mcap: (path, config)."""
    from slip_ukf_ros.bag.runlog import write_run_mcap
    from slip_ukf_ros.compose.factory import make_plant, make_steps, random_streams, robot_params, step_count
    from slip_ukf_ros.core.loop import EstimatorStep, run_closed_loop

    class WireEstimatorStep(EstimatorStep):
        def __call__(self, y, axle_prev, params):
            y = np.array(y, dtype=float)
            y[2] = angles.wire_yaw(y[2])
            return super().__call__(y, axle_prev, params)

    config = load_config(E2, [DURATION])
    plant_rng, filter_rng = random_streams(config.shared["seed"])
    params = robot_params(config.shared)
    plant = make_plant(config, params, plant_rng)
    est, control = make_steps(config, params, filter_rng)
    log = run_closed_loop(plant, WireEstimatorStep(est.ukf, est.dt), control, step_count(config))
    path = tmp_path_factory.mktemp("wire") / "run.mcap"
    write_run_mcap(log, path, config, params)
    return path, config


# --------------------------------------------------------------------------- reading and metrics


def test_fast_reader_equals_the_reference_reader(sim_run) -> None:
    fast, ref = ser.read_run(sim_run / "run.mcap"), rd.read_series(sim_run / "run.mcap")
    assert fast.counts == ref.counts
    for topic, arrays in ref.series.items():
        for key, v in arrays.items():
            w = fast.series[topic][key]
            if isinstance(v, np.ndarray):
                assert_same_decoded(w, v, f"{topic} {key}")  # two decoders: a few ulp (test/tolerance.py)
            else:
                assert w == v, (topic, key)


def test_run_metrics_equal_the_simulators(sim_run) -> None:
    m = ser.run_metrics(sim_run)
    sim = json.loads((sim_run / "metrics.json").read_text())
    for key in ("tracking_error", "slip_rmse", "slip_estimate_mean", "true_slip_mean", "torque", "steady"):
        assert _close(m[key], sim[key]), key  # θ through the quaternion: ulps
    assert m["consistency"]["anees"] == pytest.approx(sim["consistency"]["anees"], rel=1e-6)
    assert m["steps"] == 501 and m["dropped_steps"] == {}
    # run.mcap carries /slip_ukf/nis at every step as the node suite does: the bag's NIS average is the simulator's
    assert m["nis_source"] == "/slip_ukf/nis: 501 of 501 steps"
    assert m["consistency"]["anis"] == pytest.approx(sim["consistency"]["anis"], rel=1e-9)


def _close(a, b, rel: float = 1e-9) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k], rel) for k in a)
    if a is None or b is None:
        return a is b
    return a == pytest.approx(b, rel=rel)


def test_steps_missing_on_a_topic_are_dropped_and_counted(sim_run, tmp_path) -> None:
    out = tmp_path / "holes.mcap"
    with McapFileWriter(out) as w:
        for topic, t_ns, data in mcap_scan.iter_raw(sim_run / "run.mcap"):
            if topic == "/ground_truth/odom" and t_ns in (10_000_000, 20_000_000, 30_000_000):
                continue
            if topic not in w.topics():
                w.add_topic(topic)
            w.write(topic, t_ns, bytes(data))
    s, _ = ser.load_run(out)
    assert s.steps == 498 and s.dropped == {"/ground_truth/odom": 3}


# --------------------------------------------------------------------------- re-estimation


def test_reestimate_reproduces_the_recorded_estimates_to_1e9(wire_run) -> None:
    path, config = wire_run
    inputs, _ = rees.load_inputs(path)
    est = rees.reestimate(inputs, [config])[0]
    diff = rees.agreement(est.x, est.P, *inputs.recorded)
    print(f"re-estimation vs recorded: x {diff['x']:.3g}, P {diff['P']:.3g} over {diff['steps']} steps")
    assert diff["steps"] == 501
    assert diff["x"] <= 1e-9 and diff["P"] <= 1e-9


def test_node_suite_bag_metrics_and_reestimation(e2_suite_run, tmp_path) -> None:
    """A slip-ukf-launch bag (rosbag2 directory; the suite's shared E2 run, conftest.py): the
    launcher's metrics, NIS of every step from /slip_ukf/nis, and the recorded estimates
    reproduced to 1e-9 (exactly, here)."""
    run = e2_suite_run["dir"]
    steps = round(rh.E2_SUITE_DURATION / 0.01) + 1
    m = ser.run_metrics(run)
    launched = json.loads((run / "metrics.json").read_text())
    for key in ("tracking_error", "slip_rmse", "torque", "consistency"):
        assert _close(m[key], launched[key]), key
    assert m["nis_source"] == f"/slip_ukf/nis: {steps} of {steps} steps"
    out = tmp_path / "re"
    r = cli("slip-ukf-reestimate", run, run / "params.yaml", "--out", out, "--no-mcap")
    assert r.returncode == 0, r.stderr
    diff = json.loads((out / "metrics.json").read_text())["recorded_max_abs_diff"]
    print(f"node-suite bag re-estimated: x {diff['x']:.3g}, P {diff['P']:.3g} over {diff['steps']} steps")
    assert diff["steps"] == steps and diff["x"] <= 1e-9 and diff["P"] <= 1e-9


def test_reestimate_cli_on_a_sim_run(sim_run, tmp_path) -> None:
    out = tmp_path / "re"
    r = cli("slip-ukf-reestimate", sim_run, E2, "--set", DURATION, "--out", out)
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    sim = json.loads((sim_run / "metrics.json").read_text())
    # slip-ukf-sim feeds its estimator θ before the quaternion round trip (1 ulp off the wire
    # value), which this α = 0.001 filter turns into ~1e-9; see the wire_run test for 1e-9.
    assert m["recorded_max_abs_diff"]["x"] <= 1e-6
    assert m["slip_rmse"]["left"] == pytest.approx(sim["slip_rmse"]["left"], abs=1e-7)
    assert m["consistency"]["anis"] == pytest.approx(sim["consistency"]["anis"], rel=1e-6)
    assert (out / "grid.csv").read_text().startswith("point,")
    assert "| point |" in (out / "grid.md").read_text()
    s, _ = ser.load_run(out / "reestimated.mcap")  # analysable, NIS of every step
    assert s.steps == 501 and np.isfinite(s.nis).all()


def test_reestimate_reproduces_slip_ukf_sim_to_1e9(sim_run) -> None:
    config = load_config(E2, [DURATION])
    inputs, _ = rees.load_inputs(sim_run)
    est = rees.reestimate(inputs, [config])[0]
    agree = rees.agreement(est.x, est.P, *inputs.recorded)
    assert agree["x"] <= 1e-9 and agree["P"] <= 1e-9, agree


def test_grid_runs_batched_and_equals_single_points(wire_run, tmp_path) -> None:
    path, _ = wire_run
    out = tmp_path / "grid"
    grid = ["estimator.alpha=0.5,1.0", "estimator.r_diag=1e-5,[1e-4,1e-4,1e-4,1e-3,1e-3]"]
    r = cli(
        "slip-ukf-reestimate", path, E2, "--set", DURATION, *sum([["--set-grid", g] for g in grid], []), "--out", out
    )
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert len(m["points"]) == 4 and m["batches"] == 2 and not (out / "reestimated.mcap").exists()
    assert len((out / "grid.csv").read_text().splitlines()) == 5
    inputs, _ = rees.load_inputs(path)
    for point in m["points"]:
        alpha, r_diag = point["grid"]["estimator.alpha"], point["grid"]["estimator.r_diag"]
        r_diag = r_diag if isinstance(r_diag, list) else [r_diag] * 5
        cfg = load_config(E2, [DURATION, f"estimator.alpha={alpha}", f"estimator.r_diag={r_diag}"])
        single = rees.point_metrics(inputs, rees.reestimate(inputs, [cfg])[0])
        assert point["slip_rmse"]["right"] == pytest.approx(single["slip_rmse"]["right"], rel=1e-9)
        assert point["consistency"]["anis"] == pytest.approx(single["consistency"]["anis"], rel=1e-9)


def test_grid_values_and_errors() -> None:
    assert reestimate_grid.split_values("1e-5,[1,2],3") == ["1e-5", "[1,2]", "3"]
    axes = reestimate_grid.parse_grid(["estimator.q_diag=1e-4"])
    assert json.loads(axes[0][1][0].split("=", 1)[1]) == [1e-4] * 7
    with pytest.raises(Exception, match="alpha"):
        rees.grid_configs(E2, [], ["estimator.alpha=0.5,2.0"])


# --------------------------------------------------------------------------- figures


def test_figures_are_images_of_the_bags_data(sim_run, tmp_path) -> None:
    files = fig.plot_bag(sim_run, tmp_path / "png")
    assert set(files) == {"xy", "error", "slip", "torques", "wheel_speeds", "nis"}
    for f in files.values():
        head = f.read_bytes()[:24]
        assert head[:8] == b"\x89PNG\r\n\x1a\n" and f.stat().st_size > 5000
        assert struct.unpack(">II", head[16:24]) == (800, 500)
    s, run = ser.load_run(sim_run)
    slip = run.series["/slip_ukf/slip"]
    _, d = fig.figure_slip(s)
    np.testing.assert_array_equal(d["estimate"], slip["i"])
    np.testing.assert_allclose(d["sigma"], np.sqrt(slip["var"]), rtol=1e-12)
    np.testing.assert_array_equal(d["true"], run.series["/ground_truth/slip"]["i"])
    _, d = fig.figure_xy(s)
    np.testing.assert_array_equal(d["true"], run.series["/ground_truth/odom"]["pose"][:, :2])
    np.testing.assert_array_equal(d["reference"], run.series["/reference"]["pose"][:, :2])
    _, d = fig.figure_torques(s)
    np.testing.assert_array_equal(d["axle"][:, 1], run.series["/wheel_right/torque"]["tau"])
    _, d = fig.figure_wheel_speeds(s)
    np.testing.assert_array_equal(d["measured"], run.series["/joint_states"]["omega"])
    _, d = fig.figure_nis(s)
    np.testing.assert_array_equal(d["nis"], run.series["/slip_ukf/nis"]["nis"])  # every step's NIS
    assert d["band"][0] < 5 < d["band"][1]
    for fmt, magic in (("svg", b"<?xml"), ("pdf", b"%PDF")):
        assert fig.plot_bag(sim_run, tmp_path / fmt, fmt=fmt)["slip"].read_bytes()[:5].startswith(magic)


def test_analyze_one_and_several_runs(sim_run, wire_run, tmp_path) -> None:
    r = cli("slip-ukf-analyze", sim_run)
    assert r.returncode == 0 and "slip RMSE" in r.stdout and not (sim_run / "plots").exists()
    r = cli("slip-ukf-analyze", sim_run, "--json")
    assert json.loads(r.stdout)["steps"] == 501
    out = tmp_path / "cmp"
    r = cli(
        "slip-ukf-analyze", sim_run, wire_run[0], "--plots", out, "--reestimate-nis", "--params", E2, "--set", DURATION
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("| run |") and len((out / "comparison.csv").read_text().splitlines()) == 3
    assert {p.name for p in out.glob("compare_*.png")} == {f"compare_{n}.png" for n in fig.COMPARISONS}
    m = json.loads((out / "metrics.json").read_text())
    assert all(v["nis_source"].startswith("re-estimated (501") for v in m.values())


# --------------------------------------------------------------------------- bad and truncated bags


def test_missing_topics_exit_2_naming_them(sim_run, tmp_path) -> None:
    out = tmp_path / "odom_only.mcap"
    with McapFileWriter(out) as w:
        w.add_topic("/odom")
        for topic, t_ns, data in mcap_scan.iter_raw(sim_run / "run.mcap"):
            if topic == "/odom":
                w.write(topic, t_ns, bytes(data))
    r = cli("slip-ukf-analyze", out)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "/slip_ukf/slip" in r.stderr and "/ground_truth/odom" in r.stderr and "/reference" in r.stderr
    r = cli("slip-ukf-reestimate", out, E2, "--out", tmp_path / "re")
    assert r.returncode == 2 and "/joint_states" in r.stderr and "/wheel_left/torque" in r.stderr
    r = cli("slip-ukf-analyze", tmp_path / "nothing")
    assert r.returncode == 2


KILLED_WRITER = textwrap.dedent("""
    import sys, time
    from slip_ukf_ros.bag.mcap_scan import iter_raw
    from slip_ukf_ros.bag.writer import BagWriter
    msgs = [(t, n, bytes(d)) for t, n, d in iter_raw(sys.argv[1])]
    with BagWriter(sys.argv[2], compression='') as w:
        for i, (t, n, d) in enumerate(msgs):
            w.write(t, n, d)
            if i == 2 * len(msgs) // 3:
                print('written', flush=True)
                time.sleep(60)
""")


def test_truncated_bag_is_read_to_its_last_chunk_with_one_warning(sim_run, tmp_path) -> None:
    bag = tmp_path / "killed"
    p = subprocess.Popen(
        [sys.executable, "-c", KILLED_WRITER, str(sim_run / "run.mcap"), str(bag)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert p.stdout.readline().strip() == "written"
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait()
    assert not (bag / "metadata.yaml").exists()
    r = cli("slip-ukf-analyze", bag, "--json")
    assert r.returncode == 0, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "warning" in lines[0] and "truncated" in lines[0]
    m = json.loads(r.stdout)
    assert m["truncated"] and 0 < m["steps"] < 501
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run = ser.read_run(bag)
    assert [w.category for w in caught] == [rd.TruncatedBagWarning] and run.truncated
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rd.TruncatedBagWarning)
        ref = rd.read_series(bag)  # the record-by-record path of read_run equals the reference too
    assert run.counts == ref.counts
    for topic in ("/odom", "/slip_ukf/covariance", "/ground_truth/slip", "/joint_states"):
        for key, v in ref.series[topic].items():
            assert_same_decoded(run.series[topic][key], v, f"{topic} {key}")  # two decoders


# --------------------------------------------------------------------------- replay (ROS)


CLOCK_PROBE = ROOT / "benchmarks" / "clock_probe.py"  # also used by benchmarks/bench_replay.py


def test_replay_keeps_the_recorded_timing_on_clock(sim_run, procs, tmp_path) -> None:
    """Every recorded /clock stamp arrives, once, in the recorded order, from a real-time replay.
    How evenly they arrive is a speed figure: benchmarks/bench_replay.py prints it."""
    env = ros_env()
    out = tmp_path / "arrivals.json"
    probe, log = procs.start("probe", [sys.executable, str(CLOCK_PROBE), "501", str(out)], env)
    procs.wait_text(log, "probe up")
    r = cli("slip-ukf-replay", sim_run, "--topics", "/clock", "--wait-subscribers", "1", "--realtime", env=env)
    assert r.returncode == 0, r.stderr
    probe.wait(400)
    rows = np.array(json.loads(out.read_text()), dtype=np.int64)
    recorded = rd.read_series(sim_run / "run.mcap", ["/clock"])["/clock"]["stamp_ns"]
    assert len(recorded) == 501
    np.testing.assert_array_equal(rows[:, 1], recorded)  # integers: every stamp, once, in order
    assert np.all(np.diff(rows[:, 0]) >= 0)  # and received one after the other


def _decoded(path: Path, skip_status: str | None = None) -> dict[str, list]:
    out: dict[str, list] = {}
    for topic, t_ns, m in rd.open_messages(path):
        if (
            topic in msgs.STATUS_TOPICS
            and skip_status
            and any(s.name in (skip_status, f"slip_ukf/{skip_status}") for s in m.status)
        ):  # its summaries too
            continue
        out.setdefault(topic, []).append((t_ns, _plain(m)))
    return out


def _plain(m):
    import dataclasses

    if dataclasses.is_dataclass(m):
        return tuple(
            (f.name, _plain(getattr(m, f.name)))
            for f in dataclasses.fields(m)
            if not f.name.startswith("__") and not f.name.isupper()
        )
    if isinstance(m, np.ndarray):
        return tuple(np.where(np.isnan(m), np.inf, m).tolist()) if m.dtype.kind == "f" else tuple(m.tolist())
    if isinstance(m, (list, tuple)):
        return tuple(_plain(x) for x in m)
    return m


def test_replay_then_record_gives_the_same_messages_in_the_same_order(sim_run, procs, tmp_path) -> None:
    env = ros_env()
    bag = tmp_path / "again"
    _, rec_log = procs.start(
        "recorder", [sys.executable, "-m", "slip_ukf_ros.nodes.recorder", "--ros-args", "-p", f"out:={bag}"], env
    )
    procs.wait_text(rec_log, "up")
    r = cli("slip-ukf-replay", sim_run, "--rate", "max", "--wait-subscribers", "1", "--linger", "2", env=env)
    assert r.returncode == 0, r.stderr
    procs.wait_text(rec_log, "closed")
    a, b = _decoded(sim_run / "run.mcap"), _decoded(bag, skip_status="recorder")
    assert sorted(a) == sorted(b)
    for topic in a:
        assert a[topic] == b[topic], topic  # same values, same order on every topic
    # across topics: the same sequence by log time (the order of topics within one instant is not
    # defined by DDS: nothing orders two subscriptions)
    merged = sorted((t, topic, i) for topic, ms in a.items() for i, (t, _) in enumerate(ms))
    merged_b = sorted((t, topic, i) for topic, ms in b.items() for i, (t, _) in enumerate(ms))
    assert merged == merged_b


def test_live_and_offline_reestimation_agree(sim_run, procs, tmp_path) -> None:
    env = ros_env()
    doc = yaml.safe_load(E2.read_text())
    doc["/**"]["ros__parameters"].update(duration=5.0, use_sim_time=True)
    # other parameters; a replay, not a robot: wait for every measurement instead of predicting after 10 ms
    doc["estimator"]["ros__parameters"].update(alpha=0.5, r_diag=[1e-4] * 5, measurement_timeout=0.0)
    params = tmp_path / "other.yaml"
    params.write_text(yaml.safe_dump(doc))
    bag = tmp_path / "live"
    _, est_log = procs.start(
        "estimator",
        [sys.executable, "-m", "slip_ukf_ros.nodes.estimator", "--ros-args", "--params-file", str(params)],
        env,
    )
    _, rec_log = procs.start(
        "recorder", [sys.executable, "-m", "slip_ukf_ros.nodes.recorder", "--ros-args", "-p", f"out:={bag}"], env
    )
    procs.wait_text(est_log, "up")
    procs.wait_text(rec_log, "up")
    r = cli(
        "slip-ukf-replay",
        sim_run,
        "--rate",
        "max",
        "--topics",
        *ser.MEASUREMENT_TOPICS,
        "--wait-subscribers",
        "2",
        "--sync-topic",
        "/slip_ukf/slip",
        "--sync-timeout",
        "300",
        env=env,
    )
    assert r.returncode == 0 and "0 sync timeouts" in r.stdout, r.stdout + r.stderr
    procs.wait_text(rec_log, "closed")
    out = tmp_path / "offline"
    r = cli("slip-ukf-reestimate", bag, params, "--out", out, "--no-mcap")
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    diff = m["recorded_max_abs_diff"]
    print(f"live vs offline re-estimation: x {diff['x']:.3g}, P {diff['P']:.3g} over {diff['steps']} steps")
    assert m["steps"] == 501 and diff["steps"] == 501
    assert diff["x"] <= 1e-6 and diff["P"] <= 1e-6
    # and the live estimate differs from the recorded one (other parameters did act)
    recorded = rees.load_inputs(sim_run)[0].recorded[0]
    live = rees.load_inputs(bag)[0].recorded[0]
    assert np.abs(live[:, 5:7] - recorded[:, 5:7]).max() > 1e-4


def test_replay_rejects_unknown_topics(sim_run) -> None:
    r = cli("slip-ukf-replay", sim_run, "--topics", "/nope")
    assert r.returncode == 2 and "/nope" in r.stderr


@pytest.fixture(autouse=True)
def _no_leftover_dirs(tmp_path):
    yield
    shutil.rmtree(tmp_path, ignore_errors=True)
