"""When a run has diverged: the rule, the early stop, and the log cut at the divergence.

A run **diverges** at the first step k where one of these holds (SI units, the frames of
:class:`~slip_ukf_ros.core.loop.RunLog`):

- the plant's state is not finite (pose, body twist, wheel speeds; or the plant itself raised
  ``FloatingPointError``, as the ODE and MuJoCo plants do for a non-finite state);
- the estimate x̂ or its covariance P is not finite;
- the commanded axle torque or the tracking error e is not finite;
- a quantity **runs away**: |x|, |y| of the true or estimated pose, |e1|, |e2| (m), |v|, |ω| of the
  body twist, the true or estimated wheel speeds (rad/s) beyond :data:`RUNAWAY` = 10⁶ in SI units.
  No ground robot is 1000 km off its path or spins a wheel at 10⁶ rad/s: past that the numbers
  are overflow on its way, not physics. Headings (θ, θ̂, e3) are left out: θ is continuous, it
  grows without bound on a circle run long enough.

The run is stopped there: in the per-step loop, :class:`Guard` (around the plant) raises
:class:`StopRun` at the first plant step whose new state diverges, and
:func:`~slip_ukf_ros.core.loop.run_closed_loop` ends the log at the step before; :func:`settle`
then cuts the log at the first logged row that diverges, if there is an earlier one (an estimate
or a torque: the plant never sees them). The ODE plant's fused compiled run is checked when its
one call returns (it stops by itself on a non-finite state or a kernel that declines). What is
left, rows 0 … k − 1, is all finite: the figures of merit are those of the run up to the
divergence, and :class:`Divergence` says where and why.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

#: |value| (SI: m, m/s, rad/s) past which a finite quantity has run away
RUNAWAY = 1.0e6
#: (RunLog field, columns checked against RUNAWAY (None: none), what it is, unit)
LOGGED = (
    ("pose", (0, 1), "true position", "m"),
    ("twist", (0, 1), "true body twist", "m/s, rad/s"),
    ("wheel_speed", (0, 1), "true wheel speed", "rad/s"),
    ("x_hat", (0, 1, 3, 4), "estimate x̂", "m, rad/s"),
    ("P", None, "estimate covariance P", ""),
    ("axle", None, "commanded axle torque", "N·m"),
    ("error", (0, 1), "tracking error e", "m"),
)
#: PlantSample fields the guard checks (each against RUNAWAY on the columns given)
SAMPLED = (
    ("pose", (0, 1), "true position", "m"),
    ("twist", (0, 1), "true body twist", "m/s, rad/s"),
    ("wheel_speed", (0, 1), "true wheel speed", "rad/s"),
)


@dataclass(frozen=True)
class Divergence:
    """Where a run diverged: ``step`` k, its time ``t`` (s) and ``reason`` (one line)."""

    step: int
    t: float
    reason: str

    def as_dict(self) -> dict[str, Any]:
        """metrics.json ``divergence``."""
        return {"step": self.step, "t": self.t, "reason": self.reason}

    def line(self) -> str:
        """One line for stderr and a campaign's ``error`` column."""
        return f"diverged at t = {self.t:.3f} s (step {self.step}): {self.reason}"


class StopRun(Exception):  # noqa: N818 - a signal to the loop, not an error
    """Raised by a plant's ``step`` to end the run before that step (the run has diverged)."""


def _verdict(values: np.ndarray, columns: tuple[int, ...] | None, what: str, unit: str) -> str | None:
    """Why ``values`` (one step's row) diverges, or None."""
    row = np.asarray(values, dtype=float).reshape(-1)
    if not np.all(np.isfinite(row)):
        return f"{what} not finite ({np.array2string(row, precision=4, threshold=8)})"
    if columns is not None:
        big = float(np.max(np.abs(row[list(columns)])))
        if big > RUNAWAY:
            return f"{what} ran away: {big:.3g} {unit}, beyond the bound {RUNAWAY:g}"
    return None


def _fine(values: np.ndarray, columns: tuple[int, ...], more: np.ndarray | None = None) -> bool:
    """The fast per-step test of :func:`_verdict` (about a µs): every value of ``values`` (and of
    ``more``) finite, those of ``columns`` within :data:`RUNAWAY` (a sum of finite values that
    overflows counts as not finite: a runaway too)."""
    row = values.tolist()
    total = sum(row) + (more.sum() if more is not None else 0.0)
    if total - total != 0.0:  # inf or NaN
        return False
    for c in columns:
        if not -RUNAWAY <= row[c] <= RUNAWAY:
            return False
    return True


def first_bad_row(log: Any) -> tuple[int, str] | None:
    """(first row k of ``log`` that diverges, why), or None when every row is fine."""
    rows = len(log.t)
    first: tuple[int, str] | None = None
    for name, columns, what, unit in LOGGED:
        a = np.asarray(getattr(log, name), dtype=float).reshape(rows, -1)
        cols = a[:, list(columns)] if columns is not None else None
        total = float(a.sum())
        if total - total == 0.0 and (cols is None or not cols.size or float(np.abs(cols).max()) <= RUNAWAY):
            continue  # the whole series is fine (the common case: one pass over it)
        sums = a.sum(axis=1)
        with np.errstate(invalid="ignore"):
            bad = sums - sums != 0.0  # NaN or inf in the row
            if cols is not None:
                bad |= np.any(np.abs(cols) > RUNAWAY, axis=1)
        hits = np.flatnonzero(bad)
        if hits.size and (first is None or hits[0] < first[0]):
            first = (int(hits[0]), _verdict(a[hits[0]], columns, what, unit) or what)
    return first


def truncated(log: Any, rows: int) -> Any:
    """``log`` (a RunLog) with its first ``rows`` rows only: every per-step array cut."""
    n = len(log.t)
    for f in dataclasses.fields(log):
        value = getattr(log, f.name)
        if isinstance(value, np.ndarray) and value.ndim and len(value) == n:
            setattr(log, f.name, value[:rows])
    return log


def settle(log: Any, stopped: Divergence | None) -> tuple[Any, Divergence | None]:
    """The log cut before its first diverging row (at least row 0 kept) and the divergence, the
    earlier of that row and ``stopped`` (the guard's, at the step after the log's last row)."""
    bad = first_bad_row(log)
    if bad is None:
        return log, stopped
    k, reason = bad
    found = Divergence(k, float(log.t[k]), reason)
    return truncated(log, max(k, 1)), found


def nulled(metrics: dict[str, Any], keep: tuple[str, ...] = ("params", "model")) -> dict[str, Any]:
    """``metrics`` with every non-finite number replaced by None (JSON null), ``keep``'s entries
    as they are: a run that diverged at its first step has figures of nothing finite."""

    def clean(x: Any) -> Any:
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        if isinstance(x, float) and not math.isfinite(x):
            return None
        return x

    return {k: v if k in keep else clean(v) for k, v in metrics.items()}


class Guard:
    """A plant whose ``step`` raises :class:`StopRun` (recording :attr:`divergence`) when the new
    state diverges or the plant raises ``FloatingPointError``, or, before stepping, when the
    estimate of ``estimator`` (its ``filter.x``, ``filter.P``) is not finite or has run away (that
    row is logged already: :func:`settle` finds it); the rest is the plant's own."""

    def __init__(self, plant: Any, estimator: Any = None):
        self._plant, self._estimator = plant, estimator
        self.k = 0
        self.divergence: Divergence | None = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self._plant, name)

    def reset(self) -> Any:
        self.k = 0
        return self._plant.reset()

    def step(self, *args: Any, **kwargs: Any) -> Any:
        self.k += 1
        t = self.k * float(self._plant.dt)
        filt = getattr(self._estimator, "filter", None)
        if filt is not None and not _fine(filt.x, (0, 1, 3, 4), filt.P):
            self.k -= 1
            self._stop(
                t - float(self._plant.dt),
                _verdict(filt.x, (0, 1, 3, 4), "estimate x̂", "m, rad/s")
                or _verdict(filt.P, None, "estimate covariance P", "")
                or "estimate",
            )
        try:
            sample = self._plant.step(*args, **kwargs)
        except FloatingPointError as exc:
            self._stop(t, f"the plant raised: {' '.join(str(exc).split())}")
        if not (_fine(sample.pose, (0, 1)) and _fine(sample.twist, (0, 1)) and _fine(sample.wheel_speed, (0, 1))):
            for name, columns, what, unit in SAMPLED:
                reason = _verdict(getattr(sample, name), columns, what, unit)
                if reason is not None:
                    self._stop(float(getattr(sample, "t", t)), reason)
        return sample

    def _stop(self, t: float, reason: str) -> None:
        self.divergence = Divergence(self.k, t if math.isfinite(t) else self.k * float(self._plant.dt), reason)
        raise StopRun(self.divergence.line())
