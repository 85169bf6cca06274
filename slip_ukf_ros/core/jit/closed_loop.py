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

The kernel is :func:`loop`; the side of the step objects (which runs it covers, its inputs, the
log it fills) is :mod:`slip_ukf_ros.core.closed_loop`. Where a kernel cannot decide (a covariance
to repair, a singular S, NaN) or the plant's state turns non-finite, the kernel stops and
``run_fused`` returns None with the plant's Generator
restored: the caller then runs the per-step loop, which repairs, counts or raises as it always
did. Units: m, rad, s, rad/s, N (model force), N·m (axle torque), as in the kernels called.
"""

from __future__ import annotations

import math

import numpy as np

from slip_ukf_ros.core.jit import layout, njit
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
    m = consts[0 : layout.MODEL_LEN]
    lam = consts[layout.UKF_LAM] if ukf else 0.0
    Wm, Wc = consts[layout.UKF_WM : layout.UKF_WC], consts[layout.UKF_WC : layout.UKF_LEN]
    for _ in range(0 if first else count):
        if ukf:
            ok = ukf_predict_one(x, P, tau0, tau1, h, m, lam, Wm, Wc, Q, xp, Pp, sigf)
        else:
            ok = ekf_predict_one(x, P, tau0, tau1, h, m, Q, xp, Pp)
        if not ok:
            return np.nan
        x[:] = xp
        P[:, :] = Pp
    clip, lo, hi = bounds[layout.LIMIT_CLIP] != 0.0, bounds[layout.LIMIT_LOWER], bounds[layout.LIMIT_UPPER]
    return update_one(x, P, y, R, clip, lo, hi, xo, Po, S, Kg, nu)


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
def loop(ukf, x0, P0, consts, Q, R, bounds, count, h, state0, pm, noise_std, noise, slip, pf,
         law, mode, feedback, g, cm, cf, q_r, v_r, w_r, meas, xs, Ps, nis, err, axle, applied, states):  # fmt: skip
    """K + 1 rows of the closed loop (K = len(noise) − 1 plant steps) into the output arrays;
    returns ``(first step not taken (K + 1: none), saturated steps)``.
    ``pf = (plant dt, effort limit, wheel radius, filter sees the applied torque (1) or the command)``;
    ``feedback`` 0: the estimate, else the measurement; ``pm`` the plant's and ``cm`` the
    controller's model constants; ``q_r`` (K + 1, 3) at the stamps, θ_r turned into what
    ``/reference`` carries here (in place: pass a copy to keep it)."""
    K = noise.shape[0] - 1
    x, P = x0.copy(), P0.copy()
    work = (np.empty(NX), np.empty((NX, NX)), np.empty((NS, NX)), np.empty((NY, NY)), np.empty((NX, NY)), np.empty(NY))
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
        nis[k] = _filter_step(k == 0, ukf, x, P, tau0, tau1, count, h, consts, Q, y_est, R, bounds, work, xs[k], Ps[k])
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
    return (
        pose,
        (1 - f) * reference.v[k] + f * reference.v[k + 1],
        (1 - f) * reference.omega[k] + f * reference.omega[k + 1],
    )
