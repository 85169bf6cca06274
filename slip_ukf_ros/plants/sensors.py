"""The sensors of a real base, made from a plant's true state: one :class:`SensorSuite` per run.

Every control step the plant reports a :class:`~slip_ukf_ros.plants.base.PlantSample` (the truth
at t_k); :meth:`SensorSuite.readings` turns it into the :class:`~slip_ukf_ros.core.readings.
SensorReading` s that reach an estimator by t_k, in arrival order:

- ``mocap_pose`` and ``wheel_speeds``: the plant's own measurement (true pose and wheel speeds
  plus ``measurement_noise_std`` noise, drawn by the plant as always): a motion-capture-like pose
  and the encoders' wheel speeds, every step;
- ``encoder_odom`` (``encoder_odom_rate`` > 0): diff_drive_controller's odometry from those
  measured wheel speeds with the nominal r and b (:mod:`.sensors_odometry`);
- ``imu`` (``imu_rate`` > 0): gyro and accelerometer, several per step when the IMU is faster
  than the control loop (:mod:`.sensors_imu`);
- ``loc_pose`` (``localization_rate`` > 0): an AMCL-like pose in ``map``, delivered at the first
  step at or after its arrival (:mod:`.sensors_localization`).

The new sensors draw from random streams of their own, children of the run's seed
(:func:`sensor_stream`), never from the plant's: with them on or off the plant's noise, the
filter's initialisation and every published number of today's experiments stay the same bit for
bit. Models, parameters and defaults: docs/sensors.md.
"""

from __future__ import annotations

import heapq
from collections.abc import Mapping
from typing import Any

import numpy as np

from slip_ukf_ros.core.model import RobotParams
from slip_ukf_ros.core.readings import SensorReading
from slip_ukf_ros.plants.base import PlantSample
from slip_ukf_ros.plants.sensors_imu import ImuModel, ImuSpec
from slip_ukf_ros.plants.sensors_localization import Localization
from slip_ukf_ros.plants.sensors_odometry import ODOM_FRAME, EncoderOdometry

#: SeedSequence child index of each sensor's random stream (0–3: plant, filter, faults, tiago jitter)
STREAM_INDEX: dict[str, int] = {"imu": 10, "localization": 11}


def sensor_stream(seed: int, sensor: str) -> np.random.Generator:
    """The random stream of ``sensor`` (``imu``, ``localization``): child ``STREAM_INDEX[sensor]``
    of the seed's SeedSequence, independent of the plant's, the filter's and the faults' streams."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(STREAM_INDEX[sensor],)))


def to_ns(t: float) -> int:
    """Seconds to integer nanoseconds (rounded, as the messages' stamps)."""
    return int(round(float(t) * 1e9))


def imu_spec(plant: Mapping[str, Any]) -> ImuSpec:
    """The IMU of the ``plant`` section's ``imu_*`` parameters."""
    return ImuSpec(
        rate=float(plant["imu_rate"]),
        gyro_noise_density=float(plant["imu_gyro_noise_density"]),
        accel_noise_density=tuple(float(v) for v in plant["imu_accel_noise_density"]),
        gyro_bias_instability=float(plant["imu_gyro_bias_instability"]),
        accel_bias_instability=float(plant["imu_accel_bias_instability"]),
        bias_correlation_time=float(plant["imu_bias_correlation_time"]),
        gyro_turn_on_bias_std=float(plant["imu_gyro_turn_on_bias_std"]),
        accel_turn_on_bias_std=float(plant["imu_accel_turn_on_bias_std"]),
    )


class SensorSuite:
    """The sensors of one run, fed the plant's samples in order (see the module docstring).

    Args:
        plant: the merged ``plant`` section (``measurement_noise_std`` and the sensor parameters).
        params: the NOMINAL model (r, b: what diff_drive_controller is configured with).
        seed: the run's seed (the sensors' random streams).
    """

    def __init__(self, plant: Mapping[str, Any], params: RobotParams, seed: int) -> None:
        self.noise_var = np.asarray(plant["measurement_noise_std"], dtype=float) ** 2
        pose0 = np.asarray(plant["initial_pose"], dtype=float)
        self.encoder = None
        if plant["encoder_odom_rate"] > 0:
            self.encoder = EncoderOdometry(
                params.r,
                params.b,
                plant["encoder_odom_rate"],
                int(plant["encoder_odom_rolling_window"]),
                plant["encoder_odom_pose_covariance_diagonal"],
                plant["encoder_odom_twist_covariance_diagonal"],
                pose0,
            )
        self.imu = ImuModel(imu_spec(plant), sensor_stream(seed, "imu")) if plant["imu_rate"] > 0 else None
        self.localization = None
        if plant["localization_rate"] > 0:
            self.localization = Localization(
                plant["localization_rate"],
                plant["localization_delay"],
                plant["localization_noise_std"],
                plant["map_to_odom"],
                plant["localization_dropout"],
                plant["localization_jump"],
                sensor_stream(seed, "localization"),
            )
        self.previous: PlantSample | None = None
        self.pending: list[tuple[int, int, int, SensorReading]] = []  # (arrival, stamp, order, reading)
        self._order = 0

    @property
    def enabled(self) -> bool:
        """Any of the new sensors (encoder odometry, IMU, localization) is on."""
        return any(s is not None for s in (self.encoder, self.imu, self.localization))

    def readings(self, sample: PlantSample) -> list[SensorReading]:
        """The readings that arrive by ``sample.t`` and after the previous sample, in arrival order
        (ties: IMU, localization, mocap pose, wheel speeds, encoder odometry). Call once per sample,
        from the reset sample on."""
        t_ns = to_ns(sample.t)
        if self.previous is not None and t_ns <= to_ns(self.previous.t):
            raise ValueError(f"sensor suite: sample at {sample.t!r} s is not after {self.previous.t!r} s")
        out: list[SensorReading] = []
        if self.imu is not None:
            out += [self._imu_reading(s, sample) for s in self.imu.stamps_until(t_ns)]
        if self.localization is not None:
            for stamp in self.localization.stamps_until(t_ns):
                reading = self.localization.read(stamp, self._interpolate(stamp, sample, "pose"))
                if reading is not None:
                    heapq.heappush(self.pending, (reading.arrival_ns, stamp, self._order, reading))
                    self._order += 1
        while self.pending and self.pending[0][0] <= t_ns:
            out.append(heapq.heappop(self.pending)[3])
        out += self._measured(t_ns, sample.measurement)
        if self.encoder is not None:
            out += self.encoder.step(t_ns, sample.measurement[3:5])
        self.previous = sample
        out.sort(key=lambda r: r.arrival_ns)  # stable: the order above among equal arrivals
        return out

    def undelivered(self) -> list[SensorReading]:
        """Readings made but not yet arrived (a localization pose whose delay outlasts the run)."""
        return [item[3] for item in sorted(self.pending)]

    def _measured(self, t_ns: int, y: np.ndarray) -> list[SensorReading]:
        """Today's measurement as two readings: the mocap-like pose and the wheel speeds."""
        var = self.noise_var
        return [
            SensorReading("mocap_pose", t_ns, t_ns, ODOM_FRAME, np.array(y[:3], dtype=float), np.diag(var[:3])),
            SensorReading("wheel_speeds", t_ns, t_ns, "base_link", np.array(y[3:5], dtype=float), np.diag(var[3:5])),
        ]

    def _interpolate(self, stamp_ns: int, sample: PlantSample, name: str) -> np.ndarray:
        """``sample``'s quantity ``name`` (an array attribute) at ``stamp_ns``, linear between the
        previous sample and this one (θ of a pose is continuous, so it interpolates too)."""
        now = np.asarray(_quantity(sample, name), dtype=float)
        prev = self.previous
        if prev is None:
            return now.copy()
        t0, t1 = to_ns(prev.t), to_ns(sample.t)
        w = (stamp_ns - t0) / (t1 - t0)
        return (1.0 - w) * np.asarray(_quantity(prev, name), dtype=float) + w * now

    def _imu_reading(self, stamp_ns: int, sample: PlantSample) -> SensorReading:
        if sample.body_accel is None or sample.gravity_body is None:
            raise ValueError("plant.imu_rate > 0: this plant reports no body acceleration / gravity (PlantSample)")
        rate = self._interpolate(stamp_ns, sample, "body_rate")
        gravity = self._interpolate(stamp_ns, sample, "gravity_body")
        return self.imu.read(stamp_ns, rate, np.asarray(sample.body_accel, dtype=float) - gravity)


def _quantity(sample: PlantSample, name: str) -> np.ndarray:
    """An array quantity of a sample; ``body_rate`` falls back to (0, 0, yaw rate) for a planar plant."""
    value = getattr(sample, name)
    if value is None and name == "body_rate":
        return np.array([0.0, 0.0, float(sample.twist[1])])
    return value


class SensedPlant:
    """A plant whose every sample also goes through a :class:`SensorSuite`: the closed loop steps it
    as the plant itself (:class:`~slip_ukf_ros.plants.base.Plant`); ``last_readings`` are the
    readings of the last sample (in arrival order), ``readings`` all of the run's."""

    def __init__(self, plant: Any, suite: SensorSuite) -> None:
        self.plant, self.suite = plant, suite
        self.dt = plant.dt
        self.readings: list[SensorReading] = []
        self.last_readings: list[SensorReading] = []

    def _sensed(self, sample: PlantSample) -> PlantSample:
        self.last_readings = self.suite.readings(sample)
        self.readings += self.last_readings
        return sample

    def reset(self) -> PlantSample:
        self.readings = []
        return self._sensed(self.plant.reset())

    def step(self, axle_torque: np.ndarray) -> PlantSample:
        return self._sensed(self.plant.step(axle_torque))

    def close(self) -> None:
        self.plant.close()


def ode_samples_from_log(log: Any, plant: Mapping[str, Any], params: RobotParams) -> list[PlantSample]:
    """The ODE plant's samples of an in-process run, rebuilt from its log (``core.loop.RunLog``):
    the logged state, measurement and slip, and the body acceleration the plant computes from the
    step's clamped torque and held slip (:func:`slip_ukf_ros.plants.ode.body_acceleration`)."""
    from slip_ukf_ros.core.model import model_force
    from slip_ukf_ros.plants.ode import GRAVITY, body_acceleration

    limit = float(plant["effort_limit"])
    gravity = np.array([0.0, 0.0, -GRAVITY])
    out = []
    for k in range(len(log.t)):
        if k == 0:
            accel = np.zeros(3)
        else:
            axle = np.clip(log.axle[k - 1], -limit, limit) if limit < np.inf else log.axle[k - 1]
            accel = body_acceleration(params, log.wheel_speed[k], model_force(params, axle), log.slip[k - 1])
        out.append(
            PlantSample(
                t=float(log.t[k]),
                measurement=log.measurement[k],
                pose=log.pose[k],
                wheel_speed=log.wheel_speed[k],
                twist=log.twist[k],
                slip=log.slip[k],
                slip_valid=log.slip_valid[k],
                slip_velocity=log.slip_velocity[k],
                model=params,
                body_accel=accel,
                gravity_body=gravity.copy(),
                body_rate=np.array([0.0, 0.0, float(log.twist[k, 1])]),
            )
        )
    return out


def readings_from_log(log: Any, plant: Mapping[str, Any], params: RobotParams, seed: int) -> list[SensorReading]:
    """Every sensor reading of an in-process ODE run, from its log: what a :class:`SensedPlant`
    around the run's plant would have given (the sensors do not act on the run). For the
    compiled one-call loop, which has no per-step samples; a PyBullet run needs the SensedPlant."""
    if plant["backend"] != "ode":
        raise ValueError("readings_from_log: the ODE plant only (PyBullet runs: wrap the plant in SensedPlant)")
    suite = SensorSuite(plant, params, seed)
    return [r for sample in ode_samples_from_log(log, plant, params) for r in suite.readings(sample)]


def run_readings(
    log: Any, plant: Mapping[str, Any], params: RobotParams, seed: int, stepped: Any = None
) -> list[SensorReading] | None:
    """The sensor readings of an in-process run for its run.mcap (``bag.runlog.write_run_mcap``'s
    ``readings=``): those of ``stepped`` if the loop stepped a :class:`SensedPlant`, else rebuilt
    from an ODE log; None when no sensor is on (or a PyBullet run stepped without a SensedPlant)."""
    if not any(plant[k] > 0 for k in ("encoder_odom_rate", "imu_rate", "localization_rate")):
        return None
    if isinstance(stepped, SensedPlant):
        return stepped.readings
    return readings_from_log(log, plant, params, seed) if plant["backend"] == "ode" else None
