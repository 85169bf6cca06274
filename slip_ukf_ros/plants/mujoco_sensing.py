"""Sensing of the MuJoCo plant: one read of the world per control step (a mixin of MujocoPlant).

The same quantities as the PyBullet plant (:mod:`.bullet_sensing`), read from ``mjData``: the pose,
twist and unwrapped yaw of ``base_link``; the true slip of each wheel, computed by the PyBullet
plant's own function (``BulletSensing.read_slip``) from the wheel centre's ground velocity and its
absolute spin about the axle, so that both engines score slip by one definition; the contact
forces per wheel (``mj_contactForce``, ground on wheel); the body's true acceleration and the
gravity vector in ``base_link``; the model (m, I from Pinocchio at the torso/arm position). SI
units; world = the ground frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from slip_ukf_ros.base import inertia
from slip_ukf_ros.core.angles import wire_yaw, wrap
from slip_ukf_ros.core.model import RobotParams
from slip_ukf_ros.plants.base import PlantSample, left_right
from slip_ukf_ros.plants.bullet_sensing import BulletSensing
from slip_ukf_ros.plants.frozen_urdf import ARM_JOINT, TORSO_JOINT
from slip_ukf_ros.plants.mujoco_model import mujoco


class _WheelStates:
    """The two wheels' velocities as the PyBullet plant's slip function reads them: ``links[k][6]``
    the wheel centre's linear velocity, ``links[k][7]`` its angular velocity (world frame)."""

    def __init__(self, base_params: RobotParams, links: Sequence[tuple]) -> None:
        self.base_params = base_params
        self._links = links

    def _wheel_links(self) -> Sequence[tuple]:
        return self._links


def _in_body(R: list[float], a0: float, a1: float, a2: float) -> tuple[float, float, float]:
    """Rᵀ·a: a world vector (a0, a1, a2) in base_link's axes; ``R`` row-major 3×3 (flat, 9)."""
    return (R[0] * a0 + R[3] * a1 + R[6] * a2, R[1] * a0 + R[4] * a1 + R[7] * a2, R[2] * a0 + R[5] * a1 + R[8] * a2)


class MujocoSensing:
    """Sensing methods of :class:`slip_ukf_ros.plants.mujoco.MujocoPlant` (it sets every attribute)."""

    def _wheel_velocities(self) -> list[tuple]:
        """Per wheel a tuple whose [4] is the centre's position, [6] its linear and [7] its angular
        velocity (world), laid out as PyBullet's ``getLinkStates`` rows."""
        m, d, vel = self.world.model, self.data, self._vel6
        rows = []
        for body in self.world.wheel_bodies:
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, body, vel, 0)  # (ω; v) at the body frame
            w0, w1, w2, v0, v1, v2 = vel.tolist()
            rows.append((None, None, None, None, tuple(d.xpos[body].tolist()), None, (v0, v1, v2), (w0, w1, w2)))
        return rows

    def _model_params(self, torso: float, arm: float) -> RobotParams:
        """RobotParams at the torso/arm position (10 µm / 10 µrad grid, as the PyBullet plant)."""
        if self.rigid_upper_body and self._model_key is not None:
            return self._model
        key = (round(torso, 5), round(arm, 5))
        if key != self._model_key:
            self._model_key = key
            model = inertia.load(self.urdf_path).model
            q = {k: v for k, v in {TORSO_JOINT: torso, ARM_JOINT: arm}.items() if model.existJointName(k)}
            m, inertia_zz = inertia.mass_and_yaw_inertia(self.urdf_path, q)
            self._model = RobotParams(r=self.base_params.r, b=self.base_params.b, m=m, I=inertia_zz)
        return self._model

    def _read_base(self) -> tuple[list[float], list[float], float, float]:
        """base_link position, rotation (row-major 9, body → world), forward speed v (m/s) and yaw
        rate (rad/s); updates the unwrapped yaw ``_theta``."""
        d, w = self.data, self.world
        pos = d.xpos[w.base_body].tolist()
        R = d.xmat[w.base_body].tolist()
        vel = self._vel6
        mujoco.mj_objectVelocity(w.model, d, mujoco.mjtObj.mjOBJ_XBODY, w.base_body, vel, 0)  # at base_link's origin
        wz, vx, vy = vel[2], vel[3], vel[4]
        yaw = math.atan2(R[3], R[0])
        if self._theta is None:
            theta0 = float(self.initial_pose[2])
            self._theta = theta0 + wrap(yaw - theta0)
        else:
            self._theta += wrap(yaw - self._theta)
        return pos, R, float(vx * math.cos(yaw) + vy * math.sin(yaw)), float(wz)

    def _read_contacts(self, axle: Sequence[float], e: Sequence[float]) -> tuple[list, list, list, float]:
        """Contact forces (N) of the last physics step, ground on body: normal, longitudinal (along
        e) and lateral (along the axle) per wheel; the casters' total normal force."""
        m, d = self.world.model, self.data
        normal, f_long, f_lat = [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]
        caster = 0.0
        slot = self._wheel_slot
        f = self._vel6
        contacts = d.contact
        geoms, frames = contacts.geom2.tolist(), contacts.frame
        ex, ey = e
        ax, ay, az = axle
        for i in range(d.ncon):
            mujoco.mj_contactForce(m, d, i, f)  # in the contact frame (normal, t1, t2), on geom2 (the robot)
            fn, f1, f2 = f[0], f[1], f[2]
            k = slot.get(geoms[i])
            if k is None:
                caster += fn
                continue
            n0, n1, n2, t0, t1, t2, u0, u1, u2 = frames[i].tolist()  # rows: world normal, tangents
            fx, fy, fz = fn * n0 + f1 * t0 + f2 * u0, fn * n1 + f1 * t1 + f2 * u1, fn * n2 + f1 * t2 + f2 * u2
            normal[k] += fn
            f_long[k] += fx * ex + fy * ey
            f_lat[k] += fx * ax + fy * ay + fz * az
        return normal, f_long, f_lat, float(caster)

    def _servo_positions(self) -> tuple[float, float]:
        qpos, w = self.data.qpos, self.world
        torso = float(qpos[w.torso_qpos]) if w.torso_qpos is not None else float(self.torso_profile[1][0])
        arm = float(qpos[w.arm_qpos]) if w.arm_qpos is not None else float(self.arm_profile[1][0])
        return torso, arm

    def sense(self) -> PlantSample:
        """Read the world once (one control step): pose, twist, slip, forces, acceleration, model."""
        r = self.base_params.r
        d, w = self.data, self.world
        pos, R, v_body, omega_body = self._read_base()
        wheel_l, wheel_r = float(d.qvel[w.wheel_dofs[0]]), float(d.qvel[w.wheel_dofs[1]])
        torso, arm = self._servo_positions()
        axle = (R[1], R[4], R[7])  # base y axis; rolling direction e = a × ẑ (horizontal, forward)
        norm = math.hypot(axle[0], axle[1]) or 1.0
        e = (axle[1] / norm, -axle[0] / norm)
        links = self._wheel_velocities()
        v_ground, spin, slip, valid = BulletSensing.read_slip(_WheelStates(self.base_params, links), axle, e)
        normal, f_long, f_lat, caster_load = self._read_contacts(axle, e)
        model = self._model_params(torso, arm)
        v_ground, spin = [float(x) for x in v_ground], [float(x) for x in spin]
        sv_l, sv_r = v_ground[0] - r * spin[0], v_ground[1] - r * spin[1]
        # free joint: qacc[0:3] is d/dt of the world velocity of base_link's origin (gravity excluded);
        # both vectors to base_link with Rᵀ
        a0, a1, a2 = d.qacc[w.dof_base : w.dof_base + 3].tolist()
        g0, g1, g2 = self._gravity
        twist = (pos[0], pos[1], self._theta, wheel_l, wheel_r, v_body, omega_body)
        v = np.array((*twist, slip[0], slip[1], sv_l, sv_r, *_in_body(R, a0, a1, a2), *_in_body(R, g0, g1, g2)))
        measurement = self.rng.standard_normal(5)
        measurement *= self.noise_std
        measurement += v[:5]
        measurement[2] = wire_yaw(float(measurement[2]))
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
            "pitch": math.asin(max(-1.0, min(1.0, -R[6]))),
            "mass": model.m,
            "yaw_inertia": model.I,
        }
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
            body_accel=v[11:14],
            gravity_body=v[14:17],
        )
