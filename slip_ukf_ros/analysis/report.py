"""metrics.json, built once: the scores of a run plus what the run says about itself.

Every writer of a run's metrics.json (``slip-ukf-sim``, ``slip-ukf-launch``, ``slip-ukf-analyze``)
goes through :func:`build`: :func:`slip_ukf_ros.core.scoring.score` of the aligned series, then a
``timing`` block from a :class:`Timing` record, then the writer's own figures. A node-suite bag is
aligned as every bag is (:func:`slip_ukf_ros.analysis.series.scoring_series`: integer header
stamps, ns), read by the fast column reader. The metric names are CONTRACT.md's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from slip_ukf_ros.bag.reader import BagSeries
from slip_ukf_ros.base.config import Config, steady_start
from slip_ukf_ros.core.scoring import RunSeries, score
from slip_ukf_ros.wire import msgs


@dataclass
class Timing:
    """Wall-clock figures of a run. ``wall_s`` (s) and ``duration_s`` (simulated s) give
    ``real_time_factor``; ``ukf_step_us_median`` (µs) the estimator's median step; ``extra`` the
    writer's own (node suite: ``steps_per_s``, ``round_trip_ms``, ``clock_mode``).

    ``wall_s`` and ``real_time_factor`` are written when ``duration_s`` is known (None when the
    wall time is not), ``ukf_step_us_median`` always, except for a bag without the figure
    (:meth:`step_only`)."""

    wall_s: float | None = None
    duration_s: float | None = None
    ukf_step_us_median: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def step_only(cls, ukf_step_us_median: float) -> Timing:
        """Only the estimator's median step time (µs), what a bag's diagnostics carry."""
        return cls(ukf_step_us_median=ukf_step_us_median)

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        if self.duration_s is not None:
            out["wall_s"] = self.wall_s
            out["real_time_factor"] = self.duration_s / self.wall_s if self.wall_s else None
        out["ukf_step_us_median"] = self.ukf_step_us_median
        out.update(self.extra)
        return out


def build(
    series: RunSeries,
    steady_from: float | None,
    timing: Timing | None = None,
    config: Config | None = None,
    **figures: Any,
) -> dict[str, Any]:
    """metrics.json of a run: the scores of ``series`` (steady part from ``steady_from``, s), then
    ``timing``, then ``figures`` in the given order, then ``params`` (every parameter of ``config``)."""
    metrics = score(series, steady_from=steady_from)
    if timing is not None:
        metrics["timing"] = timing.as_dict()
    metrics.update(figures)
    if config is not None:
        metrics["params"] = config.as_dict()
        metrics["model"] = model_record(config)
    return metrics


def model_record(config: Config) -> dict[str, Any]:
    """metrics.json ``model``: the r, b, m, I the model used and where each came from."""
    from slip_ukf_ros.compose.factory import model_used, robot_params

    return model_used(robot_params(config.shared), config.shared)


# --------------------------------------------------------------------------- node-suite bags


def status_number(values: dict[str, str], key: str, default: float | None = None) -> float | None:
    """A finite number of a diagnostic status' values, else ``default``."""
    try:
        x = float(values[key])
    except (KeyError, ValueError):
        return default
    return x if np.isfinite(x) else default


def status_int(values: dict[str, str], key: str) -> int | None:
    """:func:`status_number` as an int, None when absent."""
    x = status_number(values, key)
    return int(x) if x is not None else None


def final_statuses(series: Any) -> dict[str, dict[str, str]]:
    """{node: values of its last 'final' status} from a bag's run control topic (older bags: from
    /diagnostics, where the run protocol was before)."""
    out: dict[str, dict[str, str]] = {}
    for topic in ("/diagnostics", msgs.RUN_CONTROL):
        for statuses in series.get(topic, {}).get("status", []):
            for name, s in statuses.items():
                if s["message"] == "final":
                    out[name] = s["values"]
    return out


def message_figures(finals: dict[str, dict[str, str]], counts: dict[str, int]) -> dict[str, Any]:
    """``messages`` {topic: published (the nodes' final statuses), recorded (the bag)},
    ``messages_complete`` and ``nodes_final`` of a node-suite bag."""
    published: dict[str, int] = {}
    for values in finals.values():
        for key, v in values.items():
            if key.startswith("published:"):
                topic = key.split(":", 1)[1]
                published[topic] = published.get(topic, 0) + int(v)
    messages = {t: {"published": published.get(t), "recorded": counts.get(t, 0)} for t in sorted(counts)}
    return {
        "messages": messages,
        "messages_complete": bool(finals)
        and all(m["published"] is not None and m["published"] == m["recorded"] for m in messages.values()),
        "nodes_final": sorted(finals),
    }


def node_suite_metrics(
    run: BagSeries, aligned: RunSeries, config: Config
) -> tuple[dict[str, Any], dict[str, dict[str, str]]]:
    """(metrics.json without ``faults`` and ``params``, the nodes' final statuses) of a node-suite
    bag: ``run`` as :func:`slip_ukf_ros.bag.columns.read_run` reads it, ``aligned`` its
    :func:`slip_ukf_ros.analysis.series.scoring_series`."""
    from slip_ukf_ros.compose.factory import step_count

    finals = final_statuses(run.series)
    plant, est, ctl = finals.get("plant", {}), finals.get("estimator", {}), finals.get("controller", {})
    timing = Timing(
        wall_s=status_number(plant, "wall_s"),
        duration_s=config.shared["duration"],
        ukf_step_us_median=status_number(est, "ukf_step_us_median"),
        extra={
            "steps_per_s": status_number(plant, "steps_per_s"),
            "round_trip_ms": {k: status_number(plant, f"round_trip_ms_{k}") for k in ("median", "p99", "max")},
            "clock_mode": plant.get("clock_mode", config.node("plant")["clock_mode"]),
        },
    )
    metrics = build(
        aligned,
        steady_start(config),
        timing,
        steps=int(status_number(plant, "steps", step_count(config))),
        recorded_steps=aligned.steps,
        missed_steps=status_int(plant, "missed_steps"),
        deadline_misses=status_int(plant, "deadline_misses"),
        repairs=status_int(est, "repairs"),
        saturated_steps=status_int(ctl, "saturated_steps"),
        backend=config.node("plant")["backend"],
        trajectory=config.node("trajectory")["shape"],
        **message_figures(finals, run.counts),
    )
    return metrics, finals
