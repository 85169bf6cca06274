"""Kinematic tracking laws and the backstepping torque controller (SPEC §3, report §2.4–2.5)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slip_ukf_ros.core import jit
from slip_ukf_ros.core.angles import wrap_angle
from slip_ukf_ros.core.compensation import load_feedforward
from slip_ukf_ros.core.model import RobotParams, axle_torque, inertia_matrices, torque_for_acceleration

LAWS = ("report", "linearized", "nonlinear")
MIN_REF_SPEED = 0.05  # m/s: floor on |v_d| in the gain k2 = (a² − ω_d²)/v_d of the linearized law


@dataclass(frozen=True)
class Gains:
    """Controller gains: k1–k3 of the kinematic law, k4/k5 of the wheel-speed loop (1/s)."""

    k1: float = 1.0
    k2: float = 15.0
    k3: float = 1.0
    k4: float = 10.0
    k5: float = 10.0
    zeta: float = 0.7
    a: float = 1.0


def tracking_error(q: np.ndarray, q_r: np.ndarray) -> np.ndarray:
    """``e = Rot(θ)ᵀ(q_r − q)`` in the robot frame, ``e3`` wrapped to (−π, π]; shape ``(..., 3)``."""
    dx, dy = q_r[..., 0] - q[..., 0], q_r[..., 1] - q[..., 1]
    c, s = np.cos(q[..., 2]), np.sin(q[..., 2])
    return np.stack([c * dx + s * dy, -s * dx + c * dy, wrap_angle(q_r[..., 2] - q[..., 2])], axis=-1)


def kinematic_law(law: str, e: np.ndarray, v_r: float, w_r: float, g: Gains) -> tuple[float, float]:
    """Auxiliary velocity ``η = (v, ω)`` that drives the tracking error ``e`` to zero.

    - ``report`` (report §2.4, after [10]; ω first, v uses it):
      ``ω = ω_r + (v_r/2)[k3(e2 + k3 e3) + sin(e3)/k2]``, ``v = v_r cos e3 − k3 e3 ω + k1 e1``;
    - ``linearized`` (§2.5): ``k1 = k3 = 2ζa``, ``k2 = (a² − ω_r²)/v_r``,
      ``v = v_r cos e3 + k1 e1``, ``ω = ω_r + k2 e2 + k3 e3``;
    - ``nonlinear`` (§2.5): constant ``k2``, ``k1 = k3 = 2ζ√(ω_r² + k2 v_r²)``,
      ``ω = ω_r + k2 v_r (sin e3 / e3) e2 + k3 e3``.
    """
    e1, e2, e3 = float(e[0]), float(e[1]), float(e[2])
    if law == "report":
        w = w_r + 0.5 * v_r * (g.k3 * (e2 + g.k3 * e3) + np.sin(e3) / g.k2)
        return v_r * np.cos(e3) - g.k3 * e3 * w + g.k1 * e1, w
    if law == "linearized":
        k13 = 2 * g.zeta * g.a
        v_d = np.copysign(max(abs(v_r), MIN_REF_SPEED), v_r if v_r != 0 else 1.0)
        k2 = (g.a**2 - w_r**2) / v_d
        return v_r * np.cos(e3) + k13 * e1, w_r + k2 * e2 + k13 * e3
    if law == "nonlinear":
        k13 = 2 * g.zeta * np.sqrt(w_r**2 + g.k2 * v_r**2)
        sinc = np.sinc(e3 / np.pi)  # sin(e3)/e3, = 1 at e3 = 0
        return v_r * np.cos(e3) + k13 * e1, w_r + g.k2 * v_r * sinc * e2 + k13 * e3
    raise ValueError(f"unknown kinematic law {law!r}, expected one of {', '.join(LAWS)}")


def desired_wheel_speeds(params: RobotParams, v: float, w: float, slip_e: np.ndarray) -> np.ndarray:
    """Report eq. (3): ``ω_Ld = (2v − bω)/(2r(1 − i_Le))``, ``ω_Rd = (2v + bω)/(2r(1 − i_Re))``."""
    return np.array([2 * v - params.b * w, 2 * v + params.b * w]) / (2 * params.r * (1.0 - slip_e))


@dataclass
class ControlOutput:
    """One controller step: ``axle`` torque (N·m, limited), tracking error ``e`` (m, m, rad),
    ``eta = (v, ω)`` (m/s, rad/s), ``xi_d`` (rad/s), ``xi_d_dot`` (rad/s²), and whether it saturated."""

    axle: np.ndarray
    e: np.ndarray
    eta: np.ndarray
    xi_d: np.ndarray
    xi_d_dot: np.ndarray
    saturated: bool


class BacksteppingController:
    """``u = ξ̇_d − diag(k4, k5)(ξ − ξ_d)``, ``τ = B̄⁻¹ M̄ u`` with ``M̄, B̄`` from the slip estimates.

    ``ξ̇_d`` is a filtered derivative (time constant ``xi_d_filter_tau``; 0 gives the backward
    difference): ``ξ̇_d,k = (ξ_d,k − z_{k−1})/(T_f + dt)``, ``z_k = z_{k−1} + dt·ξ̇_d,k`` with
    ``z = 0`` before the start (the robot is at rest). A jump of ξ_d therefore gives a bounded
    ``ξ̇_d`` instead of a spike of height jump/dt. Slip estimates are clamped to
    ``[slip_floor, slip_clamp]`` (``slip_floor`` < 0: braking slip too) before ``1/(1 − i)``;
    axle torques are saturated at ``torque_limit`` (N·m).
    """

    def __init__(
        self,
        gains: Gains,
        law: str = "report",
        dt: float = 0.01,
        slip_clamp: float = 0.9,
        torque_limit: float = np.inf,
        xi_d_filter_tau: float = 0.05,
        slip_floor: float = 0.0,
    ) -> None:
        if law not in LAWS:
            raise ValueError(f"unknown kinematic law {law!r}, expected one of {', '.join(LAWS)}")
        self.gains, self.law, self.dt = gains, law, dt
        self.slip_clamp, self.torque_limit, self.filter_tau = slip_clamp, torque_limit, xi_d_filter_tau
        self.slip_floor = slip_floor
        #: compute with the compiled step (core/jit/control.py); False: the numpy code below
        self.compiled = jit.enabled()
        self.reset()

    def reset(self) -> None:
        """Forget the derivative filter's memory (robot at rest)."""
        self._z = np.zeros(2)

    def compute(
        self,
        params: RobotParams,
        q: np.ndarray,
        xi: np.ndarray,
        slip_e: np.ndarray,
        q_r: np.ndarray,
        v_r: float,
        w_r: float,
        load: np.ndarray | None = None,
    ) -> ControlOutput:
        """Torques for pose ``q``, wheel speeds ``xi`` and slip estimates ``slip_e`` against ``(q_r, v_r, ω_r)``;
        ``load`` (F in N, M in N·m; None: none) is fed forward
        (:func:`~slip_ukf_ros.core.compensation.load_feedforward`)."""
        slip_e = np.clip(np.asarray(slip_e, dtype=float), self.slip_floor, self.slip_clamp)
        extra = None if load is None else load_feedforward(params, load)
        if self.compiled:
            return self._compute_compiled(params, q, xi, slip_e, q_r, v_r, w_r, extra)
        e = tracking_error(np.asarray(q, dtype=float), np.asarray(q_r, dtype=float))
        v, w = kinematic_law(self.law, e, v_r, w_r, self.gains)
        xi_d = desired_wheel_speeds(params, v, w, slip_e)
        xi_d_dot = (xi_d - self._z) / (self.filter_tau + self.dt)
        self._z = self._z + self.dt * xi_d_dot
        u = xi_d_dot - np.array([self.gains.k4, self.gains.k5]) * (np.asarray(xi, dtype=float) - xi_d)
        tau = torque_for_acceleration(params, q[2], slip_e, u)
        axle = axle_torque(params, tau) if extra is None else axle_torque(params, tau) + extra
        limited = np.clip(axle, -self.torque_limit, self.torque_limit)
        saturated = bool(np.any(limited != axle))
        return ControlOutput(limited, e, np.array([v, w]), xi_d, xi_d_dot, saturated)

    def _compute_compiled(self, params, q, xi, slip_e, q_r, v_r, w_r, extra=None) -> ControlOutput:
        """:meth:`compute` after the slip limiting, by the compiled kernel (same outputs); ``extra``:
        axle torques (N·m) added before the limit (the load feed-forward)."""
        from slip_ukf_ros.core.jit.control import control_step

        key = self.__dict__.get("_jit_key")
        if key is None or key[0] is not params or key[1] is not self.gains:
            M0 = inertia_matrices(params)[0]
            g = self.gains
            self._jit_args = (
                np.array([g.k1, g.k2, g.k3, g.k4, g.k5, g.zeta, g.a], dtype=float),
                np.array([params.r, params.b, M0[0, 0], M0[0, 1]]),
            )
            self._jit_key = (params, self.gains)
        g_arr, m_arr = self._jit_args
        out = control_step(
            np.asarray(q, dtype=float),
            np.asarray(xi, dtype=float),
            slip_e,
            np.asarray(q_r, dtype=float),
            float(v_r),
            float(w_r),
            LAWS.index(self.law),
            g_arr,
            m_arr,
            self._z,
            float(self.dt),
            float(self.filter_tau),
            MIN_REF_SPEED,
        )
        self._z = out[9:11]
        axle = out[11:13] if extra is None else out[11:13] + extra
        limited = np.minimum(np.maximum(axle, -self.torque_limit), self.torque_limit)  # = np.clip
        saturated = bool(limited[0] != axle[0] or limited[1] != axle[1])
        return ControlOutput(limited, out[0:3], out[3:5], out[5:7], out[7:9], saturated)
