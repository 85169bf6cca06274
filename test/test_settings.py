"""Typed settings (slip_ukf_ros/base/settings.py): one frozen record per section generated from the
schema, read by the plants, the factory and re-estimation; a read of a name the schema lacks fails
(at access, and in the source scan below); parameter mistakes found when the file is loaded."""

from __future__ import annotations

import ast
import dataclasses
import re
from pathlib import Path

import pytest

from slip_ukf_ros.analysis.reestimate import PER_FILTER, batch_key
from slip_ukf_ros.app import sim
from slip_ukf_ros.base import settings as st
from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.base.param_file import ConfigError
from slip_ukf_ros.base.schema import NODE_SCHEMA, SHARED_SCHEMA

PACKAGE = Path(__file__).resolve().parents[1] / "slip_ukf_ros"
E2 = "params/e2_ode_alpha0001_bezier.yaml"
IMU_VYAW = "[" + ",".join(["false"] * 11 + ["true"] + ["false"] * 3) + "]"


def _schema(section: str) -> dict:
    return SHARED_SCHEMA if section == "shared" else NODE_SCHEMA[section]


def test_every_schema_parameter_is_one_typed_field_with_the_schema_default() -> None:
    for section in st.SECTIONS:
        record = st.RECORDS[section]()
        groups = st.GROUPS.get(section, {})
        seen = []
        for name in st.names_of(record):
            value = getattr(record, name)
            if name in groups:
                seen += [(f, getattr(value, f)) for f in st.names_of(value)]
            else:
                seen.append((name, value))
        expected = [
            (st.field_name(k), tuple(s.default) if isinstance(s.default, list) else s.default)
            for k, s in _schema(section).items()
        ]
        assert sorted(seen, key=str) == sorted(expected, key=str), section
    assert st.GROUPS["estimator"]["ukf"] == ("alpha", "beta", "kappa")  # the UKF-only settings, grouped


def test_a_config_reads_as_typed_frozen_records() -> None:
    config = load_config(
        E2,
        [
            "plant.slip_left.times=[0.0, 2.0]",
            "plant.slip_left.values=[0.0, 0.3]",
            "estimator.alpha=0.5",
            "estimator.model=load",
            "controller.slip_floor=-0.2",
        ],
    )
    s = st.settings_of(config)
    assert s.plant.ode.slip_left_times == (0.0, 2.0) and s.plant.ode.slip_left_values == (0.0, 0.3)
    assert s.estimator.ukf.alpha == 0.5 and s.estimator.load.model == "load" and s.controller.slip_floor == -0.2
    assert s.shared.dt == config.shared["dt"] and s.plant.contact_model == "creep"
    with pytest.raises(AttributeError):
        s.plant.contact_modle  # noqa: B018 - a name the schema lacks
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.plant.mu = 0.3  # type: ignore[misc]
    with pytest.raises(KeyError, match="'nis_gaet' is not in the estimator schema"):
        st.section_settings("estimator", {**config.node("estimator"), "nis_gaet": 0.9})


def test_a_section_without_model_is_not_the_load_model() -> None:
    """core/load_model.is_load_model reads a partial section's absent ``model`` as not load: the schema's default."""
    from slip_ukf_ros.core.load_model import is_load_model

    assert NODE_SCHEMA["estimator"]["model"].default != "load" and not is_load_model({})
    assert is_load_model(load_config(E2, ["estimator.model=load"]).node("estimator"))


def test_batch_key_is_every_estimator_setting_but_the_per_filter_ones() -> None:
    base = load_config(E2)
    per_filter = load_config(E2, ["estimator.q_diag=[1e-4,1e-4,1e-4,1e-4,1e-4,1e-4,1e-4]", "seed=7"])
    assert batch_key(per_filter) == batch_key(base) and "q_diag" in PER_FILTER
    for other in ("estimator.alpha=0.5", "estimator.nis_gate=0.99", "estimator.model=load", "dt=0.02"):
        assert batch_key(load_config(E2, [other])) != batch_key(base), other


# ---------------------------------------------------------------- the source scan
#: names a config section dict is held in (``.get("name"`` on them is a schema read)
SECTION_DICTS = {"shared", "plant", "plant_section", "est", "estimator", "ctl", "controller", "traj", "section", "sh"}
SCHEMA_NAMES = set(SHARED_SCHEMA) | {k for n in NODE_SCHEMA.values() for k in n}
CLASSES = {cls.__name__: section for section, cls in st.RECORDS.items()}


def _path(node: ast.AST, bound: dict[str, tuple[str, ...]], bad: list[str]) -> tuple[str, ...] | None:
    """The settings path an expression holds: ('*',) all, (section,), (section, group); None: not settings."""
    if isinstance(node, ast.Name):
        return bound.get(node.id)
    if isinstance(node, ast.Call):
        fn = node.func.id if isinstance(node.func, ast.Name) else getattr(node.func, "attr", "")
        if fn == "settings_of":
            return ("*",)
        if fn == "section_settings" and node.args and isinstance(node.args[0], ast.Constant):
            return (node.args[0].value,)
        return (CLASSES[fn],) if fn in CLASSES else None
    if isinstance(node, ast.Attribute):
        base = _path(node.value, bound, bad)
        if base is None:
            return None
        if base == ("*",):
            if node.attr not in st.SECTIONS:
                bad.append(f"line {node.lineno}: settings.{node.attr}")
            return (node.attr,)
        if len(base) == 1 and node.attr in st.GROUPS.get(base[0], {}):
            return (*base, node.attr)
        record = st.RECORDS[base[0]] if len(base) == 1 else st.GROUP_RECORDS[base]
        if node.attr not in st.names_of(record):
            bad.append(f"line {node.lineno}: settings.{'.'.join(base)}.{node.attr}")
    return None


def unknown_setting_reads(source: str) -> list[str]:
    """The reads in ``source`` of a parameter the schema lacks: an attribute of a settings record
    (``section_settings("plant", ...).name``, ``settings_of(config).plant.name`` and names bound to
    them) or ``.get("name"`` on a config section (``config.node(...)``, ``config.shared`` or a
    name of :data:`SECTION_DICTS`)."""
    bad: list[str] = []
    _visit(ast.parse(source), {}, bad)
    return sorted(set(bad))


def _visit(node: ast.AST, bound: dict[str, tuple[str, ...]], bad: list[str]) -> None:
    """Check ``node`` and its children; a function's body is a scope of its own names."""
    if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
        bound = {}
    elif isinstance(node, ast.Assign) and (path := _path(node.value, bound, bad)) is not None:
        for target in node.targets:
            names = target.elts if isinstance(target, ast.Tuple) else [target]
            bound.update({t.id: path for t in names if isinstance(t, ast.Name)})
    elif isinstance(node, ast.Attribute) and not isinstance(node.ctx, ast.Store):
        _path(node, bound, bad)
    elif (
        isinstance(node, ast.Call)
        and isinstance(node.func, ast.Attribute)
        and node.func.attr == "get"
        and node.args
        and isinstance(node.args[0], ast.Constant)
        and _is_section(node.func.value)
        and node.args[0].value not in SCHEMA_NAMES
    ):
        bad.append(f"line {node.lineno}: .get({node.args[0].value!r}) of a config section")
    for child in ast.iter_child_nodes(node):
        _visit(child, bound, bad)


def _is_section(node: ast.AST) -> bool:
    if isinstance(node, ast.Name):
        return node.id in SECTION_DICTS
    if isinstance(node, ast.Attribute):
        return node.attr == "shared"
    return isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "node"


def test_the_scan_finds_a_read_the_schema_lacks() -> None:
    source = """
def build(config, plant_section):
    p = section_settings("plant", plant_section)
    slip = p.ode
    s = settings_of(config)
    est = config.node("estimator")
    return (p.contact_model, slip.slip_left_times, s.estimator.ukf.alpha, est.get("nis_gate", 0.0),
            p.contact_modle, slip.slip_times, s.estimator.ukf.gamma, s.estimatr, est.get("nis_gaet", 0.0),
            config.shared.get("urdff"), PlantSettings().mu3)
"""
    assert unknown_setting_reads(source) == sorted(
        [
            "line 8: settings.plant.contact_modle",
            "line 8: settings.plant.ode.slip_times",
            "line 8: settings.estimator.ukf.gamma",
            "line 8: settings.estimatr",
            "line 8: .get('nis_gaet') of a config section",
            "line 9: .get('urdff') of a config section",
            "line 9: settings.plant.mu3",
        ]
    )


#: a source that may hold a read the scan checks (only those are parsed: the scan stays fast)
CANDIDATE = re.compile(
    r"section_settings\(|settings_of\(|Settings\(|\.node\([^)]*\)\.get\(|\.shared\.get\("
    r"|\b(" + "|".join(SECTION_DICTS) + r")\.get\("
)


def test_the_package_reads_only_names_the_schema_has() -> None:
    sources = {str(p.relative_to(PACKAGE)): p.read_text() for p in sorted(PACKAGE.rglob("*.py"))}
    scanned = {k: unknown_setting_reads(text) for k, text in sources.items() if CANDIDATE.search(text)}
    assert {k: v for k, v in scanned.items() if v} == {}
    assert {"plants/bullet.py", "plants/ode.py", "compose/factory.py", "analysis/reestimate.py"} <= set(scanned)


# ---------------------------------------------------------------- mistakes found at load
def test_a_bad_friction_patch_is_a_one_line_error_at_load(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    code = sim.main(
        ["params/e8_bullet_high_friction.yaml", "--out", str(out), "--set", "plant.friction_patches=[0,0,1,1,0.5,-1]"]
    )
    err = capsys.readouterr().err
    assert code == 2 and not out.exists(), err  # refused before the run directory is made
    assert err.strip().count("\n") == 0, err
    assert "plant.friction_patches: patch 0 needs mu ≥ 0 and slip compliance > 0" in err


def test_a_fused_input_without_its_plant_sensor_is_a_one_line_error_at_load(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    declared = ["--set", "estimator.imu0=imu", "--set", f"estimator.imu0_config={IMU_VYAW}"]
    code = sim.main([E2, "--out", str(out), *declared])
    err = capsys.readouterr().err
    assert code == 2 and not out.exists(), err
    assert err.strip().count("\n") == 0 and "estimator.imu0 is declared but plant.imu_rate is 0" in err
    with pytest.raises(ConfigError, match=r"imu0_config: expected 15 values, got 1"):
        load_config(E2, ["estimator.imu0=imu", "estimator.imu0_config=[true]"])
    load_config(E2, ["estimator.imu0=imu", f"estimator.imu0_config={IMU_VYAW}", "plant.imu_rate=200.0"])
