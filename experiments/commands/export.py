"""``flexobs export``: a result's navigation solution as CSV (``Result.export_csv``)."""

from __future__ import annotations

import argparse
from pathlib import Path

from flexobs.errors import DataError
from flexobs.experiments import api
from flexobs.experiments.commands import Subparsers


def register(sub: Subparsers) -> None:
    """Add the ``export`` subcommand to the subparsers ``sub``."""
    e = sub.add_parser(
        "export",
        help="export a result's navigation solution as CSV",
        description="Write the navigation solution of a result file at the navigation rate: "
        "time, position, velocity, roll/pitch/yaw and their 1-sigma.",
    )
    e.add_argument("result", type=Path, help="flexobs estimation result (HDF5)")
    e.add_argument("--csv", type=Path, required=True, metavar="OUT.csv", help="CSV to write")
    e.add_argument("--smoothed", action="store_true", help="the smoothed solution (epochs)")
    e.set_defaults(func=_run_export)


def _run_export(args: argparse.Namespace) -> int:
    result = api.load(args.result)
    if not isinstance(result, api.Result):
        raise DataError(
            "a data set, not a flexobs estimation result", file=args.result, field="/@kind"
        )
    rows = result.export_csv(args.csv, smoothed=args.smoothed)
    print(f"{args.csv}: {rows} rows")
    return 0
