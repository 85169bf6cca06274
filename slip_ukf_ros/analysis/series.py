"""A recorded run as numpy arrays, aligned on the estimator's steps, and its figures of merit.

Reading
    :func:`slip_ukf_ros.bag.columns.read_run` (re-exported here), the fast column reader.

Aligning (:func:`scoring_series`)
    One row per step of ``/slip_ukf/slip`` (the estimate), matched on every other topic by the
    integer header stamp (``/slip_ukf/covariance`` has no header: its log time, which the recorder
    and the simulator set to the step time). A step missing on a topic the scoring needs is dropped
    and counted per topic (``AlignedRun.dropped``). The true slip is NaN where the plant masked it.

NIS
    :func:`scoring_series` takes it from ``/slip_ukf/nis`` (one per step: the estimator node and
    ``slip-ukf-sim``'s run.mcap) or, in older bags without it, from the ``/diagnostics`` statuses
    that carry a ``nis`` value (node suite: one per step; ``slip-ukf-sim``: one per second), NaN
    at the other steps, and says so in ``AlignedRun.nis_source``. The NIS of
    every step is available by re-running the estimator on the bag
    (:func:`slip_ukf_ros.analysis.reestimate.reestimate_nis`, ``slip-ukf-analyze --reestimate-nis``).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from slip_ukf_ros.analysis.report import Timing, build
from slip_ukf_ros.bag.columns import read_run
from slip_ukf_ros.bag.mcap_scan import BagError
from slip_ukf_ros.bag.reader import BagSeries, require_topics
from slip_ukf_ros.core import scoring
from slip_ukf_ros.wire import msgs

#: topics the scoring needs (a step missing on one of them is dropped)
ESTIMATE_TOPICS = ("/slip_ukf/slip", "/slip_ukf/odom", "/slip_ukf/joint_states", "/slip_ukf/covariance")
TRUTH_TOPICS = ("/ground_truth/odom", "/ground_truth/joint_states", "/ground_truth/slip")
SCORING_TOPICS = (*ESTIMATE_TOPICS, *TRUTH_TOPICS, "/reference", *msgs.TORQUE_TOPICS)
#: the plant's measurements and the torques: what re-estimation needs
MEASUREMENT_TOPICS = ("/odom", "/joint_states", *msgs.TORQUE_TOPICS)


# --------------------------------------------------------------------------- aligning on the steps


@dataclass
class AlignedRun(scoring.RunSeries):
    """:class:`core.scoring.RunSeries` of a bag plus what the figures and reports need.

    ``stamp_ns`` the step stamps; ``measurement`` the measured y = (x, y, θ, ω_L, ω_R) at the
    steps (NaN where not recorded); ``dropped`` {topic: steps of the estimate missing on it};
    ``nis_source`` where ``nis`` came from; ``source`` the bag.
    """

    stamp_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    measurement: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))
    dropped: dict[str, int] = field(default_factory=dict)
    nis_source: str = ""
    source: str = ""
    truncated: bool = False

    @property
    def steps(self) -> int:
        return len(self.t)


def topic_ns(run: BagSeries, topic: str) -> np.ndarray:
    """Integer ns the steps of ``topic`` are matched on: header stamp, else the log time."""
    s = run.series[topic]
    if "stamp_ns" in s and len(s["stamp_ns"]) == run.counts.get(topic, 0):
        return np.asarray(s["stamp_ns"], dtype=np.int64)
    if "log_ns" in s:
        return np.asarray(s["log_ns"], dtype=np.int64)
    return np.round(np.asarray(s["t_log"], dtype=np.float64) * 1e9).astype(np.int64)


def match(steps: np.ndarray, stamps: np.ndarray) -> np.ndarray:
    """Index into ``stamps`` of each of ``steps`` (the first message with that stamp), −1 if none."""
    if len(stamps) == 0:
        return np.full(len(steps), -1, dtype=np.int64)
    order = np.argsort(stamps, kind="stable")
    s = stamps[order]
    pos = np.searchsorted(s, steps, side="left")
    pos_c = np.minimum(pos, len(s) - 1)
    ok = (pos < len(s)) & (s[pos_c] == steps)
    return np.where(ok, order[pos_c], -1)


def recorded_nis(run: BagSeries, steps: np.ndarray) -> tuple[np.ndarray, str]:
    """NIS at ``steps`` from the /diagnostics statuses carrying a ``nis`` value; NaN elsewhere."""
    nis = np.full(len(steps), np.nan)
    own = run.series.get("/slip_ukf/nis", {})
    if len(own.get("stamp_ns", [])):  # the estimator's NIS topic (older bags: its /diagnostics)
        idx = match(steps, np.asarray(own["stamp_ns"], dtype=np.int64))
        ok = idx >= 0
        nis[ok] = np.asarray(own["nis"])[idx[ok]]
        got = int(np.isfinite(nis).sum())
        return nis, f"/slip_ukf/nis: {got} of {len(steps)} steps" if got else "none"
    diag = run.series.get("/diagnostics", {})
    stamps, values, names = [], [], set()
    for st_ns, statuses in zip(diag.get("stamp_ns", []), diag.get("status", []), strict=True):
        for name, s in statuses.items():
            v = s["values"].get("nis")
            if v is not None and s["message"] not in ("ready", "final"):
                try:
                    values.append(float(v))
                except ValueError:
                    continue
                stamps.append(int(st_ns))
                names.add(name)
    if stamps:
        idx = match(steps, np.array(stamps, dtype=np.int64))
        ok = idx >= 0
        nis[ok] = np.asarray(values)[idx[ok]]
    got = int(np.isfinite(nis).sum())
    src = f"diagnostics ({', '.join(sorted(names))}): {got} of {len(steps)} steps" if got else "none"
    return nis, src


def _update_rows(run: BagSeries, meas: np.ndarray) -> np.ndarray | None:
    """Rows each step's update measured (the NIS's degrees of freedom): the components of ``y``
    recorded at that very stamp on /odom (3) and /joint_states (2); None (five at every step)
    unless both topics were recorded."""
    if not (run.counts.get("/odom", 0) and run.counts.get("/joint_states", 0)):
        return None
    rows = np.isfinite(meas).sum(axis=1)
    return np.where(rows > 0, rows, 5)


def _unwrap(theta: np.ndarray) -> np.ndarray:
    return np.unwrap(theta) if len(theta) else theta


def scoring_series(run: BagSeries, required: Iterable[str] = SCORING_TOPICS) -> AlignedRun:
    """One row per estimator step (``/slip_ukf/slip`` stamps), every topic matched by stamp.

    Raises :class:`BagError` naming the topics of ``required`` without any message, or when no
    step is on all of them. θ columns are unwrapped (continuous) for plotting; the scoring wraps.
    """
    required = tuple(required)
    require_topics(run, required)
    S = run.series
    steps = np.unique(topic_ns(run, "/slip_ukf/slip"))
    idx: dict[str, np.ndarray] = {}
    dropped: dict[str, int] = {}
    keep = np.ones(len(steps), dtype=bool)
    for topic in required:
        idx[topic] = match(steps, topic_ns(run, topic))
        miss = idx[topic] < 0
        if miss.any():
            dropped[topic] = int(miss.sum())
        keep &= ~miss
    if not keep.any():
        raise BagError(f"{run.path}: no estimator step is on every topic of {', '.join(required)}")
    steps = steps[keep]
    idx = {t: i[keep] for t, i in idx.items()}

    def col(topic: str, key: str) -> np.ndarray:
        return np.asarray(S[topic][key])[idx[topic]]

    x_hat = np.concatenate(
        [col("/slip_ukf/odom", "pose"), col("/slip_ukf/joint_states", "omega"), col("/slip_ukf/slip", "i")], axis=1
    )
    pose = col("/ground_truth/odom", "pose")
    x_true = np.concatenate([pose, col("/ground_truth/joint_states", "omega"), col("/ground_truth/slip", "i")], axis=1)
    axle = np.stack([col(msgs.TORQUE_TOPICS[0], "tau"), col(msgs.TORQUE_TOPICS[1], "tau")], axis=1)
    ref = col("/reference", "pose")
    for a in (x_hat, pose, ref):
        a[:, 2] = _unwrap(a[:, 2])
    x_true[:, 2] = pose[:, 2]
    meas = np.full((len(steps), 5), np.nan)
    if run.counts.get("/odom", 0):
        i = match(steps, topic_ns(run, "/odom"))
        meas[i >= 0, :3] = np.asarray(S["/odom"]["pose"])[i[i >= 0]]
        meas[:, 2] = _unwrap(meas[:, 2]) if np.isfinite(meas[:, 2]).all() else meas[:, 2]
    if run.counts.get("/joint_states", 0):
        i = match(steps, topic_ns(run, "/joint_states"))
        meas[i >= 0, 3:5] = np.asarray(S["/joint_states"]["omega"])[i[i >= 0]]
    nis, nis_source = recorded_nis(run, steps)
    return AlignedRun(
        nis_dof=_update_rows(run, meas),
        t=steps * 1e-9,
        reference_pose=ref,
        pose=pose,
        x_hat=x_hat,
        P=col("/slip_ukf/covariance", "P")[:, :7, :7],  # the seven states (a load filter's P is 9 × 9)
        x_true=x_true,
        nis=nis,
        axle=axle,
        stamp_ns=steps,
        measurement=meas,
        dropped=dropped,
        nis_source=nis_source,
        source=str(run.path),
        truncated=run.truncated,
    )


# --------------------------------------------------------------------------- locating runs, metrics


@dataclass
class RunLocation:
    """A bag found from a user's path: the bag itself and, if the run directory has one, its
    ``metrics.json`` (parameters of the run)."""

    bag: Path
    run_dir: Path | None
    metrics_file: Path | None

    @property
    def label(self) -> str:
        return (self.run_dir or self.bag).name if self.bag.name in ("run.mcap", "bag") else self.bag.stem


def locate(path: str | Path) -> RunLocation:
    """Bag of a rosbag2 directory, a bare ``.mcap``, or a run directory holding ``run.mcap`` or ``bag/``."""
    p = Path(path)
    if not p.exists():
        raise BagError(f"{p}: no such file or directory")
    if p.is_file():
        run_dir = p.parent
    elif (p / "run.mcap").is_file():
        run_dir, p = p, p / "run.mcap"
    elif (p / "bag").is_dir():
        run_dir, p = p, p / "bag"
    elif (p / "metadata.yaml").exists() or any(p.glob("*.mcap")):
        run_dir = p.parent
    else:
        raise BagError(f"{p}: not a bag (rosbag2 directory or .mcap) nor a run directory with run.mcap or bag/")
    m = run_dir / "metrics.json"
    return RunLocation(p, run_dir, m if m.is_file() else None)


def run_params(loc: RunLocation) -> dict[str, Any] | None:
    """The ``params`` of the run's metrics.json (every parameter used), if there is one."""
    if loc.metrics_file is None:
        return None
    try:
        return json.loads(loc.metrics_file.read_text()).get("params")
    except (OSError, ValueError):
        return None


def config_from_params(params: dict[str, Any]):
    """:class:`slip_ukf_ros.base.config.Config` of a metrics.json ``params`` mapping (as written by
    ``Config.as_dict``), validated again through :func:`config.load_config`."""
    import tempfile

    import yaml

    from slip_ukf_ros.base.config import load_config

    doc = {sec: {"ros__parameters": vals} for sec, vals in params.items()}
    with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as fh:
        yaml.safe_dump(doc, fh)
    try:
        return load_config(fh.name)
    finally:
        Path(fh.name).unlink()


def load_run(path: str | Path) -> tuple[AlignedRun, BagSeries]:
    """(aligned scoring series, raw numpy series) of a bag, a bare .mcap or a run directory."""
    loc = locate(path)
    run = read_run(loc.bag)
    return scoring_series(run), run


def run_metrics(
    path: str | Path | None = None,
    steady_from: float | None = None,
    config: Any = None,
    aligned: tuple[AlignedRun, BagSeries] | None = None,
) -> dict[str, Any]:
    """Figures of merit of a recorded run (``core.scoring.score``, as slip-ukf-sim's metrics.json)
    plus what the bag says about itself: steps, dropped steps per topic, message counts,
    truncation, where the NIS came from, the estimator's step time from its diagnostics.

    ``steady_from`` (s) as in ``score``; by default taken from ``config`` (or the run directory's
    metrics.json parameters) the way ``slip-ukf-sim`` takes it. ``aligned`` reuses a
    :func:`load_run` result.
    """
    if aligned is None:
        aligned = load_run(path)
    series, run = aligned
    if steady_from is None:
        if config is None and path is not None:
            params = run_params(locate(path))
            config = config_from_params(params) if params else None
        if config is not None:
            from slip_ukf_ros.base.config import steady_start

            steady_from = steady_start(config)
    t = series.t
    step_us = _diag_values(run, "ukf_step_us")
    out = build(
        series,
        steady_from,
        Timing.step_only(float(np.median(step_us))) if step_us.size else None,
        steps=series.steps,
        dropped_steps=series.dropped,
        nis_source=series.nis_source,
        messages={t: n for t, n in sorted(run.counts.items()) if n},
        truncated=run.truncated,
        source=str(run.path),
        duration_s=float(t[-1] - t[0]) if len(t) else 0.0,
    )
    return out


def _diag_values(run: BagSeries, key: str) -> np.ndarray:
    vals = []
    for statuses in run.series.get("/diagnostics", {}).get("status", []):
        for s in statuses.values():
            v = s["values"].get(key)
            if v is not None and s["message"] not in ("ready", "final"):
                try:
                    vals.append(float(v))
                except ValueError:
                    pass
    return np.asarray(vals, dtype=float)
