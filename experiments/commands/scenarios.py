"""``flexobs scenarios``: list the built-in scenarios, or print one as TOML."""

from __future__ import annotations

import argparse
import sys

from flexobs.experiments import api
from flexobs.experiments.commands import Subparsers


def register(sub: Subparsers) -> None:
    """Add the ``scenarios`` subcommand to the subparsers ``sub``."""
    p = sub.add_parser(
        "scenarios",
        help="list the built-in scenarios, or print one as TOML",
        description="List the built-in scenarios (name, duration, description), or print one "
        "as TOML with --show so it can be copied and edited.",
    )
    p.add_argument("--show", metavar="NAME", help="print this scenario's TOML")
    p.set_defaults(func=_run_scenarios)


def _run_scenarios(args: argparse.Namespace) -> int:
    if args.show:
        sys.stdout.write(api.scenario(args.show).toml)
        return 0
    rows = []
    for name in api.scenarios():
        s = api.scenario(name)
        rows.append((name, f"{s.duration_s / 60:.1f} min", s.description))
    width = max(len(r[0]) for r in rows)
    for name, dur, desc in rows:
        print(f"{name:<{width}}  {dur:>9}  {desc}")
    return 0
