"""The ``estimator`` parameters of the running NIS check (core/consistency.py) and of the adaptive
noise estimate (core/adaptive.py); :func:`health_schema` gives their entries of
:data:`slip_ukf_ros.base.config.NODE_SCHEMA` ``["estimator"]`` (it takes config's ``Spec`` builders, so
that this module does not import config)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


def health_schema(Spec: Callable, _f: Callable, _pos: Callable) -> dict[str, Any]:
    """The NIS check's and the adaptive estimate's entries of the ``estimator`` schema."""
    return {
        "nis_check_window": _pos(
            5.0, "NIS check: s of updates whose summed NIS is compared with its χ²(Σm) band", 3600.0
        ),
        "nis_check_probability": _f(
            0.99,
            "NIS check: two-sided probability of the band (a consistent filter "
            "leaves it on about 1 − p of its windows)",
            0.5,
            1.0,
            open_hi=True,
        ),
        "nis_check_min_updates": Spec("int", 20, "NIS check: updates in the window before a verdict", 1, 1_000_000),
        "adaptive": Spec(
            "str",
            "none",
            "noise covariances: none = the file's Q and R; innovation = adapted "
            "from the innovations (Mohamed & Schwarz, docs/theory.md §10)",
            choices=("none", "innovation"),
        ),
        "adaptive_window": _pos(2.0, "adaptive: time constant of the innovations' fading-memory window, s", 3600.0),
        "adaptive_floor": _f(
            0.01, "adaptive: each adapted variance stays at least this fraction of the file's", 0.0, 1.0, open_lo=True
        ),
        "adaptive_q_states": Spec(
            "ints",
            [3, 4],
            "adaptive: states whose Q adapts (0–6: x, y, θ, ω_L, ω_R, i_L, i_R); the others keep the file's",
            0,
            6,
        ),
    }
