"""Start-up ramps and reference trajectories (SPEC §5, report §2.7).

A reference is tabulated once on a fine time grid (1 ms) by integrating the unicycle
``q̇_r = S_a(q_r) η_r`` with the trapezoidal rule, then read by linear interpolation; every
consumer (in-process loop, trajectory node, analysis) builds it from the same parameters and
therefore sees the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

RAMPS = ("none", "bezier2", "bezier3")
SHAPES = ("line", "circle", "figure8", "waypoints")


def bezier(s: np.ndarray, points: tuple[float, ...]) -> np.ndarray:
    """Scalar Bézier curve of order ``len(points) − 1`` at parameter ``s ∈ [0, 1]`` (Bernstein form)."""
    s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
    n = len(points) - 1
    coeff = [1, 2, 1] if n == 2 else [1, 3, 3, 1] if n == 3 else [1] * (n + 1)
    return sum(c * p * (1 - s) ** (n - k) * s**k for k, (c, p) in enumerate(zip(coeff, points, strict=True)))


def ramp_factor(t: np.ndarray, ramp: str, ramp_time: float) -> np.ndarray:
    """Fraction of the cruise speed reached at time ``t`` (s).

    - ``none``: a step at t = 0;
    - ``bezier2``: quadratic Bézier with control points (0, 0, 1): zero slope at the start;
    - ``bezier3``: cubic Bézier with control points (0, 0, 1, 1): zero slope at both ends.
    """
    t = np.asarray(t, dtype=float)
    if ramp == "none":
        return np.where(t >= 0.0, 1.0, 0.0)
    s = t / ramp_time
    if ramp == "bezier2":
        return bezier(s, (0.0, 0.0, 1.0))
    if ramp == "bezier3":
        return bezier(s, (0.0, 0.0, 1.0, 1.0))
    raise ValueError(f"unknown ramp {ramp!r}, expected one of {', '.join(RAMPS)}")


@dataclass
class Reference:
    """Tabulated reference: times (s), pose ``q_r = (x, y, θ)`` (θ continuous), ``v_r``, ``ω_r``."""

    t: np.ndarray
    pose: np.ndarray
    v: np.ndarray
    omega: np.ndarray

    def at(self, t: float) -> tuple[np.ndarray, float, float]:
        """``(q_r, v_r, ω_r)`` at time ``t`` (held at the ends of the table)."""
        h = self.t[1] - self.t[0]
        u = min(max((t - self.t[0]) / h, 0.0), len(self.t) - 1.0)
        k = min(int(u), len(self.t) - 2)
        f = u - k
        pose = (1 - f) * self.pose[k] + f * self.pose[k + 1]
        return (
            pose,
            float((1 - f) * self.v[k] + f * self.v[k + 1]),
            float((1 - f) * self.omega[k] + f * self.omega[k + 1]),
        )

    def sample(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised :meth:`at`: poses ``(N, 3)``, ``v_r`` and ``ω_r`` ``(N,)``."""
        pose = np.stack([np.interp(times, self.t, self.pose[:, k]) for k in range(3)], axis=-1)
        return pose, np.interp(times, self.t, self.v), np.interp(times, self.t, self.omega)


def integrate_unicycle(t: np.ndarray, v: np.ndarray, omega: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """Poses ``(N, 3)`` from ``q0`` under ``q̇ = S_a(q) η`` by the trapezoidal rule on grid ``t``."""
    h = np.diff(t)
    theta = q0[2] + np.concatenate([[0.0], np.cumsum(0.5 * h * (omega[1:] + omega[:-1]))])
    vx, vy = v * np.cos(theta), v * np.sin(theta)
    x = q0[0] + np.concatenate([[0.0], np.cumsum(0.5 * h * (vx[1:] + vx[:-1]))])
    y = q0[1] + np.concatenate([[0.0], np.cumsum(0.5 * h * (vy[1:] + vy[:-1]))])
    return np.stack([x, y, theta], axis=-1)


def _figure8_speeds(t: np.ndarray, v: float, period: float, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lemniscate of Gerono ``(A sin φ, (A/2) sin 2φ)`` traversed with peak speed ``|v|``.

    ``φ̇ = (2π/period)·ramp(t)``; ``v_r = |dr/dφ| φ̇`` and ``ω_r = κ(φ) v_r``.
    """
    rate = 2 * np.pi / period
    amp = abs(v) / (rate * np.sqrt(2.0))
    phi = np.concatenate([[0.0], np.cumsum(0.5 * np.diff(t) * rate * (f[1:] + f[:-1]))])
    dx, dy = amp * np.cos(phi), amp * np.cos(2 * phi)
    ddx, ddy = -amp * np.sin(phi), -2 * amp * np.sin(2 * phi)
    speed = np.hypot(dx, dy)
    kappa = (dx * ddy - dy * ddx) / speed**3
    v_r = np.sign(v) * speed * rate * f
    return v_r, kappa * np.abs(v_r)


def _waypoint_path(points: np.ndarray, samples_per_segment: int = 200) -> np.ndarray:
    """Polyline through ``points`` with every inner corner replaced by a quadratic Bézier
    (control point at the corner, end points at the adjacent segment midpoints)."""
    pieces = [points[:1]]
    mids = 0.5 * (points[1:] + points[:-1])
    s = np.linspace(0.0, 1.0, samples_per_segment)[:, None]
    for k in range(1, len(points) - 1):
        a, c, b = mids[k - 1], points[k], mids[k]
        pieces.append(np.linspace(pieces[-1][-1], a, samples_per_segment)[1:])
        pieces.append(((1 - s) ** 2 * a + 2 * (1 - s) * s * c + s**2 * b)[1:])
    pieces.append(np.linspace(pieces[-1][-1], points[-1], samples_per_segment)[1:])
    return np.concatenate(pieces)


def _waypoint_reference(t: np.ndarray, v: float, f: np.ndarray, waypoints: np.ndarray, q0: np.ndarray) -> Reference:
    path = _waypoint_path(waypoints - waypoints[0] + q0[:2])
    seg = np.hypot(*np.diff(path, axis=0).T)
    keep = np.concatenate([[True], seg > 1e-12])
    path, arclen = path[keep], np.concatenate([[0.0], np.cumsum(seg[seg > 1e-12])])
    heading = np.unwrap(np.arctan2(*np.gradient(path, axis=0)[:, ::-1].T))
    s = np.minimum(np.concatenate([[0.0], np.cumsum(0.5 * np.diff(t) * abs(v) * (f[1:] + f[:-1]))]), arclen[-1])
    v_r = np.where(s < arclen[-1], abs(v) * f, 0.0)
    kappa = np.gradient(heading, arclen)
    pose = np.stack(
        [np.interp(s, arclen, path[:, 0]), np.interp(s, arclen, path[:, 1]), np.interp(s, arclen, heading)], -1
    )
    return Reference(t, pose, v_r, np.interp(s, arclen, kappa) * v_r)


def make_reference(
    shape: str,
    v: float,
    omega: float,
    duration: float,
    initial_pose: np.ndarray,
    ramp: str = "none",
    ramp_time: float = 5.0,
    period: float = 60.0,
    waypoints: np.ndarray | None = None,
    resolution: float = 1e-3,
) -> Reference:
    """Reference trajectory of the given ``shape`` from ``initial_pose`` (m, m, rad) over ``duration`` s.

    ``waypoints`` (``(K, 2)``, m) are shifted so that the first one is at the initial position;
    the waypoint path starts along its first segment and stops at the last waypoint.
    """
    q0 = np.asarray(initial_pose, dtype=float)
    t = np.arange(0.0, duration + 2 * resolution, resolution)
    f = ramp_factor(t, ramp, ramp_time)
    if shape == "line":
        v_r, w_r = v * f, np.zeros_like(t)
    elif shape == "circle":
        v_r, w_r = v * f, omega * f
    elif shape == "figure8":
        v_r, w_r = _figure8_speeds(t, v, period, f)  # starts along initial θ: shape is relative
    elif shape == "waypoints":
        pts = np.asarray(waypoints, dtype=float).reshape(-1, 2)
        return _waypoint_reference(t, v, f, pts, q0)
    else:
        raise ValueError(f"unknown shape {shape!r}, expected one of {', '.join(SHAPES)}")
    return Reference(t, integrate_unicycle(t, v_r, w_r, q0), v_r, w_r)
