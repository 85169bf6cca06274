"""PyBullet plant: a TIAGo-like robot with torque-driven wheels and measured true slip.

Loads ``urdf/tiago_like.urdf`` on a ground plane of its own, drives the two wheels with axle torques
(N·m) and measures what a real robot cannot: the true longitudinal slip of each wheel, from the
wheel centre's ground velocity against r·ω. The wheel–ground traction is ``plant.contact_model``:
``creep`` (force-dependent slip, :mod:`slip_ukf_ros.plants.contact`) or ``coulomb`` (Bullet's rigid
friction). Terrain and load (incline, friction patches, tow, payload): :mod:`.terrain`. Frames:
world = the ground frame (z up, normal to the ground; an incline tilts gravity). The choices and
what was measured for each (sphere wheels, casters, friction mapping, solver, sensing, speed) are
in docs/bullet_plant.md.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pybullet

from slip_ukf_ros.base.inertia import robot_params_from_urdf
from slip_ukf_ros.base.resources import default_urdf_path
from slip_ukf_ros.base.schema import NODE_SCHEMA
from slip_ukf_ros.base.settings import PlantSettings, same_named, section_settings
from slip_ukf_ros.core.model import RobotParams
from slip_ukf_ros.plants import bullet_world, terrain
from slip_ukf_ros.plants.base import ClosablePlant, PlantSample, body_arguments, clamped_axle_torques
from slip_ukf_ros.plants.bullet_build import BulletBuild
from slip_ukf_ros.plants.bullet_sensing import BulletSensing
from slip_ukf_ros.plants.contact import (
    CREEP_PHYSICS_RATE,
    CREEP_SOLVER_ITERATIONS,
    WheelGrip,
    wheel_friction,
)
from slip_ukf_ros.plants.frozen_urdf import frozen_urdf_file, joint_profile

GRAVITY = terrain.GRAVITY  # m/s²
CONTACT_MODELS = NODE_SCHEMA["plant"]["contact_model"].choices  # ("creep", "coulomb")
NUM_SOLVER_ITERATIONS = 50
SOLVER_RESIDUAL_THRESHOLD = 1e-8
SETTLE_TIME = 0.2  # s of zero-torque physics before t = 0 (contacts and caster springs settle)


#: the plant parameters' schema defaults: the constructor's defaults where they are the same parameter
SCHEMA_DEFAULT = PlantSettings()


class BulletPlant(BulletBuild, BulletSensing, ClosablePlant):
    """The TIAGo-like robot in PyBullet, stepped at ``dt`` with wheel axle torques (N·m).

    Implements the :class:`slip_ukf_ros.plants.base.Plant` protocol. Every instance owns its own
    physics client (DIRECT, or GUI when ``gui=True``); nothing touches PyBullet's global state.
    Public attributes ``client`` (the :class:`BulletClient`), ``client_id``, ``robot``,
    ``ground``, ``joint_index`` (name → index) and ``wheels`` are there for tests and tools.
    """

    def __init__(
        self,
        *,
        dt: float = 0.01,
        physics_rate: float | None = None,
        contact_model: str = SCHEMA_DEFAULT.contact_model,
        slip_compliance_longitudinal: float = SCHEMA_DEFAULT.slip_compliance_longitudinal,
        slip_compliance_lateral: float = SCHEMA_DEFAULT.slip_compliance_lateral,
        ground_incline: float = 0.0,
        friction_patches: Sequence[float] = (),
        tow_force: float = 0.0,
        payload_mass: float = 0.0,
        lateral_friction: float = SCHEMA_DEFAULT.lateral_friction,
        spinning_friction: float = 0.0,
        rolling_friction: float = 0.0,
        anisotropic_friction: Sequence[float] = SCHEMA_DEFAULT.anisotropic_friction,
        mu: float | None = None,
        mu2: float | None = None,
        effort_limit: float = SCHEMA_DEFAULT.effort_limit,
        measurement_noise_std: Sequence[float] = SCHEMA_DEFAULT.measurement_noise_std,
        rng: np.random.Generator | None = None,
        initial_pose: Sequence[float] = (0.0, 0.0, 0.0),
        torso_times: Sequence[float] = (0.0,),
        torso_values: Sequence[float] = (0.0,),
        arm_times: Sequence[float] = (0.0,),
        arm_values: Sequence[float] = (0.0,),
        urdf_path: str | Path | None = None,
        gui: bool = False,
        num_solver_iterations: int | None = None,
        solver_residual_threshold: float = SOLVER_RESIDUAL_THRESHOLD,
        settle_time: float = SETTLE_TIME,
        internal_substeps: bool | None = None,
        rigid_upper_body: bool | None = None,
    ) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        self._set_contact(
            dt,
            physics_rate,
            contact_model,
            internal_substeps,
            (
                slip_compliance_longitudinal,
                slip_compliance_lateral,
                ground_incline,
                friction_patches,
                tow_force,
                payload_mass,
                spinning_friction,
            ),
        )
        friction = wheel_friction(
            lateral_friction,
            spinning_friction,
            rolling_friction,
            anisotropic_friction,
            mu,
            mu2,
            contact_model == "creep",
            self.compliance_lat,
        )
        self.friction, self.mu2_ratio = friction.mu, friction.mu2_ratio
        self.anisotropic_friction, self.rolling_friction = friction.anisotropic, friction.rolling
        self._set_sensing(effort_limit, measurement_noise_std, rng, initial_pose)
        self._set_body(torso_times, torso_values, arm_times, arm_values, urdf_path, rigid_upper_body)
        if num_solver_iterations is None:
            num_solver_iterations = CREEP_SOLVER_ITERATIONS if contact_model == "creep" else NUM_SOLVER_ITERATIONS
        self.num_solver_iterations = int(num_solver_iterations)
        self.solver_residual_threshold = float(solver_residual_threshold)
        self.settle_time = float(settle_time)
        self._connect(gui)

    def _connect(self, gui: bool) -> None:
        """A PyBullet client of its own (``gui``: with a window); the world is built at :meth:`reset`."""
        self.gui = bool(gui)
        self.client = bullet_world.connect(self.gui)
        self.client_id = self.client._client
        self.robot = -1
        self.ground = -1
        self.joint_index: dict[str, int] = {}
        self.wheels: list[int] = []
        self._closed = False
        self._built = False
        # The world as read after the last sub-step of advance (wheel link states, contact
        # points), None when it must be read afresh: anything else that moves the world clears it.
        self._after_step: tuple[Sequence[tuple], Sequence[tuple]] | None = None
        self.t = 0.0

    def _set_contact(
        self,
        dt: float,
        physics_rate: float | None,
        contact_model: str,
        internal_substeps: bool | None,
        terrain_args: tuple,
    ) -> None:
        """Contact model, terrain and load (:meth:`_set_terrain`), physics rate and sub-stepping."""
        if contact_model not in CONTACT_MODELS:
            raise ValueError(f"contact_model must be one of {', '.join(CONTACT_MODELS)}, got {contact_model!r}")
        self.contact_model = contact_model
        creep = contact_model == "creep"
        if physics_rate is None or physics_rate == 0:
            physics_rate = CREEP_PHYSICS_RATE if creep else 1000.0
        self._set_terrain(*terrain_args)
        if not (math.isfinite(physics_rate) and physics_rate > 0):
            raise ValueError(f"physics_rate must be a positive rate in Hz, got {physics_rate!r}")
        sub = physics_rate * dt
        if abs(sub - round(sub)) > 1e-9 or round(sub) < 1:
            raise ValueError(
                f"physics_rate {physics_rate:g} Hz must be an integer multiple of the control rate 1/dt = {1 / dt:g} Hz"
            )
        self.dt = float(dt)
        self.physics_rate = float(physics_rate)
        self.substeps = int(round(sub))
        self.physics_dt = self.dt / self.substeps
        exact = bullet_world.substeps_exact(self.dt, self.substeps)
        if internal_substeps and not exact:
            raise ValueError(f"dt = {dt!r} s cannot be split into {self.substeps} exact Bullet sub-steps")
        if internal_substeps and self.substep_forces:
            raise ValueError("internal_substeps: the creep contact, tow and spin friction need explicit sub-steps")
        exact = exact and not self.substep_forces
        self.internal_substeps = exact if internal_substeps is None else bool(internal_substeps)

    def _set_sensing(
        self,
        effort_limit: float,
        measurement_noise_std: Sequence[float],
        rng: np.random.Generator | None,
        initial_pose: Sequence[float],
    ) -> None:
        """Torque limit (N·m), measurement noise (σ of x, y, θ, ω_L, ω_R), noise generator, start pose."""
        if not (math.isfinite(effort_limit) and effort_limit > 0):
            raise ValueError(f"effort_limit must be a positive torque in N·m, got {effort_limit!r}")
        self.effort_limit = float(effort_limit)
        std = np.asarray(measurement_noise_std, dtype=float).ravel()
        if std.shape != (5,) or not np.all(np.isfinite(std)) or np.any(std < 0):
            raise ValueError(f"measurement_noise_std must be 5 numbers ≥ 0, got {measurement_noise_std!r}")
        self.noise_std = std
        self.rng = rng if rng is not None else np.random.default_rng(0)
        pose0 = np.asarray(initial_pose, dtype=float).ravel()
        if pose0.shape != (3,) or not np.all(np.isfinite(pose0)):
            raise ValueError(f"initial_pose must be 3 finite numbers (x, y, θ), got {initial_pose!r}")
        self.initial_pose = pose0

    def _set_body(
        self,
        torso_times: Sequence[float],
        torso_values: Sequence[float],
        arm_times: Sequence[float],
        arm_values: Sequence[float],
        urdf_path: str | Path | None,
        rigid_upper_body: bool | None,
    ) -> None:
        """Torso (m) and arm (rad) profiles, the URDF, and the frozen upper body when they stay still."""
        self.torso_profile = joint_profile(torso_times, torso_values, "torso_height")
        if np.any(self.torso_profile[1] < 0) or np.any(self.torso_profile[1] > 0.35):
            raise ValueError(f"torso_height.values must lie in [0, 0.35] m, got {list(torso_values)}")
        self.arm_profile = joint_profile(arm_times, arm_values, "arm_swing")
        self.urdf_path = Path(urdf_path) if urdf_path else default_urdf_path()
        if not self.urdf_path.is_file():
            raise ValueError(f"{self.urdf_path}: no such URDF file")
        self.base_params = robot_params_from_urdf(self.urdf_path)  # r, b; ValueError on a bad URDF
        still = bool(np.all(self.torso_profile[1] == self.torso_profile[1][0])) and bool(
            np.all(self.arm_profile[1] == self.arm_profile[1][0])
        )
        if rigid_upper_body and not still:
            raise ValueError("rigid_upper_body needs constant torso_height and arm_swing profiles")
        self.rigid_upper_body = still if rigid_upper_body is None else bool(rigid_upper_body)
        self._tmpdir: tempfile.TemporaryDirectory[str] | None = None
        self._sim_urdf = self.urdf_path
        if self.rigid_upper_body:
            self._tmpdir, self._sim_urdf = frozen_urdf_file(
                self.urdf_path, float(self.torso_profile[1][0]), float(self.arm_profile[1][0])
            )

    def _set_terrain(
        self,
        compliance_long: float,
        compliance_lat: float,
        incline: float,
        patches: Sequence[float],
        tow: float,
        payload: float,
        spinning: float,
    ) -> None:
        """Validate and keep the contact, terrain and load settings (see :mod:`.terrain`)."""
        checks = (
            ("slip_compliance_longitudinal", compliance_long, compliance_long > 0),
            ("slip_compliance_lateral", compliance_lat, compliance_lat >= 0),
            ("ground_incline", incline, abs(incline) < 0.5 * math.pi),
            ("tow_force", tow, tow >= 0),
            ("payload_mass", payload, payload >= 0),
            ("spinning_friction", spinning, spinning >= 0),
        )
        for name, value, ok in checks:
            if not (math.isfinite(value) and ok):
                raise ValueError(f"{name}: {value!r} is out of range")
        self.compliance_long, self.compliance_lat = float(compliance_long), float(compliance_lat)
        self.ground_incline, self.tow_force, self.payload_mass = float(incline), float(tow), float(payload)
        self.spinning_friction = float(spinning)
        self.patches = terrain.parse_patches(patches)
        self.substep_forces = (
            self.contact_model == "creep" or self.compliance_lat > 0 or self.tow_force > 0 or self.spinning_friction > 0
        )  # rolling_friction: Bullet's (coulomb) or contact.py's (creep, which steps explicitly anyway)

    def grip(self, k: int, x: float, y: float) -> WheelGrip:
        """Friction of wheel ``k`` at the ground point (x, y), m: the patch's, else the plant's."""
        patch = terrain.patch_at(self.patches, x, y) if self.patches else None
        if patch is None:
            return self._grip_default
        return WheelGrip(patch.mu, patch.mu * self.mu2_ratio, patch.compliance, self.compliance_lat)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_config(cls, plant_section: dict[str, Any], dt: float, rng: np.random.Generator) -> BulletPlant:
        """Build from the merged ``plant`` section of :func:`slip_ukf_ros.base.config.load_config`,
        read as its typed record (:mod:`slip_ukf_ros.base.settings`: what the section lacks takes the
        schema's default) with the shared ``urdf`` (empty: the packaged URDF)."""
        p, urdf = section_settings("plant", plant_section), section_settings("shared", plant_section).urdf
        return cls(
            dt=dt,
            rng=rng,
            **same_named(cls, p),
            **body_arguments(p, urdf),
        )

    # ------------------------------------------------------------------ Plant protocol
    def reset(self) -> PlantSample:
        """Rebuild the world with the robot at ``initial_pose``; return the sample at t = 0.

        The robot is first left ``settle_time`` seconds under zero torque so that the contacts
        and the caster compliance reach equilibrium, then moved (height, roll and pitch kept) to
        the exact initial x, y, θ; that time is not counted.
        """
        self._check_open()
        self._build()
        for _ in range(int(round(self.settle_time / self.dt))):
            self.advance([0.0, 0.0])
        pos, R, _, _ = self._link_pose()
        bullet_world.place_at_initial_pose(
            self.client,
            self.robot,
            self.wheels,
            (pos, R),
            initial_pose=self.initial_pose,
            inertial_pos=self._inertial_pos,
            inertial_rot=self._inertial_rot,
        )
        self._after_step = None  # moved: read afresh
        self.t = 0.0
        self._theta: float | None = None
        self._model_key: tuple[float, float] | None = None
        self._model: RobotParams = self.base_params
        self.applied_torque = (0.0, 0.0)
        return self.sense()

    def step(self, axle_torque: np.ndarray) -> PlantSample:
        """Hold ``axle_torque = (τ_L, τ_R)`` (N·m, clamped to ±effort_limit) for one ``dt``."""
        self._check_open()
        if not self._built:
            raise RuntimeError("BulletPlant.step() before reset()")
        forces = list(clamped_axle_torques(axle_torque, self.effort_limit))
        self.applied_torque = (forces[0], forces[1])
        self.advance(forces)
        self.t += self.dt
        self._command_servos(self.t)
        return self.sense()

    def advance(self, forces: list[float]) -> None:
        """Advance one control period with the wheel torques applied on every physics sub-step.

        Bullet keeps a TORQUE_CONTROL torque until the end of a stepSimulation call and then
        clears it. With internal sub-stepping one call runs all ``substeps`` sub-steps under the
        torque; otherwise the torque is sent again before each single-sub-step call. Both give
        bit-identical trajectories (test_bullet_plant checks it). With forces of our own each
        sub-step (creep, tow, spin) the world is read once after each step (wheel link states,
        contact points) and that read serves the next sub-step's contact forces, the friction
        patches and the sensing of the control step (:attr:`_after_step`).
        """
        if self.internal_substeps:
            self._after_step = None
            self._p_torque(forces=forces)
            self._p_step()
        elif self.substep_forces:
            links = self._wheel_links()
            self._after_step = None
            self._update_patch_friction(links)
            apply, torque, step = self.contact.apply, self._p_torque, self._p_step
            read_links, read_contacts = self._p_wheel_links, self._p_contacts
            tow = self.tow_force > 0
            for _ in range(self.substeps):
                apply(forces, links)
                if tow:
                    self._apply_tow()
                torque(forces=forces)
                step()
                links, contacts = read_links(), read_contacts()
                self.contact.normal = self._wheel_normal_forces(contacts)
            self._after_step = (links, contacts)
        else:
            self._after_step = None
            for _ in range(self.substeps):
                self._p_torque(forces=forces)
                self._p_step()

    def _apply_tow(self) -> None:
        """The tow force (:func:`terrain.tow_force`, N) at the base COM, for the next sub-step."""
        (px, py, pz), _ = self._p_base_pose()
        (vx, vy, _), _ = self._p_base_vel()
        self._p_force(terrain.tow_force(self.tow_force, vx, vy), [px, py, pz])

    def _update_patch_friction(self, links: Sequence[tuple]) -> None:
        """Bullet's (sideways, or coulomb) friction of each wheel follows the patch it stands on."""
        if not self.patches:
            return
        for k, ls in enumerate(links):
            mu = self.grip(k, ls[4][0], ls[4][1]).mu
            if mu != self._patch_mu[k]:
                self._patch_mu[k] = mu
                pybullet.changeDynamics(self.robot, self.wheels[k], lateralFriction=mu, physicsClientId=self.client_id)

    def close(self) -> None:
        """Disconnect the physics client and remove the generated URDF (idempotent)."""
        if not self._closed:
            self._closed = True
            try:
                self.client.disconnect()
            except pybullet.error:
                pass
            if self._tmpdir is not None:
                self._tmpdir.cleanup()
                self._tmpdir = None
