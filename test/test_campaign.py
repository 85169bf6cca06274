"""``slip-ukf-campaign``: the same table on the local pool and on a real Dask cluster of two workers,
a draw that diverges, a draw that raises, a draw that times out, SIGKILL and resume, kept bags,
the reproduce command.

The campaigns are small (a few draws of a few seconds of simulated time); the throughput of the
shipped campaigns is benchmarks/bench_campaign.py's.
"""

from __future__ import annotations

import json
import math
import os
import shlex
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from conftest import PARAMS

from slip_ukf_ros.app.campaign import cli, engine
from slip_ukf_ros.app.campaign.spec import load_spec
from slip_ukf_ros.app.campaign.tables import table_rows, write_parquet, write_summary
from slip_ukf_ros.app.campaign.worker import DrawTask
from slip_ukf_ros.base.config import load_config

E2 = PARAMS / "e2_ode_alpha0001_bezier.yaml"
E9 = PARAMS / "e9_creep_incline_circle.yaml"
#: columns that are wall-clock figures or name the process, not results of the draw
NOT_RESULTS = ("wall_s", "worker", "timing.wall_s", "timing.real_time_factor", "timing.ukf_step_us_median")
#: k4 = k5 = 1e300 with the torque limits at 1e300 (grid point 1): the run diverges at its first
#: step (the plant's position 4e292 m), the other grid point is E2's gains and limit
ODE_SPEC = f"""
base: {E2}
draws: 3
seed: 11
set: {{duration: 4.0}}
parameters:
  controller.k4: {{grid: [10.0, 1.0e300],
                  zip: {{controller.k5: [10.0, 1.0e300], plant.effort_limit: [1.0e6, 1.0e300]}}}}
  "plant.slip_left.values[2,3]": {{uniform: [0.0, 0.4]}}
  "plant.measurement_noise_std[3,4]": {{log_uniform: [1.0e-3, 1.0e-2]}}
  trajectory.shape: {{choice: [circle, figure8]}}
"""
BULLET_SPEC = f"""
base: {E9}
draws: 2
seed: 5
set: {{duration: 1.5}}
parameters:
  plant.mu: {{uniform: [0.3, 1.0]}}
  plant.payload_mass: {{normal: [5.0, 3.0], clip: [0.0, 20.0]}}
"""


def write(tmp: Path, name: str, text: str) -> Path:
    path = tmp / name
    path.write_text(textwrap.dedent(text))
    return path


def campaign(*args: str | Path, check: bool = True, timeout: float = 900) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "slip_ukf_ros.app.campaign.cli", *map(str, args), "--quiet"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if check:
        assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def campaigns(*arglists: list[str | Path]) -> None:
    """Several campaigns at once (each command to its end, exit 0)."""
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "slip_ukf_ros.app.campaign.cli", *map(str, args), "--quiet"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for args in arglists
    ]
    for proc in procs:
        _, err = proc.communicate(timeout=900)
        assert proc.returncode == 0, err[-3000:]


def rows(out: Path) -> list[dict]:
    return pq.read_table(out / "draws.parquet").to_pylist()


def same(a: object, b: object) -> bool:
    """Equal, NaN equal to NaN (bit for bit otherwise: floats compare exactly)."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def assert_same_tables(a: list[dict], b: list[dict]) -> None:
    assert [r["draw"] for r in a] == [r["draw"] for r in b]
    for x, y in zip(a, b, strict=True):
        assert set(x) == set(y) and {"timing.wall_s", "consistency.anis"} <= set(x)
        diff = {k: (x[k], y[k]) for k in x if k not in NOT_RESULTS and not same(x[k], y[k])}
        assert not diff, f"draw {x['draw']}: {diff}"


@pytest.fixture(scope="module")
def specs(tmp_path_factory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("specs")
    return {"ode": write(tmp, "ode.yaml", ODE_SPEC), "bullet": write(tmp, "bullet.yaml", BULLET_SPEC)}


@pytest.fixture(scope="module")
def local(specs, tmp_path_factory) -> dict[str, Path]:
    """Both campaigns on local pools (the ODE one of two workers, keeping its worst bag; the
    PyBullet one of one worker), at the same time."""
    tmp = tmp_path_factory.mktemp("local")
    campaigns(
        [specs["ode"], "--out", tmp / "ode", "--workers", "2", "--keep-bags", "worst:1"],
        [specs["bullet"], "--out", tmp / "bullet", "--workers", "1"],
    )
    return {"ode": tmp / "ode", "bullet": tmp / "bullet"}


def test_dask_cluster_of_two_workers_gives_the_same_table(specs, local, tmp_path) -> None:
    """A real Dask LocalCluster (two worker processes on loopback, started here): every column but
    the wall times and the worker's name is identical to the local pool's, ODE and PyBullet draws."""
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        campaigns(
            *(
                [specs[name], "--out", tmp_path / name, "--cluster", cluster.scheduler_address]
                for name in ("ode", "bullet")
            )
        )
    for name in ("ode", "bullet"):
        remote = rows(tmp_path / name)
        assert_same_tables(rows(local[name]), remote)
        assert {r["worker"] for r in remote}.isdisjoint({r["worker"] for r in rows(local[name])})


def test_a_diverged_draw_is_a_row_with_where_and_why(local) -> None:
    """The k4 = k5 = 1e300 draws run away at their first step: rows ``diverged`` with the reason
    and the time, their drawn parameters, figures of the run up to the divergence (finite), left
    out of the quantiles; the other draws complete."""
    table = rows(local["ode"])
    assert len(table) == 6 and [r["draw"] for r in table] == list(range(6))
    failed = [r for r in table if r["status"] != "ok"]
    assert [r["draw"] for r in failed] == [3, 4, 5]  # the k4 = 1e300 grid point
    for r in failed:
        assert r["status"] == "diverged", r
        assert r["error"].startswith("diverged at t = 0.010 s (step 1): true position ran away"), r["error"]
        assert r["divergence.step"] == 1 and r["divergence.t"] == pytest.approx(0.01)
        assert r["controller.k4"] == r["controller.k5"] == r["plant.effort_limit"] == 1e300
        assert r["trajectory.shape"] in ("circle", "figure8")
        assert math.isfinite(r["tracking_error.max"])  # rows 0 … k − 1 only: no inf scored
    for r in table:
        if r["status"] == "ok":
            assert r["error"] is None and r["tracking_error.mean"] < 0.5 and r["steps"] == 400
            assert r["divergence.step"] is None
    # repeat r draws the same random values at every grid point (paired comparisons)
    for r in range(3):
        assert table[r]["plant.slip_left.values[2,3]"] == table[r + 3]["plant.slip_left.values[2,3]"]
        assert table[r]["seed"] == table[r + 3]["seed"]
    summary = json.loads((local["ode"] / "summary.json").read_text())
    assert summary["ok"] == 3 and summary["diverged"] == 3 and summary["error"] == 0
    assert summary["success_rate"] == 0.5 and summary["quantiles"]["tracking_error.max"]["n"] == 3
    assert [w["draw"] for w in summary["worst"][:3]] == [3, 4, 5]
    assert "3 diverged" in (local["ode"] / "summary.md").read_text()
    assert (local["ode"] / "figures.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


#: grid point 1: k1 = −1, out of the schema's range (0, inf]; grid point 2: 1000 s through the
#: per-step loop (the NIS gate on), some 10 s of wall time, with a timeout of 2 s
FAILING_SPEC = f"""
base: {E2}
draws: 1
seed: 4
timeout: 2
parameters:
  controller.k1: {{grid: [1.0, -1.0, 1.0, 1.0], zip: {{duration: [2.0, 2.0, 1000.0, 3.0],
                                                    estimator.nis_gate: [0.0, 0.0, 0.999999, 0.0]}}}}
  "plant.slip_left.values[2,3]": {{uniform: [0.0, 0.4]}}
"""


def test_a_draw_that_raises_or_times_out_is_a_row_with_its_error(tmp_path, capsys) -> None:
    """The command refuses a campaign with a draw out of its parameter's range before anything runs;
    run anyway on the engine's pool of two worker processes (the command's code, validation left
    out), that draw raises in its worker (ConfigError) and the 1000 s draw is stopped at its
    timeout: rows with their errors and drawn parameters, and the two other draws complete."""
    spec_path = write(tmp_path, "failing.yaml", FAILING_SPEC)
    assert cli.main([str(spec_path), "--out", str(tmp_path / "refused")]) == 2
    assert "draw 1" in capsys.readouterr().err and not (tmp_path / "refused").exists()
    spec = load_spec(spec_path, validate=False)
    results: dict[int, dict] = {}
    engine.run_local(
        [DrawTask.of(spec, k) for k in range(spec.total)], 2, lambda row: results.setdefault(row["draw"], row)
    )
    write_parquet(table_rows(spec, results), tmp_path / "draws.parquet")
    write_summary(spec, table_rows(spec, results), spec.rank_by, tmp_path)
    table = rows(tmp_path)
    assert [r["status"] for r in table] == ["ok", "error", "timeout", "ok"], [r["error"] for r in table]
    raised, stopped = table[1], table[2]
    assert raised["error"].startswith("ConfigError: ") and "controller.k1: -1.0 is out of range" in raised["error"]
    assert raised["controller.k1"] == -1.0 and 0.0 <= raised["plant.slip_left.values[2,3]"] <= 0.4
    assert stopped["error"].startswith("stopped at t = ") and "timeout 2 s" in stopped["error"]
    assert stopped["duration"] == 1000.0 and stopped["estimator.nis_gate"] == 0.999999
    t_stop = float(stopped["error"].split()[4])
    assert 0.0 <= t_stop < 1000.0  # under load the 2 s can pass before the first step
    for r in (raised, stopped):
        assert r["tracking_error.mean"] is None and r["draw"] in (1, 2)
    assert [r["steps"] for r in (table[0], table[3])] == [200, 300]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert (summary["ok"], summary["error"], summary["timeout"]) == (2, 1, 1)
    assert [w["draw"] for w in summary["worst"][:2]] == [1, 2]


def test_pybullet_draws_run_with_their_drawn_parameters(local) -> None:
    table = rows(local["bullet"])
    assert [r["status"] for r in table] == ["ok", "ok"] and all(r["backend"] == "pybullet" for r in table)
    assert all(0.3 <= r["plant.mu"] <= 1.0 and 0.0 <= r["plant.payload_mass"] <= 20.0 for r in table)
    assert table[0]["plant.mu"] != table[1]["plant.mu"]


def test_worst_draw_command_reproduces_its_row_and_its_kept_bag(local, tmp_path) -> None:
    """The summary's command for the worst successful draw, run as slip-ukf-sim, gives the row's
    figures; --keep-bags wrote that draw's bag (read back with the mcap reader)."""
    from mcap.reader import make_reader

    summary = json.loads((local["ode"] / "summary.json").read_text())
    worst = next(w for w in summary["worst"] if w["status"] == "ok")
    row = next(r for r in rows(local["ode"]) if r["draw"] == worst["draw"])
    argv = shlex.split(worst["command"])
    assert argv[0] == "slip-ukf-sim"
    argv[argv.index("--out") + 1] = str(tmp_path / "again")
    cmd = [sys.executable, "-m", "slip_ukf_ros.app.sim", *argv[1:], "--quiet"]
    subprocess.run(cmd, check=True, capture_output=True)
    again = json.loads((tmp_path / "again" / "metrics.json").read_text())
    assert again["tracking_error"]["mean"] == row["tracking_error.mean"]
    assert again["slip_rmse"]["left"] == row["slip_rmse.left"]
    kept = local["ode"] / "bags" / f"draw_{worst['draw']:06d}"
    assert json.loads((kept / "metrics.json").read_text())["tracking_error"] == again["tracking_error"]
    with (kept / "run.mcap").open("rb") as f:
        topics = {channel.topic for _, channel, _ in make_reader(f).iter_messages(topics=["/odom", "/slip_ukf/slip"])}
    assert topics == {"/odom", "/slip_ukf/slip"}
    assert sorted(p.name for p in (local["ode"] / "bags").iterdir()) == [kept.name]


def test_drawn_configuration_is_what_the_set_overrides_give(specs) -> None:
    """A draw's configuration (the base file read once, the settings applied) is the one
    ``load_config(base, overrides)`` makes of its ``--set`` texts, and draw k is the same however
    many draws came before it."""
    spec = load_spec(specs["ode"])
    base = spec.base_file()
    for k in reversed(range(spec.total)):
        draw = spec.draw(k)
        assert spec.config(draw, base).as_dict() == load_config(spec.base, draw.overrides).as_dict()
    assert load_spec(specs["ode"]).draw(4) == spec.draw(4)


def test_sigkill_halfway_then_resume_does_every_draw_exactly_once(tmp_path) -> None:
    """SIGKILL the command once some draws are journaled; its workers die with it; the same
    command again runs only the others: every draw once in the journal and the table, and the
    draws journaled before the kill are the first run's (not redone)."""
    spec = write(
        tmp_path,
        "kill.yaml",
        f"""
        base: {E2}
        draws: 12
        seed: 3
        set: {{duration: 2.0}}
        parameters:
          "plant.slip_right.values[2,3]": {{uniform: [0.0, 0.3]}}
        """,
    )
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "slip_ukf_ros.app.campaign.cli", str(spec), "--out", str(out)]
    cmd += ["--workers", "2", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    journal = out / "journal.jsonl"
    deadline = time.monotonic() + 600  # a hang guard, not a bound
    try:
        while not journal.exists() or len(journal.read_bytes().splitlines()) < 4:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "hang guard: no draws journaled in 10 minutes"
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
    first = [json.loads(line) for line in journal.read_bytes().splitlines()]
    assert 4 <= len(first) < 12, f"{len(first)} draws journaled before the kill"
    workers = {int(r["worker"].rsplit(":", 1)[1]) for r in first}
    while any(_alive(pid) for pid in workers):  # PR_SET_PDEATHSIG: the pool dies with the command
        assert time.monotonic() < deadline, f"workers {workers} outlived the killed campaign"
        time.sleep(0.05)
    resumed = campaign(spec, "--out", out, "--workers", "2")
    assert f"{12 - len(first)} run now" in resumed.stdout and f"{len(first)} from before" in resumed.stdout
    lines = [json.loads(line) for line in journal.read_bytes().splitlines()]
    assert sorted(r["draw"] for r in lines) == list(range(12))
    table = rows(out)
    assert [r["draw"] for r in table] == list(range(12)) and all(r["status"] == "ok" for r in table)
    by_draw = {r["draw"]: r for r in table}
    for r in first:
        assert by_draw[r["draw"]]["worker"] == r["worker"] and by_draw[r["draw"]]["wall_s"] == r["wall_s"]
    again = campaign(spec, "--out", out, "--workers", "2")
    assert "0 run now" in again.stdout and len(journal.read_bytes().splitlines()) == 12


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return not Path(f"/proc/{pid}/stat").read_text().split()[2] == "Z"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("base: nowhere.yaml\ndraws: 2\nseed: 1\nparameters: {seed: {grid: [1]}}", "no such parameter file"),
        (
            f"base: {E2}\ndraws: 2\nseed: 1\nparameters: {{plant.mu: {{uniform: [0.1, 1.0]}}}}",
            "no effect on backend ode",
        ),
        (f"base: {E2}\ndraws: 2\nseed: 1\nparameters: {{plant.muu: {{uniform: [0.1, 1.0]}}}}", "unknown parameter"),
        (f"base: {E2}\ndraws: 2\nseed: 1\nparameters: {{controller.k1: {{gauss: [1, 2]}}}}", "KIND one of"),
        (f"base: {E2}\ndraws: 2\nseed: 1\nparameters: {{controller.k1: {{uniform: [2, 1]}}}}", "lo <= hi"),
        (f"base: {E2}\ndraws: 0\nseed: 1\nparameters: {{controller.k1: {{uniform: [1, 2]}}}}", "draws: expected"),
        (f"base: {E2}\ndraws: 2\nparameters: {{controller.k1: {{uniform: [1, 2]}}}}", "seed: expected"),
        (f"base: {E2}\ndraws: 2\nseed: 1\nparameters: {{controller.k1: {{uniform: [-2, -1]}}}}", "out of range"),
        (
            f"base: {E2}\ndraws: 2\nseed: 1\nparameters: {{'plant.measurement_noise_std[7]': {{uniform: [0, 1]}}}}",
            "index 7 out of range",
        ),
        (
            f"base: {E2}\ndraws: 2\nseed: 1\nparameters: {{plant.mu2: {{grid: [1, 2], zip: {{plant.mu: [1]}}}}}}",
            "1 values, but the grid has 2",
        ),
        (f"base: {E2}\nseed: 1\ndraws: 1\nextra: 3\nparameters: {{seed: {{grid: [1]}}}}", "unknown key 'extra'"),
    ],
)
def test_bad_spec_is_one_line_and_exit_2(tmp_path, capsys, text: str, message: str) -> None:
    assert cli.main([str(write(tmp_path, "bad.yaml", text)), "--out", str(tmp_path / "out")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("slip-ukf-campaign: error:") and message in lines[0], lines
    assert not (tmp_path / "out").exists()


def test_out_of_another_campaign_is_refused(specs, local, capsys) -> None:
    assert cli.main([str(specs["bullet"]), "--out", str(local["ode"])]) == 2
    assert "another SPEC" in capsys.readouterr().err


def test_keep_bags_and_workers_options_are_checked(specs, tmp_path, capsys) -> None:
    for args, message in (
        (["--keep-bags", "best:3"], "worst:N"),
        (["--workers", "0"], "at least 1"),
        (["--workers", "2", "--cluster", "tcp://127.0.0.1:1"], "give one of them"),
    ):
        assert cli.main([str(specs["ode"]), "--out", str(tmp_path / "x"), *args]) == 2
        assert message in capsys.readouterr().err
