"""``slip-ukf-analyze``: figures of merit and figures of recorded runs.

    slip-ukf-analyze BAG_OR_DIR [BAG_OR_DIR ...] [--json] [--plots DIR] [--format png|svg|pdf]
    slip-ukf-analyze A B --compare [--tolerance X] [--json]

Each argument is a rosbag2 directory, a bare ``.mcap`` or a run directory holding ``run.mcap``
(``slip-ukf-sim``) or ``bag/`` (``slip-ukf-launch``). One run: a short table of the figures of
merit (SPEC §8; ``--json``: the metrics as JSON). Several runs: one comparison table (markdown;
``--json``: {label: metrics}). Nothing is written next to the bags: with ``--plots DIR`` the
figures, ``metrics.json`` and, for several runs, ``comparison.md`` / ``comparison.csv`` and the
overlaid ``compare_*`` figures go to DIR (one sub-directory of figures per run).

NIS is taken from the bag's ``/diagnostics`` (every step from the estimator node, once a second
from ``slip-ukf-sim``); ``--reestimate-nis`` re-runs the estimator on the bag for the NIS of every
step, with ``--params FILE [--set ...]`` or the parameters in the run directory's metrics.json.

``--compare`` (two runs of one experiment, e.g. ``slip-ukf-sim``'s and ``slip-ukf-launch``'s): where
they first part, topic by topic and field by field on the stamps both have (:mod:`.compare`): the
topic, the stamp and the size of the difference there, the largest difference, the stamps only one
run has; ``--tolerance`` (absolute, default 0: any difference) sets what counts as parting.

A truncated bag (recorder killed) is read up to its last complete chunk, with a one-line warning;
``--repair`` first rewrites it complete in place (:mod:`slip_ukf_ros.bag.repair`), so that rosbags'
AnyReader and the ``mcap`` reader open it too.
A bag without the topics the figures of merit need stops with exit status 2 naming them.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from slip_ukf_ros.analysis import series as ser
from slip_ukf_ros.bag.mcap_scan import BagError, TruncatedBagWarning
from slip_ukf_ros.base.cli import UserError, run_cli

PROG = "slip-ukf-analyze"


# --------------------------------------------------------------------------- one run


def analyze_run(
    path: str | Path, reestimate_nis: bool = False, params: str | None = None, sets: list[str] | None = None
) -> tuple[dict[str, Any], ser.AlignedRun, str]:
    """(metrics, aligned series, label) of one run."""
    loc = ser.locate(path)
    aligned, run = ser.load_run(loc.bag)
    config = None
    if params is not None:
        from slip_ukf_ros.base.config import load_config

        config = load_config(params, sets or [])
    else:
        p = ser.run_params(loc)
        config = ser.config_from_params(p) if p else None
    if reestimate_nis:
        if config is None:
            raise UserError(f"{path}: --reestimate-nis needs --params FILE (no metrics.json with the parameters)")
        from slip_ukf_ros.analysis.reestimate import reestimate_nis as rerun

        aligned.nis = rerun(run, config, aligned.stamp_ns)
        aligned.nis_source = f"re-estimated ({int(np.isfinite(aligned.nis).sum())} of {aligned.steps} steps)"
    steady = None
    if config is not None:
        from slip_ukf_ros.base.config import steady_start

        steady = steady_start(config)
    m = ser.run_metrics(steady_from=steady, aligned=(aligned, run))
    return m, aligned, loc.label


def _f(x: Any, spec: str = ".4f") -> str:
    if x is None:
        return "n/a"
    if isinstance(x, bool) or isinstance(x, (int, np.integer)):
        return str(x)
    return format(x, spec) if isinstance(x, float) else str(x)


def summary(m: dict[str, Any], label: str) -> str:
    """A short text table of one run's figures of merit."""
    te, sr, tq, c = m["tracking_error"], m["slip_rmse"], m["torque"], m["consistency"]
    rows = [
        ("run", label),
        ("steps", f"{m['steps']}" + (f"  (dropped: {m['dropped_steps']})" if m["dropped_steps"] else "")),
        ("‖e‖ mean / max / final / rms", " / ".join(_f(te[k]) for k in ("mean", "max", "final", "rms"))),
        ("slip RMSE L / R", f"{_f(sr['left'])} / {_f(sr['right'])}"),
        (
            "slip RMSE after onset L / R",
            f"{_f(sr['left_after_onset'])} / {_f(sr['right_after_onset'])}"
            + (
                " (n/a: fewer than 2 steps after a slip onset)"
                if None in (sr["left_after_onset"], sr["right_after_onset"])
                else ""
            ),
        ),
        ("slip estimate mean L / R", f"{_f(m['slip_estimate_mean']['left'])} / {_f(m['slip_estimate_mean']['right'])}"),
        ("true slip mean L / R", f"{_f(m['true_slip_mean']['left'])} / {_f(m['true_slip_mean']['right'])}"),
        ("|τ| peak / start-up peak (N·m)", f"{_f(tq['peak'])} / {_f(tq['startup_peak'])}"),
        (
            "ANEES [95 % band]",
            f"{_f(c['anees'], '.3f')} [{_f(c['nees_bounds'][0], '.3f')}, {_f(c['nees_bounds'][1], '.3f')}]",
        ),
        (
            "ANIS [95 % band]",
            f"{_f(c['anis'], '.3f')} [{_f(c['nis_bounds'][0], '.3f')}, "
            f"{_f(c['nis_bounds'][1], '.3f')}]  NIS: {m['nis_source']}",
        ),
    ]
    if m.get("timing"):
        rows.append(("UKF step median (µs)", _f(m["timing"].get("ukf_step_us_median"), ".1f")))
    if m.get("truncated"):
        rows.append(("truncated", "yes: read up to the last complete chunk"))
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows) + "\n"


# --------------------------------------------------------------------------- several runs


COMPARE = (
    ("steps", lambda m: m["steps"]),
    ("e_mean", lambda m: m["tracking_error"]["mean"]),
    ("e_max", lambda m: m["tracking_error"]["max"]),
    ("e_final", lambda m: m["tracking_error"]["final"]),
    ("e_rms", lambda m: m["tracking_error"]["rms"]),
    ("slip_rmse_L", lambda m: m["slip_rmse"]["left"]),
    ("slip_rmse_R", lambda m: m["slip_rmse"]["right"]),
    ("slip_rmse_L_onset", lambda m: m["slip_rmse"]["left_after_onset"]),
    ("slip_rmse_R_onset", lambda m: m["slip_rmse"]["right_after_onset"]),
    ("tau_peak", lambda m: m["torque"]["peak"]),
    ("tau_startup", lambda m: m["torque"]["startup_peak"]),
    ("anees", lambda m: m["consistency"]["anees"]),
    ("anis", lambda m: m["consistency"]["anis"]),
)


def comparison(results: list[tuple[str, dict[str, Any]]]) -> tuple[str, str]:
    """(markdown, CSV) of one row per run."""
    head = ["run", *[c for c, _ in COMPARE]]
    rows = [[label, *[f(m) for _, f in COMPARE]] for label, m in results]
    md = ["| " + " | ".join(head) + " |", "|---|" + "---:|" * len(COMPARE)]
    md += [
        "| " + " | ".join([r[0], *[_f(v, ".4g") if isinstance(v, float) else _f(v) for v in r[1:]]]) + " |"
        for r in rows
    ]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(head)
    w.writerows([["" if v is None else v for v in r] for r in rows])
    return "\n".join(md) + "\n", buf.getvalue()


# --------------------------------------------------------------------------- command line


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(__doc__.splitlines()[4:]),
    )
    parser.add_argument("runs", nargs="+", metavar="BAG_OR_DIR", help="rosbag2 directory, .mcap or run directory")
    parser.add_argument("--json", action="store_true", help="print the metrics as JSON")
    parser.add_argument("--plots", metavar="DIR", help="write figures, metrics.json (and comparison tables) to DIR")
    parser.add_argument("--format", choices=("png", "svg", "pdf"), default="png", help="figure format")
    parser.add_argument("--reestimate-nis", action="store_true", help="NIS of every step by re-running the estimator")
    parser.add_argument("--params", help="parameter file for --reestimate-nis (default: the run's metrics.json)")
    parser.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE", help="override for --params")
    parser.add_argument(
        "--repair",
        action="store_true",
        help="first rewrite a truncated bag (recorder killed) complete, in place, the old one kept "
        "as BAG.truncated, so that rosbags and the mcap reader open it too",
    )
    parser.add_argument(
        "--compare", action="store_true", help="two runs: where they first part (topic, stamp, size of the difference)"
    )
    parser.add_argument(
        "--tolerance",
        type=float,
        default=0.0,
        metavar="X",
        help="--compare: an absolute difference above X counts as parting (default 0)",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    return parser


def main(argv: list[str] | None = None) -> int:
    return run_cli(build_parser(), _main, argv)


def _main(args: argparse.Namespace) -> int:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TruncatedBagWarning)
        try:
            return _run(args)
        except BagError as exc:
            raise UserError(str(exc)) from None
        finally:
            for w in caught:
                if issubclass(w.category, TruncatedBagWarning):
                    print(f"{PROG}: warning: {str(w.message).splitlines()[0]}", file=sys.stderr)
                else:
                    warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)


def _run(args: argparse.Namespace) -> int:
    from slip_ukf_ros.analysis import figures

    if args.repair:
        _repair(args.runs)
    if args.compare:
        return _compare(args)

    results: list[tuple[str, dict[str, Any]]] = []
    aligned: list[ser.AlignedRun] = []
    for path in args.runs:
        m, s, label = analyze_run(path, args.reestimate_nis, args.params, args.set)
        results.append((label, m))
        aligned.append(s)
    labels = figures.unique_labels([lab for lab, _ in results])
    results = [(lab, m) for lab, (_, m) in zip(labels, results, strict=True)]
    out = Path(args.plots) if args.plots else None
    if out is not None:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"--plots {out}: cannot create directory ({exc.strerror})") from None
    single = len(results) == 1
    if single:
        label, m = results[0]
        print(json.dumps(m, indent=2) if args.json else summary(m, label), end="\n" if args.json else "")
        if out is not None:
            (out / "metrics.json").write_text(json.dumps(m, indent=2) + "\n")
            files = figures.plot_series(aligned[0], out, args.format, label)
            print(f"figures: {', '.join(p.name for p in files.values())} -> {out}")
        return 0
    md, csv_text = comparison(results)
    print(json.dumps(dict(results), indent=2) if args.json else md, end="\n" if args.json else "")
    if out is not None:
        (out / "metrics.json").write_text(json.dumps(dict(results), indent=2) + "\n")
        (out / "comparison.md").write_text(md)
        (out / "comparison.csv").write_text(csv_text)
        for label, s in zip(labels, aligned, strict=True):
            figures.plot_series(s, out / _dirname(label), args.format, label)
        files = figures.plot_runs([], out, labels, args.format, runs=aligned)
        print(f"comparison figures: {', '.join(p.name for p in files.values())}; per run in sub-directories -> {out}")
    return 0


def _compare(args: argparse.Namespace) -> int:
    """``--compare``: the first parting of two runs (analysis/compare.py), as text or JSON."""
    from slip_ukf_ros.analysis import compare

    if len(args.runs) != 2:
        raise UserError(f"--compare takes exactly two runs, got {len(args.runs)}")
    if not (args.tolerance >= 0.0):  # NaN too
        raise UserError(f"--tolerance must be a number >= 0, got {args.tolerance}")
    result = compare.compare_runs(args.runs[0], args.runs[1], args.tolerance)
    print(compare.to_json(result) if args.json else compare.report(result), end="\n" if args.json else "")
    return 0


def _repair(runs: list[str]) -> None:
    """``--repair``: each truncated bag rewritten complete before it is analysed (one line each)."""
    from slip_ukf_ros.bag import repair

    for path in runs:
        bag = ser.locate(path).bag
        if not repair.needs_repair(bag):
            print(f"{PROG}: {bag}: complete, nothing to repair", file=sys.stderr)
            continue
        fixed, n = repair.repair(bag)
        print(f"{PROG}: {fixed}: repaired ({n} messages; the old one is {fixed.name}.truncated)", file=sys.stderr)


def _dirname(label: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in label) or "run"


if __name__ == "__main__":
    sys.exit(main())
