"""The ``flexobs`` command line.

Every user mistake (a bad option, a value out of range, a file that cannot be
read) ends in one line on stderr, ``flexobs: error: ...``, and exit status 2;
no traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any

import flexobs
from flexobs.datasets.errors import DataError
from flexobs.experiments import cmd_estimate, cmd_import, cmd_inspect, cmd_simulate, paper
from flexobs.experiments.commands import PROG, Parser, UsageError

_CASE_PREFIX = {
    paper.SensorLevelCase: "sensor",
    paper.ConstantAccelerationCase: "constant",
    paper.SinusoidalAccelerationCase: "sinusoid",
}


def _case_option(cls: type[paper.PaperCase], field_name: str) -> str:
    return f"--{_CASE_PREFIX[cls]}-{field_name.replace('_', '-')}"


def _add_paper_parser(sub: Any) -> None:
    p = sub.add_parser(
        "paper",
        help="reproduce the source paper's three flexure results",
        description=(
            "Recompute the source paper's headline flexure drifts by closed form and by "
            "exact-kinematics simulation, beside the paper's printed figures. Change any "
            "input to explore; the paper's figure is then not shown."
        ),
    )
    p.add_argument("--json", action="store_true", help="print the table as JSON on stdout")
    p.add_argument(
        "--case",
        action="append",
        choices=paper.CASE_NAMES,
        help="run only this case (repeatable; default: all three)",
    )
    p.add_argument(
        "--samples-per-period",
        type=int,
        default=paper.Simulation.samples_per_period,
        help="gyro samples per vibration period, multiple of 4 (default: %(default)s)",
    )
    p.add_argument(
        "--periods",
        type=int,
        default=paper.Simulation.periods,
        help="vibration periods simulated (default: %(default)s)",
    )
    for cls in paper.CASES:
        group = p.add_argument_group(f"{cls.name} inputs", (cls.__doc__ or "").split("\n")[0])
        default = cls()
        for f in fields(cls):
            value = getattr(default, f.name)
            option = _case_option(cls, f.name)
            if isinstance(value, str):
                group.add_argument(
                    option,
                    dest=f"{cls.name}:{f.name}",
                    choices=("x", "y", "z"),
                    default=value,
                    help="(default: %(default)s)",
                )
                continue
            bound = cls.bounds[f.name]
            group.add_argument(
                option,
                dest=f"{cls.name}:{f.name}",
                type=float,
                default=value,
                metavar=bound.unit.upper().replace("/", "_PER_"),
                help=f"{bound.low:g} to {bound.high:g} {bound.unit} (default: %(default)s)",
            )
    p.set_defaults(func=_run_paper)


def _cases_from_args(args: argparse.Namespace) -> list[paper.PaperCase]:
    wanted = args.case or list(paper.CASE_NAMES)
    out = []
    for cls in paper.CASES:
        if cls.name not in wanted:
            continue
        values = {f.name: getattr(args, f"{cls.name}:{f.name}") for f in fields(cls)}
        case = cls(**values)
        try:
            case.validate()
        except ValueError as exc:
            field_name = str(exc).split(" ", 1)[0]
            option = _case_option(cls, field_name) if field_name in values else cls.name
            raise UsageError(f"{option}: {exc}") from None
        out.append(case)
    return out


def _simulation_from_args(args: argparse.Namespace) -> paper.Simulation:
    sim = paper.Simulation(args.samples_per_period, args.periods)
    try:
        sim.check()
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    return sim


def _run_paper(args: argparse.Namespace) -> int:
    cases = _cases_from_args(args)
    sim = _simulation_from_args(args)
    rows = [paper.evaluate(c, sim) for c in cases]
    if args.json:
        json.dump([r.as_json() for r in rows], sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(paper.format_table(rows))
    return 0


def _add_demo_parser(sub: Any) -> None:
    p = sub.add_parser(
        "demo",
        help="run the main job on the built-in default and write the report",
        description="Reproduce the paper's flexure results, then simulate a flight with "
        "flight-phase vibration and GNSS outages, estimate the flexure coefficients with the "
        "ESKF and RTS smoother (with and without the flexure states), and write HTML reports.",
    )
    p.add_argument(
        "--out", type=Path, default=Path("out"), help="output folder (default: %(default)s)"
    )
    p.add_argument("--quick", action="store_true", help="fewer points in the sweeps")
    p.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="fly only the first S seconds of the flight study (default: the whole mission)",
    )
    p.set_defaults(func=_run_demo)


def _run_demo(args: argparse.Namespace) -> int:
    from flexobs.experiments import flight_study, report

    path = report.write_paper_report(args.out / "paper", quick=args.quick)
    print(f"report written to {path}")
    if args.duration is not None and args.duration <= 0:
        raise UsageError("--duration must be positive")
    path = flight_study.write_flight_report(args.out / "flight", duration=args.duration)
    print(f"report written to {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``flexobs`` command."""
    parser = Parser(
        prog=PROG,
        description="Flexure analysis and in-flight flexure-coefficient estimation for "
        "ring-laser-gyro strapdown inertial systems.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {flexobs.__version__}")
    sub = parser.add_subparsers(title="commands", dest="command", metavar="COMMAND")
    sub.required = True
    for add in _SUBCOMMANDS:
        add(sub)
    for action in sub.choices.values():
        action.add_argument("--version", action="version", version=f"{PROG} {flexobs.__version__}")
    return parser


_SUBCOMMANDS: tuple[Callable[[Any], None], ...] = (
    _add_paper_parser,
    _add_demo_parser,
    cmd_simulate.register,
    cmd_inspect.register,
    cmd_import.register,
    cmd_estimate.register,
)


EXIT_BROKEN_PIPE = 141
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
    parser = build_parser()
    try:
        try:
            args = parser.parse_args(argv)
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
    except DataError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"{PROG}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
