"""The slip model extended for the sensors of a real base (docs/fusion.md).

State ``x = (x, y, θ, ω_L, ω_R, i_L, i_R[, b_g][, dx, dy, dθ])``:

- the first seven are the slip filter's (SPEC §4): pose of the base centre in ``odom`` (m, m, rad,
  θ continuous), wheel speeds (rad/s), slip ratios (1), moved by the same process model;
- ``b_g`` (rad/s), the gyro's yaw-rate bias, when a gyro is fused: a random walk;
- ``(dx, dy, dθ)`` (m, m, rad), the ``map → odom`` transform, when an absolute pose in ``map`` is
  fused: a random walk (a localization jump is an outlier the NIS gate rejects, not a move).

Measurement components ("rows"), each a function of the state; a reading measures some of them:

==== ============ =========================================================== ==============
row  name         model                                                       reading kind
==== ============ =========================================================== ==============
0–2  x, y, θ      the pose in ``odom``                                        ``mocap_pose``
3–4  ω_L, ω_R     the wheel speeds                                            ``wheel_speeds``
5    gyro_z       ``θ̇ + b_g``, θ̇ = (r/b)[(1−i_R)ω_R − (1−i_L)ω_L]              ``imu``
6–8  map pose     ``T_map_odom · (x, y, θ)``                                  ``loc_pose``
9    accel_y      ``v θ̇``, the centripetal acceleration along base_link's y    ``imu``
==== ============ =========================================================== ==============

Rows 0–4 are today's ``y = (x, y, θ, ω_L, ω_R)``, so a reading of the 7-state filter keeps its row
numbers. The angle rows (2 and 8) are compared wrapped to (−π, π].

Row 9 is the accelerometer's lateral axis on level ground, without lateral slip at the base_link
origin: ``f_y = v̇_y + v θ̇ − g_y = v θ̇`` (m/s²) with ``v``, ``θ̇`` of the slip kinematics. On a
curve it measures the forward speed, hence the slip *sum* that the gyro cannot see; on a slope the
gravity along y (the tilt, not a state here) would enter it, on a straight line it says nothing
(docs/fusion.md "The accelerometer").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slip_ukf_ros.core.angles import wrap_angle
from slip_ukf_ros.core.kalman import process_model
from slip_ukf_ros.core.load_model import LOAD_NAMES, N_LOAD, load_force
from slip_ukf_ros.core.model import RobotParams, body_velocity, wheel_acceleration

BASE_STATES = 7
MOCAP_ROWS: tuple[int, ...] = (0, 1, 2)
WHEEL_ROWS: tuple[int, ...] = (3, 4)
GYRO_ROWS: tuple[int, ...] = (5,)
MAP_ROWS: tuple[int, ...] = (6, 7, 8)
ACCEL_ROWS: tuple[int, ...] = (9,)
N_ROWS = 10
ANGLE_ROWS: tuple[int, ...] = (2, 8)
ROW_NAMES: tuple[str, ...] = (
    "x",
    "y",
    "theta",
    "omega_L",
    "omega_R",
    "gyro_z",
    "map_x",
    "map_y",
    "map_theta",
    "accel_y",
)
BASE_NAMES: tuple[str, ...] = ("x", "y", "theta", "omega_L", "omega_R", "i_L", "i_R")


@dataclass(frozen=True)
class FusionLayout:
    """Which states beyond the seven the filter carries: the gyro bias, the map → odom offset."""

    gyro_bias: bool = False
    map_offset: bool = False
    load: bool = False  # the load (F, M) after the others (core/load_model.py; estimator.model: load)

    @property
    def n(self) -> int:
        """Number of states."""
        return BASE_STATES + int(self.gyro_bias) + 3 * int(self.map_offset) + N_LOAD * int(self.load)

    @property
    def bias(self) -> int | None:
        """Index of ``b_g`` (None: no gyro bias state)."""
        return BASE_STATES if self.gyro_bias else None

    @property
    def offset(self) -> slice | None:
        """Indices of ``(dx, dy, dθ)`` (None: no map offset state)."""
        if not self.map_offset:
            return None
        start = BASE_STATES + int(self.gyro_bias)
        return slice(start, start + 3)

    @property
    def load_states(self) -> slice | None:
        """Indices of the load (F, M) (None: no load states)."""
        return slice(self.n - N_LOAD, self.n) if self.load else None

    @property
    def names(self) -> tuple[str, ...]:
        extra = (("b_g",) if self.gyro_bias else ()) + (("map_dx", "map_dy", "map_dtheta") if self.map_offset else ())
        return BASE_NAMES + extra + (LOAD_NAMES if self.load else ())

    @property
    def angle_states(self) -> tuple[int, ...]:
        """State indices that are angles (θ, dθ)."""
        off = self.offset
        return (2,) if off is None else (2, off.stop - 1)

    def rows_allowed(self) -> tuple[int, ...]:
        """The rows this layout can predict: gyro rows need the bias state, map rows the offset."""
        rows = MOCAP_ROWS + WHEEL_ROWS
        if self.gyro_bias:
            rows += GYRO_ROWS
        if self.map_offset:
            rows += MAP_ROWS
        return rows + ACCEL_ROWS


def process(
    params: RobotParams, X: np.ndarray, tau: np.ndarray, dt: float, slip_in_dynamics: bool, load: slice | None = None
) -> np.ndarray:
    """The process model of the 7-state filter (:func:`~slip_ukf_ros.core.kalman.process_model`)
    on the extended state (the extra states are random walks: unchanged). ``slip_in_dynamics``
    False: the wheels accelerate as at zero slip, ``ξ̇ = r M̄₀⁻¹ τ``, so the torque-to-wheel
    acceleration relation (which a slope, rolling resistance or a payload change as much as slip
    does) says nothing about slip; slip is then seen only through the kinematics (gyro, pose).
    ``load``: the indices of the load states, whose force adds to the motors' (core/load_model.py)."""
    if load is not None:
        tau = tau + load_force(params, X[..., load])
    out = process_model(params, X, tau, dt)
    if not slip_in_dynamics:
        out[..., 3:5] = X[..., 3:5] + dt * wheel_acceleration(params, X[..., 2], np.zeros(2), tau)
    return out


def yaw_rate(params: RobotParams, X: np.ndarray) -> np.ndarray:
    """θ̇ of the slip kinematics (rad/s) for states ``X`` ``(..., n)``."""
    return body_velocity(params, X[..., 3:5], X[..., 5:7])[1]


def gyro_yaw_rate(params: RobotParams, X: np.ndarray, slip_sum: np.ndarray | float) -> np.ndarray:
    """θ̇ as the gyro row predicts it (rad/s): :func:`yaw_rate` written in the slip sum
    ``s = i_L + i_R`` and difference ``d = i_R − i_L``,
    ``θ̇ = (r/b)[(ω_R − ω_L)(1 − s/2) − (d/2)(ω_R + ω_L)]`` (the same number), with ``s`` held at
    ``slip_sum``, the filter's mean, rather than taken from each sigma point.

    Why: at equal wheel speeds the yaw rate depends on the difference alone; its sensitivity to
    the sum, ``−(r/b)(ω_R − ω_L)/2``, is on a straight line nothing but the noise of the wheel-speed
    estimate. A gain along it moves the sum (and the pose correlated with it) by ∝ that noise
    squared at every update, always the same sign: a drift nothing stops where no pose sees the
    sum (measured: +0.016 /s with a 100 Hz gyro, 0.01 rad/s encoder noise). Held at its mean, the
    sum is moved by the gyro only through its correlations; the information given up is the sum's
    weak dependence on the yaw rate on a curve (docs/fusion.md)."""
    w_l, w_r = X[..., 3], X[..., 4]
    d = X[..., 6] - X[..., 5]
    return (params.r / params.b) * ((w_r - w_l) * (1.0 - 0.5 * slip_sum) - 0.5 * d * (w_r + w_l))


def map_pose(X: np.ndarray, offset: slice) -> np.ndarray:
    """The base's pose in ``map`` ``(..., 3)``: ``T_map_odom · (x, y, θ)`` with the offset states."""
    dx, dy, dth = X[..., offset.start], X[..., offset.start + 1], X[..., offset.start + 2]
    c, s = np.cos(dth), np.sin(dth)
    x, y = X[..., 0], X[..., 1]
    return np.stack([dx + c * x - s * y, dy + s * x + c * y, X[..., 2] + dth], axis=-1)


def measure(
    params: RobotParams,
    layout: FusionLayout,
    X: np.ndarray,
    rows: tuple[int, ...],
    slip_sum: np.ndarray | float | None = None,
) -> np.ndarray:
    """h(x): the measurement components ``rows`` (increasing) of states ``X`` ``(..., n)`` → ``(..., m)``.
    ``slip_sum`` (the mean's ``i_L + i_R``, shaped to broadcast against ``X[..., 0]``): the gyro
    row by :func:`gyro_yaw_rate`; None: by :func:`yaw_rate`, each state's own sum."""
    parts: list[np.ndarray] = []
    low = [r for r in rows if r < 5]
    if low:
        parts.append(X[..., low])
    if 5 in rows:
        bias = 0.0 if layout.bias is None else X[..., layout.bias]
        rate = yaw_rate(params, X) if slip_sum is None else gyro_yaw_rate(params, X, slip_sum)
        parts.append((rate + bias)[..., None])
    high = [r - 6 for r in rows if 6 <= r <= 8]
    if high:
        if layout.offset is None:
            raise ValueError("map pose rows measured but the filter has no map → odom offset state")
        parts.append(map_pose(X, layout.offset)[..., high])
    if 9 in rows:
        parts.append(lateral_acceleration(params, X)[..., None])
    return parts[0] if len(parts) == 1 else np.concatenate(parts, axis=-1)


def lateral_acceleration(params: RobotParams, X: np.ndarray) -> np.ndarray:
    """``v θ̇`` (m/s²) of the slip kinematics for states ``X`` ``(..., n)``: row 9."""
    v, omega = body_velocity(params, X[..., 3:5], X[..., 5:7])
    return v * omega


def row_residual(a: np.ndarray, b: np.ndarray, rows: tuple[int, ...]) -> np.ndarray:
    """``a − b`` for measurement vectors of ``rows``, the angle rows wrapped to (−π, π]."""
    d = a - b
    for j, r in enumerate(rows):
        if r in ANGLE_ROWS:
            d[..., j] = wrap_angle(d[..., j])
    return d


def odom_from_map(map_xyt: np.ndarray, odom_xyt: np.ndarray) -> np.ndarray:
    """The ``map → odom`` transform ``(dx, dy, dθ)`` that carries the pose ``odom_xyt`` (in
    ``odom``) to ``map_xyt`` (in ``map``): the offset's value from one localization pose."""
    dth = float(wrap_angle(map_xyt[2] - odom_xyt[2]))
    c, s = np.cos(dth), np.sin(dth)
    return np.array(
        [map_xyt[0] - (c * odom_xyt[0] - s * odom_xyt[1]), map_xyt[1] - (s * odom_xyt[0] + c * odom_xyt[1]), dth]
    )
