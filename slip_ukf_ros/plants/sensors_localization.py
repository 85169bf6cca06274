"""A localization pose in ``map`` as AMCL publishes ``amcl_pose`` (PoseWithCovarianceStamped).

At stamps t_j = j/rate (integer nanoseconds) it reports the true base pose expressed in ``map``,
``T_map←odom ∘ (x, y, θ)`` with the fixed ``map_to_odom`` offset (x_o, y_o, θ_o), plus Gaussian
noise of standard deviations (σ_x, σ_y, σ_θ); the reading arrives ``delay`` seconds after its
stamp (``arrival_ns = stamp_ns + delay``), as a scan matcher's pose comes out well after the scan
it was computed from. Options: a fraction of the readings dropped (each independently), and one
jump: from ``t_start`` for ``duration`` seconds (≤ 0: to the end) the pose is off by (dx, dy, dθ)
in ``map`` (a wrong convergence, then the recovery). The covariance is diag(σ_x², σ_y², σ_θ²) on
x, y, yaw of the 6×6 (z, roll, pitch: the package's unobserved variance); it does not know about the
jump, as AMCL does not.

Each stamp draws 1 uniform (dropout) and 3 normals (noise) from the localization's own random
stream, dropped or not, so the dropout fraction does not change the noise of the others.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from slip_ukf_ros.core.angles import wrap
from slip_ukf_ros.core.readings import SensorReading
from slip_ukf_ros.plants.sensors_clock import Schedule

MAP_FRAME = "map"
UNOBSERVED_VARIANCE = 1e6  # z, roll, pitch of a planar pose (msgs.UNOBSERVED_VARIANCE)


def compose(a: Sequence[float], b: Sequence[float]) -> np.ndarray:
    """The planar pose ``a ∘ b`` (m, m, rad): ``b`` given in the frame ``a`` places."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2]])


def pose_cov6(std3: Sequence[float]) -> np.ndarray:
    """6×6 pose covariance with σ² of x, y, yaw at (0, 0), (1, 1), (5, 5), the rest unobserved."""
    cov = np.diag([UNOBSERVED_VARIANCE] * 6)
    for i, s in zip((0, 1, 5), std3, strict=True):
        cov[i, i] = float(s) ** 2
    return cov


class Localization:
    """The AMCL-like pose source (see the module docstring)."""

    def __init__(
        self,
        rate: float,
        delay: float,
        noise_std: Sequence[float],
        map_to_odom: Sequence[float],
        dropout: float,
        jump: Sequence[float],
        rng: np.random.Generator,
    ) -> None:
        self.schedule = Schedule(rate, "localization")
        self.delay_ns = int(round(1e9 * delay))
        self.noise_std = np.asarray(noise_std, dtype=float)
        self.map_to_odom = np.asarray(map_to_odom, dtype=float)
        self.dropout = float(dropout)
        self.jump = tuple(float(v) for v in jump)
        self.rng = rng
        self.cov = pose_cov6(self.noise_std)
        self.dropped = 0

    def jump_at(self, stamp_ns: int) -> np.ndarray | None:
        """The jump's (dx, dy, dθ) in force at ``stamp_ns``, or None."""
        if not self.jump:
            return None
        t0, duration = self.jump[0], self.jump[1]
        t = stamp_ns * 1e-9
        if t >= t0 and (duration <= 0 or t < t0 + duration):
            return np.asarray(self.jump[2:5])
        return None

    def read(self, stamp_ns: int, pose_odom: np.ndarray) -> SensorReading | None:
        """The reading of the true pose ``pose_odom`` (x, y, θ in odom) at ``stamp_ns``; None if dropped."""
        u = self.rng.random()
        z = self.rng.standard_normal(3)
        if u < self.dropout:
            self.dropped += 1
            return None
        pose = compose(self.map_to_odom, pose_odom)
        offset = self.jump_at(stamp_ns)
        if offset is not None:
            pose = pose + offset
        pose = pose + self.noise_std * z
        pose[2] = wrap(float(pose[2]))
        return SensorReading("loc_pose", stamp_ns, stamp_ns + self.delay_ns, MAP_FRAME, pose, self.cov.copy())

    def stamps_until(self, t_ns: int) -> list[int]:
        """The stamps not yet read up to and including ``t_ns``."""
        return self.schedule.due(t_ns)
