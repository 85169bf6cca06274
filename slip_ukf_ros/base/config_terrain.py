"""The check of ``plant.friction_patches`` (plants/terrain.py): one home, used when a parameter
file is loaded (:func:`slip_ukf_ros.base.config.check_consistency`) and when a plant is built."""

from __future__ import annotations

import math
from collections.abc import Sequence

#: the numbers of one patch, in order (x, y in m in the ground frame; mu; compliance per unit F/N)
PATCH_FIELDS = ("x_min", "y_min", "x_max", "y_max", "mu", "slip_compliance_longitudinal")


def friction_patch_problem(flat: Sequence[float]) -> str | None:
    """What is wrong with ``friction_patches`` (6 numbers a patch), one line starting with the
    parameter's name, or None: a patch needs finite numbers, x_min ≤ x_max, y_min ≤ y_max,
    mu ≥ 0 and a slip compliance > 0."""
    values = [float(v) for v in flat]
    if len(values) % 6:
        return f"friction_patches: 6 numbers a patch ({', '.join(PATCH_FIELDS)}), got {len(values)}"
    for k in range(0, len(values), 6):
        x_min, y_min, x_max, y_max, mu, compliance = values[k : k + 6]
        if not all(math.isfinite(v) for v in values[k : k + 6]):
            return f"friction_patches: patch {k // 6} has a non-finite number"
        if x_max < x_min or y_max < y_min:
            return f"friction_patches: patch {k // 6} needs x_min ≤ x_max and y_min ≤ y_max, got {values[k : k + 4]}"
        if mu < 0 or compliance <= 0:
            return (
                f"friction_patches: patch {k // 6} needs mu ≥ 0 and slip compliance > 0, got {mu:g} and {compliance:g}"
            )
    return None
