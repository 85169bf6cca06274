"""What re-estimation (and tuning) reads from a bag: the estimator node's input streams.

:func:`load_inputs` reads only :data:`READ_TOPICS` with the fast column reader and aligns them on
the measurement stamps (integer ns): y_k of ``/odom`` and ``/joint_states`` stamped t_k, the axle
torques (N·m) stamped t_{k−1} — those the plant applied (``/slip_ukf/applied_torque``) where the
bag has them and the estimator's ``torque_source`` is ``auto`` or ``applied``, else the command
pairs — the truth and the recorded estimate.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from slip_ukf_ros.analysis import series as ser
from slip_ukf_ros.bag.mcap_scan import BagError
from slip_ukf_ros.bag.reader import BagSeries, require_topics
from slip_ukf_ros.base.config import Config
from slip_ukf_ros.core import angles
from slip_ukf_ros.core.torques import filter_uses_applied
from slip_ukf_ros.wire import APPLIED_TORQUE_TOPIC, msgs

#: topics re-estimation reads: the measurements and torques, the truth and the recorded estimate
READ_TOPICS = (*ser.MEASUREMENT_TOPICS, APPLIED_TORQUE_TOPIC, *ser.TRUTH_TOPICS, *ser.ESTIMATE_TOPICS)


@dataclass
class Inputs:
    """The estimator's input streams on the measurement steps (K of them).

    ``y`` (K, 5); ``axle_prev[k]`` (K, 2) the axle torques applied over [t_{k−1}, t_k] (row 0
    unused); ``torso`` (K,) torso height or NaN; ``truth`` (K, 7) true state or NaN;
    ``recorded`` the recorded estimate on the same steps (x (K, 7), P (K, 7, 7), NaN where the bag
    has none) or None; ``torque_ns`` (M,) and ``torques`` (M, 2) every complete torque pair of
    the bag (what the step engine is given: the pairs in force over each interval), from
    ``torque_topic`` (the plant's applied torques, or the controller's commands).
    """

    stamp_ns: np.ndarray
    y: np.ndarray
    axle_prev: np.ndarray
    torso: np.ndarray
    truth: np.ndarray
    recorded: tuple[np.ndarray, np.ndarray] | None
    missing_torques: int = 0
    dropped: dict[str, int] = field(default_factory=dict)
    torque_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    torques: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    torque_topic: str = msgs.TORQUE_TOPICS[0]

    @property
    def steps(self) -> int:
        return len(self.stamp_ns)


def _column(run: BagSeries, topic: str, key: str, steps: np.ndarray, width: int | None) -> np.ndarray:
    shape = (len(steps),) if width is None else (len(steps), width)
    out = np.full(shape, np.nan)
    if run.counts.get(topic, 0):
        i = ser.match(steps, ser.topic_ns(run, topic))
        out[i >= 0] = np.asarray(run.series[topic][key])[i[i >= 0]]
    return out


def torque_pairs(run: BagSeries, applied: bool = True) -> tuple[np.ndarray, np.ndarray, str]:
    """(stamps (M,), axle torque pairs (M, 2) N·m, topic): the plant's applied torques when
    ``applied`` and the bag has them, else the complete command pairs (both wheels stamped alike)."""
    if applied and run.counts.get(APPLIED_TORQUE_TOPIC, 0):
        ser_ns = ser.topic_ns(run, APPLIED_TORQUE_TOPIC)
        order = np.argsort(ser_ns, kind="stable")
        return (
            ser_ns[order],
            np.asarray(run.series[APPLIED_TORQUE_TOPIC]["tau"], dtype=float)[order],
            APPLIED_TORQUE_TOPIC,
        )
    left_ns, right_ns = ser.topic_ns(run, msgs.TORQUE_TOPICS[0]), ser.topic_ns(run, msgs.TORQUE_TOPICS[1])
    pair_ns = np.intersect1d(left_ns, right_ns)
    pairs = np.stack(
        [
            run.series[msgs.TORQUE_TOPICS[0]]["tau"][ser.match(pair_ns, left_ns)],
            run.series[msgs.TORQUE_TOPICS[1]]["tau"][ser.match(pair_ns, right_ns)],
        ],
        axis=1,
    )
    return pair_ns, pairs.reshape(-1, 2), msgs.TORQUE_TOPICS[0]


def estimator_inputs(run: BagSeries, applied: bool = True) -> Inputs:
    """Measurement steps = stamps on both /odom and /joint_states; torques paired by stamp
    (:func:`torque_pairs`: the applied ones if ``applied`` and recorded).

    A missing torque pair of t_{k−1} is replaced by the newest complete pair before it (zeros
    if none), as the estimator node does, and counted in ``missing_torques``.
    """
    require_topics(run, ser.MEASUREMENT_TOPICS)
    odom_ns, js_ns = ser.topic_ns(run, "/odom"), ser.topic_ns(run, "/joint_states")
    steps = np.intersect1d(odom_ns, js_ns)
    dropped = {}
    for topic, st in (("/odom", odom_ns), ("/joint_states", js_ns)):
        n = len(np.setdiff1d(st, steps))
        if n:
            dropped[f"only on {topic}"] = n
    if len(steps) == 0:
        raise BagError(f"{run.path}: no step has both /odom and /joint_states")
    y = np.concatenate(
        [_column(run, "/odom", "pose", steps, 3), _column(run, "/joint_states", "omega", steps, 2)], axis=1
    )
    if "orientation" in run.series["/odom"]:  # θ exactly as the estimator node decodes it
        q = _column(run, "/odom", "orientation", steps, 4)
        y[:, 2] = angles.quaternion_yaws(q)  # as the node decodes it, bit for bit (1 ulp → ~1e-9)
    torso = _column(run, "/joint_states", "torso", steps, None)
    pair_ns, pairs, torque_topic = torque_pairs(run, applied)  # sorted by stamp
    prev = steps[:-1]
    j = np.searchsorted(pair_ns, prev, side="right") - 1
    exact = (j >= 0) & (pair_ns[np.maximum(j, 0)] == prev) if len(pair_ns) else np.zeros(len(prev), bool)
    axle_prev = np.zeros((len(steps), 2))
    axle_prev[1:] = np.where((j >= 0)[:, None], pairs[np.maximum(j, 0)] if len(pairs) else 0.0, 0.0)
    truth = np.concatenate(
        [
            _column(run, "/ground_truth/odom", "pose", steps, 3),
            _column(run, "/ground_truth/joint_states", "omega", steps, 2),
            _column(run, "/ground_truth/slip", "i", steps, 2),
        ],
        axis=1,
    )
    recorded = None
    if all(run.counts.get(t, 0) for t in ser.ESTIMATE_TOPICS):
        x_rec = np.concatenate(
            [
                _column(run, "/slip_ukf/odom", "pose", steps, 3),
                _column(run, "/slip_ukf/joint_states", "omega", steps, 2),
                _column(run, "/slip_ukf/slip", "i", steps, 2),
            ],
            axis=1,
        )
        P_rec = np.full((len(steps), 7, 7), np.nan)
        i = ser.match(steps, ser.topic_ns(run, "/slip_ukf/covariance"))
        P_rec[i >= 0] = run.series["/slip_ukf/covariance"]["P"][i[i >= 0], :7, :7]  # (the load's rows: 7, 8)
        recorded = (x_rec, P_rec)
    return Inputs(
        steps, y, axle_prev, torso, truth, recorded, int((~exact).sum()), dropped, pair_ns, pairs, torque_topic
    )


def uses_applied(config: Config) -> bool:
    """Whether the estimator of ``config`` predicts with the plant's applied torques where recorded
    (core/torques.py, the rule of the node and the simulator; ``joint_states``: the wheels' effort,
    which re-estimation takes from the applied torques)."""
    return filter_uses_applied(config.node("estimator")["torque_source"])


def load_inputs(
    path: str | Path, topic_map: dict[str, str] | None = None, applied: bool = True
) -> tuple[Inputs, BagSeries]:
    """Read only the topics re-estimation (and tuning) needs, fast reader, bag topics renamed by
    ``topic_map`` {bag name: ours}, and build :class:`Inputs` (applied torques if ``applied``)."""
    loc = ser.locate(path)
    run = ser.read_run(loc.bag, READ_TOPICS, topic_map)
    return estimator_inputs(run, applied), run
