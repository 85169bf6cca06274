"""A first-order low-pass filter of a vector signal (discrete, backward Euler), from zero."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class LowPass:
    """``s_k = s_{k−1} + dt/(τ + dt)·(u_k − s_{k−1})``, ``s = 0`` before the first sample; time
    constant ``tau`` and step ``dt`` in s (``tau`` ≤ 0: no filtering, the input passes). The
    controller step filters with it the true slip fed to the oracle (``controller.oracle_filter_tau``)
    and the load estimate fed forward (``controller.load_filter_tau``)."""

    tau: float
    dt: float
    state: np.ndarray | None = field(default=None)

    def __call__(self, u: np.ndarray) -> np.ndarray:
        s = np.asarray(u, dtype=float)
        if self.tau <= 0.0:
            return s
        if self.state is None:
            self.state = np.zeros_like(s)
        self.state = self.state + self.dt / (self.tau + self.dt) * (s - self.state)
        return self.state
