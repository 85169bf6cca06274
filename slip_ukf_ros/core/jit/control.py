"""Compiled backstepping controller step (core/control.py ``BacksteppingController.compute``).

Takes the slip estimate *after* the controller's own limiting (clamp to ``[0, slip_clamp]``, and
whatever pre-processing the Python side applies), so that stays in one place, the reference.
Units: pose (m, m, rad), wheel speeds rad/s, model force τ N, axle torque N·m, ``dt`` s.
``g = (k1, k2, k3, k4, k5, zeta, a)``; ``m = (r, b, A, C)`` with M̄₀ = [[A, C], [C, A]] (kg·m²).
"""

from __future__ import annotations

import math

import numpy as np

from slip_ukf_ros.core.jit import njit

#: kinematic law codes (control.LAWS order)
REPORT, LINEARIZED, NONLINEAR = 0, 1, 2


@njit
def _wrap(a: float) -> float:
    return math.pi - ((math.pi - a) % (2.0 * math.pi))


@njit
def _law(
    law: int, e1: float, e2: float, e3: float, v_r: float, w_r: float, g: np.ndarray, min_speed: float
) -> tuple[float, float]:
    k1, k2, k3, zeta, a = g[0], g[1], g[2], g[5], g[6]
    if law == REPORT:
        w = w_r + 0.5 * v_r * (k3 * (e2 + k3 * e3) + math.sin(e3) / k2)
        return v_r * math.cos(e3) - k3 * e3 * w + k1 * e1, w
    if law == LINEARIZED:
        k13 = 2 * zeta * a
        v_d = math.copysign(max(abs(v_r), min_speed), v_r if v_r != 0 else 1.0)
        kk = (a * a - w_r * w_r) / v_d
        return v_r * math.cos(e3) + k13 * e1, w_r + kk * e2 + k13 * e3
    k13 = 2 * zeta * math.sqrt(w_r * w_r + k2 * v_r * v_r)
    x = e3 / math.pi
    y = math.pi * (1.0e-20 if x == 0 else x)  # numpy.sinc's own guard
    return v_r * math.cos(e3) + k13 * e1, w_r + k2 * v_r * (math.sin(y) / y) * e2 + k13 * e3


@njit
def control_step(q, xi, slip, q_r, v_r, w_r, law, g, m, z, dt, filter_tau, min_speed):
    """One controller step; returns (13,): e (3), η = (v, ω) (2), ξ_d (2), ξ̇_d (2), the new
    derivative-filter memory z (2) and the *unlimited* axle torques (2)."""
    r, b, A, C = m[0], m[1], m[2], m[3]
    out = np.empty(13)
    dx, dy = q_r[0] - q[0], q_r[1] - q[1]
    c, s = math.cos(q[2]), math.sin(q[2])
    e1, e2, e3 = c * dx + s * dy, -s * dx + c * dy, _wrap(q_r[2] - q[2])
    v, w = _law(law, e1, e2, e3, v_r, w_r, g, min_speed)
    out[0], out[1], out[2], out[3], out[4] = e1, e2, e3, v, w
    xd0 = (2 * v - b * w) / (2 * r * (1.0 - slip[0]))
    xd1 = (2 * v + b * w) / (2 * r * (1.0 - slip[1]))
    dd0 = (xd0 - z[0]) / (filter_tau + dt)
    dd1 = (xd1 - z[1]) / (filter_tau + dt)
    out[5], out[6], out[7], out[8] = xd0, xd1, dd0, dd1
    out[9], out[10] = z[0] + dt * dd0, z[1] + dt * dd1
    u0 = dd0 - g[3] * (xi[0] - xd0)
    u1 = dd1 - g[4] * (xi[1] - xd1)
    a0, a1 = (1.0 - slip[0]) * u0, (1.0 - slip[1]) * u1
    out[11] = r * ((a0 * A + a1 * C) / r)
    out[12] = r * ((a0 * C + a1 * A) / r)
    return out
