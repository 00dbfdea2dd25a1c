"""``flexobs drift``: the attitude drift flexure leaves in free-inertial windows."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from flexobs.experiments.commands import PROG, Subparsers, UsageError, add_set_option


def register(sub: Subparsers) -> None:
    """Add the ``drift`` subcommand to the subparsers ``sub``."""
    p = sub.add_parser(
        "drift",
        help="measure the residual attitude drift after flexure correction in free-inertial "
        "windows",
        description="On one data set, run the plain filter (no flexure states), the flexure "
        "filter (beta estimated) and, where the data set has truth, an oracle with the true "
        "beta fixed; for each free-inertial window report each one's attitude drift rate per "
        "axis (deg/hr), the flexure part of it from the sensed regressors, and the residual "
        "the flexure filter predicts from its beta covariance (docs/drift.md).",
    )
    p.add_argument("data", type=Path, help="flexobs HDF5 data set")
    p.add_argument(
        "--outages",
        metavar="START:END,...",
        help="free-inertial windows in s (default: the data set's GNSS outages); every "
        "aiding stream is withheld in them",
    )
    p.add_argument("--config", metavar="FILE.toml", help="filter configuration")
    add_set_option(p, "configuration")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument(
        "-o",
        "--output",
        type=Path,
        metavar="DIR",
        help="write drift.json, drift.png and the three result files here",
    )
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from flexobs.experiments import api
    from flexobs.experiments.drift import parse_windows
    from flexobs.tomlconfig import parse_override

    windows = None
    if args.outages is not None:
        try:
            windows = parse_windows(args.outages)
        except ValueError as exc:
            raise UsageError(f"--outages: {exc}") from None
    if args.output is not None and args.output.exists() and not args.output.is_dir():
        raise UsageError(f"{args.output}: is a file; give a folder")
    overrides = dict(parse_override(item) for item in args.set)
    table = api.drift(
        args.data, outages=windows, config=args.config, overrides=overrides, folder=args.output
    )
    report = table.attrs["report"]
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(table.attrs["text"])
    failed = [n for n, status in report["status"].items() if status != "ok"]
    for name in failed:
        reason = report["reason"][name]
        print(f"{PROG}: warning: {args.data}: the {name} filter: {reason}", file=sys.stderr)
    return 1 if failed else 0
