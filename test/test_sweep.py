"""``slip-ukf-sweep``: the friction sweep through the real node suite on PyBullet, the NIS
check on the ODE plant, Dask, interruption and re-runs.

Physics of the PyBullet plant that these tests respect (README, "The PyBullet plant and E8"): the
contact is rigid Coulomb, so a wheel slips only where the traction it needs exceeds μN. On E8's
circle (v 0.8 m/s, ω 0.2 rad/s, step start) that is the start-up only: the steady part has zero true
slip at every μ, and "less grip, more slip" shows in the whole-run means (``true_slip_mean`` /
``slip_estimate_mean`` of metrics.json, the ``*_run_*`` columns of sweep.csv). Above μ ≈ 0.3 nothing
slips at all (the 6 N·m wheel limit corresponds to μ ≈ 0.2). The sweeps start from the tuned
low-friction file and vary ``plant.mu`` with ``plant.mu2`` = μ/2 zipped to it (``--zip``: Gazebo's
2:1 ratio of the report). Below μ ≈ 0.13 the estimate-compensated loop is marginal (μ = 0.12 and
0.08 lose the robot in 8 s, 0.11 and 0.10 do not; a chaotic start-up), so the levels stop at 0.15.
"""

from __future__ import annotations

import csv
import glob
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import ros_helpers as rh
from conftest import PARAMS

from slip_ukf_ros.nodes.common import START_LINE

TUNED = PARAMS / "e8_bullet_low_friction_tuned.yaml"
E2 = PARAMS / "e2_ode_alpha0001_bezier.yaml"
FAST_MU = ["2.0", "0.25", "0.15"]  # no slip (the report's "reduced" μ), onset, our low-friction world
#: the default suite's uninterrupted launch sweep: the two ends of FAST_MU, one round of --jobs 2
#: (the trend, no slip at high μ, slip at low, the steady estimate at both; the onset level and the
#: interrupted sweep's three are make test-slow's, with the full sweep's six levels)
LAUNCH_MU = [FAST_MU[0], FAST_MU[-1]]
FULL_MU = ["100", "2", "0.3", "0.25", "0.2", "0.15"]  # the report's two μ, then ours down to 0.15
PLATEAU = 1e-4  # no-slip levels are the same run up to contact-solver noise (measured ≤ 3e-5)
SLIPPING = 1e-3  # whole-run true slip above this: below the traction limit, must rise strictly


def half(values: list[str]) -> str:
    return ",".join(f"{float(v) / 2:g}" for v in values)


def sweep_cmd(*args: str | Path) -> list[str]:
    return [sys.executable, "-m", "slip_ukf_ros.app.sweep", *map(str, args), "--no-progress"]


def run_sweep(*args: str | Path, timeout: float = 1800) -> subprocess.CompletedProcess:
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    proc = subprocess.run(sweep_cmd(*args), capture_output=True, text=True, timeout=timeout, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def read_rows(out: Path) -> list[dict[str, str]]:
    with (out / "sweep.csv").open() as f:
        return list(csv.DictReader(f))


def completed(out: Path) -> dict[str, float]:
    """Run directories with a completed metrics.json → that file's mtime."""
    done = {}
    for path in glob.glob(str(out / "runs" / "*" / "metrics.json")):
        try:
            status = json.loads(Path(path).read_text()).get("status", "completed")
        except ValueError:
            continue
        if status == "completed":
            done[Path(path).parent.name] = os.stat(path).st_mtime_ns
    return done


def num(row: dict[str, str], key: str) -> float:
    return float(row[key])


def by_mu(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    """Rows ordered from high to low friction."""
    return sorted(rows, key=lambda r: -float(r["plant.mu"]))


def assert_friction_trends(rows: list[dict[str, str]], what: str) -> None:
    """The friction sweep's trends, on rows ordered from high to low μ: whole-run true and estimated slip
    rise as friction falls (equal within PLATEAU on the no-slip plateau, strictly where the true slip
    exceeds SLIPPING), the tracking error does not fall, and over the steady part the estimate is
    within 0.05 of the true mean at every level."""
    mus = [r["plant.mu"] for r in rows]
    for side in ("left", "right"):
        true = [num(r, f"true_slip_run_{side}") for r in rows]
        est = [num(r, f"est_slip_run_{side}") for r in rows]
        for k in range(1, len(rows)):
            step = f"{what}, {side}, μ {mus[k - 1]} → {mus[k]}: true {true}, estimate {est}"
            if true[k] > SLIPPING:
                assert true[k] > true[k - 1], step
                assert est[k] > est[k - 1], step
            else:
                assert true[k] >= true[k - 1] - PLATEAU, step
                assert est[k] >= est[k - 1] - PLATEAU, step
        assert true[0] < PLATEAU * 10 and true[-1] > SLIPPING, f"{what}: no slip at high μ, slip at low μ: {true}"
        for r in rows:
            diff = abs(num(r, f"est_slip_steady_{side}") - num(r, f"true_slip_steady_{side}"))
            assert diff <= 0.05, f"{what}, μ {r['plant.mu']}, {side}: steady estimate off by {diff:.3f}"
    errors = [num(r, "e_mean") for r in rows]
    for k in range(1, len(rows)):
        assert errors[k] >= errors[k - 1] - PLATEAU, f"{what}: mean ‖e‖ fell from μ {mus[k - 1]} to {mus[k]}: {errors}"
    assert errors[-1] > errors[0], f"{what}: {errors}"


# --- the fast subset: through the node suite, interrupted and resumed ----------------------------


def _started(run_dir: Path) -> bool:
    """The run's plant has taken its first step (its START_LINE is in the plant's log)."""
    log = run_dir / "logs" / "plant.log"
    return log.exists() and START_LINE in log.read_text(errors="replace")


def _wait(proc: subprocess.Popen, predicate, what: str) -> None:
    """Until ``predicate()``; fails if the sweep ended first (no wall-clock bound: a hang guard of
    30 minutes only)."""
    deadline = time.monotonic() + 1800
    while not predicate():
        assert proc.poll() is None, f"the sweep ended before {what}: {proc.communicate()}"
        assert time.monotonic() < deadline, f"hang guard: no {what} in 30 minutes"
        time.sleep(0.05)


def launch_sweep_args(out: Path, levels: list[str] = FAST_MU) -> list[str | Path]:
    """Friction ``levels`` (μ; μ2 = μ/2 zipped), 10 s runs, ``--via launch --jobs 2``."""
    return [
        TUNED,
        *rh.set_args("duration=10", *rh.NO_ACCIDENTAL_TIMEOUTS),
        "--set-grid",
        "plant.mu=" + ",".join(levels),
        "--zip",
        "plant.mu2=" + half(levels),
        "--via",
        "launch",
        "--jobs",
        "2",
        "--out",
        out,
    ]


@pytest.fixture(scope="module")
def launch_sweep(tmp_path_factory) -> dict:
    """The :data:`LAUNCH_MU` sweep through the node suite, run once to its end (the default suite's;
    interrupting and resuming the three-level one is :func:`interrupted_sweep`'s, in make test-slow)."""
    out = tmp_path_factory.mktemp("launch_sweep")
    run_sweep(*launch_sweep_args(out, LAUNCH_MU))
    return {"out": out, "rows": by_mu(read_rows(out))}


@pytest.fixture(scope="module")
def interrupted_sweep(tmp_path_factory) -> dict:
    """:func:`launch_sweep_args`: SIGINT once the first run has finished and a later one has just
    taken its first step (so that a launch is certainly running, 1000 lock-step steps from its end),
    then the same command again (completes the rest), then once more (skips all). Wall times are
    printed, not asserted (docs/testing.md)."""
    out = tmp_path_factory.mktemp("interrupted_sweep")
    args = launch_sweep_args(out)
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    tic = time.monotonic()
    proc = subprocess.Popen(sweep_cmd(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        _wait(proc, lambda: completed(out), "finished run")
        first_done = time.monotonic() - tic
        old = {d.name for d in (out / "runs").iterdir() if _started(d)}

        def fresh() -> list[str]:
            return [d.name for d in (out / "runs").iterdir() if d.name not in old and _started(d)]

        _wait(proc, fresh, "run started after the first one finished")
        running = fresh()
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    ps = subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout
    interrupted = {
        "rc": proc.returncode,
        "stderr": stderr,
        "stop_s": time.monotonic() - tic - first_done,
        "done": completed(out),
        "first_done_s": first_done,
        "running": running,
        "left_behind": [line for line in ps.splitlines() if str(out) in line],
    }
    tic = time.monotonic()
    resumed = run_sweep(*args)
    resumed_s = time.monotonic() - tic
    csv_after_resume = (out / "sweep.csv").read_bytes()
    done_after_resume = completed(out)
    tic = time.monotonic()
    again = run_sweep(*args)
    again_s = time.monotonic() - tic
    print(
        f"launch sweep: first run finished after {first_done:.1f} s, stopped {interrupted['stop_s']:.1f} s after "
        f"it, resumed in {resumed_s:.1f} s, the re-run with nothing to do took {again_s:.1f} s"
    )
    return {
        "out": out,
        "interrupted": interrupted,
        "resumed": resumed,
        "resumed_s": resumed_s,
        "csv_after_resume": csv_after_resume,
        "done_after_resume": done_after_resume,
        "again": again,
        "again_s": again_s,
        "rows": by_mu(read_rows(out)),
    }


@pytest.mark.slow  # four node-suite launches (suite budget); make test-slow
def test_launch_sweep_interrupted_keeps_finished_runs_and_resumes(interrupted_sweep) -> None:
    launch_sweep = interrupted_sweep
    intr = launch_sweep["interrupted"]
    assert intr["rc"] == 130, intr["stderr"][-2000:]
    assert "interrupted" in intr["stderr"]
    assert 1 <= len(intr["done"]) < len(FAST_MU), intr["done"]
    # the running launches are stopped (SIGINT to each), not waited for: the one that had just
    # started stepping when the sweep got SIGINT did not finish
    for name in intr["running"]:
        assert name not in intr["done"], f"{name} was run to its end"
    # The resumed sweep reused exactly the runs finished before, without touching them.
    assert f"({len(intr['done'])} reused" in launch_sweep["resumed"].stdout
    after = launch_sweep["done_after_resume"]
    assert len(after) == len(FAST_MU)
    for name, mtime in intr["done"].items():
        assert after[name] == mtime, f"{name} was run again"
    assert intr["left_behind"] == [], "every launch and node of the interrupted runs has exited"


@pytest.mark.slow  # shares the interrupted_sweep fixture (four node-suite launches): make test-slow
def test_launch_sweep_rerun_skips_finished_runs(interrupted_sweep) -> None:
    """Nothing to run: only the tables and the figure (every run reused, no run directory touched)."""
    launch_sweep = interrupted_sweep
    assert f"{len(FAST_MU)}/{len(FAST_MU)} runs finished ({len(FAST_MU)} reused" in launch_sweep["again"].stdout
    assert (launch_sweep["out"] / "sweep.csv").read_bytes() == launch_sweep["csv_after_resume"]
    assert completed(launch_sweep["out"]) == launch_sweep["done_after_resume"]


def test_launch_sweep_outputs_one_row_per_level(launch_sweep) -> None:
    out, rows = launch_sweep["out"], launch_sweep["rows"]
    for name in ("sweep.csv", "sweep.md", "sweep.png"):
        assert (out / name).stat().st_size > 0
    assert sorted(r["plant.mu"] for r in rows) == sorted(LAUNCH_MU)
    assert [r["plant.mu2"] for r in rows] == half(LAUNCH_MU).split(",")  # zipped, not a second axis
    md = (out / "sweep.md").read_text().splitlines()
    assert len(md) == 2 + len(LAUNCH_MU) and "ANIS [95 % band]" in md[0]
    assert len(list((out / "runs").iterdir())) == len(LAUNCH_MU)


def test_launch_sweep_every_step_taken_and_nis_reported(launch_sweep) -> None:
    """Lock-step node suite: no missed step in any run. The NIS average and its 95 % χ² band are
    reported per run; on PyBullet they are not asserted (the filter's dynamic model does not match a
    physical plant: ANIS 3.2 at no slip, 50-450 while the wheels slip)."""
    for r in launch_sweep["rows"]:
        assert int(r["missed_steps"]) == 0, r
        anis, lo, hi = num(r, "anis"), num(r, "nis_lo"), num(r, "nis_hi")
        assert math.isfinite(anis) and 0 < lo < 5 < hi
        assert r["nis_in_band"] == str(lo <= anis <= hi)


def test_launch_sweep_less_grip_more_slip_and_worse_tracking(launch_sweep) -> None:
    """μ = 2 and 0.15 (:data:`LAUNCH_MU`), 10 s circle through the node suite (measured with 0.25
    between them: true whole-run slip 0.000 / 0.014 / 0.035, estimate 0.008 / 0.040 / 0.060, mean
    ‖e‖ 0.036 / 0.051 / 0.062 m; steady part: true 0.000, estimate 0.008 at every level). The
    three-level trend: :func:`test_launch_sweep_of_three_levels_less_grip_more_slip` (make test-slow)."""
    assert_friction_trends(launch_sweep["rows"], "circle, 10 s, launch")


@pytest.mark.slow  # the interrupted and resumed sweep's rows (FAST_MU): make test-slow
def test_launch_sweep_of_three_levels_less_grip_more_slip(interrupted_sweep) -> None:
    """The default suite's trend (:data:`LAUNCH_MU`) with the onset level μ = 0.25 between its ends."""
    assert_friction_trends(interrupted_sweep["rows"], "circle, 10 s, launch, three levels")


# --- the NIS average on the ODE plant, and Dask ------------------------------------------------------

# Constant slip from t = 0 on the ODE plant (noise-free dynamics, sensor noise std √1e-5 = the filter's
# R) with Q = 1e-9·I, i.e. the filter's process model matches the plant. E2's own Q = 1e-5·I is
# conservative on this plant (ANIS ≈ 2.8 against a band of about [4.9, 5.1]); a slip *profile* with
# steps (E2's) is not a random walk, so no Q matches it (Q = 1e-5 on the slip states: ANIS 5.14
# above the band; 1e-6: 6.4).
MATCHED_Q = "[" + ",".join(["1e-9"] * 7) + "]"
E2_Q = "[" + ",".join(["1e-5"] * 7) + "]"
ODE_ARGS = [
    E2,
    "--set",
    "duration=20",
    "--set",
    "plant.slip_left.times=[0.0]",
    "--set",
    "plant.slip_right.times=[0.0]",
    "--set-grid",
    "plant.slip_left.values=[0.0],[0.15],[0.3]",
    "--zip",
    "plant.slip_right.values=[0.0],[0.1],[0.2]",
    "--set-grid",
    f"estimator.q_diag={MATCHED_Q},{E2_Q}",
]


@pytest.fixture(scope="module")
def ode_sweep(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("ode_sweep")
    tic = time.monotonic()
    run_sweep(*ODE_ARGS, "--jobs", "2", "--out", out)
    return {"out": out, "rows": read_rows(out), "wall_s": time.monotonic() - tic}


def test_ode_nis_average_in_its_95_band_when_the_filter_matches_the_plant(ode_sweep) -> None:
    """Measured (20 s, seed 1): ANIS 4.92 in [4.86, 5.14] at every slip level with the matched Q;
    2.75-2.79 with E2's Q = 1e-5·I, below the band (a conservative filter). The steady slip estimate
    is within 1e-3 of the true constant slip."""
    rows = ode_sweep["rows"]
    assert len(rows) == 6
    for r in rows:
        anis, lo, hi = num(r, "anis"), num(r, "nis_lo"), num(r, "nis_hi")
        if r["estimator.q_diag"] == MATCHED_Q:
            assert lo <= anis <= hi, r
            assert r["nis_in_band"] == "True"
            true = {side: json.loads(r[f"plant.slip_{side}.values"])[0] for side in ("left", "right")}
            for side in ("left", "right"):
                assert abs(num(r, f"est_slip_steady_{side}") - true[side]) < 1e-3, r
        else:
            assert anis < lo, f"E2's Q is conservative on the noise-free ODE plant: {r}"


@pytest.mark.slow  # a Dask cluster start (suite budget); make test-slow
def test_dask_local_cluster_gives_the_same_table(ode_sweep, tmp_path) -> None:
    """The same ``--via sim`` sweep on a Dask ``LocalCluster`` (two worker processes, loopback):
    every column of sweep.csv but the wall time is identical."""
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        proc = run_sweep(*ODE_ARGS, "--scheduler", cluster.scheduler_address, "--out", tmp_path)
    assert "6/6 runs finished" in proc.stdout
    local, remote = ode_sweep["rows"], read_rows(tmp_path)
    assert [r["run"] for r in remote] == [r["run"] for r in local]
    for a, b in zip(local, remote, strict=True):
        assert {k: v for k, v in a.items() if k != "wall_s"} == {k: v for k, v in b.items() if k != "wall_s"}


def test_scheduler_refuses_launch_runs(tmp_path) -> None:
    proc = subprocess.run(
        sweep_cmd(
            TUNED,
            "--set-grid",
            "plant.mu=1,0.5",
            "--via",
            "launch",
            "--scheduler",
            "tcp://127.0.0.1:1",
            "--out",
            tmp_path,
        ),
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "only --via sim" in proc.stderr


def test_zip_needs_as_many_values_as_its_grid(tmp_path) -> None:
    proc = subprocess.run(
        sweep_cmd(TUNED, "--set-grid", "plant.mu=1,0.5", "--zip", "plant.mu2=0.5", "--out", tmp_path),
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "--zip" in proc.stderr and "1 values" in proc.stderr


def test_finished_run_of_another_sweep_is_not_reused(tmp_path) -> None:
    """Same --out, same grid, other --set: the finished run is refused, not silently reused."""
    args = [E2, "--set", "duration=0.5", "--set-grid", "seed=1", "--out", tmp_path]
    run_sweep(*args)
    proc = subprocess.run(sweep_cmd(*args[:2], "duration=0.6", *args[3:]), capture_output=True, text=True)
    assert proc.returncode == 2 and "other overrides" in proc.stderr


# --- the full sweep (make test-slow) ----------------------------------------------------------------

FULL_ARGS = [
    "--set-grid",
    "plant.mu=" + ",".join(FULL_MU),
    "--zip",
    "plant.mu2=" + half(FULL_MU),
    "--set-grid",
    "trajectory.shape=circle,line",
    "--zip",
    "trajectory.omega=0.2,0.0",
]


@pytest.fixture(scope="module")
def full_sweep(tmp_path_factory) -> dict:
    """Six levels × both report trajectories (circle v 0.8 ω 0.2, line v 0.8), E8's full 60 s,
    through the node suite; and, at the lowest level, the controller without slip compensation and
    with the true slip, beside the estimate."""
    out = tmp_path_factory.mktemp("full_sweep")
    tic = time.monotonic()
    steady = rh.set_args(*rh.NO_ACCIDENTAL_TIMEOUTS)
    run_sweep(TUNED, *steady, *FULL_ARGS, "--via", "launch", "--jobs", "2", "--out", out / "friction", timeout=3600)
    run_sweep(
        TUNED,
        *steady,
        "--set",
        f"plant.mu={FULL_MU[-1]}",
        "--set",
        f"plant.mu2={float(FULL_MU[-1]) / 2:g}",
        "--set-grid",
        "controller.slip_compensation=estimate,none,truth",
        "--set-grid",
        "trajectory.shape=circle,line",
        "--zip",
        "trajectory.omega=0.2,0.0",
        "--via",
        "launch",
        "--jobs",
        "2",
        "--out",
        out / "compensation",
        timeout=3600,
    )
    return {
        "friction": read_rows(out / "friction"),
        "compensation": read_rows(out / "compensation"),
        "wall_s": time.monotonic() - tic,
    }


@pytest.mark.slow
@pytest.mark.parametrize("shape", ["circle", "line"])
def test_full_sweep_less_grip_more_slip_and_worse_tracking(full_sweep, shape: str) -> None:
    """Measured in-process (60 s; the node suite agrees to the printed digits), μ = 100, 2, 0.3, 0.25,
    0.2, 0.15: circle true whole-run slip (L) 0.000, 0.000, 0.0001, 0.0023, 0.0028, 0.0056, estimate
    0.0078, 0.0078, 0.0078, 0.0130, 0.0135, 0.0163, mean ‖e‖ 0.0130 (three times), 0.0155, 0.0165,
    0.0172 m; line true 0.0001 (three times), 0.0033, 0.0045, 0.0071, mean ‖e‖ 0.0117 (three times),
    0.0131, 0.0136, 0.0151 m. The steady part (from 12 s) has zero true slip at every level."""
    rows = by_mu([r for r in full_sweep["friction"] if r["trajectory.shape"] == shape])
    assert [r["plant.mu"] for r in rows] == FULL_MU
    for r in rows:
        assert int(r["missed_steps"]) == 0, r
    assert_friction_trends(rows, f"{shape}, 60 s, launch")


def _compensation(full_sweep, shape: str) -> dict[str, float]:
    rows = [r for r in full_sweep["compensation"] if r["trajectory.shape"] == shape]
    for r in rows:
        assert int(r["missed_steps"]) == 0, r
    return {r["controller.slip_compensation"]: num(r, "e_mean") for r in rows}


@pytest.mark.slow
@pytest.mark.parametrize("shape", ["circle", "line"])
def test_full_sweep_compensation_does_not_help_on_coulomb_contact(full_sweep, shape: str) -> None:
    """At μ = 0.15 (60 s, measured in-process): mean ‖e‖ without compensation 0.0096 m (circle) /
    0.0083 m (line), with the estimate 0.0172 / 0.0151 m, with the true slip 0.0176 m (circle): on a
    rigid Coulomb contact the slip happens only while the wheel torque is saturated at start-up, and
    asking for ω_d/(1 − i) then spins the wheels further instead of adding traction. What holds is
    the opposite of the issue's "none ≥ 2× estimate" (see the xfail test below)."""
    e = _compensation(full_sweep, shape)
    assert e["none"] < e["estimate"], e
    if shape == "circle":
        assert e["truth"] >= e["none"], e


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="physically out of reach on PyBullet's Coulomb contact: without compensation "
    "the error at μ = 0.15 is 0.56× that with the estimate, not ≥ 2× (README, Friction sweep)",
)
def test_full_sweep_no_compensation_doubles_the_error(full_sweep) -> None:
    """The sweep's compensation target (README, Friction sweep), kept as a strict xfail so that a plant
    where it holds is noticed."""
    e = _compensation(full_sweep, "circle")
    assert e["none"] >= 2 * e["estimate"], e
