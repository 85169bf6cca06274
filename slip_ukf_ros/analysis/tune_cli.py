"""``slip-ukf-tune``: fit the slip UKF's Q and R diagonals to a recorded run.

    slip-ukf-tune BAG_OR_DIR PARAMS.yaml [--set NODE.PARAM=V ...]
                  [--tune estimator.q_diag,estimator.r_diag] [--fit-fraction 0.7]
                  [--topic-map FROM=TO,...] [--jobs N] [--max-passes 60] [--quiet] --out DIR

Maximises the innovation log-likelihood of the first ``--fit-fraction`` of the run's steps
(:mod:`slip_ukf_ros.analysis.tune`: coarse grid, then batched diagonal-Newton refinement in log
space) and reports NIS/ANIS on the rest (held out), before and after. The search stops when it has
converged, at 20 passes when by then its result is settled (held-out ANIS in the centre of its
band, the likelihood no longer moving: :class:`~slip_ukf_ros.analysis.tune.Budget`), else at
``--max-passes``.
Reads ``slip-ukf-sim`` runs
(``run.mcap``), node-suite bags and any bag with our topics; ``--topic-map /robot/odom=/odom,...``
renames a bag's topics to ours. Writes ``DIR/tuned.yaml`` (the complete parameter file, tuned
values in the ``estimator`` section), ``DIR/metrics.json``, ``DIR/tune.md`` and
``DIR/likelihood.png`` (ℓ of every candidate over the search).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from slip_ukf_ros.analysis import series as ser
from slip_ukf_ros.analysis import tune as tu
from slip_ukf_ros.analysis.inputs import READ_TOPICS, Inputs, load_inputs, uses_applied
from slip_ukf_ros.bag.mcap_scan import BagError
from slip_ukf_ros.base.cli import (
    UserError,
    add_out_args,
    add_params_args,
    add_tail_args,
    as_user_errors,
    prepare_out_dir,
    run_cli,
)
from slip_ukf_ros.base.config import Config, load_config
from slip_ukf_ros.core import metrics as mx
from slip_ukf_ros.wire import msgs

#: fewest steps the fit part and the held-out part may have
MIN_STEPS = 20


def parse_fraction(text: str) -> float:
    """``--fit-fraction``: a number strictly between 0 and 1."""
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0.0 < value < 1.0:
        raise UserError(f"--fit-fraction {text}: must be a number in (0, 1), e.g. 0.7")
    return value


def parse_topic_map(texts: list[str]) -> dict[str, str]:
    """``FROM=TO,...`` (repeatable) → {bag topic: our topic}; TO must be one of our topics."""
    out: dict[str, str] = {}
    for text in texts:
        for item in [t.strip() for t in text.split(",") if t.strip()]:
            src, eq, dst = item.partition("=")
            src, dst = src.strip(), dst.strip()
            if not eq or not src or not dst:
                raise UserError(f"--topic-map {item}: expected FROM=TO, e.g. /robot/odom=/odom")
            if dst not in msgs.TOPICS:
                raise UserError(f"--topic-map {item}: {dst} is not one of our topics, allowed {', '.join(READ_TOPICS)}")
            if dst in out.values() or src in out:
                raise UserError(f"--topic-map {item}: {src} or {dst} mapped twice")
            out[src] = dst
    return out


# --------------------------------------------------------------------------- evaluation


def evaluate(inputs: Inputs, config: Config, layout: tu.Layout, thetas: np.ndarray, fit_steps: int) -> list[dict]:
    """Fit and held-out ℓ, ANIS with its 95 % band, slip RMSE against the truth (when the bag has
    it) and filter repairs of each candidate in ``thetas`` (rows of log10 values), whole run."""
    q, r = layout.diagonals(config, thetas)
    ev = tu.run_candidates(inputs, config, q, r, keep_x=True)
    truth = inputs.truth[:, 5:7]
    valid = np.isfinite(truth)
    out = []
    for n in range(len(thetas)):
        row: dict[str, Any] = {"log_likelihood": {}, "anis": {}, "anis_band": {}, "anis_in_band": {}}
        for name, part in (("fit", slice(0, fit_steps)), ("held_out", slice(fit_steps, None))):
            ll = ev.ll[part, n]
            anis, band = ev.anis_band(n, part)
            row["log_likelihood"][name] = float(ll.sum())
            row["anis"][name] = anis
            row["anis_band"][name] = band
            row["anis_in_band"][name] = anis is not None and band[0] <= anis <= band[1]
        scores = mx.slip_scores(ev.x[:, n, 5:7], np.nan_to_num(truth), valid) if valid.any() else None
        row["slip_rmse"] = scores["slip_rmse"] if scores else None
        row["repairs"] = int(ev.repairs[n])
        out.append(row)
    return out


def tuned_config_file(config: Config, values: dict[str, list[float]]) -> dict[str, Any]:
    """The complete parameter file of ``config`` with the tuned estimator diagonals (empty lists
    left out, as the launcher writes them: rcl cannot type an empty list)."""
    doc = config.to_param_file()
    est = doc["estimator"]["ros__parameters"]
    for name, vals in values.items():
        est[name.split(".", 1)[1]] = [float(f"{v:.6g}") for v in vals]
    for section in doc.values():
        body = section["ros__parameters"]
        for key in [k for k, v in body.items() if v == []]:
            del body[key]
    return doc


# --------------------------------------------------------------------------- outputs


def figure_search(
    objective: tu.Objective, result: tu.SearchResult, layout: tu.Layout, start: np.ndarray, path: Path
) -> dict[str, np.ndarray]:
    """ℓ of every candidate by pass with the best so far, and the start vs tuned log10 values."""
    from slip_ukf_ros.analysis import figures as fig

    f, (ax1, ax2) = fig.new_figure(rows=2, sharex=False)
    passes = np.concatenate([np.full(len(v), i) for i, (_t, v) in enumerate(objective.history)])
    values = np.concatenate([v for _t, v in objective.history])
    ok = np.isfinite(values)
    floor = result.start_value - 0.1 * abs(result.start_value) - 1.0
    shown = np.maximum(values, floor)
    ax1.scatter(passes[ok], shown[ok], s=6, alpha=0.5, label="candidates")
    ax1.plot(np.arange(len(result.trace)), result.trace, "k.-", label="best so far")
    ax1.axhline(result.start_value, color="tab:red", ls="--", label="parameter file")
    lo = min(result.start_value, float(np.min(result.trace))) - 0.05 * abs(result.value - result.start_value) - 1
    ax1.set_ylim(lo, result.value + 0.05 * abs(result.value - result.start_value) + 1)
    ax1.set_xlabel("pass over the fit data")
    ax1.xaxis.get_major_locator().set_params(integer=True)
    ax1.set_ylabel("fit log-likelihood ℓ, nats")
    ax1.legend(loc="lower right", fontsize=8)
    ax1.set_title("innovation log-likelihood over the search")
    states = ("x", "y", "θ", "ωL", "ωR", "iL", "iR")
    labels = [f"{n.split('.')[1][0]} {states[i]}" for n in layout.names for i in range(tu.TUNABLE[n])]
    idx = np.arange(len(labels))
    ax2.bar(idx - 0.2, start, 0.4, label="parameter file")
    ax2.bar(idx + 0.2, result.theta, 0.4, label="tuned")
    ax2.set_xticks(idx, labels)
    ax2.set_ylabel("log10 variance")
    ax2.legend(fontsize=8)
    fig.save(f, path)
    return {"pass": passes, "value": values, "trace": np.asarray(result.trace)}


def _fmt(v: Any) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def report_md(metrics: dict[str, Any]) -> str:
    """DIR/tune.md: what was tuned, the values, ℓ and ANIS before/after, the search's cost."""
    b, a = metrics["before"], metrics["after"]
    lines = [
        f"# slip-ukf-tune: {metrics['bag']}",
        "",
        f"{metrics['steps']} steps; fit on the first {metrics['fit_steps']} (fraction {metrics['fit_fraction']}), "
        f"{metrics['steps'] - metrics['fit_steps']} held out. Tuned: {', '.join(metrics['tuned'])}.",
        "",
        "| parameter | file | tuned |",
        "|---|---|---|",
    ]
    for name, vals in metrics["tuned"].items():
        lines.append(
            f"| {name} | {' '.join(_fmt(v) for v in metrics['start'][name])} | {' '.join(_fmt(v) for v in vals)} |"
        )
    lines += ["", "| | before | after |", "|---|---|---|"]
    for part in ("fit", "held_out"):
        lines.append(f"| ℓ {part} (nats) | {_fmt(b['log_likelihood'][part])} | {_fmt(a['log_likelihood'][part])} |")
        lines.append(
            f"| ANIS {part} (band {_fmt(a['anis_band'][part][0])}–{_fmt(a['anis_band'][part][1])}) | "
            f"{_fmt(b['anis'][part])} ({'in' if b['anis_in_band'][part] else 'out'}) | "
            f"{_fmt(a['anis'][part])} ({'in' if a['anis_in_band'][part] else 'out'}) |"
        )
    if b["slip_rmse"] and a["slip_rmse"]:
        for key in ("left", "right", "left_after_onset", "right_after_onset"):
            lines.append(f"| slip RMSE {key} | {_fmt(b['slip_rmse'][key])} | {_fmt(a['slip_rmse'][key])} |")
    s = metrics["search"]
    lines += [
        "",
        f"Search: {s['method']}; {s['passes']} passes ({s['stop']}), {s['candidates']} candidates, "
        f"{s['filter_steps']} filter-steps, {s['wall_s']:.1f} s. The likelihood is that of the filter "
        "without its NIS gate. Figure: likelihood.png.",
        "",
    ]
    return "\n".join(lines)


# --------------------------------------------------------------------------- command line


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="slip-ukf-tune",
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(__doc__.splitlines()[2:5]),
    )
    parser.add_argument("bag", help="rosbag2 directory, bare .mcap, or run directory (run.mcap or bag/)")
    add_params_args(parser, "ROS 2 parameter file (model, estimator start values)")
    parser.add_argument(
        "--tune",
        default="estimator.q_diag,estimator.r_diag",
        help=f"comma-separated parameters to fit, of: {', '.join(tu.TUNABLE)} (default: both)",
    )
    parser.add_argument("--fit-fraction", default="0.7", help="first part of the run fitted on, in (0, 1)")
    parser.add_argument(
        "--topic-map",
        action="append",
        default=[],
        metavar="FROM=TO,...",
        help="read the bag topic FROM as our topic TO (e.g. /robot/odom=/odom)",
    )
    parser.add_argument(
        "--max-passes",
        type=int,
        default=tu.MAX_PASSES,
        help=f"most passes over the fit data (default {tu.MAX_PASSES}); a search whose result is "
        f"settled by pass {tu.SOFT_PASSES} (held-out ANIS in its band's centre) stops there",
    )
    parser.add_argument("--jobs", type=int, default=1, help="worker processes a pass is split over (default 1)")
    add_out_args(parser)
    return add_tail_args(parser, "no progress bar")


def main(argv: list[str] | None = None) -> int:
    return run_cli(build_parser(), _main, argv)


def _main(args: argparse.Namespace) -> int:
    with as_user_errors(BagError, tu.TuneError):
        return _run(args)


def _load(args: argparse.Namespace) -> tuple[Config, tu.Layout, float, dict[str, str], ser.RunLocation]:
    """Every user input checked before anything is read or written."""
    fraction = parse_fraction(args.fit_fraction)
    layout = tu.Layout(tuple(tu.parse_tune(args.tune)))
    topic_map = parse_topic_map(args.topic_map)
    if args.max_passes < 2:
        raise UserError(f"--max-passes {args.max_passes}: must be an integer >= 2")
    if args.jobs < 1:
        raise UserError(f"--jobs {args.jobs}: must be an integer >= 1")
    config = load_config(args.params, args.set)
    method = config.node("estimator").get("method", "ukf")
    if method != "ukf":
        raise UserError(f"{args.params}: estimator.method must be ukf to tune, got {method}")
    return config, layout, fraction, topic_map, ser.locate(args.bag)


def _run(args: argparse.Namespace) -> int:
    config, layout, fraction, topic_map, loc = _load(args)
    tic = time.perf_counter()
    inputs, _ = load_inputs(loc.bag, topic_map, applied=uses_applied(config))
    fit_steps = int(round(fraction * inputs.steps))
    if min(fit_steps, inputs.steps - fit_steps) < MIN_STEPS:
        raise UserError(
            f"--fit-fraction {fraction}: {inputs.steps} steps leave {fit_steps} to fit and "
            f"{inputs.steps - fit_steps} held out; each part needs at least {MIN_STEPS}"
        )
    out = prepare_out_dir(args.out, args.overwrite)
    t_read = time.perf_counter() - tic
    start = layout.start(config)
    with tu.Objective(inputs, config, layout, fit_steps, jobs=args.jobs) as objective:
        result = _search(objective, start, layout, args)
    t_search = time.perf_counter() - tic - t_read
    before, after = evaluate(inputs, config, layout, np.vstack([start, result.theta]), fit_steps)
    tuned = layout.values(result.theta)
    doc = tuned_config_file(config, tuned)
    text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)
    (out / "tuned.yaml").write_text(f"# slip-ukf-tune of {loc.bag}\n{text}")
    figure_search(objective, result, layout, start, out / "likelihood.png")
    metrics = {
        "bag": str(loc.bag),
        "steps": inputs.steps,
        "fit_steps": fit_steps,
        "fit_fraction": fraction,
        "topic_map": topic_map,
        "tuned": tuned,
        "start": layout.values(start),
        "log_likelihood": {"before": before["log_likelihood"], "after": after["log_likelihood"]},
        "anis": {"before": before["anis"], "after": after["anis"]},
        "anis_band": {"before": before["anis_band"], "after": after["anis_band"]},
        "anis_in_band": {"before": before["anis_in_band"], "after": after["anis_in_band"]},
        "slip_rmse": {"before": before["slip_rmse"], "after": after["slip_rmse"]},
        "before": before,
        "after": after,
        "search": {
            "method": "coarse grid + batched diagonal Newton (log10 space)",
            "passes": result.passes,
            "candidates": result.candidates,
            "filter_steps": objective.filter_steps,
            "wall_s": t_search,
            "read_s": t_read,
            "trace": result.trace,
            "stop": result.stop,
        },
        "params": doc_to_params(doc),
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    (out / "tune.md").write_text(report_md(metrics))
    _summary(metrics, out)
    return 0


def doc_to_params(doc: dict[str, Any]) -> dict[str, Any]:
    """{section: parameters} of a parameter-file mapping (metrics.json ``params``)."""
    return {sec: body["ros__parameters"] for sec, body in doc.items()}


def _search(objective: tu.Objective, start: np.ndarray, layout: tu.Layout, args: argparse.Namespace) -> tu.SearchResult:
    from tqdm import tqdm

    quiet = args.quiet or not sys.stderr.isatty()
    good = tu.held_out_check(objective.inputs, objective.config, layout, objective.fit_steps)
    budget = tu.Budget(tu.SOFT_PASSES, args.max_passes, good)
    with tqdm(total=args.max_passes, desc="slip-ukf-tune", unit="pass", disable=quiet, file=sys.stderr) as bar:
        result = tu.search(objective, start, layout, progress=bar, budget=budget)
        bar.total = bar.n
        bar.refresh()
    return result


def _summary(metrics: dict[str, Any], out: Path) -> None:
    b, a = metrics["before"], metrics["after"]
    print(
        f"log-likelihood fit {b['log_likelihood']['fit']:.1f} -> {a['log_likelihood']['fit']:.1f}, "
        f"held out {b['log_likelihood']['held_out']:.1f} -> {a['log_likelihood']['held_out']:.1f}; "
        f"held-out ANIS {_fmt(b['anis']['held_out'])} -> {_fmt(a['anis']['held_out'])} "
        f"(band {a['anis_band']['held_out'][0]:.3f}-{a['anis_band']['held_out'][1]:.3f}); "
        f"{metrics['search']['passes']} passes, {metrics['search']['wall_s']:.1f} s -> {out}"
    )
    for name, vals in metrics["tuned"].items():
        print(f"  {name}: [{', '.join(f'{v:.3g}' for v in vals)}]")


if __name__ == "__main__":
    sys.exit(main())
