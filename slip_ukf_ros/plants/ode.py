"""The report's "ODE" plant (SPEC §6, report §3.1): RK4 on the slip dynamics with prescribed slip.

State ``(x, y, θ, ω_L, ω_R)``; the true slip ``i(t)`` comes from piecewise-linear profiles and is
held constant over each control step (evaluated at its start, as the report's ``f(M, τ, x, i_L,
i_R)`` takes it as an input). Torques are applied noise-free; measurements are the state plus
Gaussian noise of the given standard deviations, θ wrapped to (−π, π] as a real sensor reports it.

The body's acceleration (``PlantSample.body_accel``, base_link, for the IMU) is the dynamics' own
over the step just taken: with the torque and the slip held, ``ξ̇ = M̄⁻¹B̄τ`` is constant over the
step (RK4 integrates it exactly), so ``a_x = (r/2)[(1−i_L)ω̇_L + (1−i_R)ω̇_R]`` is the step's forward
acceleration; ``a_y = v·ω`` (centripetal, at the step's end), ``a_z = 0``. No incline: gravity in
base_link is (0, 0, −g). The sample at t = 0 (at rest, no torque yet) has zero acceleration.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from slip_ukf_ros.base.settings import section_settings
from slip_ukf_ros.core import jit
from slip_ukf_ros.core.angles import wrap_angle
from slip_ukf_ros.core.model import (
    RobotParams,
    body_velocity,
    model_force,
    state_derivative,
    wheel_acceleration,
)
from slip_ukf_ros.core.model import inertia_matrices as _inertia_matrices
from slip_ukf_ros.core.model import velocity_map as _velocity_map
from slip_ukf_ros.core.profiles import PiecewiseLinear
from slip_ukf_ros.plants.base import PlantSample
from slip_ukf_ros.plants.terrain import GRAVITY


def body_acceleration(params: RobotParams, xi: np.ndarray, tau: np.ndarray, slip: np.ndarray) -> np.ndarray:
    """Acceleration (m/s², base_link) of the base at wheel speeds ``xi`` under the step's force ``tau``
    (N) and slip ``slip``: ``(v̇, v·ω, 0)``, v̇ the forward row of ``[(1 − i)ξ̇] Tᵀ`` (the map of
    :func:`~slip_ukf_ros.core.model.body_velocity`), see the module docstring."""
    keep = 1.0 - slip
    v, w = ((keep * xi) @ _velocity_map(params)).tolist()
    v_dot = float((keep * wheel_acceleration(params, 0.0, slip, tau)) @ _velocity_map(params)[:, 0])
    return np.array([v_dot, v * w, 0.0])


def rk4_step(params: RobotParams, state: np.ndarray, tau: np.ndarray, slip: np.ndarray, dt: float) -> np.ndarray:
    """One classical Runge–Kutta step of ``state_derivative`` over ``dt`` with constant ``tau``, ``slip``."""
    s1 = state_derivative(params, state, tau, slip)
    s2 = state_derivative(params, state + 0.5 * dt * s1, tau, slip)
    s3 = state_derivative(params, state + 0.5 * dt * s2, tau, slip)
    s4 = state_derivative(params, state + dt * s3, tau, slip)
    return state + dt / 6.0 * (s1 + 2 * s2 + 2 * s3 + s4)


class OdePlant:
    """RK4 plant with prescribed slip; stepped with axle torques (N·m), see :class:`Plant`."""

    def __init__(
        self,
        params: RobotParams,
        dt: float,
        slip_left: PiecewiseLinear,
        slip_right: PiecewiseLinear,
        noise_std: np.ndarray,
        rng: np.random.Generator,
        initial_pose: np.ndarray,
        effort_limit: float = np.inf,
    ) -> None:
        self.params, self.dt = params, dt
        self.slip_left, self.slip_right = slip_left, slip_right
        self.noise_std = np.asarray(noise_std, dtype=float)
        self.rng = rng
        self.initial_pose = np.asarray(initial_pose, dtype=float)
        self.effort_limit = effort_limit
        #: step with the compiled RK4 (core/jit/plant.py); False: the numpy rk4_step reference
        self.compiled = jit.enabled()
        self._model: tuple[RobotParams, np.ndarray] | None = None
        self.reset()

    @classmethod
    def from_config(cls, plant: dict[str, Any], params: RobotParams, rng: np.random.Generator) -> OdePlant:
        """Build from the merged ``plant`` section of a :class:`~slip_ukf_ros.base.config.Config`."""
        p = section_settings("plant", plant)
        slip = p.ode  # the prescribed slip profiles
        return cls(
            params,
            section_settings("shared", plant).dt,
            PiecewiseLinear(slip.slip_left_times, slip.slip_left_values),
            PiecewiseLinear(slip.slip_right_times, slip.slip_right_values),
            np.asarray(p.measurement_noise_std),
            rng,
            np.asarray(p.initial_pose),
            p.effort_limit,
        )

    def slip(self, t: float) -> np.ndarray:
        """True slip ``(i_L, i_R)`` at time ``t`` (the last time asked is remembered)."""
        cached = self.__dict__.get("_slip_at")
        if cached is not None and cached[0] == t:
            return cached[1].copy()
        value = np.array([self.slip_left.value(t), self.slip_right.value(t)])
        self._slip_at = (t, value)
        return value.copy()

    def reset(self) -> PlantSample:
        self.t = 0.0
        self.k = 0
        self.state = np.concatenate([self.initial_pose, np.zeros(2)])
        self.accel = np.zeros(3)
        return self.sense()

    def step(self, axle_torque: np.ndarray) -> PlantSample:
        axle = np.asarray(axle_torque, dtype=float)
        if self.effort_limit < np.inf:  # (clipping to ±inf changes nothing, NaN included)
            axle = np.clip(axle, -self.effort_limit, self.effort_limit)
        tau, slip = model_force(self.params, axle), self.slip(self.t)
        if self.compiled:
            from slip_ukf_ros.core.jit.plant import rk4

            if self._model is None or self._model[0] is not self.params:
                p = self.params
                self._model = (p, np.concatenate([[p.r, p.b], _inertia_matrices(p)[1].reshape(4)]))
            self.state = rk4(
                self.state, float(tau[0]), float(tau[1]), float(slip[0]), float(slip[1]), float(self.dt), self._model[1]
            )
        else:
            self.state = rk4_step(self.params, self.state, tau, slip, self.dt)
        self.accel = body_acceleration(self.params, self.state[3:5], tau, slip)
        self.k += 1
        self.t = self.k * self.dt
        if not np.all(np.isfinite(self.state)):
            raise FloatingPointError(f"ODE plant state became non-finite at t = {self.t:.3f} s")
        return self.sense()

    def sense(self) -> PlantSample:
        """The sample of the state at ``t``: truth, and the measurement with its noise drawn now."""
        slip = self.slip(self.t)
        xi = self.state[3:5]
        y = self.state + self.noise_std * self.rng.standard_normal(5)
        y[2] = wrap_angle(y[2])
        v, w = body_velocity(self.params, xi, slip)
        r_omega = self.params.r * xi
        return PlantSample(
            t=self.t,
            measurement=y,
            pose=self.state[:3].copy(),
            wheel_speed=xi.copy(),
            twist=np.array([float(v), float(w)]),
            slip=slip,
            slip_valid=np.ones(2, dtype=bool),
            slip_velocity=-slip * r_omega,
            model=self.params,
            body_accel=self.accel.copy(),
            gravity_body=np.array([0.0, 0.0, -GRAVITY]),
            body_rate=np.array([0.0, 0.0, float(w)]),
        )

    def close(self) -> None:
        """Nothing to release."""
