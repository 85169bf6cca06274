"""The in-process closed loop (core/loop.py ``run_closed_loop``) fused into one compiled call.

Covers the ODE plant (RK4 with prescribed slip, measurement noise drawn beforehand from the
plant's own ``numpy`` Generator in the order the plant draws it), one UKF or EKF through the
engine's lock-step path (predict with the torque of the previous step, then the update of all
five rows, the slip bounds imposed as core/constraints.py does) and
the backstepping controller with every compensation mode (estimate, truth with its low-pass,
none; the knee; the slip clamp) and feedback (estimate, measurement). The
reference and the slip profile are sampled beforehand in numpy with the arithmetic of
``Reference.at`` and ``PiecewiseLinear.value``. Each step calls the very kernels the per-step
loop calls (``core/jit/plant.rk4``, ``filters.{ukf,ekf}_predict_one`` then ``update_one``,
``control.control_step``), in the same order, so the numbers are those of the per-step compiled
loop with ``wire=True`` (test/test_fused_loop.py holds them to it at 1e-12 relative; in practice
bit for bit): every yaw the estimator and the controller read goes through the quaternion round
trip, the reference is taken at the step's integer-ns stamp, the plant integrates the command
clamped to ``effort_limit`` and the filter predicts with that applied torque or with the command
as ``estimator.torque_source`` says (core/torques.py, the node suite's rule).

Where a kernel cannot decide (a covariance to repair, a singular S, NaN) or the plant's state
turns non-finite, the kernel stops and :func:`run_fused` returns None with the plant's Generator
restored: the caller then runs the per-step loop, which repairs, counts or raises as it always
did. Units: m, rad, s, rad/s, N (model force), N·m (axle torque), as in the kernels called.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from slip_ukf_ros.core.jit import njit
from slip_ukf_ros.core.jit.control import control_step
from slip_ukf_ros.core.jit.filters import NS, NX, NY, ekf_predict_one, ukf_predict_one, update_one
from slip_ukf_ros.core.jit.plant import rk4

#: compensation modes (ControllerStep.compensation) and feedback (ControllerStep.feedback) codes
ESTIMATE, TRUTH, NO_COMPENSATION = 0, 1, 2
COMPENSATION = {"estimate": ESTIMATE, "truth": TRUTH}


@njit
def _wrap(a: float) -> float:
    """model.wrap_angle of one float: to (−π, π]."""
    return math.pi - ((math.pi - a) % (2.0 * math.pi))


@njit
def _wire_yaw(yaw: float) -> float:
    """angles.wire_yaw: ``yaw`` (rad) after the quaternion round trip, the same operations."""
    x, y, z, w = 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@njit
def _filter_step(first, ukf, x, P, tau0, tau1, count, h, consts, Q, y, R, bounds, work, xo, Po):
    """One engine step of one filter: ``count`` predicts by ``h`` s (none when ``first``), then
    the update with all of ``y``; returns the NIS (NaN: a kernel declined, stop)."""
    xp, Pp, sigf, S, Kg, nu = work
    lam = consts[6] if ukf else 0.0
    for _ in range(0 if first else count):
        if ukf:
            ok = ukf_predict_one(x, P, tau0, tau1, h, consts[0:6], lam, consts[7:7 + NS],
                                 consts[7 + NS:7 + 2 * NS], Q, xp, Pp, sigf)
        else:
            ok = ekf_predict_one(x, P, tau0, tau1, h, consts[0:6], Q, xp, Pp)
        if not ok:
            return np.nan
        x[:] = xp
        P[:, :] = Pp
    return update_one(x, P, y, R, bounds[0] != 0.0, bounds[1], bounds[2], xo, Po, S, Kg, nu)


@njit
def _limit(v: float, lo: float, hi: float) -> float:
    """``np.clip`` of one float (NaN stays NaN)."""
    if v < lo:
        v = lo
    if v > hi:
        v = hi
    return v


@njit
def _compensated(mode, x_hat, slip_true, oracle, cf, out) -> None:
    """ControllerStep's slip choice into ``out`` (2,): the estimate, the (low-passed) truth or
    zeros, shaped past the knee (compensation.shaped_slip), then clamped as the controller does.
    ``cf = (dt, filter τ, min speed, floor, clamp, torque limit, knee, oracle gain, oracle on)``;
    ``oracle`` (2,) is the low-pass state, updated here."""
    for j in range(2):
        if mode == ESTIMATE:
            s = x_hat[5 + j]
        elif mode == TRUTH:
            s = slip_true[j]
            if cf[8] != 0.0:
                oracle[j] = oracle[j] + cf[7] * (s - oracle[j])
                s = oracle[j]
        else:
            s = 0.0
        knee = cf[6]
        if knee < 1.0 and not abs(s) <= knee:
            sign = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else s)
            s = sign * max(2.0 * knee - abs(s), 0.0)
        out[j] = _limit(s, cf[3], cf[4])


@njit
def _loop(ukf, x0, P0, consts, Q, R, bounds, count, h, state0, pm, noise_std, noise, slip, pf,
          law, mode, feedback, g, cm, cf, q_r, v_r, w_r, meas, xs, Ps, nis, err, axle, applied, states):
    """K + 1 rows of the closed loop (K = len(noise) − 1 plant steps) into the output arrays;
    returns ``(first step not taken (K + 1: none), saturated steps)``.
    ``pf = (plant dt, effort limit, wheel radius, filter sees the applied torque (1) or the command)``;
    ``feedback`` 0: the estimate, else the measurement; ``pm`` the plant's and ``cm`` the
    controller's model constants; ``q_r`` (K + 1, 3) at the stamps, θ_r turned into what
    ``/reference`` carries here (in place: pass a copy to keep it)."""
    K = noise.shape[0] - 1
    x, P = x0.copy(), P0.copy()
    work = (np.empty(NX), np.empty((NX, NX)), np.empty((NS, NX)), np.empty((NY, NY)), np.empty((NX, NY)),
            np.empty(NY))
    state = state0.copy()
    y_est, slip_e, oracle, z, fb = np.empty(NY), np.empty(2), np.zeros(2), np.zeros(2), np.empty(NY)
    tau0 = tau1 = 0.0
    saturated = 0
    r = pf[2]
    for k in range(K + 1):
        states[k] = state
        for j in range(NY):
            meas[k, j] = state[j] + noise_std[j] * noise[k, j]
        meas[k, 2] = _wrap(meas[k, 2])
        y_est[:] = meas[k]
        y_est[2] = _wire_yaw(meas[k, 2])
        nis[k] = _filter_step(k == 0, ukf, x, P, tau0, tau1, count, h, consts, Q, y_est, R, bounds, work,
                              xs[k], Ps[k])
        if math.isnan(nis[k]):
            return k, saturated
        x[:] = xs[k]
        P[:, :] = Ps[k]
        if feedback == 0:  # the estimate as /slip_ukf/odom and /slip_ukf/joint_states carry it
            fb[:] = x[0:5]
            fb[2] = _wire_yaw(x[2])
        else:  # the measurement as /odom and /joint_states carry it
            fb[:] = y_est
        q_r[k, 2] = _wire_yaw(q_r[k, 2])
        _compensated(mode, x, slip[k], oracle, cf, slip_e)
        out = control_step(fb[0:3], fb[3:5], slip_e, q_r[k], v_r[k], w_r[k], law, g, cm, z, cf[0], cf[1], cf[2])
        z[:] = out[9:11]
        err[k] = out[0:3]
        a0, a1 = _limit(out[11], -cf[5], cf[5]), _limit(out[12], -cf[5], cf[5])
        axle[k, 0], axle[k, 1] = a0, a1
        saturated += a0 != out[11] or a1 != out[12]
        if k < K:  # core/torques.plant_torque: clamped to ±effort_limit (a finite command: min/max)
            e0, e1 = (_limit(a0, -pf[1], pf[1]), _limit(a1, -pf[1], pf[1])) if pf[1] < np.inf else (a0, a1)
            applied[k, 0], applied[k, 1] = e0, e1
            # model_force of the torque the filter sees over [t_k, t_{k+1}] (core/torques.filter_uses_applied)
            tau0, tau1 = (e0 / r, e1 / r) if pf[3] != 0.0 else (a0 / r, a1 / r)
            state = rk4(state, e0 / r, e1 / r, slip[k, 0], slip[k, 1], pf[0], pm)
            for j in range(5):
                if not math.isfinite(state[j]):
                    return k + 1, saturated
    return K + 1, saturated


def profile_values(profile, t: np.ndarray) -> np.ndarray:
    """``PiecewiseLinear.value`` at every time of ``t`` (s), vectorised with its very arithmetic."""
    times, values = np.asarray(profile.times, dtype=float), np.asarray(profile.values, dtype=float)
    k = np.searchsorted(times, t, side="right") - 1  # = bisect.bisect_right − 1
    out = np.where(k < 0, values[0], values[-1])
    mid = (k >= 0) & (k < len(times) - 1)
    km, tm = k[mid], t[mid]
    out[mid] = values[km] + (tm - times[km]) / (times[km + 1] - times[km]) * (values[km + 1] - values[km])
    return out


def reference_table(reference, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``Reference.at`` at every time of ``t`` (s): ``q_r`` (K, 3), ``v_r``, ``ω_r`` (K,), vectorised
    with its very arithmetic (not ``Reference.sample``'s ``np.interp``)."""
    rt = reference.t
    h = rt[1] - rt[0]
    u = np.minimum(np.maximum((t - rt[0]) / h, 0.0), len(rt) - 1.0)
    k = np.minimum(u.astype(np.int64), len(rt) - 2)
    f = u - k
    pose = (1 - f)[:, None] * reference.pose[k] + f[:, None] * reference.pose[k + 1]
    return (pose, (1 - f) * reference.v[k] + f * reference.v[k + 1],
            (1 - f) * reference.omega[k] + f * reference.omega[k + 1])


@dataclass
class OdeInputs:
    """What the fused loop needs of the ODE plant: model, period ``dt`` (s), initial state (5,),
    noise standard deviations (5,), the Generator it draws from, the slip profiles and the effort
    limit (N·m). Its model constants for core/jit/plant.rk4, ``(r, b, M̄₀⁻¹)``, are the filter's
    (``_model_args`` of the same model)."""

    params: object
    dt: float
    state0: np.ndarray
    noise_std: np.ndarray
    rng: np.random.Generator
    slip_left: object
    slip_right: object
    effort_limit: float


def covers(estimator, control) -> bool:
    """The fused loop computes exactly what the per-step loop would with these steps: a fresh
    compiled UKF or EKF (one filter, no NIS gate) and a compiled controller."""
    from slip_ukf_ros.core.control import LAWS
    from slip_ukf_ros.core.ekf import BatchedSlipEKF
    from slip_ukf_ros.core.ukf import BatchedSlipUKF

    batch = estimator.filter.batch
    return (type(batch) in (BatchedSlipUKF, BatchedSlipEKF) and batch.compiled and batch.n_filters == 1
            and batch.settings.nis_gate == np.inf and batch.settings.adaptive is None
            and estimator.k == 0 and estimator.engine is None
            and control.controller.compiled and control.controller.law in LAWS
            and not control.controller._z.any() and control.oracle.state is None)


def run_fused(plant: OdeInputs, estimator, control, steps: int):
    """:func:`~slip_ukf_ros.core.loop.run_closed_loop` of ``steps`` plant steps with the sensor of
    ``slip-ukf-sim`` (θ through the quaternion round trip) in one compiled call, when
    :func:`covers` holds; returns its :class:`~slip_ukf_ros.core.loop.RunLog` or None where a
    kernel declined (the plant's Generator is then as before: run the per-step loop). The step
    objects are read, not advanced. ``wall_s`` is the compiled loop's (the kernel loaded first);
    ``ukf_step_s`` holds one figure: the mean wall time of a whole closed-loop step, plant and
    controller included (the filter's own step is not timed apart inside the kernel)."""
    from slip_ukf_ros.core.control import LAWS, MIN_REF_SPEED
    from slip_ukf_ros.core.engine import substeps
    from slip_ukf_ros.core.loop import RunLog
    from slip_ukf_ros.core.torques import filter_uses_applied
    from slip_ukf_ros.core.ukf import BatchedSlipUKF

    batch, ctl = estimator.filter.batch, control.controller
    batch.params = plant.params  # what the engine sets from the plant's sample (and the RK4's model)
    _, _, consts, Q, *_ = batch._predict_plan()
    _, _, _, R, bounds = batch._update_plan_now()
    dt_ns = int(round(float(estimator.dt) * 1e9))
    count, h = substeps(dt_ns, dt_ns, float(estimator.dt))  # every interval is one step
    rows = steps + 1
    t = np.arange(rows, dtype=float) * plant.dt
    slip = np.stack([profile_values(plant.slip_left, t), profile_values(plant.slip_right, t)], axis=1)
    q_r, v_r, w_r = reference_table(control.reference, np.rint(t * 1e9) * 1e-9)  # loop.stamp_time
    g, p = ctl.gains, plant.params
    gains = np.array([g.k1, g.k2, g.k3, g.k4, g.k5, g.zeta, g.a], dtype=float)
    M0 = _inertia(p)
    cm = np.array([p.r, p.b, M0[0, 0], M0[0, 1]])
    oracle_on = control.oracle_filter_tau > 0.0
    gain = control.oracle.dt / (control.oracle.tau + control.oracle.dt) if oracle_on else 0.0
    cf = np.array([ctl.dt, ctl.filter_tau, MIN_REF_SPEED, ctl.slip_floor, ctl.slip_clamp, ctl.torque_limit,
                   control.compensation_knee, gain, float(oracle_on)], dtype=float)
    saved = plant.rng.bit_generator.state
    noise = plant.rng.standard_normal((rows, 5))
    log = RunLog.allocate(rows)
    states = np.empty((rows, 5))
    head = (isinstance(batch, BatchedSlipUKF), np.ascontiguousarray(batch.x[0]), np.ascontiguousarray(batch.P[0]),
            consts, np.ascontiguousarray(Q[0]), np.ascontiguousarray(R[0]), bounds, count, h,
            np.asarray(plant.state0, dtype=float), batch._model_args(), np.asarray(plant.noise_std, dtype=float))
    uses_applied = float(filter_uses_applied(estimator.torque_source))
    tail = (slip, np.array([plant.dt, plant.effort_limit, p.r, uses_applied], dtype=float), LAWS.index(ctl.law),
            COMPENSATION.get(control.compensation, NO_COMPENSATION), 0 if control.feedback == "estimate" else 1,
            gains, cm, cf, q_r, v_r, w_r, log.measurement, log.x_hat, log.P, log.nis, log.error, log.axle,
            log.applied, states)
    q_traj = q_r.copy()  # the reference as the trajectory computes it: logged (run.mcap's writer wires it)
    warm_tail = tail[:8] + (q_r.copy(),) + tail[9:]  # (the kernel wires θ_r in place: not twice)
    _loop(*head, noise[:1], *warm_tail)  # step 0 alone: loads the kernel (~0.3 s)
    tic = time.perf_counter()  # wall_s: the loop itself, as the per-step loop's
    done, saturated = _loop(*head, noise, *tail)
    if done < rows:
        plant.rng.bit_generator.state = saved
        return None
    _fill(log, t, states, slip, (q_traj, v_r, w_r), p)
    log.saturated_steps = int(saturated)
    log.wall_s = time.perf_counter() - tic
    log.ukf_step_s = np.array([log.wall_s / rows])
    return log


def _inertia(params) -> np.ndarray:
    from slip_ukf_ros.core.model import _inertia_matrices

    return _inertia_matrices(params)[0]


def _fill(log, t: np.ndarray, states: np.ndarray, slip: np.ndarray, reference: tuple, params) -> None:
    """The plant's and the reference's columns of ``log`` (what PlantSample and the controller
    step report), from the states and the profiles sampled beforehand."""
    from slip_ukf_ros.core.model import body_velocity

    q_r, v_r, w_r = reference
    log.t[:] = t
    log.reference[:, :3], log.reference[:, 3], log.reference[:, 4] = q_r, v_r, w_r
    log.pose[:], log.wheel_speed[:] = states[:, :3], states[:, 3:5]
    v, w = body_velocity(params, log.wheel_speed, slip)
    log.twist[:, 0], log.twist[:, 1] = v, w
    log.slip[:], log.slip_valid[:] = slip, True
    log.slip_velocity[:] = -slip * (params.r * log.wheel_speed)
    log.mass[:], log.yaw_inertia[:] = params.m, params.I
