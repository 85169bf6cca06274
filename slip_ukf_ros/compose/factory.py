"""Build the core objects of an experiment from validated parameters (one place for sim and nodes).

Random streams: the shared ``seed`` is split with ``numpy.random.SeedSequence.spawn`` into one
stream for the plant's measurement noise and one for the filter's initial state, so one seed fixes a
run exactly and changing the filter's initialisation does not change the noise the plant draws.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import numpy as np

from slip_ukf_ros.base.config import Config
from slip_ukf_ros.base.settings import section_settings
from slip_ukf_ros.core import adaptive
from slip_ukf_ros.core.control import BacksteppingController, Gains
from slip_ukf_ros.core.ekf import SlipEKF
from slip_ukf_ros.core.load_filter import LoadUKF, make_load_ukf
from slip_ukf_ros.core.load_model import is_load_model
from slip_ukf_ros.core.loop import ControllerStep, EstimatorStep
from slip_ukf_ros.core.model import RobotParams
from slip_ukf_ros.core.trajectory import Reference, make_reference
from slip_ukf_ros.core.ukf import SlipUKF, UKFSettings


def random_streams(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """(plant noise stream, filter initialisation stream) from one seed."""
    plant_seq, filter_seq = np.random.SeedSequence(seed).spawn(2)
    return np.random.default_rng(plant_seq), np.random.default_rng(filter_seq)


def fault_stream(seed: int) -> np.random.Generator:
    """The plant node's fault-injection stream: the third child of the seed's SeedSequence, so
    switching faults on changes neither the plant noise nor the filter initialisation."""
    return np.random.default_rng(np.random.SeedSequence(seed).spawn(3)[2])


def nis_gate_threshold(probability: float, n_meas: int = 5) -> float:
    """``estimator.nis_gate`` (a probability, 0 = off) as a NIS threshold: the χ²(n) quantile."""
    if not probability:
        return np.inf
    from scipy.special import chdtri

    return float(chdtri(n_meas, 1.0 - probability))


#: the model parameters a URDF gives, by shared parameter name → RobotParams field
GEOMETRY = {"wheel_radius": "r", "wheel_separation": "b", "mass": "m", "yaw_inertia": "I"}


def geometry_overrides(shared: dict[str, Any]) -> dict[str, float]:
    """With ``urdf`` set: the model parameters given beside it (a value other than the schema's
    default), as RobotParams fields; they win over the URDF's (worn tyres, a misprinted track).
    A value set to exactly its default is not told apart from one not given: the URDF's is used."""
    if not section_settings("shared", shared).urdf:
        return {}
    from slip_ukf_ros.base.schema import SHARED_SCHEMA

    return {f: float(shared[k]) for k, f in GEOMETRY.items() if k in shared and shared[k] != SHARED_SCHEMA[k].default}


def with_overrides(params: RobotParams, overrides: dict[str, float]) -> RobotParams:
    """``params`` (e.g. the URDF's at a torso height) with the explicitly given fields replaced."""
    return dataclasses.replace(params, **overrides) if overrides else params


def robot_params(shared: dict[str, Any]) -> RobotParams:
    """Model parameters: from the URDF (Pinocchio) when ``urdf`` is set, with the geometry given
    beside it winning (:func:`geometry_overrides`); else from the file."""
    if section_settings("shared", shared).urdf:
        from slip_ukf_ros.base.inertia import robot_params_from_urdf

        return with_overrides(robot_params_from_urdf(shared["urdf"]), geometry_overrides(shared))
    return RobotParams(shared["wheel_radius"], shared["wheel_separation"], shared["mass"], shared["yaw_inertia"])


def model_used(params: RobotParams, shared: dict[str, Any]) -> dict[str, Any]:
    """What the model actually used (metrics.json ``model``): r, b (m), m (kg), I (kg m²) and
    where each came from (``urdf``, ``override`` or ``params``)."""
    given = geometry_overrides(shared)
    urdf = bool(section_settings("shared", shared).urdf)
    source = {f: "override" if f in given else ("urdf" if urdf else "params") for f in GEOMETRY.values()}
    return {
        "wheel_radius": params.r,
        "wheel_separation": params.b,
        "mass": params.m,
        "yaw_inertia": params.I,
        "source": {k: source[f] for k, f in GEOMETRY.items()},
    }


def wheel_effort_limit(urdf_path: str, joints: tuple[str, str]) -> float | None:
    """The smaller ``<limit effort>`` (N m) of the two wheel joints in the URDF, None if absent."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(urdf_path).getroot()
    except (OSError, ET.ParseError):
        return None
    efforts = []
    for joint in root.iter("joint"):
        limit = joint.find("limit")
        if joint.get("name") in joints and limit is not None and limit.get("effort") is not None:
            efforts.append(float(limit.get("effort")))
    return min(efforts) if len(efforts) == 2 and min(efforts) > 0 else None


def make_ukf(est: dict[str, Any], params: RobotParams, rng: np.random.Generator) -> SlipUKF | SlipEKF | LoadUKF:
    """The slip filter (``estimator.method``: UKF, or the EKF baseline) of the ``estimator``
    section; ``x0`` gets its random offset from ``rng``."""
    e = section_settings("estimator", est)
    settings = UKFSettings(
        alpha=e.ukf.alpha,
        beta=e.ukf.beta,
        kappa=e.ukf.kappa,
        Q=np.diag(e.q_diag),
        R=np.diag(e.r_diag),
        slip_bounds=tuple(e.slip_bounds),
        nis_gate=nis_gate_threshold(e.nis_gate),
        nis_gate_max_rejects=int(e.nis_gate_max_rejects),
        adaptive=adaptive.settings_from(est),
    )
    x0 = np.asarray(e.x0) + np.asarray(e.x0_noise_std) * rng.standard_normal(7)
    if is_load_model(est):  # the 7 states and the load (core/load_filter.py)
        return make_load_ukf(params, settings, x0, np.diag(e.p0_diag), est, section_settings("shared", est).dt)
    kind = SlipEKF if e.method == "ekf" else SlipUKF
    return kind(params, settings, x0, np.diag(e.p0_diag))


def make_controller(ctl: dict[str, Any]) -> BacksteppingController:
    """The backstepping law of a (merged) ``controller`` section."""
    c = section_settings("controller", ctl)
    gains = Gains(c.k1, c.k2, c.k3, c.k4, c.k5, c.zeta, c.a)
    return BacksteppingController(
        gains,
        c.law,
        section_settings("shared", ctl).dt,
        c.slip_clamp,
        c.torque_limit,
        c.xi_d_filter_tau,
        c.slip_floor,
    )


def make_controller_step(ctl: dict[str, Any], reference: Reference) -> ControllerStep:
    """The controller's step (sim and node alike): law, compensation shaping, oracle filter."""
    c = section_settings("controller", ctl)
    return ControllerStep(
        make_controller(ctl),
        reference,
        c.slip_compensation,
        c.feedback,
        compensation_knee=c.compensation_knee,
        oracle_filter_tau=c.oracle_filter_tau,
        load_compensation=bool(c.load_compensation),
        load_filter_tau=c.load_filter_tau,
    )


def make_reference_from(traj: dict[str, Any]) -> Reference:
    """The reference of a ``trajectory`` section; the same section's is tabulated once per process
    (a campaign's draws share it) and shared read-only."""
    return _reference(
        traj["shape"],
        traj["v"],
        traj["omega"],
        traj["duration"],
        tuple(traj["initial_pose"]),
        traj["ramp"],
        traj["ramp_time"],
        traj["period"],
        tuple(np.ravel(traj["waypoints"]).tolist()),
    )


@functools.lru_cache(maxsize=8)
def _reference(
    shape: str,
    v: float,
    omega: float,
    duration: float,
    initial_pose: tuple,
    ramp: str,
    ramp_time: float,
    period: float,
    waypoints: tuple,
) -> Reference:
    ref = make_reference(
        shape, v, omega, duration, np.asarray(initial_pose), ramp, ramp_time, period, np.asarray(waypoints)
    )
    for table in (ref.t, ref.pose, ref.v, ref.omega):
        table.flags.writeable = False
    return ref


class ModelOverrides:
    """A plant whose samples carry its model with the explicit geometry (:func:`geometry_overrides`):
    the physics stays the URDF's, the estimator and controller use the model the user gave."""

    def __init__(self, plant: Any, overrides: dict[str, float]) -> None:
        self._plant, self._overrides = plant, overrides

    def __getattr__(self, name: str) -> Any:
        return getattr(self._plant, name)

    def _fix(self, sample: Any) -> Any:
        return dataclasses.replace(sample, model=with_overrides(sample.model, self._overrides))

    def reset(self, *args: Any, **kwargs: Any) -> Any:
        return self._fix(self._plant.reset(*args, **kwargs))

    def step(self, *args: Any, **kwargs: Any) -> Any:
        return self._fix(self._plant.step(*args, **kwargs))


def make_plant(config: Config, params: RobotParams, rng: np.random.Generator) -> Any:
    """The plant backend named by ``plant.backend``."""
    plant = config.node("plant")
    physics = None
    if plant["backend"] == "pybullet":
        from slip_ukf_ros.plants.bullet import BulletPlant

        physics = BulletPlant.from_config(plant, plant["dt"], rng)
    elif plant["backend"] == "mujoco":
        from slip_ukf_ros.plants.mujoco import MujocoPlant

        physics = MujocoPlant.from_config(plant, plant["dt"], rng)
    if physics is not None:  # the URDF's model, with the geometry given beside it winning
        overrides = geometry_overrides(config.shared)
        return ModelOverrides(physics, overrides) if overrides else physics
    from slip_ukf_ros.plants.ode import OdePlant

    return OdePlant.from_config(plant, params, rng)


def make_steps(
    config: Config, params: RobotParams, filter_rng: np.random.Generator
) -> tuple[EstimatorStep, ControllerStep]:
    ctl = config.node("controller")
    est = config.node("estimator")
    estimator = EstimatorStep(
        make_ukf(est, params, filter_rng), config.shared["dt"], torque_source=est["torque_source"]
    )
    control = make_controller_step(ctl, make_reference_from(config.node("trajectory")))
    return estimator, control


def step_count(config: Config) -> int:
    """Number of plant steps of the run: ``round(duration / dt)``."""
    return int(round(config.shared["duration"] / config.shared["dt"]))
