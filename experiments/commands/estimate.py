"""``flexobs estimate``: a navigation filter on a data set, into one result file."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from flexobs.experiments import api
from flexobs.experiments.commands import (
    PROG,
    Subparsers,
    UsageError,
    add_progress_option,
    add_set_option,
    finite,
)
from flexobs.tomlconfig import parse_override


def register(sub: Subparsers) -> None:
    """Add the ``estimate`` subcommand to the subparsers ``sub``."""
    p = sub.add_parser(
        "estimate",
        help="run the ESKF (optional RTS smoothing) or the GTSAM smoother on a data set",
        description="Estimate the navigation solution and the sensor errors, flexure "
        "coefficients included, from a flexobs data set (simulated or imported), and write "
        "one HDF5 result file.",
    )
    p.add_argument("data", type=Path, help="flexobs HDF5 data set")
    p.add_argument(
        "--method",
        choices=("eskf", "gtsam"),
        default="eskf",
        help="estimator: the error-state Kalman filter or the GTSAM factor-graph smoother",
    )
    p.add_argument("--smooth", action="store_true", help="also run the RTS smoother (eskf)")
    p.add_argument(
        "--mode",
        choices=("batch", "incremental", "fixed-lag"),
        help="GTSAM smoother mode (default: smoother.mode of the configuration, batch)",
    )
    p.add_argument(
        "--lag-s", type=float, metavar="S", help="lag of the fixed-lag smoother, s (smoother.lag_s)"
    )
    p.add_argument("--config", metavar="FILE.toml", help="filter configuration")
    add_set_option(p, "configuration")
    p.add_argument("-o", "--output", type=Path, required=True, help="result file to write")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    add_progress_option(p)
    p.set_defaults(func=_run_estimate)


def _run_estimate(args: argparse.Namespace) -> int:
    overrides = dict(parse_override(item) for item in args.set)
    if args.method != "gtsam" and (args.mode is not None or args.lag_s is not None):
        raise UsageError("--mode and --lag-s apply to --method gtsam")
    if args.method == "gtsam" and args.smooth:
        raise UsageError("--smooth applies to --method eskf; the gtsam smoother smooths")
    if args.mode is not None:
        overrides["smoother.mode"] = args.mode
    if args.lag_s is not None:
        overrides["smoother.lag_s"] = args.lag_s
    config = api.configuration(args.config, overrides)
    if args.output.is_dir():
        raise UsageError(f"{args.output}: is a folder; give a result file name")
    show = sys.stderr.isatty() if args.progress is None else args.progress
    start = time.perf_counter()
    result = api.estimate(args.data, args.method, smooth=args.smooth, config=config, progress=show)
    result.save(args.output)
    elapsed = time.perf_counter() - start
    for note in result.notes:
        print(f"{PROG}: note: {args.data}: {note}", file=sys.stderr)
    if args.json:
        json.dump(finite(result.summary), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(_one_line(args, result.summary, elapsed))
    return 0 if result.ok else 1


def _one_line(args: argparse.Namespace, s: dict[str, Any], elapsed: float) -> str:
    if s["method"] == "gtsam":
        label = f"gtsam {s['counts'].get('mode', 'batch')}"
    else:
        label = f"eskf{' + RTS' if s['smoothed'] else ''}"
    parts = [f"{args.output}: {label}", s["status"]]
    if s["reason"]:
        parts.append(s["reason"])
    m = s["metrics"].get("smoothed" if s["smoothed"] else "filter", {})
    if m:
        parts.append(
            f"rms position {m['rms_position_error_m']:.2f} m, tilt "
            f"{m['rms_tilt_error_arcsec']:.1f} arcsec, heading {m['rms_heading_error_arcsec']:.1f}"
            " arcsec"
        )
    rejected = sum(s["counts"]["rejected"].values())
    if rejected:
        parts.append(f"{rejected} measurements rejected by the gate")
    log = s["counts"].get("reanchor_log") or []
    if log:
        first = log[0]
        parts.append(
            f"{len(log)} re-anchor{'s' if len(log) > 1 else ''} to the aiding (first at "
            f"t = {first['t']:.1f} s to {first['stream']}, NIS {first['nis']:.3g})"
        )
    parts.append(f"{elapsed:.1f} s")
    return ", ".join(parts)
