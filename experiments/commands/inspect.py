"""``flexobs info`` and ``flexobs plot``: look at a data-set file.

``info`` prints what a file holds (metadata, IMU span and rate, gaps, streams,
truth, true flexure, flight phases), as text or as one JSON object
(``Dataset.summary()`` of the Python API). ``plot`` writes the quick-look figure of
a data set or the figure of an estimation result (their ``plot()``). A file the
reader refuses gives its one-line error.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Final

from flexobs.experiments import api
from flexobs.experiments.commands import Subparsers, UsageError

__all__ = ["register", "run_info", "run_plot"]

_DPI_RANGE: Final = (20.0, 600.0)


def run_info(args: argparse.Namespace) -> int:
    """``flexobs info FILE [--json]``."""
    data = api.Dataset(args.file)
    if args.json:
        json.dump(data.summary(), sys.stdout, indent=2, allow_nan=False)
        sys.stdout.write("\n")
    else:
        print(data.describe())
    return 0


def _check_output(out: Path) -> None:
    if out.is_dir():
        raise UsageError(f"{out}: is a folder; give a PNG file name")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise UsageError(f"{out}: {parent} is not a folder")
            break


def run_plot(args: argparse.Namespace) -> int:
    """``flexobs plot FILE -o PNG [--dpi DPI]``."""
    lo, hi = _DPI_RANGE
    if not lo <= args.dpi <= hi:
        raise UsageError(f"--dpi: {args.dpi:g} outside [{lo:g}, {hi:g}]")
    out = Path(args.output)
    _check_output(out)
    item = api.load(args.file)
    what = "result figure" if isinstance(item, api.Result) else "quick-look"
    try:
        item.plot(out, dpi=args.dpi)
    except OSError as exc:
        raise UsageError(f"{out}: cannot write ({exc.strerror or exc})") from None
    print(f"{what} written to {out}")
    return 0


def register(sub: Subparsers) -> None:
    """Add the ``info`` and ``plot`` subcommands to the subparsers ``sub``."""
    p = sub.add_parser(
        "info",
        help="summarize a data-set file",
        description="Print what a flexobs data-set file holds: metadata, IMU span, rate and "
        "gaps, aiding streams, truth, true flexure coefficients and flight phases.",
    )
    p.add_argument("file", type=Path, metavar="FILE", help="flexobs HDF5 data set")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(func=run_info)

    p = sub.add_parser(
        "plot",
        help="write a quick-look figure of a data set or an estimation result",
        description="For a data set: the ground track and altitude, the vibration PSD of each "
        "flight phase and the per-second rectified products f_i w_i (the flexure "
        "regressors). For a result of `flexobs estimate`: the navigation errors against "
        "truth with 3-sigma bounds and the convergence of each beta with its sigma.",
    )
    p.add_argument(
        "file", type=Path, metavar="FILE", help="flexobs HDF5 data set or estimation result"
    )
    p.add_argument(
        "-o", "--output", type=Path, required=True, metavar="PNG", help="PNG file to write"
    )
    p.add_argument(
        "--dpi",
        type=float,
        default=100.0,
        help=f"resolution, {_DPI_RANGE[0]:g} to {_DPI_RANGE[1]:g} (default: %(default)s)",
    )
    p.set_defaults(func=run_plot)
