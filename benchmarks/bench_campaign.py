"""Campaign throughput: the shipped campaigns on the local pool (targets: 1000 E2 draws, ODE plant,
100 s each, in ≤ 60 s wall on 2 cores; PyBullet E9 draws at ≥ 40× real time per core, summed
over the workers).

For each campaign, ``slip-ukf-campaign SPEC --workers N`` runs as a subprocess (python start,
imports, the workers' start and warm-up, every draw, the table, summary and figures); printed:
its wall time, the draws per second, the real-time factor per core (simulated s of the successful
draws / wall s / workers), the CPU seconds of the command and its workers (and the wall time they
mean on idle cores: CPU s / workers), the loop's own median real-time factor, and against a baseline
measured in the same run: the same number of draws run one after another in one warmed-up
process (``worker.run_draw``), divided by the worker count (the ideal wall time of a pool with no
overhead): engine efficiency = ideal / measured. The load average (1 min) is printed at the start
and the end of each; nothing is asserted. First, where a draw's time goes: a cProfile of draws in
one warmed-up process (E2: ``--baseline-draws`` draws; E9: one 20 s draw), its own time grouped
into the simulation, Bullet's ``stepSimulation`` and other calls, our plant Python, scoring, the
divergence scan and the campaign's own configuration and row (``--profile-only``: just that).

    .venv/bin/python benchmarks/bench_campaign.py [--workers 2] [--e2-draws 1000] [--e9-draws 8]
        [--baseline-draws 40] [--profile-only]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import bench_bullet  # this folder: the PyBullet call counter
import pybullet

ROOT = Path(__file__).resolve().parents[1]
E2 = ROOT / "params" / "campaign_e2.yaml"
E9 = ROOT / "params" / "campaign_e9.yaml"
E2_TARGET_S = 60.0  # 1000 draws
E9_TARGET_RTF = 40.0  # per core


def load() -> float:
    return os.getloadavg()[0]


def baseline_s(spec_path: Path, draws: int) -> float:
    """Mean wall s of one draw, run one after another in this (warmed-up) process."""
    from slip_ukf_ros.app.campaign.spec import load_spec
    from slip_ukf_ros.app.campaign.worker import DrawTask, init_worker, run_draw

    spec = load_spec(spec_path, validate=False)
    init_worker(DrawTask.of(spec, 0))
    tic = time.perf_counter()
    for k in range(draws):
        run_draw(DrawTask.of(spec, k))
    return (time.perf_counter() - tic) / draws


def run_campaign(spec: Path, draws: int, workers: int, out: Path) -> dict:
    """The command's wall and CPU seconds and its rows (from the journal)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load0, tic = load(), time.perf_counter()
    cmd = [
        sys.executable,
        "-m",
        "slip_ukf_ros.app.campaign.cli",
        str(spec),
        "--out",
        str(out),
        "--workers",
        str(workers),
        "--limit",
        str(draws),
        "--quiet",
    ]
    subprocess.run(cmd, check=True, capture_output=True)
    wall = time.perf_counter() - tic
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    rows = [json.loads(line) for line in (out / "journal.jsonl").read_text().splitlines()]
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall": wall, "cpu": cpu, "rows": rows, "load": (load0, load())}


def report(name: str, spec: Path, draws: int, workers: int, duration: float, base: float, tmp: Path) -> dict:
    r = run_campaign(spec, draws, workers, tmp / name)
    ok = [x for x in r["rows"] if x["status"] == "ok"]
    rtf = len(ok) * duration / r["wall"] / workers
    ideal = base * draws / workers
    print(
        f"\n{name}: {draws} draws of {duration:g} s on {workers} workers ({len(ok)} ok); "
        f"load average {r['load'][0]:.2f} -> {r['load'][1]:.2f} on {os.cpu_count()} cores"
    )
    print("| figure | value |\n|---|---|")
    print(f"| command wall s | {r['wall']:.1f} |")
    print(f"| draws per s | {draws / r['wall']:.1f} |")
    print(f"| real-time factor per core | {rtf:.1f}× |")
    print(f"| CPU s (command + workers) | {r['cpu']:.1f} ({r['cpu'] / draws * 1e3:.0f} ms per draw) |")
    print(f"| CPU-bound wall s (CPU s / workers: the wall time on idle cores) | {r['cpu'] / workers:.1f} |")
    print(f"| CPU real-time factor per core (simulated s / CPU s) | {len(ok) * duration / r['cpu']:.1f}× |")
    loop = sorted(x["timing.real_time_factor"] for x in ok)
    print(f"| the loop alone, median real-time factor (metrics.json timing) | {loop[len(loop) // 2]:.1f}× |")
    print(f"| baseline: one draw in a warm process | {base * 1e3:.0f} ms wall |")
    print(f"| ideal pool wall s (baseline × draws / workers) | {ideal:.1f} |")
    print(f"| engine efficiency (ideal / measured) | {ideal / r['wall']:.2f} |")
    return {"wall": r["wall"], "rtf": rtf, "cpu_wall": r["cpu"] / workers, "cpu_rtf": len(ok) * duration / r["cpu"]}


#: where a draw's time goes: (label, test on cProfile's (file, function name)), first match wins
PARTS = (
    ("Bullet stepSimulation", lambda f, n: "stepSimulation" in n),
    ("other PyBullet calls (reads, forces, torques)", lambda f, n: "pybullet" in n or f == "pybullet"),
    ("creep contact (plants/contact.py)", lambda f, n: f.endswith("plants/contact.py")),
    ("PyBullet plant, our Python (sensing, sub-step loop, tow)", lambda f, n: "/plants/" in f),
    ("ODE closed loop, compiled (the simulation)", lambda f, n: f.endswith("jit/closed_loop.py")),
    (
        "scoring (metrics.json)",
        lambda f, n: any(x in f for x in ("analysis/", "core/scoring", "core/metrics", "linalg")),
    ),
    ("divergence scan", lambda f, n: f.endswith("core/divergence.py")),
    ("filter, controller, per-step loop", lambda f, n: "/core/" in f or "jit" in f),
    (
        "configuration, draw, row",
        lambda f, n: any(
            x in f for x in ("slip_ukf_ros/app/campaign/", "slip_ukf_ros/config", "param_file", "factory")
        ),
    ),
)


@contextlib.contextmanager
def bullet_calls_wrapped(wrap: Callable[[str, functools.partial], Callable]) -> Iterator[None]:
    """Every PyBullet plant built inside has its bound pybullet calls (``functools.partial`` of a
    pybullet function, on the plant and its contact model) replaced by ``wrap(name, call)``."""
    from slip_ukf_ros.plants import bullet

    real_bind_world = bullet.BulletPlant.bind_world

    def bind_world(self: Any, rb: int) -> None:
        real_bind_world(self, rb)
        for owner in (self, getattr(self, "contact", None)):
            for attr, fn in list(vars(owner).items()) if owner is not None else []:
                if isinstance(fn, functools.partial) and getattr(pybullet, fn.func.__name__, None) is fn.func:
                    setattr(owner, attr, wrap(fn.func.__name__, fn))

    inherited = "bind_world" not in vars(bullet.BulletPlant)  # from plants/bullet_build.py's mixin
    bullet.BulletPlant.bind_world = bind_world
    try:
        yield
    finally:
        if inherited:
            del bullet.BulletPlant.bind_world
        else:
            bullet.BulletPlant.bind_world = real_bind_world


def _tasks(spec_path: Path, draws: int, duration: float | None) -> list:
    from slip_ukf_ros.app.campaign.spec import load_spec
    from slip_ukf_ros.app.campaign.worker import DrawTask, init_worker

    spec = load_spec(spec_path, validate=False)
    tasks = [DrawTask.of(spec, k) for k in range(draws)]
    if duration is not None:
        tasks = [dataclasses.replace(t, settings=(*t.settings, ("duration", duration))) for t in tasks]
    init_worker(tasks[0])
    return tasks


def named(_name: str, fn: functools.partial) -> Callable:
    """``fn``'s builtin called from Python code, so that cProfile records it by name."""
    func, head, keywords = fn.func, fn.args, fn.keywords

    def call(*args: Any, **kwargs: Any) -> Any:
        return func(*head, *args, **keywords, **kwargs)

    return call


def draw_profile(spec_path: Path, draws: int, duration: float | None = None) -> None:
    """cProfile of ``draws`` draws in one warmed-up process, own time grouped by :data:`PARTS`
    (cProfile's own cost inflates the Python parts against the compiled and C ones)."""
    import cProfile
    import pstats

    from slip_ukf_ros.app.campaign.worker import run_draw

    tasks = _tasks(spec_path, draws, duration)
    cpu0 = time.process_time()
    prof = cProfile.Profile()
    with bullet_calls_wrapped(named):
        prof.enable()
        for t in tasks:
            run_draw(t)
        prof.disable()
    cpu = time.process_time() - cpu0
    groups: dict[str, float] = {}
    for (file, _, name), (_, _, tottime, _, _) in pstats.Stats(prof).stats.items():  # type: ignore[attr-defined]
        label = next((lb for lb, test in PARTS if test(file, name)), "the rest (interpreter, numpy glue)")
        groups[label] = groups.get(label, 0.0) + tottime
    total = sum(groups.values())
    print(
        f"\nwhere a draw's time goes: {spec_path.name}, {draws} draws in one process, cProfile own time "
        f"({cpu / draws * 1e3:.0f} ms CPU a draw profiled; load {load():.2f})\n"
    )
    print("| part | share |\n|---|---|")
    for label, t in sorted(groups.items(), key=lambda x: -x[1]):
        print(f"| {label} | {t / total:.1%} |")


def bullet_floor(duration: float) -> None:
    """One E9 draw of ``duration`` s, not profiled: its thread CPU time a control step, that of
    Bullet's ``stepSimulation`` and of the other PyBullet calls (each call timed), and the real-time
    factor the PyBullet calls alone would allow (every line of our Python free)."""
    from slip_ukf_ros.app.campaign.worker import run_draw

    calls: dict[str, list[float]] = {}

    def counting(name: str, fn: functools.partial) -> Callable:
        return bench_bullet.counting(calls.setdefault(name, [0, 0.0]), fn)  # count and thread CPU time

    (task,) = _tasks(E9, 1, duration)
    with bullet_calls_wrapped(counting):
        t0 = time.thread_time()
        row = run_draw(task)
        cpu = time.thread_time() - t0
    steps = row["steps"]
    step_s = calls.get("stepSimulation", [0, 0.0])[1] / steps
    other = sum(t for n, (_, t) in calls.items() if n != "stepSimulation") / steps
    per = cpu / steps
    print(
        f"\nE9 draw 0, {duration:g} s, not profiled (thread CPU, load {load():.2f}): {per * 1e6:.0f} µs a control "
        f"step = {0.01 / per:.1f}× real time; stepSimulation {step_s * 1e6:.0f} µs ({step_s / per:.0%}), the other "
        f"PyBullet calls {other * 1e6:.0f} µs ({other / per:.0%}), the rest (our Python: contact, sensing, filter, "
        f"controller, loop) {(per - step_s - other) * 1e6:.0f} µs; the PyBullet calls alone would allow "
        f"{0.01 / (step_s + other):.0f}× real time"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--e2-draws", type=int, default=1000)
    parser.add_argument("--e9-draws", type=int, default=8)
    parser.add_argument("--baseline-draws", type=int, default=40, help="E2 draws of the baseline (E9: a quarter)")
    parser.add_argument("--profile-only", action="store_true", help="only where a draw's time goes (cProfile)")
    args = parser.parse_args()
    draw_profile(E2, args.baseline_draws)
    draw_profile(E9, 1, duration=20.0)
    bullet_floor(20.0)
    if args.profile_only:
        return
    with tempfile.TemporaryDirectory() as tmp:
        e2_base = baseline_s(E2, args.baseline_draws)
        e2 = report("campaign_e2", E2, args.e2_draws, args.workers, 100.0, e2_base, Path(tmp))
        scaled = e2["wall"] * 1000 / args.e2_draws
        cpu_scaled = e2["cpu_wall"] * 1000 / args.e2_draws
        print(
            f"\nE2: {scaled:.1f} s wall for 1000 draws (target ≤ {E2_TARGET_S:g} s): "
            f"{'meets it' if scaled <= E2_TARGET_S else 'misses it'} ({E2_TARGET_S / scaled:.2f} × the target); "
            f"CPU-bound {cpu_scaled:.1f} s ({E2_TARGET_S / cpu_scaled:.2f} × the target)"
        )
        e9_base = baseline_s(E9, max(1, args.baseline_draws // 20))
        e9 = report("campaign_e9", E9, args.e9_draws, args.workers, 60.0, e9_base, Path(tmp))
        verdict = "meets it" if e9["rtf"] >= E9_TARGET_RTF else "misses it"
        print(
            f"\nE9: {e9['rtf']:.1f}× real time per core, wall (target ≥ {E9_TARGET_RTF:g}×): "
            f"{verdict} ({e9['rtf'] / E9_TARGET_RTF:.2f} × the target); CPU {e9['cpu_rtf']:.1f}× "
            f"({e9['cpu_rtf'] / E9_TARGET_RTF:.2f} × the target)"
        )
    print("(wall-clock numbers depend on what else runs on the machine: see the load averages)")


if __name__ == "__main__":
    main()
