"""``flexobs batch``: one estimator over many data sets, on the Monte Carlo engine."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from flexobs.experiments.commands import (
    Subparsers,
    UsageError,
    add_progress_option,
    add_set_option,
)
from flexobs.experiments.commands.montecarlo import add_cluster_options, engine_options_from_args
from flexobs.tomlconfig import parse_override


def register(sub: Subparsers) -> None:
    p = sub.add_parser(
        "batch",
        help="run an estimator on many data sets (files or folders)",
        description="Estimate every data set given (files, or folders of .h5 files) on local "
        "workers or a Dask cluster; write one result file per data set, batch.csv (one row "
        "per data set, sorted by path) and summary.json (with run times). A data set that "
        "cannot be read or whose estimate fails is recorded with its reason; the exit status "
        "is 1 when any failed.",
    )
    p.add_argument("data", type=Path, nargs="+", help="flexobs HDF5 data sets or folders of them")
    p.add_argument("-o", "--output", type=Path, required=True, help="batch folder")
    p.add_argument("--method", default="eskf", help="estimator (default: %(default)s)")
    p.add_argument("--smooth", action="store_true", help="also run the RTS smoother")
    p.add_argument("--config", metavar="FILE.toml", help="estimator configuration")
    add_set_option(p, "configuration")
    add_cluster_options(p)
    p.add_argument("--json", action="store_true", help="print summary.json on stdout")
    add_progress_option(p)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from flexobs.errors import DataError
    from flexobs.experiments import api

    engine = engine_options_from_args(args)
    show = sys.stderr.isatty() if args.progress is None else args.progress
    try:
        table = api.batch(
            args.data,
            args.output,
            method=args.method,
            smooth=args.smooth,
            config=args.config,
            overrides=dict(parse_override(item) for item in args.set),
            progress=show,
            **engine,
        )
    except DataError as exc:
        if exc.field is None or exc.file is not None:
            raise
        head, _, rest = exc.field.partition(".")
        option = {"method": "--method", "config": "--config", "set": f"--set {rest}"}.get(head)
        raise UsageError(f"{option or exc.field}: {exc.problem}") from None
    summary = table.attrs["summary"]
    if args.json:
        json.dump(summary, sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        print(
            f"{args.output}: {summary['files']} data sets, {summary['ok']} estimated, "
            f"{summary['failed']} failed, {summary['wall_seconds']:.1f} s"
        )
        for f in summary["failures"]:
            print(f"  failed: {f['file']}: {f['reason']}", file=sys.stderr)
    return 0 if summary["failed"] == 0 else 1
