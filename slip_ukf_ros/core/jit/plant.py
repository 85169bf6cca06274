"""Compiled RK4 step of the ODE plant (plants/ode.py ``rk4_step``, the numpy reference).

State ``(x, y, θ, ω_L, ω_R)`` (m, m, rad, rad/s, rad/s), model force τ (N), slip held constant
over the step, ``dt`` in s; ``m = (r, b, M̄₀⁻¹ row-major)`` as in :mod:`.filters`. Products are
taken in the reference's order; sums of the RK4 stages as ``((s1 + 2 s2) + 2 s3) + s4``.
"""

from __future__ import annotations

import math

import numpy as np

from slip_ukf_ros.core.jit import njit


@njit
def derivative(q: np.ndarray, tau0: float, tau1: float, i0: float, i1: float, m: np.ndarray, out: np.ndarray) -> None:
    """model.state_derivative of one state ``q`` (5,) into ``out``."""
    r, b = m[0], m[1]
    kl = (1.0 - i0) * q[3]
    kr = (1.0 - i1) * q[4]
    v = kl * (0.5 * r) + kr * (0.5 * r)
    out[0] = v * math.cos(q[2])
    out[1] = v * math.sin(q[2])
    out[2] = kl * (-r / b) + kr * (r / b)
    out[3] = (tau0 * m[2] + tau1 * m[4]) * (r / (1.0 - i0))
    out[4] = (tau0 * m[3] + tau1 * m[5]) * (r / (1.0 - i1))


@njit
def rk4(state: np.ndarray, tau0: float, tau1: float, i0: float, i1: float, dt: float, m: np.ndarray) -> np.ndarray:
    """One classical Runge–Kutta step over ``dt``; returns the new state (5,)."""
    s = np.empty((4, 5))
    q = np.empty(5)
    derivative(state, tau0, tau1, i0, i1, m, s[0])
    for stage, h in ((1, 0.5 * dt), (2, 0.5 * dt), (3, dt)):
        for j in range(5):
            q[j] = state[j] + h * s[stage - 1, j]
        derivative(q, tau0, tau1, i0, i1, m, s[stage])
    out = np.empty(5)
    for j in range(5):
        out[j] = state[j] + dt / 6.0 * (((s[0, j] + 2 * s[1, j]) + 2 * s[2, j]) + s[3, j])
    return out
