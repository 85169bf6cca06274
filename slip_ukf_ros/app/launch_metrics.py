"""metrics.json of a node-suite run (``slip-ukf-launch``): the report builder's scores of the bag
(:mod:`slip_ukf_ros.analysis.report`), the fault counters of the nodes' final statuses and, when
the recorder died before the nodes' final statuses reached the bag, the published counts and fault
counters the nodes wrote to their own logs (``published_source`` / ``faults_source``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from slip_ukf_ros.analysis import report
from slip_ukf_ros.base.config import Config
from slip_ukf_ros.nodes.validation import CAUSES

final_statuses = report.final_statuses


def metrics_from_bag(bag: Path, config: Config) -> dict[str, Any]:
    """metrics.json of a recorded run: the report builder's scores and run figures of the bag
    (:func:`slip_ukf_ros.analysis.report.node_suite_metrics`), the fault counters, the parameters."""
    from slip_ukf_ros.analysis.series import scoring_series
    from slip_ukf_ros.bag.columns import read_run

    run = read_run(bag)
    metrics, finals = report.node_suite_metrics(run, scoring_series(run), config)
    metrics["faults"] = fault_figures(finals)
    metrics["params"] = config.as_dict()
    metrics["model"] = report.model_record(config)
    return metrics


INPUT_CHECKS = (*CAUSES, "time_jumps")  # the estimator's and controller's input checks (nodes/validation.py)
#: counters of the final statuses reported in metrics.json "faults" (docs/faults.md)
FAULT_KEYS = {
    "plant": (
        "fault_dropped",
        "fault_delayed",
        "fault_outliers",
        "fault_nonfinite",
        "rejected_torques",
        "clamped_torques",
        "missed_steps",
        "late_torques",
    ),
    "estimator": (
        "rejected_nonfinite",
        "rejected_old",
        "rejected_duplicate",
        "rejected_incomplete",
        "gated",
        "gate_suspensions",
        "predicted_only",
        "gap_steps",
        "missing_torques",
        "rejected_torques",
        "repairs",
        "resets",
        *INPUT_CHECKS,
    ),
    "controller": (
        "saturated_steps",
        "rejected_nonfinite",
        "nonfinite_torques",
        "watchdog_zero_torques",
        "dropped",
        "rejected",
        "stale_estimates",
        "reference_limited",
        *INPUT_CHECKS,
    ),
    "trajectory": ("rejected",),
}


def fault_figures(finals: dict[str, dict[str, str]]) -> dict[str, dict[str, int | None]]:
    """{node: {counter: value}} of the fault counters in the nodes' final statuses."""
    out: dict[str, dict[str, int | None]] = {}
    for node, keys in FAULT_KEYS.items():
        values = finals.get(node, {})
        out[node] = {k: report.status_int(values, k) for k in keys}
        if node in finals:
            out[node]["reason"] = values.get("reason")
    return out


def message_counts(bag: Path) -> dict[str, Any]:
    """Published (final statuses) vs recorded counts of a bag, for runs that did not complete."""
    from slip_ukf_ros.bag.columns import read_run

    run = read_run(bag)
    finals = final_statuses(run.series)
    return {**report.message_figures(finals, run.counts), "faults": fault_figures(finals)}


def published_from_logs(logs: Path) -> dict[str, int]:
    """Messages each node says it published, summed by topic, from the last ``...; published
    {...}`` line of each node's log (written with its final status, also when the recorder that
    should have recorded that status is gone)."""
    import ast
    import re

    total: dict[str, int] = {}
    for log in sorted(logs.glob("*.log")):
        found = re.findall(r"; published (\{.*\})\s*$", log.read_text(errors="replace"), re.MULTILINE)
        if not found:
            continue
        try:
            counts = ast.literal_eval(found[-1])
        except (ValueError, SyntaxError):
            continue
        for topic, n in counts.items():
            total[topic] = total.get(topic, 0) + int(n)
    return total


def finals_from_logs(logs: Path) -> dict[str, dict[str, Any]]:
    """{node: final status values} from the last ``final values {...}`` line of each node's log
    (JSON, written with its final status: there also when the recorder is gone)."""
    import re

    finals: dict[str, dict[str, Any]] = {}
    for log in sorted(logs.glob("*.log")):
        found = re.findall(r"\bfinal values (\{.*\})\s*$", log.read_text(errors="replace"), re.MULTILINE)
        if found:
            try:
                finals[log.stem] = {k: v if isinstance(v, str) else repr(v) for k, v in json.loads(found[-1]).items()}
            except (ValueError, AttributeError):
                continue
    return finals


def fill_faults(metrics: dict[str, Any], logs: Path) -> None:
    """Fault counters missing from the bag (no final status of that node in it) taken from the
    nodes' logs (:func:`finals_from_logs`); ``faults_source`` names the nodes they came from."""
    faults = metrics.get("faults") if isinstance(metrics.get("faults"), dict) else {}
    missing = [n for n in FAULT_KEYS if all(v is None for k, v in faults.get(n, {None: None}).items() if k != "reason")]
    logged = {n: v for n, v in finals_from_logs(logs).items() if n in missing}
    if not logged:
        return
    faults.update({n: c for n, c in fault_figures(logged).items() if n in logged})
    metrics["faults"] = faults
    metrics["faults_source"] = f"node logs for {', '.join(sorted(logged))} (no final status in the bag)"


def fill_published(metrics: dict[str, Any], logs: Path) -> None:
    """Published counts missing from the bag (recorder dead: no final statuses in it) taken from
    the nodes' logs (:func:`published_from_logs`); ``published_source`` says where they came from.
    The fault counters likewise (:func:`fill_faults`)."""
    fill_faults(metrics, logs)
    messages = metrics.get("messages")
    if isinstance(messages, dict) and all(m.get("published") is not None for m in messages.values()):
        return
    logged = published_from_logs(logs)
    if not logged:
        return
    messages = messages if isinstance(messages, dict) else {}
    for topic, n in logged.items():
        messages.setdefault(topic, {"published": None, "recorded": 0})
        if messages[topic]["published"] is None:
            messages[topic]["published"] = n
    metrics["messages"] = dict(sorted(messages.items()))
    metrics["published_source"] = "node logs (the bag has no final statuses)"


def partial_metrics(bag: Path, config: Config, status: str, why: str) -> dict[str, Any]:
    """metrics.json of an interrupted or failed run: the scores if the bag has steps, the counts."""
    try:
        metrics = metrics_from_bag(bag, config)
    except Exception:  # noqa: BLE001 - a short bag may have no complete step: the counts still matter
        try:
            metrics = message_counts(bag)
        except Exception as exc:  # noqa: BLE001
            metrics = {"messages": None, "messages_complete": False, "bag_error": " ".join(str(exc).split())}
        metrics["params"] = config.as_dict()
    metrics["status"] = status
    metrics["reason"] = why
    return metrics


# --------------------------------------------------------------------------- command line
