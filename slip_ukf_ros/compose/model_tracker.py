"""The model (r, b, m, I) an estimator or controller uses at each step: what the estimator and
controller nodes and ``slip-ukf-reestimate`` share, below both, importable without rclpy (the
body twist of an estimate is :mod:`slip_ukf_ros.core.twist`).

Units SI: r, b in m, m in kg, I in kg·m²; the torso height in m.
"""

from __future__ import annotations

import math
from typing import Any

from slip_ukf_ros.base.settings import section_settings
from slip_ukf_ros.core.model import RobotParams


class ModelTracker:
    """The model (r, b, m, I) the estimator and controller use at each step.

    In-process the loop takes ``sample.model`` from the plant. Across processes: with no torso
    joint in ``/joint_states`` (ODE plant) it is :func:`factory.robot_params` of the shared
    parameters (what the ODE plant itself uses); when ``/joint_states`` carries the torso joint
    (PyBullet plant) it is recomputed from the URDF with Pinocchio at that torso height, cached
    exactly as :class:`~slip_ukf_ros.plants.bullet.BulletPlant` caches it (the arm joint, which
    stays at its zero servo target, is taken as 0).
    """

    def __init__(self, shared: dict[str, Any], plant_urdf: str = ""):
        from slip_ukf_ros.compose.factory import robot_params

        self.shared = shared
        self.base = robot_params(shared)
        self._urdf = plant_urdf or section_settings("shared", shared).urdf
        self._key: float | None = None
        self._model: RobotParams = self.base
        try:  # import Pinocchio and parse the URDF now: ~0.25 s that would otherwise stall step 0
            self.at(0.0)
        except Exception:  # noqa: BLE001 - no Pinocchio or no URDF: only the ODE model is usable
            pass
        self._key, self._model = None, self.base

    def at(self, torso: float | None) -> RobotParams:
        if torso is None or not math.isfinite(torso):
            return self.base
        key = round(float(torso), 5)
        if key != self._key:
            from slip_ukf_ros.base.inertia import robot_params_from_urdf
            from slip_ukf_ros.base.resources import default_urdf_path
            from slip_ukf_ros.compose.factory import geometry_overrides, with_overrides
            from slip_ukf_ros.plants.frozen_urdf import TORSO_JOINT  # not plants.bullet: no pybullet here

            self._model = with_overrides(
                robot_params_from_urdf(self._urdf or default_urdf_path(), {TORSO_JOINT: float(torso)}),
                geometry_overrides(self.shared),
            )
            self._key = key
        return self._model
