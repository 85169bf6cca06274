"""Progress bars on stderr for the long-running commands (tqdm).

A bar is shown only when stderr is a terminal and ``--quiet`` was not given, so logs, pipes and
tests see nothing of it; it never writes to stdout (the commands' results go there).
"""

from __future__ import annotations

import sys
from typing import Any

QUIET_HELP = "no progress bar on stderr (there is none when stderr is not a terminal)"


def bar(total: float | None, desc: str, unit: str = "step", quiet: bool = False, **kwargs: Any) -> Any:
    """A tqdm bar on stderr, disabled with ``quiet`` or when stderr is not a terminal."""
    from tqdm import tqdm

    enabled = not quiet and sys.stderr.isatty()
    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=not enabled, dynamic_ncols=True, **kwargs)


class CountedPlant:
    """A plant whose ``step`` also advances ``progress`` by one (the rest is the plant's own)."""

    def __init__(self, plant: Any, progress: Any):
        self._plant, self._progress = plant, progress

    def __getattr__(self, name: str) -> Any:
        return getattr(self._plant, name)

    def step(self, *args: Any, **kwargs: Any) -> Any:
        self._progress.update(1)
        return self._plant.step(*args, **kwargs)
