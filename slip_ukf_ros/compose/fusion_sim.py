"""The fusion estimator in ``slip-ukf-sim``: the plant's sensors (plants/sensors.py) through the
:class:`~slip_ukf_ros.core.fusion_loop.FusionEstimatorStep` of the declared inputs.

:func:`fuse` is the one hook the simulator calls: without declared inputs (``estimator.odom0``,
``imu0``, ``pose0`` all empty) it returns the plant and today's 7-state estimator unchanged, so the
report's experiments keep their numbers; with them, the plant goes through a
:class:`~slip_ukf_ros.plants.sensors.SensorSuite` and every sample's readings (in arrival order)
to the fusion filter, whose initial seven states are those the 7-state filter would have started
from (the same random stream).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from slip_ukf_ros.base.config import Config
from slip_ukf_ros.base.param_file import ConfigError
from slip_ukf_ros.core.fusion_inputs import InputSpec, inputs_from_config
from slip_ukf_ros.core.fusion_loop import FusionEstimatorStep, FusionPrior, FusionView, ReadingPlant, build_filter
from slip_ukf_ros.core.loop import EstimatorStep
from slip_ukf_ros.core.model import RobotParams

#: the plant sensor a declared input needs (kind of reading, plant parameter that switches it on)
NEEDS = {"imu0": "imu_rate", "odom0": "encoder_odom_rate"}


def prior_from(est: dict[str, Any]) -> FusionPrior:
    """The extra states' prior and random walks of an ``estimator`` section."""
    return FusionPrior(est["gyro_bias_std0"], est["gyro_bias_random_walk"], tuple(est["map_offset_std0"]),
                       tuple(est["map_offset_random_walk"]))


def make_fusion_step(config: Config, params: RobotParams, x0: np.ndarray,
                     inputs: list[InputSpec]) -> FusionEstimatorStep:
    """The fusion estimator step of the ``estimator`` section (x0: the seven states' start)."""
    est = config.node("estimator")
    dt = config.shared["dt"]
    filt = build_filter(est, params, inputs, x0, dt, prior_from(est))
    filt.slip_in_dynamics = bool(est["slip_in_dynamics"])
    return FusionEstimatorStep(FusionView(filt), dt, inputs, history_s=float(est["history_length"]),
                               torque_source=est["torque_source"])


def _check_sensors(config: Config, inputs: list[InputSpec]) -> None:
    plant = config.node("plant")
    for spec in inputs:
        need = "localization_rate" if spec.name == "pose0" and spec.frame == "map" else NEEDS.get(spec.name)
        if need and not plant[need] > 0:
            raise ConfigError(f"{config.source}: estimator.{spec.name} is declared but plant.{need} is 0 "
                              f"(the in-process plant makes no such reading)")


def fuse(config: Config, params: RobotParams, plant: Any, estimator: EstimatorStep) -> tuple[Any, Any]:
    """``(plant, estimator)`` for the run: unchanged without declared inputs, else the sensed plant
    and the fusion estimator step."""
    inputs = inputs_from_config(config.node("estimator"))
    if not inputs:
        return plant, estimator
    _check_sensors(config, inputs)
    from slip_ukf_ros.plants.sensors import SensedPlant, SensorSuite

    sensed = SensedPlant(plant, SensorSuite(config.node("plant"), params, config.shared["seed"]))
    step = make_fusion_step(config, params, np.asarray(estimator.filter.x, dtype=float), inputs)
    return ReadingPlant(sensed, step, lambda _sample: sensed.last_readings), step
