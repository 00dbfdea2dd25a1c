"""``flexobs observability``: which flexure coefficients a run could learn, and from where."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from flexobs.experiments.commands import Subparsers, UsageError


def register(sub: Subparsers) -> None:
    """Add the ``observability`` subcommand to the subparsers ``sub``."""
    p = sub.add_parser(
        "observability",
        help="report which flexure coefficients and combinations a result could learn",
        description="From an estimation result: each beta's prior and posterior sigma and "
        "class, the eigen-directions of the prior-normalised beta covariance as named "
        "combinations, their correlation with the gyro biases, the variance removed in each "
        "flight phase (or segment), and the information analysis of the filter's linear "
        "system (rank, condition, per segment and for the whole run).",
    )
    p.add_argument("result", type=Path, help="flexobs estimation result (HDF5)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("-o", "--output", type=Path, metavar="DIR", help="write the figures here")
    p.add_argument(
        "--segments",
        type=int,
        default=6,
        metavar="N",
        help="equal segments of the run when the data set has no flight phases (default 6)",
    )
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if args.segments < 1:
        raise UsageError("--segments must be at least 1")
    from flexobs.experiments import api

    obs = api.observability(args.result, segments=args.segments)
    report = dict(obs.report)
    if args.output is not None:
        report["figures"] = [str(p) for p in obs.save_figures(args.output)]
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(obs.text())
    return 0
