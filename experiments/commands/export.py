"""``flexobs export``: a result's navigation solution as CSV."""

from __future__ import annotations

import argparse
import csv
import io
from pathlib import Path

import numpy as np

from flexobs.atomic import write_text_atomic
from flexobs.estimators.state import NAV_ERROR, NAV_ERROR_SIZE
from flexobs.experiments.commands import Subparsers, UsageError
from flexobs.experiments.results import read_result
from flexobs.models import units
from flexobs.models.rotations import dcm_to_euler, quat_to_dcm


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
    r = read_result(args.result)
    if args.smoothed:
        if r.smoothed is None:
            why = "run estimate --smooth"
            if r.attrs.get("status") == "failed":  # a run stopped at its first epoch
                why += f"; this run failed: {r.attrs.get('reason', '')}"
            raise UsageError(f"{args.result}: has no smoothed solution ({why})")
        src = r.smoothed
    else:
        src = r.nav
    t, pos, vel, q = src["t"], src["position"], src["velocity_n"], src["q_nb"]
    sig = src["sigma"][:, :NAV_ERROR_SIZE]
    rpy = dcm_to_euler(quat_to_dcm(q)) / units.DEG
    if r.frame == "flat":
        pos_names, pos_cols = ["north_m", "east_m", "down_m"], pos
    else:
        pos_names = ["latitude_deg", "longitude_deg", "altitude_m"]
        pos_cols = np.column_stack([pos[:, 0] / units.DEG, pos[:, 1] / units.DEG, pos[:, 2]])
    header = [
        "t_s",
        *pos_names,
        *("vn_m_per_s", "ve_m_per_s", "vd_m_per_s"),
        *("roll_deg", "pitch_deg", "yaw_deg"),
        *("sigma_attitude_n_deg", "sigma_attitude_e_deg", "sigma_attitude_d_deg"),
        *("sigma_vn_m_per_s", "sigma_ve_m_per_s", "sigma_vd_m_per_s"),
        *("sigma_north_m", "sigma_east_m", "sigma_down_m"),
    ]
    table = np.column_stack(
        [
            t,
            pos_cols,
            vel,
            rpy,
            sig[:, NAV_ERROR["attitude"]] / units.DEG,
            sig[:, NAV_ERROR["velocity"]],
            sig[:, NAV_ERROR["position"]],
        ]
    )
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    fmt = ["%.6f"] + (["%.10f", "%.10f", "%.4f"] if r.frame != "flat" else ["%.4f"] * 3)
    fmt += ["%.5f"] * 3 + ["%.6f"] * 3 + ["%.3e"] * NAV_ERROR_SIZE
    for row in table:
        w.writerow([f % v for f, v in zip(fmt, row, strict=True)])
    write_text_atomic(args.csv, buf.getvalue())
    print(f"{args.csv}: {t.size} rows")
    return 0
