"""Typed settings: one frozen record per parameter section, generated once from the schema.

:data:`~slip_ukf_ros.base.config.SHARED_SCHEMA` and
:data:`~slip_ukf_ros.base.config.NODE_SCHEMA` are the only place a parameter's name, type and
default are written. This module turns them, at import, into frozen dataclasses:

- one record per section (:data:`SECTIONS`: ``shared``, ``plant``, ``estimator``, ``controller``,
  ``trajectory``, ``recorder``), a field per parameter (a dotted name such as
  ``slip_left.times`` becomes ``slip_left_times``), typed from the spec's kind (``floats`` and
  ``ints`` as tuples) and defaulting to the schema's default;
- the schema's subsections (:data:`GROUPS`) as nested records of their section: the plant's
  ``sensors`` and its backend-only parameters (``ode``, ``mujoco``), the estimator's ``ukf``
  (α, β, κ: what only the UKF reads), ``fusion`` (the fused inputs), ``health`` (NIS check,
  adaptive noise), ``load`` (the load states) and ``input_checks`` (also the controller's).

Reading a parameter the schema lacks is an ``AttributeError`` (the records have slots), and
``test/test_settings.py`` scans the sources for such reads, so a schema change that misses a
reader fails loudly instead of falling back to a second default. Values come from a validated
:class:`~slip_ukf_ros.base.config.Config` (:func:`settings_of`) or a section's mapping
(:func:`section_settings`); the records are built on demand (about 2 ms for a whole Config) and never cached, so a
Config changed after loading is seen as it is.
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Mapping
from typing import Any

from slip_ukf_ros.base.config_backends import MUJOCO_ONLY, ODE_ONLY
from slip_ukf_ros.base.config_fusion import fusion_schema
from slip_ukf_ros.base.config_health import health_schema
from slip_ukf_ros.base.config_load import load_schema
from slip_ukf_ros.base.param_file import NODES
from slip_ukf_ros.base.schema import INPUT_CHECKS, NODE_SCHEMA, SENSOR_SCHEMA, SHARED_SCHEMA, Spec

#: the sections, in file order; ``shared`` is the file's ``/**`` section
SECTIONS: tuple[str, ...] = ("shared", *NODES)
#: the settings only the UKF reads (the EKF and the shared filter settings do not)
UKF_ONLY: tuple[str, ...] = ("alpha", "beta", "kappa")


def _named(*_args: Any, **_kw: Any) -> None:
    """A stand-in Spec builder: a subsection's schema builder called with it gives the names only."""


#: each section's subsections: record name → the schema names it holds (taken from the schema's builders)
GROUPS: dict[str, dict[str, tuple[str, ...]]] = {
    "plant": {"sensors": tuple(SENSOR_SCHEMA), "ode": ODE_ONLY, "mujoco": MUJOCO_ONLY},
    "estimator": {
        "ukf": UKF_ONLY,
        "fusion": tuple(fusion_schema(_named, _named, _named)),
        "health": tuple(health_schema(_named, _named, _named)),
        "load": tuple(load_schema(_named)),
        "input_checks": tuple(INPUT_CHECKS),
    },
    "controller": {"input_checks": tuple(INPUT_CHECKS)},
}
_TYPES = {
    "float": float,
    "int": int,
    "bool": bool,
    "str": str,
    "floats": tuple[float, ...],
    "ints": tuple[int, ...],
    "bools": tuple[bool, ...],
}


def field_name(key: str) -> str:
    """The record field of schema name ``key``: ``slip_left.times`` → ``slip_left_times``."""
    return key.replace(".", "_")


def _frozen(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


def schema_of(section: str) -> dict[str, Spec]:
    """The schema of one section's own parameters (``shared``: the shared ones)."""
    return dict(SHARED_SCHEMA) if section == "shared" else dict(NODE_SCHEMA[section])


def _record(cls_name: str, specs: Mapping[str, Spec], nested: Mapping[str, type]) -> type:
    """A frozen, slotted dataclass: a field per spec (schema type and default), one per nested record."""
    names = [field_name(k) for k in specs]
    if len(set(names)) != len(names) or set(names) & set(nested):
        raise RuntimeError(f"{cls_name}: two schema names map onto one field: {sorted(names)}")
    fields: list[Any] = [
        (field_name(k), _TYPES[s.kind], dataclasses.field(default=_frozen(s.default))) for k, s in specs.items()
    ]
    fields += [(name, cls, dataclasses.field(default_factory=cls)) for name, cls in nested.items()]
    doc = f"Typed ``{cls_name}`` settings generated from the schema (fields: {', '.join(names + list(nested))})."
    record = dataclasses.make_dataclass(cls_name, fields, frozen=True, slots=True, namespace={"__doc__": doc})
    record.__module__ = __name__
    return record


def _build() -> tuple[dict[str, type], dict[tuple[str, str], type]]:
    sections: dict[str, type] = {}
    groups: dict[tuple[str, str], type] = {}
    for section in SECTIONS:
        schema = schema_of(section)
        own = GROUPS.get(section, {})
        grouped = [k for keys in own.values() for k in keys]
        missing = sorted(set(grouped) - set(schema))
        if missing or len(set(grouped)) != len(grouped):
            raise RuntimeError(f"settings: {section} subsections name {missing or grouped} not once in its schema")
        nested = {}
        for group, keys in own.items():
            cls = _record(f"{_title(section)}{_title(group)}Settings", {k: schema[k] for k in keys}, {})
            groups[section, group] = nested[group] = cls
        flat = {k: s for k, s in schema.items() if k not in grouped}
        sections[section] = _record(f"{_title(section)}Settings", flat, nested)
    return sections, groups


def _title(name: str) -> str:
    return "".join(part.capitalize() for part in name.split("_"))


RECORDS, GROUP_RECORDS = _build()
SharedSettings = RECORDS["shared"]
PlantSettings = RECORDS["plant"]
EstimatorSettings = RECORDS["estimator"]
ControllerSettings = RECORDS["controller"]
TrajectorySettings = RECORDS["trajectory"]
RecorderSettings = RECORDS["recorder"]


@dataclasses.dataclass(frozen=True, slots=True)
class Settings:
    """Every section of a Config as a typed record."""

    shared: Any
    plant: Any
    estimator: Any
    controller: Any
    trajectory: Any
    recorder: Any


def section_settings(section: str, values: Mapping[str, Any]) -> Any:
    """The record of ``section`` from its mapping of schema names to values (a Config's merged
    node section, or part of one: what is absent takes the schema's default). The shared names
    merged into a node section are left to the ``shared`` record (and a node's names to that node's
    record when ``section`` is ``shared``); any other name the section's schema lacks is a
    ``KeyError`` naming it."""
    schema = schema_of(section)
    merged = {k for n in NODES for k in NODE_SCHEMA[n]} if section == "shared" else SHARED_SCHEMA
    foreign = [k for k in values if k not in schema and k not in merged]
    if foreign:
        raise KeyError(f"{section} settings: {foreign[0]!r} is not in the {section} schema")
    own = GROUPS.get(section, {})
    grouped = {k for keys in own.values() for k in keys}
    nested = {
        g: GROUP_RECORDS[section, g](**{field_name(k): _frozen(values[k]) for k in keys if k in values})
        for g, keys in own.items()
    }
    flat = {field_name(k): _frozen(v) for k, v in values.items() if k in schema and k not in grouped}
    return RECORDS[section](**flat, **nested)


def settings_of(config: Any) -> Settings:
    """The typed settings of a validated :class:`~slip_ukf_ros.base.config.Config`."""
    nodes = {n: section_settings(n, config.node(n)) for n in NODES}
    return Settings(shared=section_settings("shared", config.shared), **nodes)


def names_of(record: Any) -> tuple[str, ...]:
    """The field names of a settings record (its class or an instance), nested records included."""
    return tuple(f.name for f in dataclasses.fields(record))


def values_of(record: Any, skip: tuple[str, ...] = ()) -> tuple[Any, ...]:
    """The record's field values in field order (nested records as their own tuples), without ``skip``:
    a hashable key built from the schema's fields, not from a list written beside it."""
    out = []
    for name in names_of(record):
        if name in skip:
            continue
        value = getattr(record, name)
        out.append(values_of(value, skip) if dataclasses.is_dataclass(value) else value)
    return tuple(out)


def same_named(target: Any, record: Any) -> dict[str, Any]:
    """The fields of ``record`` that ``target`` (a class or function) takes as keyword arguments of
    the same name: ``target(**same_named(target, record), ...)`` passes a schema parameter on
    without writing its name a second time."""
    fields = set(names_of(record))
    return {n: getattr(record, n) for n in inspect.signature(target).parameters if n in fields}
