"""The ``estimator`` parameters of the load states (core/load_model.py) and the checks that tie
``controller.load_compensation`` to them.

:func:`load_schema` gives the entries of :data:`slip_ukf_ros.base.config.NODE_SCHEMA` ``["estimator"]``
(it takes config's ``Spec`` builders, so that this module does not import config).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from slip_ukf_ros.base.param_file import ConfigError

MODELS = ("report", "slip", "load")  # = core.load_model.MODELS (kept here: config imports no core filter)


def load_schema(Spec: Callable) -> dict[str, Any]:
    """The load states' entries of the ``estimator`` schema (README "Load")."""
    return {
        "model": Spec(
            "str",
            "report",
            "filter model: report (= slip: the 7 states of SPEC §4) or load (the 7 "
            "states and an unknown load, a force along the heading F and a yaw moment M, as random "
            "walks; docs/theory.md §4.2)",
            choices=MODELS,
        ),
        "load_random_walk": Spec(
            "floats",
            [30.0, 1.0],
            "model load: random walk of (F, M), N/√s and N m/√s (Q per step = walk² · dt)",
            0.0,
            length=2,
        ),
        "load_std0": Spec(
            "floats", [50.0, 5.0], "model load: prior std of (F, M), N and N m (mean 0)", 0.0, length=2, open_lo=True
        ),
    }


def check_load(config: Any) -> None:
    """``controller.load_compensation`` needs the load states (``estimator.model: load``) and the
    load states need the UKF (the EKF has no Jacobian for them): else :class:`ConfigError`."""
    est, ctl, src = config.node("estimator"), config.node("controller"), config.source
    load = est["model"] == "load"
    if ctl["load_compensation"] and not load:
        raise ConfigError(
            f"{src}: controller.load_compensation: true needs estimator.model: load "
            f"(got {est['model']}): only the load model estimates a load to feed forward"
        )
    if load and est["method"] != "ukf":
        raise ConfigError(f"{src}: estimator.model: load needs estimator.method: ukf (got {est['method']})")
