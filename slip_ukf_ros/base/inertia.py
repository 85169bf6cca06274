"""Mass and yaw inertia of the robot from its URDF, with Pinocchio (SPEC §2).

The model's ``m`` is the total mass and ``I`` the yaw inertia about the vertical axis through the
base centre, the ``base_link`` origin. Both come from the URDF for a given joint configuration
(torso lift, arm): the URDF is loaded with a free-flyer root joint, and the joint-space inertia
matrix ``M(q)`` of :func:`pinocchio.crba` has, in its free-flyer block, the composite rigid-body
inertia of the whole tree expressed in the ``base_link`` frame: ``M[0, 0]`` is the total mass and
``M[5, 5]`` the inertia about the ``base_link`` z axis. With the base level (as on the ground)
that axis is the vertical one.

A vertical prismatic joint (TIAGo's torso lift) moves mass along z only, so it changes the roll
and pitch inertia but not the yaw inertia; a yaw joint off the base's vertical axis (the arm swing)
does change it.

Joint positions are given by URDF joint name (``{"torso_lift_joint": 0.2}``); joints not named
stay at zero. Continuous joints (Pinocchio's 2-dimensional unit-circle joints) take an angle.
"""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from slip_ukf_ros.core.model import RobotParams

WHEEL_JOINTS = ("wheel_left_joint", "wheel_right_joint")


@dataclass(frozen=True)
class _Loaded:
    model: pin.Model
    root: ET.Element


def _fail(path: str, why: str) -> ValueError:
    why = " ".join(str(why).split())  # one line
    return ValueError(f"{path}: cannot use URDF ({why})")


@functools.lru_cache(maxsize=8)
def _load(path: str) -> _Loaded:
    """Parse the URDF once per (resolved) path: the Pinocchio model and the XML tree."""
    if not Path(path).is_file():
        raise _fail(path, "no such file")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise _fail(path, f"not valid XML: {exc}") from None
    if root.tag != "robot":
        raise _fail(path, f"root element is <{root.tag}>, expected <robot>")
    try:
        model = pin.buildModelFromUrdf(path, pin.JointModelFreeFlyer())
    except Exception as exc:  # Pinocchio raises ValueError/RuntimeError with multi-line text
        raise _fail(path, str(exc).splitlines()[0] if str(exc) else type(exc).__name__) from None
    return _Loaded(model=model, root=root)


def load(urdf_path: str | Path) -> _Loaded:
    """The cached Pinocchio model and XML tree of ``urdf_path`` (ValueError if unusable)."""
    return _load(str(Path(urdf_path).resolve()))


def configuration(model: pin.Model, q_named: dict[str, float] | None, where: str = "") -> np.ndarray:
    """Pinocchio configuration vector with the named joints set (others at their neutral value)."""
    q = pin.neutral(model)
    for name, value in (q_named or {}).items():
        if not model.existJointName(name):
            raise ValueError(f"{where}: no joint named {name!r} in the URDF")
        joint = model.joints[model.getJointId(name)]
        value = float(value)
        if joint.nq == 1:
            q[joint.idx_q] = value
        elif joint.nq == 2:  # continuous joint on the unit circle
            q[joint.idx_q : joint.idx_q + 2] = (math.cos(value), math.sin(value))
        else:
            raise ValueError(f"{where}: joint {name!r} has {joint.nq} coordinates, cannot set it from one number")
    return q


def composite_inertia(
    urdf_path: str | Path, q_named: dict[str, float] | None = None
) -> tuple[float, np.ndarray, np.ndarray]:
    """Whole-robot rigid-body inertia expressed in ``base_link`` at configuration ``q_named``.

    Returns:
        ``(m, c, I)``: total mass (kg), centre of mass in ``base_link`` (m, shape (3,)) and the
        rotational inertia about the ``base_link`` origin in ``base_link`` axes (kg·m², (3, 3)).
    """
    loaded = load(urdf_path)
    model = loaded.model
    data = model.createData()
    q = configuration(model, q_named, str(urdf_path))
    M = pin.crba(model, data, q)
    M6 = np.triu(M[:6, :6]) + np.triu(M[:6, :6], 1).T  # crba fills the upper triangle
    m = float(M6[0, 0])
    # Spatial inertia at the origin: [[m I3, −m ĉ], [m ĉ, I_o]] (linear part first in Pinocchio).
    c_hat = M6[3:6, 0:3] / m
    c = np.array([c_hat[2, 1], c_hat[0, 2], c_hat[1, 0]])
    return m, c, M6[3:6, 3:6].copy()


def mass_and_yaw_inertia(urdf_path: str | Path, q_named: dict[str, float] | None = None) -> tuple[float, float]:
    """Total mass (kg) and yaw inertia about the vertical axis through ``base_link`` (kg·m²)."""
    m, _, inertia = composite_inertia(urdf_path, q_named)
    return m, float(inertia[2, 2])


def _wheel_radius(loaded: _Loaded, joint_name: str, where: str) -> float:
    joint = loaded.root.find(f"joint[@name='{joint_name}']")
    if joint is None or joint.find("child") is None:
        raise ValueError(f"{where}: no joint {joint_name!r} with a child link")
    link_name = joint.find("child").get("link")
    link = loaded.root.find(f"link[@name='{link_name}']")
    shape = None if link is None else link.find("collision/geometry/*")
    if shape is None or shape.tag not in ("sphere", "cylinder") or shape.get("radius") is None:
        raise ValueError(f"{where}: link {link_name!r} needs a sphere or cylinder collision with a radius")
    return float(shape.get("radius"))


def wheel_geometry(urdf_path: str | Path) -> tuple[float, float]:
    """Wheel radius ``r`` (collision radius of the wheel links) and separation ``b`` (m).

    ``b`` is the distance between the two wheel joint origins at the neutral configuration;
    the two wheels must have the same radius (to 1e-9 m).
    """
    where = str(urdf_path)
    loaded = load(urdf_path)
    model = loaded.model
    radii = [_wheel_radius(loaded, name, where) for name in WHEEL_JOINTS]
    if abs(radii[0] - radii[1]) > 1e-9:
        raise ValueError(f"{where}: wheel radii differ ({radii[0]} vs {radii[1]} m)")
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    left, right = (data.oMi[model.getJointId(name)].translation for name in WHEEL_JOINTS)
    return radii[0], float(np.linalg.norm(left - right))


def link_placements(
    urdf_path: str | Path, q_named: dict[str, float] | None = None
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Pose ``(R (3, 3), p (3,))`` of every URDF link in ``base_link`` at configuration ``q_named``."""
    model = load(urdf_path).model
    data = model.createData()
    pin.framesForwardKinematics(model, data, configuration(model, q_named, str(urdf_path)))
    return {
        f.name: (data.oMf[k].rotation.copy(), data.oMf[k].translation.copy())
        for k, f in enumerate(model.frames)
        if f.type == pin.FrameType.BODY
    }


def _rpy_matrix(rpy: tuple[float, float, float]) -> np.ndarray:
    r, p, y = rpy
    return pin.rpy.rpyToMatrix(r, p, y)


def link_inertia(urdf_path: str | Path, link_name: str) -> pin.Inertia:
    """The ``<inertial>`` of one URDF link as a Pinocchio inertia in that link's frame."""
    root = load(urdf_path).root
    link = root.find(f"link[@name='{link_name}']")
    if link is None:
        raise ValueError(f"{urdf_path}: no link named {link_name!r}")
    inertial = link.find("inertial")
    if inertial is None:
        return pin.Inertia.Zero()
    origin = inertial.find("origin")
    xyz = np.array([float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()])
    rpy = tuple(float(v) for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split())
    mass = float(inertial.find("mass").get("value"))
    e = inertial.find("inertia")
    g = {k: float(e.get(k, 0.0)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    tensor = np.array([[g["ixx"], g["ixy"], g["ixz"]], [g["ixy"], g["iyy"], g["iyz"]], [g["ixz"], g["iyz"], g["izz"]]])
    R = _rpy_matrix(rpy)
    return pin.Inertia(mass, xyz, R @ tensor @ R.T)


def rigid_inertia(
    urdf_path: str | Path,
    q_named: dict[str, float] | None = None,
    exclude_joints: tuple[str, ...] = WHEEL_JOINTS,
    exclude_links: tuple[str, ...] = (),
) -> tuple[float, np.ndarray, np.ndarray]:
    """Inertia of the robot frozen at ``q_named``, without the subtrees of ``exclude_joints``
    and without the own inertia of ``exclude_links``.

    This is the single rigid body that the robot's upper part (base, torso, arm, head) forms
    when its joints are held: what the PyBullet plant loads as its base link when they do not move.

    Returns:
        ``(m, c, I_c)``: mass (kg), centre of mass in ``base_link`` (m) and the rotational inertia
        about that centre of mass in ``base_link`` axes (kg·m²).
    """
    model = load(urdf_path).model
    data = model.createData()
    pin.framesForwardKinematics(model, data, configuration(model, q_named, str(urdf_path)))
    excluded: set[int] = set()
    for name in exclude_joints:
        if not model.existJointName(name):
            raise ValueError(f"{urdf_path}: no joint named {name!r} in the URDF")
        excluded.add(model.getJointId(name))
    total = pin.Inertia.Zero()
    for j in range(1, model.njoints):
        k = j
        while k > 0 and k not in excluded:
            k = model.parents[k]
        if k == 0:
            total = total + data.oMi[j].act(model.inertias[j])
    for name in exclude_links:
        frame = model.getFrameId(name, pin.BODY)
        if frame >= model.nframes:
            raise ValueError(f"{urdf_path}: no link named {name!r}")
        total = _subtract(total, data.oMf[frame].act(link_inertia(urdf_path, name)))
    return float(total.mass), total.lever.copy(), total.inertia.copy()


def _subtract(a: pin.Inertia, b: pin.Inertia) -> pin.Inertia:
    """``a − b`` for spatial inertias (Pinocchio has no operator for it): via the 6×6 matrices."""
    M = a.matrix() - b.matrix()
    m = M[0, 0]
    if m <= 0:
        raise ValueError("removing a link's inertia left no mass")
    c_hat = M[3:6, 0:3] / m
    c = np.array([c_hat[2, 1], c_hat[0, 2], c_hat[1, 0]])
    inertia_c = M[3:6, 3:6] + m * c_hat @ c_hat
    return pin.Inertia(m, c, inertia_c)


def robot_params_from_urdf(urdf_path: str | Path, q_named: dict[str, float] | None = None) -> RobotParams:
    """:class:`RobotParams` of the URDF robot at configuration ``q_named``."""
    r, b = wheel_geometry(urdf_path)
    m, inertia = mass_and_yaw_inertia(urdf_path, q_named)
    return RobotParams(r=r, b=b, m=m, I=inertia)
