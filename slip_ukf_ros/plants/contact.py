"""Creep (force-dependent slip) wheel contact for the PyBullet plant, and torsional spin friction.

Gazebo's ``WheelSlip`` meaning: the longitudinal slip ratio is ``slip_compliance_longitudinal``
times F/N, capped by the friction limit μN: a linear creep curve that saturates. Bullet's own
friction is removed in the rolling direction (``anisotropicFriction = [0, a, 0]`` on the wheel link,
whose y axis is the axle) and this module applies the traction itself, at every physics sub-step,
with ``applyExternalForce`` at the contact point (wheel centre − r·ẑ, WORLD_FRAME), so that the
reaction torque about the axle comes with it:

    κ = (rω − v) / max(|rω|, |v|, V_FLOOR),   F = clamp(C·N·κ, ±μN),   C = 1 / compliance

(v: wheel-centre ground velocity along the rolling direction e = axle × ẑ, ω: the wheel's absolute
spin about the axle, N: the wheel's normal force of the previous sub-step). κ is the law's own
variable (:func:`slip_ukf_ros.core.slip.kappa`), not the estimator's slip i = (rω − v)/(rω) that the
plant reports: the two agree in traction, and in braking κ = i/(1 − i). (Gazebo's plugin scales its
compliance by the spin speed rω, i.e. its ratio is i; this law divides by the larger of |rω|, |v|,
so that a locked wheel keeps a finite slip and force. In traction the two laws are the same.) The one conversion is
:func:`saturation_slip`: the law saturates at |κ| = μ·compliance, which is i = μ·c in traction and
i = −μc/(1 − μc) in braking (μc = 0.3: traction 0.3, braking −0.43). Explicit application is
unstable (the wheel's rim-equivalent mass J/r² ≈ 0.87 kg), so the force is solved linearly
implicitly over the sub-step h: with ``G = C·N/den``, ``k_eff = r²/J + 2/M`` (the slip-velocity
change per unit force: wheel spin plus half the robot's mass) and the slip velocity predicted with
the wheel-centre acceleration ``a_prev`` of the last sub-step (which the last force F_prev, the
other wheel, tow, gravity and casters produced),
``v_s,pred = (rω − v) + h·(r·τ/J − a_prev + (2/M)·F_prev)``, ``F = G·v_s,pred / (1 + h·G·k_eff)``.
The prototype's ``v_s,pred = (rω − v) + h·r·τ/J`` assumes that only the wheel's own force
accelerates the robot: at a steady speed against a 60 N tow it gave 28 % less traction per slip
than C (measured here, ``h·G·2/M`` ≈ 0.38 at 0.5 m/s); with ``a_prev`` the steady state is exactly
``F = C·N·κ`` whatever else acts, and the step stays as stable (only the small 2/M part of
``k_eff`` is extrapolated). The same form, with ``G = N/(c_lat·den)`` and ``k = 2/M + (b/2)²/I``, gives the
lateral creep when ``slip_compliance_lateral`` > 0 (Bullet's sideways friction then off too);
``slip_compliance_lateral`` = 0 keeps Bullet's rigid sideways grip. The two directions are capped
independently (μ and μ2), as ODE's friction pyramid does.

Rolling resistance (``rolling_friction`` c_rr, m; creep model only): a torque ``c_rr·N`` about the
axle opposing the wheel's rolling (regularised below V_FLOOR like the creep). Bullet's own rolling
friction cannot be used once the rolling-direction friction is off: it then brakes the wheel's spin
against the ground instead (measured: c_rr = 0.005 and 1 N·m locked both wheels, slip −1).

Spinning friction (``spinning_friction`` μ_spin, m): a torque about the ground normal at each wheel's
contact patch resisting the patch's rotation (the wheel link's yaw rate), ``|T| ≤ μ_spin·N``,
regularised below ``SPIN_FLOOR`` rad/s and solved implicitly the same way with the robot's yaw
inertia. PyBullet's own ``spinningFriction`` has no measurable effect on multibody wheel contacts.
Units: SI (N, N·m, m/s, rad/s); all vectors in the world (= ground) frame.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import pybullet

from slip_ukf_ros.core.slip import slip_from_kappa

V_FLOOR = 0.05  # m/s: floor of the slip-ratio denominator (below it the creep is a viscous law)
SPIN_FLOOR = 0.05  # rad/s: spin-friction regularisation (below it the torque is viscous)
CREEP_PHYSICS_RATE = 500.0  # Hz, the physics rate used by default with the creep contact
CREEP_SOLVER_ITERATIONS = 20  # PGS iterations with the creep contact (zeroed rows run them all)


@dataclass(frozen=True)
class WheelGrip:
    """Friction of one wheel where it stands: μ (rolling direction), μ2 (sideways), compliances."""

    mu: float
    mu2: float
    compliance_long: float
    compliance_lat: float


def saturation_slip(grip: WheelGrip) -> tuple[float, float]:
    """Slip ratios i (the estimator's definition) at which the creep law reaches its cap μN:
    ``(traction, braking)`` for κ = ±μ·compliance (−inf in braking when μ·compliance ≥ 1)."""
    k = grip.mu * grip.compliance_long
    return slip_from_kappa(k), slip_from_kappa(-k)


def creep_force(
    v_s_pred: float, scale: float, normal: float, compliance: float, limit: float, h: float, k_eff: float
) -> float:
    """Linearly implicit creep force (N, ground on wheel) along the direction of ``v_s_pred``.

    ``v_s_pred`` is the slip velocity (m/s) predicted at the end of the sub-step without the force,
    ``scale`` max(|rω|, |v|) in m/s, ``normal`` N ≥ 0, ``limit`` the cap μN (N), ``k_eff`` the
    slip-velocity change per unit impulse (1/kg).
    """
    if normal <= 0.0:
        return 0.0
    # max and min written out (the same results, NaN included): builtins cost ~0.1 µs a call here
    g = normal / (compliance * (V_FLOOR if V_FLOOR > scale else scale))
    f = g * v_s_pred / (1.0 + h * g * k_eff)
    f = f if f > -limit else -limit
    return f if f < limit else limit


class CreepContact:
    """Applies the creep traction (and spin friction) of both wheels before each physics sub-step.

    ``grip`` is either one :class:`WheelGrip` for both wheels everywhere, or ``grip(k, x, y)``
    returning that of wheel k at its contact point (x, y), m (friction patches).
    ``longitudinal`` False leaves the rolling direction to Bullet (the coulomb model) and applies
    only the spin friction (and the lateral creep, if compliant). The caller reads the world:
    :meth:`apply`'s ``links``, and ``normal``, the wheels' normal forces (N) of the last sub-step
    from its contact points; one read per sub-step serves the contact, the friction patches and
    the plant's sensing.
    """

    def __init__(
        self,
        client_id: int,
        robot: int,
        wheels: Sequence[int],
        radius: float,
        wheel_inertia: float,
        mass: float,
        half_track: float,
        yaw_inertia: float,
        h: float,
        grip: WheelGrip | Callable[[int, float, float], WheelGrip],
        spinning_friction: float,
        longitudinal: bool = True,
        rolling_friction: float = 0.0,
    ) -> None:
        self.r, self.J, self.h = radius, wheel_inertia, h
        self.k_long = radius * radius / wheel_inertia + 2.0 / mass
        self.k_lat = 2.0 / mass + half_track * half_track / yaw_inertia
        self.k_spin = 2.0 / yaw_inertia
        self.grip = grip
        self.spin_mu = spinning_friction
        self.longitudinal = longitudinal
        self.rolling = rolling_friction if longitudinal else 0.0  # coulomb: Bullet's rolling friction
        self.wheels = list(wheels)
        self.normal = [0.0, 0.0]  # N, per wheel, of the last sub-step (set by the caller)
        self.last_force = [0.0, 0.0]  # longitudinal creep force of the last sub-step, N (ground on wheel)
        self.last_lateral = [0.0, 0.0]
        self._v_prev: list[float | None] = [None, None]  # wheel-centre ground speed of the last sub-step
        self._vlat_prev: list[float | None] = [None, None]  # and its sideways speed
        self.k_base = 2.0 / mass
        self._force = functools.partial(pybullet.applyExternalForce, robot)  # (link, force, position, ...
        self._torque = functools.partial(pybullet.applyExternalTorque, robot)  # (link, torque, ...
        self._frame = (pybullet.WORLD_FRAME, client_id)  # ... flags, client): positional, cheaper than keywords

    def apply(self, torques: Sequence[float], links: Sequence[tuple]) -> None:
        """Compute and apply this sub-step's contact forces for axle torques ``torques`` (N·m).

        ``links``: PyBullet's ``getLinkStates(robot, wheels, computeLinkVelocity=1)`` of the world
        as it is now (read after the last sub-step; reading does not change the world). Scalar
        code with the attributes bound to locals: it runs at every physics sub-step.
        """
        r, h, normal, last_force, v_prev = self.r, self.h, self.normal, self.last_force, self._v_prev
        grip = self.grip if isinstance(self.grip, WheelGrip) else None
        for k in (0, 1):
            n = normal[k]
            if n <= 0.0:
                last_force[k] = self.last_lateral[k] = 0.0
                v_prev[k] = self._vlat_prev[k] = None
                continue
            _, _, _, _, (cx, cy, cz), (x, y, z, w), (vx, vy, _), (wx, wy, wz) = links[k]
            ax, ay = 2.0 * (x * y - z * w), 1.0 - 2.0 * (x * x + z * z)  # wheel link y axis = the axle
            norm = math.hypot(ax, ay) or 1.0
            ax, ay = ax / norm, ay / norm
            ex, ey = ay, -ax  # rolling direction e = axle × ẑ
            v = vx * ex + vy * ey
            r_omega = r * (wx * ax + wy * ay)
            scale, s_v = abs(r_omega), abs(v)
            scale = s_v if s_v > scale else scale  # max(|rω|, |v|)
            g = grip or self.grip(k, cx, cy)
            fx = fy = 0.0
            t_roll = -self.rolling * n * max(-1.0, min(1.0, v / V_FLOOR)) if self.rolling else 0.0
            if self.longitudinal:
                vp = v_prev[k]
                a_prev = 0.0 if vp is None else (v - vp) / h
                v_prev[k] = v
                wheel_acc = r * (torques[k] + t_roll) / self.J
                v_s_pred = (r_omega - v) + h * (wheel_acc - a_prev + self.k_base * last_force[k])
                f = creep_force(v_s_pred, scale, n, g.compliance_long, g.mu * n, h, self.k_long)
                fx, fy = f * ex, f * ey
                last_force[k] = f
            if g.compliance_lat > 0.0:
                fx, fy = self._lateral(k, vx * ax + vy * ay, scale, n, g, fx, fy, ax, ay)
            if fx != 0.0 or fy != 0.0:
                self._force(self.wheels[k], (fx, fy, 0.0), (cx, cy, cz - r), *self._frame)
            if t_roll or self.spin_mu > 0.0:
                tz = self._spin_torque(wz, n) if self.spin_mu > 0.0 else 0.0
                self._torque(self.wheels[k], (t_roll * ax, t_roll * ay, tz), *self._frame)

    def _lateral(
        self, k: int, v_lat: float, scale: float, n: float, g: WheelGrip, fx: float, fy: float, ax: float, ay: float
    ) -> tuple[float, float]:
        """Add wheel k's sideways creep force (N, along the axle (ax, ay)) to (fx, fy) (world)."""
        h = self.h
        v_prev = self._vlat_prev[k]
        a_prev = 0.0 if v_prev is None else (v_lat - v_prev) / h
        self._vlat_prev[k] = v_lat
        s_pred = -v_lat - h * a_prev + h * self.k_lat * self.last_lateral[k]  # as the longitudinal one
        f = creep_force(s_pred, scale, n, g.compliance_lat, g.mu2 * n, h, self.k_lat)
        self.last_lateral[k] = f
        return fx + f * ax, fy + f * ay

    def _spin_torque(self, yaw_rate: float, normal: float) -> float:
        """Torsional friction (N·m about ẑ) at one contact patch turning at ``yaw_rate`` rad/s."""
        cap = self.spin_mu * normal
        g = cap / SPIN_FLOOR
        t = -g * yaw_rate / (1.0 + self.h * g * self.k_spin)
        return min(cap, max(-cap, t))


@dataclass(frozen=True)
class WheelFriction:
    """Bullet friction settings of the wheel links: μ, μ2/μ, anisotropic scales, rolling (m)."""

    mu: float
    mu2_ratio: float
    anisotropic: tuple[float, float, float]
    rolling: float


def wheel_friction(
    lateral_friction: float,
    spinning_friction: float,
    rolling_friction: float,
    anisotropic_friction: Sequence[float],
    mu: float | None,
    mu2: float | None,
    creep: bool,
    compliance_lat: float,
) -> WheelFriction:
    """Validate the plant's friction parameters and map them to Bullet's wheel-link settings.

    ``mu`` ≥ 0 replaces ``lateral_friction``; ``mu2`` ≥ 0 sets the axle scale to μ2/μ (wheel-link y is
    the axle); the creep model zeroes the rolling-direction scales (x, z), a lateral compliance the
    axle one too (docs/bullet_plant.md, "Friction"). ValueError naming the parameter otherwise.
    """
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
    friction = float(mu) if mu is not None else float(lateral_friction)
    if mu2 is not None:
        if friction <= 0:
            raise ValueError(f"mu2 = {mu2:g} needs a positive μ (lateral friction), got {friction:g}")
        aniso[1] = mu2 / friction  # wheel-link y = axle: the sideways direction
    mu2_ratio = aniso[1]  # μ2/μ: kept on friction patches
    if creep:
        aniso[0] = aniso[2] = 0.0  # the rolling direction is the creep contact's (contact.py)
    if compliance_lat > 0.0:
        aniso[1] = 0.0  # sideways creep too: Bullet's friction off in every direction
    return WheelFriction(friction, mu2_ratio, (aniso[0], aniso[1], aniso[2]), float(rolling_friction))
