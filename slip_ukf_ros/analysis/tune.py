"""Fitting the slip UKF's noise covariances Q and R to a recorded run.

Objective
    The innovation log-likelihood of the run's measurements under a filter setting,
    ``ℓ = Σ_k −½(ν_kᵀ S_k⁻¹ ν_k + log det S_k)`` (nats; the constant −(5/2)·log 2π per step is
    left out, as in the issue), summed over the *fit* steps (the first ``fit_fraction`` of the
    run). ν_k is the innovation of step k (m, m, rad, rad/s, rad/s; θ wrapped) and S_k its
    predicted covariance ``H P̄ Hᵀ + R``. The filter sees what the estimator node saw (the inputs
    of :mod:`slip_ukf_ros.analysis.reestimate`, same start from the seed's filter stream), with the
    NIS gate off: the likelihood is that of the plain filter.

Candidates
    A candidate is a vector of log10 values of the tuned diagonal entries (``q_diag`` 7,
    ``r_diag`` 5). Many candidates run as one :class:`~slip_ukf_ros.core.ukf.BatchedSlipUKF`:
    its arithmetic broadcasts Q ``(N, 7, 7)`` and R ``(N, 5, 5)`` stacks (as re-estimation grids
    use them), so no extension of the filter is needed.

Search (:func:`search`)
    1. Coarse grid: one log10 offset per tuned group (all of ``q_diag`` moved together, all of
       ``r_diag`` together) from the file's values, −4.5 … +4.5 decades in steps of 1.5 (7 or
       49 candidates, one pass).
    2. Batched axis Newton: every pass probes each coordinate at c ± s (2D + 1 candidates) and
       tries the points half-way and all the way to where the previous pass's per-axis parabolas
       (and, separately, its better probes) pointed; the best point is the next centre; s follows
       twice the model's step and halves when a pass gains nothing.
    3. Full-quadratic polish (:func:`polish`): 1 + 2D + D(D−1)/2 candidates give the whole
       Hessian, whose Newton step is evaluated together with the next design. The variances are
       coupled (x, y, θ share the pose; Q and R of a channel trade off), which axis parabolas
       cannot see: they stall a few hundredths of a decade from the optimum.
    The search ends when it has converged (two passes gained less than ``tol`` nats, s fell below
    ``min_step``, or a polish step gained less than ``tol``) or at its pass budget
    (:class:`Budget`): ``soft`` passes (20) when by then the held-out ANIS is inside the central
    half of its 95 % band and the last two passes gained less than ½ nat per tuned variance (the result has stopped
    moving by more than its own statistical uncertainty), else up to ``hard`` passes (60).
    Why batched: a pass over the data costs little more for ~10–30 filters than for one (numpy
    call overhead, ``benchmarks/bench_tune.py``), so methods that evaluate a set of points per
    pass use the batch; scipy's Nelder–Mead and Powell evaluate one point per pass (compared in
    the benchmark and docs/tuning.md).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from slip_ukf_ros.analysis.inputs import Inputs
from slip_ukf_ros.analysis.reestimate import StepModels
from slip_ukf_ros.base.config import Config
from slip_ukf_ros.compose.factory import make_ukf, random_streams
from slip_ukf_ros.core import metrics as mx
from slip_ukf_ros.core.kalman import N_MEAS, N_STATE
from slip_ukf_ros.core.model import model_force
from slip_ukf_ros.core.ukf import BatchedSlipUKF

#: the parameters ``--tune`` accepts: name → number of diagonal entries
TUNABLE = {"estimator.q_diag": N_STATE, "estimator.r_diag": N_MEAS}
#: log10 bounds of every tuned variance (a variance of 1e-14 is as good as 0 here)
LOG_BOUNDS = (-14.0, 2.0)


class TuneError(ValueError):
    """A user mistake in what to tune (one line)."""


def parse_tune(text: str) -> list[str]:
    """``estimator.q_diag,estimator.r_diag`` (or without ``estimator.``) → canonical names."""
    names = []
    for raw in [t.strip() for t in text.split(",") if t.strip()]:
        name = raw if "." in raw else f"estimator.{raw}"
        if name not in TUNABLE:
            raise TuneError(f"--tune {raw}: not tunable, allowed {', '.join(TUNABLE)}")
        if name not in names:
            names.append(name)
    if not names:
        raise TuneError(f"--tune: no parameter given, allowed {', '.join(TUNABLE)}")
    return names


@dataclass(frozen=True)
class Layout:
    """Where the entries of a candidate vector go: ``names`` in order, each a full diagonal."""

    names: tuple[str, ...]

    @property
    def size(self) -> int:
        return sum(TUNABLE[n] for n in self.names)

    def slices(self) -> dict[str, slice]:
        out, a = {}, 0
        for n in self.names:
            out[n] = slice(a, a + TUNABLE[n])
            a += TUNABLE[n]
        return out

    def start(self, config: Config) -> np.ndarray:
        """log10 of the file's values of the tuned entries (clipped into :data:`LOG_BOUNDS`)."""
        est = config.node("estimator")
        vals = np.concatenate([np.asarray(est[n.split(".", 1)[1]], dtype=float) for n in self.names])
        return np.clip(np.log10(np.maximum(vals, 10 ** LOG_BOUNDS[0])), *LOG_BOUNDS)

    def diagonals(self, config: Config, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q (N, 7), r (N, 5)) diagonals for candidates ``theta`` (N, D) of log10 values."""
        theta = np.atleast_2d(theta)
        est = config.node("estimator")
        q = np.tile(np.asarray(est["q_diag"], dtype=float), (len(theta), 1))
        r = np.tile(np.asarray(est["r_diag"], dtype=float), (len(theta), 1))
        for n, sl in self.slices().items():
            (q if n.endswith("q_diag") else r)[:] = 10.0 ** theta[:, sl]
        return q, r

    def values(self, theta: np.ndarray) -> dict[str, list[float]]:
        """{name: list of variances} of one candidate."""
        return {n: [float(v) for v in 10.0 ** np.asarray(theta)[sl]] for n, sl in self.slices().items()}


# --------------------------------------------------------------------------- the objective


@dataclass
class Evaluation:
    """Per-step log-likelihood terms ``ll`` (K, N) and NIS (K, N) of N candidates over steps
    [0, K) of the run; ``x`` (K, N, 7) estimates when asked for; ``repairs`` (N,); ``nis_dof``
    (K,) the rows each step's update measured (0: predicted only), the NIS's degrees of freedom."""

    ll: np.ndarray
    nis: np.ndarray
    x: np.ndarray | None
    repairs: np.ndarray
    nis_dof: np.ndarray | None = None

    def anis_band(self, n: int, part: slice) -> tuple[float | None, list[float]]:
        """ANIS of candidate ``n`` over the steps ``part`` and the 95 % band of that average for
        the rows those updates really had (Σ NIS ~ χ²(Σ m_k), core/metrics.py)."""
        nis = self.nis[part, n]
        ok = np.isfinite(nis)
        dof = (np.full(len(self.nis), N_MEAS) if self.nis_dof is None else self.nis_dof)[part][ok]
        band = list(mx.sum_chi2_band(dof.sum() if dof.size else N_MEAS, int(ok.sum())))
        return (float(nis[ok].mean()) if ok.any() else None), band


def run_candidates(
    inputs: Inputs, config: Config, q: np.ndarray, r: np.ndarray, steps: int | None = None, keep_x: bool = False
) -> Evaluation:
    """Run N filters (diagonals ``q`` (N, 7), ``r`` (N, 5)) over the first ``steps`` steps.

    Each step is :class:`~slip_ukf_ros.core.loop.EstimatorStep`'s (no prediction at k = 0), as
    :func:`slip_ukf_ros.analysis.reestimate.run_batch` does it. A candidate whose filter fails
    (non-finite S) gets ``ll = −inf`` from that step on. Steps whose measurement is not finite are
    predicted only (``ll`` 0, NIS NaN there), as the estimator node rejects such measurements.
    """
    K = inputs.steps if steps is None else min(int(steps), inputs.steps)
    N = len(q)
    models = StepModels(config.shared, inputs.torso)
    est = {**config.node("estimator"), "nis_gate": 0.0}
    one = make_ukf(est, models.at(0), random_streams(config.shared["seed"])[1])
    if not isinstance(one.batch, BatchedSlipUKF):
        raise TuneError("estimator.method: tuning needs the UKF (ukf), got ekf")
    batch = BatchedSlipUKF(models.at(0), one.batch.settings, np.tile(one.x, (N, 1)), np.tile(one.P, (N, 1, 1)))
    batch.Q = q[:, :, None] * np.eye(N_STATE)
    batch.R = r[:, :, None] * np.eye(N_MEAS)
    dt = float(config.shared["dt"])
    ll = np.empty((K, N))
    nis = np.empty((K, N))
    X = np.empty((K, N, N_STATE)) if keep_x else None
    y, axle_prev = inputs.y, np.nan_to_num(inputs.axle_prev, nan=0.0, posinf=0.0, neginf=0.0)
    usable = np.isfinite(y).all(axis=1)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        for k in range(K):
            if k:
                params = models.at(k)
                batch.params = params
                batch.predict(model_force(params, axle_prev[k]), dt)
            if not usable[k]:  # the estimator node rejects a non-finite measurement: predict only
                ll[k], nis[k] = 0.0, np.nan
                if X is not None:
                    X[k] = batch.x
                continue
            batch.update(y[k])
            sign, logdet = np.linalg.slogdet(batch.S)
            nis[k] = batch.nis_raw
            ll[k] = np.where(sign > 0, -0.5 * (batch.nis_raw + logdet), -np.inf)
            if X is not None:
                X[k] = batch.x
    ll[~np.isfinite(ll)] = -np.inf
    ll = np.minimum.accumulate(np.where(np.isinf(ll), -np.inf, 0.0), axis=0) + np.where(np.isinf(ll), 0.0, ll)
    return Evaluation(ll, nis, X, batch.repairs.copy(), np.where(usable[:K], N_MEAS, 0))


_WORKER: dict[str, Any] = {}


def _worker_init(inputs: Inputs, config: Config, steps: int) -> None:
    _WORKER.update(inputs=inputs, config=config, steps=steps)


def _worker_ll(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    return run_candidates(_WORKER["inputs"], _WORKER["config"], q, r, _WORKER["steps"]).ll.sum(axis=0)


@dataclass
class Objective:
    """Fit log-likelihood of candidate vectors (log10 values, :class:`Layout`) on the first
    ``fit_steps`` steps; counts passes over the data and filter-steps run. ``jobs`` > 1 splits
    every pass's candidates over that many worker processes (one batch each), so a pass
    uses both cores of a 2-core machine. They are spawned, never forked: a fork after the compiled
    batched filter's worker threads ran deadlocks the child (seen in the test suite). Call
    :meth:`close` (or use ``with``) to stop them."""

    inputs: Inputs
    config: Config
    layout: Layout
    fit_steps: int
    jobs: int = 1
    passes: int = 0
    filter_steps: int = 0
    history: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    _pool: Any = None

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        """ℓ (nats) of each row of ``theta`` (N, D); −inf where a filter failed."""
        theta = np.clip(np.atleast_2d(np.asarray(theta, dtype=float)), *LOG_BOUNDS)
        q, r = self.layout.diagonals(self.config, theta)
        parts = min(self.jobs, len(theta) // 4)  # a few filters per batch at least, else one process
        if parts > 1:
            if self._pool is None:
                import multiprocessing as mp

                self._pool = mp.get_context("spawn").Pool(
                    self.jobs, _worker_init, (self.inputs, self.config, self.fit_steps)
                )
            chunks = np.array_split(np.arange(len(theta)), parts)
            value = np.concatenate(self._pool.starmap(_worker_ll, [(q[c], r[c]) for c in chunks]))
        else:
            value = run_candidates(self.inputs, self.config, q, r, self.fit_steps).ll.sum(axis=0)
        self.passes += 1
        self.filter_steps += len(theta) * self.fit_steps
        self.history.append((theta.copy(), value.copy()))
        return value

    def close(self) -> None:
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None

    def __enter__(self) -> Objective:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------- the search


#: passes after which a search whose result is good enough stops, and the most it runs otherwise
SOFT_PASSES, MAX_PASSES = 20, 60
#: the part of the held-out ANIS's 95 % band (its centre) a settled result must be in
SETTLED_BAND = 0.5


@dataclass
class Budget:
    """How many more passes a search may run: up to ``soft``; beyond it up to ``hard`` unless the
    result is *settled*: the last two passes gained less than ½ nat per tuned variance (a
    likelihood-ratio change within the estimate's own 1σ uncertainty) and ``good(theta)`` (the
    best candidate's held-out ANIS in the central half of its band: :func:`held_out_check`) holds. Without
    ``good`` (or with ``hard`` ≤ ``soft``) the cap is ``min(soft, hard)``. ``stop`` says why the
    search ended (metrics.json ``search.stop``)."""

    soft: int = SOFT_PASSES
    hard: int = MAX_PASSES
    good: Callable[[np.ndarray], bool] | None = None
    stop: str = "converged"

    def left(self, theta: np.ndarray, trace: list[float]) -> int:
        """Passes still allowed after ``len(trace)`` passes whose best point is ``theta``."""
        n, soft = len(trace), min(self.soft, self.hard)
        if n + 1 < soft or self.good is None or self.hard <= soft:
            self.stop = "converged" if n < soft else f"cap ({soft} passes)"
            return soft - n
        gain = trace[-1] - trace[-3] if n >= 3 else np.inf
        if gain < 0.5 * len(theta) and self.good(theta):
            self.stop = f"settled ({n} passes)"
            return soft - n
        self.stop = "converged" if n < self.hard else f"cap ({self.hard} passes)"
        return self.hard - n


def held_out_check(inputs: Inputs, config: Config, layout: Layout, fit_steps: int) -> Callable[[np.ndarray], bool]:
    """``good(theta)``: candidate ``theta``'s ANIS over the held-out steps is inside the central
    half of its 95 % band (:data:`SETTLED_BAND`; one filter over the whole run; the held-out part
    only decides when to stop, never where: a result at the band's edge searches on)."""
    seen: dict[bytes, bool] = {}

    def good(theta: np.ndarray) -> bool:
        key = np.asarray(theta, dtype=float).tobytes()
        if key not in seen:
            q, r = layout.diagonals(config, theta)
            anis, band = run_candidates(inputs, config, q, r).anis_band(0, slice(fit_steps, None))
            seen[key] = settled_anis(anis, band)
        return seen[key]

    return good


def settled_anis(anis: float | None, band: Sequence[float]) -> bool:
    """``anis`` lies in the central :data:`SETTLED_BAND` part of its 95 % ``band`` (lo, hi)."""
    lo, hi = band
    trim = 0.5 * (1.0 - SETTLED_BAND) * (hi - lo)
    return anis is not None and lo + trim <= anis <= hi - trim


@dataclass
class SearchResult:
    """Best candidate (log10 values), its ℓ, the start's ℓ, and the search's cost."""

    theta: np.ndarray
    value: float
    start_value: float
    passes: int
    candidates: int
    filter_steps: int
    trace: list[float]  # best ℓ after each pass
    stop: str = "converged"  # why the search ended (Budget.stop)


def coarse_grid(layout: Layout, start: np.ndarray, offsets: Sequence[float]) -> np.ndarray:
    """Every combination of one log10 offset per tuned group added to ``start``."""
    groups = list(layout.slices().values())
    combos = np.array(np.meshgrid(*[offsets] * len(groups), indexing="ij")).reshape(len(groups), -1).T
    out = np.tile(start, (len(combos), 1))
    for g, sl in enumerate(groups):
        out[:, sl] += combos[:, g : g + 1]
    return np.clip(out, *LOG_BOUNDS)


def _axis_probes(c: np.ndarray, s: float) -> np.ndarray:
    """``c``, then ``c + s·e_i`` and ``c − s·e_i`` for every axis: (2D + 1, D)."""
    D = len(c)
    return np.vstack([c, c + s * np.eye(D), c - s * np.eye(D)])


def newton_step(f0: float, fp: np.ndarray, fm: np.ndarray, s: float) -> np.ndarray:
    """Per-axis step from the parabola through (−s, fm), (0, f0), (+s, fp), clipped to ±2s;
    where the parabola is not concave (or a probe failed) the step goes to the better probe."""
    fp = np.where(np.isfinite(fp), fp, -1e300)
    fm = np.where(np.isfinite(fm), fm, -1e300)
    g = (fp - fm) / (2 * s)
    h = (fp - 2 * f0 + fm) / s**2
    towards_better = np.where(fp > fm, s, -s) * (np.maximum(fp, fm) > f0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        step = np.where(h < 0, -g / h, towards_better)
    return np.clip(np.nan_to_num(step), -2 * s, 2 * s)


#: log10 offsets of the coarse grid (per tuned group; deliberately not on whole decades)
GRID_OFFSETS = (-4.5, -3.0, -1.5, 0.0, 1.5, 3.0, 4.5)
#: fractions of the way to the last pass's model targets tried at the new centre
TOWARDS = (0.5, 1.0)


def search(
    objective: Callable[[np.ndarray], np.ndarray],
    start: np.ndarray,
    layout: Layout,
    grid_offsets: Sequence[float] = GRID_OFFSETS,
    step: float = 1.0,
    min_step: float = 0.03,
    max_passes: int = SOFT_PASSES,
    tol: float = 1.0,
    progress: Any = None,
    budget: Budget | None = None,
) -> SearchResult:
    """Coarse grid, then batched diagonal-Newton refinement (module docstring). ``objective``
    maps (N, D) log10 candidates to (N,) ℓ; ``progress`` an optional tqdm-like bar (one tick a
    pass). Every pass is one call of ``objective``; the pass count includes the grid's. The
    passes allowed: ``budget`` (:class:`Budget`), else ``max_passes``. The search also ends when
    two passes gained less than ``tol`` nats together (a likelihood-ratio difference of 1 nat is
    far below what separates settings that behave differently)."""
    budget = Budget(max_passes, max_passes) if budget is None else budget
    evals, trace = 0, []

    def run(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        nonlocal evals
        theta = np.clip(theta, *LOG_BOUNDS)
        evals += len(theta)
        value = np.asarray(objective(theta), dtype=float)
        if progress is not None:
            progress.update(1)
        return theta, np.where(np.isnan(value), -np.inf, value)

    grid, values = run(np.vstack([start, coarse_grid(layout, start, grid_offsets)]))
    start_value = float(values[0])
    k = int(np.argmax(values))
    c, fc = grid[k].copy(), float(values[k])
    trace.append(fc)
    s, D = float(step), len(start)
    targets: list[np.ndarray] = []  # where the last pass's axis model pointed (Newton, greedy)
    while budget.left(c, trace) > 0 and s >= min_step and not (len(trace) > 3 and 0 < trace[-1] - trace[-3] < tol):
        towards = [c + t * (a - c) for a in targets for t in TOWARDS]
        pts, vals = run(np.vstack([_axis_probes(c, s), *towards]))
        up, down = vals[1 : D + 1], vals[D + 1 : 2 * D + 1]
        newton = newton_step(fc, up, down, s)
        greedy = np.where(np.maximum(up, down) > fc, np.where(up > down, s, -s), 0.0)
        targets = [c + newton, c + greedy]
        k = int(np.argmax(vals))
        if vals[k] > fc + 1e-9 * max(1.0, abs(fc)):
            c, fc = pts[k].copy(), float(vals[k])
            # probes about twice the model's step: wide probes bias the parabola (ℓ is skewed in log space)
            s = min(s, max(2.0 * float(np.abs(newton).max()), min_step))
        else:
            s *= 0.5
        trace.append(fc)
    if budget.left(c, trace) >= 2:
        c, fc = polish(run, c, fc, min(max(s, 2 * min_step), 0.2), budget.left, tol, trace)
    return SearchResult(
        c, fc, start_value, len(trace), evals, int(getattr(objective, "filter_steps", 0)), trace, budget.stop
    )


def quadratic_design(c: np.ndarray, s: float) -> np.ndarray:
    """Points for a full quadratic model around ``c``: ``c``, ``c ± s·e_i``, ``c + s(e_i + e_j)``
    (i < j): 1 + 2D + D(D−1)/2 rows."""
    D = len(c)
    iu, ju = np.triu_indices(D, 1)
    pairs = np.zeros((len(iu), D))
    pairs[np.arange(len(iu)), iu] = s
    pairs[np.arange(len(iu)), ju] = s
    return np.vstack([_axis_probes(c, s), c + pairs])


def quadratic_step(values: np.ndarray, D: int, s: float, radius: float) -> np.ndarray:
    """Newton step of the quadratic through :func:`quadratic_design`'s values, the Hessian made
    negative definite (eigenvalues capped at −1e-6 of the largest magnitude), length ≤ ``radius``."""
    f0, up, down = values[0], values[1 : D + 1], values[D + 1 : 2 * D + 1]
    g = (up - down) / (2 * s)
    H = np.diag((up - 2 * f0 + down) / s**2)
    iu, ju = np.triu_indices(D, 1)
    H[iu, ju] = H[ju, iu] = (values[2 * D + 1 :] - up[iu] - up[ju] + f0) / s**2
    if not np.all(np.isfinite(H)) or not np.all(np.isfinite(g)):
        return np.zeros(D)
    w, V = np.linalg.eigh(H)
    w = np.minimum(w, -1e-6 * max(float(np.abs(w).max()), 1e-300))
    step = -(V / w) @ (V.T @ g)
    norm = float(np.linalg.norm(step))
    return step * (radius / norm) if norm > radius else step


def polish(
    run: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    c: np.ndarray,
    fc: float,
    s: float,
    left: Callable[[np.ndarray, list[float]], int],
    tol: float,
    trace: list[float],
) -> tuple[np.ndarray, float]:
    """Full-quadratic Newton passes around the axis search's result: the channels' variances are
    coupled (x, y and θ share the pose; Q and R of one channel trade off), which the axis
    parabolas cannot see. A pass evaluates the step *and* the design around it, so an accepted
    step costs one pass; a failed one halves s and models again around the best point.
    ``left(best, trace)``: the passes still allowed (:meth:`Budget.left`)."""
    D = len(c)
    best, fbest = c.copy(), fc

    def model(at: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        nonlocal best, fbest
        pts, vals = run(quadratic_design(at, s))
        k = int(np.argmax(vals))
        if vals[k] > fbest:
            best, fbest = pts[k].copy(), float(vals[k])
        trace.append(fbest)
        return pts, vals

    _pts, vals = model(c)
    while left(best, trace) > 0:
        target = np.clip(c + quadratic_step(vals, D, s, radius=4 * s * np.sqrt(D)), *LOG_BOUNDS)
        _pts, new_vals = model(target)
        if new_vals[0] > fc:  # the step gained: the design around it is the next model
            gain = float(new_vals[0]) - fc
            c, fc, vals = target, float(new_vals[0]), new_vals
            if gain < tol:
                break
        elif left(best, trace) > 0:  # it did not: a smaller design around the best point
            s *= 0.5
            c, fc = best.copy(), fbest
            _pts, vals = model(c)
    return best, fbest
