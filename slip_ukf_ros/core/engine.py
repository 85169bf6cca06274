"""The estimator step engine: one place where measurements and torques become filter steps.

Modelled on robot_localization's ``FilterBase::processMeasurement`` and ``RosFilter``'s queue and
history (``smooth_lagged_data`` / ``history_length``):

- measurements wait in a time-ordered queue; :meth:`StepEngine.process` takes them in stamp order;
- the filter is predicted from its own time to each measurement's stamp with the torques *in force*
  (the newest axle torque pair stamped at or before each instant; a torque stamped inside the
  interval splits it), in sub-steps no longer than ``dt`` (the Euler step of the process model);
- the update uses the rows of ``H = [I₅ 0]`` the message measures: pose rows 0–2 (``/odom``),
  wheel-speed rows 3–4 (``/joint_states``). Measurements sharing a stamp are one update of all
  their rows, so lock-step pairing (both halves stamped t_k) is the special case of one update of
  five rows, the very arithmetic of :meth:`~slip_ukf_ros.core.kalman.BatchedFilter.update`;
- a measurement stamped before the filter's time, or a torque stamped before it, is handled by
  *rewinding*: the state saved just before that stamp is restored and every later measurement
  is queued again and replayed (so the result is that of the in-order sequence), provided the
  stamp is within ``history_ns`` of the newest step; otherwise it is rejected and counted
  (``rejected_old``, ``late_torques``), never silently misapplied. ``history_ns = 0`` keeps no
  history (nothing is copied per step): every late measurement is rejected.

Times are integer nanoseconds (header stamps), so equal stamps compare equal; durations handed to
the filter are seconds. The engine works on a :class:`~slip_ukf_ros.core.kalman.BatchedFilter` of
N filters that all see the same measurements (re-estimation grids); the node and the simulator
use N = 1. Axle torques are N·m, converted to the model force by
:func:`~slip_ukf_ros.core.model.model_force` with the model in force at the step.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from slip_ukf_ros.core.adaptive import InnovationAdaptive
from slip_ukf_ros.core.kalman import N_MEAS, BatchedFilter
from slip_ukf_ros.core.model import RobotParams, model_force

POSE_ROWS: tuple[int, ...] = (0, 1, 2)
WHEEL_ROWS: tuple[int, ...] = (3, 4)
ALL_ROWS: tuple[int, ...] = tuple(range(N_MEAS))
#: an interval within this many ns of a multiple of dt is predicted with dt itself
DT_TOLERANCE_NS = 1000


def substeps(length_ns: int, dt_ns: int, dt: float) -> tuple[int, float]:
    """How an interval of ``length_ns`` (> 0) is predicted: ``m`` sub-steps of ``h`` s each, at most
    dt (``dt_ns`` ns) apiece; ``h`` is exactly ``dt`` where the interval is m·dt within
    :data:`DT_TOLERANCE_NS`, else length / m. The one rule of the engine and ``core/jit/series``."""
    m = max(1, math.ceil((length_ns - DT_TOLERANCE_NS) / dt_ns))
    h = dt if abs(length_ns - m * dt_ns) <= DT_TOLERANCE_NS else length_ns * 1e-9 / m
    return m, h


#: filter attributes a snapshot saves (state, covariance, the gate's and the repairs' memory)
STATE_FIELDS = ("x", "P", "repairs", "gate_rejects", "gate_open", "gate_openings", "offset_set")
REJECTED_KEPT = 100
COUNTERS = ("rejected_old", "rejected_duplicate", "late_torques", "rewinds", "replayed")


@dataclass(frozen=True)
class Measurement:
    """One message's measured rows: ``values[j]`` is row ``rows[j]`` of ``y = (x, y, θ, ω_L, ω_R)``
    (m, m, rad, rad/s, rad/s), stamped ``stamp_ns``; ``params`` is the model it brings (e.g. the
    torso height on ``/joint_states``), None to keep the one in force."""

    stamp_ns: int
    rows: tuple[int, ...]
    values: np.ndarray
    params: RobotParams | None = None
    #: covariance of ``values`` (m×m, units squared); None: the filter's own R (7-state filter).
    #: A fused reading (core/fusion.py) always brings one (rows beyond 4 exist only there) and is
    #: an update of its own, gated by ``gate`` (a NIS threshold; None: the engine's for its rows).
    cov: np.ndarray | None = None
    gate: float | None = None


@dataclass
class Step:
    """The result of one filter step at ``stamp_ns``: the rows used (empty: prediction only), the
    NIS of each filter (NaN where not updated), whether the gate rejected it, the filter's state
    ``x`` (N, 7) and covariance ``P`` (N, 7, 7) after it (copies), and whether it is a replay."""

    stamp_ns: int
    rows: tuple[int, ...]
    nis: np.ndarray
    gated: np.ndarray
    x: np.ndarray
    P: np.ndarray
    params: RobotParams
    predictions: int
    replayed: bool = False
    #: fused readings: ``(rows, NIS (N,), gated (N,))`` of each update, in order (NIS of len(rows) dof)
    parts: list = field(default_factory=list)

    @property
    def dof(self) -> int:
        """Degrees of freedom of the NIS: the number of rows the update used."""
        return len(self.rows)


@dataclass
class _Snapshot:
    """The filter just after the step at ``stamp_ns`` (None: before the first step) and the
    measurements that step used (queued again when the engine rewinds past it)."""

    stamp_ns: int | None
    state: dict[str, np.ndarray]
    params: RobotParams
    group: list[Measurement] = field(default_factory=list)


def merge_rows(group: Sequence[Measurement]) -> tuple[tuple[int, ...], np.ndarray, int]:
    """Rows and values of measurements sharing a stamp, in row order; the first message of a row
    wins. Returns (rows, values, number of duplicate rows dropped)."""
    if len(group) == 1 and len(set(group[0].rows)) == len(group[0].rows):  # one message: as it is
        m = group[0]
        if list(m.rows) == sorted(m.rows):
            return tuple(m.rows), np.asarray(m.values, dtype=float), 0
    seen: dict[int, float] = {}
    dropped = 0
    for m in group:
        for r, v in zip(m.rows, np.asarray(m.values, dtype=float).tolist(), strict=True):
            if r in seen:
                dropped += 1
            else:
                seen[r] = v
    rows = tuple(sorted(seen))
    return rows, np.array([seen[r] for r in rows], dtype=float), dropped


class StepEngine:
    """Queue, predict-to-stamp, partial update and rewind around one batched filter.

    ``dt`` (s) is the longest prediction sub-step; ``history_ns`` how far back (from the newest
    step) a late measurement or torque may reach; ``gates`` maps a number of measured rows to the
    NIS threshold for that many rows (the χ²(m) quantile; absent: the filter's own
    ``settings.nis_gate``, meant for all five).
    """

    def __init__(
        self, filt: BatchedFilter, dt: float, history_ns: int = 0, gates: Mapping[int, float] | None = None
    ) -> None:
        self.dt = float(dt)
        self.dt_ns = int(round(self.dt * 1e9))
        self.history_ns = int(history_ns)
        self.gates = dict(gates or {})
        self.count = dict.fromkeys(COUNTERS, 0)
        #: the latest measurements rejected as too old (for logs and tests)
        self.rejected: deque[Measurement] = deque(maxlen=REJECTED_KEPT)
        self.pending: dict[int, list[Measurement]] = {}  # the queue: stamp → measurements
        self.torque_ns: list[int] = []  # stamps of the torque pairs, increasing
        self.torque: list[np.ndarray] = []  # ... and the pairs (N·m)
        self.reset(filt)

    # ---- state
    def reset(self, filt: BatchedFilter) -> None:
        """Start again with filter ``filt`` (not started: its first step has no prediction); the
        queue and the torques are kept."""
        self.filter = filt
        adaptive = getattr(filt.settings, "adaptive", None)  # estimator.adaptive (core/adaptive.py)
        self.adaptive = None if adaptive is None else InnovationAdaptive(adaptive, filt.Q, filt.R)
        self.fields = STATE_FIELDS + (("Q", "R") if self.adaptive is not None else ())
        self.stamp_ns: int | None = None
        self.history: list[_Snapshot] = []
        self._rewind_to: int | None = None
        self._replaying: set[int] = set()
        self._last_group: list[Measurement] = []  # what the newest step used
        if self.history_ns > 0:
            self.history.append(self._snapshot(None, []))

    def clear(self) -> None:
        """Forget queued measurements and torques (e.g. after time jumped back)."""
        self.pending.clear()
        self.torque_ns.clear()
        self.torque.clear()

    @property
    def started(self) -> bool:
        return self.stamp_ns is not None

    def _snapshot(self, stamp_ns: int | None, group: list[Measurement]) -> _Snapshot:
        f = self.filter
        state = {k: np.array(getattr(f, k), copy=True) for k in self.fields if hasattr(f, k)}
        return _Snapshot(stamp_ns, state, f.params, group)

    def _restore(self, snap: _Snapshot) -> None:
        for k, v in snap.state.items():
            setattr(self.filter, k, v.copy())
        self.filter.params = snap.params
        self.stamp_ns = snap.stamp_ns
        self._last_group = snap.group

    # ---- inputs
    def add_torque(self, stamp_ns: int, axle: Iterable[float]) -> None:
        """Axle torques (N·m, [left, right]) in force from ``stamp_ns`` on (a second pair with the
        same stamp replaces the first). One stamped before the filter's time rewinds the filter
        to it at the next :meth:`process` (or is counted in ``late_torques`` beyond the history)."""
        tau = np.array(axle, dtype=float)
        i = bisect.bisect_left(self.torque_ns, stamp_ns)
        if i < len(self.torque_ns) and self.torque_ns[i] == stamp_ns:
            if bool((self.torque[i] == tau).all()):
                return
            self.torque[i] = tau
        else:
            self.torque_ns.insert(i, stamp_ns)
            self.torque.insert(i, tau)
        if self.stamp_ns is not None and stamp_ns < self.stamp_ns:
            if stamp_ns < self.stamp_ns - self.history_ns or self._oldest_reachable(stamp_ns, strict=False) is None:
                self.count["late_torques"] += 1
            else:
                self._rewind_to = stamp_ns if self._rewind_to is None else min(self._rewind_to, stamp_ns)

    def add(self, measurement: Measurement) -> None:
        """Queue one measurement (processed by :meth:`process`)."""
        self.pending.setdefault(measurement.stamp_ns, []).append(measurement)

    def torque_at(self, stamp_ns: int) -> np.ndarray:
        """The torque pair in force at ``stamp_ns`` (the newest stamped at or before it; zeros)."""
        i = bisect.bisect_right(self.torque_ns, stamp_ns) - 1
        return self.torque[i] if i >= 0 else np.zeros(2)

    def has_torque(self, stamp_ns: int) -> bool:
        """A torque pair stamped exactly ``stamp_ns`` is known."""
        i = bisect.bisect_left(self.torque_ns, stamp_ns)
        return i < len(self.torque_ns) and self.torque_ns[i] == stamp_ns

    # ---- processing
    def process(self, until_ns: int | None = None) -> list[Step]:
        """Step through the queued measurements stamped up to ``until_ns`` (all: None) in stamp
        order, rewinding for late ones; return the steps taken (replays included, flagged)."""
        out: list[Step] = []
        if self._rewind_to is not None:
            to, self._rewind_to = self._rewind_to, None
            self._rewind(to, strict=False)
        while self.pending:
            s = min(self.pending)
            if until_ns is not None and s > until_ns:
                break
            group = self.pending.pop(s)
            if self.stamp_ns is not None and s <= self.stamp_ns:
                self._late(s, group)  # rejected, or the filter rewound and the group is queued again
                continue
            out.append(self.apply(s, group))
        return out

    def _late(self, s: int, group: list[Measurement]) -> None:
        """A group stamped at or before the filter's time: rows already used at that stamp are
        duplicates (dropped, counted); the rest rewinds the filter and is queued again, or, older
        than the history reaches, is rejected (counted)."""
        if s == self.stamp_ns:
            done: list[Measurement] | None = self._last_group
        else:
            done = next((h.group for h in reversed(self.history) if h.stamp_ns == s), None)
        if done is not None:
            used = {r for m in done for r in m.rows}
            fresh = [m for m in group if not used.intersection(m.rows)]
            self.count["rejected_duplicate"] += len(group) - len(fresh)
            group = fresh
        if not group:
            return
        assert self.stamp_ns is not None
        if s < self.stamp_ns - self.history_ns or not self._rewind(s, strict=True):
            self.count["rejected_old"] += len(group)
            self.rejected.extend(group)
            return
        self.pending.setdefault(s, []).extend(group)

    def _oldest_reachable(self, stamp_ns: int, strict: bool) -> int | None:
        """Index of the newest snapshot before ``stamp_ns`` (at or before it unless ``strict``)."""
        for j in range(len(self.history) - 1, -1, -1):
            h = self.history[j].stamp_ns
            if h is None or h < stamp_ns or (not strict and h == stamp_ns):
                return j
        return None

    def _rewind(self, stamp_ns: int, strict: bool) -> bool:
        """Restore the newest snapshot before ``stamp_ns``; queue the later steps' measurements."""
        j = self._oldest_reachable(stamp_ns, strict)
        if j is None:
            return False
        if j == len(self.history) - 1:
            return True  # nothing to undo
        for snap in self.history[j + 1 :]:
            self.pending.setdefault(snap.stamp_ns, [])[:0] = snap.group  # type: ignore[index]
            self._replaying.add(snap.stamp_ns)  # type: ignore[arg-type]
        del self.history[j + 1 :]
        self._restore(self.history[j])
        self.count["rewinds"] += 1
        return True

    def apply(self, stamp_ns: int, group: Sequence[Measurement]) -> Step:
        """One step in order: predict from the filter's time to ``stamp_ns`` (none at the first
        step), update with the rows of ``group`` (none: prediction only)."""
        f = self.filter
        params = next((m.params for m in group if m.params is not None), None)
        if params is not None:
            f.params = params
        predictions = 0 if self.stamp_ns is None else self._predict(self.stamp_ns, stamp_ns)
        rows, values, dup = merge_rows(group)
        self.count["rejected_duplicate"] += dup
        n = f.n_filters
        if not rows:
            nis, gated = np.full(n, np.nan), np.zeros(n, dtype=bool)
        elif any(m.cov is not None for m in group):  # fused readings (core/fusion.py): one update each
            nis, gated, parts = self._update_each(group)
        elif rows == ALL_ROWS:
            nis = f.update(values)
            gated = np.array(f.gated, copy=True)
        else:
            nis = f.update(values, rows=rows, gate=self.gates.get(len(rows)))
            gated = np.array(f.gated, copy=True)
        fused = any(m.cov is not None for m in group)
        if self.adaptive is not None and rows and self.stamp_ns is not None and not fused:  # core/adaptive.py
            self.adaptive(f, rows, nis, (stamp_ns - self.stamp_ns) * 1e-9, predictions)
        self.stamp_ns = stamp_ns
        self._last_group = list(group)
        replayed = stamp_ns in self._replaying
        if replayed:
            self._replaying.discard(stamp_ns)
            self.count["replayed"] += 1
        if self.history_ns > 0:
            self.history.append(self._snapshot(stamp_ns, self._last_group))
            self._trim()
        self._prune_torques()
        step = Step(stamp_ns, rows, nis, gated, f.x.copy(), f.P.copy(), f.params, predictions, replayed)
        if fused:
            step.parts = parts
        return step

    def _update_each(self, group: Sequence[Measurement]) -> tuple[np.ndarray, np.ndarray, list]:
        """Fused readings sharing a stamp, one update each (own rows, covariance (None: the
        filter's R) and gate; rows already used at this stamp are duplicates). Returns the summed
        NIS of the updates made (NaN where none), whether any was gated, and ``(rows, NIS, gated)``
        per update."""
        f = self.filter
        used: set[int] = set()
        total, gated, parts = np.full(f.n_filters, np.nan), np.zeros(f.n_filters, dtype=bool), []
        for m in group:
            if used.intersection(m.rows):
                continue  # (counted by merge_rows)
            used.update(m.rows)
            gate = m.gate if m.gate is not None else self.gates.get(len(m.rows))
            nis = f.update(m.values, rows=m.rows, gate=gate, R=m.cov)
            total = np.where(np.isnan(nis), total, np.nan_to_num(total) + nis)
            gated |= f.gated
            parts.append((tuple(m.rows), np.array(nis, copy=True), np.array(f.gated, copy=True)))
        return total, gated, parts

    def _predict(self, a_ns: int, b_ns: int) -> int:
        """Predict over [a, b] with the torques in force, split at torque stamps and into
        sub-steps of at most dt; returns the number of predictions."""
        f = self.filter
        i = bisect.bisect_right(self.torque_ns, a_ns)
        j = bisect.bisect_left(self.torque_ns, b_ns)
        cuts = [a_ns, *self.torque_ns[i:j], b_ns]
        count = 0
        for lo, hi in zip(cuts[:-1], cuts[1:], strict=True):
            length = hi - lo
            if length <= 0:
                continue
            m, h = substeps(length, self.dt_ns, self.dt)
            tau = model_force(f.params, self.torque_at(lo))
            for _ in range(m):
                f.predict(tau, h)
            count += m
        return count

    def _trim(self) -> None:
        """Keep the snapshots within ``history_ns`` of the newest step (and the newest one)."""
        newest = self.history[-1].stamp_ns
        assert newest is not None
        k = 0
        while k < len(self.history) - 1:
            h = self.history[k + 1].stamp_ns
            if h is not None and h < newest - self.history_ns:
                k += 1
            else:
                break
        if k:
            del self.history[:k]

    def _prune_torques(self) -> None:
        """Drop torque pairs no prediction can use any more (before the one in force at the
        oldest reachable time)."""
        oldest = self.history[0].stamp_ns if self.history else self.stamp_ns
        if oldest is None:
            return
        i = bisect.bisect_right(self.torque_ns, oldest) - 1
        if i > 0:
            del self.torque_ns[:i]
            del self.torque[:i]

    def figures(self) -> dict[str, Any]:
        """The engine's counters (for statuses)."""
        return dict(self.count)
