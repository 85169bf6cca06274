"""Shared command-line behaviour: user mistakes exit 2 with one line, tracebacks only with --debug."""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path

from slip_ukf_ros.base.param_file import ConfigError
from slip_ukf_ros.base.progress import QUIET_HELP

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
    probe = out / ".slip_ukf_ros_write_test"
    try:  # os.access says yes to root on a read-only file system: write something
        with probe.open("wb") as fh:
            fh.write(b"\0" * 4096)
            fh.flush()
            os.fsync(fh.fileno())
    except OSError as exc:
        raise UserError(f"--out {out}: directory is not writable ({exc.strerror or exc})") from None
    finally:
        with contextlib.suppress(OSError):
            probe.unlink()
    return out


def add_params_args(parser: argparse.ArgumentParser, help: str = "ROS 2 parameter file (params/*.yaml)") -> None:
    """The positional parameter file and the repeatable ``--set NODE.PARAM=VALUE`` of every run command."""
    parser.add_argument("params", help=help)
    parser.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE", help="override one parameter")


def add_out_args(
    parser: argparse.ArgumentParser,
    help: str = "output directory",
    overwrite_help: str = "allow writing into an existing directory",
) -> None:
    """``--out DIR`` (required) and ``--overwrite``."""
    parser.add_argument("--out", required=True, help=help)
    parser.add_argument("--overwrite", action="store_true", help=overwrite_help)


def add_tail_args(parser: argparse.ArgumentParser, quiet_help: str | None = QUIET_HELP) -> argparse.ArgumentParser:
    """``--quiet`` (unless ``quiet_help`` is None) and ``--debug``; returns ``parser``."""
    if quiet_help is not None:
        parser.add_argument("--quiet", action="store_true", help=quiet_help)
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    return parser


@contextlib.contextmanager
def as_user_errors(*kinds: type[Exception]) -> Iterator[None]:
    """Re-raise exceptions of ``kinds`` (a bag that cannot serve, a bad tuning spec) as
    :class:`UserError`: one line naming the problem, exit status 2."""
    try:
        yield
    except kinds as exc:
        raise UserError(str(exc)) from None


def run_cli(parser: argparse.ArgumentParser, body: Callable[[argparse.Namespace], int], argv: list[str] | None) -> int:
    """Parse ``argv`` and run ``body``; map user errors to exit status 2 and a single stderr line."""
    args = parser.parse_args(argv)
    debug = getattr(args, "debug", False)
    previous = warnings.showwarning
    if not debug:  # a warning is one line too (no source line, no file position)

        def one_line(message, category, filename, lineno, file=None, line=None):  # noqa: ANN001, ARG001
            print(f"{parser.prog}: warning: {' '.join(str(message).split())}", file=sys.stderr)

        warnings.showwarning = one_line
    try:
        return body(args)
    except (ConfigError, UserError, FileNotFoundError) as exc:
        if debug:
            raise
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"{parser.prog}: error: {message}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:  # unreadable input, full disk, ...: the file and the reason, one line
        if debug:
            raise
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"{parser.prog}: error: {where}{exc.strerror or ' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_USAGE
    except FloatingPointError as exc:  # a plant blow-up (non-finite state): the run failed, no traceback
        if debug:
            raise
        print(f"{parser.prog}: error: {' '.join(str(exc).split())}; run stopped", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{parser.prog}: interrupted", file=sys.stderr)
        return 130
    finally:
        warnings.showwarning = previous
