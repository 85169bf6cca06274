"""Wheel–ground contact of the MuJoCo plant: the friction users know, as MuJoCo's contact pair.

No MuJoCo import here (the mapping is plain arithmetic, tested without the engine).

Mapping (one explicit ``<pair>`` per drive wheel and the floor, so no geom-mixing rule applies):

- μ: ``plant.mu`` (Gazebo's μ) if ≥ 0, else ``plant.lateral_friction`` → ``friction[0:2]`` (both
  tangent directions: MuJoCo's friction is isotropic here, see μ2 below).
- μ2 (Gazebo's second direction, ``plant.mu2``) must equal μ or be unset: MuJoCo orients a
  sphere–plane contact's tangent frame from the plane normal alone, not from the wheel, so an
  anisotropic μ/μ2 cannot be tied to the rolling and axle directions. Refused otherwise.
- ``plant.spinning_friction`` (m; torque = coefficient × N) → ``friction[2]``, torsional, with
  ``condim`` 4; ``plant.rolling_friction`` (m; moment = coefficient × N) → ``friction[3:5]`` with
  ``condim`` 6. Same units and meaning as MuJoCo's. Both zero: ``condim`` 3 (sliding only).
- The friction cone is elliptic (``option.cone``): traction and side force share one friction
  circle ‖(f_long, f_lat)‖ ≤ μN, unlike the creep plant, whose sideways grip is separate.
- ``plant.mujoco_solref`` (time constant s, damping ratio) and ``plant.mujoco_solimp`` (d_min,
  d_max, width m, mid, power) are the pair's; ``plant.mujoco_solref_friction`` (0, 0: the same as
  solref) softens the friction rows alone. MuJoCo's contact is soft: inside the cone a wheel
  creeps at a slip velocity proportional to its traction force, v_s ≈ F·(1 − d)/d·Ã·d_max·τ/2 (Ã the
  contact's inverse inertia, d the impedance, τ the time constant): viscous, independent of the
  normal force and of the speed, where Gazebo's WheelSlip makes the slip *ratio* proportional to
  F/N (docs/mujoco_plant.md has the derivation and the measured values).

The casters are frictionless (``condim`` 1) and softer than the wheels (``CASTER_SOLREF``) so that
the drive wheels keep the load, as PMB2's sprung casters do and as the PyBullet plant's do.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

#: MuJoCo's defaults (time constant s, damping ratio) and (d_min, d_max, width m, mid, power)
DEFAULT_SOLREF = (0.02, 1.0)
DEFAULT_SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)
#: caster contacts: impedance rising from 0 over 2 mm of penetration, so that the wheels carry the weight
#: at rest (306.9 of 307.8 N each) and the base pitches 0.004 rad at 1 m/s² (docs/mujoco_plant.md)
CASTER_SOLREF = (0.02, 1.0)
CASTER_SOLIMP = (0.0, 0.95, 0.002, 0.5, 2.0)
CONES = ("elliptic", "pyramidal")


@dataclass(frozen=True)
class WheelContact:
    """MuJoCo contact-pair settings of a drive wheel on the floor.

    Attributes:
        friction: (sliding, sliding, torsional m, rolling m, rolling m), MuJoCo's 5-vector.
        condim: 3 (sliding), 4 (+ torsional) or 6 (+ rolling).
        solref: (time constant s, damping ratio) of the contact.
        solref_friction: the friction rows' (0, 0: as ``solref``).
        solimp: (d_min, d_max, width m, mid, power).
        cone: "elliptic" or "pyramidal".
    """

    friction: tuple[float, float, float, float, float]
    condim: int
    solref: tuple[float, float]
    solref_friction: tuple[float, float]
    solimp: tuple[float, float, float, float, float]
    cone: str = "elliptic"

    @property
    def mu(self) -> float:
        """The sliding friction coefficient μ."""
        return self.friction[0]

    def with_mu(self, mu: float) -> tuple[float, float, float, float, float]:
        """The friction 5-vector with μ replaced (a friction patch): torsion and rolling kept."""
        return (mu, mu, *self.friction[2:])


def _check_pair(name: str, values: Sequence[float], n: int) -> tuple[float, ...]:
    out = tuple(float(v) for v in values)
    if len(out) != n or not all(math.isfinite(v) for v in out):
        raise ValueError(f"{name} must be {n} finite numbers, got {list(values)!r}")
    return out


def check_solref(name: str, values: Sequence[float], allow_zero: bool = False) -> tuple[float, float]:
    """(time constant s > 0, damping ratio > 0); (0, 0) where ``allow_zero`` (= use solref)."""
    tc, ratio = _check_pair(name, values, 2)
    if allow_zero and tc == 0.0 and ratio == 0.0:
        return (0.0, 0.0)
    if not (tc > 0 and ratio > 0):
        raise ValueError(f"{name} needs a time constant > 0 s and a damping ratio > 0, got {[tc, ratio]}")
    return (tc, ratio)


def check_solimp(name: str, values: Sequence[float]) -> tuple[float, float, float, float, float]:
    """(d_min, d_max, width, mid, power): 0 ≤ d_min ≤ d_max < 1, width > 0, 0 < mid < 1, power ≥ 1."""
    dmin, dmax, width, mid, power = _check_pair(name, values, 5)
    if not (0.0 <= dmin <= dmax < 1.0 and width > 0 and 0.0 < mid < 1.0 and power >= 1.0):
        raise ValueError(
            f"{name} needs 0 <= d_min <= d_max < 1, width > 0 m, 0 < mid < 1 and power >= 1, got "
            f"{[dmin, dmax, width, mid, power]}"
        )
    return (dmin, dmax, width, mid, power)


def wheel_contact(
    lateral_friction: float,
    spinning_friction: float,
    rolling_friction: float,
    mu: float | None,
    mu2: float | None,
    solref: Sequence[float] = DEFAULT_SOLREF,
    solimp: Sequence[float] = DEFAULT_SOLIMP,
    solref_friction: Sequence[float] = (0.0, 0.0),
    cone: str = "elliptic",
) -> WheelContact:
    """The wheel–floor pair from the plant's friction parameters (module docstring: the mapping).

    ``mu`` / ``mu2`` None or < 0: unset (the schema's −1). ValueError naming a parameter MuJoCo
    cannot honour (μ2 ≠ μ) or a value out of range.
    """
    sliding = float(mu) if mu is not None and mu >= 0 else float(lateral_friction)
    if not (math.isfinite(sliding) and sliding >= 0):
        raise ValueError(f"mu / lateral_friction must be a friction coefficient >= 0, got {sliding!r}")
    if mu2 is not None and mu2 >= 0 and mu2 != sliding:
        raise ValueError(
            f"plant.mu2 {mu2:g} differs from mu {sliding:g}: backend mujoco has isotropic wheel friction "
            "(a sphere-plane contact's tangent frame does not follow the wheel); unset mu2 or set it to mu"
        )
    for name, value in (("spinning_friction", spinning_friction), ("rolling_friction", rolling_friction)):
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be a length >= 0 m, got {value!r}")
    if cone not in CONES:
        raise ValueError(f"mujoco_cone must be one of {', '.join(CONES)}, got {cone!r}")
    condim = 6 if rolling_friction > 0 else 4 if spinning_friction > 0 else 3
    return WheelContact(
        friction=(sliding, sliding, float(spinning_friction), float(rolling_friction), float(rolling_friction)),
        condim=condim,
        solref=check_solref("mujoco_solref", solref),
        solref_friction=check_solref("mujoco_solref_friction", solref_friction, allow_zero=True),
        solimp=check_solimp("mujoco_solimp", solimp),
        cone=cone,
    )
