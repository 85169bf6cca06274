"""The base's sensors in the in-process run.mcap: per-step readings (SensedPlant in the closed loop)
equal the ones rebuilt from the log (the compiled loop's path), and the file holds them on the
suite's sensor topics, read back by an independent reader (mcap + mcap_ros2)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from slip_ukf_ros.app.sim import run_experiment
from slip_ukf_ros.bag.runlog import write_run_mcap
from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.compose.factory import make_plant, make_steps, random_streams, robot_params, step_count
from slip_ukf_ros.core.loop import received_pose, run_closed_loop
from slip_ukf_ros.plants.sensors import SensedPlant, SensorSuite, readings_from_log, run_readings

SENSORS = [
    "plant.encoder_odom_rate=50",
    "plant.imu_rate=200",
    "plant.localization_rate=5",
    "plant.slip_right.times=[0, 1]",
    "plant.slip_right.values=[0, 0.2]",
]


@pytest.fixture(scope="module")
def sensed_run():
    """A 3 s ODE closed loop (per-step loop) with every sensor on; (log, plant readings, config, params)."""
    config = load_config(None, [*SENSORS, "duration=3"])
    params = robot_params(config.shared)
    plant_rng, filter_rng = random_streams(config.shared["seed"])
    plant = SensedPlant(
        make_plant(config, params, plant_rng), SensorSuite(config.node("plant"), params, config.shared["seed"])
    )
    estimator, control = make_steps(config, params, filter_rng)
    log = run_closed_loop(plant, estimator, control, step_count(config), sensor=received_pose)
    plant.close()
    return log, plant.readings, config, params


def test_readings_from_the_log_are_the_plants(sensed_run):
    log, readings, config, params = sensed_run
    rebuilt = readings_from_log(log, config.node("plant"), params, config.shared["seed"])

    def keys(rs):
        return [(r.kind, r.stamp_ns, r.arrival_ns) for r in rs]

    assert keys(rebuilt) == keys(readings)
    for a, b in zip(rebuilt, readings, strict=True):
        np.testing.assert_allclose(a.values, b.values, rtol=0, atol=1e-12)
    assert keys(run_readings(log, config.node("plant"), params, config.shared["seed"])) == keys(readings)
    off = load_config(None, ["duration=3"])
    assert run_readings(log, off.node("plant"), params, 1) is None
    counts = {
        k: sum(r.kind == k for r in readings) for k in ("mocap_pose", "wheel_speeds", "encoder_odom", "imu", "loc_pose")
    }
    # 301 steps; IMU 601 stamps; localization stamps 0 … 3 s, the last ones still in flight (0.15 s)
    assert counts == {"mocap_pose": 301, "wheel_speeds": 301, "encoder_odom": 151, "imu": 601, "loc_pose": 15}


def _read(path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out


def test_run_mcap_holds_the_sensor_topics(sensed_run, tmp_path):
    log, readings, config, params = sensed_run
    counts = write_run_mcap(log, tmp_path / "with.mcap", config, params, readings=readings)
    bag = _read(tmp_path / "with.mcap")
    assert {t: len(bag[t]) for t in ("/wheel_odom", "/imu", "/localization_pose")} == {
        "/wheel_odom": 151,
        "/imu": 601,
        "/localization_pose": 15,
    }
    assert counts["/imu"] == 601
    t_imu, first = bag["/imu"][0]
    assert t_imu == 0 and first.orientation_covariance[0] == -1.0 and first.header.frame_id == "base_link"
    assert abs(first.linear_acceleration.z - 9.81) < 0.05 and first.angular_velocity_covariance[0] > 0
    loc = [m for _, m in bag["/localization_pose"]]
    assert all(m.header.frame_id == "map" for m in loc)
    offset = config.node("plant")["map_to_odom"]
    x0, y0, th0 = log.pose[0]
    c, s = math.cos(offset[2]), math.sin(offset[2])
    assert abs(loc[0].pose.pose.position.x - (offset[0] + c * x0 - s * y0)) < 0.25
    odom = [m for _, m in bag["/wheel_odom"]]
    assert odom[0].header.frame_id == "odom" and odom[0].pose.covariance[35] == 0.01
    enc = [r for r in readings if r.kind == "encoder_odom"][-1]
    last = odom[-1]
    assert (
        last.pose.pose.position.x,
        last.pose.pose.position.y,
        last.twist.twist.linear.x,
        last.twist.twist.angular.z,
    ) == tuple(enc.values[[0, 1, 3, 4]])
    q = last.pose.pose.orientation
    assert abs(math.remainder(2 * math.atan2(q.z, q.w) - enc.values[2], 2 * math.pi)) < 1e-12
    # without readings the file is the one written before the sensors existed (same bytes)
    write_run_mcap(log, tmp_path / "a.mcap", config, params)
    write_run_mcap(log, tmp_path / "b.mcap", config, params, readings=[])
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()
    assert "/imu" not in _read(tmp_path / "a.mcap")


def _bag_file(bag_dir):
    files = sorted(bag_dir.glob("*.mcap"))
    assert len(files) == 1, files
    return files[0]


def test_node_suite_publishes_and_records_the_sensors(tmp_path):
    """E2 through the node suite (lock-step, real processes over DDS) with every sensor on: the bag
    (read by mcap + mcap_ros2) holds /wheel_odom, /imu, /localization_pose with the in-process
    readings of the same run (same plant, same seeds), logged at their stamps; lock-step holds."""
    import ros_helpers as rh

    sets = [*SENSORS, "duration=2"]
    out = tmp_path / "launch"
    run = rh.launch(rh.E2, out, *sets)
    assert run.returncode == 0, f"{run.stdout}\n{run.stderr}\n{rh.logs(out)}"
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["missed_steps"] == 0
    bag = _read(_bag_file(out / "bag"))
    config = load_config(rh.E2, sets)
    log, _ = run_experiment(config)
    expected = readings_from_log(log, config.node("plant"), robot_params(config.shared), config.shared["seed"])
    for kind, topic in (("imu", "/imu"), ("encoder_odom", "/wheel_odom"), ("loc_pose", "/localization_pose")):
        want = [r for r in expected if r.kind == kind]
        got = bag[topic]
        assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in got] == [r.stamp_ns for r in want]
        for (log_time, m), r in zip(got, want, strict=True):
            assert log_time == r.stamp_ns
            if kind == "imu":
                v = [
                    m.angular_velocity.x,
                    m.angular_velocity.y,
                    m.angular_velocity.z,
                    m.linear_acceleration.x,
                    m.linear_acceleration.y,
                    m.linear_acceleration.z,
                ]
            else:
                p = m.pose.pose.position
                v = [p.x, p.y]
            np.testing.assert_allclose(v, r.values[: len(v)], rtol=0, atol=1e-6)
    assert len(bag["/imu"]) == 401 and len(bag["/wheel_odom"]) == 101 and len(bag["/localization_pose"]) == 10
