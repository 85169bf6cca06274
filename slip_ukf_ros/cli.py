"""Shared command-line behaviour: user mistakes exit 2 with one line, tracebacks only with --debug."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from pathlib import Path

from slip_ukf_ros.config import ConfigError

EXIT_USAGE = 2


class UserError(Exception):
    """A mistake of the user (bad file, bad output directory); printed as one line, exit 2."""


def prepare_out_dir(path: str | Path, overwrite: bool) -> Path:
    """Create the output directory; refuse an existing non-empty one unless ``overwrite``."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a directory")
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise UserError(f"--out {out}: directory exists and is not empty (pass --overwrite to reuse it)")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out {out}: cannot create directory ({exc.strerror})") from None
    if not os.access(out, os.W_OK):
        raise UserError(f"--out {out}: directory is not writable")
    return out


def run_cli(parser: argparse.ArgumentParser, body: Callable[[argparse.Namespace], int], argv: list[str] | None) -> int:
    """Parse ``argv`` and run ``body``; map user errors to exit status 2 and a single stderr line."""
    args = parser.parse_args(argv)
    try:
        return body(args)
    except (ConfigError, UserError, FileNotFoundError) as exc:
        if getattr(args, "debug", False):
            raise
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"{parser.prog}: error: {message}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{parser.prog}: interrupted", file=sys.stderr)
        return 130
