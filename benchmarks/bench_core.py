"""Core speed: the compiled filter step against FilterPy and against our numpy
reference, the E2 loop in-process, the whole ``slip-ukf-sim`` and ``slip-ukf-reestimate``
commands start to exit, and batched filter throughput, all measured in the same run.

    python benchmarks/bench_core.py [--steps N] [--repeat R]

Each figure is the best of R repeats (the machine may be shared: the minimum is the least
disturbed), and every ratio is taken between numbers of this one run. The commands run as
subprocesses of the installed console scripts, with the numba cache already warm (``make
setup`` compiles once per machine).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from slip_ukf_ros.app import sim
from slip_ukf_ros.app.sim import run_experiment
from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.compose.factory import robot_params
from slip_ukf_ros.core.angles import wrap_angle
from slip_ukf_ros.core.kalman import process_model
from slip_ukf_ros.core.model import model_force
from slip_ukf_ros.core.ukf import SlipUKF, UKFSettings

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_scaling import batched_throughput  # noqa: E402

E2 = Path(__file__).resolve().parents[1] / "params" / "e2_ode_alpha0001_bezier.yaml"


def _residual_z(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = a - b
    d[2] = wrap_angle(d[2])
    return d


def _time_steps(f, tau: np.ndarray, y: np.ndarray, steps: int, filterpy: bool, split: bool = False) -> float:
    """Seconds per predict+update; ``split`` reads the state between the two (the deferred predict
    then runs alone: two compiled calls a step instead of the fused one)."""
    tic = time.perf_counter()
    for k in range(1, steps + 1):
        if filterpy:
            f.predict(tau=tau[k - 1])
        else:
            f.predict(tau[k - 1], 0.01)
            if split:
                f.batch.x  # noqa: B018
        f.update(y[k])
    return (time.perf_counter() - tic) / steps


def time_filters(log, params, est: dict, steps: int, repeat: int) -> dict[str, float]:
    """Best seconds per predict+update: compiled, numpy reference and FilterPy, interleaved."""
    settings = UKFSettings(
        est["alpha"], est["beta"], est["kappa"], Q=np.diag(est["q_diag"]), R=np.diag(est["r_diag"]), slip_bounds=None
    )
    x0, P0 = np.asarray(est["x0"], dtype=float), np.diag(est["p0_diag"])
    tau = model_force(params, log.axle)
    best = {"compiled": np.inf, "split": np.inf, "numpy": np.inf, "filterpy": np.inf}
    for _ in range(repeat):
        for name in best:
            if name == "filterpy":
                f = UnscentedKalmanFilter(
                    7,
                    5,
                    0.01,
                    hx=lambda x: x[:5].copy(),
                    fx=lambda x, dt, tau: process_model(params, x, tau, dt),
                    points=MerweScaledSigmaPoints(7, est["alpha"], est["beta"], est["kappa"]),
                    residual_z=_residual_z,
                )
                f.x, f.P, f.Q, f.R = x0.copy(), P0.copy(), settings.Q, settings.R
                n = max(steps // 10, 100)
            else:
                f = SlipUKF(params, settings, x0, P0)
                f.batch.compiled = name != "numpy"
                n = steps
            best[name] = min(best[name], _time_steps(f, tau, log.measurement, n, name == "filterpy", name == "split"))
    return best


def _command(name: str) -> list[str]:
    exe = Path(sys.executable).with_name(name)
    return [str(exe)] if exe.exists() else [shutil.which(name) or name]


def time_command(argv: list[str], repeat: int, env: dict | None = None) -> float:
    """Best wall seconds from process start to exit."""
    best = np.inf
    for _ in range(repeat):
        tic = time.perf_counter()
        subprocess.run(argv, check=True, capture_output=True, env={**os.environ, **(env or {})})
        best = min(best, time.perf_counter() - tic)
    return best


def commands(tmp: Path, repeat: int) -> dict[str, float]:
    run = tmp / "run"
    sim = lambda out: [*_command("slip-ukf-sim"), str(E2), "--out", str(out), "--overwrite"]  # noqa: E731
    out = {
        "sim": time_command(sim(run), repeat),
        "sim_numpy": time_command(sim(tmp / "run_numpy"), 1, {"SLIP_UKF_JIT": "0"}),
    }
    reest = lambda o: [*_command("slip-ukf-reestimate"), str(run), str(E2), "--out", str(o), "--overwrite"]  # noqa: E731
    out["reestimate"] = time_command(reest(tmp / "re"), repeat)
    out["reestimate_numpy"] = time_command(reest(tmp / "re_numpy"), 1, {"SLIP_UKF_JIT": "0"})
    out["python_start"] = time_command([sys.executable, "-c", "import slip_ukf_ros.app.sim"], repeat)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="filter steps to time")
    parser.add_argument("--repeat", type=int, default=3, help="repeats of each figure (best taken)")
    args = parser.parse_args()
    config = load_config(E2)
    run_experiment(load_config(E2, ["duration=1.0"]))  # load the cached kernels first
    wall = min(run_experiment(config)[1]["timing"]["wall_s"] for _ in range(args.repeat))
    fused, sim.fused_loop = sim.fused_loop, lambda *a: None  # the per-step loop, for the ratio
    wall_steps = min(run_experiment(config)[1]["timing"]["wall_s"] for _ in range(args.repeat))
    sim.fused_loop = fused
    log, _ = run_experiment(config)
    t = time_filters(log, robot_params(config.shared), config.node("estimator"), args.steps, args.repeat)
    with tempfile.TemporaryDirectory() as tmp:
        c = commands(Path(tmp), args.repeat)
    # the fastest of several short runs: on a shared machine one burst of other work halves a run
    rate = max(batched_throughput(1000, 40) for _ in range(2 * args.repeat + 1))
    rate_split = max(batched_throughput(1000, 40, split=True) for _ in range(2 * args.repeat + 1))
    rate_np = batched_throughput(1000, 20, compiled=False)
    print(f"load average at the end: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores\n")
    print("| figure | value | target | ratio to target |")
    print("|---|---|---|---|")
    print(f"| UKF step (predict+update), compiled, fused in one call | {t['compiled'] * 1e6:.1f} µs | | |")
    print(f"| UKF step, compiled, predict and update as two calls | {t['split'] * 1e6:.1f} µs | | |")
    print(f"| UKF step, numpy reference | {t['numpy'] * 1e6:.1f} µs | | |")
    print(f"| UKF step, FilterPy | {t['filterpy'] * 1e6:.1f} µs | | |")
    fp = t["filterpy"] / t["compiled"]
    ref = t["filterpy"] / t["numpy"]
    print(f"| FilterPy / compiled | {fp:.1f}× (numpy reference {ref:.1f}×) | ≥ 50× | {fp / 50:.2f} |")
    print(
        f"| E2 100 s loop in-process (plant, filter, controller), fused in one compiled call | {wall:.3f} s "
        f"= {100 / wall:.0f}× real time | | |"
    )
    print(
        f"| the same loop step by step (compiled steps; fused off) | {wall_steps:.3f} s = {100 / wall_steps:.0f}× "
        f"real time (fused {wall_steps / wall:.0f}× faster) | | |"
    )
    print(
        f"| whole `slip-ukf-sim` E2 100 s, start to exit | {c['sim']:.2f} s = {100 / c['sim']:.0f}× real time "
        f"(SLIP_UKF_JIT=0: {c['sim_numpy']:.2f} s) | ≥ 100× | {100 / c['sim'] / 100:.2f} |"
    )
    print(
        f"| `slip-ukf-reestimate` of that run, start to exit | {c['reestimate']:.2f} s "
        f"(SLIP_UKF_JIT=0: {c['reestimate_numpy']:.2f} s) | ≤ 0.5 s | {0.5 / c['reestimate']:.2f} |"
    )
    print(f"| python start + `import slip_ukf_ros.app.sim` (in both commands) | {c['python_start']:.2f} s | | |")
    print(
        f"| batched UKF, N = 1000, compiled | {rate:,.0f} filter-steps/s (predict and update as two calls "
        f"{rate_split:,.0f}; numpy {rate_np:,.0f}) | ≥ 1,000,000 | {rate / 1e6:.2f} |"
    )


if __name__ == "__main__":
    main()
