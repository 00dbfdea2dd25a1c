"""``flexobs paper``: the source paper's three flexure results, recomputed."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import fields

from flexobs.experiments.commands import Subparsers, UsageError
from flexobs.experiments.studies import paper

_CASE_PREFIX = {
    paper.SensorLevelCase: "sensor",
    paper.ConstantAccelerationCase: "constant",
    paper.SinusoidalAccelerationCase: "sinusoid",
}


def _case_option(cls: type[paper.PaperCase], field_name: str) -> str:
    return f"--{_CASE_PREFIX[cls]}-{field_name.replace('_', '-')}"


def register(sub: Subparsers) -> None:
    """Add the ``paper`` subcommand to the subparsers ``sub``."""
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
