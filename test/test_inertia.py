"""Mass and yaw inertia of the TIAGo-like URDF: Pinocchio (base/inertia.py) against PyBullet and
against an independent parallel-axis computation from the URDF's own numbers."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pybullet
import pytest
from pybullet_utils import bullet_client

from slip_ukf_ros.base import inertia
from slip_ukf_ros.core.model import RobotParams

URDF = Path(__file__).resolve().parents[1] / "urdf" / "tiago_like.urdf"


# --------------------------------------------------------------------------- independent reference
def _rpy(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def _origin(el: ET.Element | None) -> tuple[np.ndarray, np.ndarray]:
    if el is None:
        return np.eye(3), np.zeros(3)
    xyz = np.array([float(v) for v in el.get("xyz", "0 0 0").split()])
    return _rpy(*(float(v) for v in el.get("rpy", "0 0 0").split())), xyz


def reference_inertia(q: dict[str, float]) -> tuple[float, np.ndarray, np.ndarray]:
    """Total mass, COM and inertia about the base_link origin, by hand: URDF forward kinematics
    and the parallel-axis theorem I_o = Σ R I_c Rᵀ + m (|p|² E − p pᵀ). No Pinocchio."""
    root = ET.parse(URDF).getroot()
    links = {link.get("name"): link for link in root.findall("link")}
    children: dict[str, list[ET.Element]] = {}
    for joint in root.findall("joint"):
        children.setdefault(joint.find("parent").get("link"), []).append(joint)
    total_m, first, second = 0.0, np.zeros(3), np.zeros((3, 3))

    def visit(name: str, R: np.ndarray, p: np.ndarray) -> None:
        nonlocal total_m, first, second
        inertial = links[name].find("inertial")
        if inertial is not None:
            Ri, pi = _origin(inertial.find("origin"))
            m = float(inertial.find("mass").get("value"))
            e = inertial.find("inertia")
            g = {k: float(e.get(k, 0.0)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
            Ic = np.array(
                [[g["ixx"], g["ixy"], g["ixz"]], [g["ixy"], g["iyy"], g["iyz"]], [g["ixz"], g["iyz"], g["izz"]]]
            )
            Rc, c = R @ Ri, R @ pi + p
            total_m += m
            first = first + m * c
            second = second + Rc @ Ic @ Rc.T + m * (c @ c * np.eye(3) - np.outer(c, c))
        for joint in children.get(name, []):
            Rj, pj = _origin(joint.find("origin"))
            axis_el = joint.find("axis")
            axis = np.array([float(v) for v in (axis_el.get("xyz") if axis_el is not None else "1 0 0").split()])
            value = q.get(joint.get("name"), 0.0)
            Rm, pm = np.eye(3), np.zeros(3)
            if joint.get("type") in ("revolute", "continuous"):
                Rm = _axis_angle(axis, value)
            elif joint.get("type") == "prismatic":
                pm = axis / np.linalg.norm(axis) * value
            visit(joint.find("child").get("link"), R @ Rj @ Rm, R @ (Rj @ pm + pj) + p)

    visit("base_link", np.eye(3), np.zeros(3))
    return total_m, first / total_m, second


CONFIGS = [
    {},
    {"torso_lift_joint": 0.35},
    {"torso_lift_joint": 0.17, "arm_swing_joint": 1.0},
    {"arm_swing_joint": -2.0},
    {"arm_swing_joint": 2.75, "torso_lift_joint": 0.35},
    {"wheel_left_joint": 0.7, "wheel_right_joint": -2.1},
]


# --------------------------------------------------------------------------- tests
def test_pybullet_and_pinocchio_total_mass_agree() -> None:
    client = bullet_client.BulletClient(pybullet.DIRECT)
    try:
        body = client.loadURDF(str(URDF), flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
        links = range(-1, client.getNumJoints(body))
        bullet_mass = sum(client.getDynamicsInfo(body, k)[0] for k in links)
        assert client.getNumJoints(body) == 10  # 2 wheels, 4 casters, torso column, lift, head, arm
    finally:
        client.disconnect()
    xml_mass = sum(float(m.get("value")) for m in ET.parse(URDF).getroot().iter("mass"))
    m, _ = inertia.mass_and_yaw_inertia(URDF)
    assert bullet_mass == pytest.approx(m, abs=1e-9)
    assert m == pytest.approx(xml_mass, abs=1e-9)
    assert 60.0 < m < 66.0  # TIAGo-like: base 28.27 + wheels + torso 14.01 + 6.93 + arm/head


@pytest.mark.parametrize("q", CONFIGS)
def test_composite_inertia_matches_parallel_axis_reference(q: dict[str, float]) -> None:
    m_ref, c_ref, I_ref = reference_inertia(q)
    m, c, I = inertia.composite_inertia(URDF, q)
    assert m == pytest.approx(m_ref, abs=1e-9)
    np.testing.assert_allclose(c, c_ref, atol=1e-9)
    np.testing.assert_allclose(I, I_ref, atol=1e-9)
    assert inertia.mass_and_yaw_inertia(URDF, q) == pytest.approx((m_ref, I_ref[2, 2]), abs=1e-9)


def test_torso_lift_changes_the_inertia_by_the_parallel_axis_amount() -> None:
    _, _, low = reference_inertia({"torso_lift_joint": 0.0})
    _, _, high = reference_inertia({"torso_lift_joint": 0.35})
    _, _, p_low = inertia.composite_inertia(URDF, {"torso_lift_joint": 0.0})
    _, _, p_high = inertia.composite_inertia(URDF, {"torso_lift_joint": 0.35})
    np.testing.assert_allclose(p_high - p_low, high - low, atol=1e-9)
    # The lift moves 16.4 kg up by 0.35 m: roll and pitch inertia grow by several kg·m² ...
    assert p_high[0, 0] - p_low[0, 0] > 5.0 and p_high[1, 1] - p_low[1, 1] > 5.0
    # ... but a vertical lift moves no mass away from the vertical axis: yaw inertia unchanged.
    assert abs(p_high[2, 2] - p_low[2, 2]) < 1e-9


def test_arm_swing_changes_yaw_inertia_by_the_parallel_axis_amount() -> None:
    root = ET.parse(URDF).getroot()
    arm = root.find("link[@name='arm_link']/inertial")
    m_arm = float(arm.find("mass").get("value"))
    reach = np.array([float(v) for v in arm.find("origin").get("xyz").split()])
    joints = {j.get("name"): j for j in root.findall("joint")}
    shoulder = sum(
        np.array([float(v) for v in joints[n].find("origin").get("xyz").split()])
        for n in ("torso_fixed_joint", "torso_lift_joint", "arm_swing_joint")
    )
    _, I0 = inertia.mass_and_yaw_inertia(URDF, {"arm_swing_joint": 0.0})
    for phi in (0.5, math.pi / 2, -2.0, 2.75):
        c, s = math.cos(phi), math.sin(phi)
        turned = np.array([c * reach[0] - s * reach[1], s * reach[0] + c * reach[1], reach[2]])
        p0, p1 = shoulder + reach, shoulder + turned
        expected = m_arm * ((p1[0] ** 2 + p1[1] ** 2) - (p0[0] ** 2 + p0[1] ** 2))  # own I_zz is invariant
        _, I1 = inertia.mass_and_yaw_inertia(URDF, {"arm_swing_joint": phi})
        assert I1 - I0 == pytest.approx(expected, abs=1e-9)
    assert abs(expected) > 0.1  # the arm really matters: tenths of kg·m² out of ~1.6


def test_robot_params_from_urdf_geometry() -> None:
    root = ET.parse(URDF).getroot()
    radius = float(root.find("link[@name='wheel_left_link']/collision/geometry/sphere").get("radius"))
    y = [float(root.find(f"joint[@name='{n}']/origin").get("xyz").split()[1]) for n in inertia.WHEEL_JOINTS]
    params = inertia.robot_params_from_urdf(URDF, {"arm_swing_joint": 1.0})
    assert isinstance(params, RobotParams)
    assert params.r == radius == 0.0985
    assert params.b == pytest.approx(abs(y[0] - y[1]), abs=1e-12)
    assert params.b == pytest.approx(0.4044, abs=1e-12)
    m, I = inertia.mass_and_yaw_inertia(URDF, {"arm_swing_joint": 1.0})
    assert (params.m, params.I) == (m, I)


def test_rigid_inertia_plus_wheels_is_the_whole_robot() -> None:
    q = {"torso_lift_joint": 0.2, "arm_swing_joint": -0.8}
    m_all, c_all, I_all = inertia.composite_inertia(URDF, q)
    m_r, c_r, Ic_r = inertia.rigid_inertia(URDF, q)
    # shift the rigid part's inertia from its COM to the base origin, then add the two wheels
    I_sum = Ic_r + m_r * (c_r @ c_r * np.eye(3) - np.outer(c_r, c_r))
    first = m_r * c_r
    placements = inertia.link_placements(URDF, q)
    m_sum = m_r
    for link in ("wheel_left_link", "wheel_right_link"):
        w = inertia.link_inertia(URDF, link)
        R, p = placements[link]
        c = R @ w.lever + p
        I_sum = I_sum + R @ w.inertia @ R.T + w.mass * (c @ c * np.eye(3) - np.outer(c, c))
        first = first + w.mass * c
        m_sum += w.mass
    assert m_sum == pytest.approx(m_all, abs=1e-9)
    np.testing.assert_allclose(first / m_sum, c_all, atol=1e-9)
    np.testing.assert_allclose(I_sum, I_all, atol=1e-9)
    # leaving out the casters' own inertia removes exactly their mass
    casters = tuple(f"caster_{s}_link" for s in ("front_left", "front_right", "back_left", "back_right"))
    m_nc, _, _ = inertia.rigid_inertia(URDF, q, exclude_links=casters)
    assert m_r - m_nc == pytest.approx(4 * 0.1, abs=1e-12)


def test_model_is_cached_per_path() -> None:
    assert inertia.load(URDF) is inertia.load(str(URDF))


@pytest.mark.parametrize(
    "content, why",
    [
        (None, "no such file"),
        ("this is not xml <", "not valid XML"),
        ("<sdf version='1.6'/>", "expected <robot>"),
        (
            "<robot name='r'><link name='a'/><joint name='j' type='revolute'><parent link='a'/></joint></robot>",
            "cannot use URDF",
        ),
    ],
)
def test_bad_urdf_raises_one_line_value_error_naming_the_file(tmp_path: Path, content: str | None, why: str) -> None:
    path = tmp_path / "broken.urdf"
    if content is not None:
        path.write_text(content)
    with pytest.raises(ValueError) as info:
        inertia.mass_and_yaw_inertia(path)
    message = str(info.value)
    assert str(path) in message and why in message and "\n" not in message


def test_urdf_without_wheels_cannot_give_robot_params(tmp_path: Path) -> None:
    path = tmp_path / "no_wheels.urdf"
    path.write_text(
        "<robot name='r'><link name='base_link'><inertial><mass value='1'/>"
        "<inertia ixx='1' ixy='0' ixz='0' iyy='1' iyz='0' izz='1'/></inertial></link></robot>"
    )
    assert inertia.mass_and_yaw_inertia(path) == pytest.approx((1.0, 1.0))
    with pytest.raises(ValueError, match="wheel_left_joint"):
        inertia.robot_params_from_urdf(path)


def test_unknown_joint_name_is_rejected() -> None:
    with pytest.raises(ValueError, match="no joint named 'elbow'"):
        inertia.mass_and_yaw_inertia(URDF, {"elbow": 1.0})
