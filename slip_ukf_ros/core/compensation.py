"""Slip compensation that cannot run away past the traction peak; pure numpy.

The controller compensates a slip ``i`` by asking for the wheel speed ``ω_d/(1 − i)`` (report
eq. 3). On a contact whose traction saturates (Coulomb, or creep past its peak at slip
``μ·compliance``) a faster wheel brings no more traction, only more slip: the estimate rises, the
demand rises with it and the wheel spins up without bound (measured on E8 with the report's
settings at μ = 0.15: ‖e‖ 29 m). ``slip_clamp`` bounds the factor but keeps the positive feedback.

Here the slip the controller uses is shaped by :func:`shaped_slip`: equal to the estimate up to a
knee ``i_k`` (``controller.compensation_knee``), then falling linearly to zero at ``2·i_k`` and zero
beyond; the same for braking slip (negative). Past the knee a higher slip *lowers* the demand: the
loop slip → wheel-speed demand → slip has a negative gain there, so it cannot run away whatever μ
is, and a sliding wheel (slip → 1) is driven as if there were no compensation at all. Creep slip
below the knee (rubber and carpet: |i| ≲ 0.1–0.3 at the traction peak) is compensated in full.

The oracle's true slip is low-pass filtered first (:class:`~slip_ukf_ros.core.lowpass.LowPass`):
the instantaneous truth reacts to the torque within one step and closes a torque → slip loop of
its own.
"""

from __future__ import annotations

import numpy as np

from slip_ukf_ros.core.load_model import load_force
from slip_ukf_ros.core.model import RobotParams, axle_torque


def shaped_slip(slip: np.ndarray, knee: float) -> np.ndarray:
    """Slip (dimensionless, per wheel) to compensate: ``i`` for ``|i| ≤ knee``, ``sign(i)(2·knee − |i|)``
    up to ``2·knee``, 0 beyond. ``knee`` ≥ 1 leaves every slip in (−1, 1) unchanged."""
    i = np.asarray(slip, dtype=float)
    a = np.abs(i)
    out = np.where(a <= knee, i, np.sign(i) * np.maximum(2.0 * knee - a, 0.0))
    return out


def load_feedforward(params: RobotParams, load: np.ndarray) -> np.ndarray:
    """Axle torques (N·m, left and right) that cancel an estimated load (F in N along the heading,
    M in N·m about z; core/load_model.py): ``−r·τ_load``, added to the backstepping torque
    (``controller.load_compensation``; docs/theory.md §3.3)."""
    return -axle_torque(params, load_force(params, np.asarray(load, dtype=float)))
