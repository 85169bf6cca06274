"""The parameter grid of ``slip-ukf-reestimate``: ``--set-grid NODE.PARAM=V1,V2,...`` axes, and
the configs of their product (each a full, validated :class:`~slip_ukf_ros.base.config.Config`)."""

from __future__ import annotations

import itertools
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from slip_ukf_ros.base.config import Config, load_config
from slip_ukf_ros.base.param_file import ConfigError, parse_override
from slip_ukf_ros.base.schema import NODE_SCHEMA, SHARED_SCHEMA


def split_values(text: str) -> list[str]:
    """Split ``V1,V2,...`` on the commas outside brackets (so ``[1,2],[3,4]`` is two values)."""
    out, depth, cur = [], 0, []
    for ch in text:
        if ch in "[{(":
            depth += 1
        elif ch in "]})":
            depth -= 1
        if ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
        else:
            cur.append(ch)
    out.append("".join(cur).strip())
    return [v for v in out if v != ""]


def _spec(node: str, name: str):
    return (SHARED_SCHEMA if node == "/**" else {**SHARED_SCHEMA, **NODE_SCHEMA.get(node, {})}).get(name)


def _override(node: str, name: str, raw: str) -> str:
    """The ``--set`` text for one grid value; a number given to a fixed-length list fills it."""
    from slip_ukf_ros.base.param_file import yaml_load

    spec = _spec(node, name)
    value = yaml_load(raw) if raw.strip() else ""
    if (
        spec is not None
        and spec.kind == "floats"
        and spec.length
        and isinstance(value, (int, float))
        and not isinstance(value, bool)
    ):
        value = [float(value)] * spec.length
    key = name if node == "/**" else f"{node}.{name}"
    return f"{key}={json.dumps(value)}"


def parse_grid(specs: Sequence[str]) -> list[tuple[str, list[str], list[Any]]]:
    """``NODE.PARAM=V1,V2`` texts → [(label, [--set texts], [values])]."""
    from slip_ukf_ros.base.param_file import yaml_load

    axes = []
    for text in specs:
        if "=" not in text:
            raise ConfigError(f"--set-grid {text!r}: expected NODE.PARAM=V1,V2,...")
        key, raw = text.split("=", 1)
        node, name, _ = parse_override(f"{key}=0")
        values = split_values(raw)
        if not values:
            raise ConfigError(f"--set-grid {text!r}: no values")
        label = key if node != "/**" else name
        sets = [_override(node, name, v) for v in values]
        axes.append((label, sets, [yaml_load(v) for v in values]))
    return axes


def refuse_fused_inputs(config: Config) -> None:
    """A grid replays the 7-state filter on a bag's pose and wheel speeds: a configuration that
    declares fused inputs (``estimator.odom0``/``imu0``/``pose0``) is refused here, not run as
    another (one point of it goes to analysis/reestimate_fused.py)."""
    from slip_ukf_ros.core.fusion_inputs import inputs_from_config

    if inputs_from_config(config.node("estimator")):
        raise ConfigError(
            f"{config.source}: estimator.odom0/imu0/pose0 declared: a grid replays "
            "the 7-state filter only (the fused estimator re-estimates one point: --set)"
        )


def grid_configs(params: str | Path, sets: Sequence[str], grid: Sequence[str]) -> tuple[list[Config], list[dict]]:
    """One validated Config per grid point (cartesian product) and its {label: value} row."""
    axes = parse_grid(grid)
    configs, rows = [], []
    for combo in itertools.product(*[range(len(a[1])) for a in axes]) if axes else [()]:
        extra = [axes[i][1][j] for i, j in enumerate(combo)]
        configs.append(load_config(params, [*sets, *extra]))
        refuse_fused_inputs(configs[-1])
        rows.append({axes[i][0]: axes[i][2][j] for i, j in enumerate(combo)})
    return configs, rows


# --------------------------------------------------------------------------- outputs
