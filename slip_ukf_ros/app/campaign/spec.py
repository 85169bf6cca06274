"""A campaign SPEC: a base parameter file, distributions or grids per parameter, draws and a seed.

::

    base: e2_ode_alpha0001_bezier.yaml      # relative to the SPEC file
    draws: 1000                              # per grid point (default 1)
    seed: 2026                               # the campaign's seed
    timeout: 60                              # s of wall time a draw may take (default 600)
    rank_by: slip_rmse.left                  # worst draws: largest first (default tracking_error.mean)
    set: {duration: 100.0}                   # fixed overrides, as --set NODE.PARAM=VALUE
    parameters:
      plant.mu: {grid: [1.0, 0.3], zip: {plant.mu2: [0.5, 0.15]}}
      "plant.slip_left.values[2,3]": {uniform: [0.0, 0.5]}
      "plant.measurement_noise_std[3,4]": {log_uniform: [1.0e-3, 1.0e-1]}
      controller.k2: {normal: [15.0, 2.0], clip: [1.0, 30.0]}
      trajectory.shape: {choice: [circle, figure8]}

A key is a ``--set`` name (``NODE.PARAM``, or ``PARAM`` for a shared one); ``NAME[i,j]`` sets
elements i and j of a list parameter to the same drawn number, the others keep the base file's
values. ``uniform`` on an integer parameter draws integers in [lo, hi]. Draws are numbered
``k = g · draws + r`` over the grid points g (the cartesian product of the grids, the last one
varying fastest) and the repeats r. The random values of a draw come from
``numpy.random.SeedSequence([seed, r, crc32(name)])``: a function of (SPEC, k) alone, the same for
repeat r at every grid point (paired comparisons across the grid), unchanged when another
parameter is added. Unless ``seed`` is set or drawn, each repeat also gets a run seed of its own
(``SeedSequence([seed, r]).generate_state``). Every drawn configuration is validated by
:mod:`slip_ukf_ros.base.config` (the checks of ``load_config``) before anything runs.
"""

from __future__ import annotations

import functools
import itertools
import json
import math
import os
import re
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from slip_ukf_ros.base.config import Config, config_from_sections, load_config
from slip_ukf_ros.base.param_file import SHARED, ConfigError, parse_override, read_param_file, yaml_load
from slip_ukf_ros.base.schema import SHARED_SCHEMA, Spec, schema_for

RANDOM = ("uniform", "log_uniform", "normal", "choice")
KINDS = (*RANDOM, "grid")
TOP_KEYS = ("base", "draws", "seed", "timeout", "set", "parameters", "rank_by")
DEFAULT_RANK_BY = "tracking_error.mean"
DEFAULT_TIMEOUT = 600.0
SEED_MAX = 2**31 - 1  # the schema's seed range [0, 2**31 - 1]
_KEY = re.compile(r"^(?P<name>[A-Za-z_][\w.]*)(?:\[(?P<index>\d+(?:\s*,\s*\d+)*)\])?$")


@dataclass(frozen=True)
class Target:
    """Where a drawn value goes: the ``--set`` name and the list elements (empty: the whole value)."""

    key: str
    index: tuple[int, ...] = ()

    @property
    def column(self) -> str:
        """The table column: the key, with its elements (``plant.measurement_noise_std[3,4]``)."""
        return self.key + (f"[{','.join(map(str, self.index))}]" if self.index else "")


@dataclass(frozen=True)
class Parameter:
    """One entry of ``parameters``: a distribution (``kind`` of :data:`RANDOM`) or a grid."""

    target: Target
    kind: str
    args: tuple[Any, ...]
    clip: tuple[float, float] | None = None
    integer: bool = False
    zipped: tuple[tuple[Target, tuple[Any, ...]], ...] = ()  # grid: parameters varied with it


@dataclass(frozen=True)
class Draw:
    """Draw ``index``: its values by column (run seed included), the parameters they set (``--set``
    name, whole value: list elements merged into the base value) and its ``--set`` overrides (the
    SPEC's fixed ones first)."""

    index: int
    values: dict[str, Any]
    settings: tuple[tuple[str, Any], ...]
    overrides: tuple[str, ...]


@functools.lru_cache(maxsize=1024)
def address(key: str) -> tuple[str, str]:
    """(section, parameter) of a ``--set`` name, as :func:`parse_override` splits it."""
    node, name, _ = parse_override(f"{key}=0")
    return node, name


class BaseFile:
    """A base parameter file read once, with the SPEC's fixed ``--set`` overrides applied:
    :meth:`config` validates it with a draw's settings (no file read, no YAML per draw) into the
    configuration ``load_config(path, fixed + overrides)`` gives (tested)."""

    def __init__(self, path: str | Path, fixed: tuple[str, ...] = ()):
        self.path = str(path)
        self.sections = read_param_file(path)
        for text in fixed:
            node, name, value = parse_override(text)
            self.sections.setdefault(node, {})[name] = value

    def config(self, settings: tuple[tuple[str, Any], ...] = ()) -> Config:
        sections = {sec: dict(values) for sec, values in self.sections.items()}
        for key, value in settings:
            node, name = address(key)
            sections.setdefault(node, {})[name] = value
        return config_from_sections(sections, self.path)


@dataclass(frozen=True)
class CampaignSpec:
    """A parsed SPEC; :meth:`draw` makes draw k."""

    path: Path
    base: Path
    draws: int
    seed: int
    timeout: float
    fixed: tuple[str, ...]
    random: tuple[Parameter, ...]
    grids: tuple[Parameter, ...]
    base_values: dict[str, Any]  # the base value (after ``set``) of every list parameter indexed
    draw_seed: bool
    rank_by: str = DEFAULT_RANK_BY  # the figure the worst draws are ranked by (largest first)

    @property
    def total(self) -> int:
        return self.draws * math.prod(len(g.args) for g in self.grids)

    @property
    def columns(self) -> list[str]:
        """The drawn columns, in SPEC order (grid, zipped, random, then the run seed)."""
        cols = [t.column for g in self.grids for t in (g.target, *(z for z, _ in g.zipped))]
        cols += [p.target.column for p in self.random]
        return cols + (["seed"] if self.draw_seed else [])

    def draw(self, k: int) -> Draw:
        """Draw ``k`` (0 ≤ k < :attr:`total`): a function of the SPEC and k alone."""
        if not 0 <= k < self.total:
            raise IndexError(f"draw {k} of {self.total}")
        g, r = divmod(k, self.draws)
        values: dict[Target, Any] = {}
        for p, step in zip(self.grids, _grid_steps(self.grids, g), strict=True):
            values[p.target] = p.args[step]
            for target, zvalues in p.zipped:
                values[target] = zvalues[step]
        for p in self.random:
            rng = np.random.default_rng(np.random.SeedSequence([self.seed, r, zlib.crc32(p.target.column.encode())]))
            values[p.target] = sample(p, rng)
        if self.draw_seed:
            values[Target("seed")] = int(np.random.SeedSequence([self.seed, r]).generate_state(1)[0]) % SEED_MAX
        settings = self._settings(values)
        texts = (*self.fixed, *(f"{key}={json.dumps(value)}" for key, value in settings))
        return Draw(k, {t.column: v for t, v in values.items()}, settings, texts)

    def _settings(self, values: dict[Target, Any]) -> tuple[tuple[str, Any], ...]:
        """(``--set`` name, value) of drawn values; list elements merged into the base value."""
        merged: dict[str, Any] = {}
        for target, value in values.items():
            if not target.index:
                merged[target.key] = value
                continue
            current = list(merged.get(target.key, self.base_values[target.key]))
            for i in target.index:
                current[i] = value
            merged[target.key] = current
        return tuple(merged.items())

    def config(self, draw: Draw, base: BaseFile | None = None) -> Config:
        """The validated configuration of ``draw`` (ConfigError naming the draw otherwise);
        ``base``: the base file already read (:meth:`base_file`)."""
        try:
            return (base or self.base_file()).config(draw.settings)
        except ConfigError as exc:
            raise ConfigError(f"{self.path}: draw {draw.index} ({_brief(draw.values)}): {exc}") from None

    def base_file(self) -> BaseFile:
        return BaseFile(self.base, self.fixed)


def sample(p: Parameter, rng: np.random.Generator) -> Any:
    """One value of distribution ``p``."""
    if p.kind == "choice":
        return p.args[int(rng.integers(len(p.args)))]
    a, b = p.args
    if p.kind == "uniform" and p.integer:
        return int(rng.integers(int(a), int(b), endpoint=True))
    if p.kind == "uniform":
        x = rng.uniform(a, b)
    elif p.kind == "log_uniform":
        x = math.exp(rng.uniform(math.log(a), math.log(b)))
    else:
        x = rng.normal(a, b)
    if p.clip is not None:
        x = min(max(x, p.clip[0]), p.clip[1])
    return float(x)


def _grid_steps(grids: tuple[Parameter, ...], g: int) -> tuple[int, ...]:
    """The step of each grid of grid point ``g`` (row-major, the last grid fastest)."""
    steps = []
    for p in reversed(grids):
        g, step = divmod(g, len(p.args))
        steps.append(step)
    return tuple(reversed(steps))


def _brief(values: dict[str, Any]) -> str:
    return ", ".join(f"{k}={json.dumps(v)}" for k, v in values.items())[:300]


def grid_points(spec: CampaignSpec) -> list[tuple[int, ...]]:
    """Every grid point's steps, in draw order (for tables that group by grid point)."""
    return list(itertools.product(*(range(len(p.args)) for p in spec.grids)))


# --- reading a SPEC -----------------------------------------------------------------------------


def load_spec(path: str | Path, validate: bool = True) -> CampaignSpec:
    """Read and check a SPEC; with ``validate`` every draw's configuration is validated too.
    Raises :class:`ConfigError` (one line naming the file, the entry and what is allowed)."""
    path = Path(path)
    try:
        data = yaml_load(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such campaign spec") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read ({getattr(exc, 'strerror', None) or exc})") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise ConfigError(f"{path}: not valid YAML{f' at line {mark.line + 1}' if mark else ''}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping with keys {', '.join(TOP_KEYS)}")
    unknown = [k for k in data if k not in TOP_KEYS]
    if unknown:
        raise ConfigError(f"{path}: unknown key '{unknown[0]}', allowed {', '.join(TOP_KEYS)}")
    spec = _build(path, data)
    if validate:
        base = spec.base_file()
        for k in range(spec.total):
            spec.config(spec.draw(k), base)
    return spec


def _build(path: Path, data: dict[str, Any]) -> CampaignSpec:
    if not isinstance(data.get("base"), str) or not data["base"]:
        raise ConfigError(f"{path}: base: expected the parameter file the draws start from (a path)")
    base = Path(os.path.normpath(path.parent / data["base"]))
    fixed = _fixed(path, data.get("set") or {})
    config = load_config(base, fixed)  # the base file and the fixed overrides, validated
    raw = data.get("parameters") or {}
    if not isinstance(raw, dict) or not raw:
        raise ConfigError(
            f"{path}: parameters: expected a mapping NODE.PARAM: {{KIND: ARGS}}, KIND one of {', '.join(KINDS)}"
        )
    params = [_parameter(path, str(key), entry, config) for key, entry in raw.items()]
    targets = [t for p in params for t in (p.target, *(z for z, _ in p.zipped))]
    _check_overlaps(path, targets)
    grids = tuple(p for p in params if p.kind == "grid")
    draws = _integer(path, "draws", data.get("draws", 1 if grids else None), 1)
    seed = _integer(path, "seed", data.get("seed"), 0, SEED_MAX)
    timeout = data.get("timeout", DEFAULT_TIMEOUT)
    if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or not timeout > 0:
        raise ConfigError(f"{path}: timeout: expected a positive number of seconds, got {timeout!r}")
    fixed_keys = {parse_override(o)[:2] for o in fixed}
    draw_seed = (SHARED, "seed") not in fixed_keys and all(t.key != "seed" for t in targets)
    base_values = {t.key: _base_value(config, t.key) for t in targets if t.index}
    rank_by = data.get("rank_by", DEFAULT_RANK_BY)
    if not isinstance(rank_by, str) or not re.fullmatch(r"[\w.\[\]]+", rank_by):
        raise ConfigError(
            f"{path}: rank_by: expected a figure of metrics.json as a dotted name "
            f"(e.g. {DEFAULT_RANK_BY}), got {rank_by!r}"
        )
    return CampaignSpec(
        path,
        base,
        draws,
        seed,
        float(timeout),
        tuple(fixed),
        tuple(p for p in params if p.kind != "grid"),
        grids,
        base_values,
        draw_seed,
        rank_by,
    )


def _fixed(path: Path, raw: Any) -> tuple[str, ...]:
    """``set``: a mapping NODE.PARAM: VALUE (or a list of NODE.PARAM=VALUE texts) → --set texts."""
    if isinstance(raw, list) and all(isinstance(x, str) for x in raw):
        return tuple(raw)
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: set: expected a mapping NODE.PARAM: VALUE")
    return tuple(f"{k}={json.dumps(v)}" for k, v in raw.items())


def _integer(path: Path, name: str, value: Any, lo: int, hi: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo or (hi is not None and value > hi):
        allowed = f"an integer in [{lo}, {hi}]" if hi is not None else f"an integer ≥ {lo}"
        raise ConfigError(f"{path}: {name}: expected {allowed}, got {value!r}")
    return value


def _schema_spec(path: Path, key: str) -> Spec:
    """The schema entry of a ``--set`` name (ConfigError for an unknown one)."""
    node, name, _ = parse_override(f"{key}=0")
    schema = SHARED_SCHEMA if node == SHARED else schema_for(node)
    if name not in schema:
        raise ConfigError(f"{path}: parameters: unknown parameter '{key}'")
    return schema[name]


def _base_value(config: Config, key: str) -> Any:
    node, name, _ = parse_override(f"{key}=0")
    return config.shared[name] if node == SHARED else config.node(node)[name]


def _target(path: Path, key: str, config: Config) -> tuple[Target, Spec]:
    match = _KEY.match(key.strip())
    if not match:
        raise ConfigError(f"{path}: parameters: '{key}' is not NODE.PARAM or NODE.PARAM[i,j,...]")
    target = Target(match["name"], tuple(int(i) for i in match["index"].split(",")) if match["index"] else ())
    schema = _schema_spec(path, target.key)
    if target.index:
        size = len(_base_value(config, target.key)) if schema.kind in ("floats", "ints") else 0
        if not size:
            raise ConfigError(
                f"{path}: parameters: {key}: [i] indexes a list parameter; {target.key} is a {schema.kind}"
                if schema.kind not in ("floats", "ints")
                else f"{path}: parameters: {key}: the base value of {target.key} is empty"
            )
        bad = [i for i in target.index if i >= size]
        if bad:
            raise ConfigError(f"{path}: parameters: {key}: index {bad[0]} out of range, {target.key} has {size} values")
    return target, schema


def _parameter(path: Path, key: str, entry: Any, config: Config) -> Parameter:
    where = f"{path}: parameters: {key}"
    target, schema = _target(path, key, config)
    if not isinstance(entry, dict) or not entry or next(iter(entry)) not in KINDS:
        raise ConfigError(f"{where}: expected {{KIND: ARGS}} with KIND one of {', '.join(KINDS)}, got {entry!r}")
    kind, args = next(iter(entry.items()))
    extra = [k for k in entry if k != kind and k not in ("clip", "zip")]
    if extra or ("zip" in entry and kind != "grid") or ("clip" in entry and kind != "normal"):
        bad = extra[0] if extra else ("zip" if "zip" in entry else "clip")
        raise ConfigError(f"{where}: '{bad}' does not go with {kind} (clip: normal only; zip: grid only)")
    if kind in ("choice", "grid"):
        if not isinstance(args, list) or not args:
            raise ConfigError(f"{where}: {kind}: expected a non-empty list of values")
        zipped = tuple(_zipped(path, key, len(args), entry.get("zip") or {}, config)) if kind == "grid" else ()
        return Parameter(target, kind, tuple(args), zipped=zipped)
    pair = _numbers(where, kind, args)
    integer = schema.kind in ("int", "ints")
    if integer and kind != "uniform":
        raise ConfigError(f"{where}: {kind} draws real numbers; {target.key} is an integer (use uniform or choice)")
    if kind == "log_uniform" and pair[0] <= 0:
        raise ConfigError(f"{where}: log_uniform: expected 0 < lo <= hi, got {list(pair)}")
    if kind == "normal" and pair[1] < 0:
        raise ConfigError(f"{where}: normal: expected [mean, std] with std >= 0, got {list(pair)}")
    clip = _numbers(f"{where}: clip", "clip", entry["clip"]) if "clip" in entry else None
    return Parameter(target, kind, pair, clip=clip, integer=integer)


def _numbers(where: str, kind: str, args: Any) -> tuple[float, float]:
    ok = (
        isinstance(args, list)
        and len(args) == 2
        and all(isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a) for a in args)
    )
    if not ok or (kind != "normal" and args[0] > args[1]):
        what = "[mean, std]" if kind == "normal" else "[lo, hi] with lo <= hi"
        raise ConfigError(f"{where}: {kind}: expected {what}, two finite numbers, got {args!r}")
    return float(args[0]), float(args[1])


def _zipped(path: Path, key: str, n: int, raw: Any, config: Config) -> list[tuple[Target, tuple[Any, ...]]]:
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: parameters: {key}: zip: expected a mapping NODE.PARAM: [values]")
    out = []
    for zkey, values in raw.items():
        target, _ = _target(path, str(zkey), config)
        if not isinstance(values, list) or len(values) != n:
            got = len(values) if isinstance(values, list) else type(values).__name__
            raise ConfigError(f"{path}: parameters: {key}: zip {zkey}: {got} values, but the grid has {n}")
        out.append((target, tuple(values)))
    return out


def _check_overlaps(path: Path, targets: list[Target]) -> None:
    """A parameter (or a list element) is drawn by one entry only."""
    seen: dict[str, set[int] | None] = {}
    for t in targets:
        before = seen.get(t.key, set())
        if t.key in seen and (before is None or not t.index or before & set(t.index)):
            raise ConfigError(f"{path}: parameters: {t.column} is drawn twice")
        seen[t.key] = None if not t.index else (before or set()) | set(t.index)
