"""``flexobs design``: which flight profiles make the flexure coefficients observable."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from flexobs.experiments.commands import Subparsers, UsageError, add_set_option
from flexobs.experiments.studies.design import AXES


def register(sub: Subparsers) -> None:
    """Add the ``design`` subcommand to the subparsers ``sub``."""
    p = sub.add_parser(
        "design",
        help="sweep flight profiles for what makes the flexure coefficients observable",
        description="Analyse profiles along sweep axes (manoeuvres, vibration switched on "
        "and off, the isolator's mounting angle and modes, the phase between linear and "
        "angular vibration, single-axis dwells, a dominant vibration axis that changes, a "
        "side-mounted isolator, the built-in calibration flights) without a noise "
        "realisation: the filter's covariance recursion on each profile's navigation-rate "
        "regressors. Prints each coefficient's posterior/prior sigma ratio and class per "
        "profile, the eigen-directions, and the findings with their explanation.",
    )
    p.add_argument(
        "--axes",
        nargs="+",
        choices=AXES,
        metavar="AXIS",
        help=f"sweep only these axes (any of {', '.join(AXES)}; default all)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument(
        "-o",
        "--output",
        type=Path,
        metavar="DIR",
        help="write design.csv, design.json and the figure design.png here",
    )
    p.add_argument("--config", metavar="FILE.toml", help="filter configuration (states, priors)")
    add_set_option(p, "configuration")
    p.set_defaults(func=_run)


def _text(frame: Any) -> str:
    coef = frame[frame["kind"] == "coefficient"]
    names = list(dict.fromkeys(coef["name"]))
    lines = []
    current = None
    width = max(len(p) for p in coef["profile"]) if len(coef) else 10
    head = f"{'profile':{width}s}  " + " ".join(f"{n[5:]:>5s}" for n in names) + "  observable"
    for profile, rows in coef.groupby("profile", sort=False):
        axis = rows["axis"].iloc[0]
        if axis != current:
            lines += ["", f"## {axis}", head]
            current = axis
        r = rows.set_index("name")["ratio"]
        n_obs = int((rows["class"] == "observable").sum())
        lines.append(
            f"{profile:{width}s}  " + " ".join(f"{r[n]:5.2f}" for n in names) + f"  {n_obs}/6"
        )
    lines += ["", "## findings"]
    lines += [f"- {f}" for f in frame.attrs.get("findings", [])]
    return "\n".join(lines).lstrip("\n")


def _run(args: argparse.Namespace) -> int:
    from flexobs.atomic import write_text_atomic
    from flexobs.experiments import api
    from flexobs.tomlconfig import parse_override

    overrides = dict(parse_override(item) for item in args.set)
    if args.output is not None and args.output.exists() and not args.output.is_dir():
        raise UsageError(f"{args.output}: is a file; give a folder for -o")
    frame = api.design(
        args.axes,
        config=args.config,
        overrides=overrides,
        progress=not args.json,
    )
    report = {
        "profiles": [
            {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()}
            for row in frame.to_dict(orient="records")
        ],
        "findings": frame.attrs["findings"],
        "best_realistic": frame.attrs["best_realistic"],
        "best": frame.attrs["best"],
    }
    if args.output is not None:
        args.output.mkdir(parents=True, exist_ok=True)
        write_text_atomic(args.output / "design.csv", frame.to_csv(index=False))
        write_text_atomic(args.output / "design.json", json.dumps(report, indent=2))
        from flexobs.experiments.reports.design import write_figure

        write_figure(frame, args.output)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(_text(frame))
    return 0
