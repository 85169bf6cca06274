"""Node parameters from the schema of :mod:`slip_ukf_ros.base.config`: declared with descriptors
(description, range, read-only), overrides validated before they are declared, and the declared
values turned into a validated :class:`~slip_ukf_ros.base.config.Config` (docs/nodes.md "Parameters")."""

from __future__ import annotations

import copy
import difflib
import math
import sys
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from slip_ukf_ros.base import config as cfg
from slip_ukf_ros.base import schema as sch
from slip_ukf_ros.base.config import Config
from slip_ukf_ros.base.param_file import NODES, ConfigError
from slip_ukf_ros.base.settings import section_settings

_PTYPE = {
    "float": Parameter.Type.DOUBLE,
    "int": Parameter.Type.INTEGER,
    "bool": Parameter.Type.BOOL,
    "str": Parameter.Type.STRING,
    "floats": Parameter.Type.DOUBLE_ARRAY,
    "ints": Parameter.Type.INTEGER_ARRAY,
    "bools": Parameter.Type.BOOL_ARRAY,
}
_FMAX = sys.float_info.max
_IMAX = 2**63 - 1


def descriptor_for(name: str, spec: sch.Spec) -> ParameterDescriptor:
    """Descriptor of one schema parameter: description, constraints text, range, read-only."""
    d = ParameterDescriptor(
        name=name,
        type=_PTYPE[spec.kind].value,
        description=spec.doc,
        read_only=True,
        additional_constraints=f"allowed: {sch.range_text(spec)}" + (f", {spec.length} values" if spec.length else ""),
    )
    finite = math.isfinite(spec.lo) or math.isfinite(spec.hi)
    if spec.kind == "float" and finite:
        d.floating_point_range = [
            FloatingPointRange(
                from_value=spec.lo if math.isfinite(spec.lo) else -_FMAX,
                to_value=spec.hi if math.isfinite(spec.hi) else _FMAX,
                step=0.0,
            )
        ]
    elif spec.kind == "int" and finite:
        d.integer_range = [
            IntegerRange(
                from_value=int(spec.lo) if math.isfinite(spec.lo) else -_IMAX,
                to_value=int(spec.hi) if math.isfinite(spec.hi) else _IMAX,
                step=1,
            )
        ]
    return d


def _plain(value: Any) -> Any:
    """rclpy parameter value → plain Python (arrays as lists)."""
    if isinstance(value, (str, bytes, bool, int, float)) or value is None:
        return value
    return list(value)


def _typed(spec: sch.Spec, value: Any) -> Any:
    if spec.kind == "floats":
        return [float(v) for v in value]
    if spec.kind == "ints":
        return [int(v) for v in value]
    if spec.kind == "bools":
        return [bool(v) for v in value]
    return value


def declare_schema_parameters(node: Node, kind: str) -> dict[str, Any]:
    """Declare the schema parameters of node ``kind`` (overrides validated first); return their values.

    The schema is that of the node's kind, whatever the node is named at run time (rcl gives it the
    overrides of every matching section: ``NAME:``, ``/NS/NAME:``, ``/**/NAME:``, ``/**:``).
    Raises :class:`ConfigError` (one line, naming ``NODE.PARAM`` with the runtime name) for an
    unknown parameter or a value outside its allowed range.
    """
    name = node.get_name()
    schema = sch.schema_for(kind)
    overrides: dict[str, Parameter] = node._parameter_overrides  # rclpy: params-file/CLI values
    for key in overrides:
        if key not in schema and key != "use_sim_time" and not key.startswith("qos_overrides."):
            match = difflib.get_close_matches(key, list(schema), n=1, cutoff=0.5)
            hint = f" (did you mean '{match[0]}'?)" if match else ""
            raise ConfigError(f"unknown parameter '{name}.{key}'{hint}")
    values: dict[str, Any] = {}
    for pname, spec in schema.items():
        if pname == "use_sim_time":  # declared by rclpy's Node itself
            continue
        if pname in overrides:
            given = overrides[pname]
            raw = _plain(given.value)
            if given.type_ == Parameter.Type.NOT_SET and spec.kind in ("floats", "ints", "bools"):
                raw = []  # an empty YAML list has no type in rcl
            value = _typed(spec, cfg.check_value(f"{name}.{pname}", spec, raw))
            overrides[pname] = Parameter(pname, _PTYPE[spec.kind], value)
        else:
            value = _typed(spec, copy.deepcopy(spec.default))
        default = _PTYPE[spec.kind] if isinstance(value, list) and not value else value
        node.declare_parameter(pname, default, descriptor_for(pname, spec))
        got = node.get_parameter_or(pname, Parameter(pname, value=None)).value
        values[pname] = value if got is None else _typed(spec, _plain(got))
    if "use_sim_time" not in overrides:  # the schema's default (false, as in ROS; the launcher sets true)
        default = bool(sch.SHARED_SCHEMA["use_sim_time"].default)
        node.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, default)])
    values["use_sim_time"] = bool(node.get_parameter("use_sim_time").value)
    return values


def node_config(name: str, values: dict[str, Any]) -> Config:
    """A validated :class:`Config` seen from node ``name``: its values, defaults elsewhere."""
    shared = {k: copy.deepcopy(s.default) for k, s in sch.SHARED_SCHEMA.items()}
    own = {}
    for k, v in values.items():
        (shared if k in sch.SHARED_SCHEMA else own)[k] = v
    nodes = {n: {**shared, **{k: copy.deepcopy(s.default) for k, s in sch.NODE_SCHEMA[n].items()}} for n in NODES}
    nodes[name].update(own)
    if nodes["controller"]["torque_limit"] == 0.0:  # the default, a node on its own: the URDF's wheel effort limit
        nodes["controller"]["torque_limit"] = default_torque_limit(shared)
    config = Config(shared=shared, nodes=nodes, source=f"node '{name}' parameters")
    if name == "controller" and nodes["controller"]["load_compensation"]:  # (the others' defaults: report)
        nodes["estimator"]["model"] = "load"  # the estimator it listens to publishes the load
    cfg.check_consistency(config)
    cfg.check_files(config)
    return config


def default_torque_limit(shared: dict[str, Any]) -> float:
    """``controller.torque_limit`` 0 in a node started on its own (no plant section to read):
    the smaller wheel joint ``<limit effort>`` of the URDF (``urdf``, else the packaged one),
    else ``plant.effort_limit``'s default (N m). The launcher writes the resolved value instead."""
    from slip_ukf_ros.base.resources import default_urdf_path
    from slip_ukf_ros.compose.factory import wheel_effort_limit

    sh = section_settings("shared", shared)
    limit = wheel_effort_limit(str(sh.urdf or default_urdf_path()), (sh.left_wheel_joint, sh.right_wheel_joint))
    return limit if limit is not None else float(sch.NODE_SCHEMA["plant"]["effort_limit"].default)
