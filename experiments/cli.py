"""The ``flexobs`` command line: the parser and the dispatcher.

Each command lives in its own module under :mod:`flexobs.experiments.commands`,
which adds its parser (``register(sub)``) and runs it. Only the module of the
command given is imported, so ``flexobs --help`` and ``flexobs --version`` load
neither numpy nor any estimator; the other commands appear in the help with the
one-line summary of :data:`COMMANDS`.

Every user mistake (a bad option, a value out of range, a file that cannot be
read) ends in one line on stderr, ``flexobs: error: ...``, and exit status 2;
no traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
from collections.abc import Collection, Sequence
from typing import Final, NamedTuple

import flexobs
from flexobs.errors import FlexobsError
from flexobs.experiments.commands import PROG, Parser, UsageError


class Command(NamedTuple):
    """A ``flexobs`` command: its module under ``flexobs.experiments.commands``, its summary."""

    module: str
    help: str


COMMANDS: Final[dict[str, Command]] = {
    "paper": Command("paper", "reproduce the source paper's three flexure results"),
    "demo": Command("demo", "run the main job on the built-in default and write the report"),
    "scenarios": Command("scenarios", "list the built-in scenarios, or print one as TOML"),
    "simulate": Command("simulate", "simulate a scenario into an HDF5 data set"),
    "info": Command("inspect", "summarize a data-set file"),
    "plot": Command("inspect", "write a quick-look figure of a data set or an estimation result"),
    "import": Command(
        "import_", "import a recorded IMU log (and GNSS log) from CSV into a data set"
    ),
    "estimate": Command(
        "estimate", "run the ESKF (optional RTS smoothing) or the GTSAM smoother on a data set"
    ),
    "export": Command("export", "export a result's navigation solution as CSV"),
    "observability": Command(
        "observability",
        "report which flexure coefficients and combinations a result could learn",
    ),
    "drift": Command(
        "drift",
        "measure the residual attitude drift after flexure correction in free-inertial windows",
    ),
    "design": Command(
        "design", "sweep flight profiles for what makes the flexure coefficients observable"
    ),
    "montecarlo": Command(
        "montecarlo", "run a Monte Carlo campaign (seeded simulate-and-estimate runs)"
    ),
    "batch": Command("batch", "run an estimator on many data sets (files or folders)"),
}
"""Every command, in the order of ``flexobs --help``. A module may add more than one."""


def _selected(argv: Sequence[str]) -> str | None:
    """The command named on the command line: the first argument not an option."""
    for arg in argv:
        if arg == "--":
            return None
        if not arg.startswith("-"):
            return arg if arg in COMMANDS else None
    return None


def build_parser(commands: Collection[str] | None = None) -> argparse.ArgumentParser:
    """The argument parser of the ``flexobs`` command.

    Parameters
    ----------
    commands : collection of str, optional
        Build these commands' parsers in full (importing their modules) and the others
        as their one-line summaries only. Default: every command in full.
    """
    parser = Parser(
        prog=PROG,
        description="Flexure analysis and in-flight flexure-coefficient estimation for "
        "ring-laser-gyro strapdown inertial systems.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {flexobs.__version__}")
    sub = parser.add_subparsers(title="commands", dest="command", metavar="COMMAND")
    sub.required = True
    chosen = COMMANDS if commands is None else commands
    wanted = {COMMANDS[name].module for name in chosen}
    registered: set[str] = set()
    for name, cmd in COMMANDS.items():
        if name in sub.choices:
            continue
        if cmd.module in wanted and cmd.module not in registered:
            module = importlib.import_module(f"flexobs.experiments.commands.{cmd.module}")
            module.register(sub)
            registered.add(cmd.module)
        if name not in sub.choices:
            sub.add_parser(name, help=cmd.help)
    for action in sub.choices.values():
        action.add_argument("--version", action="version", version=f"{PROG} {flexobs.__version__}")
    return parser


EXIT_BROKEN_PIPE: Final = 141
"""Exit status when the reader of stdout went away: a process ended by SIGPIPE (128 + 13)."""


def _discard_stdout() -> None:
    """Point stdout at the null device, so that the interpreter's last flush cannot fail."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    A reader of stdout that goes away (``flexobs ... | head -c 1``) ends the
    command quietly with :data:`EXIT_BROKEN_PIPE`.
    """
    args_in = sys.argv[1:] if argv is None else list(argv)
    command = _selected(args_in)
    parser = build_parser([] if command is None else [command])
    try:
        try:
            args = parser.parse_args(args_in)
            status: int = args.func(args)
        finally:
            sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's exit
        return status
    except BrokenPipeError:  # an OSError: before that clause
        _discard_stdout()
        return EXIT_BROKEN_PIPE
    except UsageError as exc:
        print(f"{exc.prog}: error: {exc}", file=sys.stderr)
        return 2
    except FlexobsError as exc:  # DataError and the API's other one-line errors
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"{PROG}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
