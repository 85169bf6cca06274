"""Reading ROS 2 parameter files and ``--set`` overrides: YAML with ROS 2's number rules, sections
matched to node kinds as rcl matches node names, nested keys flattened to dotted names.

The schema and the validation of the values live in :mod:`slip_ukf_ros.base.config`; this module only
turns text into ``{section: {param: value}}`` and raises :class:`ConfigError` (one line naming
the file and what is allowed) on anything it cannot read.
"""

from __future__ import annotations

import difflib
import re
from pathlib import Path
from typing import Any

import yaml

NODES = ("plant", "estimator", "controller", "trajectory", "recorder")
SHARED = "/**"


class ConfigError(ValueError):
    """A user mistake in a parameter file or override; the message is one line."""


class _Loader(yaml.SafeLoader):
    """SafeLoader that reads YAML 1.2 floats such as ``1e-5`` and ``1.0e6`` as numbers, as ROS 2 does."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"^[-+]?(?:\d+\.?\d*|\.\d+)[eE][-+]?\d+$|^[-+]?\d+\.\d*$|^[-+]?\.\d+$|^[-+]?\.(?:inf|Inf|INF)$|^\.(?:nan|NaN|NAN)$"
    ),
    list("-+0123456789."),
)


def yaml_load(text: str):
    """Parse YAML text with ROS 2's number rules."""
    return yaml.load(text, Loader=_Loader)  # noqa: S506 - _Loader is a SafeLoader


def did_you_mean(name: str, known: list[str]) -> str:
    match = difflib.get_close_matches(name, known, n=1, cutoff=0.5)
    return f" (did you mean '{match[0]}'?)" if match else ""


def parse_override(text: str) -> tuple[str, str, Any]:
    """Split ``NODE.PARAM=VALUE`` (or ``PARAM=VALUE`` for shared) into (node, param, value)."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected NODE.PARAM=VALUE or PARAM=VALUE")
    key, raw = text.split("=", 1)
    try:
        value = yaml_load(raw) if raw.strip() else ""
    except yaml.YAMLError as exc:
        raise ConfigError(f"--set {text!r}: value is not valid YAML ({exc.problem})") from None
    head, _, rest = key.partition(".")
    if rest and head in NODES:
        return head, rest, value
    if rest and head == SHARED:
        return SHARED, rest, value
    return SHARED, key, value


def read_param_file(path: str | Path) -> dict[str, dict[str, Any]]:
    """Read a ROS 2 parameter file into ``{section: {param: value}}`` with nested keys dotted."""
    path = Path(path)
    try:
        data = yaml_load(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such parameter file") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, expected a parameter file") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a text (UTF-8) file (byte {exc.start}: {exc.reason})") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f" at line {mark.line + 1}" if mark else ""
        raise ConfigError(f"{path}: not valid YAML{line} ({getattr(exc, 'problem', exc)})") from None
    if data is None or data == {}:
        raise ConfigError(f"{path}: empty parameter file (expected sections {', '.join([SHARED, *NODES])})")
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of node sections, got {type(data).__name__}")
    sections: dict[str, dict[str, Any]] = {}
    for section, body in data.items():
        kind = section_kind(str(section))
        if kind is None:
            raise ConfigError(
                f"{path}: unknown section '{section}'{did_you_mean(str(section), [*NODES, SHARED])}, "
                f"allowed {', '.join([SHARED, *NODES])} (optionally under a namespace: /NS/NAME, /**/NAME)"
            )
        if (
            not isinstance(body, dict)
            or set(body) != {"ros__parameters"}
            or not isinstance(body["ros__parameters"], dict)
        ):
            raise ConfigError(f"{path}: section '{section}' must contain only a 'ros__parameters' mapping")
        sections.setdefault(kind, {}).update(_flatten(body["ros__parameters"]))
    return sections


def section_kind(section: str) -> str | None:
    """The node kind (or :data:`SHARED`) a parameter-file section addresses, as rcl matches node
    names: ``estimator``, ``/estimator``, ``/NS/estimator`` and ``/**/estimator`` are the estimator's;
    ``/**`` and ``/NS/**`` are everyone's; anything else None."""
    if section == SHARED:
        return SHARED
    last = section.rstrip("/").rsplit("/", 1)[-1]
    if last in NODES:
        return last
    if last == "**" and section.startswith("/"):
        return SHARED
    return None


def _flatten(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(_flatten(value, name + "."))
        else:
            flat[name] = value
    return flat
