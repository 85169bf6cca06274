"""The in-process closed loop (core/loop.py ``run_closed_loop``) in one compiled call: the side
of the step objects.

:func:`covers` says when the fused kernel (``core/jit/closed_loop.loop``) computes exactly what
the per-step loop would with the given estimator and controller steps; :func:`run_fused` takes
their constants (the filter's :class:`~slip_ukf_ros.core.compiled.PredictPlan` and
:class:`~slip_ukf_ros.core.compiled.UpdatePlan`, the controller's gains), runs the kernel and
fills a :class:`~slip_ukf_ros.core.loop.RunLog`, or returns None (the plant's Generator
restored) where a kernel declined: the caller then runs the per-step loop. What the kernel
computes, and in which order, is described in :mod:`slip_ukf_ros.core.jit.closed_loop`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from slip_ukf_ros.core.control import LAWS, MIN_REF_SPEED
from slip_ukf_ros.core.ekf import BatchedSlipEKF
from slip_ukf_ros.core.engine import substeps
from slip_ukf_ros.core.model import body_velocity, inertia_matrices
from slip_ukf_ros.core.torques import filter_uses_applied
from slip_ukf_ros.core.ukf import BatchedSlipUKF


@dataclass
class OdeInputs:
    """What the fused loop needs of the ODE plant: model, period ``dt`` (s), initial state (5,),
    noise standard deviations (5,), the Generator it draws from, the slip profiles and the effort
    limit (N·m). Its model constants for core/jit/plant.rk4, ``(r, b, M̄₀⁻¹)``, are the filter's
    (``model_constants()`` of the same model)."""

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
    batch = estimator.filter.batch
    return (
        type(batch) in (BatchedSlipUKF, BatchedSlipEKF)
        and batch.compiled
        and batch.n_filters == 1
        and batch.settings.nis_gate == np.inf
        and batch.settings.adaptive is None
        and estimator.k == 0
        and estimator.engine is None
        and control.controller.compiled
        and control.controller.law in LAWS
        and not control.controller._z.any()
        and control.oracle.state is None
    )


def run_fused(plant: OdeInputs, estimator, control, steps: int):
    """:func:`~slip_ukf_ros.core.loop.run_closed_loop` of ``steps`` plant steps with the sensor of
    ``slip-ukf-sim`` (θ through the quaternion round trip) in one compiled call, when
    :func:`covers` holds; returns its :class:`~slip_ukf_ros.core.loop.RunLog` or None where a
    kernel declined (the plant's Generator is then as before: run the per-step loop). The step
    objects are read, not advanced. ``wall_s`` is the compiled loop's (the kernel loaded first);
    ``ukf_step_s`` holds one figure: the mean wall time of a whole closed-loop step, plant and
    controller included (the filter's own step is not timed apart inside the kernel)."""
    from slip_ukf_ros.core.jit import closed_loop as kernel
    from slip_ukf_ros.core.loop import RunLog

    batch, ctl = estimator.filter.batch, control.controller
    batch.params = plant.params  # what the engine sets from the plant's sample (and the RK4's model)
    plan, upd = batch.predict_plan(), batch.update_plan()
    dt_ns = int(round(float(estimator.dt) * 1e9))
    count, h = substeps(dt_ns, dt_ns, float(estimator.dt))  # every interval is one step
    rows = steps + 1
    t = np.arange(rows, dtype=float) * plant.dt
    slip = np.stack([kernel.profile_values(plant.slip_left, t), kernel.profile_values(plant.slip_right, t)], axis=1)
    q_r, v_r, w_r = kernel.reference_table(control.reference, np.rint(t * 1e9) * 1e-9)  # loop.stamp_time
    p = plant.params
    gains, cm, cf = _control_constants(control, p)
    saved = plant.rng.bit_generator.state
    noise = plant.rng.standard_normal((rows, 5))
    log = RunLog.allocate(rows)
    states = np.empty((rows, 5))
    head = (
        isinstance(batch, BatchedSlipUKF),
        np.ascontiguousarray(batch.x[0]),
        np.ascontiguousarray(batch.P[0]),
        plan.consts,
        np.ascontiguousarray(plan.Q[0]),
        np.ascontiguousarray(upd.R[0]),
        upd.limits,
        count,
        h,
        np.asarray(plant.state0, dtype=float),
        batch.model_constants(),
        np.asarray(plant.noise_std, dtype=float),
    )
    uses_applied = float(filter_uses_applied(estimator.torque_source))
    tail = (
        slip,
        np.array([plant.dt, plant.effort_limit, p.r, uses_applied], dtype=float),
        LAWS.index(ctl.law),
        kernel.COMPENSATION.get(control.compensation, kernel.NO_COMPENSATION),
        0 if control.feedback == "estimate" else 1,
        gains,
        cm,
        cf,
        q_r,
        v_r,
        w_r,
        log.measurement,
        log.x_hat,
        log.P,
        log.nis,
        log.error,
        log.axle,
        log.applied,
        states,
    )
    q_traj = q_r.copy()  # the reference as the trajectory computes it: logged (run.mcap's writer wires it)
    warm_tail = tail[:8] + (q_r.copy(),) + tail[9:]  # (the kernel wires θ_r in place: not twice)
    kernel.loop(*head, noise[:1], *warm_tail)  # step 0 alone: loads the kernel (~0.3 s)
    tic = time.perf_counter()  # wall_s: the loop itself, as the per-step loop's
    done, saturated = kernel.loop(*head, noise, *tail)
    if done < rows:
        plant.rng.bit_generator.state = saved
        return None
    _fill(log, t, states, slip, (q_traj, v_r, w_r), p)
    log.saturated_steps = int(saturated)
    log.wall_s = time.perf_counter() - tic
    log.ukf_step_s = np.array([log.wall_s / rows])
    return log


def _control_constants(control, p) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The controller step's gains, model (r, b, M0[0, 0], M0[0, 1]) and flat settings as the
    closed-loop kernel reads them (``p``: the plant's :class:`~slip_ukf_ros.core.model.RobotParams`)."""
    ctl = control.controller
    g = ctl.gains
    gains = np.array([g.k1, g.k2, g.k3, g.k4, g.k5, g.zeta, g.a], dtype=float)
    M0 = inertia_matrices(p)[0]
    cm = np.array([p.r, p.b, M0[0, 0], M0[0, 1]])
    oracle_on = control.oracle_filter_tau > 0.0
    gain = control.oracle.dt / (control.oracle.tau + control.oracle.dt) if oracle_on else 0.0
    cf = np.array(
        [
            ctl.dt,
            ctl.filter_tau,
            MIN_REF_SPEED,
            ctl.slip_floor,
            ctl.slip_clamp,
            ctl.torque_limit,
            control.compensation_knee,
            gain,
            float(oracle_on),
        ],
        dtype=float,
    )
    return gains, cm, cf


def _fill(log, t: np.ndarray, states: np.ndarray, slip: np.ndarray, reference: tuple, params) -> None:
    """The plant's and the reference's columns of ``log`` (what PlantSample and the controller
    step report), from the states and the profiles sampled beforehand."""
    q_r, v_r, w_r = reference
    log.t[:] = t
    log.reference[:, :3], log.reference[:, 3], log.reference[:, 4] = q_r, v_r, w_r
    log.pose[:], log.wheel_speed[:] = states[:, :3], states[:, 3:5]
    v, w = body_velocity(params, log.wheel_speed, slip)
    log.twist[:, 0], log.twist[:, 1] = v, w
    log.slip[:], log.slip_valid[:] = slip, True
    log.slip_velocity[:] = -slip * (params.r * log.wheel_speed)
    log.mass[:], log.yaw_inertia[:] = params.m, params.I
