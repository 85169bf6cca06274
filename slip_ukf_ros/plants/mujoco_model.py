"""The MuJoCo world of :class:`slip_ukf_ros.plants.mujoco.MujocoPlant`, built with MjSpec.

``urdf/tiago_like.urdf`` is loaded as it is (MuJoCo's URDF reader: both wheel hinges, the torso
slide, the arm hinge; masses and inertias from the file's ``<inertial>`` elements; fixed links
fused into their parents), then edited as a spec: a free joint on ``base_link``, a floor plane,
one explicit contact pair per wheel and per caster (every other collision off), motor actuators on
the wheel hinges (axle torque, N·m, limited to the effort limit), position servos on the torso and
the arm, the payload on the base link's centre of mass and gravity tilted by the incline (as
:mod:`.terrain` does for PyBullet). Units SI; world = the ground frame (z along its normal).

This is the only module that imports ``mujoco`` (with :mod:`.mujoco`, which imports it from here).
"""

from __future__ import annotations

from dataclasses import dataclass

try:
    import mujoco
except ImportError as exc:  # pragma: no cover - exercised on machines without the package
    raise ImportError(
        "plant.backend mujoco needs the mujoco package: pip install 'mujoco==4.2.0' "
        "(or pip install -e '.[mujoco]'; make setup installs it)"
    ) from exc

from slip_ukf_ros.base.inertia import WHEEL_JOINTS
from slip_ukf_ros.plants import terrain
from slip_ukf_ros.plants.frozen_urdf import ARM_JOINT, TORSO_JOINT
from slip_ukf_ros.plants.mujoco_friction import CASTER_SOLIMP, CASTER_SOLREF, WheelContact

FLOOR = "floor"
FREE_JOINT = "base_free"
BASE_BODY = "base_link"
TORSO_SERVO = (2000.0, 2.0e5)  # force limit N, stiffness N/m (the PyBullet plant's 2000 N servo)
ARM_SERVO = (200.0, 2.0e4)  # torque limit N·m, stiffness N·m/rad
SERVO_DAMPING = 0.1  # s: damping = stiffness × this (critically damped well below the step rate)


@dataclass(frozen=True)
class World:
    """A compiled model with the ids the plant reads every step.

    Attributes:
        model: the ``mujoco.MjModel``.
        wheel_bodies / wheel_dofs / wheel_pairs / wheel_geoms: per wheel (left, right).
        caster_geoms: the caster collision geoms.
        base_body: ``base_link``'s body id; ``qpos_base`` / ``dof_base`` its free joint's addresses.
        torso_qpos / arm_qpos: qpos address of the torso slide / arm hinge (None if absent).
        wheel_actuators / torso_actuator / arm_actuator: actuator ids (None if absent).
    """

    model: object
    wheel_bodies: tuple[int, int]
    wheel_dofs: tuple[int, int]
    wheel_pairs: tuple[int, int]
    wheel_geoms: tuple[int, int]
    caster_geoms: tuple[int, ...]
    base_body: int
    qpos_base: int
    dof_base: int
    torso_qpos: int | None
    arm_qpos: int | None
    wheel_actuators: tuple[int, int]
    torso_actuator: int | None
    arm_actuator: int | None


def _spec_from_urdf(urdf_text: str) -> mujoco.MjSpec:
    """The URDF as a spec, every collision geom named after its body (the URDF's are unnamed)."""
    spec = mujoco.MjSpec.from_string(urdf_text)
    spec.compiler.discardvisual = True
    for joint in WHEEL_JOINTS:
        if spec.joint(joint) is None:
            raise ValueError(f"URDF: missing joint {joint}")
    for geom in spec.geoms:
        if not geom.name:
            geom.name = f"{geom.parent.name}_collision"
        geom.contype = 0  # collisions only through the explicit pairs below
        geom.conaffinity = 0
    return spec


def _add_pairs(spec: mujoco.MjSpec, wheel_geoms: list[str], caster_geoms: list[str], contact: WheelContact) -> None:
    for name in wheel_geoms:
        pair = spec.add_pair()
        pair.name = f"{name}_floor"
        pair.geomname1, pair.geomname2 = FLOOR, name
        pair.condim = contact.condim
        pair.friction = list(contact.friction)
        pair.solref = list(contact.solref)
        pair.solreffriction = list(contact.solref_friction)
        pair.solimp = list(contact.solimp)
    for name in caster_geoms:
        pair = spec.add_pair()
        pair.name = f"{name}_floor"
        pair.geomname1, pair.geomname2 = FLOOR, name
        pair.condim = 1  # frictionless
        pair.solref = list(CASTER_SOLREF)
        pair.solimp = list(CASTER_SOLIMP)


def _add_actuators(spec: mujoco.MjSpec, effort_limit: float) -> None:
    for joint in WHEEL_JOINTS:
        act = spec.add_actuator()
        act.name, act.target, act.trntype = f"{joint}_motor", joint, mujoco.mjtTrn.mjTRN_JOINT
        act.ctrllimited = 1
        act.ctrlrange = [-effort_limit, effort_limit]
    for joint, (limit, kp) in ((TORSO_JOINT, TORSO_SERVO), (ARM_JOINT, ARM_SERVO)):
        if spec.joint(joint) is None:
            continue
        act = spec.add_actuator()
        act.name, act.target, act.trntype = f"{joint}_servo", joint, mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_position(kp=kp, kv=kp * SERVO_DAMPING)
        act.forcelimited = 1
        act.forcerange = [-limit, limit]


def build_world(
    urdf_text: str,
    contact: WheelContact,
    *,
    physics_dt: float,
    wheel_radius: float,
    incline: float = 0.0,
    payload_mass: float = 0.0,
    effort_limit: float = 6.0,
) -> World:
    """Compile the world (module docstring) from the URDF's text; ValueError on a URDF without the
    wheel joints. ``physics_dt`` s, ``wheel_radius`` m (the base's start height), ``incline`` rad,
    ``payload_mass`` kg, ``effort_limit`` N·m."""
    spec = _spec_from_urdf(urdf_text)
    base = spec.body(BASE_BODY)
    if base is None:
        raise ValueError(f"URDF: no link named {BASE_BODY}")
    base.add_freejoint(name=FREE_JOINT)
    base.pos = [0.0, 0.0, wheel_radius]
    if payload_mass > 0:
        base.mass = base.mass + payload_mass  # at the base link's centre of mass, its inertia kept
    spec.worldbody.add_geom(name=FLOOR, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 1.0])
    wheel_links = [spec.joint(j).parent.name for j in WHEEL_JOINTS]
    wheel_geoms = [g.name for g in spec.geoms if g.parent.name in wheel_links]
    wheel_geoms.sort(key=lambda n: wheel_links.index(spec.geom(n).parent.name))
    if len(wheel_geoms) != 2:
        raise ValueError("URDF: each drive wheel needs exactly one collision geometry")
    casters = [g.name for g in spec.geoms if g.name not in wheel_geoms and g.name != FLOOR]
    _add_pairs(spec, wheel_geoms, casters, contact)
    _add_actuators(spec, effort_limit)
    opt = spec.option
    opt.timestep = physics_dt
    opt.gravity = list(terrain.gravity_vector(incline))
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC if contact.cone == "elliptic" else mujoco.mjtCone.mjCONE_PYRAMIDAL
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST  # the servos' damping integrated implicitly
    model = spec.compile()
    return _ids(model, wheel_geoms, casters)


def _ids(model: mujoco.MjModel, wheel_geoms: list[str], casters: list[str]) -> World:
    def jid(name: str) -> int | None:
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        return None if j < 0 else j

    def aid(name: str) -> int | None:
        a = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
        return None if a < 0 else a

    wheels = [jid(n) for n in WHEEL_JOINTS]
    free, torso, arm = jid(FREE_JOINT), jid(TORSO_JOINT), jid(ARM_JOINT)
    return World(
        model=model,
        wheel_bodies=tuple(int(model.jnt_bodyid[j]) for j in wheels),
        wheel_dofs=tuple(int(model.jnt_dofadr[j]) for j in wheels),
        wheel_pairs=tuple(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_PAIR, f"{g}_floor") for g in wheel_geoms),
        wheel_geoms=tuple(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in wheel_geoms),
        caster_geoms=tuple(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in casters),
        base_body=int(model.jnt_bodyid[free]),
        qpos_base=int(model.jnt_qposadr[free]),
        dof_base=int(model.jnt_dofadr[free]),
        torso_qpos=None if torso is None else int(model.jnt_qposadr[torso]),
        arm_qpos=None if arm is None else int(model.jnt_qposadr[arm]),
        wheel_actuators=tuple(aid(f"{n}_motor") for n in WHEEL_JOINTS),
        torso_actuator=aid(f"{TORSO_JOINT}_servo"),
        arm_actuator=aid(f"{ARM_JOINT}_servo"),
    )
