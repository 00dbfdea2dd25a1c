"""``flexobs montecarlo``: a campaign of seeded simulate-and-estimate runs."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from flexobs.experiments.commands import Subparsers, UsageError, add_progress_option, finite


def add_cluster_options(p: argparse.ArgumentParser) -> None:
    """``--workers K | --scheduler ADDRESS`` and ``--timeout``, shared with ``flexobs batch``."""
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--workers",
        type=int,
        metavar="K",
        help="local worker processes, one thread each (default: the machine's cores)",
    )
    g.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="an existing Dask cluster, e.g. tcp://host:8786 (workers must see the output "
        "folder and run the same flexobs)",
    )
    p.add_argument(
        "--timeout",
        type=float,
        metavar="S",
        help="seconds to wait for the scheduler before giving up (default: 10)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="finish a campaign in the output folder: run only what is not committed",
    )


def engine_options_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The ``workers``, ``scheduler``, ``timeout_s`` and ``resume`` of the Python API."""
    if args.workers is not None and args.workers < 1:
        raise UsageError("--workers: must be at least 1")
    if args.timeout is not None and args.timeout <= 0:
        raise UsageError("--timeout: must be positive")
    return {
        "workers": args.workers,
        "scheduler": args.scheduler,
        "timeout_s": args.timeout,
        "resume": args.resume,
    }


def register(sub: Subparsers) -> None:
    p = sub.add_parser(
        "montecarlo",
        help="run a Monte Carlo campaign (seeded simulate-and-estimate runs)",
        description="Run a Monte Carlo campaign from a specification (TOML): per run, draw "
        "the stated scenario values, simulate, run every estimator; write runs.csv, "
        "summary.json and report.html. Runs are committed one by one: --resume finishes a "
        "campaign that was stopped.",
    )
    p.add_argument("spec", type=Path, help="campaign specification (TOML)")
    p.add_argument("-o", "--output", type=Path, required=True, help="campaign folder")
    p.add_argument("--runs", type=int, metavar="N", help="runs per sweep point (default: spec)")
    p.add_argument("--seed", type=int, metavar="S", help="campaign seed (default: spec)")
    add_cluster_options(p)
    p.add_argument("--json", action="store_true", help="print summary.json on stdout")
    add_progress_option(p)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from flexobs.experiments import api

    show = sys.stderr.isatty() if args.progress is None else args.progress
    runs = api.montecarlo(
        args.spec,
        args.output,
        runs=args.runs,
        seed=args.seed,
        progress=show,
        **engine_options_from_args(args),
    )
    summary = runs.attrs["summary"]
    if args.json:
        sys.stdout.write(json.dumps(finite(summary), indent=1, allow_nan=False) + "\n")
    else:
        gates = ", ".join(
            f"{e['estimator']}{'' if not e['sweep'] else ' p' + str(e['point'])}: "
            f"NEES {'passed' if e['consistent'] else 'not passed'}"
            for e in summary["estimators"]
        )
        print(
            f"{args.output}: {summary['runs']} runs, {summary['completed']} completed, "
            f"{summary['failed']} failed; {gates}"
        )
    return 0 if summary["failed"] == 0 else 1
