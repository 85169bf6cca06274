"""Where two runs of one experiment first part (``slip-ukf-analyze A B --compare``).

Both runs are read with the project's column reader (:func:`slip_ukf_ros.bag.columns.read_run`):
a ``slip-ukf-sim`` run directory (``run.mcap``), a ``slip-ukf-launch`` one (``bag/``), a rosbag2
directory or a bare ``.mcap`` alike. Every step topic both runs recorded (:data:`STEP_TOPICS`:
the measurements, the torques, the estimate, the truth, the reference) is matched message by
message on its integer header stamp (``/slip_ukf/covariance``, which has no header, on its log
time, which the recorder and the simulator set to the step stamp), and each numeric field is
compared on the stamps both runs have: θ (the third ``pose`` column) modulo 2π, NaN equal to NaN.
The quaternion of a pose is left out (θ carries it) and so are the topics derived from others
(``/tf``, the paths, the slip bands) and the statuses.

For each topic and field: the first stamp where the two runs differ by more than ``tolerance``
(absolute, in the field's unit; 0: any difference, bit level), the size of the difference there
(absolute and relative to the larger magnitude), the largest difference and where it is, and the
stamps only one run has. The parting is the earliest of those first stamps.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from dataclasses import field as dc_field
from pathlib import Path
from typing import Any

import numpy as np

from slip_ukf_ros.analysis import series as ser
from slip_ukf_ros.wire import APPLIED_TORQUE_TOPIC

#: the topics compared, in the order of a step (measurement, estimate, reference, command, plant)
STEP_TOPICS = (
    "/odom",
    "/joint_states",
    "/slip_ukf/odom",
    "/slip_ukf/joint_states",
    "/slip_ukf/slip",
    "/slip_ukf/covariance",
    "/slip_ukf/nis",
    "/reference",
    "/wheel_left/torque",
    "/wheel_right/torque",
    APPLIED_TORQUE_TOPIC,
    "/ground_truth/odom",
    "/ground_truth/joint_states",
    "/ground_truth/slip",
    "/clock",
)
#: fields that are not numbers of the message (times of the bag) or say the same as another field
SKIP_FIELDS = frozenset({"t_log", "log_ns", "t", "stamp_ns", "orientation"})
#: fields each writer computes for the message from the step's state and no node reads back: the
#: body twists (estimated, true). The estimator node computes one per step, ``slip-ukf-sim``'s
#: run.mcap writer all at once (a (N, 2) @ (2, 2) product rounds unlike N (2,) @ (2, 2) ones, by
#: ~1e-16): reported, but apart from the loop's own numbers (docs/equivalence.md)
DERIVED = frozenset({("/slip_ukf/odom", "twist"), ("/slip_ukf/odom", "twist_cov"), ("/ground_truth/odom", "twist")})


@dataclass
class FieldDiff:
    """How one field of one topic compares. Times in s (stamps), differences in the field's unit.

    ``first_t`` the first stamp where |a − b| > tolerance (None: nowhere), ``first_diff`` and
    ``first_rel`` the difference there (absolute; relative to max(|a|, |b|)), ``max_diff`` the
    largest difference and ``max_t`` its stamp; ``steps`` the stamps compared; ``only_a`` /
    ``only_b`` stamps one run has and the other has not; ``derived``: one of :data:`DERIVED`."""

    topic: str
    field: str
    steps: int
    only_a: int
    only_b: int
    first_t: float | None
    first_ns: int | None
    first_diff: float | None
    first_rel: float | None
    max_diff: float
    max_t: float | None
    derived: bool = False


def _stamps(run: Any, topic: str) -> np.ndarray:
    return ser.topic_ns(run, topic)


def _per_step(a: np.ndarray, b: np.ndarray, field: str) -> tuple[np.ndarray, np.ndarray]:
    """(|a − b|, max(|a|, |b|)) per step, the largest over a step's components; θ modulo 2π;
    NaN against NaN is no difference, NaN against a number an infinite one; covariances of
    different sizes on their common leading block."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.ndim == b.ndim == 3 and a.shape[1:] != b.shape[1:]:  # a load filter's 9 × 9 P against a 7 × 7 one
        n = min(a.shape[1], b.shape[1])
        a, b = a[:, :n, :n], b[:, :n, :n]  # the states both carry
    d = a - b
    if field == "pose" and d.ndim == 2 and d.shape[1] == 3:
        d[:, 2] = np.remainder(d[:, 2] + np.pi, 2.0 * np.pi) - np.pi
    d = np.abs(d)
    both_nan = np.isnan(a) & np.isnan(b)
    d = np.where(both_nan, 0.0, np.where(np.isnan(d), np.inf, d))
    scale = np.where(both_nan, 0.0, np.fmax(np.abs(a), np.abs(b)))
    if d.ndim > 1:
        axes = tuple(range(1, d.ndim))
        i = d.reshape(len(d), -1).argmax(axis=1)
        return d.max(axis=axes), scale.reshape(len(d), -1)[np.arange(len(d)), i]
    return d, scale


def compare_topic(run_a: Any, run_b: Any, topic: str, tolerance: float = 0.0) -> list[FieldDiff]:
    """The fields of ``topic`` in two :class:`~slip_ukf_ros.bag.reader.BagSeries`, compared on
    the stamps both have (the first message of a stamp)."""
    sa, sb = _stamps(run_a, topic), _stamps(run_b, topic)
    common = np.intersect1d(sa, sb)
    ia, ib = ser.match(common, sa), ser.match(common, sb)
    only_a, only_b = len(np.setdiff1d(sa, sb)), len(np.setdiff1d(sb, sa))
    out = []
    fields = [f for f in run_a.series[topic] if f not in SKIP_FIELDS and f in run_b.series[topic]]
    for field in fields:
        va, vb = run_a.series[topic][field], run_b.series[topic][field]
        if not (isinstance(va, np.ndarray) and isinstance(vb, np.ndarray)) or va.dtype == object:
            continue
        if len(va) != len(sa) or len(vb) != len(sb) or _unrecorded(va) != _unrecorded(vb):
            continue  # not a column of this topic, or one run does not carry the field (all NaN)
        d, scale = _per_step(va[ia], vb[ib], field) if len(common) else (np.zeros(0), np.zeros(0))
        over = np.flatnonzero(d > tolerance)
        first = int(over[0]) if len(over) else None
        k = int(d.argmax()) if len(d) else None
        out.append(
            FieldDiff(
                topic,
                field,
                len(common),
                only_a,
                only_b,
                None if first is None else common[first] * 1e-9,
                None if first is None else int(common[first]),
                None if first is None else float(d[first]),
                None if first is None else float(d[first] / scale[first]) if scale[first] > 0 else math.inf,
                float(d.max()) if len(d) else 0.0,
                None if k is None else common[k] * 1e-9,
                (topic, field) in DERIVED,
            )
        )
    return out


def _unrecorded(values: np.ndarray) -> bool:
    """A float column with no number in it: the run does not carry the field (e.g. no torso)."""
    return values.dtype.kind == "f" and len(values) > 0 and bool(np.isnan(values).all())


@dataclass
class Comparison:
    """Two runs compared: every field (``fields``), the first parting (None: none), the paths."""

    a: str
    b: str
    tolerance: float
    fields: list[FieldDiff]
    #: topics with messages in one run only: {topic: 'a' or 'b'}
    one_sided: dict[str, str] = dc_field(default_factory=dict)

    def parted(self, derived: bool = False) -> list[FieldDiff]:
        """The fields that differ beyond the tolerance, earliest first (then in step order); the
        loop's own fields, or with ``derived`` the :data:`DERIVED` ones."""
        rank = {t: k for k, t in enumerate(STEP_TOPICS)}
        hit = [f for f in self.fields if f.first_ns is not None and f.derived == derived]
        return sorted(hit, key=lambda f: (f.first_ns, rank.get(f.topic, len(rank))))

    @property
    def first(self) -> FieldDiff | None:
        """Where the two runs first part (the loop's fields; None: nowhere)."""
        p = self.parted()
        return p[0] if p else None

    @property
    def same_steps(self) -> bool:
        """Both runs have the same stamps on every topic compared."""
        return all(f.only_a == 0 and f.only_b == 0 for f in self.fields)

    def as_dict(self) -> dict[str, Any]:
        first = self.first
        derived = self.parted(derived=True)
        return {
            "a": self.a,
            "b": self.b,
            "tolerance": self.tolerance,
            "same_steps": self.same_steps,
            "first": None if first is None else asdict(first),
            "first_derived": asdict(derived[0]) if derived else None,
            "one_sided": self.one_sided,
            "fields": [asdict(f) for f in self.fields],
        }


def compare_runs(a: str | Path, b: str | Path, tolerance: float = 0.0) -> Comparison:
    """Compare the step topics of runs ``a`` and ``b`` (run directories, bags or .mcap files)."""
    runs = [ser.read_run(ser.locate(p).bag, STEP_TOPICS) for p in (a, b)]
    fields: list[FieldDiff] = []
    one_sided: dict[str, str] = {}
    for topic in STEP_TOPICS:
        na, nb = runs[0].counts.get(topic, 0), runs[1].counts.get(topic, 0)
        if na and nb:
            fields.extend(compare_topic(runs[0], runs[1], topic, tolerance))
        elif na or nb:
            one_sided[topic] = "a" if na else "b"
    return Comparison(str(a), str(b), float(tolerance), fields, one_sided)


def _g(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.3g}"


def report(c: Comparison) -> str:
    """The comparison as text: the first parting, what only one run records, then every field."""
    first = c.first
    lines = [f"A {c.a}", f"B {c.b}", f"tolerance {c.tolerance:g}"]
    if first is None:
        n = max((f.steps for f in c.fields), default=0)
        lines.append(f"no parting on {len({f.topic for f in c.fields})} topics, up to {n} steps each")
    else:
        lines.append(
            f"first parting: {first.topic} {first.field} at t = {first.first_t:.3f} s (stamp "
            f"{first.first_ns} ns): |Δ| {first.first_diff:.3g} (relative {_g(first.first_rel)})"
        )
    derived = c.parted(derived=True)
    if derived:
        d = derived[0]
        lines.append(
            f"recomputed by the writers (no node reads them back): {d.topic} {d.field} first differs "
            f"at t = {d.first_t:.3f} s by {d.first_diff:.3g}"
        )
    if c.one_sided:
        lines.append("recorded in one run only: " + ", ".join(f"{t} ({w.upper()})" for t, w in c.one_sided.items()))
    if not c.same_steps:
        seen = {f.topic: f for f in c.fields if f.only_a or f.only_b}
        lines.append(
            "stamps differ: " + ", ".join(f"{t} ({f.only_a} only in A, {f.only_b} only in B)" for t, f in seen.items())
        )
    rows = [
        "| topic | field | steps | first parted (s) | |Δ| there | relative | max |Δ| | at (s) |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    rank = {t: k for k, t in enumerate(STEP_TOPICS)}
    for f in sorted(c.fields, key=lambda f: (f.first_ns is None, f.first_ns or 0, rank.get(f.topic, 99))):
        name = f"{f.field} (recomputed)" if f.derived else f.field
        rows.append(
            f"| {f.topic} | {name} | {f.steps} | {'—' if f.first_t is None else f'{f.first_t:.3f}'} "
            f"| {_g(f.first_diff)} | {_g(f.first_rel)} | {f.max_diff:.3g} | "
            f"{'—' if f.max_t is None else f'{f.max_t:.3f}'} |"
        )
    return "\n".join(lines) + "\n\n" + "\n".join(rows) + "\n"


def to_json(c: Comparison) -> str:
    return json.dumps(c.as_dict(), indent=2, allow_nan=True)
