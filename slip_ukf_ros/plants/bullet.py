"""PyBullet plant: a TIAGo-like robot with torque-driven wheels and measured true slip.

Placeholder docstring, rewritten below once the measurements are in.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pybullet
from pybullet_utils import bullet_client

from slip_ukf_ros.core.model import RobotParams, wrap_angle
from slip_ukf_ros.plants.base import PlantSample
from slip_ukf_ros.plants.inertia import robot_params_from_urdf

WHEEL_JOINTS = ("wheel_left_joint", "wheel_right_joint")
TORSO_JOINT = "torso_lift_joint"
ARM_JOINT = "arm_swing_joint"
CASTER_PREFIX = "caster_"

GRAVITY = 9.81  # m/s²
SLIP_SPEED_FLOOR = 0.01  # m/s: below max(|rω|, |v|) the slip ratio is masked
NUM_SOLVER_ITERATIONS = 50
CASTER_STIFFNESS = 3.0e4  # N/m per caster contact
CASTER_DAMPING = 2.0e3  # N·s/m per caster contact
MAX_WHEEL_SPEED = 500.0  # rad/s: Bullet's joint-velocity clamp (its default 100 rad/s would cap spin)
TORSO_FORCE = 2000.0  # N, torso lift position servo
ARM_TORQUE = 200.0  # N·m, arm swing position servo
SETTLE_TIME = 0.2  # s of zero-torque physics before t = 0 (contacts and caster springs settle)


def default_urdf_path() -> Path:
    """The packaged TIAGo-like URDF: the source tree's ``urdf/`` or an installed ``share/`` copy."""
    here = Path(__file__).resolve().parents[2] / "urdf" / "tiago_like.urdf"
    if here.is_file():
        return here
    shared = Path(sys.prefix) / "share" / "slip_ukf_ros" / "urdf" / "tiago_like.urdf"
    return shared if shared.is_file() else here


def _profile(times: Sequence[float], values: Sequence[float], name: str) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(times, dtype=float).ravel()
    v = np.asarray(values, dtype=float).ravel()
    if t.size == 0 or t.size != v.size:
        raise ValueError(f"{name}: times and values must be non-empty and of equal length, got {t.size} and {v.size}")
    if np.any(np.diff(t) < 0) or not np.all(np.isfinite(t)) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name}: times must be finite and non-decreasing, values finite")
    return t, v


def _interp(t: float, times: np.ndarray, values: np.ndarray) -> tuple[float, float]:
    """Piecewise-linear profile value and slope at ``t`` (held constant outside the breakpoints)."""
    value = float(np.interp(t, times, values))
    k = int(np.searchsorted(times, t, side="right"))
    if 0 < k < times.size and times[k] > times[k - 1]:
        slope = float((values[k] - values[k - 1]) / (times[k] - times[k - 1]))
    else:
        slope = 0.0
    return value, slope


class BulletPlant:
    """The TIAGo-like robot in PyBullet, stepped at ``dt`` with wheel axle torques (N·m).

    Implements the :class:`slip_ukf_ros.plants.base.Plant` protocol. Every instance owns its own
    physics client (DIRECT, or GUI when ``gui=True``); nothing touches PyBullet's global state.
    Public attributes ``client`` (the :class:`BulletClient`), ``client_id``, ``robot``,
    ``ground`` and ``joint_index`` (name → index) are there for tests and tools.
    """

    def __init__(
        self,
        *,
        dt: float = 0.01,
        physics_rate: float = 1000.0,
        lateral_friction: float = 1.0,
        spinning_friction: float = 0.0,
        rolling_friction: float = 0.0,
        anisotropic_friction: Sequence[float] = (1.0, 1.0, 1.0),
        mu: float | None = None,
        mu2: float | None = None,
        effort_limit: float = 6.0,
        measurement_noise_std: Sequence[float] = (math.sqrt(1e-5),) * 5,
        rng: np.random.Generator | None = None,
        initial_pose: Sequence[float] = (0.0, 0.0, 0.0),
        torso_times: Sequence[float] = (0.0,),
        torso_values: Sequence[float] = (0.0,),
        arm_times: Sequence[float] = (0.0,),
        arm_values: Sequence[float] = (0.0,),
        urdf_path: str | Path | None = None,
        gui: bool = False,
        num_solver_iterations: int = NUM_SOLVER_ITERATIONS,
        settle_time: float = SETTLE_TIME,
    ) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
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

        for name, value in (
            ("lateral_friction", lateral_friction),
            ("spinning_friction", spinning_friction),
            ("rolling_friction", rolling_friction),
        ):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number ≥ 0, got {value!r}")
        aniso = [float(a) for a in anisotropic_friction]
        if len(aniso) != 3 or not all(math.isfinite(a) and a >= 0 for a in aniso):
            raise ValueError(f"anisotropic_friction must be 3 numbers ≥ 0, got {anisotropic_friction!r}")
        mu = None if mu is None or mu < 0 else float(mu)
        mu2 = None if mu2 is None or mu2 < 0 else float(mu2)
        self.friction = float(mu) if mu is not None else float(lateral_friction)
        if mu2 is not None:
            if self.friction <= 0:
                raise ValueError(f"mu2 = {mu2:g} needs a positive μ (lateral friction), got {self.friction:g}")
            aniso[1] = mu2 / self.friction
        self.anisotropic_friction = tuple(aniso)
        self.spinning_friction = float(spinning_friction)
        self.rolling_friction = float(rolling_friction)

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
        self.torso_profile = _profile(torso_times, torso_values, "torso_height")
        if np.any(self.torso_profile[1] < 0) or np.any(self.torso_profile[1] > 0.35):
            raise ValueError(f"torso_height.values must lie in [0, 0.35] m, got {list(torso_values)}")
        self.arm_profile = _profile(arm_times, arm_values, "arm_swing")
        self.urdf_path = Path(urdf_path) if urdf_path else default_urdf_path()
        if not self.urdf_path.is_file():
            raise ValueError(f"{self.urdf_path}: no such URDF file")
        self.base_params = robot_params_from_urdf(self.urdf_path)  # r, b; raises ValueError on a bad URDF
        self.num_solver_iterations = int(num_solver_iterations)
        self.settle_time = float(settle_time)
        self.gui = bool(gui)

        self.client = bullet_client.BulletClient(pybullet.GUI if self.gui else pybullet.DIRECT)
        self.client_id = self.client._client
        self.robot = -1
        self.ground = -1
        self.joint_index: dict[str, int] = {}
        self._closed = False
        self.t = 0.0
        self._built = False

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_config(cls, plant_section: dict[str, Any], dt: float, rng: np.random.Generator) -> "BulletPlant":
        """Build from the merged ``plant`` section of :func:`slip_ukf_ros.config.load_config`."""
        p = plant_section
        return cls(
            dt=dt,
            physics_rate=p["physics_rate"],
            lateral_friction=p["lateral_friction"],
            spinning_friction=p["spinning_friction"],
            rolling_friction=p["rolling_friction"],
            anisotropic_friction=p["anisotropic_friction"],
            mu=p.get("mu", -1.0),
            mu2=p.get("mu2", -1.0),
            effort_limit=p["effort_limit"],
            measurement_noise_std=p["measurement_noise_std"],
            rng=rng,
            initial_pose=p["initial_pose"],
            torso_times=p["torso_height.times"],
            torso_values=p["torso_height.values"],
            arm_times=p.get("arm_swing.times", [0.0]),
            arm_values=p.get("arm_swing.values", [0.0]),
            urdf_path=p.get("urdf") or None,
            gui=p.get("gui", False),
        )

    def _build(self) -> None:
        """(Re)create the world: ground, robot, friction, motors. Called by :meth:`reset`."""
        c = self.client
        c.resetSimulation()
        c.setGravity(0.0, 0.0, -GRAVITY)
        c.setPhysicsEngineParameter(
            fixedTimeStep=self.physics_dt,
            numSubSteps=0,
            numSolverIterations=self.num_solver_iterations,
            enableConeFriction=0,
            deterministicOverlappingPairs=1,
        )
        plane = c.createCollisionShape(pybullet.GEOM_PLANE)
        self.ground = c.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=plane)
        c.changeDynamics(self.ground, -1, lateralFriction=1.0, spinningFriction=0.0, rollingFriction=0.0, restitution=0.0)

        r = self.base_params.r
        x0, y0, th0 = self.initial_pose
        self.robot = c.loadURDF(
            str(self.urdf_path),
            basePosition=[x0, y0, r],
            baseOrientation=c.getQuaternionFromEuler([0.0, 0.0, th0]),
            flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
        )
        rb = self.robot
        self.joint_index = {}
        movable = []
        casters = []
        for j in range(c.getNumJoints(rb)):
            info = c.getJointInfo(rb, j)
            name = info[1].decode()
            self.joint_index[name] = j
            if info[2] != pybullet.JOINT_FIXED:
                movable.append(j)
            if info[12].decode().startswith(CASTER_PREFIX):
                casters.append(j)
        missing = [n for n in (*WHEEL_JOINTS, TORSO_JOINT) if n not in self.joint_index]
        if missing:
            raise ValueError(f"{self.urdf_path}: missing joints {missing}")
        self.wheels = [self.joint_index[n] for n in WHEEL_JOINTS]
        self.torso = self.joint_index[TORSO_JOINT]
        self.arm = self.joint_index.get(ARM_JOINT)
        self.casters = casters

        # Free dynamics: no default velocity motors, no artificial damping.
        c.setJointMotorControlArray(rb, movable, pybullet.VELOCITY_CONTROL, forces=[0.0] * len(movable))
        for link in [-1, *range(c.getNumJoints(rb))]:
            c.changeDynamics(rb, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0, restitution=0.0)
        for w in self.wheels:
            c.changeDynamics(
                rb,
                w,
                lateralFriction=self.friction,
                spinningFriction=self.spinning_friction,
                rollingFriction=self.rolling_friction,
                anisotropicFriction=list(self.anisotropic_friction),
                maxJointVelocity=MAX_WHEEL_SPEED,
            )
        for k in casters:
            c.changeDynamics(
                rb,
                k,
                lateralFriction=0.0,
                spinningFriction=0.0,
                rollingFriction=0.0,
                contactStiffness=CASTER_STIFFNESS,
                contactDamping=CASTER_DAMPING,
            )

        # Torso and arm at their profile start, held by position servos.
        torso0, _ = _interp(0.0, *self.torso_profile)
        c.resetJointState(rb, self.torso, torso0, 0.0)
        if self.arm is not None:
            arm0, _ = _interp(0.0, *self.arm_profile)
            c.resetJointState(rb, self.arm, arm0, 0.0)
        self._command_servos(0.0)

        info = c.getDynamicsInfo(rb, -1)
        self._inertial_inv = c.invertTransform(info[3], info[4])  # base COM frame → base_link
        self._built = True

        # Hot-path calls bound once: no BulletClient.__getattr__ per physics sub-step.
        cid = self.client_id
        self._p_step = lambda: pybullet.stepSimulation(physicsClientId=cid)
        self._p_torque = lambda forces: pybullet.setJointMotorControlArray(
            rb, self.wheels, pybullet.TORQUE_CONTROL, forces=forces, physicsClientId=cid
        )

    def _command_servos(self, t: float) -> None:
        """Torso (and arm) position servos follow their profiles (target and slope at ``t``)."""
        c = self.client
        h, dh = _interp(t, *self.torso_profile)
        c.setJointMotorControl2(
            self.robot, self.torso, pybullet.POSITION_CONTROL, targetPosition=h, targetVelocity=dh, force=TORSO_FORCE
        )
        if self.arm is not None:
            a, da = _interp(t, *self.arm_profile)
            c.setJointMotorControl2(
                self.robot, self.arm, pybullet.POSITION_CONTROL, targetPosition=a, targetVelocity=da, force=ARM_TORQUE
            )

    # ------------------------------------------------------------------ Plant protocol
    def reset(self) -> PlantSample:
        """Rebuild the world with the robot at ``initial_pose``; return the sample at t = 0.

        The robot is first left ``settle_time`` seconds under zero torque so the contacts and
        the caster compliance reach equilibrium; that time is not counted.
        """
        self._check_open()
        self._build()
        zero = [0.0, 0.0]
        for _ in range(int(round(self.settle_time / self.physics_dt))):
            self._p_torque(zero)
            self._p_step()
        self.t = 0.0
        self._theta = None
        self._model_q: tuple[float, float] | None = None
        self._model: RobotParams = self.base_params
        self.applied_torque = np.zeros(2)
        return self._sense()

    def step(self, axle_torque: np.ndarray) -> PlantSample:
        """Hold ``axle_torque = (τ_L, τ_R)`` (N·m, clamped to ±effort_limit) for one ``dt``."""
        self._check_open()
        if not self._built:
            raise RuntimeError("BulletPlant.step() before reset()")
        tau = np.asarray(axle_torque, dtype=float).ravel()
        if tau.shape != (2,) or not np.all(np.isfinite(tau)):
            raise ValueError(f"axle_torque must be 2 finite numbers (N·m), got {axle_torque!r}")
        tau = np.clip(tau, -self.effort_limit, self.effort_limit)
        self.applied_torque = tau
        forces = [float(tau[0]), float(tau[1])]
        # Bullet clears joint torques after every step: re-apply them on every sub-step.
        for _ in range(self.substeps):
            self._p_torque(forces)
            self._p_step()
        self.t += self.dt
        self._command_servos(self.t)
        return self._sense()

    def close(self) -> None:
        """Disconnect the physics client (idempotent)."""
        if not self._closed:
            self._closed = True
            try:
                self.client.disconnect()
            except pybullet.error:
                pass

    def __enter__(self) -> "BulletPlant":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("BulletPlant is closed")

    # ------------------------------------------------------------------ sensing
    def _model_params(self, torso: float, arm: float) -> RobotParams:
        """RobotParams at the current torso/arm position; Pinocchio is called only when they move."""
        key = (round(torso, 5), round(arm, 5))
        if key != self._model_q:
            q = {TORSO_JOINT: torso}
            if self.arm is not None:
                q[ARM_JOINT] = arm
            self._model = robot_params_from_urdf(self.urdf_path, q)
            self._model_q = key
        return self._model

    def _sense(self) -> PlantSample:
        c = self.client
        rb = self.robot
        r = self.base_params.r

        com_pos, com_orn = c.getBasePositionAndOrientation(rb)
        pos, orn = c.multiplyTransforms(com_pos, com_orn, *self._inertial_inv)
        R = np.array(c.getMatrixFromQuaternion(orn)).reshape(3, 3)
        lin_com, ang = c.getBaseVelocity(rb)
        ang = np.array(ang)
        p_link = np.array(pos)
        v_link = np.array(lin_com) + np.cross(ang, p_link - np.array(com_pos))

        yaw = math.atan2(R[1, 0], R[0, 0])
        if self._theta is None:
            self._theta = float(self.initial_pose[2] + wrap_angle(yaw - self.initial_pose[2]))
        else:
            self._theta = float(self._theta + wrap_angle(yaw - self._theta))
        heading = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        v_body = float(v_link @ heading)
        omega_body = float(ang[2])

        joints = [*self.wheels, self.torso] + ([self.arm] if self.arm is not None else [])
        states = c.getJointStates(rb, joints)
        wheel_speed = np.array([states[0][1], states[1][1]])
        torso = float(states[2][0])
        arm = float(states[3][0]) if self.arm is not None else 0.0

        # Wheel kinematics: axle a (base y axis), rolling direction e = a × ẑ on the ground.
        axle = R[:, 1]
        e_long = np.array([axle[1], -axle[0], 0.0])
        e_long /= max(np.linalg.norm(e_long), 1e-12)
        links = c.getLinkStates(rb, self.wheels, computeLinkVelocity=1)
        v_ground = np.empty(2)
        spin_abs = np.empty(2)
        for k, ls in enumerate(links):
            v_ground[k] = float(np.dot(ls[6], e_long))
            spin_abs[k] = float(np.dot(ls[7], axle))
        r_omega = r * wheel_speed
        slip_velocity = v_ground - r_omega
        scale = np.maximum(np.abs(r_omega), np.abs(v_ground))
        slip_valid = scale >= SLIP_SPEED_FLOOR
        slip = np.where(slip_valid, np.clip((r_omega - v_ground) / np.where(slip_valid, scale, 1.0), -1.0, 1.0), 0.0)

        # Contact forces of the last physics sub-step, per wheel, and the casters' total load.
        normal = np.zeros(2)
        friction = np.zeros((2, 3))
        caster_load = 0.0
        wheel_slot = {self.wheels[0]: 0, self.wheels[1]: 1}
        for cp in c.getContactPoints(bodyA=rb, bodyB=self.ground):
            k = wheel_slot.get(cp[3])
            if k is None:
                caster_load += cp[9]
                continue
            normal[k] += cp[9]
            friction[k] += cp[10] * np.asarray(cp[11]) + cp[12] * np.asarray(cp[13])
        f_long = friction @ e_long
        f_lat = friction @ axle

        model = self._model_params(torso, arm)
        pose = np.array([p_link[0], p_link[1], self._theta])
        measurement = np.array([pose[0], pose[1], pose[2], wheel_speed[0], wheel_speed[1]])
        measurement = measurement + self.rng.normal(0.0, 1.0, 5) * self.noise_std
        measurement[2] = wrap_angle(measurement[2])

        extra = {
            "normal_force_left": float(normal[0]),
            "normal_force_right": float(normal[1]),
            "friction_force_left": float(f_long[0]),
            "friction_force_right": float(f_long[1]),
            "lateral_force_left": float(f_lat[0]),
            "lateral_force_right": float(f_lat[1]),
            "caster_normal_force": float(caster_load),
            "wheel_ground_speed_left": float(v_ground[0]),
            "wheel_ground_speed_right": float(v_ground[1]),
            "sliding_velocity_left": float(v_ground[0] - r * spin_abs[0]),
            "sliding_velocity_right": float(v_ground[1] - r * spin_abs[1]),
            "applied_torque_left": float(self.applied_torque[0]),
            "applied_torque_right": float(self.applied_torque[1]),
            "torso_height": torso,
            "arm_swing": arm,
            "base_height": float(p_link[2]),
            "pitch": float(math.asin(max(-1.0, min(1.0, -R[2, 0])))),
            "mass": float(model.m),
            "yaw_inertia": float(model.I),
        }
        return PlantSample(
            t=self.t,
            measurement=measurement,
            pose=pose,
            wheel_speed=wheel_speed,
            twist=np.array([v_body, omega_body]),
            slip=slip,
            slip_valid=slip_valid,
            slip_velocity=slip_velocity,
            model=model,
            extra=extra,
        )
