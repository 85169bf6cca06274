"""What the fusion estimator says beyond the state: which slip combinations its inputs observe,
and whether the base is immobilized.

Observability from the covariance. The slip block of P is compared with the covariance the slips
would have with no information at all (their prior, grown by the random walk of Q at every
prediction): along a direction u of the (i_L, i_R) plane, ``ρ_u = uᵀPu / uᵀP_free u`` is 1 for a
combination nothing measures and near 0 for one the inputs pin down. Reported for i_L, i_R,
i_R − i_L and i_L + i_R; a combination is *observed* when ``ρ_u ≤`` :data:`OBSERVED_RATIO`. With a
gyro alone on a straight line the difference is observed and the sum, hence each wheel, is not:
the published variances of î_L, î_R then grow like the prior's.

Immobilization (Ward & Iagnemma, "A dynamic-model-based wheel slip detector for mobile robots on
outdoor terrain", IEEE T-RO 24(4), 2008: the base is immobilized when it does not move although
its wheels turn, decided over a persistence window rather than per sample): a wheel is *stalled*
while its estimated slip is at least ``stall_slip`` with the wheel turning (|ω| ≥ :data:`TURNING`),
the base *immobilized* while both are, or while its estimated speed is below :data:`STILL` m/s
with the wheels' rim speed above :data:`ROLLING` m/s; each flag is raised once its condition has
held for ``window`` s of stamps and dropped as soon as it fails.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from slip_ukf_ros.core.model import RobotParams, body_velocity

OBSERVED_RATIO = 0.25
DIRECTIONS: dict[str, np.ndarray] = {
    "i_L": np.array([1.0, 0.0]),
    "i_R": np.array([0.0, 1.0]),
    "i_R - i_L": np.array([-1.0, 1.0]) / np.sqrt(2.0),
    "i_L + i_R": np.array([1.0, 1.0]) / np.sqrt(2.0),
}
TURNING = 0.5  # rad/s
STILL = 0.02  # m/s
ROLLING = 0.1  # m/s


@dataclass
class SlipObservability:
    """The no-information slip covariance ``P_free`` (prior + Q per prediction) and the ratios."""

    p0: np.ndarray  # (2, 2) prior slip covariance
    q: np.ndarray  # (2, 2) slip process noise per prediction
    predictions: int = 0

    def advance(self, predictions: int) -> None:
        self.predictions += int(predictions)

    def ratios(self, P_slip: np.ndarray) -> dict[str, float]:
        """``ρ_u`` for each of :data:`DIRECTIONS` given the filter's slip block ``P_slip`` (2, 2)."""
        free = self.p0 + self.predictions * self.q
        return {name: float(u @ P_slip @ u / (u @ free @ u)) for name, u in DIRECTIONS.items()}

    def observed(self, P_slip: np.ndarray) -> list[str]:
        """The names of the slip combinations the inputs observe."""
        return [name for name, rho in self.ratios(P_slip).items() if rho <= OBSERVED_RATIO]


@dataclass
class ImmobilizationDetector:
    """Stalled wheels and an immobilized base with a persistence window (see the module docstring)."""

    stall_slip: float = 0.8
    window_s: float = 1.0
    _since: dict[str, int | None] = field(default_factory=lambda: {"left": None, "right": None, "base": None})
    flags: dict[str, bool] = field(default_factory=lambda: {"left": False, "right": False, "base": False})
    raised: int = 0  # how often the base was flagged immobilized

    def update(self, params: RobotParams, stamp_ns: int, x: np.ndarray) -> dict[str, bool]:
        """Feed the estimate ``x`` (the seven slip states) at ``stamp_ns``; return the flags."""
        xi, slip = np.asarray(x[3:5], dtype=float), np.asarray(x[5:7], dtype=float)
        turning = np.abs(xi) >= TURNING
        wheel = (slip >= self.stall_slip) & turning
        v = float(body_velocity(params, xi, slip)[0])
        rim = 0.5 * params.r * float(np.abs(xi).sum())
        now = {
            "left": bool(wheel[0]),
            "right": bool(wheel[1]),
            "base": bool(wheel.all()) or (abs(v) < STILL and rim > ROLLING),
        }
        window_ns = int(round(self.window_s * 1e9))
        for key, on in now.items():
            if not on:
                self._since[key] = None
                self.flags[key] = False
                continue
            if self._since[key] is None:
                self._since[key] = stamp_ns
            was = self.flags[key]
            self.flags[key] = stamp_ns - self._since[key] >= window_ns
            self.raised += key == "base" and self.flags[key] and not was
        return dict(self.flags)
