"""The ``flexobs`` commands, one module each, and what they share.

A command module exposes ``register(sub)``, which adds its parser to the
``argparse`` subparsers ``sub`` and sets ``func`` to a function taking the
parsed arguments and returning the exit status. User mistakes raise
:class:`UsageError` (or :class:`flexobs.errors.DataError` for bad
input files); ``flexobs.experiments.cli.main`` turns either into one line on
stderr and exit status 2.

The command line imports only the module of the command it runs, so a new
command is a new module here plus its line in
:data:`flexobs.experiments.cli.COMMANDS` (name, module, one-line summary, the
same as its parser's ``help``; ``tests/test_cli.py`` checks that they agree).
This package itself imports nothing beyond the standard library (and
:mod:`flexobs.errors`).
"""

from __future__ import annotations

import argparse
import math
from typing import Any, NoReturn

from flexobs.errors import FlexobsError

PROG = "flexobs"

Subparsers = Any
"""The object ``ArgumentParser.add_subparsers`` returns."""


class UsageError(FlexobsError):
    """A user mistake: reported in one line, exit status 2."""

    def __init__(self, message: str, prog: str = PROG) -> None:
        super().__init__(message)
        self.prog = prog


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are :class:`UsageError`, not an exit."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(message, self.prog)


def add_set_option(parser: argparse.ArgumentParser, what: str) -> None:
    """``--set KEY=VALUE`` (repeatable): override a key of ``what`` (a TOML file's keys)."""
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"override a {what} key (dotted path, TOML value), repeatable",
    )


def add_progress_option(parser: argparse.ArgumentParser) -> None:
    """``--progress / --no-progress``; ``None`` (the default) means: when stderr is a terminal."""
    parser.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar (default: when stderr is a terminal)",
    )


def finite(x: Any) -> Any:
    """``x`` with every NaN or infinity written as None (JSON has neither)."""
    if isinstance(x, dict):
        return {k: finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [finite(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
