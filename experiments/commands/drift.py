"""``flexobs drift``: the attitude drift flexure leaves in free-inertial windows."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from flexobs.experiments.commands import (
    PROG,
    Subparsers,
    UsageError,
    add_progress_option,
    add_set_option,
    finite,
)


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
        "the flexure filter predicts from its beta covariance. With --seeds N, simulate a "
        "scenario N times with beta drawn from the filter's prior and report per window and "
        "axis the observed spread of the residual against the predicted one, with its "
        "two-sided 99% band, and the ratios of the filters' RMS drifts with their 99% "
        "intervals; on the scenario's own GNSS outages, each filter's drift against what "
        "the flight's covariance recursion predicts (docs/drift.md).",
    )
    p.add_argument("data", metavar="DATA", help="flexobs HDF5 data set; with --seeds, a scenario")
    p.add_argument(
        "--outages",
        metavar="START:END,...",
        help="free-inertial windows in s (default: the data set's or scenario's GNSS "
        "outages); every aiding stream is withheld in them",
    )
    p.add_argument("--config", metavar="FILE.toml", help="filter configuration")
    add_set_option(p, "configuration")
    p.add_argument(
        "--seeds",
        type=int,
        metavar="N",
        help="run the scenario DATA with N seeds on the Monte Carlo engine (at least 2)",
    )
    p.add_argument(
        "--seed",
        type=int,
        metavar="S",
        help="campaign seed (with --seeds; default: the scenario's)",
    )
    p.add_argument(
        "--workers",
        type=int,
        metavar="W",
        help="local worker processes (with --seeds; default: one per core)",
    )
    p.add_argument(
        "--duration",
        type=float,
        metavar="SECONDS",
        help="simulate only the first SECONDS of the scenario (with --seeds)",
    )
    add_progress_option(p)
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument(
        "-o",
        "--output",
        type=Path,
        metavar="DIR",
        help="write drift.json, drift.png and the three result files here; with --seeds, "
        "drift.json and each seed's record (an interrupted campaign resumes)",
    )
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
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
    if args.seeds is None:
        for flag, value in (("--seed", args.seed), ("--workers", args.workers),
                            ("--duration", args.duration)):  # fmt: skip
            if value is not None:
                raise UsageError(f"{flag}: only with --seeds")
        return _one(args, windows, overrides)
    return _campaign(args, windows, overrides)


def _one(
    args: argparse.Namespace, windows: list[tuple[float, float]] | None, overrides: dict
) -> int:
    from flexobs.experiments import api

    table = api.drift(
        Path(args.data), outages=windows, config=args.config, overrides=overrides,
        folder=args.output,
    )  # fmt: skip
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


def _campaign(
    args: argparse.Namespace, windows: list[tuple[float, float]] | None, overrides: dict
) -> int:
    from flexobs.experiments import api

    if args.seeds < 2:
        raise UsageError(f"--seeds: must be at least 2, not {args.seeds}")
    if args.seed is not None and args.seed < 0:
        raise UsageError(f"--seed: must be at least 0, not {args.seed}")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers: must be at least 1, not {args.workers}")
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration: must be positive, not {args.duration:g}")
    if args.config is not None:
        raise UsageError("--config: not with --seeds; give the keys with --set")
    show = sys.stderr.isatty() if args.progress is None else args.progress
    table = api.drift_campaign(
        args.data,
        args.output,
        seeds=args.seeds,
        seed=args.seed,
        workers=args.workers,
        outages=windows,
        duration_s=args.duration,
        overrides=overrides,
        progress=show,
    )
    report = table.attrs["report"]
    if args.json:
        print(json.dumps(finite(report), indent=2))
    else:
        print(table.attrs["text"])
    for f in report["failed"]:
        print(
            f"{PROG}: warning: {args.data}: {f['key']} (seed {f['seed']}) failed: {f['reason']}",
            file=sys.stderr,
        )
    return 1 if report["failed"] else 0
