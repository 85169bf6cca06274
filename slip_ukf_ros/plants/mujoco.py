"""MuJoCo plant: the TIAGo-like robot on MuJoCo's own soft contact, with measured true slip.

``plant.backend: mujoco``. A physics engine whose contact nobody here wrote: MuJoCo's soft
constraints with an elliptic friction cone, no traction law of ours on top (the PyBullet creep
plant applies Gazebo WheelSlip's law itself). The world (:mod:`.mujoco_model`): the URDF as
MuJoCo reads it on a floor plane, a free base, wheels driven by axle torques (N·m, clamped to
``effort_limit`` as on PyBullet), the torso and arm on position servos following their profiles
(or frozen into the base when they stay still, as on PyBullet). The friction mapping and its
limits: :mod:`.mujoco_friction`. Terrain and load: ``ground_incline`` tilts gravity (the pose stays
planar, :mod:`.terrain`), ``friction_patches`` change the wheel pair's μ under each wheel every
control step (MuJoCo's patches carry μ only), ``tow_force`` pulls the base at its centre of mass
every physics step, ``payload_mass`` is added to the base link. Sensing: :mod:`.mujoco_sensing`.
Measurements and what was found: docs/mujoco_plant.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from slip_ukf_ros.base.inertia import robot_params_from_urdf
from slip_ukf_ros.base.resources import default_urdf_path
from slip_ukf_ros.base.settings import same_named, section_settings
from slip_ukf_ros.plants import terrain
from slip_ukf_ros.plants.base import ClosablePlant, PlantSample, body_arguments, clamped_axle_torques
from slip_ukf_ros.plants.frozen_urdf import ARM_JOINT, TORSO_JOINT, joint_profile, profile_at, rigid_upper_body_urdf
from slip_ukf_ros.plants.mujoco_friction import DEFAULT_SOLIMP, DEFAULT_SOLREF, wheel_contact
from slip_ukf_ros.plants.mujoco_model import build_world, mujoco
from slip_ukf_ros.plants.mujoco_sensing import MujocoSensing

PHYSICS_RATE = 500.0  # Hz, the default physics step rate (2 ms)
SETTLE_TIME = 0.2  # s of zero-torque physics before t = 0 (contacts settle)


class MujocoPlant(MujocoSensing, ClosablePlant):
    """The TIAGo-like robot in MuJoCo, stepped at ``dt`` with wheel axle torques (N·m).

    Implements the :class:`slip_ukf_ros.plants.base.Plant` protocol. Public attributes ``world``
    (:class:`~slip_ukf_ros.plants.mujoco_model.World`: the model and its ids), ``data`` (the
    ``mujoco.MjData``) and ``contact`` (the wheel pair's settings) are there for tests and tools.
    """

    def __init__(
        self,
        *,
        dt: float = 0.01,
        physics_rate: float | None = None,
        ground_incline: float = 0.0,
        friction_patches: Sequence[float] = (),
        tow_force: float = 0.0,
        payload_mass: float = 0.0,
        lateral_friction: float = 1.0,
        spinning_friction: float = 0.0,
        rolling_friction: float = 0.0,
        mu: float | None = None,
        mu2: float | None = None,
        solref: Sequence[float] = DEFAULT_SOLREF,
        solimp: Sequence[float] = DEFAULT_SOLIMP,
        solref_friction: Sequence[float] = (0.0, 0.0),
        cone: str = "elliptic",
        effort_limit: float = 6.0,
        measurement_noise_std: Sequence[float] = (math.sqrt(1e-5),) * 5,
        rng: np.random.Generator | None = None,
        initial_pose: Sequence[float] = (0.0, 0.0, 0.0),
        torso_times: Sequence[float] = (0.0,),
        torso_values: Sequence[float] = (0.0,),
        arm_times: Sequence[float] = (0.0,),
        arm_values: Sequence[float] = (0.0,),
        urdf_path: str | Path | None = None,
        settle_time: float = SETTLE_TIME,
    ) -> None:
        self._set_rates(dt, physics_rate)
        self._set_terrain(ground_incline, tow_force, payload_mass, effort_limit, friction_patches)
        self.contact = wheel_contact(
            lateral_friction, spinning_friction, rolling_friction, mu, mu2, solref, solimp, solref_friction, cone
        )
        self._set_sensing(measurement_noise_std, rng, initial_pose)
        self.torso_profile = joint_profile(torso_times, torso_values, "torso_height")
        self.arm_profile = joint_profile(arm_times, arm_values, "arm_swing")
        self.urdf_path = Path(urdf_path) if urdf_path else default_urdf_path()
        if not self.urdf_path.is_file():
            raise ValueError(f"{self.urdf_path}: no such URDF file")
        self.base_params = robot_params_from_urdf(self.urdf_path)
        self.rigid_upper_body = all(bool(np.all(p[1] == p[1][0])) for p in (self.torso_profile, self.arm_profile))
        self.settle_time = float(settle_time)
        self.world = build_world(
            self._urdf_text(),
            self.contact,
            physics_dt=self.dt / self.substeps,
            wheel_radius=self.base_params.r,
            incline=self.ground_incline,
            payload_mass=self.payload_mass,
            effort_limit=self.effort_limit,
        )
        self.data = mujoco.MjData(self.world.model)
        self._vel6 = np.zeros(6)
        self._gravity = tuple(self.world.model.opt.gravity.tolist())  # m/s², world
        self._wheel_slot = {g: k for k, g in enumerate(self.world.wheel_geoms)}
        self._patch_mu: list[float | None] = [None, None]
        self._closed = False
        self._built = False
        self.t = 0.0

    def _set_rates(self, dt: float, physics_rate: float | None) -> None:
        """Control period ``dt`` (s) and physics rate (Hz, 0/None: :data:`PHYSICS_RATE`), a multiple of 1/dt."""
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        rate = PHYSICS_RATE if not physics_rate else float(physics_rate)
        sub = rate * dt
        if not math.isfinite(rate) or rate <= 0 or abs(sub - round(sub)) > 1e-9 or round(sub) < 1:
            raise ValueError(f"physics_rate {rate:g} Hz must be an integer multiple of the control rate 1/dt")
        self.dt, self.physics_rate, self.substeps = float(dt), rate, int(round(sub))

    def _set_terrain(
        self, incline: float, tow: float, payload: float, effort_limit: float, patches: Sequence[float]
    ) -> None:
        """Incline (rad), tow (N), payload (kg), torque limit (N·m), friction patches (:mod:`.terrain`)."""
        checks = (
            ("ground_incline", incline, abs(incline) < 0.5 * math.pi),
            ("tow_force", tow, tow >= 0),
            ("payload_mass", payload, payload >= 0),
            ("effort_limit", effort_limit, effort_limit > 0),
        )
        for name, value, ok in checks:
            if not (math.isfinite(value) and ok):
                raise ValueError(f"{name}: {value!r} is out of range")
        self.ground_incline, self.tow_force = float(incline), float(tow)
        self.payload_mass, self.effort_limit = float(payload), float(effort_limit)
        self.patches = terrain.parse_patches(patches)

    def _set_sensing(
        self, noise_std: Sequence[float], rng: np.random.Generator | None, initial_pose: Sequence[float]
    ) -> None:
        """Measurement noise (σ of x, y, θ, ω_L, ω_R), its generator and the start pose (m, m, rad)."""
        std = np.asarray(noise_std, dtype=float).ravel()
        if std.shape != (5,) or not np.all(np.isfinite(std)) or np.any(std < 0):
            raise ValueError(f"measurement_noise_std must be 5 numbers ≥ 0, got {noise_std!r}")
        self.noise_std = std
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.initial_pose = np.asarray(initial_pose, dtype=float).ravel()
        if self.initial_pose.shape != (3,) or not np.all(np.isfinite(self.initial_pose)):
            raise ValueError(f"initial_pose must be 3 finite numbers (x, y, θ), got {initial_pose!r}")

    def _urdf_text(self) -> str:
        """The URDF to simulate: the file, or with torso and arm frozen where their profiles are constant."""
        if not self.rigid_upper_body:
            return self.urdf_path.read_text()
        from slip_ukf_ros.base import inertia

        names = inertia.load(self.urdf_path).model
        q = {TORSO_JOINT: float(self.torso_profile[1][0]), ARM_JOINT: float(self.arm_profile[1][0])}
        return rigid_upper_body_urdf(self.urdf_path, {k: v for k, v in q.items() if names.existJointName(k)})

    @classmethod
    def from_config(cls, plant_section: dict[str, Any], dt: float, rng: np.random.Generator) -> MujocoPlant:
        """Build from the merged ``plant`` section of :func:`slip_ukf_ros.base.config.load_config`."""
        p, urdf = section_settings("plant", plant_section), section_settings("shared", plant_section).urdf
        m = p.mujoco  # the mujoco-only parameters
        return cls(
            dt=dt,
            rng=rng,
            **same_named(cls, p),
            solref=m.mujoco_solref,
            solimp=m.mujoco_solimp,
            solref_friction=m.mujoco_solref_friction,
            cone=m.mujoco_cone,
            **body_arguments(p, urdf),
        )

    # ------------------------------------------------------------------ Plant protocol
    def reset(self) -> PlantSample:
        """Robot at ``initial_pose`` after ``settle_time`` s of zero torque (height, roll, pitch
        kept; x, y, θ put back exactly, velocities zeroed); return the sample at t = 0."""
        self._check_open()
        m, d, w = self.world.model, self.data, self.world
        mujoco.mj_resetData(m, d)
        x0, y0, th0 = (float(v) for v in self.initial_pose)
        q = w.qpos_base
        d.qpos[q : q + 3] = (x0, y0, self.base_params.r)
        d.qpos[q + 3 : q + 7] = (math.cos(0.5 * th0), 0.0, 0.0, math.sin(0.5 * th0))
        self._command_servos(0.0)
        for joint, profile in ((w.torso_qpos, self.torso_profile), (w.arm_qpos, self.arm_profile)):
            if joint is not None:
                d.qpos[joint] = profile_at(0.0, *profile)[0]
        self._built = True
        self.applied_torque = (0.0, 0.0)
        for _ in range(int(round(self.settle_time / self.dt))):
            self.advance(0.0, 0.0)
        self._place_at_initial_pose()
        mujoco.mj_forward(m, d)
        self.t = 0.0
        self._theta: float | None = None
        self._model_key: tuple[float, float] | None = None
        self._model = self.base_params
        return self.sense()

    def _place_at_initial_pose(self) -> None:
        """The settled base moved to the exact initial x, y, θ (a turn about the world vertical)."""
        d, q = self.data, self.world.qpos_base
        x0, y0, th0 = (float(v) for v in self.initial_pose)
        quat = np.array(d.qpos[q + 3 : q + 7])
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, quat)
        turn = th0 - math.atan2(R[3], R[0])
        spin = np.array((math.cos(0.5 * turn), 0.0, 0.0, math.sin(0.5 * turn)))
        out = np.zeros(4)
        mujoco.mju_mulQuat(out, spin, quat)
        d.qpos[q : q + 2] = (x0, y0)
        d.qpos[q + 3 : q + 7] = out
        d.qvel[:] = 0.0
        d.qacc_warmstart[:] = 0.0

    def step(self, axle_torque: np.ndarray) -> PlantSample:
        """Hold ``axle_torque = (τ_L, τ_R)`` (N·m, clamped to ±effort_limit) for one ``dt``."""
        self._check_open()
        if not self._built:
            raise RuntimeError("MujocoPlant.step() before reset()")
        self.applied_torque = clamped_axle_torques(axle_torque, self.effort_limit)
        self.advance(*self.applied_torque)
        if not np.all(np.isfinite(self.data.qpos)):
            raise FloatingPointError(f"MuJoCo state became non-finite at t = {self.t + self.dt:.3f} s")
        self.t += self.dt
        self._command_servos(self.t)
        return self.sense()

    def advance(self, tau_l: float, tau_r: float) -> None:
        """One control period: the wheel torques held over ``substeps`` physics steps; the patch μ
        under each wheel set first, the tow force renewed every physics step."""
        m, d, w = self.world.model, self.data, self.world
        d.ctrl[w.wheel_actuators[0]] = tau_l
        d.ctrl[w.wheel_actuators[1]] = tau_r
        if self.patches:
            self._update_patch_friction()
        if self.tow_force == 0.0:
            mujoco.mj_step(m, d, self.substeps)
            return
        base = w.base_body
        for _ in range(self.substeps):
            vel = d.qvel[w.dof_base : w.dof_base + 2]  # world velocity of base_link's origin
            d.xfrc_applied[base, 0:3] = terrain.tow_force(self.tow_force, float(vel[0]), float(vel[1]))
            mujoco.mj_step(m, d)

    def _update_patch_friction(self) -> None:
        """The wheel pair's μ follows the patch under the wheel centre (the plant's μ elsewhere)."""
        m, d = self.world.model, self.data
        for k, body in enumerate(self.world.wheel_bodies):
            x, y = float(d.xpos[body][0]), float(d.xpos[body][1])
            patch = terrain.patch_at(self.patches, x, y)
            mu = self.contact.mu if patch is None else patch.mu
            if mu != self._patch_mu[k]:
                self._patch_mu[k] = mu
                m.pair_friction[self.world.wheel_pairs[k]] = self.contact.with_mu(max(mu, mujoco.mjMINMU))

    def _command_servos(self, t: float) -> None:
        """Torso and arm servo targets at ``t`` (their profiles)."""
        w, d = self.world, self.data
        if w.torso_actuator is not None:
            d.ctrl[w.torso_actuator] = profile_at(t, *self.torso_profile)[0]
        if w.arm_actuator is not None:
            d.ctrl[w.arm_actuator] = profile_at(t, *self.arm_profile)[0]

    def close(self) -> None:
        """Release the model and data (idempotent)."""
        self._closed = True
