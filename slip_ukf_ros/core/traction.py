"""Could the ground carry what the robot was asked to do? Requested against available traction.

A wheel pushes the base with at most ``μ·N``; over both wheels and the casters' share of the
weight the base's horizontal acceleration is at most ``μ·g`` (the casters carry part of the load,
so the true limit is lower still). The acceleration the run asked for at step k is that of the
axle torques the plant applied, ``a_long = (τ_L + τ_R)/(r·m)``, combined with the reference's
centripetal ``v_r·ω_r``: ``a_req = √(a_long² + (v_r·ω_r)²)``. Where ``a_req > μ·g`` the ground cannot
give it and the wheels slide whatever the estimator does; :func:`traction_check` says for how long,
so that a run lost on ice says so in its metrics instead of quietly sliding away.
"""

from __future__ import annotations

import numpy as np

G = 9.80665  # m/s²


def traction_check(
    t: np.ndarray,
    applied: np.ndarray,
    v_r: np.ndarray,
    w_r: np.ndarray,
    r: float,
    m: float,
    mu: float | None,
    limited_s: float = 1.0,
) -> dict | None:
    """Figures for metrics.json's ``traction``: ``mu``, ``available_accel`` (μ·g, m/s²), the peak
    ``requested_accel`` (m/s²), the time and the longest stretch with the request above what is
    available (s), and ``traction_limited``: at least ``limited_s`` s in all (a traction-limited
    controller's request flickers about the limit, so the total, not the longest stretch, says it). ``applied`` is
    (K, 2) axle torques (N·m), ``v_r``, ``w_r`` the reference's speeds (m/s, rad/s) at times ``t``
    (s); ``mu`` None (a plant without friction, e.g. prescribed slip): None."""
    if mu is None or len(t) < 2:
        return None
    a_long = (applied[:, 0] + applied[:, 1]) / (r * m)
    a_req = np.hypot(a_long, np.asarray(v_r) * np.asarray(w_r))
    available = mu * G
    over = a_req > available
    dt = float(np.median(np.diff(t)))
    longest = run = 0
    for flag in over.tolist():
        run = run + 1 if flag else 0
        longest = max(longest, run)
    return {
        "mu": mu,
        "available_accel": available,
        "requested_accel_max": float(a_req.max()),
        "limited_s": float(over.sum() * dt),
        "limited_longest_s": float(longest * dt),
        "traction_limited": bool(over.sum() * dt >= limited_s),
    }


def plant_mu(plant: dict) -> float | None:
    """The wheel–ground friction coefficient of a ``plant`` section (``mu`` where set, else
    ``lateral_friction``); None for the ODE plant, whose slip is prescribed."""
    if plant.get("backend", "ode") == "ode":
        return None
    return float(plant["mu"]) if float(plant.get("mu", -1.0)) >= 0 else float(plant.get("lateral_friction", 1.0))
