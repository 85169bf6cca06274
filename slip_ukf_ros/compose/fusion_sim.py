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
from slip_ukf_ros.base.config_fusion import check_simulated_sensors
from slip_ukf_ros.base.settings import section_settings
from slip_ukf_ros.core.fusion_inputs import InputSpec, inputs_from_config
from slip_ukf_ros.core.fusion_loop import FusionEstimatorStep, FusionPrior, FusionView, ReadingPlant, build_filter
from slip_ukf_ros.core.loop import EstimatorStep
from slip_ukf_ros.core.model import RobotParams


def prior_from(est: dict[str, Any]) -> FusionPrior:
    """The extra states' prior and random walks of an ``estimator`` section."""
    f = section_settings("estimator", est).fusion
    return FusionPrior(
        f.gyro_bias_std0, f.gyro_bias_random_walk, tuple(f.map_offset_std0), tuple(f.map_offset_random_walk)
    )


def make_fusion_step(
    config: Config, params: RobotParams, x0: np.ndarray, inputs: list[InputSpec]
) -> FusionEstimatorStep:
    """The fusion estimator step of the ``estimator`` section (x0: the seven states' start)."""
    est = config.node("estimator")
    dt = config.shared["dt"]
    filt = build_filter(est, params, inputs, x0, dt, prior_from(est))
    e = section_settings("estimator", est)
    filt.slip_in_dynamics = bool(e.fusion.slip_in_dynamics)
    return FusionEstimatorStep(
        FusionView(filt), dt, inputs, history_s=float(e.history_length), torque_source=e.torque_source
    )


def fuse(config: Config, params: RobotParams, plant: Any, estimator: EstimatorStep) -> tuple[Any, Any]:
    """``(plant, estimator)`` for the run: unchanged without declared inputs, else the sensed plant
    and the fusion estimator step."""
    inputs = inputs_from_config(config.node("estimator"))
    if not inputs:
        return plant, estimator
    check_simulated_sensors(config)  # (done at load for a parameter file)
    from slip_ukf_ros.plants.sensors import SensedPlant, SensorSuite

    sensed = SensedPlant(plant, SensorSuite(config.node("plant"), params, config.shared["seed"]))
    step = make_fusion_step(config, params, np.asarray(estimator.filter.x, dtype=float), inputs)
    return ReadingPlant(sensed, step, lambda _sample: sensed.last_readings), step
