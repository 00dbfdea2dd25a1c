"""``flexobs demo``: the paper reproduction and the flight study, as HTML reports."""

from __future__ import annotations

import argparse
from pathlib import Path

from flexobs.experiments.commands import Subparsers, UsageError


def register(sub: Subparsers) -> None:
    """Add the ``demo`` subcommand to the subparsers ``sub``."""
    p = sub.add_parser(
        "demo",
        help="run the main job on the built-in default and write the report",
        description="Reproduce the paper's flexure results, then simulate a flight with "
        "flight-phase vibration and GNSS outages, estimate the flexure coefficients with the "
        "ESKF and RTS smoother (plain, flexure and oracle filters) and the GTSAM batch "
        "smoother, report which coefficients the flight makes observable and the drift left "
        "over the outages, and write HTML reports.",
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
    if args.duration is not None and args.duration <= 0:
        raise UsageError("--duration must be positive")
    from flexobs.experiments import api

    for path in api.demo(args.out, quick=args.quick, duration_s=args.duration):
        print(f"report written to {path}")
    return 0
