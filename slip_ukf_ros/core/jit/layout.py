"""The one table of the flat float arrays the filter kernels take: what sits at which offset.

numba dispatches on argument types, so the filter's constants travel as one float64 array per
kind rather than as a tuple of arrays; the kernels read them at the offsets named here (module
constants: numba compiles them in as literals, so naming them costs nothing at run time).

- **model** ``m`` (:data:`MODEL_LEN` = 6): ``(r, b, M̄₀⁻¹ row-major)``: wheel radius and track
  (m), inverse reduced inertia (1/(kg·m²)); what the EKF predict takes.
- **UKF constants** (:data:`UKF_LEN` = 37): the model, then ``λ`` at :data:`UKF_LAM`, the mean
  weights ``Wm`` at ``[UKF_WM, UKF_WC)`` and the covariance weights ``Wc`` at ``[UKF_WC, UKF_LEN)``.
- **slip limits** (3): ``(clip?, lower, upper)``: 1.0 at :data:`LIMIT_CLIP` when the slip bounds
  are imposed (core/constraints.py), 0.0 when they are not (``slip_bounds`` None).
"""

from __future__ import annotations

import numpy as np

#: states, measured components, sigma points (2·NX + 1)
NX, NY, NS = 7, 5, 15

MODEL_LEN = 6
UKF_LAM = MODEL_LEN
UKF_WM = UKF_LAM + 1
UKF_WC = UKF_WM + NS
UKF_LEN = UKF_WC + NS

LIMIT_CLIP, LIMIT_LOWER, LIMIT_UPPER = 0, 1, 2


def model_constants(r: float, b: float, M_inv: np.ndarray) -> np.ndarray:
    """The model array ``m``: radius ``r``, track ``b`` (m) and ``M̄₀⁻¹`` (2×2, 1/(kg·m²))."""
    return np.concatenate([[r, b], np.asarray(M_inv, dtype=float).reshape(4)])


def ukf_constants(model: np.ndarray, lam: float, Wm: np.ndarray, Wc: np.ndarray) -> np.ndarray:
    """The UKF constants: ``model`` (:func:`model_constants`), ``λ``, ``Wm`` and ``Wc`` (15 each)."""
    return np.concatenate([model, [lam], Wm, Wc])


def slip_limits(bounds: tuple[float, float] | None) -> np.ndarray:
    """The slip-limit array of ``slip_bounds`` (None: not imposed)."""
    return np.array([0.0, 0.0, 0.0] if bounds is None else [1.0, bounds[0], bounds[1]], dtype=float)
