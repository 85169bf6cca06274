"""The unknown external load as filter states (docs/theory.md §4.2).

The load is a force ``F`` along the heading (N, positive pushing the base forward: a downhill
slope's ``m·g·sin φ``, a push; a tow, an uphill slope and rolling resistance make it negative) and a
yaw moment ``M`` about the vertical axis through the base centre (N·m, positive counter-clockwise
seen from above, REP-103). Projected onto the wheel speeds like the motors' own force
(``M̄ξ̇ = B̄τ + Sᵀf_ext``, ``f_ext = (F cos θ, F sin θ, M)``, ``Sᵀ f_ext = r·D·τ_load``), the load
acts as a generalised wheel force

    τ_load = (F/2 − M/b,  F/2 + M/b)     (N, the model's unit of τ; SPEC §2)

added to the motors', so that ``ξ̇ = r D⁻¹ M̄₀⁻¹ (τ + τ_load)``: :func:`load_force` is this one
equation, used by the filter's process model (:func:`load_process`), the fusion model's and the
controller's feed-forward (:func:`slip_ukf_ros.core.compensation.load_feedforward`).


The filter with the load (``estimator.model: load``) carries ``x = (x, y, θ, ω_L, ω_R, i_L, i_R, F, M)``
(n = 9): the first seven move as in SPEC §4, F and M are random walks (their Q from
``estimator.load_random_walk``, per √s, times δt); the filter is core/load_filter.py.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from slip_ukf_ros.core.model import RobotParams

#: number of load states and their names (units: N, N·m)
N_LOAD = 2
LOAD_NAMES: tuple[str, str] = ("load_force", "load_moment")
#: state indices of (F, M) in the 9-state filter
LOAD = slice(7, 7 + N_LOAD)


def load_force(params: RobotParams, load: np.ndarray) -> np.ndarray:
    """Generalised wheel force (N) ``(..., 2)`` of a load ``(..., 2)`` = (F in N along the heading,
    M in N·m about z): ``(F/2 − M/b, F/2 + M/b)``."""
    F, M = load[..., 0], load[..., 1]
    half, turn = 0.5 * F, M / params.b
    return np.stack([half - turn, half + turn], axis=-1)


def is_load_model(est: dict[str, Any]) -> bool:
    """``estimator.model`` asks for the load states. A section without ``model`` (a partial one
    built by hand) is not the load model: the schema's default is not (test/test_settings.py)."""
    return est.get("model") == "load"


def load_noise(est: dict[str, Any], dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Q diagonal per step, P0 diagonal)`` of (F, M) from an ``estimator`` section: the random
    walk ``load_random_walk`` (N/√s, N·m/√s) as variance per step δt (s), the prior
    ``load_std0`` (N, N·m) squared."""
    walk = np.asarray(est["load_random_walk"], dtype=float)
    return walk**2 * dt, np.asarray(est["load_std0"], dtype=float) ** 2
