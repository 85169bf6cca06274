"""Sensing of the PyBullet plant: one read of the world per control step (a mixin of BulletPlant).

Pose, twist and unwrapped yaw of ``base_link``, the wheels' true slip i = (rω − v)/(rω) from their
centres' ground velocity (:func:`true_slip`, the one definition every plant uses), contact forces
per wheel and the model (m, I from Pinocchio at the torso/arm position).
Units SI, world = ground frame; what each quantity means: docs/bullet_plant.md, "Measured
quantities".
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from slip_ukf_ros.base import inertia
from slip_ukf_ros.core.angles import wire_yaw, wrap
from slip_ukf_ros.core.model import RobotParams
from slip_ukf_ros.core.slip import SLIP_SPEED_FLOOR, true_slip
from slip_ukf_ros.plants import terrain
from slip_ukf_ros.plants.base import PlantSample, left_right
from slip_ukf_ros.plants.frozen_urdf import ARM_JOINT, TORSO_JOINT
from slip_ukf_ros.plants.rotations import matmul, quat_matrix

__all__ = ["SLIP_SPEED_FLOOR", "BulletSensing", "true_slip"]  # true_slip: the one slip of every plant


class BulletSensing:
    """Sensing methods of :class:`slip_ukf_ros.plants.bullet.BulletPlant` (it sets every attribute)."""

    def _wheel_links(self) -> Sequence[tuple]:
        """The wheels' link states (``getLinkStates`` with velocities): those read after the last
        sub-step of ``advance`` if it left them (:attr:`_after_step`), else read now."""
        after = self._after_step
        return after[0] if after is not None else self._p_wheel_links()

    def _contact_points(self) -> Sequence[tuple]:
        """The robot's contact points with the ground, like :meth:`_wheel_links`."""
        after = self._after_step
        return after[1] if after is not None else self._p_contacts()

    def _wheel_normal_forces(self, contacts: Sequence[tuple]) -> list[float]:
        """Normal force (N) on each wheel in the last physics sub-step, from its contact points."""
        normal = [0.0, 0.0]
        slot = self._wheel_slot
        for cp in contacts:
            k = slot.get(cp[3])
            if k is not None:
                normal[k] += cp[9]
        return normal

    def _link_pose(self) -> tuple[tuple[float, float, float], tuple[float, ...], tuple, tuple]:
        """``base_link`` position and rotation (row-major) and the base COM pose, from PyBullet."""
        com_pos, com_orn = self._p_base_pose()
        R = matmul(quat_matrix(com_orn), self._inertial_rot_t)
        px, py, pz = self._inertial_pos
        pos = (
            com_pos[0] - (R[0] * px + R[1] * py + R[2] * pz),
            com_pos[1] - (R[3] * px + R[4] * py + R[5] * pz),
            com_pos[2] - (R[6] * px + R[7] * py + R[8] * pz),
        )
        return pos, R, com_pos, com_orn

    def _model_params(self, torso: float, arm: float) -> RobotParams:
        """RobotParams at the current torso/arm position; Pinocchio runs only when they moved.

        Positions are compared on a 10 µm / 10 µrad grid so that servo jitter does not
        trigger a recomputation; the inertia change over that grid is a few 1e-6 kg·m². With the
        upper body frozen into the base (no torso or arm joint) the model never changes.
        """
        if self.torso is None and self.arm is None and self._model_key is not None:
            return self._model
        key = (round(torso, 5), round(arm, 5))
        if key != self._model_key:
            self._model_key = key
            q = {TORSO_JOINT: torso, ARM_JOINT: arm}
            model = inertia.load(self.urdf_path).model
            m, inertia_zz = inertia.mass_and_yaw_inertia(
                self.urdf_path, {k: v for k, v in q.items() if model.existJointName(k)}
            )
            self._model = RobotParams(r=self.base_params.r, b=self.base_params.b, m=m, I=inertia_zz)
        return self._model

    def world_changed(self) -> None:
        """The world was moved from outside the plant (a test or a tool setting a state): the next
        :meth:`sense` reads it afresh instead of the reads the last sub-step left."""
        self._after_step = None

    def sense(self) -> PlantSample:
        """Read the world once (one control step): pose, twist, wheel slip, contact forces, model.

        Written with scalar arithmetic on PyBullet's tuples and one NumPy array for the sample's
        vectors (views of it): NumPy's small-array calls cost more than the physics here
        (docs/bullet_plant.md, "Speed").
        """
        r = self.base_params.r
        first = self._theta is None  # the reset sample: no previous velocity
        pos, m, v_body, omega_body = self._read_base()
        states = self._p_joints()
        wheel_l, wheel_r = states[0][1], states[1][1]
        k = 2
        if self.torso is not None:
            torso = states[k][0]
            k += 1
        else:
            torso = float(self.torso_profile[1][0])
        arm = states[k][0] if self.arm is not None else float(self.arm_profile[1][0])
        # Axle a = base y axis; rolling direction e = a × ẑ (horizontal, forward).
        axle = (m[1], m[4], m[7])
        norm = math.hypot(axle[0], axle[1]) or 1.0
        e = (axle[1] / norm, -axle[0] / norm)
        v_ground, spin, slip, valid = self.read_slip(axle, e)
        normal, f_long, f_lat, caster_load = self._read_contacts(axle, e)
        model = self._model_params(torso, arm)
        theta = self._theta
        sv_l, sv_r = v_ground[0] - r * spin[0], v_ground[1] - r * spin[1]
        # pose (3), wheel speeds (2), twist (2), slip (2), slip velocity (2): views of one array
        v = np.array((pos[0], pos[1], theta, wheel_l, wheel_r, v_body, omega_body, slip[0], slip[1], sv_l, sv_r))
        measurement = self.rng.standard_normal(5)
        measurement *= self.noise_std
        measurement += v[:5]  # (x, y, θ, ω_L, ω_R) + noise
        measurement[2] = wire_yaw(float(measurement[2]))  # as /odom delivers it (quaternion round trip)
        slip_velocity = (v_ground[0] - r * wheel_l, v_ground[1] - r * wheel_r)
        extra = {
            **left_right(normal_force=normal, friction_force=f_long, lateral_force=f_lat),
            "caster_normal_force": caster_load,
            "payload_mass": self.payload_mass,
            **left_right(wheel_ground_speed=v_ground, wheel_spin=spin, encoder_slip_velocity=slip_velocity),
            **left_right(applied_torque=self.applied_torque),
            "torso_height": torso,
            "arm_swing": arm,
            "base_height": pos[2],
            "pitch": math.asin(max(-1.0, min(1.0, -m[6]))),
            "mass": model.m,
            "yaw_inertia": model.I,
        }
        accel, gravity, rate = self._inertial(m, first)
        return PlantSample(
            t=self.t,
            measurement=measurement,
            pose=v[0:3],
            wheel_speed=v[3:5],
            twist=v[5:7],
            slip=v[7:9],
            slip_valid=np.array(valid),
            slip_velocity=v[9:11],
            model=model,
            extra=extra,
            body_accel=accel,
            gravity_body=gravity,
            body_rate=rate,
        )

    def _inertial(self, m: tuple[float, ...], first: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What an IMU at the base_link origin senses, in base_link: the origin's acceleration over the
        control step just taken (its world velocity change / dt; zero on the reset sample), the
        gravity vector (the incline tilts it) and the base's angular velocity (m/s², m/s², rad/s)."""
        v, w = self._link_velocity
        prev, self._v_prev = self.__dict__.get("_v_prev"), v
        if first or prev is None:
            a = (0.0, 0.0, 0.0)
        else:
            a = ((v[0] - prev[0]) / self.dt, (v[1] - prev[1]) / self.dt, (v[2] - prev[2]) / self.dt)
        g = terrain.gravity_vector(self.ground_incline)
        out = np.empty(9)
        for k, vec in enumerate((a, g, w)):  # Rᵀ·vec: world into base_link (m row-major, R = world ← base)
            out[3 * k] = m[0] * vec[0] + m[3] * vec[1] + m[6] * vec[2]
            out[3 * k + 1] = m[1] * vec[0] + m[4] * vec[1] + m[7] * vec[2]
            out[3 * k + 2] = m[2] * vec[0] + m[5] * vec[1] + m[8] * vec[2]
        return out[0:3], out[3:6], out[6:9]

    def _read_base(self) -> tuple[tuple[float, float, float], tuple[float, ...], float, float]:
        """base_link position, rotation (row-major), forward speed v (m/s) and yaw rate (rad/s);
        updates the unwrapped yaw ``_theta``."""
        pos, m, com_pos, _ = self._link_pose()
        (vcx, vcy, vcz), (wx, wy, wz) = self._p_base_vel()
        # base_link origin velocity: v_com + ω × (p_link − p_com)
        dx, dy, dz = pos[0] - com_pos[0], pos[1] - com_pos[1], pos[2] - com_pos[2]
        vx = vcx + wy * dz - wz * dy
        vy = vcy + wz * dx - wx * dz
        self._link_velocity = ((vx, vy, vcz + wx * dy - wy * dx), (wx, wy, wz))  # world, for _inertial
        yaw = math.atan2(m[3], m[0])
        if self._theta is None:
            theta0 = float(self.initial_pose[2])
            self._theta = theta0 + wrap(yaw - theta0)
        else:
            self._theta += wrap(yaw - self._theta)
        return pos, m, vx * math.cos(yaw) + vy * math.sin(yaw), wz

    def read_slip(self, axle: tuple[float, float, float], e: tuple[float, float]) -> tuple[list, list, list, list]:
        """Per wheel: ground speed v of the wheel centre along e (m/s), absolute spin about the axle
        (rad/s), true slip in the estimator's definition i = (rω − v)/(rω) and its validity
        (:func:`slip_ukf_ros.core.slip.true_slip`: masked where |rω| < SLIP_SPEED_FLOOR)."""
        r = self.base_params.r
        ax, ay, az = axle
        links = self._wheel_links()
        v_ground = [ls[6][0] * e[0] + ls[6][1] * e[1] for ls in links]
        spin = [ls[7][0] * ax + ls[7][1] * ay + ls[7][2] * az for ls in links]  # absolute, about the axle
        left, right = true_slip(v_ground[0], r * spin[0]), true_slip(v_ground[1], r * spin[1])
        return v_ground, spin, [left[0], right[0]], [left[1], right[1]]

    def _read_contacts(
        self, axle: tuple[float, float, float], e: tuple[float, float]
    ) -> tuple[list, list, list, float]:
        """Contact forces (N) of the last physics sub-step: normal, longitudinal (along e) and
        lateral (along the axle) per wheel, ground on wheel, the creep contact's own included;
        the casters' total normal force."""
        ax, ay, az = axle
        normal, f_long, f_lat = [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]
        caster_load = 0.0
        slot = self._wheel_slot
        for cp in self._contact_points():
            k = slot.get(cp[3])
            if k is None:
                caster_load += cp[9]
                continue
            d1, d2 = cp[11], cp[13]
            fx = cp[10] * d1[0] + cp[12] * d2[0]
            fy = cp[10] * d1[1] + cp[12] * d2[1]
            fz = cp[10] * d1[2] + cp[12] * d2[2]
            normal[k] += cp[9]
            f_long[k] += fx * e[0] + fy * e[1]  # PyBullet's lateral friction: ground on body A (the robot)
            f_lat[k] += fx * ax + fy * ay + fz * az
        if self.internal_substeps and self.substeps > 1:
            # PyBullet reports impulse / (its time step), which is dt with internal sub-stepping.
            n = self.substeps
            normal, f_long, f_lat = [n * f for f in normal], [n * f for f in f_long], [n * f for f in f_lat]
            caster_load *= n
        if self.substep_forces:  # the creep contact's own forces of the last sub-step
            f_long = [f_long[k] + self.contact.last_force[k] for k in (0, 1)]
            f_lat = [f_lat[k] + self.contact.last_lateral[k] for k in (0, 1)]
        return normal, f_long, f_lat, caster_load
