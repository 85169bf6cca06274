"""Sensor readings synthesised from a plant sample's truth, for the fusion tests.

A stand-in for the plants' own sensors (``plants/sensors*``) where a test needs readings of a
known model: a gyro (true yaw rate + random-walk bias + white noise), wheel encoders (true wheel
speeds + noise), a late localization pose in ``map`` (true pose through a fixed map → odom
transform + noise, every ``loc_period``, arriving ``loc_delay`` after its stamp) and today's pose
sensor (the sample's ``measurement``, true pose plus noise, in ``odom``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from slip_ukf_ros.core.angles import wrap_angle
from slip_ukf_ros.core.readings import SensorReading


@dataclass
class Synth:
    """Which readings to make and their noise. Stds: wheel rad/s, gyro rad/s, pose m and rad."""

    rng: np.random.Generator
    imu: bool = True
    loc: bool = False
    mocap: bool = False
    wheel_std: float = 0.01
    gyro_std: float = 0.005
    gyro_bias0: float = 0.004
    gyro_bias_walk: float = 1e-4  # rad/s/√s
    loc_period: float = 0.2
    loc_delay: float = 0.15
    loc_std: tuple[float, float, float] = (0.02, 0.02, 0.01)
    map_from_odom: tuple[float, float, float] = (2.0, -1.0, 0.3)
    zero_covariance: bool = False
    accel_std: float = 0.0  # m/s²; > 0: the lateral axis reads v θ̇ plus this noise (else 0)
    _bias: float = field(default=np.nan)
    _next_loc: float = 0.0

    def __call__(self, sample) -> list[SensorReading]:
        t_ns = int(round(sample.t * 1e9))
        out = [
            SensorReading(
                "wheel_speeds",
                t_ns,
                t_ns,
                "base_link",
                sample.wheel_speed + self.wheel_std * self.rng.standard_normal(2),
                np.eye(2) * self.wheel_std**2,
            )
        ]
        if self.imu:
            out.append(self._imu(sample, t_ns))
        if self.mocap:
            out.append(
                SensorReading("mocap_pose", t_ns, t_ns, "odom", np.array(sample.measurement[:3]), np.eye(3) * 1e-4)
            )
        if self.loc and sample.t >= self._next_loc - 1e-9:
            self._next_loc += self.loc_period
            out.append(self._loc(sample, t_ns))
        return out

    def _imu(self, sample, t_ns: int) -> SensorReading:
        if np.isnan(self._bias):
            self._bias = self.gyro_bias0
        self._bias += self.gyro_bias_walk * np.sqrt(0.01) * self.rng.standard_normal()
        gz = sample.twist[1] + self._bias + self.gyro_std * self.rng.standard_normal()
        cov = np.zeros((3, 3)) if self.zero_covariance else np.eye(3) * self.gyro_std**2
        ay = 0.0
        if self.accel_std > 0:
            ay = sample.twist[0] * sample.twist[1] + self.accel_std * self.rng.standard_normal()
        accel_cov = np.eye(3) * (self.accel_std**2 if self.accel_std > 0 else 0.01)
        return SensorReading("imu", t_ns, t_ns, "base_link", np.array([0.0, 0.0, gz, 0.0, ay, 9.81]), cov, accel_cov)

    def _loc(self, sample, t_ns: int) -> SensorReading:
        dx, dy, dth = self.map_from_odom
        x, y, th = sample.pose
        c, s = np.cos(dth), np.sin(dth)
        noise = np.asarray(self.loc_std) * self.rng.standard_normal(3)
        pose = np.array([dx + c * x - s * y, dy + s * x + c * y, wrap_angle(th + dth)]) + noise
        cov = np.zeros((6, 6))
        for j, k in enumerate((0, 1, 5)):
            cov[k, k] = self.loc_std[j] ** 2
        return SensorReading("loc_pose", t_ns, t_ns + int(round(self.loc_delay * 1e9)), "map", pose, cov)
