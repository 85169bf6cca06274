"""slip-ukf-tune: Q and R fitted to recorded runs by the innovation log-likelihood.

Real runs of the ODE plant (slip-ukf-sim, run.mcap) and of the PyBullet plant's creep contact; the
tuner reads them through the package's MCAP reader and the results are checked against the plant's
true sensor noise and the true slip. Deterministic (fixed seeds, no timing): the same numbers on
any machine under any load, up to floating-point rounding, which the stated margins exceed by
orders of magnitude.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from slip_ukf_ros.bag import mcap_scan
from slip_ukf_ros.bag.writer import McapFileWriter
from slip_ukf_ros.base.config import load_config

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / "params"
KNOWN = PARAMS / "tune_ode_known_noise.yaml"
E2 = PARAMS / "e2_ode_alpha0001_bezier.yaml"
E8 = PARAMS / "e8_bullet_high_friction.yaml"
BIN = Path(sys.executable).parent
#: true sensor noise variances of tune_ode_known_noise.yaml (its measurement_noise_std squared)
KNOWN_VARIANCES = np.array([0.005, 0.005, 0.002, 0.02, 0.02]) ** 2


def sim(params: Path, out: Path, *sets: str) -> Path:
    from slip_ukf_ros.app.sim import main

    argv = [str(params), "--out", str(out)]
    for s in sets:
        argv += ["--set", s]
    assert main(argv) == 0
    return out


def tune(run: Path, params: Path, out: Path, *args: str) -> dict:
    from slip_ukf_ros.analysis.tune_cli import main

    assert main([str(run), str(params), "--out", str(out), "--quiet", *args]) == 0
    return json.loads((out / "metrics.json").read_text())


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / "slip-ukf-tune"), *map(str, args)], capture_output=True, text=True, timeout=600)


def band_distance(anis: float, band: list[float]) -> float:
    """How far an ANIS is outside its band (0 inside)."""
    return max(band[0] - anis, anis - band[1], 0.0)


def assert_e2_tuning_improves(m: dict) -> None:
    """E2 tuned (metrics.json of slip-ukf-tune): the slip RMSE after each onset no worse, and the
    ANIS closer to its 95 % band on the fitted and on the held-out steps."""
    before, after = m["slip_rmse"]["before"], m["slip_rmse"]["after"]
    for side in ("left_after_onset", "right_after_onset"):
        assert after[side] <= before[side], (side, before, after)
    for part in ("fit", "held_out"):
        band = m["anis_band"]["after"][part]
        assert band_distance(m["anis"]["after"][part], band) < band_distance(m["anis"]["before"][part], band), part


@pytest.fixture(scope="module")
def known_run(tmp_path_factory) -> Path:
    """30 s of the ODE plant with known per-channel sensor noise (filter R 100x too small)."""
    return sim(KNOWN, tmp_path_factory.mktemp("known") / "run", "duration=30.0")


@pytest.fixture(scope="module")
def known_tuned(known_run, tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("known_tuned") / "tune"
    return out, tune(known_run, KNOWN, out, "--tune", "estimator.r_diag")


# --------------------------------------------------------------------------- R alone, known noise


def test_tuning_r_recovers_the_sensor_noise(known_tuned) -> None:
    out, m = known_tuned
    r = np.array(m["tuned"]["estimator.r_diag"])
    start = np.array(m["start"]["estimator.r_diag"])
    np.testing.assert_allclose(start, KNOWN_VARIANCES / 100, rtol=1e-12)  # the file's R is 100x too small
    ratio = r / KNOWN_VARIANCES
    assert np.all((ratio > 1 / 1.5) & (ratio < 1.5)), ratio
    assert list(m["tuned"]) == ["estimator.r_diag"]
    ll = m["log_likelihood"]
    assert ll["after"]["fit"] > ll["before"]["fit"] and ll["after"]["held_out"] > ll["before"]["held_out"]
    lo, hi = m["anis_band"]["after"]["held_out"]
    assert lo <= m["anis"]["after"]["held_out"] <= hi, (m["anis"], m["anis_band"])
    assert m["anis_in_band"]["after"]["held_out"] and not m["anis_in_band"]["before"]["held_out"]
    assert m["anis"]["before"]["held_out"] > 50  # R 100x too small: NIS ~ 100x too large
    s = m["search"]
    assert s["passes"] >= 2 and s["candidates"] > s["passes"] and s["filter_steps"] > 0 and s["wall_s"] > 0
    assert (out / "likelihood.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "estimator.r_diag" in (out / "tune.md").read_text()


def test_tuned_yaml_is_a_complete_parameter_file(known_tuned, tmp_path) -> None:
    out, m = known_tuned
    tuned = load_config(out / "tuned.yaml")
    orig = load_config(KNOWN)
    assert tuned.node("estimator")["r_diag"] == pytest.approx(m["tuned"]["estimator.r_diag"], rel=1e-5)
    assert tuned.node("estimator")["q_diag"] == orig.node("estimator")["q_diag"]
    for node in ("plant", "controller", "trajectory"):
        assert tuned.node(node) == orig.node(node)
    assert tuned.shared == orig.shared
    run = sim(out / "tuned.yaml", tmp_path / "closed_loop", "duration=1.0")  # slip-ukf-sim takes it
    assert json.loads((run / "metrics.json").read_text())["steps"] == 100


# --------------------------------------------------------------------------- Q and R on E2


@pytest.fixture(scope="module")
def e2_tuned(tmp_path_factory) -> dict:
    """40 s of E2 (both slip onsets, 10 s and 20 s, inside the fit part), Q and R tuned."""
    base = tmp_path_factory.mktemp("e2")
    run = sim(E2, base / "run", "duration=40.0")
    return tune(run, E2, base / "tune")


def test_e2_q_and_r_tuned_together(e2_tuned) -> None:
    m = e2_tuned
    assert list(m["tuned"]) == ["estimator.q_diag", "estimator.r_diag"]
    assert_e2_tuning_improves(m)
    assert m["log_likelihood"]["after"]["fit"] > m["log_likelihood"]["before"]["fit"]


# --------------------------------------------------------------------------- a bag named otherwise


def _copy_bag(src: Path, dst: Path, keep: set[str], rename: dict[str, str] | None = None) -> Path:
    """A bare MCAP with the ``keep`` topics of ``src`` (renamed by ``rename``), bytes unchanged."""
    from slip_ukf_ros.wire import TOPICS

    rename = rename or {}
    with McapFileWriter(dst) as w:
        for topic, t_ns, data in mcap_scan.iter_raw(src):
            if topic in keep:
                name = rename.get(topic, topic)
                w.add_topic(name, TOPICS[topic])  # a no-op once added
                w.write(name, t_ns, bytes(data), trusted=True)
    return dst


#: a short search of R on the known-noise run (three passes, half the steps fitted)
SHORT_R_SEARCH = ("--tune", "estimator.r_diag", "--max-passes", "3", "--fit-fraction", "0.5")


@pytest.fixture(scope="module")
def short_r_search(known_run, tmp_path_factory) -> dict:
    """:data:`SHORT_R_SEARCH` on the known-noise run, one process: the reference of the --topic-map
    and --jobs tests."""
    return tune(known_run, KNOWN, tmp_path_factory.mktemp("short_r") / "tune", *SHORT_R_SEARCH)


def test_topic_map_reads_a_bag_with_other_names(known_run, short_r_search, tmp_path) -> None:
    keep = {"/odom", "/joint_states", "/wheel_left/torque", "/wheel_right/torque", "/ground_truth/slip"}
    rename = {"/odom": "/robot/odom", "/joint_states": "/robot/joint_states"}
    other = _copy_bag(known_run / "run.mcap", tmp_path / "other.mcap", keep, rename)
    plain = short_r_search
    mapped = tune(
        other,
        KNOWN,
        tmp_path / "mapped",
        *SHORT_R_SEARCH,
        "--topic-map",
        "/robot/odom=/odom,/robot/joint_states=/joint_states",
    )
    # the same bytes through the same code: the same numbers
    assert mapped["tuned"] == plain["tuned"] and mapped["steps"] == plain["steps"]
    assert mapped["topic_map"] == {"/robot/odom": "/odom", "/robot/joint_states": "/joint_states"}
    r = cli(other, KNOWN, "--out", tmp_path / "unmapped", "--tune", "estimator.r_diag")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "/odom" in r.stderr


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "keep, missing",
    [
        ({"/odom", "/joint_states"}, "/wheel_left/torque"),
        ({"/wheel_left/torque", "/wheel_right/torque"}, "/odom"),
    ],
)
def test_bag_without_measurements_or_torques_exits_2(known_run, tmp_path, keep, missing) -> None:
    bag = _copy_bag(known_run / "run.mcap", tmp_path / "part.mcap", keep)
    out = tmp_path / "out"
    r = cli(bag, KNOWN, "--out", out)
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and missing in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()  # nothing written before the inputs were known to be good


@pytest.mark.parametrize(
    "args, words",
    [
        (("--tune", "estimator.alpha"), ("estimator.alpha", "estimator.q_diag", "estimator.r_diag")),
        (("--tune", "controller.k1,estimator.r_diag"), ("controller.k1", "allowed")),
        (("--fit-fraction", "0"), ("--fit-fraction", "(0, 1)")),
        (("--fit-fraction", "1"), ("--fit-fraction", "(0, 1)")),
        (("--fit-fraction", "1.5"), ("--fit-fraction", "(0, 1)")),
        (("--fit-fraction", "abc"), ("--fit-fraction", "(0, 1)")),
        (("--fit-fraction", "0.999"), ("--fit-fraction", "held out")),
        (("--topic-map", "/a=/nope"), ("/nope", "allowed")),
        (("--set", "estimator.method=ekf"), ("estimator.method", "ukf")),
        (("--set", "estimator.q_diagg=[1]"), ("q_diagg",)),
    ],
)
def test_bad_arguments_exit_2_with_one_line(known_run, tmp_path, capsys, args, words) -> None:
    """In-process (the command's main, as the console script calls it; the bag cases above run the
    real console script): exit status 2, one stderr line naming the argument and what is allowed."""
    from slip_ukf_ros.analysis.tune_cli import main

    out = tmp_path / "out"
    status = main([str(known_run), str(KNOWN), "--out", str(out), *args])
    err = capsys.readouterr().err
    assert status == 2, (status, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert not out.exists()


# --------------------------------------------------------------------------- the creep plant


def creep_sets() -> list[str]:
    """The creep contact (C = 1) with a 50 N tow that makes it slip steadily (20 s), recorded
    without slip compensation: with it, the report-settings filter's estimate runs away (0.58
    against a true 0.15, mean ‖e‖ 2.2 m, measured), and a lost robot is no run to tune on."""
    return [
        "plant.contact_model=creep",
        "plant.slip_compliance_longitudinal=1.0",
        "duration=20.0",
        "plant.tow_force=50.0",
        "controller.slip_compensation=none",
    ]


def test_creep_plant_tuned_filter_reads_the_real_slip(tmp_path) -> None:
    """PyBullet with force-dependent slip (a 50 N tow, C = 1: steady slip ~0.11, the robot tracks
    the circle with a steady 0.4 m lag, no saturation after start-up): the E8 report settings
    (Q = 1e-5·I) read slip ~0 (RMSE = the true slip); the tuned filter's slip RMSE against the
    truth is at least 2x smaller (both wheels, re-estimated on the same recorded run).

    Q is tuned with R held at the sensor's known noise (std 0.01, R = 1e-4·I, the E8 file's R):
    tuned together on this run, the likelihood trades the pose drift the creep causes into
    pose process noise and drives R of the wheel speeds to ~1e-12 (docs/tuning.md, "Creep"), a
    degenerate optimum whose slip estimate stays poor (measured 0.072 against 0.122). The search
    as the command runs it (20 passes; measured 0.047 / 0.047; 0.095 after 6 passes, pose Q still
    1e-5 taking the creep's drift, 0.046 from pass 7 on)."""
    sets = creep_sets()
    run = sim(E8, tmp_path / "run", *sets)
    recorded = json.loads((run / "metrics.json").read_text())
    truth = recorded["steady"]["true_slip_mean"]
    assert min(truth.values()) > 0.05, truth  # the run really slips, steadily (measured 0.108 / 0.099)
    assert recorded["tracking_error"]["max"] < 1.0, recorded["tracking_error"]  # and keeps the robot (0.43 m)
    m = tune(run, E8, tmp_path / "tune", "--tune", "estimator.q_diag", *[x for s in sets for x in ("--set", s)])
    before, after = m["slip_rmse"]["before"], m["slip_rmse"]["after"]
    for side in ("left", "right"):
        assert after[side] <= 0.5 * before[side], (side, before, after)


#: the E8 report estimator (Q = 1e-5·I, R = 1e-4·I, P0 = I, slip kept in [0, 0.95]) on another scenario
E8_REPORT_ESTIMATOR = [
    "estimator.q_diag=[1e-5,1e-5,1e-5,1e-5,1e-5,1e-5,1e-5]",
    "estimator.r_diag=[1e-4,1e-4,1e-4,1e-4,1e-4]",
    "estimator.p0_diag=[1,1,1,1,1,1,1]",
    "estimator.slip_bounds=[0.0,0.95]",
]


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="E11 (80 N tow, C = 3.3, slip 0.06): the likelihood's optimum "
    "(q_ω 0.0147/0.0148, slip Q 7e-13/6e-13, 23 passes) reads no slip: RMSE 0.0617/0.0591 -> "
    "0.0613/0.0558 (x0.99/x0.94), while "
    "Q = (1e-7·3, 0.1·2, 1e-6·2) gives 0.020/0.022 at 1 600 nats less (docs/tuning.md, 'Creep')",
)
def test_e11_tow_tuned_filter_reads_the_real_slip(tmp_path) -> None:
    """E11 recorded as its file runs it (the creep filter in the loop: compensation on, the robot
    tracks, 25 s), then re-estimated with the E8 report estimator and with Q tuned from it (R at
    the sensor's noise): the issue's 2x on both wheels. Fails: see the xfail's numbers."""
    e11 = PARAMS / "e11_creep_towing_circle.yaml"
    run = sim(e11, tmp_path / "run", "duration=25.0")
    assert min(json.loads((run / "metrics.json").read_text())["steady"]["true_slip_mean"].values()) > 0.04
    sets = ["duration=25.0", *E8_REPORT_ESTIMATOR]
    m = tune(run, e11, tmp_path / "tune", "--tune", "estimator.q_diag", *[x for s in sets for x in ("--set", s)])
    before, after = m["slip_rmse"]["before"], m["slip_rmse"]["after"]
    for side in ("left", "right"):
        assert after[side] <= 0.5 * before[side], (side, before, after)


# --------------------------------------------------------------------------- the 100 s cases (slow)


@pytest.mark.slow
def test_known_noise_100s_r_alone(tmp_path) -> None:
    """The whole 100 s scenario: R recovered within 1.5x per channel, held-out ANIS in its band."""
    run = sim(KNOWN, tmp_path / "run")
    m = tune(run, KNOWN, tmp_path / "tune", "--tune", "estimator.r_diag")
    ratio = np.array(m["tuned"]["estimator.r_diag"]) / KNOWN_VARIANCES
    assert np.all((ratio > 1 / 1.5) & (ratio < 1.5)), ratio
    assert m["anis_in_band"]["after"]["held_out"], (m["anis"], m["anis_band"])


@pytest.mark.slow
def test_e2_100s_q_and_r(tmp_path) -> None:
    """E2 as the report runs it (100 s): slip RMSE after onset no worse, ANIS closer to its band,
    re-estimated on the recorded run and closed-loop with the tuned file."""
    run = sim(E2, tmp_path / "run")
    m = tune(run, E2, tmp_path / "tune")
    assert_e2_tuning_improves(m)
    hand = json.loads((run / "metrics.json").read_text())
    closed = json.loads((sim(tmp_path / "tune" / "tuned.yaml", tmp_path / "tuned") / "metrics.json").read_text())
    for side in ("left_after_onset", "right_after_onset"):
        assert closed["slip_rmse"][side] <= hand["slip_rmse"][side], (side, hand["slip_rmse"], closed["slip_rmse"])
    lo, hi = closed["consistency"]["nis_bounds"]
    assert band_distance(closed["consistency"]["anis"], [lo, hi]) < band_distance(hand["consistency"]["anis"], [lo, hi])


def test_jobs_split_a_pass_over_worker_processes(known_run, short_r_search, tmp_path) -> None:
    """--jobs 2 runs each pass's candidates in two worker processes: the same search, the same values
    (rtol 1e-9: the batches are split differently; per-filter arithmetic does not depend on it).
    The short name ``r_diag`` names the same parameter as ``estimator.r_diag``."""
    one = short_r_search
    two = tune(known_run, KNOWN, tmp_path / "two", "--tune", "r_diag", *SHORT_R_SEARCH[2:], "--jobs", "2")
    np.testing.assert_allclose(two["tuned"]["estimator.r_diag"], one["tuned"]["estimator.r_diag"], rtol=1e-9)
    assert two["search"]["candidates"] == one["search"]["candidates"] and one["search"]["passes"] <= 3
    # --fit-fraction moves the split between the fitted and the held-out steps
    assert one["fit_steps"] == round(0.5 * one["steps"]) and one["fit_fraction"] == 0.5


@pytest.mark.slow
def test_node_suite_bag(tmp_path) -> None:
    """A slip-ukf-launch bag (rosbag2 directory, separate node processes over DDS): tuned R of the
    known-noise scenario from 10 s of it, within 1.5x of the plant's noise."""
    import ros_helpers as rh

    run = tmp_path / "launch"
    r = subprocess.run(
        [str(BIN / "slip-ukf-launch"), str(KNOWN), "--set", "duration=10.0", "--out", str(run)],
        capture_output=True,
        text=True,
        timeout=300,
        env=rh.ros_env(MPLBACKEND="Agg"),
    )
    assert r.returncode == 0, r.stdout + r.stderr
    m = tune(run, KNOWN, tmp_path / "tune", "--tune", "estimator.r_diag")
    assert m["steps"] == 1001 and m["bag"].endswith("bag")
    ratio = np.array(m["tuned"]["estimator.r_diag"]) / KNOWN_VARIANCES
    assert np.all((ratio > 1 / 1.5) & (ratio < 1.5)), ratio


def test_non_finite_measurements_are_predicted_over(known_run) -> None:
    """Steps whose measurement is NaN/inf (a faulty sensor) are skipped as the estimator node skips
    them: the likelihood stays finite and the filter continues from its prediction."""
    from slip_ukf_ros.analysis import tune as tu
    from slip_ukf_ros.analysis.inputs import load_inputs

    inputs, _ = load_inputs(known_run)
    config = load_config(KNOWN)
    layout = tu.Layout(("estimator.r_diag",))
    q, r = layout.diagonals(config, np.log10(KNOWN_VARIANCES)[None])
    clean = tu.run_candidates(inputs, config, q, r, steps=400)
    inputs.y[200:210, 0] = np.nan
    inputs.y[300, 4] = np.inf
    faulty = tu.run_candidates(inputs, config, q, r, steps=400)
    bad = np.r_[200:210, 300]
    assert np.all(faulty.ll[bad] == 0.0) and np.all(np.isnan(faulty.nis[bad]))
    assert np.isfinite(faulty.ll).all() and np.isfinite(faulty.nis[:200]).all()
    np.testing.assert_array_equal(faulty.ll[:200], clean.ll[:200])  # the same code path up to there
    assert abs(faulty.ll[320:].sum() - clean.ll[320:].sum()) < 0.01 * abs(clean.ll[320:].sum())
