"""A MEMS IMU on the base (``sensor_msgs/Imu`` without orientation): gyro and accelerometer.

Mounted at the ``base_link`` origin with its axes along base_link's. At each stamp t_j = j/rate
(integer nanoseconds) it reads, per axis,

- gyro: ``ω_true + b_g + n_g`` (rad/s), ω_true the body angular velocity in base_link;
- accelerometer: the specific force ``a_true − g_body + b_a + n_a`` (m/s²), so a robot at rest on
  flat ground reads +9.81 on z (REP-145) and on a slope the gravity's component along x shows;

with white noise ``n ~ N(0, N_d²·rate)`` from the datasheet noise density N_d (units/√Hz: the
Allan deviation of the white part is N_d/√τ, IEEE Std 952's angle/velocity random walk) and a bias
``b`` = turn-on bias (drawn once, N(0, σ_0²)) + a first-order Gauss–Markov process of stationary
standard deviation B (the datasheet's bias instability) and correlation time T_c, sampled exactly:
``b_{j+1} = φ b_j + B√(1 − φ²) w``, ``φ = exp(−Δt/T_c)``. Over times well below T_c that process
is a bias random walk of density B·√(2/T_c); its Allan variance is
``B² T_c²/τ² (4e^{−τ/T_c} − e^{−2τ/T_c} + 2τ/T_c − 3)``.

The plant reports its state once per control step. A reading between two steps takes the body
angular velocity and gravity interpolated linearly between them and the acceleration of the step
that ends at the later one (``PlantSample.body_accel`` is the step's acceleration). The message's
covariances are the white-noise variances (the bias is for an estimator to track), its
``orientation_covariance[0] = −1``: no orientation (REP-145).

Each reading draws 12 normals from the IMU's own random stream (3 gyro noise, 3 accelerometer
noise, 3 + 3 bias increments), whatever the parameters, so one seed fixes the sequence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slip_ukf_ros.core.readings import SensorReading
from slip_ukf_ros.plants.sensors_clock import Schedule

DEG = math.pi / 180.0
G0 = 9.80665  # m/s² per g (datasheets' µg)
IMU_FRAME = "base_link"


@dataclass(frozen=True)
class ImuSpec:
    """An IMU in datasheet units (the defaults, a Bosch BMI088, are in the schema: docs/sensors.md).

    Attributes:
        rate: output data rate, Hz.
        gyro_noise_density: °/s/√Hz, all three axes.
        accel_noise_density: µg/√Hz per axis (x, y, z).
        gyro_bias_instability: °/h (stationary σ of the bias process).
        accel_bias_instability: µg.
        bias_correlation_time: s (T_c of both bias processes).
        gyro_turn_on_bias_std: °/s (σ of the constant offset drawn at start).
        accel_turn_on_bias_std: mg.
    """

    rate: float
    gyro_noise_density: float
    accel_noise_density: tuple[float, float, float]
    gyro_bias_instability: float
    accel_bias_instability: float
    bias_correlation_time: float
    gyro_turn_on_bias_std: float
    accel_turn_on_bias_std: float

    def si(self) -> dict[str, np.ndarray]:
        """The spec in SI: white-noise densities (rad/s/√Hz, m/s²/√Hz), bias σ (rad/s, m/s²)."""
        return {
            "gyro_density": np.full(3, self.gyro_noise_density * DEG),
            "accel_density": np.asarray(self.accel_noise_density, dtype=float) * 1e-6 * G0,
            "gyro_bias": np.full(3, self.gyro_bias_instability * DEG / 3600.0),
            "accel_bias": np.full(3, self.accel_bias_instability * 1e-6 * G0),
            "gyro_turn_on": np.full(3, self.gyro_turn_on_bias_std * DEG),
            "accel_turn_on": np.full(3, self.accel_turn_on_bias_std * 1e-3 * G0),
        }


class ImuModel:
    """The IMU's noise and bias state (see the module docstring); :meth:`read` makes one reading."""

    def __init__(self, spec: ImuSpec, rng: np.random.Generator) -> None:
        self.spec, self.rng = spec, rng
        self.schedule = Schedule(spec.rate, "imu")
        self.period_ns = self.schedule.period_ns
        dt = self.period_ns * 1e-9
        si = spec.si()
        self.white_std = np.concatenate([si["gyro_density"], si["accel_density"]]) / math.sqrt(dt)
        self.bias_std = np.concatenate([si["gyro_bias"], si["accel_bias"]])
        self.phi = math.exp(-dt / spec.bias_correlation_time)
        self.bias_step = self.bias_std * math.sqrt(max(0.0, 1.0 - self.phi * self.phi))
        turn_on = np.concatenate([si["gyro_turn_on"], si["accel_turn_on"]])
        self.offset = turn_on * rng.standard_normal(6)
        self.bias = self.bias_std * rng.standard_normal(6)  # the process starts stationary
        self.gyro_cov = np.diag(self.white_std[:3] ** 2)
        self.accel_cov = np.diag(self.white_std[3:] ** 2)

    def read(self, stamp_ns: int, body_rate: np.ndarray, specific_force: np.ndarray) -> SensorReading:
        """The reading at ``stamp_ns`` of the true angular velocity (rad/s) and specific force
        (m/s², a − g), base_link; advances the bias to the next stamp."""
        z = self.rng.standard_normal(12)
        truth = np.concatenate([np.asarray(body_rate, dtype=float), np.asarray(specific_force, dtype=float)])
        values = truth + self.offset + self.bias + self.white_std * z[:6]
        self.bias = self.phi * self.bias + self.bias_step * z[6:]
        return SensorReading("imu", stamp_ns, stamp_ns, IMU_FRAME, values, self.gyro_cov.copy(), self.accel_cov.copy())

    def stamps_until(self, t_ns: int) -> list[int]:
        """The IMU's stamps not yet read up to and including ``t_ns``."""
        return self.schedule.due(t_ns)
