"""The robot's URDF: where it is, the torso/arm profiles, and a copy with the upper body frozen
(torso, head and arm merged into ``base_link`` with Pinocchio's composite inertia).

Used by :class:`slip_ukf_ros.plants.bullet.BulletPlant` when the torso and arm profiles are constant:
the same rigid-body system as the articulated model with torso and arm held still, in a third less
physics time (docs/bullet_plant.md). Lengths in m, angles in rad, URDF conventions.
"""

from __future__ import annotations

import math
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from slip_ukf_ros.base import inertia
from slip_ukf_ros.base.inertia import WHEEL_JOINTS

TORSO_JOINT = "torso_lift_joint"
ARM_JOINT = "arm_swing_joint"


def _fmt(values: Sequence[float]) -> str:
    return " ".join(repr(float(v)) for v in values)


def _rpy(R: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (URDF convention R = Rz·Ry·Rx) of a rotation matrix."""
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    if abs(R[2, 0]) < 1.0 - 1e-12:
        return np.array([math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])])
    return np.array([math.atan2(-R[1, 2], R[1, 1]), pitch, 0.0])


def _origin(element: ET.Element | None) -> tuple[np.ndarray, np.ndarray]:
    """Rotation and translation of a URDF ``<origin>`` element (identity when absent)."""
    if element is None:
        return np.eye(3), np.zeros(3)
    xyz = np.array([float(v) for v in element.get("xyz", "0 0 0").split()])
    r, p, y = (float(v) for v in element.get("rpy", "0 0 0").split())
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    R = np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )
    return R, xyz


def rigid_upper_body_urdf(urdf_path: str | Path, q_named: dict[str, float]) -> str:
    """URDF text of the robot with every joint but the two wheel joints frozen at ``q_named``.

    Links without collision geometry (torso, head, arm) are merged into one ``base_link`` whose
    inertia is their composite inertia from Pinocchio (:func:`inertia.rigid_inertia`) and which
    carries their visuals, moved to where the links are. Links with collision geometry (the
    casters) stay separate links, unchanged, on fixed joints at their frozen pose, so that they
    keep their own contact settings. The wheel joints and links are copied unchanged. PyBullet
    then simulates no torso/arm joints and no servo constraints: the same rigid-body system as
    the full model with torso and arm held still, in a third less time.
    """
    root = inertia.load(urdf_path).root
    joints = {j.get("name"): j for j in root.findall("joint")}
    links = {link.get("name"): link for link in root.findall("link")}
    wheel_links = set()
    for name in WHEEL_JOINTS:
        joint = joints.get(name)
        if joint is None or joint.find("parent").get("link") != "base_link":
            raise ValueError(f"{urdf_path}: {name} must exist and have base_link as parent")
        wheel_links.add(joint.find("child").get("link"))
    for joint in joints.values():
        if joint.find("parent").get("link") in wheel_links:
            raise ValueError(f"{urdf_path}: the wheel links must be leaves, {joint.get('name')} hangs on one")
    colliders = [
        name
        for name, link in links.items()
        if name not in wheel_links and name != "base_link" and link.find("collision") is not None
    ]
    placements = inertia.link_placements(urdf_path, q_named)
    m, com, inertia_c = inertia.rigid_inertia(urdf_path, q_named, WHEEL_JOINTS, tuple(colliders))

    out = ET.Element("robot", name=root.get("name", "robot") + "_rigid_upper_body")
    for material in root.findall("material"):
        out.append(material)
    base = ET.SubElement(out, "link", name="base_link")
    inertial = ET.SubElement(base, "inertial")
    ET.SubElement(inertial, "origin", xyz=_fmt(com), rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=repr(float(m)))
    Ic = [[float(v) for v in row] for row in inertia_c]
    ET.SubElement(
        inertial,
        "inertia",
        ixx=repr(Ic[0][0]),
        ixy=repr(Ic[0][1]),
        ixz=repr(Ic[0][2]),
        iyy=repr(Ic[1][1]),
        iyz=repr(Ic[1][2]),
        izz=repr(Ic[2][2]),
    )
    for name, link in links.items():
        if name in wheel_links or name in colliders:
            continue
        R_link, p_link = placements[name]
        for tag in ("visual", "collision"):
            for element in link.findall(tag):
                R_el, p_el = _origin(element.find("origin"))
                copy = ET.SubElement(base, tag)
                ET.SubElement(copy, "origin", xyz=_fmt(R_link @ p_el + p_link), rpy=_fmt(_rpy(R_link @ R_el)))
                for child in element:
                    if child.tag != "origin":
                        copy.append(child)
    for name in colliders:
        R_link, p_link = placements[name]
        out.append(links[name])
        joint = ET.SubElement(out, "joint", name=f"{name}_frozen_joint", type="fixed")
        ET.SubElement(joint, "parent", link="base_link")
        ET.SubElement(joint, "child", link=name)
        ET.SubElement(joint, "origin", xyz=_fmt(p_link), rpy=_fmt(_rpy(R_link)))
    for name in WHEEL_JOINTS:
        joint = joints[name]
        out.append(links[joint.find("child").get("link")])
        out.append(joint)
    return ET.tostring(out, encoding="unicode")


def frozen_urdf_file(urdf_path: Path, torso: float, arm: float) -> tuple[tempfile.TemporaryDirectory[str], Path]:
    """Write :func:`rigid_upper_body_urdf` at torso height ``torso`` (m) and arm swing ``arm`` (rad)
    to a temporary directory (removed by its ``cleanup()``); return it and the file."""
    frozen = {TORSO_JOINT: torso, ARM_JOINT: arm}
    model = inertia.load(urdf_path).model
    text = rigid_upper_body_urdf(urdf_path, {k: v for k, v in frozen.items() if model.existJointName(k)})
    tmpdir = tempfile.TemporaryDirectory(prefix="slip_ukf_bullet_")
    path = Path(tmpdir.name) / "rigid_upper_body.urdf"
    path.write_text(text)
    return tmpdir, path


def joint_profile(times: Sequence[float], values: Sequence[float], name: str) -> tuple[np.ndarray, np.ndarray]:
    """A joint's piecewise-linear target profile as checked arrays (times in s, values in the joint's
    unit: m for the torso, rad for the arm); ``ValueError`` naming ``name`` when the two lengths differ,
    either is empty or not finite, or the times decrease."""
    t = np.asarray(times, dtype=float).ravel()
    v = np.asarray(values, dtype=float).ravel()
    if t.size == 0 or t.size != v.size:
        raise ValueError(f"{name}: times and values must be non-empty and of equal length, got {t.size} and {v.size}")
    if np.any(np.diff(t) < 0) or not np.all(np.isfinite(t)) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name}: times must be finite and non-decreasing, values finite")
    return t, v


def profile_at(t: float, times: np.ndarray, values: np.ndarray) -> tuple[float, float]:
    """Piecewise-linear profile value and slope at ``t`` (held constant outside the breakpoints)."""
    value = float(np.interp(t, times, values))
    k = int(np.searchsorted(times, t, side="right"))
    if 0 < k < times.size and times[k] > times[k - 1]:
        slope = float((values[k] - values[k - 1]) / (times[k] - times[k - 1]))
    else:
        slope = 0.0
    return value, slope
