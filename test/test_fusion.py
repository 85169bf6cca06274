"""The fusion estimator's core (core/fusion*.py) and its in-process path, on the ODE plant.

- the generic UKF with today's rows only is today's 7-state UKF (same numbers within tolerance);
- a gyro observes the slip difference, not the sum: the sum does not drift, its variance grows as
  the prior's, the diagnostics' ratios say which combination is observed;
- a late localization pose is used by rewinding: the result equals the in-order sequence;
- a message covariance that is all zero gets the documented floor, a non-finite one is dropped;
- declarations that cannot see slip, or use encoder odometry as a pose, are refused (exit 2);
- a localization jump is rejected by the NIS gate; the immobilization flag needs its window.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import PARAMS
from fusion_synth import Synth

from slip_ukf_ros.app.sim import series_from_log
from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.base.param_file import ConfigError
from slip_ukf_ros.compose.factory import make_plant, make_steps, random_streams, robot_params
from slip_ukf_ros.core.engine import Measurement, StepEngine
from slip_ukf_ros.core.fusion import FusionUKF
from slip_ukf_ros.core.fusion_inputs import COVARIANCE_FLOOR, InputSpec, inputs_from_config, to_measurement
from slip_ukf_ros.core.fusion_loop import FusionEstimatorStep, FusionPrior, FusionView, ReadingPlant, build_filter
from slip_ukf_ros.core.fusion_model import FusionLayout
from slip_ukf_ros.core.fusion_outputs import ImmobilizationDetector, SlipObservability
from slip_ukf_ros.core.kalman import UKFSettings
from slip_ukf_ros.core.loop import run_closed_loop
from slip_ukf_ros.core.model import RobotParams
from slip_ukf_ros.core.readings import SensorReading
from slip_ukf_ros.core.scoring import score
from slip_ukf_ros.core.ukf import SlipUKF
from slip_ukf_ros.nodes.estimator_order import StampOrder

E2 = PARAMS / "e2_ode_alpha0001_bezier.yaml"
P = RobotParams(0.0985, 0.4044, 62.758, 1.64335)
IMU = [False] * 11 + [True] + [False] * 3
POSE = [True, True, False, False, False, True] + [False] * 9


def test_todays_rows_give_todays_filter() -> None:
    """Mocap pose + wheel speeds through the generic UKF (sigma-point update) equal the 7-state UKF
    (closed-form linear update) step by step."""
    Q, R = np.diag([1e-6] * 3 + [1e-4] * 2 + [1e-5] * 2), np.eye(5) * 1e-4
    for alpha in (1.0, 0.001):
        settings = UKFSettings(alpha=alpha, Q=Q, R=R, slip_bounds=(-0.5, 0.95))
        x0, P0 = np.array([0.0, 0, 0.3, 1.0, 1.2, 0.0, 0.0]), np.diag([1e-4] * 3 + [1.0] * 2 + [1e-2] * 2)
        ref = SlipUKF(P, settings, x0, P0)
        ref.batch.compiled = False
        fus = FusionUKF(P, settings, FusionLayout(), x0[None], P0[None], slip_in_dynamics=True)
        rng = np.random.default_rng(3)
        for k in range(200):
            tau = np.array([2.0, 2.5])
            y = np.array([0.01 * k, 0.002 * k, 0.3 + 0.001 * k, 1.0, 1.2]) + 0.01 * rng.standard_normal(5)
            ref.predict(tau, 0.01)
            fus.predict(tau, 0.01)
            nis_ref = ref.update(y)
            nis = fus.update(y[None], rows=(0, 1, 2, 3, 4))[0]
            # two float paths (sigma points against closed forms; W0 ≈ −10⁶ at α = 0.001): tolerances
            np.testing.assert_allclose(nis, nis_ref, rtol=1e-4, atol=1e-9)
        np.testing.assert_allclose(fus.x[0], ref.x, rtol=1e-5, atol=1e-8)
        np.testing.assert_allclose(fus.P[0], ref.P, rtol=1e-4, atol=1e-12)


def _gyro_line(steps: int) -> tuple[FusionUKF, SlipObservability]:
    """A straight line at 6 rad/s, no slip: wheel speeds and a zero-bias gyro, both noisy."""
    Q = np.diag([1e-7] * 3 + [1.0] * 2 + [1e-6] * 2 + [1e-10])
    f = FusionUKF(
        P,
        UKFSettings(Q=Q, slip_bounds=(-0.5, 0.95)),
        FusionLayout(gyro_bias=True),
        np.array([[0, 0, 0, 6.0, 6.0, 0, 0, 0]]),
        np.diag([1e-4] * 3 + [1.0] * 2 + [1e-3] * 2 + [1e-6])[None],
    )
    obs = SlipObservability(np.eye(2) * 1e-3, np.eye(2) * 1e-6)
    rng = np.random.default_rng(0)
    for _ in range(steps):
        f.predict(np.zeros(2), 0.01)
        obs.advance(1)
        f.update(6.0 + 0.01 * rng.standard_normal((1, 2)), rows=(3, 4), R=np.eye(2) * 1e-4)
        f.update(0.005 * rng.standard_normal((1, 1)), rows=(5,), R=np.eye(1) * 2.5e-5)
    return f, obs


def test_a_gyro_sees_the_slip_difference_and_not_the_sum() -> None:
    f, obs = _gyro_line(800)
    i_l, i_r = f.x[0, 5:7]
    assert abs(i_l + i_r) < 0.005, (i_l, i_r)  # no drift of the unobserved sum (was +0.12 in 8 s)
    assert abs(i_r - i_l) < 0.002
    ratios = obs.ratios(f.P[0, 5:7, 5:7])
    assert ratios["i_R - i_L"] < 0.05 and ratios["i_L + i_R"] > 0.9, ratios
    assert obs.observed(f.P[0, 5:7, 5:7]) == ["i_R - i_L"]
    # the published variances say it: each wheel's as uncertain as half the unobserved sum
    assert f.P[0, 5, 5] > 0.45 * (1e-3 + 800 * 1e-6)


def _s2_engine(history_s: float) -> tuple[StepEngine, FusionUKF]:
    specs = inputs_from_config({"imu0": "imu", "imu0_config": IMU, "pose0": "loc", "pose0_config": POSE})
    est = {
        "q_diag": [1e-7] * 3 + [1.0] * 2 + [1e-6] * 2,
        "p0_diag": [1e-4] * 3 + [1.0] * 2 + [1e-3] * 2,
        "alpha": 0.001,
        "beta": 2.0,
        "kappa": 0.0,
        "slip_bounds": [-0.5, 0.95],
        "r_diag": [1e-4] * 5,
    }
    f = build_filter(est, P, specs, np.array([0, 0, 0, 5.0, 5.0, 0, 0]), 0.01, FusionPrior())
    return StepEngine(f, 0.01, int(history_s * 1e9)), f


def _readings(n: int) -> list[tuple[int, Measurement]]:
    """(arrival ns, measurement): wheels and gyro every 10 ms, a map pose every 200 ms arriving 150 ms late."""
    rng = np.random.default_rng(1)
    out = []
    for k in range(n):
        t = k * 10_000_000
        out.append((t, Measurement(t, (3, 4), np.array([5.0, 5.2]) + 0.01 * rng.standard_normal(2))))
        out.append((t, Measurement(t, (5,), np.array([0.05 + 0.005 * rng.standard_normal()]), cov=np.eye(1) * 2.5e-5)))
        if k % 20 == 0:
            x = 0.5 * k * 0.01
            pose = np.array([2.0 + np.cos(0.3) * x, -1.0 + np.sin(0.3) * x, 0.3]) + 0.02 * rng.standard_normal(3)
            out.append((t + 150_000_000, Measurement(t, (6, 7, 8), pose, cov=np.eye(3) * 4e-4)))
    return out


def test_a_late_pose_rewinds_and_replays_to_the_in_order_result() -> None:
    late, f_late = _s2_engine(1.0)
    for arrival, m in sorted(_readings(300), key=lambda item: item[0]):  # as they arrive
        late.add_torque(m.stamp_ns, [1.0, 1.0])
        late.add(m)
        late.process(until_ns=arrival)
    late.process()
    ordered, f_ord = _s2_engine(0.0)
    for _, m in sorted(_readings(300), key=lambda item: item[1].stamp_ns):  # in stamp order
        ordered.add_torque(m.stamp_ns, [1.0, 1.0])
        ordered.add(m)
    ordered.process()
    assert late.count["rewinds"] >= 14 and late.count["rejected_old"] == 0, late.count
    np.testing.assert_allclose(f_late.x, f_ord.x, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(f_late.P, f_ord.P, rtol=1e-7, atol=1e-15)


def test_covariance_floor_and_dropped_readings() -> None:
    spec = InputSpec("imu0", "imu", ("vyaw",))
    zero = SensorReading("imu", 5, 5, "base_link", np.array([0, 0, 0.1, 0, 0, 9.8]), np.zeros((3, 3)), np.zeros((3, 3)))
    m = to_measurement(spec, zero, P)
    assert m.rows == (5,) and m.cov[0, 0] == COVARIANCE_FLOOR[5] > 0 and spec.counts["floored"] == 1
    nan = SensorReading("imu", 6, 6, "base_link", np.array([0, 0, np.nan, 0, 0, 9.8]), np.eye(3), np.eye(3))
    assert to_measurement(spec, nan, P) is None and spec.counts["dropped"] == 1
    unknown = np.eye(3)
    unknown[0, 0] = -1.0  # REP-145: not produced
    assert to_measurement(spec, SensorReading("imu", 7, 7, "base_link", np.zeros(6), unknown, np.eye(3)), P) is None
    override = InputSpec("imu0", "imu", ("vyaw",), override=(1e-6,))
    assert to_measurement(override, zero, P).cov[0, 0] == 1e-6


@pytest.mark.parametrize(
    "sets, why",
    [
        (
            [
                "estimator.odom0=wheel_odom",
                "estimator.odom0_config=" + str([False] * 6 + [True] + [False] * 4 + [True] + [False] * 3).lower(),
            ],
            "no input sees slip",
        ),
        (
            [
                "estimator.odom0=wheel_odom",
                "estimator.odom0_config=" + str(POSE).lower(),
                "estimator.allow_unobservable=true",
            ],
            "blind to slip",
        ),
        (
            ["estimator.imu0=imu", "estimator.imu0_config=" + str([False] * 12 + [True, False, False]).lower()],
            "imu0 may measure vyaw",
        ),
    ],
)
def test_unusable_declarations_are_refused(sets, why) -> None:
    with pytest.raises(ConfigError, match=why):
        load_config(E2, sets)


def test_encoder_odometry_only_exits_2_naming_the_reason(tmp_path) -> None:
    odom = str([False] * 6 + [True] + [False] * 4 + [True] + [False] * 3).lower().replace(" ", "")
    run = subprocess.run(
        [
            str(Path(sys.executable).parent / "slip-ukf-sim"),
            str(E2),
            "--out",
            str(tmp_path / "o"),
            "--set",
            "estimator.odom0=mobile_base_controller/odom",
            "--set",
            f"estimator.odom0_config={odom}",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 2, run.stderr
    assert len(run.stderr.strip().splitlines()) == 1 and "no input sees slip" in run.stderr, run.stderr


def _ode_run(
    synth: Synth, sets: tuple[str, ...], imu: bool, pose: bool, seconds: float = 20.0, imu_config: list[bool] = IMU
):
    config = load_config(E2, [f"duration={seconds}", *sets])
    params = robot_params(config.shared)
    plant_rng, filter_rng = random_streams(1)
    plant = make_plant(config, params, plant_rng)
    estimator, control = make_steps(config, params, filter_rng)
    est = dict(config.node("estimator"))
    if imu:
        est.update(imu0="imu", imu0_config=imu_config)
    if pose:
        est.update(pose0="loc", pose0_config=POSE, pose0_rejection_threshold=4.0)
    specs = inputs_from_config(est)
    f = build_filter(est, params, specs, estimator.filter.x, 0.01, FusionPrior())
    f.slip_in_dynamics = True  # the ODE plant is the model: its dynamics are information here
    step = FusionEstimatorStep(FusionView(f), 0.01, specs)
    log = run_closed_loop(ReadingPlant(plant, step, synth), step, control, int(round(seconds / 0.01)))
    return log, step, f


SLIPS = (
    "plant.slip_right.times=[0.0,5.0,5.0,20.0]",
    "plant.slip_right.values=[0.0,0.0,0.3,0.3]",
    "plant.slip_left.times=[0.0,8.0,8.0,20.0]",
    "plant.slip_left.values=[0.0,0.0,0.1,0.1]",
    "plant.initial_pose=[0.0,0.0,0.0]",
    "trajectory.initial_pose=[0.0,0.0,0.0]",
    "estimator.x0=[0.0,0.0,0.0,0.0,0.0,0.0,0.0]",
    "estimator.x0_noise_std=[0.0,0.0,0.0,0.01,0.01,0.01,0.01]",
    "estimator.p0_diag=[1.0e-4,1.0e-4,1.0e-4,1.0,1.0,1.0e-3,1.0e-3]",
)


def test_s2_on_the_ode_plant_follows_both_slips_and_gates_a_jump() -> None:
    """Gyro + a 5 Hz map pose 0.15 s late (synthesised from the ODE plant's truth) with a 1 m jump
    of the localization from 12 s to 13 s: both slips estimated, the jump's poses gated."""
    synth = Synth(np.random.default_rng(4), imu=True, loc=True, gyro_bias0=0.0, wheel_std=np.sqrt(1e-5))
    jump = {"t": (12.0, 13.0), "d": np.array([1.0, 0.0, 0.0])}
    inner = synth._loc

    def jumping(sample, t_ns):
        r = inner(sample, t_ns)
        if jump["t"][0] <= sample.t < jump["t"][1]:
            r = SensorReading(r.kind, r.stamp_ns, r.arrival_ns, r.frame_id, r.values + jump["d"], r.covariance)
        return r

    synth._loc = jumping
    log, step, f = _ode_run(synth, SLIPS, imu=True, pose=True)
    late = log.t >= 15.0
    err = log.x_hat[late, 5:7] - log.slip[late]
    assert np.sqrt(np.mean(err**2)) < 0.03, np.sqrt(np.mean(err**2, axis=0))
    gated = [p for s in step.steps for p in s.parts if p[0] == (6, 7, 8) and p[2][0]]
    assert 4 <= len(gated) <= 8, len(gated)  # the five poses of the jump second (± the gate's release)
    assert step.engine.count["rewinds"] > 50 and step.engine.count["rejected_old"] == 0
    nis_dof = {p[0]: [] for s in step.steps for p in s.parts}
    for s in step.steps:
        for rows, nis, g in s.parts:
            if not g[0] and s.stamp_ns >= 14e9:  # after the slip steps and the jump
                nis_dof[rows].append(nis[0])
    assert set(nis_dof) == {(3, 4), (5,), (6, 7, 8)}
    for rows, values in nis_dof.items():  # NIS per update, with its own rows' degrees of freedom: not
        # over-confident (measured: 1.05, 0.38, 1.31 for 2, 1, 3 rows: E2's generous Q, under-confident)
        assert 0.2 * len(rows) < np.mean(values) < 2.0 * len(rows), (rows, np.mean(values))
    # the run's consistency counts every update once (each control step's newest alone under-counted)
    counts = score(series_from_log(log, step))["consistency"]["nis_dof_counts"]
    # 100 Hz gyro and wheels, the 5 Hz poses but the gated ones (late, each merged into a replayed step)
    assert counts == {"1": 2001, "2": 2001, "3": 100 - len(gated)}, counts


def test_stall_flag_needs_its_window() -> None:
    det = ImmobilizationDetector(stall_slip=0.8, window_s=1.0)
    x = np.array([0, 0, 0, 5.0, 5.0, 0.9, 0.9])
    flags = [det.update(P, k * 10_000_000, x)["base"] for k in range(150)]
    assert not any(flags[:100]) and all(flags[100:]) and det.raised == 1
    assert not det.update(P, 1_510_000_000, np.array([0, 0, 0, 5.0, 5.0, 0.1, 0.9]))["base"]


def test_reestimation_refuses_fused_inputs_and_unobservable_ones() -> None:
    from slip_ukf_ros.analysis.reestimate import grid_configs

    with pytest.raises(ConfigError, match="7-state filter only"):
        grid_configs(PARAMS / "e10_creep_patch_line_s2.yaml", [], [])
    with pytest.raises(ConfigError, match="no input sees slip"):
        grid_configs(
            E2,
            [
                "estimator.odom0=wheel_odom",
                "estimator.odom0_config=" + str([False] * 6 + [True] + [False] * 4 + [True] + [False] * 3).lower(),
            ],
            [],
        )
    assert len(grid_configs(E2, [], [])[0]) == 1


class _Publishing:
    """The estimator node's side of :class:`StampOrder`: its engine, and what it published."""

    finishing, repairs = False, 0

    def __init__(self, engine: StepEngine) -> None:
        self.engine, self.last_ns, self.published = engine, None, []
        self.count = {"partial_updates": 0, "merged_late": 0}
        self.wire = SimpleNamespace(nis=lambda *args: b"")

    def publish_step(self, result, _tic, _repairs) -> None:
        self.published.append(result.stamp_ns)
        self.last_ns = result.stamp_ns

    def send(self, _topic, _data) -> None:
        pass


def test_a_backlog_is_stepped_in_stamp_order_across_topics() -> None:
    """A backlog handed over one message per topic per round (rclpy's executor): the gyro (stamps
    every 5 ms) falls behind the wheels (every 10 ms). Stepping each message at once rewinds the
    filter for nearly every gyro sample; StampOrder steps up to the slower stream's newest stamp
    while messages come, the rest when none does: no rewind, every message an estimate, in order,
    and the in-order filter's result."""
    rng = np.random.default_rng(2)
    wheels = [
        Measurement(k * 10_000_000, (3, 4), np.array([5.0, 5.2]) + 0.01 * rng.standard_normal(2)) for k in range(100)
    ]
    gyro = [Measurement(k * 5_000_000, (5,), np.array([0.05]), cov=np.eye(1) * 2.5e-5) for k in range(200)]
    rounds = [
        (stream, m)
        for pair in zip(gyro[:100], wheels, strict=True)
        for stream, m in zip(("imu0", "joint_states"), pair, strict=True)
    ] + [("imu0", m) for m in gyro[100:]]
    eager, _ = _s2_engine(1.0)
    for _, m in rounds:
        eager.add(m)
        eager.process()
    engine, f = _s2_engine(1.0)
    node = _Publishing(engine)
    order = StampOrder(node)
    for stream, m in rounds:
        engine.add(m)
        order.queued(stream, m.stamp_ns)
        order.poll()  # the executor handed a message over: up to the frontier
    order.poll()  # none came: the rest
    ordered, f_ord = _s2_engine(0.0)
    for m in sorted((m for _, m in rounds), key=lambda m: m.stamp_ns):  # (a stamp's readings as they came)
        ordered.add(m)
    ordered.process()
    assert eager.count["rewinds"] > 90, eager.count
    assert engine.count["rewinds"] == 0 and not order.waiting, engine.count
    assert node.published == sorted({m.stamp_ns for m in gyro + wheels}), len(node.published)
    np.testing.assert_allclose(f.x, f_ord.x, rtol=1e-9, atol=1e-12)
