"""Scalar rotation helpers of the PyBullet plant, in double precision, row-major 3×3 tuples.

Written out with ``math`` on tuples: they run every control step, where NumPy's small-array calls
cost more than the arithmetic, and PyBullet's own helpers compute in single precision.
"""

from __future__ import annotations

import math
from collections.abc import Sequence


def quat_matrix(q: Sequence[float]) -> tuple[float, ...]:
    """Row-major 3×3 rotation matrix of a unit quaternion (x, y, z, w), in double precision.

    PyBullet's own helpers (getMatrixFromQuaternion, multiplyTransforms, ...) compute in single
    precision (errors ~1e-7): too coarse for the pose of a robot far from the origin.
    """
    x, y, z, w = q
    n = x * x + y * y + z * z + w * w
    s = 2.0 / n if n > 0.0 else 0.0
    return (
        1.0 - s * (y * y + z * z),
        s * (x * y - z * w),
        s * (x * z + y * w),
        s * (x * y + z * w),
        1.0 - s * (x * x + z * z),
        s * (y * z - x * w),
        s * (x * z - y * w),
        s * (y * z + x * w),
        1.0 - s * (x * x + y * y),
    )


def matrix_quat(m: Sequence[float]) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a row-major 3×3 rotation matrix."""
    trace = m[0] + m[4] + m[8]
    if trace > 0.0:
        s = 0.5 / math.sqrt(trace + 1.0)
        q = ((m[7] - m[5]) * s, (m[2] - m[6]) * s, (m[3] - m[1]) * s, 0.25 / s)
    elif m[0] > m[4] and m[0] > m[8]:
        s = 2.0 * math.sqrt(1.0 + m[0] - m[4] - m[8])
        q = (0.25 * s, (m[1] + m[3]) / s, (m[2] + m[6]) / s, (m[7] - m[5]) / s)
    elif m[4] > m[8]:
        s = 2.0 * math.sqrt(1.0 + m[4] - m[0] - m[8])
        q = ((m[1] + m[3]) / s, 0.25 * s, (m[5] + m[7]) / s, (m[2] - m[6]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m[8] - m[0] - m[4])
        q = ((m[2] + m[6]) / s, (m[5] + m[7]) / s, 0.25 * s, (m[3] - m[1]) / s)
    n = math.sqrt(sum(v * v for v in q))
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def matmul(a: Sequence[float], b: Sequence[float]) -> tuple[float, ...]:
    """Product of two row-major 3×3 matrices (written out: it runs every control step)."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = b
    return (
        a0 * b0 + a1 * b3 + a2 * b6,
        a0 * b1 + a1 * b4 + a2 * b7,
        a0 * b2 + a1 * b5 + a2 * b8,
        a3 * b0 + a4 * b3 + a5 * b6,
        a3 * b1 + a4 * b4 + a5 * b7,
        a3 * b2 + a4 * b5 + a5 * b8,
        a6 * b0 + a7 * b3 + a8 * b6,
        a6 * b1 + a7 * b4 + a8 * b7,
        a6 * b2 + a7 * b5 + a8 * b8,
    )
