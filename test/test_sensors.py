"""The base's sensors (plants/sensors*.py) on the real plants: encoder odometry, IMU, localization.

- encoder odometry equals an independent integration of the measured wheel speeds with the
  nominal r and b (diff_drive_controller's velocity path), and is blind to slip: on a slipping ODE
  run its pose leaves the truth;
- the IMU's white noise and bias follow the datasheet parameters (Allan deviation, seeded, loose
  bounds), its covariances are the white-noise variances;
- the accelerometer shows the incline on the PyBullet plant (both contact models), and the body
  acceleration there is the base's velocity change;
- the localization pose is in ``map`` with the configured offset, noise, delay, dropouts and jump;
- with the new sensors on, the plant's own noise stream is unchanged (separate random streams).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.compose.factory import make_plant, random_streams, robot_params
from slip_ukf_ros.core.readings import SensorReading
from slip_ukf_ros.plants.sensors import SensorSuite, sensor_stream
from slip_ukf_ros.plants.sensors_imu import G0, ImuModel, ImuSpec

DEG = math.pi / 180.0


def ode_run(overrides: list[str], steps: int, torque=(0.3, 0.36)):
    """An ODE plant driven open loop with constant axle torques (N·m), its samples fed to the suite:
    (samples, readings of every step, config)."""
    config = load_config(None, overrides)
    params = robot_params(config.shared)
    plant_rng, _ = random_streams(config.shared["seed"])
    plant = make_plant(config, params, plant_rng)
    suite = SensorSuite(config.node("plant"), params, config.shared["seed"])
    sample = plant.reset()
    samples, readings = [], []
    for k in range(steps + 1):
        samples.append(sample)
        readings.append(suite.readings(sample))
        if k < steps:
            sample = plant.step(np.asarray(torque, dtype=float))
    return samples, readings, config


def of_kind(readings: list[list[SensorReading]], kind: str) -> list[SensorReading]:
    return [r for step in readings for r in step if r.kind == kind]


def wheel_integral(omega: np.ndarray, t: np.ndarray, r: float, b: float, pose0: np.ndarray) -> np.ndarray:
    """(N, 3) poses: the measured wheel speeds integrated step by step as exact arcs (complex
    numbers), written independently of plants/sensors_odometry.py."""
    z, theta = complex(pose0[0], pose0[1]), float(pose0[2])
    out = [(z.real, z.imag, theta)]
    for k in range(1, len(t)):
        dt = t[k] - t[k - 1]
        d = 0.5 * r * dt * (omega[k, 0] + omega[k, 1])
        turn = r * dt * (omega[k, 1] - omega[k, 0]) / b
        if abs(turn) < 1e-6:
            z += d * np.exp(1j * (theta + 0.5 * turn))
        else:
            z += (d / turn) * -1j * (np.exp(1j * (theta + turn)) - np.exp(1j * theta))
        theta += turn
        out.append((z.real, z.imag, theta))
    return np.array(out)


@pytest.mark.parametrize("slip_right", [0.0, 0.2])
def test_encoder_odometry_is_the_wheel_integral_and_blind_to_slip(slip_right):
    steps = 1000  # 10 s
    samples, readings, config = ode_run(
        ["plant.encoder_odom_rate=50", f"plant.slip_right.values=[{slip_right}]", "duration=10"], steps
    )
    params = robot_params(config.shared)
    t = np.array([s.t for s in samples])
    measured = np.array([s.measurement[3:5] for s in samples])
    truth = np.array([s.pose for s in samples])
    integral = wheel_integral(measured, t, params.r, params.b, np.asarray(config.node("plant")["initial_pose"]))
    odom = of_kind(readings, "encoder_odom")
    assert len(odom) == 501  # 50 Hz over 10 s, t = 0 included
    rows = np.array([round(r.stamp_ns * 1e-7) for r in odom])  # step index of each reading
    values = np.array([r.values for r in odom])
    np.testing.assert_allclose(values[:, :3], integral[rows], atol=1e-9)
    # the twist: rolling mean of the last 10 updates' linear/angular speeds
    v = 0.5 * params.r * measured.sum(axis=1)
    w = params.r * (measured[:, 1] - measured[:, 0]) / params.b
    k = int(rows[-1])
    np.testing.assert_allclose(values[-1, 3:], [v[k - 9 : k + 1].mean(), w[k - 9 : k + 1].mean()], atol=1e-12)
    pose_cov = config.node("plant")["encoder_odom_pose_covariance_diagonal"]
    np.testing.assert_array_equal(np.diag(odom[0].covariance), pose_cov)
    drift = np.hypot(*(values[-1, :2] - truth[rows[-1], :2]))
    if slip_right:
        assert drift > 0.5, f"encoder odometry followed the slipping robot ({drift:.3f} m off)"
    else:
        # no slip: only the velocity path's rectangle rule (ω_k over [t_k−1, t_k]) and the noise
        assert drift < 0.02, f"no slip: encoder odometry {drift:.3f} m off the truth"


def allan_deviation(x: np.ndarray, dt: float, tau: float) -> float:
    """Overlapping Allan deviation of samples ``x`` (period ``dt``) at averaging time ``tau``."""
    m = int(round(tau / dt))
    c = np.concatenate([[0.0], np.cumsum(x)])
    means = (c[m:] - c[:-m]) / m
    d = means[m:] - means[:-m]
    return float(np.sqrt(0.5 * np.mean(d * d)))


def gauss_markov_avar(sigma: float, tc: float, tau: float) -> float:
    """Allan variance of a first-order Gauss-Markov process (stationary σ, correlation time tc)."""
    x = tau / tc
    return sigma**2 * tc**2 / tau**2 * (4 * math.exp(-x) - math.exp(-2 * x) + 2 * x - 3)


def imu_at_rest(spec: ImuSpec, n: int, seed: int = 7) -> np.ndarray:
    model = ImuModel(spec, np.random.default_rng(seed))
    zero = np.zeros(3)
    return np.array([model.read(j * model.period_ns, zero, zero).values for j in range(n)]), model


def test_imu_white_noise_follows_the_datasheet_density():
    """BMI088 defaults (no bias): Allan deviation N/√τ at τ = 0.1 s and 1 s within 10 %."""
    spec = ImuSpec(100.0, 0.014, (160.0, 160.0, 190.0), 0.0, 0.0, 100.0, 0.0, 0.0)
    x, model = imu_at_rest(spec, 60_000)
    density = np.array([0.014 * DEG] * 3 + [160e-6 * G0, 160e-6 * G0, 190e-6 * G0])
    for tau in (0.1, 1.0):
        measured = np.array([allan_deviation(x[:, i], 0.01, tau) for i in range(6)])
        np.testing.assert_allclose(measured, density / math.sqrt(tau), rtol=0.10)
    reading = model.read(0, np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(np.diag(reading.covariance), (density[:3] * 10.0) ** 2)  # N²·rate
    np.testing.assert_allclose(np.diag(reading.extra), (density[3:] * 10.0) ** 2)


def test_imu_bias_instability_and_random_walk():
    """A large bias (200 °/h gyro, 2000 µg accel, T_c = 20 s) over 2 h at 20 Hz: the Allan deviation
    at 5, 20 and 60 s is white + Gauss-Markov's within 35 %; a turn-on offset shows as the mean."""
    spec = ImuSpec(20.0, 0.014, (160.0, 160.0, 190.0), 200.0, 2000.0, 20.0, 0.5, 0.0)
    x, model = imu_at_rest(spec, 144_000)
    white = np.array([0.014 * DEG] * 3 + [160e-6 * G0, 160e-6 * G0, 190e-6 * G0])
    bias = np.array([200 * DEG / 3600] * 3 + [2000e-6 * G0] * 3)
    for tau in (5.0, 20.0, 60.0):
        expected = np.sqrt(white**2 / tau + np.array([gauss_markov_avar(b, 20.0, tau) for b in bias]))
        measured = np.array([allan_deviation(x[:, i], 0.05, tau) for i in range(6)])
        np.testing.assert_allclose(measured, expected, rtol=0.35)
    np.testing.assert_allclose(x[:, :3].mean(axis=0), model.offset[:3], atol=4 * 200 * DEG / 3600)
    assert np.all(np.abs(model.offset[:3]) > 0) and np.all(model.offset[3:] == 0)


def test_imu_on_the_ode_plant_reads_gravity_and_the_yaw_rate():
    """At 200 Hz on a 100 Hz ODE run: two readings a step; at rest f_z = +g; driving, the gyro z
    follows the yaw rate and the accelerometer x the forward acceleration (noise averaged out)."""
    samples, readings, _ = ode_run(["plant.imu_rate=200", "duration=5"], 500)
    imu = of_kind(readings, "imu")
    assert len(imu) == 1001 and all(len([r for r in step if r.kind == "imu"]) == 2 for step in readings[1:])
    values = np.array([r.values for r in imu])
    assert abs(values[0, 5] - 9.81) < 0.05 and np.all(imu[0].covariance.diagonal() > 0)
    t = np.array([r.stamp_ns * 1e-9 for r in imu])
    yaw_rate = np.interp(t, [s.t for s in samples], [s.twist[1] for s in samples])
    assert np.abs(values[:, 2] - yaw_rate).mean() < 0.01
    v = np.array([s.twist[0] for s in samples])
    a_mean = (v[-1] - v[100]) / 4.0
    assert abs(values[201:, 3].mean() - a_mean) < 0.02 * max(1.0, abs(a_mean))


def test_localization_pose_is_in_map_late_noisy_dropped_and_jumps_once():
    offset = [1.5, -0.8, 0.35]
    jump = [4.0, 2.0, 0.5, 0.0, 0.1]
    samples, readings, config = ode_run(
        [
            "plant.localization_rate=5",
            "plant.localization_delay=0.15",
            "plant.localization_dropout=0.2",
            "plant.localization_jump=" + str(jump),
            "duration=40",
        ],
        4000,
    )
    loc = of_kind(readings, "loc_pose")
    assert 0.65 * 201 < len(loc) < 0.95 * 201, len(loc)  # 201 stamps, ~20 % dropped
    assert all(r.frame_id == "map" and r.arrival_ns - r.stamp_ns == 150_000_000 for r in loc)
    # delivered at the first step at or after arrival
    for k, step in enumerate(readings):
        for r in step:
            if r.kind == "loc_pose":
                assert k * 10_000_000 >= r.arrival_ns > (k - 1) * 10_000_000
    truth = {round(s.t * 100): s.pose for s in samples}
    c, s = math.cos(offset[2]), math.sin(offset[2])
    err, jumped = [], []
    for r in loc:
        p = truth[round(r.stamp_ns * 1e-7)]
        expected = np.array([offset[0] + c * p[0] - s * p[1], offset[1] + s * p[0] + c * p[1], p[2] + offset[2]])
        e = r.values - expected
        e[2] = math.remainder(e[2], 2 * math.pi)
        (jumped if 4.0 <= r.stamp_ns * 1e-9 < 6.0 else err).append(e)
    err, jumped = np.array(err), np.array(jumped)
    np.testing.assert_allclose(err.std(axis=0), config.node("plant")["localization_noise_std"], rtol=0.25)
    assert np.all(np.abs(err.mean(axis=0)) < 0.02)
    np.testing.assert_allclose(jumped.mean(axis=0), jump[2:], atol=0.05)
    np.testing.assert_allclose(np.diag(loc[0].covariance)[[0, 1, 5]], [0.05**2, 0.05**2, 0.02**2])


def test_new_sensors_leave_the_plant_noise_and_the_run_unchanged():
    """The plant's measurements are the same with every new sensor on as with all off, bit for bit;
    the sensors' streams are children of the seed of their own."""
    off, r_off, _ = ode_run(["duration=2"], 200)
    on, r_on, _ = ode_run(
        [
            "plant.encoder_odom_rate=50",
            "plant.imu_rate=400",
            "plant.localization_rate=10",
            "plant.localization_dropout=0.5",
            "duration=2",
        ],
        200,
    )
    for a, b in zip(off, on, strict=True):
        np.testing.assert_array_equal(a.measurement, b.measurement)
        np.testing.assert_array_equal(a.pose, b.pose)
    assert [r.kind for step in r_off for r in step] == ["mocap_pose", "wheel_speeds"] * 201
    assert sensor_stream(1, "imu").random() != sensor_stream(1, "localization").random()
    assert sensor_stream(1, "imu").random() != random_streams(1)[0].random()


@pytest.mark.parametrize("contact", ["creep", "coulomb"])
def test_pybullet_accelerometer_shows_the_incline(contact):
    """On a 0.1 rad slope, facing uphill: held by the torque that balances gravity (1–2 s), then
    climbing with twice that torque (3–4 s). The IMU's specific force along x is a_x + g·sin(incline)
    within 2 % in both phases, z is g·cos(incline); the plant's body acceleration is its velocity
    change over the climb; the gyro reads ≈ 0."""
    from slip_ukf_ros.plants.bullet import BulletPlant
    from slip_ukf_ros.plants.terrain import GRAVITY

    alpha = 0.1
    config = load_config(
        None,
        [
            "plant.backend=pybullet",
            f"plant.contact_model={contact}",
            "plant.imu_rate=200",
            f"plant.ground_incline={alpha}",
            "plant.initial_pose=[0, 0, 0]",
            "duration=4",
        ],
    )
    plant = BulletPlant.from_config(config.node("plant"), config.shared["dt"], np.random.default_rng(0))
    suite = SensorSuite(config.node("plant"), robot_params(config.shared), config.shared["seed"])
    try:
        sample = plant.reset()
        hold = plant.base_params.m * GRAVITY * math.sin(alpha) * plant.base_params.r / 2
        samples, readings = [], []
        for k in range(401):
            readings += suite.readings(sample)
            samples.append(sample)
            if k < 400:
                sample = plant.step(np.array([hold, hold]) * (1.0 if k < 200 else 2.0))
    finally:
        plant.close()
    imu = [r for r in readings if r.kind == "imu"]
    g_sin = GRAVITY * math.sin(alpha)
    v = np.array([s.twist[0] for s in samples])
    for lo, hi in ((100, 200), (300, 400)):  # held, climbing (steps; the IMU at twice the rate)
        a_mean = (v[hi] - v[lo]) / (samples[hi].t - samples[lo].t)
        accel = np.array([s.body_accel for s in samples[lo + 1 : hi + 1]])
        assert abs(accel[:, 0].mean() - a_mean) <= 0.01 * max(abs(a_mean), 0.1), (accel[:, 0].mean(), a_mean)
        f = np.array([r.values for r in imu if lo * 10_000_000 < r.stamp_ns <= hi * 10_000_000])
        assert len(f) == 200
        assert abs(f[:, 3].mean() - a_mean - g_sin) < 0.02 * g_sin, (f[:, 3].mean(), a_mean)
        assert abs(f[:, 5].mean() - GRAVITY * math.cos(alpha)) < 0.02
        assert np.all(np.abs(f[:, :3].mean(axis=0)) < 2e-3)
    assert a_mean > 0.3  # the climb accelerates
    g = np.array([s.gravity_body for s in samples])
    np.testing.assert_allclose(np.linalg.norm(g, axis=1), GRAVITY, rtol=1e-9)
