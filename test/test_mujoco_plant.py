"""The MuJoCo plant (``plant.backend: mujoco``) on the real engine: it loads and steps, its masses and
inertias are the URDF's (MuJoCo against Pinocchio), wheels slip when the torque asks more than
friction carries, the incline, tow, payload and patches show, and what it cannot honour is refused
with exit 2 (also on a machine without MuJoCo)."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from conftest import PARAMS

from slip_ukf_ros.base import inertia
from slip_ukf_ros.base.resources import default_urdf_path
from slip_ukf_ros.plants.mujoco_friction import wheel_contact

mujoco = pytest.importorskip("mujoco")
from slip_ukf_ros.plants.mujoco import MujocoPlant  # noqa: E402

G = 9.81
QUIET = [0.0] * 5  # no measurement noise


def mujoco_mass_and_yaw_inertia(plant: MujocoPlant) -> tuple[float, float]:
    """Total mass (kg) and yaw inertia about base_link's vertical axis (kg·m²) of the compiled model."""
    m, d = plant.world.model, mujoco.MjData(plant.world.model)
    mujoco.mj_forward(m, d)  # qpos0: base at the origin, level; torso/arm at their reference
    origin = d.xpos[plant.world.base_body]
    izz = 0.0
    for b in range(1, m.nbody):
        R = d.ximat[b].reshape(3, 3)
        dx, dy = d.xipos[b][:2] - origin[:2]
        izz += (R @ np.diag(m.body_inertia[b]) @ R.T)[2, 2] + m.body_mass[b] * (dx * dx + dy * dy)
    return float(m.body_mass[1:].sum()), float(izz)


@pytest.mark.parametrize("arm", [0.0, 1.2])
def test_mujoco_and_pinocchio_agree_on_mass_and_yaw_inertia(arm: float) -> None:
    urdf = default_urdf_path()
    full = MujocoPlant(torso_times=[0.0, 1.0], torso_values=[0.0, 0.1])  # torso moves: the URDF's joints kept
    m_full, izz_full = mujoco_mass_and_yaw_inertia(full)
    m_pin, izz_pin = inertia.mass_and_yaw_inertia(urdf)
    assert m_full == pytest.approx(m_pin, rel=1e-9)
    assert izz_full == pytest.approx(izz_pin, rel=1e-6)
    frozen = MujocoPlant(arm_values=[arm], torso_values=[0.2])  # constant profiles: frozen upper body
    m_fr, izz_fr = mujoco_mass_and_yaw_inertia(frozen)
    m_pin, izz_pin = inertia.mass_and_yaw_inertia(urdf, {"arm_swing_joint": arm, "torso_lift_joint": 0.2})
    assert m_fr == pytest.approx(m_pin, rel=1e-9)
    assert izz_fr == pytest.approx(izz_pin, rel=1e-6)


def test_loads_steps_and_reports_a_full_sample() -> None:
    plant = MujocoPlant(measurement_noise_std=QUIET, initial_pose=(1.0, -2.0, 0.7))
    s0 = plant.reset()
    assert s0.pose == pytest.approx([1.0, -2.0, 0.7], abs=1e-12)
    # at rest the two wheels carry the weight (the casters only what pitches the base)
    weight = s0.model.m * G
    carried = s0.extra["normal_force_left"] + s0.extra["normal_force_right"] + s0.extra["caster_normal_force"]
    assert carried == pytest.approx(weight, rel=1e-3)
    assert s0.extra["normal_force_left"] > 0.45 * weight
    assert s0.gravity_body == pytest.approx([0.0, 0.0, -G], abs=1e-3)
    for _ in range(100):
        s = plant.step(np.array([2.0, 2.0]))
    assert s.t == pytest.approx(1.0)
    assert s.twist[0] > 0.3 and abs(s.twist[1]) < 1e-6  # straight ahead, heading 0.7 rad
    assert math.atan2(s.pose[1] + 2.0, s.pose[0] - 1.0) == pytest.approx(0.7, abs=1e-6)
    for v in (s.measurement, s.pose, s.wheel_speed, s.slip, s.slip_velocity, s.body_accel, s.gravity_body):
        assert np.all(np.isfinite(v))
    # forward acceleration ≈ 2·τ/r / (m + 2 J/r²) (no slip to speak of at μ = 1)
    J = 0.00839
    expected = 2 * 2.0 / 0.0985 / (s.model.m + 2 * J / 0.0985**2)
    assert s.body_accel[0] == pytest.approx(expected, rel=0.05)
    assert s.extra["applied_torque_left"] == 2.0
    s = plant.step(np.array([50.0, -50.0]))  # clamped to the effort limit, as on PyBullet
    assert (s.extra["applied_torque_left"], s.extra["applied_torque_right"]) == (6.0, -6.0)


def test_slip_appears_when_the_torque_exceeds_what_friction_carries() -> None:
    """6 N·m per wheel asks for 61 N of traction; at μ = 0.05 the wheel carries μN ≈ 15 N and spins
    up, sliding; at μ = 1 the same torque rolls with a slip of a few tenths of a percent."""
    slips, forces = {}, {}
    for mu in (1.0, 0.05):
        plant = MujocoPlant(mu=mu, measurement_noise_std=QUIET)
        plant.reset()
        for _ in range(100):
            s = plant.step(np.array([6.0, 6.0]))
        slips[mu] = s.slip.copy()
        forces[mu] = (s.extra["friction_force_left"], mu * s.extra["normal_force_left"])
    assert np.all(slips[0.05] > 0.5), slips
    assert np.all(np.abs(slips[1.0]) < 0.02), slips
    f, cap = forces[0.05]
    assert f == pytest.approx(cap, rel=0.05)  # sliding: the friction force is μN


def test_incline_tow_and_payload_show() -> None:
    alpha = math.radians(5.0)
    plant = MujocoPlant(ground_incline=alpha, measurement_noise_std=QUIET)  # facing +x, uphill
    s = plant.reset()
    # within the settled base's pitch (< 1 mrad)
    assert s.gravity_body == pytest.approx([-G * math.sin(alpha), 0.0, -G * math.cos(alpha)], abs=0.01)
    for _ in range(50):
        s = plant.step(np.zeros(2))  # free-wheeling: rolls back down
    J, r = 0.00839, 0.0985
    expected = -G * math.sin(alpha) * s.model.m / (s.model.m + 2 * J / r**2)
    assert s.body_accel[0] == pytest.approx(expected, rel=0.05)
    # a 60 N tow at steady speed is carried by 60 N of traction
    towed = MujocoPlant(tow_force=60.0, measurement_noise_std=QUIET)
    towed.reset()
    s = towed.reset()
    for _ in range(400):  # a speed servo to 0.5 m/s around the torque the tow needs
        tau = min(6.0, max(-6.0, 60.0 * r / 2 + 20.0 * (0.5 - s.twist[0])))
        s = towed.step(np.array([tau, tau]))
    assert s.twist[0] == pytest.approx(0.5, abs=0.02)
    assert s.extra["friction_force_left"] + s.extra["friction_force_right"] == pytest.approx(60.0, rel=0.1)
    heavy = MujocoPlant(payload_mass=20.0)
    assert heavy.world.model.body_mass.sum() == pytest.approx(62.758 + 20.0, abs=1e-6)


def test_a_friction_patch_changes_mu_under_its_wheel() -> None:
    plant = MujocoPlant(friction_patches=[0.5, 0.05, 5.0, 1.0, 0.2, 0.1], measurement_noise_std=QUIET)
    plant.reset()
    pairs = plant.world.wheel_pairs
    for _ in range(200):
        s = plant.step(np.array([1.5, 1.5]))
    assert s.pose[0] > 0.7
    assert plant.world.model.pair_friction[pairs[0], 0] == pytest.approx(0.2)  # left wheel (y = +0.2) on it
    assert plant.world.model.pair_friction[pairs[1], 0] == pytest.approx(1.0)


def test_friction_mapping() -> None:
    c = wheel_contact(0.7, 0.0, 0.0, None, None)
    assert (c.friction[:2], c.condim) == ((0.7, 0.7), 3)
    c = wheel_contact(0.7, 0.01, 0.0, 0.4, 0.4)  # Gazebo μ overrides lateral_friction
    assert (c.friction[:3], c.condim) == ((0.4, 0.4, 0.01), 4)
    c = wheel_contact(1.0, 0.0, 0.003, None, None)
    assert (c.friction[3:], c.condim) == ((0.003, 0.003), 6)
    with pytest.raises(ValueError, match="mu2"):
        wheel_contact(1.0, 0.0, 0.0, 1.0, 0.5)
    with pytest.raises(ValueError, match="mujoco_solimp"):
        wheel_contact(1.0, 0.0, 0.0, None, None, solimp=(0.9, 1.2, 0.001, 0.5, 2))


REFUSED = [
    (
        "e9_creep_incline_circle",
        ["plant.backend=mujoco"],
        "slip_compliance_longitudinal has no effect on backend mujoco",
    ),
    ("e9_mujoco_incline_circle", ["plant.mu2=0.5"], "mu2"),
    ("e9_mujoco_incline_circle", ["plant.contact_model=coulomb"], "contact_model has no effect on backend mujoco"),
    ("e10_mujoco_patch_line", ["plant.friction_patches=[3,0,18,2,0.2,1.5]"], "patches carry mu only"),
    ("e9_creep_incline_circle", ["plant.mujoco_solref=[0.05,1]"], "mujoco_solref has no effect on backend pybullet"),
]


@pytest.mark.parametrize(("stem", "sets", "message"), REFUSED)
def test_what_mujoco_cannot_honour_is_refused_with_exit_2(tmp_path, stem: str, sets: list[str], message: str) -> None:
    args = [sys.executable, "-m", "slip_ukf_ros.app.sim", str(PARAMS / f"{stem}.yaml"), "--out", str(tmp_path / "r")]
    for s in sets:
        args += ["--set", s]
    run = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert run.returncode == 2, run.stderr
    assert message in run.stderr and len(run.stderr.strip().splitlines()) == 1, run.stderr
    assert not (tmp_path / "r").exists()


def test_a_machine_without_mujoco_is_told_how_to_get_it(tmp_path) -> None:
    code = (
        "import sys; sys.modules['mujoco'] = None\n"  # as if the package were not installed
        "from slip_ukf_ros.app.sim import main\n"
        f"sys.exit(main([{str(PARAMS / 'e9_mujoco_incline_circle.yaml')!r}, '--out', {str(tmp_path / 'r')!r}]))"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert run.returncode == 2, run.stderr
    assert "pip install 'mujoco==4.2.0'" in run.stderr and len(run.stderr.strip().splitlines()) == 1
    # and the other backends do not need it
    code = code.replace("e9_mujoco_incline_circle", "e9_creep_incline_circle").replace(
        "'--out'", "'--set', 'duration=0.5', '--out'"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr


def test_only_the_mujoco_backend_imports_mujoco() -> None:
    """A PyBullet plant, the nodes' modules and loading a MuJoCo file (validation) leave mujoco
    unloaded; building the MuJoCo plant loads it."""
    code = (
        "import json, sys\n"
        "from slip_ukf_ros.base.config import load_config\n"
        "from slip_ukf_ros.compose.factory import make_plant, random_streams, robot_params\n"
        "import slip_ukf_ros.nodes.estimator, slip_ukf_ros.nodes.controller, slip_ukf_ros.nodes.plant\n"
        f"c = load_config({str(PARAMS / 'e9_creep_incline_circle.yaml')!r})\n"
        "make_plant(c, robot_params(c.shared), random_streams(1)[0]).close()\n"
        f"m = load_config({str(PARAMS / 'e9_mujoco_incline_circle.yaml')!r})\n"
        "before = 'mujoco' in sys.modules\n"
        "make_plant(m, robot_params(m.shared), random_streams(1)[0]).close()\n"
        "print(json.dumps([before, 'mujoco' in sys.modules]))\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    assert run.stdout.strip().splitlines()[-1] == "[false, true]"
