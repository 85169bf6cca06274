"""Which plant parameters each backend honours: the rest, set to anything but its default, is refused.

ODE takes the prescribed slip profiles; PyBullet the contact, terrain and load parameters; MuJoCo
most of PyBullet's (its own contact instead of the creep law) and its solver settings. A refusal is
a :class:`~slip_ukf_ros.base.param_file.ConfigError` naming the parameter and what to do instead.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from slip_ukf_ros.base.param_file import ConfigError

PYBULLET_ONLY = (
    "contact_model",
    "slip_compliance_longitudinal",
    "slip_compliance_lateral",
    "ground_incline",
    "friction_patches",
    "tow_force",
    "payload_mass",
    "lateral_friction",
    "spinning_friction",
    "rolling_friction",
    "anisotropic_friction",
    "mu",
    "mu2",
    "physics_rate",
    "torso_height.times",
    "torso_height.values",
    "arm_swing.times",
    "arm_swing.values",
    "gui",
)
ODE_ONLY = ("slip_left.times", "slip_left.values", "slip_right.times", "slip_right.values")
MUJOCO_ONLY = ("mujoco_solref", "mujoco_solimp", "mujoco_solref_friction", "mujoco_cone")
#: pybullet parameters the mujoco backend cannot honour (its contact is MuJoCo's own, not the creep law)
MUJOCO_REFUSED = (
    "contact_model",
    "slip_compliance_longitudinal",
    "slip_compliance_lateral",
    "anisotropic_friction",
    "gui",
)


def check_backend_parameters(where: str, backend: str, given: dict[str, Any], defaults: Mapping[str, Any]) -> None:
    """Refuse plant parameters set in the file (or by --set) that the chosen backend ignores.

    Only values other than the default count: a complete parameter dump (metrics.json's
    ``params``, what analyze/reestimate write back) carries every parameter at its default.
    ``defaults``: the plant section's schema (name → Spec)."""
    if backend == "mujoco":
        return check_mujoco_parameters(where, given, defaults)
    foreign = (ODE_ONLY if backend == "pybullet" else PYBULLET_ONLY) + MUJOCO_ONLY
    names = [n for n, v in given.items() if n in foreign and v != defaults[n].default]
    if names:
        other = "mujoco" if names[0] in MUJOCO_ONLY else "ode" if backend == "pybullet" else "pybullet"
        raise ConfigError(
            f"{where}: plant.{names[0]} has no effect on backend {backend} (a {other} parameter"
            f"{'; also ' + ', '.join(names[1:]) if names[1:] else ''}); remove it or set plant.backend: {other}"
        )


def check_mujoco_parameters(where: str, given: dict[str, Any], defaults: Mapping[str, Any]) -> None:
    """Backend mujoco: refuse what it cannot honour (ODE's prescribed slip, the creep law, μ2 ≠ μ,
    a friction patch's creep compliance) and say how to install MuJoCo where it is missing."""
    import importlib.util

    names = [n for n, v in given.items() if n in ODE_ONLY + MUJOCO_REFUSED and v != defaults[n].default]
    if names:
        raise ConfigError(
            f"{where}: plant.{names[0]} has no effect on backend mujoco (MuJoCo's own contact"
            f"{'; also ' + ', '.join(names[1:]) if names[1:] else ''}); remove it (docs/mujoco_plant.md)"
        )
    mu = given.get("mu", -1.0) if given.get("mu", -1.0) >= 0 else given.get("lateral_friction", 1.0)
    if given.get("mu2", -1.0) >= 0 and given["mu2"] != mu:
        raise ConfigError(
            f"{where}: plant.mu2 {given['mu2']:g} differs from mu {mu:g}: backend mujoco has isotropic "
            "wheel friction; unset mu2 or set it to mu"
        )
    patches = given.get("friction_patches", [])
    default_c = defaults["slip_compliance_longitudinal"].default
    if any(c != default_c for c in patches[5::6]):
        raise ConfigError(
            f"{where}: plant.friction_patches: backend mujoco's patches carry mu only; set each "
            f"patch's 6th number (creep compliance) to {default_c:g}"
        )
    if importlib.util.find_spec("mujoco") is None:
        raise ConfigError(
            f"{where}: plant.backend mujoco needs the mujoco package: pip install 'mujoco==4.2.0' "
            "(or pip install -e '.[mujoco]'; make setup installs it)"
        )
