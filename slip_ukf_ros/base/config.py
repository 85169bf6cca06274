"""Experiment parameters: one schema, read from ROS 2 parameter files, validated before any run.

A parameter file has the ROS 2 layout::

    /**:
      ros__parameters: {dt: 0.01, duration: 100.0, seed: 1}
    plant:
      ros__parameters: {backend: ode}

``load_config`` merges the shared ``/**`` section into each node's section, applies
``--set NODE.PARAM=VALUE`` overrides and checks every value against :data:`SCHEMA` (type, range,
choices, cross-parameter consistency). Any problem raises :class:`ConfigError` with a one-line
message naming the file, the parameter and what is allowed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from slip_ukf_ros.base.config_backends import check_backend_parameters
from slip_ukf_ros.base.config_fusion import check_estimator_inputs, check_simulated_sensors
from slip_ukf_ros.base.config_load import check_load
from slip_ukf_ros.base.config_terrain import friction_patch_problem
from slip_ukf_ros.base.param_file import (
    NODES,
    SHARED,
    ConfigError,
    did_you_mean,
    parse_override,
    read_param_file,
)
from slip_ukf_ros.base.schema import INF, MAX_STEPS, NODE_SCHEMA, SHARED_SCHEMA, Spec, range_text


def _check_scalar(where: str, spec: Spec, value: Any) -> float | int:
    kind = "int" if spec.kind in ("int", "ints") else "float"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where}: expected {range_text(spec)}, got {value!r}")
    if kind == "int" and not float(value).is_integer():
        raise ConfigError(f"{where}: expected an integer, got {value!r}")
    x = float(value)
    bad = (
        not math.isfinite(x)
        and not (x == INF and spec.hi == INF)
        or x < spec.lo
        or x > spec.hi
        or (spec.open_lo and x == spec.lo)
        or (spec.open_hi and x == spec.hi)
    )
    if bad:
        raise ConfigError(f"{where}: {value!r} is out of range, allowed {range_text(spec)}")
    return int(value) if kind == "int" else x


def check_value(where: str, spec: Spec, value: Any) -> Any:
    """Validate and normalise one value against its spec; raise ConfigError naming ``where``."""
    if spec.kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if spec.kind == "str":
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        if spec.choices and value not in spec.choices:
            raise ConfigError(f"{where}: {value!r} is not allowed, expected {range_text(spec)}")
        return value
    if spec.kind == "bools":
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, bool) for v in value):
            raise ConfigError(f"{where}: expected a list of true/false, got {value!r}")
        if spec.length is not None and len(value) != spec.length:
            raise ConfigError(f"{where}: expected {spec.length} values, got {len(value)}")
        return list(value)
    if spec.kind in ("floats", "ints"):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list of {range_text(spec)}, got {value!r}")
        if spec.length is not None and len(value) != spec.length:
            raise ConfigError(f"{where}: expected {spec.length} values, got {len(value)}")
        return [_check_scalar(f"{where}[{k}]", spec, v) for k, v in enumerate(value)]
    return _check_scalar(where, spec, value)


@dataclass
class Config:
    """Validated parameters: ``shared`` and one dict per node (shared values merged in)."""

    shared: dict[str, Any]
    nodes: dict[str, dict[str, Any]]
    source: str = ""

    def node(self, name: str) -> dict[str, Any]:
        return self.nodes[name]

    def as_dict(self) -> dict[str, dict[str, Any]]:
        """Every parameter actually used, by section (for metrics.json)."""
        out = {SHARED: dict(self.shared)}
        for name, values in self.nodes.items():
            out[name] = {k: v for k, v in values.items() if k not in self.shared}
        return out

    def to_param_file(self) -> dict[str, Any]:
        """The same parameters as a ROS 2 parameter-file mapping (nested keys kept dotted)."""
        return {sec: {"ros__parameters": vals} for sec, vals in self.as_dict().items()}


def steady_start(config: Config) -> float:
    """Start (s, run time) of the 'steady part' of a run: after the ramp and the first 20 % of the run."""
    traj = config.node("trajectory")
    ramp = traj["ramp_time"] if traj["ramp"] != "none" else 0.0
    return max(ramp, 0.2 * config.shared["duration"])


def load_config(path: str | Path | None, overrides: list[str] | tuple[str, ...] = ()) -> Config:
    """Read, override and validate an experiment; raise ConfigError on the first problem."""
    where = str(path) if path is not None else "<defaults>"
    sections = read_param_file(path) if path is not None else {}
    for text in overrides:
        node, name, value = parse_override(text)
        sections.setdefault(node, {})[name] = value
    return config_from_sections(sections, where)


def config_from_sections(sections: dict[str, dict[str, Any]], where: str) -> Config:
    """Validate ``{section: {param: value}}`` (a parameter file as read, overrides applied; not
    modified) into a Config; ``where`` names the source in errors. A campaign validates its
    draws this way without reading the base file again for each."""
    shared = {k: s.default for k, s in SHARED_SCHEMA.items()}
    for name, value in sections.get(SHARED, {}).items():
        spec = SHARED_SCHEMA.get(name)
        if spec is None:
            owners = [n for n in NODE_SCHEMA if name in NODE_SCHEMA[n]]
            hint = f" (it belongs to section '{owners[0]}')" if owners else did_you_mean(name, list(SHARED_SCHEMA))
            raise ConfigError(f"{where}: unknown shared parameter '{name}'{hint}")
        shared[name] = check_value(f"{where}: /**.{name}", spec, value)
    nodes: dict[str, dict[str, Any]] = {}
    for node in NODES:
        own = NODE_SCHEMA[node]
        values = {**shared, **{k: s.default for k, s in own.items()}}
        for name, value in sections.get(node, {}).items():
            spec = own.get(name) or SHARED_SCHEMA.get(name)
            if spec is None:
                hint = did_you_mean(name, list(own) + list(SHARED_SCHEMA))
                raise ConfigError(f"{where}: unknown parameter '{node}.{name}'{hint}")
            values[name] = check_value(f"{where}: {node}.{name}", spec, value)
        nodes[node] = values
    if nodes["controller"]["torque_limit"] == 0.0:  # the default: the plant's effort limit
        nodes["controller"]["torque_limit"] = nodes["plant"]["effort_limit"]
    config = Config(shared=shared, nodes=nodes, source=where)
    check_backend_parameters(where, nodes["plant"]["backend"], sections.get("plant", {}), NODE_SCHEMA["plant"])
    check_consistency(config)
    check_simulated_sensors(config)  # a file describes a run of the suite: its plant makes the readings
    check_files(config)
    return config


def check_files(config: Config) -> None:
    """Input files named by parameters exist and can be used (the URDF is parsed with Pinocchio
    here, not half-way into a run); ConfigError naming the parameter and the file otherwise."""
    urdf = config.shared.get("urdf") or ""
    if not urdf:
        return
    try:
        from slip_ukf_ros.base.inertia import robot_params_from_urdf
    except ImportError as exc:
        raise ConfigError(f"{config.source}: urdf {urdf}: cannot read URDFs here ({exc})") from None
    try:
        robot_params_from_urdf(urdf)
    except (ValueError, KeyError, RuntimeError, OSError) as exc:
        text = " ".join(str(exc).split()) or type(exc).__name__
        if urdf not in text:
            text = f"{urdf}: {text}"
        raise ConfigError(f"{config.source}: urdf: {text}") from None


def _check_profile(where: str, times: list[float], values: list[float]) -> None:
    if any(b < a for a, b in zip(times, times[1:], strict=False)):
        raise ConfigError(f"{where}.times: must not decrease, got {times}")
    if len(times) != len(values) or not times:
        raise ConfigError(
            f"{where}: times and values must be non-empty and of equal length, got {len(times)} and {len(values)}"
        )


def check_consistency(config: Config) -> None:
    """Checks that involve several parameters (physics rate a multiple of the control rate, ...)."""
    plant = config.node("plant")
    src = config.source
    for side in ("slip_left", "slip_right", "torso_height", "arm_swing"):
        _check_profile(f"{src}: plant.{side}", plant[f"{side}.times"], plant[f"{side}.values"])
    dt = config.shared["dt"]
    if config.shared["duration"] < dt:
        raise ConfigError(f"{src}: duration {config.shared['duration']} must be at least one step dt = {dt}")
    if not config.shared["duration"] / dt <= MAX_STEPS:
        raise ConfigError(
            f"{src}: duration {config.shared['duration']:g} s is {config.shared['duration'] / dt:.3g} "
            f"steps of dt = {dt:g} s, more than the cap of {MAX_STEPS} steps "
            f"(duration <= {MAX_STEPS * dt:g} s)"
        )
    sub = plant["physics_rate"] * dt
    if plant["physics_rate"] and (abs(sub - round(sub)) > 1e-9 or round(sub) < 1):
        raise ConfigError(
            f"{src}: plant.physics_rate {plant['physics_rate']:g} Hz must be an integer multiple of the "
            f"control rate 1/dt = {1 / dt:g} Hz"
        )
    if len(plant["localization_jump"]) not in (0, 5):
        raise ConfigError(
            f"{src}: plant.localization_jump: [] or 5 numbers (t_start, duration, dx, dy, dyaw), "
            f"got {len(plant['localization_jump'])}"
        )
    if problem := friction_patch_problem(plant["friction_patches"]):
        raise ConfigError(f"{src}: plant.{problem}")
    lo, hi = config.node("estimator")["slip_bounds"]
    if lo >= hi:
        raise ConfigError(f"{src}: estimator.slip_bounds must have lo < hi, got [{lo}, {hi}]")
    check_estimator_inputs(config)
    check_load(config)
    waypoints = config.node("trajectory")["waypoints"]
    if config.node("trajectory")["shape"] == "waypoints" and (len(waypoints) < 4 or len(waypoints) % 2):
        raise ConfigError(
            f"{src}: trajectory.waypoints must hold at least two (x, y) pairs, got {len(waypoints)} numbers"
        )
