"""``flexobs paper``: the source paper's three flexure results, recomputed."""

from __future__ import annotations

import argparse
import json
import sys

from flexobs.errors import DataError
from flexobs.experiments import api
from flexobs.experiments.commands import Subparsers, UsageError

_CASE_PREFIX = {
    "sensor-level": "sensor",
    "system-level-constant": "constant",
    "system-level-sinusoidal": "sinusoid",
}


def _case_option(case: str, field_name: str) -> str:
    return f"--{_CASE_PREFIX[case]}-{field_name.replace('_', '-')}"


def register(sub: Subparsers) -> None:
    """Add the ``paper`` subcommand to the subparsers ``sub``."""
    known = api.paper_inputs()
    sim = known.pop("simulation")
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
        choices=list(known),
        help="run only this case (repeatable; default: all three)",
    )
    p.add_argument(
        "--samples-per-period",
        type=int,
        default=sim["samples_per_period"],
        help="gyro samples per vibration period, multiple of 4 (default: %(default)s)",
    )
    p.add_argument(
        "--periods",
        type=int,
        default=sim["periods"],
        help="vibration periods simulated (default: %(default)s)",
    )
    for case, about in known.items():
        group = p.add_argument_group(f"{case} inputs", about["description"])
        for name, spec in about["inputs"].items():
            option = _case_option(case, name)
            if "choices" in spec:
                group.add_argument(
                    option,
                    dest=f"{case}:{name}",
                    choices=spec["choices"],
                    default=spec["default"],
                    help="(default: %(default)s)",
                )
                continue
            group.add_argument(
                option,
                dest=f"{case}:{name}",
                type=float,
                default=spec["default"],
                metavar=spec["unit"].upper().replace("/", "_PER_"),
                help=f"{spec['low']:g} to {spec['high']:g} {spec['unit']} (default: %(default)s)",
            )
    p.set_defaults(func=_run_paper)


def _run_paper(args: argparse.Namespace) -> int:
    inputs: dict[str, dict[str, object]] = {}
    for dest, value in vars(args).items():
        case, sep, name = dest.partition(":")
        if sep:
            inputs.setdefault(case, {})[name] = value
    try:
        table = api.paper(
            args.case,
            inputs=inputs,
            samples_per_period=args.samples_per_period,
            periods=args.periods,
        )
    except DataError as exc:
        case, _, name = (exc.field or "").partition(".")
        option = _case_option(case, name) if name else case
        raise UsageError(f"{option}: {exc.problem}") from None
    if args.json:
        json.dump(table.to_json(), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(table.text())
    return 0
