"""The PyBullet world of :class:`slip_ukf_ros.plants.bullet.BulletPlant` built and bound (a mixin of
the plant): ground and robot loaded, joints found, link dynamics set, the torso and arm position
servos started, the base's inertial frame read, the contact model made and the hot-path PyBullet
calls bound once. The arithmetic it calls on (sub-steps, link dynamics, the initial pose) is
:mod:`slip_ukf_ros.plants.bullet_world`. Units SI; world = the ground frame (z up).
"""

from __future__ import annotations

import functools
import math

import pybullet

from slip_ukf_ros.base.inertia import WHEEL_JOINTS
from slip_ukf_ros.plants import bullet_world, terrain
from slip_ukf_ros.plants.contact import CreepContact, WheelGrip
from slip_ukf_ros.plants.frozen_urdf import ARM_JOINT, TORSO_JOINT, profile_at
from slip_ukf_ros.plants.rotations import quat_matrix

TORSO_FORCE = 2000.0  # N, torso lift position servo
ARM_TORQUE = 200.0  # N·m, arm swing position servo


class BulletBuild:
    """World building of :class:`slip_ukf_ros.plants.bullet.BulletPlant` (it sets every attribute read here)."""

    def _build(self) -> None:
        """(Re)create the world: ground, robot, friction, motors. Called by :meth:`reset`."""
        c = self.client
        self._after_step = None
        c.resetSimulation()
        c.setGravity(*terrain.gravity_vector(self.ground_incline))
        if self.internal_substeps:
            # One stepSimulation call advances dt in `substeps` fixed sub-steps of physics_dt.
            c.setPhysicsEngineParameter(fixedTimeStep=self.dt, numSubSteps=self.substeps)
        else:
            c.setPhysicsEngineParameter(fixedTimeStep=self.physics_dt, numSubSteps=0)
        c.setPhysicsEngineParameter(
            numSolverIterations=self.num_solver_iterations,
            solverResidualThreshold=self.solver_residual_threshold,
            enableConeFriction=0,
            deterministicOverlappingPairs=1,
        )
        plane = c.createCollisionShape(pybullet.GEOM_PLANE)
        self.ground = c.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=plane)
        c.changeDynamics(
            self.ground, -1, lateralFriction=1.0, spinningFriction=0.0, rollingFriction=0.0, restitution=0.0
        )

        x0, y0, th0 = (float(v) for v in self.initial_pose)
        self.robot = rb = c.loadURDF(
            str(self._sim_urdf),
            basePosition=[x0, y0, self.base_params.r],
            baseOrientation=[0.0, 0.0, math.sin(0.5 * th0), math.cos(0.5 * th0)],
            flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
        )
        self.joint_index = {}
        movable = []
        for j in range(c.getNumJoints(rb)):
            info = c.getJointInfo(rb, j)
            self.joint_index[info[1].decode()] = j
            if info[2] != pybullet.JOINT_FIXED:
                movable.append(j)
        missing = [n for n in WHEEL_JOINTS if n not in self.joint_index]
        if missing:
            raise ValueError(f"{self.urdf_path}: missing joints {missing}")
        self.wheels = [self.joint_index[n] for n in WHEEL_JOINTS]
        self.torso = self.joint_index.get(TORSO_JOINT)
        self.arm = self.joint_index.get(ARM_JOINT)

        rolling = 0.0 if self.contact_model == "creep" else self.rolling_friction
        bullet_world.set_link_dynamics(
            self.client,
            rb,
            movable,
            self.wheels,
            friction=self.friction,
            rolling_friction=rolling,
            anisotropic_friction=self.anisotropic_friction,
        )
        self.bind_world(rb)

    def bind_world(self, rb: int) -> None:
        """Servos at their start, base inertial frame, contact model and hot-path calls bound once, on
        the robot body ``rb`` just loaded (the hook a benchmark wraps to count the bound calls)."""
        c = self.client
        # Torso and arm at their profile start, held by position servos (full model only).
        self._servo_target: dict[int, tuple[float, float]] = {}
        if self.torso is not None:
            c.resetJointState(rb, self.torso, profile_at(0.0, *self.torso_profile)[0], 0.0)
        if self.arm is not None:
            c.resetJointState(rb, self.arm, profile_at(0.0, *self.arm_profile)[0], 0.0)
        self._command_servos(0.0)

        info = c.getDynamicsInfo(rb, -1)
        # base COM frame in base_link: T_com = T_link · (p_i, R_i)
        self._inertial_pos = tuple(float(v) for v in info[3])
        R_i = quat_matrix(info[4])
        self._inertial_rot = R_i
        self._inertial_rot_t = (R_i[0], R_i[3], R_i[6], R_i[1], R_i[4], R_i[7], R_i[2], R_i[5], R_i[8])
        self._sensed_joints = [*self.wheels] + [j for j in (self.torso, self.arm) if j is not None]
        self._wheel_slot = {self.wheels[0]: 0, self.wheels[1]: 1}

        # Hot-path calls bound once (BulletClient.__getattr__ costs a few µs per call), with
        # positional arguments where PyBullet takes them (keywords cost ~0.3 µs a call more).
        cid = self.client_id
        partial = functools.partial
        self._p_step = partial(pybullet.stepSimulation, cid)
        self._p_torque = partial(
            pybullet.setJointMotorControlArray, rb, list(self.wheels), pybullet.TORQUE_CONTROL, physicsClientId=cid
        )
        self._p_base_pose = partial(pybullet.getBasePositionAndOrientation, rb, cid)
        self._p_base_vel = partial(pybullet.getBaseVelocity, rb, cid)
        self._p_joints = partial(pybullet.getJointStates, rb, self._sensed_joints, cid)
        # computeLinkVelocity=1, computeForwardKinematics=0 (the link frames of the last step)
        self._p_wheel_links = partial(pybullet.getLinkStates, rb, list(self.wheels), 1, 0, cid)
        # linkIndexA = linkIndexB = -2: every link (PyBullet's default)
        self._p_contacts = partial(pybullet.getContactPoints, rb, self.ground, -2, -2, cid)
        self._grip_default = WheelGrip(
            self.friction, self.friction * self.mu2_ratio, self.compliance_long, self.compliance_lat
        )
        self._patch_mu: list[float | None] = [None, None]
        if self.payload_mass > 0:
            c.changeDynamics(rb, -1, mass=c.getDynamicsInfo(rb, -1)[0] + self.payload_mass)
        total = sum(c.getDynamicsInfo(rb, j)[0] for j in range(-1, c.getNumJoints(rb)))
        params = self.base_params
        self.contact = CreepContact(
            cid,
            rb,
            self.wheels,
            params.r,
            c.getDynamicsInfo(rb, self.wheels[0])[2][1],
            total,
            0.5 * params.b,
            params.I,
            self.physics_dt,
            self.grip if self.patches else self._grip_default,
            self.spinning_friction,
            self.contact_model == "creep",
            self.rolling_friction,
        )
        self._p_force = functools.partial(
            pybullet.applyExternalForce, rb, -1, flags=pybullet.WORLD_FRAME, physicsClientId=cid
        )
        self._built = True

    def _command_servos(self, t: float) -> None:
        """Torso and arm position servos follow their profiles (target and slope at ``t``).

        A command is sent only when the target changed (a constant profile costs nothing).
        """
        servos = ((self.torso, self.torso_profile, TORSO_FORCE), (self.arm, self.arm_profile, ARM_TORQUE))
        for joint, profile, force in servos:
            if joint is None:
                continue
            target = profile_at(t, *profile)
            if target != self._servo_target.get(joint):
                self._servo_target[joint] = target
                self.client.setJointMotorControl2(
                    self.robot,
                    joint,
                    pybullet.POSITION_CONTROL,
                    targetPosition=target[0],
                    targetVelocity=target[1],
                    force=force,
                )
