"""``flexobs simulate``: a scenario into an HDF5 data set."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.errors import DataError
from flexobs.experiments.commands import (
    Subparsers,
    UsageError,
    add_progress_option,
    add_set_option,
)


def register(sub: Subparsers) -> None:
    """Add the ``simulate`` subcommand to the subparsers ``sub``."""
    s = sub.add_parser(
        "simulate",
        help="simulate a scenario into an HDF5 data set",
        description="Simulate a scenario (a built-in name or a TOML file) into one HDF5 data "
        "set: IMU increments with sensor errors and flexure, aiding, truth.",
    )
    s.add_argument("scenario", help="built-in scenario name or TOML file")
    s.add_argument("-o", "--output", type=Path, required=True, help="HDF5 file to write")
    s.add_argument("--seed", type=int, help="root seed (default: the scenario's)")
    s.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="simulate only the first S seconds of the mission",
    )
    add_set_option(s, "scenario")
    add_progress_option(s)
    s.set_defaults(func=_run_simulate)


def _run_simulate(args: argparse.Namespace) -> int:
    if args.seed is not None and args.seed < 0:
        raise UsageError("--seed must not be negative")
    overrides = dict(sc.parse_override(item) for item in args.set)
    scn, text = sc.load(args.scenario, overrides)
    try:
        sim = sm.prepare(scn, text, seed=args.seed, duration=args.duration)
    except ValueError as exc:
        raise DataError(str(exc), field="--duration") from None
    show = sys.stderr.isatty() if args.progress is None else args.progress
    start = time.perf_counter()
    if show:
        from tqdm import tqdm

        with tqdm(
            total=sim.samples, unit="sample", unit_scale=True, file=sys.stderr, desc=scn.name
        ) as bar:
            info = sm.run(sim, args.output, progress=bar.update)
    else:
        info = sm.run(sim, args.output)
    elapsed = time.perf_counter() - start
    print(
        f"{args.output}: {scn.name}, {sim.duration:.1f} s at {info.imu_rate_hz:g} Hz "
        f"({sim.samples} samples), seed {sim.seed}, frame {info.frame}, "
        f"written in {elapsed:.1f} s"
    )
    return 0
