"""``flexobs import``: turn a recorded IMU log (and a GNSS log) into a data set.

The work is done by ``flexobs.import_log`` of the Python API; this module is the
command line around it (``docs/import.md``). Warnings go to stderr, one line each,
and the one-line summary to stdout.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from flexobs.experiments import api
from flexobs.experiments.commands import PROG, Subparsers, UsageError

# the options that only mean something with a GNSS log (argparse dest: option)
_GNSS_ONLY = {
    "gnss_frame": "--gnss-frame",
    "gnss_sigma_m": "--gnss-sigma-m",
    "gnss_vel_sigma": "--gnss-vel-sigma",
    "lever_arm": "--lever-arm",
}


def _number(low: float, high: float = math.inf, unit: str = "") -> Callable[[str], float]:
    """An argparse type: a finite float in ``(low, high]``."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if not (math.isfinite(value) and low < value <= high):
            limit = f"(0, {high:g}]" if math.isfinite(high) else "> 0"
            raise argparse.ArgumentTypeError(
                f"{text} out of range: expected {limit}{' ' + unit if unit else ''}"
            )
        return value

    return parse


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"not finite: {text!r}")
    return value


_INITIAL_OPTIONS: tuple[tuple[str, tuple[str, str, str], str], ...] = (
    (
        "--initial-attitude-deg",
        ("ROLL", "PITCH", "YAW"),
        "z-y-x Euler angles of the body in the navigation frame (north-east-down), deg",
    ),
    (
        "--initial-velocity",
        ("VN", "VE", "VD"),
        "north-east-down velocity, m/s (default: 0 0 0; needs --initial-attitude-deg)",
    ),
    (
        "--initial-position",
        ("P1", "P2", "P3"),
        "IMU position: lat deg, lon deg, height m (WGS-84) or north, east, down m (flat "
        "frame) (default: the first GNSS fix, else the origin of a flat frame)",
    ),
    (
        "--initial-attitude-sigma-deg",
        ("N", "E", "D"),
        "1-sigma of the attitude about north, east, down, deg (default: the estimator's)",
    ),
    (
        "--initial-velocity-sigma",
        ("VN", "VE", "VD"),
        "1-sigma of the velocity, m/s (default: the estimator's)",
    ),
    (
        "--initial-position-sigma",
        ("N", "E", "D"),
        "1-sigma of the position, m (default: the first fix's, else the estimator's)",
    ),
)


def initial_state_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The stated initial state of parsed ``flexobs import`` arguments (what was given)."""
    values = {
        "attitude_deg": args.initial_attitude_deg,
        "velocity": args.initial_velocity,
        "position": args.initial_position,
        "attitude_sigma_deg": args.initial_attitude_sigma_deg,
        "velocity_sigma": args.initial_velocity_sigma,
        "position_sigma": args.initial_position_sigma,
    }
    return {k: tuple(v) for k, v in values.items() if v is not None}


def register(sub: Subparsers) -> None:
    """Add the ``import`` subcommand to the subparsers ``sub``."""
    known = api.import_options()
    p = sub.add_parser(
        "import",
        help="import a recorded IMU log (and GNSS log) from CSV into a data set",
        description=(
            "Read an IMU log (CSV with a header: t and wx,wy,wz,ax,ay,az rates or "
            "dthx,dthy,dthz,dvx,dvy,dvz increments) and optionally a GNSS log (t and "
            "lat,lon,alt or px,py,pz; optional vx,vy,vz and sigma columns), check them, "
            "and write a flexobs data set (HDF5), atomically. See docs/import.md."
        ),
    )
    p.add_argument("imu", type=Path, metavar="IMU.csv", help="the IMU log")
    p.add_argument("--gnss", type=Path, metavar="GNSS.csv", help="the GNSS log")
    p.add_argument(
        "-o", "--output", type=Path, required=True, metavar="FILE.h5", help="data set to write"
    )
    imu = p.add_argument_group("IMU log")
    imu.add_argument(
        "--gyro-unit",
        choices=known["gyro_unit"]["choices"],
        help="unit of the gyro columns: rad/s or deg/s for rates, rad or deg for increments "
        "(default: rad/s or rad)",
    )
    imu.add_argument(
        "--accel-unit",
        choices=known["accel_unit"]["choices"],
        help="unit of the accelerometer columns: m/s2 or g for specific force, m/s or g "
        "(meaning g*s) for increments (default: m/s2 or m/s)",
    )
    imu.add_argument(
        "--body-frame",
        choices=("frd", "flu"),
        default="frd",
        help="axes of the IMU columns: forward-right-down, or forward-left-up (y and z "
        "change sign) (default: %(default)s)",
    )
    imu.add_argument(
        "--rate-hz",
        type=_number(0.0, unit="Hz"),
        metavar="HZ",
        help="nominal IMU rate (default: from the regular time step of the log)",
    )
    imu.add_argument(
        "--increments-after-gap",
        choices=("cover", "step"),
        default="cover",
        help="what an increment row after a gap holds: the increment over the whole gap "
        "(cover: spread evenly over it) or over one step (step: the gap's rows were lost; "
        "estimators bridge the gap) (default: %(default)s)",
    )
    imu.add_argument(
        "--ignore-column",
        action="append",
        default=[],
        metavar="NAME",
        help="skip this column of either log (repeatable; otherwise unknown columns are errors)",
    )
    gnss = p.add_argument_group("GNSS log")
    gnss.add_argument(
        "--gnss-frame",
        choices=("ned", "enu"),
        help="frame of local px,py,pz positions and vx,vy,vz velocities (default: ned)",
    )
    gnss.add_argument(
        "--gnss-sigma-m",
        type=_number(0.0, unit="m"),
        metavar="M",
        help="1-sigma of the positions without sigma_n,sigma_e,sigma_d columns (default: 2.0)",
    )
    gnss.add_argument(
        "--gnss-vel-sigma",
        type=_number(0.0, unit="m/s"),
        metavar="M_PER_S",
        help="1-sigma of the velocities without sigma_vn,sigma_ve,sigma_vd columns (default: 0.1)",
    )
    gnss.add_argument(
        "--lever-arm",
        type=_finite,
        nargs=3,
        metavar=("X", "Y", "Z"),
        help="antenna position from the IMU, m, body forward-right-down (default: 0 0 0)",
    )
    frame = p.add_argument_group("frame")
    frame.add_argument(
        "--gravity",
        type=_number(0.0, 100.0, "m/s^2"),
        metavar="G",
        help="gravity of a flat-frame data set, m/s^2: needed for local GNSS positions; "
        "without it the data set is WGS-84",
    )
    model = p.add_argument_group(
        "sensor model", "stored in the data set as the estimators' starting model (1-sigma)"
    )
    model.add_argument(
        "--imu-grade",
        choices=known["imu_grade"]["choices"],
        default=known["imu_grade"]["default"],
        help="preset grade (default: %(default)s)",
    )
    for option, field, metavar, what in (
        ("--gyro-arw", "gyro_arw_deg_per_sqrt_hr", "DEG_PER_SQRT_HR", "gyro angle random walk"),
        ("--gyro-bias", "gyro_bias_deg_per_hr", "DEG_PER_HR", "gyro turn-on bias"),
        ("--accel-vrw", "accel_vrw_micro_g_per_sqrt_hz", "UG_PER_SQRT_HZ", "accel. random walk"),
        ("--accel-bias", "accel_bias_micro_g", "UG", "accelerometer turn-on bias"),
    ):
        high, unit = known[field]["max"], known[field]["unit"]
        model.add_argument(
            option,
            dest=field,
            type=_number(0.0, high, unit),
            metavar=metavar,
            help=f"{what}, {unit}, replacing the preset's",
        )
    initial = p.add_argument_group(
        "initial state",
        "the state of the vehicle at the start of the log, stored in the data set; the "
        "estimators start from it instead of aligning (docs/import.md)",
    )
    for name, names, text in _INITIAL_OPTIONS:
        initial.add_argument(name, type=_finite, nargs=3, metavar=names, help=text)
    p.set_defaults(func=run)


def options_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The options of ``flexobs.import_log`` from parsed ``flexobs import`` arguments (those
    given; the others keep their defaults)."""
    if args.gnss is None:
        given = [opt for dest, opt in _GNSS_ONLY.items() if getattr(args, dest) is not None]
        if given:
            raise UsageError(f"{', '.join(given)} need{'s' if len(given) == 1 else ''} --gnss")
    values = {
        "gyro_unit": args.gyro_unit,
        "accel_unit": args.accel_unit,
        "body_frame": args.body_frame,
        "rate_hz": args.rate_hz,
        "gnss_frame": args.gnss_frame,
        "gnss_sigma_m": args.gnss_sigma_m,
        "gnss_vel_sigma": args.gnss_vel_sigma,
        "lever_arm_b": None if args.lever_arm is None else tuple(args.lever_arm),
        "gravity": args.gravity,
        "imu_grade": args.imu_grade,
        "gyro_arw_deg_per_sqrt_hr": args.gyro_arw_deg_per_sqrt_hr,
        "gyro_bias_deg_per_hr": args.gyro_bias_deg_per_hr,
        "accel_vrw_micro_g_per_sqrt_hz": args.accel_vrw_micro_g_per_sqrt_hz,
        "accel_bias_micro_g": args.accel_bias_micro_g,
        "ignore_columns": tuple(args.ignore_column),
        "increments_after_gap": args.increments_after_gap,
    }
    return {k: v for k, v in values.items() if v is not None}


def run(args: argparse.Namespace) -> int:
    """Run ``flexobs import``; returns the exit status (0)."""
    options = options_from_args(args)
    initial = initial_state_from_args(args)
    output: Path = args.output
    for source in (args.imu, args.gnss):
        if source is not None and output.resolve() == source.resolve():
            raise UsageError(f"-o {output}: that is an input file")
    data = api.import_log(args.imu, output, gnss=args.gnss, initial=initial, **options)
    for line in data.warnings:
        print(f"{PROG}: warning: {line}", file=sys.stderr)
    print(data.import_summary)
    return 0
