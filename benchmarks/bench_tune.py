"""Tuning Q and R: the 12 diagonal entries fitted on a 100 s E2 run (target <= 30 s on
2 cores), the cost of one pass against the number of candidates, and scipy.optimize's
Nelder-Mead and Powell on the same objective (one candidate per pass, as they evaluate).

    python benchmarks/bench_tune.py [--duration 100] [--scipy-evals 60]

All numbers are measured in this run; under load compare the ratios, not the seconds.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from slip_ukf_ros.analysis import series as ser
from slip_ukf_ros.analysis import tune as tu
from slip_ukf_ros.analysis.inputs import READ_TOPICS, estimator_inputs
from slip_ukf_ros.app.sim import main as sim_main
from slip_ukf_ros.base.config import load_config

E2 = Path(__file__).resolve().parents[1] / "params" / "e2_ode_alpha0001_bezier.yaml"
LAYOUT = tu.Layout(("estimator.q_diag", "estimator.r_diag"))


def record(duration: float, out: Path) -> Path:
    assert sim_main([str(E2), "--set", f"duration={duration}", "--out", str(out)]) == 0
    return out


def pass_cost(objective: tu.Objective, start: np.ndarray, sizes: list[int]) -> list[tuple[int, float]]:
    """(candidates, seconds per pass) on the objective's fit steps."""
    rng = np.random.default_rng(0)
    out = []
    for n in sizes:
        theta = start + rng.normal(0, 0.5, (n, len(start)))
        tic = time.perf_counter()
        objective(theta)
        out.append((n, time.perf_counter() - tic))
    return out


def scipy_run(objective: tu.Objective, start: np.ndarray, method: str, evals: int) -> tuple[float, float, int]:
    """(best ℓ, wall s, evaluations) of scipy.optimize.minimize(−ℓ) from the coarse grid's best."""
    from scipy.optimize import minimize

    seen = []

    def f(theta: np.ndarray) -> float:
        value = float(objective(theta[None])[0])
        seen.append(value)
        return -value if np.isfinite(value) else 1e300

    tic = time.perf_counter()
    options = {"maxfev": evals} if method == "Nelder-Mead" else {"maxfev": evals, "maxiter": evals}
    minimize(
        f, start, method=method, bounds=[tu.LOG_BOUNDS] * len(start) if method == "Powell" else None, options=options
    )
    return max(seen), time.perf_counter() - tic, len(seen)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=100.0)
    parser.add_argument("--scipy-evals", type=int, default=60)
    parser.add_argument("--skip-scipy", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        run = record(args.duration, Path(tmp) / "e2")
        tic = time.perf_counter()
        inputs = estimator_inputs(ser.read_run(ser.locate(run).bag, READ_TOPICS))
        t_read = time.perf_counter() - tic
    config = load_config(E2)
    fit = int(round(0.7 * inputs.steps))
    start = LAYOUT.start(config)
    print(f"E2 {args.duration:g} s: {inputs.steps} steps ({fit} fitted), read {t_read:.2f} s\n")
    print("| search | passes | candidates | best fit ℓ (nats) | gain over the file | wall s |")
    print("|---|---|---|---|---|---|")
    timings, cpu = {}, 0.0
    for jobs in (2, 1):
        with tu.Objective(inputs, config, LAYOUT, fit, jobs=jobs) as ours:
            tic, cpu0 = time.perf_counter(), time.process_time()
            result = tu.search(ours, start, LAYOUT)
            timings[jobs], cpu = time.perf_counter() - tic, time.process_time() - cpu0
        print(
            f"| grid + batched Newton (slip-ukf-tune --jobs {jobs}) | {result.passes} | {result.candidates} | "
            f"{result.value:.1f} | {result.value - result.start_value:.1f} | {timings[jobs]:.1f} |",
            flush=True,
        )
    t_ours = timings[2]
    grid = ours.history[0]
    g0 = grid[0][int(np.argmax(grid[1]))]  # scipy starts from the coarse grid's best, as ours refines it
    for method in () if args.skip_scipy else ("Nelder-Mead", "Powell"):
        obj = tu.Objective(inputs, config, LAYOUT, fit)
        best, wall, n = scipy_run(obj, g0, method, args.scipy_evals)
        print(
            f"| coarse grid + scipy {method} ({n} evaluations) | {n} | {n} | {best:.1f} | "
            f"{best - result.start_value:.1f} | {wall:.1f} |"
        )
    print(
        f"\ntarget: 12 numbers on a 100 s run <= 30 s on 2 cores: {t_ours:.1f} s with 2 jobs "
        f"({'met' if t_ours <= 30 else 'missed'} in this run), 1 job / 2 jobs = {timings[1] / t_ours:.2f}; "
        f"CPU time of the 1-job search {cpu:.1f} s (its wall time on an idle core)\n"
    )
    print("| candidates per pass | s per pass | s per candidate | relative to 1 |")
    print("|---|---|---|---|")
    costs = pass_cost(tu.Objective(inputs, config, LAYOUT, fit), start, [1, 7, 25, 49, 91])
    for n, t in costs:
        print(f"| {n} | {t:.2f} | {t / n:.3f} | {t / costs[0][1]:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
