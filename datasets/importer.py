r"""Import recorded IMU and GNSS logs (CSV) into a flexobs data set.

``flexobs import IMU.csv [--gnss GNSS.csv] -o FILE.h5`` (``experiments/commands/import_.py``)
calls :func:`import_logs`; ``docs/import.md`` is the user's description of the
columns, units and options, and of every check.

The IMU log is read in blocks of whole lines (:data:`BLOCK_BYTES`), each parsed by
numpy, converted and appended to a :class:`~flexobs.datasets.h5io.DatasetWriter`,
so memory stays bounded whatever the length of the log. Every problem found in the
data raises a one-line :class:`~flexobs.errors.DataError` that names the
file, the column and the physical line (1-based, the header is line 1 of a file
without comment lines), inside the writer's ``with`` block, so nothing is left at
the target. Suspicious but legal data (units that look wrong, gaps) give warnings,
returned in :class:`ImportSummary`.

The nominal rate comes from the steps of the first :data:`_PROBE_ROWS` rows (their
median, then the mean of the steps near it), so a gap, even one after the first
sample, cannot set it. IMU sample ``k`` covers ``(t[k-1], t[k]]``
(``docs/data-format.md``). Rates and specific forces are converted to increments
over that interval, ``dtheta[k] = w[k] (t[k] - t[k-1])`` and
``dv[k] = f[k] (t[k] - t[k-1])``; the first row, and a row after a gap (a step
longer than ``GAP_STEPS`` nominal steps), cover one measured regular step, and the
rest of a gap stays a gap, which estimators bridge. An increment row after a gap
covers the whole gap and is spread evenly over it, unless the options say the rows
of the gap were lost (``increments_after_gap = "step"``).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO, Final, Literal

import numpy as np
from numpy.typing import NDArray

from flexobs.datasets.data import (
    DatasetInfo,
    FloatArray,
    Frame,
    GnssStream,
    ImuChunk,
    SensorModel,
)
from flexobs.datasets.h5io import GAP_STEPS, DatasetWriter
from flexobs.datasets.initial_state import InitialStateOptions
from flexobs.errors import DataError
from flexobs.models import units
from flexobs.models.earth import OMEGA_IE
from flexobs.models.sensors import LEVER_ARM_FIELDS, ImuErrorSpec

__all__ = [
    "ACCEL_UNITS",
    "BLOCK_BYTES",
    "GNSS_GEODETIC_COLUMNS",
    "GNSS_LOCAL_COLUMNS",
    "GNSS_POSITION_SIGMA_COLUMNS",
    "GNSS_VELOCITY_COLUMNS",
    "GNSS_VELOCITY_SIGMA_COLUMNS",
    "GYRO_UNITS",
    "IMU_INCREMENT_COLUMNS",
    "IMU_RATE_COLUMNS",
    "MODEL_OPTION_LIMITS",
    "GnssLog",
    "ImportOptions",
    "ImportSummary",
    "import_logs",
    "nominal_rate_hz",
    "read_gnss_csv",
    "stated_sensor_model",
]

IntArray = NDArray[np.int64]
ImuForm = Literal["rates", "increments"]

BLOCK_BYTES: Final = 2 << 20
"""Bytes of CSV text parsed at a time (whole lines; about 30 000 IMU rows)."""

IMU_RATE_COLUMNS: Final = ("wx", "wy", "wz", "ax", "ay", "az")
"""Rate form: angular rate (rad/s or deg/s) and specific force (m/s^2 or g), body axes."""

IMU_INCREMENT_COLUMNS: Final = ("dthx", "dthy", "dthz", "dvx", "dvy", "dvz")
"""Increment form: angle (rad or deg) and velocity (m/s or g s) increments, body axes."""

GNSS_GEODETIC_COLUMNS: Final = ("lat", "lon", "alt")
"""Geodetic antenna position: latitude and longitude in deg, ellipsoidal height in m."""

GNSS_LOCAL_COLUMNS: Final = ("px", "py", "pz")
"""Local antenna position in m, in the frame of ``--gnss-frame`` (ned or enu)."""

GNSS_VELOCITY_COLUMNS: Final = ("vx", "vy", "vz")
"""Antenna velocity in m/s: ned for geodetic positions, else the ``--gnss-frame``."""

GNSS_POSITION_SIGMA_COLUMNS: Final = ("sigma_n", "sigma_e", "sigma_d")
"""1-sigma of the position in m, north-east-down whatever the position columns."""

GNSS_VELOCITY_SIGMA_COLUMNS: Final = ("sigma_vn", "sigma_ve", "sigma_vd")
"""1-sigma of the velocity in m/s, north-east-down."""

GYRO_UNITS: Final[dict[ImuForm, dict[str, float]]] = {
    "rates": {"rad/s": 1.0, "deg/s": units.DEG_PER_S},
    "increments": {"rad": 1.0, "deg": units.DEG},
}
"""Accepted ``--gyro-unit`` values of each IMU form and their size in SI."""

ACCEL_UNITS: Final[dict[ImuForm, dict[str, float]]] = {
    "rates": {"m/s2": 1.0, "g": units.G0},
    "increments": {"m/s": 1.0, "g": units.G0},  # g for increments: g s
}
"""Accepted ``--accel-unit`` values of each IMU form and their size in SI."""

_FLU_TO_FRD: Final = np.array([1.0, -1.0, -1.0])
"""Forward-left-up to forward-right-down: y and z change sign."""

_PROBE_SECONDS: Final = 1.0
"""Samples' worth of time at the start of the log that the unit checks read."""

_PROBE_ROWS: Final = 1 << 16
"""Rows at the start of the log whose steps set the rate (all of a shorter log)."""

_SPREAD_ROWS: Final = 1 << 16
"""At most this many samples made at a time when an increment is spread over a gap."""

_SPAN_TOL_STEPS: Final = 1e-3
"""Slack of the GNSS-in-IMU-span check, in nominal steps (as the data-set reader)."""

_MAX_PLAUSIBLE_RATE: Final = 20.0
"""rad/s: rates above this for more than 0.1 s look like deg/s read as rad/s."""

_EARTH_RATE_IN_DEG: Final = OMEGA_IE / units.DEG
"""Earth's rate expressed in deg/s (4.18e-3): what a resting gyro in deg/s reads."""

_SPACE_BYTES: Final = np.array([9, 13, 32], dtype=np.uint8)  # tab, CR, space
_COMMA: Final = ord(",")
_HASH: Final = ord("#")
_LOADTXT_ERROR: Final = re.compile(r"string '(.*)' to float64 at row (\d+), column (\d+)")

MODEL_OPTION_LIMITS: Final[dict[str, tuple[float, str]]] = {
    # option field: (upper limit, unit text); lower limit: > 0
    "gyro_arw_deg_per_sqrt_hr": (100.0, "deg/sqrt(hr)"),
    "gyro_bias_deg_per_hr": (36000.0, "deg/hr"),
    "accel_vrw_micro_g_per_sqrt_hz": (1e5, "micro-g/sqrt(Hz)"),
    "accel_bias_micro_g": (1e5, "micro-g"),
}
"""Plausible range of the explicit sensor-model options: 100 times beyond consumer grade."""


# --- options and results ------------------------------------------------------------------------


@dataclass(frozen=True)
class ImportOptions:
    """How to read the logs; each field is the ``flexobs import`` option of the same name.

    Attributes
    ----------
    gyro_unit : str, optional
        ``"rad/s"`` or ``"deg/s"`` for rates, ``"rad"`` or ``"deg"`` for increments
        (:data:`GYRO_UNITS`); None: the SI one of the log's form.
    accel_unit : str, optional
        ``"m/s2"`` or ``"g"`` for specific force, ``"m/s"`` or ``"g"`` (g s) for
        velocity increments (:data:`ACCEL_UNITS`); None: SI.
    body_frame : {"frd", "flu"}
        Axes of the IMU columns; ``"flu"`` (forward-left-up) is turned into
        forward-right-down by changing the sign of y and z.
    rate_hz : float, optional
        Nominal IMU rate; None: from the regular step of the log's first rows
        (:func:`nominal_rate_hz`).
    gnss_frame : {"ned", "enu"}, optional
        Frame of local GNSS positions and velocities; None: ned. Geodetic logs
        (lat, lon, alt) take ned velocities only.
    gnss_sigma_m, gnss_vel_sigma : float
        1-sigma of the positions (m) and velocities (m/s) when the GNSS log has no
        sigma columns.
    lever_arm_b : sequence of 3 float
        Antenna position from the IMU, m, body forward-right-down (whatever
        ``body_frame``).
    gravity : float, optional
        Gravity in m/s^2 of a flat-frame data set (local GNSS positions, or an IMU
        log alone); None: WGS-84.
    imu_grade : str
        Preset of :meth:`~flexobs.models.sensors.ImuErrorSpec.preset`.
    gyro_arw_deg_per_sqrt_hr, gyro_bias_deg_per_hr, accel_vrw_micro_g_per_sqrt_hz, \
accel_bias_micro_g : float, optional
        Replace the preset's gyro angle random walk, gyro turn-on bias, accelerometer
        velocity random walk and accelerometer turn-on bias (1-sigma).
    ignore_columns : sequence of str
        Columns to skip in either log (otherwise an unknown column is an error).
    increments_after_gap : {"cover", "step"}
        What an increment row after a gap holds: the increment over the whole gap
        (``"cover"``: an accumulating counter read late; spread evenly over the gap),
        or over one regular step (``"step"``: the rows of the gap were lost; the gap
        stays for the estimators to bridge). Rates are unaffected.
    """

    gyro_unit: str | None = None
    accel_unit: str | None = None
    body_frame: Literal["frd", "flu"] = "frd"
    rate_hz: float | None = None
    gnss_frame: Literal["ned", "enu"] | None = None
    gnss_sigma_m: float = 2.0
    gnss_vel_sigma: float = 0.1
    lever_arm_b: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gravity: float | None = None
    imu_grade: str = "navigation"
    gyro_arw_deg_per_sqrt_hr: float | None = None
    gyro_bias_deg_per_hr: float | None = None
    accel_vrw_micro_g_per_sqrt_hz: float | None = None
    accel_bias_micro_g: float | None = None
    ignore_columns: tuple[str, ...] = ()
    increments_after_gap: Literal["cover", "step"] = "cover"

    def __post_init__(self) -> None:
        if self.body_frame not in ("frd", "flu"):
            raise ValueError(f"body_frame must be 'frd' or 'flu', got {self.body_frame!r}")
        if self.gnss_frame not in (None, "ned", "enu"):
            raise ValueError(f"gnss_frame must be 'ned' or 'enu', got {self.gnss_frame!r}")
        if self.increments_after_gap not in ("cover", "step"):
            raise ValueError(
                f"increments_after_gap must be 'cover' or 'step', got {self.increments_after_gap!r}"
            )
        for name in ("rate_hz", "gnss_sigma_m", "gnss_vel_sigma", "gravity"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        lever = tuple(float(x) for x in self.lever_arm_b)
        if len(lever) != 3 or not all(map(math.isfinite, lever)):
            raise ValueError(f"lever_arm_b must be 3 finite numbers, got {self.lever_arm_b!r}")
        object.__setattr__(self, "lever_arm_b", lever)
        object.__setattr__(
            self, "ignore_columns", tuple(c.strip().lower() for c in self.ignore_columns)
        )
        if self.imu_grade not in ImuErrorSpec.PRESETS:
            raise ValueError(
                f"imu_grade must be one of {', '.join(ImuErrorSpec.PRESETS)}, "
                f"got {self.imu_grade!r}"
            )
        for name, (high, unit) in MODEL_OPTION_LIMITS.items():
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and 0.0 < value <= high):
                raise ValueError(f"{name} must lie in (0, {high:g}] {unit}, got {value!r}")


@dataclass(frozen=True)
class ImportSummary:
    """What :func:`import_logs` wrote.

    Attributes
    ----------
    output : Path
    samples : int
        IMU samples written (an increment spread over a gap counts as the samples
        it was spread over).
    t_first, t_last : float
        First and last IMU time, s.
    rate_hz : float
        Nominal IMU rate stored in the data set.
    form : {"rates", "increments"}
        How the IMU log gave its data.
    frame : {"wgs84", "flat"}
    gravity : float
        Gravity of a flat data set, m/s^2 (0.0 for wgs84).
    gnss_fixes : int
        GNSS rows written (0 without a GNSS log).
    gnss_velocity : bool
        Whether the GNSS stream has velocities.
    gaps : int
        IMU steps longer than ``GAP_STEPS`` nominal steps.
    largest_gap : float
        Longest of them, s (0.0 without gaps).
    warnings : tuple of str
        One line each: suspicious units, gaps, rate; meant for stderr.
    """

    output: Path
    samples: int
    t_first: float
    t_last: float
    rate_hz: float
    form: ImuForm
    frame: Frame
    gravity: float
    gnss_fixes: int
    gnss_velocity: bool
    gaps: int
    largest_gap: float
    warnings: tuple[str, ...]

    @property
    def duration(self) -> float:
        """IMU span in s, from the start of the first interval to the last time."""
        return self.t_last - self.t_first + 1.0 / self.rate_hz

    def line(self) -> str:
        """A one-line summary for the command line."""
        gnss = "no GNSS"
        if self.gnss_fixes:
            gnss = f"GNSS {self.gnss_fixes} fixes" + (
                " with velocity" if self.gnss_velocity else ""
            )
        frame = (
            f"frame flat (gravity {_fmt(self.gravity)} m/s^2)"
            if self.frame == "flat"
            else "frame wgs84"
        )
        return (
            f"{self.output}: {self.samples} IMU samples ({self.form}), "
            f"{_fmt(self.duration)} s at {_fmt(self.rate_hz)} Hz, {gnss}, {frame}"
        )


# --- CSV reading --------------------------------------------------------------------------------


def _fmt(x: float) -> str:
    """A number for a message: 6 significant digits, Python's float spelling."""
    return repr(float(f"{float(x):.6g}"))


def _columns_text(names: Sequence[str]) -> str:
    return ("columns " if len(names) > 1 else "column ") + ", ".join(names)


@dataclass(frozen=True)
class _Block:
    """Parsed rows of a CSV log: values (m, ncols) and their physical line numbers (m,)."""

    values: FloatArray
    lines: IntArray

    def __len__(self) -> int:
        return int(self.lines.shape[0])


class _CsvLog:
    """A CSV log: the header (column names, lower case) then numeric rows, read in blocks.

    Blank lines and lines starting with ``#`` are skipped; line numbers count them.
    """

    def __init__(self, path: str | os.PathLike[str], block_bytes: int = BLOCK_BYTES) -> None:
        self.path = Path(path)
        self.name = os.fspath(path)
        self.block_bytes = int(block_bytes)
        if not self.path.exists():
            raise DataError("no such file", file=self.name)
        if not self.path.is_file():
            raise DataError("not a file", file=self.name)
        self._fh: BinaryIO = open(self.path, "rb")  # closed by close()
        try:
            self.columns, self.header_line = self._read_header()
        except BaseException:
            self._fh.close()
            raise
        self._next_line = self.header_line + 1

    def __enter__(self) -> _CsvLog:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        self._fh.close()

    def error(
        self, problem: str, columns: Sequence[str] | str | None = None, line: int | None = None
    ) -> DataError:
        if isinstance(columns, str):
            columns = [columns]
        return DataError(
            problem,
            file=self.name,
            field=None if not columns else _columns_text(columns),
            row=None if line is None else f"line {line}",
        )

    def _decode(self, data: bytes, first_line: int) -> str:
        try:
            return data.decode("utf-8")
        except UnicodeDecodeError as exc:
            line = first_line + data.count(b"\n", 0, exc.start)
            raise self.error("not UTF-8 text", line=line) from None

    def _read_header(self) -> tuple[tuple[str, ...], int]:
        line_no = 0
        for raw in self._fh:  # the few lines up to the header
            line_no += 1
            text = self._decode(raw, line_no).lstrip("\ufeff").strip()
            if not text or text.startswith("#"):
                continue
            names = tuple(c.strip().strip("\"'").strip().lower() for c in text.split(","))
            for i, c in enumerate(names):
                if not c:
                    raise self.error(
                        f"empty column name (cell {i + 1} of the header)", line=line_no
                    )
            seen: set[str] = set()
            for c in names:
                if c in seen:
                    raise self.error("named twice in the header", c, line_no)
                seen.add(c)
            return names, line_no
        raise self.error("empty file (no header line)")

    def blocks(self) -> Iterator[_Block]:
        """Yield the data rows in blocks of whole lines, checked: cell count, numbers, finite."""
        while True:
            data = self._fh.read(self.block_bytes)
            if not data:
                return
            if not data.endswith(b"\n"):
                data += self._fh.readline()
            first = self._next_line
            self._next_line += data.count(b"\n")
            block = self._parse(data, first)
            if len(block):
                yield block

    def read_all(self) -> _Block:
        """Every data row at once (for the small GNSS log)."""
        parts = list(self.blocks())
        if not parts:
            return _Block(np.empty((0, len(self.columns))), np.empty(0, dtype=np.int64))
        return _Block(
            np.concatenate([b.values for b in parts]), np.concatenate([b.lines for b in parts])
        )

    def _parse(self, data: bytes, first_line: int) -> _Block:
        ncols = len(self.columns)
        buf = np.frombuffer(data, dtype=np.uint8)
        newlines = np.flatnonzero(buf == 10)
        ends = newlines if data.endswith(b"\n") else np.append(newlines, buf.shape[0])
        starts = np.concatenate(([0], ends[:-1] + 1))
        lines = first_line + np.arange(ends.shape[0], dtype=np.int64)
        # per-line counts from running sums: visible characters and commas
        visible = np.concatenate(([0], np.cumsum(~np.isin(buf, _SPACE_BYTES), dtype=np.int64)))
        commas = np.concatenate(([0], np.cumsum(buf == _COMMA, dtype=np.int64)))
        nonblank = visible[ends] - visible[starts] > 0
        first_byte = buf[np.minimum(starts, max(buf.shape[0] - 1, 0))]
        keep = nonblank & ~((first_byte == _HASH) & (ends > starts))
        cells = commas[ends] - commas[starts] + 1
        wrong = keep & (cells != ncols)
        if wrong.any():
            k = int(np.argmax(wrong))
            raise self.error(
                f"{cells[k]} cells, expected {ncols} (as the header)", line=int(lines[k])
            )
        text = self._decode(data, first_line).split("\n")
        if data.endswith(b"\n"):
            text.pop()
        rows = list(itertools.compress(text, keep.tolist()))
        row_lines = lines[keep]
        if not rows:
            return _Block(np.empty((0, ncols)), row_lines)
        try:
            values = np.loadtxt(rows, delimiter=",", comments=None, dtype=np.float64, ndmin=2)
        except ValueError as exc:
            m = _LOADTXT_ERROR.search(str(exc))
            if m is None:
                raise self.error(
                    f"unreadable ({exc})", line=int(row_lines[0])
                ) from None  # pragma: no cover - numpy always names row and column
            cell, r, c = m.group(1), int(m.group(2)), int(m.group(3))
            problem = "empty cell" if not cell.strip() else f"not a number ({cell.strip()!r})"
            raise self.error(problem, self.columns[c - 1], int(row_lines[r])) from None
        finite = np.isfinite(values)
        if not finite.all():
            bad_r, bad_c = np.unravel_index(int(np.argmin(finite)), finite.shape)
            raise self.error(
                f"not finite ({values[bad_r, bad_c]})",
                self.columns[int(bad_c)],
                int(row_lines[bad_r]),
            )
        return _Block(values, row_lines)

    def check_columns(
        self, required: Sequence[str], optional: Sequence[str], ignore: Sequence[str], expect: str
    ) -> None:
        """Refuse missing ``required`` and unknown columns (neither optional nor ignored)."""
        missing = [c for c in required if c not in self.columns]
        if missing:
            raise self.error(f"missing (expected {expect})", missing, self.header_line)
        known = {*required, *optional, *ignore}
        unknown = [c for c in self.columns if c not in known]
        if unknown:
            raise self.error(
                f"unknown (expected {expect}; skip a column with --ignore-column NAME)",
                unknown,
                self.header_line,
            )

    def index(self, names: Sequence[str]) -> list[int]:
        return [self.columns.index(c) for c in names]


class _TimeChecker:
    """Strictly increasing times across blocks, with the line of the first offence."""

    def __init__(self, log: _CsvLog) -> None:
        self.log = log
        self.t_last: float | None = None
        self.line_last = 0

    def check(self, t: FloatArray, lines: IntArray) -> None:
        if t.shape[0] == 0:
            return
        prev_t = np.concatenate(([-np.inf if self.t_last is None else self.t_last], t[:-1]))
        prev_line = np.concatenate(([self.line_last], lines[:-1]))
        bad = t <= prev_t
        if bad.any():
            k = int(np.argmax(bad))
            where = f"(line {prev_line[k]})"
            problem = (
                f"duplicate time {_fmt(t[k])} s, as the previous row {where}"
                if t[k] == prev_t[k]
                else f"time {_fmt(t[k])} s goes back from {_fmt(prev_t[k])} s "
                f"of the previous row {where}"
            )
            raise self.log.error(problem, "t", int(lines[k]))
        self.t_last = float(t[-1])
        self.line_last = int(lines[-1])


# --- GNSS ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GnssLog:
    """A GNSS log read by :func:`read_gnss_csv`.

    Attributes
    ----------
    stream : GnssStream
        In the data-set conventions: geodetic rad, rad, m or local NED m; NED velocity.
    frame : {"wgs84", "flat"}
        ``"wgs84"`` for lat, lon, alt; ``"flat"`` for local positions.
    lines : ndarray of int64, shape (m,)
        Physical line of each fix in the file.
    file : str
    description : dict
        Columns and options used, for the data set's description of its source.
    """

    stream: GnssStream
    frame: Frame
    lines: IntArray
    file: str
    description: dict[str, Any]


def read_gnss_csv(
    path: str | os.PathLike[str],
    options: ImportOptions = ImportOptions(),  # frozen
    *,
    block_bytes: int = BLOCK_BYTES,
) -> GnssLog:
    """Read and check a GNSS log.

    Columns: ``t`` (s); ``lat, lon, alt`` (deg, deg, m, ellipsoidal height) or
    ``px, py, pz`` (m, ``options.gnss_frame``); optionally ``vx, vy, vz`` (m/s),
    ``sigma_n, sigma_e, sigma_d`` (m) and ``sigma_vn, sigma_ve, sigma_vd`` (m/s).

    Raises
    ------
    DataError
        For the first problem, naming the file, column and line.
    """
    with _CsvLog(path, block_bytes) as log:
        cols = set(log.columns)
        geodetic = [c for c in GNSS_GEODETIC_COLUMNS if c in cols]
        local = [c for c in GNSS_LOCAL_COLUMNS if c in cols]
        if geodetic and local:
            raise log.error(
                "both geodetic (lat, lon, alt) and local (px, py, pz) positions; keep one kind",
                [*geodetic, *local],
                log.header_line,
            )
        position_cols = GNSS_LOCAL_COLUMNS if local else GNSS_GEODETIC_COLUMNS
        has_velocity = any(c in cols for c in GNSS_VELOCITY_COLUMNS)
        has_psigma = any(c in cols for c in GNSS_POSITION_SIGMA_COLUMNS)
        has_vsigma = any(c in cols for c in GNSS_VELOCITY_SIGMA_COLUMNS)
        required = ["t", *position_cols]
        if has_velocity:
            required += GNSS_VELOCITY_COLUMNS
        if has_psigma:
            required += GNSS_POSITION_SIGMA_COLUMNS
        if has_vsigma:
            required += GNSS_VELOCITY_SIGMA_COLUMNS
        log.check_columns(
            required,
            (),
            options.ignore_columns,
            "t with lat, lon, alt or px, py, pz; optional vx, vy, vz, "
            "sigma_n, sigma_e, sigma_d, sigma_vn, sigma_ve, sigma_vd",
        )
        if has_vsigma and not has_velocity:
            raise log.error(
                "velocity sigmas without velocities (vx, vy, vz)",
                GNSS_VELOCITY_SIGMA_COLUMNS,
                log.header_line,
            )
        frame: Frame
        if local:
            frame = "flat"
            if options.gravity is None:
                raise log.error(
                    "local positions make a flat-frame data set: give its gravity with "
                    "--gravity G (m/s^2), or give lat, lon, alt",
                    GNSS_LOCAL_COLUMNS,
                    log.header_line,
                )
        else:
            frame = "wgs84"
            if options.gravity is not None:
                raise log.error(
                    "--gravity is for local positions (px, py, pz); geodetic positions use "
                    "the WGS-84 Earth model",
                    GNSS_GEODETIC_COLUMNS,
                    log.header_line,
                )
            if options.gnss_frame == "enu":
                raise log.error(
                    "--gnss-frame enu is for local positions (px, py, pz); with lat, lon, alt "
                    "the velocities are north-east-down",
                    GNSS_GEODETIC_COLUMNS,
                    log.header_line,
                )
        block = log.read_all()
        if len(block) == 0:
            raise log.error("no data rows (header only)", line=log.header_line)
        v, lines = block.values, block.lines

        def col(names: Sequence[str]) -> FloatArray:
            return v[:, log.index(names)]

        t = v[:, log.index(["t"])[0]]
        _TimeChecker(log).check(t, lines)
        p = col(position_cols)
        if frame == "wgs84":
            for j, (name, lo, hi) in enumerate((("lat", -90.0, 90.0), ("lon", -180.0, 360.0))):
                out = (p[:, j] < lo) | (p[:, j] > hi)
                if out.any():
                    k = int(np.argmax(out))
                    raise log.error(
                        f"{_fmt(p[k, j])} outside [{lo:g}, {hi:g}] deg", name, int(lines[k])
                    )
            position = p * np.array([units.DEG, units.DEG, 1.0])
        else:
            position = _enu_to_ned(p) if options.gnss_frame == "enu" else p
        sigma_cols = [*GNSS_POSITION_SIGMA_COLUMNS, *GNSS_VELOCITY_SIGMA_COLUMNS]
        present_sigmas = [c for c in sigma_cols if c in cols]
        if present_sigmas:
            s = col(present_sigmas)
            bad = s <= 0.0
            if bad.any():
                r, c = np.unravel_index(int(np.argmax(bad)), bad.shape)
                raise log.error(
                    f"sigma not positive ({_fmt(s[r, c])})",
                    present_sigmas[int(c)],
                    int(lines[r]),
                )
        m = t.shape[0]
        position_sigma = (
            col(GNSS_POSITION_SIGMA_COLUMNS)
            if has_psigma
            else np.full((m, 3), options.gnss_sigma_m)
        )
        velocity = velocity_sigma = None
        if has_velocity:
            vel = col(GNSS_VELOCITY_COLUMNS)
            velocity = _enu_to_ned(vel) if frame == "flat" and options.gnss_frame == "enu" else vel
            velocity_sigma = (
                col(GNSS_VELOCITY_SIGMA_COLUMNS)
                if has_vsigma
                else np.full((m, 3), options.gnss_vel_sigma)
            )
        stream = GnssStream(
            t=np.ascontiguousarray(t),
            position=np.ascontiguousarray(position),
            position_sigma=np.ascontiguousarray(position_sigma),
            velocity=None if velocity is None else np.ascontiguousarray(velocity),
            velocity_sigma=None if velocity_sigma is None else np.ascontiguousarray(velocity_sigma),
            lever_arm_b=np.array(options.lever_arm_b, dtype=np.float64),
        )
        description: dict[str, Any] = {
            "file": log.name,
            "size_bytes": log.path.stat().st_size,
            "rows": m,
            "positions": "geodetic" if frame == "wgs84" else (options.gnss_frame or "ned"),
            "velocity": has_velocity,
            "sigmas": "columns" if has_psigma else f"{options.gnss_sigma_m} m",
            "lever_arm_b": list(options.lever_arm_b),
        }
        if has_velocity:
            description["velocity_sigmas"] = (
                "columns" if has_vsigma else f"{options.gnss_vel_sigma} m/s"
            )
        return GnssLog(stream, frame, lines, log.name, description)


def _enu_to_ned(a: FloatArray) -> FloatArray:
    """East-north-up to north-east-down: (x, y, z) -> (y, x, -z)."""
    return np.stack((a[:, 1], a[:, 0], -a[:, 2]), axis=1)


# --- sensor model and rate ----------------------------------------------------------------------


def stated_sensor_model(
    grade: str = "navigation",
    *,
    gyro_arw_deg_per_sqrt_hr: float | None = None,
    gyro_bias_deg_per_hr: float | None = None,
    accel_vrw_micro_g_per_sqrt_hz: float | None = None,
    accel_bias_micro_g: float | None = None,
) -> SensorModel:
    """The statistical sensor model stored as ``DatasetInfo.sensor_model``.

    The preset ``grade`` of :class:`~flexobs.models.sensors.ImuErrorSpec` with the
    gyro ARW and turn-on bias and the accelerometer VRW and turn-on bias replaced
    where given (data-sheet units); ``overrides`` names the fields replaced.
    """
    given = {
        "gyro_arw": gyro_arw_deg_per_sqrt_hr,
        "gyro_bias_sigma": gyro_bias_deg_per_hr,
        "accel_vrw": accel_vrw_micro_g_per_sqrt_hz,
        "accel_bias_sigma": accel_bias_micro_g,
    }
    spec = ImuErrorSpec.preset(grade).with_datasheet_overrides(
        gyro_bias_deg_per_hr=gyro_bias_deg_per_hr,
        gyro_arw_deg_per_sqrt_hr=gyro_arw_deg_per_sqrt_hr,
        accel_bias_micro_g=accel_bias_micro_g,
        accel_vrw_micro_g_per_sqrt_hz=accel_vrw_micro_g_per_sqrt_hz,
    )
    # the grade's lever arms describe a typical layout, not the logged unit's, whose own
    # firmware compensates its size effect: an imported log states none
    spec = dataclasses.replace(
        spec,
        accel=dataclasses.replace(spec.accel, **dict.fromkeys(LEVER_ARM_FIELDS, 0.0)),
    )
    return SensorModel.from_spec(spec, grade, tuple(k for k, v in given.items() if v is not None))


def nominal_rate_hz(step: float) -> float:
    """The nominal rate of a regular time step (s): whole Hz from 100 Hz up, else 3 digits.

    >>> nominal_rate_hz(0.0050001), nominal_rate_hz(1 / 1024), nominal_rate_hz(0.04)
    (200.0, 1024.0, 25.0)
    """
    rate = 1.0 / step
    return float(round(rate)) if rate >= 100.0 else float(f"{rate:.3g}")


# --- IMU ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _ImuLayout:
    form: ImuForm
    t: int
    gyro: list[int]
    accel: list[int]
    gyro_unit: str
    accel_unit: str
    gyro_scale: float
    accel_scale: float


def _imu_layout(log: _CsvLog, options: ImportOptions) -> _ImuLayout:
    cols = set(log.columns)
    rates = [c for c in IMU_RATE_COLUMNS if c in cols]
    increments = [c for c in IMU_INCREMENT_COLUMNS if c in cols]
    if rates and increments:
        raise log.error(
            "both rates (wx, wy, wz, ax, ay, az) and increments (dthx, dthy, dthz, dvx, dvy, "
            "dvz) given; keep one kind (or skip some with --ignore-column NAME)",
            [*rates, *increments],
            log.header_line,
        )
    form: ImuForm = "increments" if increments else "rates"
    names = IMU_INCREMENT_COLUMNS if increments else IMU_RATE_COLUMNS
    log.check_columns(
        ["t", *names],
        (),
        options.ignore_columns,
        "t with wx, wy, wz, ax, ay, az (rates) or dthx, dthy, dthz, dvx, dvy, dvz (increments)",
    )
    scales = []
    chosen = []
    for option, given, table in (
        ("--gyro-unit", options.gyro_unit, GYRO_UNITS[form]),
        ("--accel-unit", options.accel_unit, ACCEL_UNITS[form]),
    ):
        unit = next(iter(table)) if given is None else given
        if unit not in table:
            raise DataError(
                f"{unit!r} does not fit {form} ({', '.join(names)}): use {' or '.join(table)}",
                file=log.name,
                field=option,
            )
        scales.append(table[unit])
        chosen.append(unit)
    idx = log.index(names)
    return _ImuLayout(
        form, log.index(["t"])[0], idx[:3], idx[3:], chosen[0], chosen[1], scales[0], scales[1]
    )


def _time_blocks(log: _CsvLog) -> Iterator[_Block]:
    checker = _TimeChecker(log)
    t_col = log.columns.index("t")
    for block in log.blocks():
        checker.check(block.values[:, t_col], block.lines)
        yield block


def _probe(log: _CsvLog, blocks: Iterator[_Block]) -> _Block:
    """The start of the log: its first :data:`_PROBE_ROWS` rows (all of a shorter log).

    Read from ``blocks``, which then go on after it. It sets the rate and the unit
    checks; a log of fewer than two rows is refused.
    """
    parts: list[_Block] = []
    rows = 0
    for block in blocks:
        parts.append(block)
        rows += len(block)
        if rows >= _PROBE_ROWS:
            break
    if not parts:
        raise log.error("no data rows (header only)", line=log.header_line)
    head = _Block(
        np.concatenate([b.values for b in parts]), np.concatenate([b.lines for b in parts])
    )
    if len(head) < 2:
        raise log.error("a single data row: too short to import", line=int(head.lines[0]))
    return head


@dataclass(frozen=True)
class _Rate:
    """The IMU rate of a log.

    Attributes
    ----------
    hz : float
        Nominal rate stored in the data set (sets the IMU span and what is a gap).
    source : str
        ``"measured step"`` or ``"--rate-hz"``.
    step : float
        Measured regular step, s: the mean of the steps within a factor of
        :data:`~flexobs.datasets.h5io.GAP_STEPS` of the median, so neither gaps nor
        jitter nor a quantized clock move it. The interval of the first sample and
        of a rate sample after a gap.
    median_step : float
        Median step of the probed start, s.
    steps : int
        Steps it was measured from.
    """

    hz: float
    source: str
    step: float
    median_step: float
    steps: int


def _infer_rate(log: _CsvLog, t: FloatArray, rate_hz: float | None) -> tuple[_Rate, list[str]]:
    """The rate of a log from the times ``t`` (s, (m,), m >= 2) of its start, and warnings.

    The median of all ``m - 1`` steps (up to :data:`_PROBE_ROWS` of them) finds the
    step whatever a few gaps do; the mean of the steps near it gives its value.
    ``rate_hz`` (``--rate-hz``) replaces the nominal rate, not the measured step.
    """
    steps = np.diff(t)
    median = float(np.median(steps))
    near = steps[(steps >= median / GAP_STEPS) & (steps <= median * GAP_STEPS)]
    step = float(near.mean())
    warnings = []
    if rate_hz is None:
        hz, source = nominal_rate_hz(step), "measured step"
    else:
        hz, source = float(rate_hz), "--rate-hz"
        if abs(hz * step - 1.0) > 0.1:
            warnings.append(
                f"{log.name}: --rate-hz {_fmt(hz)} but the regular step of the log is "
                f"{_fmt(step)} s ({_fmt(1.0 / step)} Hz, from {steps.shape[0]} steps)"
            )
    if not 1.0 <= hz <= 1e5:
        warnings.append(
            f"{log.name}: nominal rate {_fmt(hz)} Hz (step {_fmt(step)} s): is column t in seconds?"
        )
    return _Rate(hz, source, step, median, int(steps.shape[0])), warnings


def _steps(t: FloatArray, t_prev: float | None) -> FloatArray:
    """Time steps ending at each ``t`` (s); NaN for the first sample of the log."""
    return np.diff(t, prepend=np.nan if t_prev is None else t_prev)


class _Converter:
    """Rows of the IMU log to data-set samples: SI, body frd, increments.

    Sample ``k`` covers ``(t[k-1], t[k]]``. A rate row stands for the mean rate over
    that interval, except for the first row and one after a gap (a step longer than
    ``GAP_STEPS`` nominal steps): it covers one regular step, and the rest of the gap
    is left a gap for the estimators to bridge. An increment row covers its whole
    interval; after a gap it is spread evenly over as many samples, at evenly spaced
    times, as regular steps fit in the gap (``increments_after_gap = "cover"``), or
    taken to cover one step when rows were lost (``"step"``).
    """

    def __init__(self, layout: _ImuLayout, options: ImportOptions, rate: _Rate) -> None:
        self.layout = layout
        self.mode = options.increments_after_gap
        self.step = rate.step
        self.max_step = GAP_STEPS / rate.hz
        flip = _FLU_TO_FRD if options.body_frame == "flu" else np.ones(3)
        self.gyro_scale = layout.gyro_scale * flip
        self.accel_scale = layout.accel_scale * flip

    def si(self, block: _Block) -> tuple[FloatArray, FloatArray]:
        """Gyro and accelerometer columns in SI, body frd: (m, 3) each, in the log's form."""
        v = block.values
        return v[:, self.layout.gyro] * self.gyro_scale, v[:, self.layout.accel] * self.accel_scale

    def intervals(self, steps: FloatArray) -> FloatArray:
        """The time (s) each row's data cover, from its step (NaN for the first row)."""
        covered = np.where(np.isnan(steps), self.step, steps)
        if self.layout.form == "rates" or self.mode == "step":
            covered = np.where(covered > self.max_step, self.step, covered)
        return covered

    def rates(
        self, steps: FloatArray, g: FloatArray, a: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Angular rate (rad/s) and specific force (m/s^2), (m, 3) each, of rows whose
        steps are ``steps`` and columns, in SI (:meth:`si`), ``g`` and ``a``."""
        if self.layout.form == "increments":
            covered = self.intervals(steps)[:, None]
            g, a = g / covered, a / covered
        return g, a

    def samples(
        self, t: FloatArray, steps: FloatArray, g: FloatArray, a: FloatArray
    ) -> Iterator[ImuChunk]:
        """The data-set samples of rows at times ``t`` with steps ``steps`` and columns, in
        SI (:meth:`si`), ``g`` and ``a``: in chunks of at most the rows plus
        :data:`_SPREAD_ROWS`, however long a gap an increment is spread over."""
        t = np.ascontiguousarray(t)
        if self.layout.form == "rates":
            covered = self.intervals(steps)[:, None]
            yield ImuChunk(t, g * covered, a * covered)
            return
        spread = (steps > self.max_step) if self.mode == "cover" else np.zeros(t.shape[0], bool)
        if not spread.any():
            yield ImuChunk(t, g, a)
            return
        counts = np.where(spread, np.rint(steps / self.step), 1.0).astype(np.int64)
        if int(counts.sum()) > t.shape[0] + _SPREAD_ROWS:  # long gaps: one at a time
            lo = 0
            for k in np.flatnonzero(spread).tolist():
                if k > lo:
                    yield ImuChunk(t[lo:k], g[lo:k], a[lo:k])
                c = int(counts[k])
                for j0 in range(0, c, _SPREAD_ROWS):
                    share = np.arange(j0 + 1, min(c, j0 + _SPREAD_ROWS) + 1) / c
                    ones = np.ones((share.shape[0], 1))
                    yield ImuChunk(
                        t[k] - steps[k] * (1.0 - share), ones * (g[k] / c), ones * (a[k] / c)
                    )
                lo = k + 1
            if lo < t.shape[0]:
                yield ImuChunk(t[lo:], g[lo:], a[lo:])
            return
        rep = np.repeat(np.arange(t.shape[0]), counts)
        first = np.cumsum(counts) - counts
        share = (np.arange(rep.shape[0]) - first[rep] + 1) / counts[rep]
        t_out = t[rep] - np.where(counts[rep] > 1, steps[rep] * (1.0 - share), 0.0)
        n = counts[rep, None].astype(np.float64)
        yield ImuChunk(t_out, g[rep] / n, a[rep] / n)


class _GapCounter:
    """Gaps of the log (steps longer than ``GAP_STEPS`` nominal steps), fast rows, regularity."""

    def __init__(self, log: _CsvLog, rate: _Rate, form: ImuForm, mode: str) -> None:
        self.log, self.rate, self.form, self.mode = log, rate, form, mode
        self.max_step = GAP_STEPS / rate.hz
        self.gaps = 0
        self.largest, self.largest_line = 0.0, 0
        self.start_gap: tuple[float, int] | None = None
        self.steps = self.regular = 0
        self.fast, self.fast_line = 0, 0
        # increment rows after gaps of 4 steps or more, by what they look like they hold
        self.looks: dict[str, list[int]] = {"step": [], "cover": []}
        self._last_dv = math.nan

    def observe(
        self, steps: FloatArray, lines: IntArray, w_norm: FloatArray, dv_norm: FloatArray
    ) -> None:
        """Count a block's steps (s, NaN for the first row), angular rates (rad/s) and, for
        increments, what the rows after gaps hold, from their magnitudes ``dv_norm`` (m/s).

        Specific force on Earth is mostly gravity, so a velocity increment that covers a
        gap of ``r`` steps is about ``r`` times the one before it, and one of a single
        step about as large: the geometric middle, ``sqrt(r)``, tells them apart.
        """
        known = ~np.isnan(steps)
        long = known & (steps > self.max_step)
        if self.form == "increments" and long.any():
            before = np.concatenate(([self._last_dv], dv_norm[:-1]))
            ratio = steps / self.rate.step
            for i in np.flatnonzero(long & (ratio >= 4.0) & (before > 0.0)).tolist():
                look = "cover" if dv_norm[i] > math.sqrt(ratio[i]) * before[i] else "step"
                self.looks[look].append(int(lines[i]))
        if dv_norm.shape[0]:
            self._last_dv = float(dv_norm[-1])
        if self.steps == 0 and known.any() and long[np.argmax(known)]:
            k = int(np.argmax(known))
            self.start_gap = (float(steps[k]), int(lines[k]))
        self.steps += int(known.sum())
        self.regular += int((known & (np.abs(steps * self.rate.hz - 1.0) <= 0.5)).sum())
        if long.any():
            self.gaps += int(long.sum())
            k = int(np.argmax(np.where(long, steps, -np.inf)))
            if steps[k] > self.largest:
                self.largest, self.largest_line = float(steps[k]), int(lines[k])
        fast = w_norm > _MAX_PLAUSIBLE_RATE
        if fast.any():
            if self.fast == 0:
                self.fast_line = int(lines[int(np.argmax(fast))])
            self.fast += int(fast.sum())

    def warnings(self) -> list[str]:
        name, out = self.log.name, []
        if self.start_gap is not None:
            gap, line = self.start_gap
            out.append(
                f"{name}: the log starts with a gap: {_fmt(gap)} s between its first two "
                f"samples (line {line}); the rate comes from the regular step of "
                f"{self.rate.steps} steps, {_fmt(self.rate.step)} s"
            )
        if self.gaps:
            if self.form == "increments" and self.mode == "cover":
                what = "the increment after a gap covers it and is spread evenly over it"
            else:
                what = "the sample after a gap covers one step; estimators bridge the rest"
            out.append(
                f"{name}: {self.gaps} gap{'s' if self.gaps > 1 else ''} longer than "
                f"{GAP_STEPS:g} nominal steps ({_fmt(self.max_step)} s); the largest "
                f"{_fmt(self.largest)} s, ending at line {self.largest_line} ({what}; check "
                "the log if unexpected)"
            )
        other = "step" if self.mode == "cover" else "cover"
        odd = self.looks[other] if self.form == "increments" else []
        if odd:
            held = (
                "one step's worth, as if the rows of the gap were lost"
                if other == "step"
                else "the whole gap's worth, as if it covered the gap"
            )
            out.append(
                f"{name}: {len(odd)} of the velocity increments after gaps (first at line "
                f"{odd[0]}) hold about {held}: use --increments-after-gap {other}"
            )
        if self.steps and self.regular < 0.5 * self.steps:
            out.append(
                f"{name}: only {self.regular} of {self.steps} steps lie within half a step of "
                f"the nominal {_fmt(1.0 / self.rate.hz)} s: does the rate change within the "
                "log? (give it with --rate-hz)"
            )
        if self.fast > 0.1 * self.rate.hz:
            unit = "deg/s" if self.form == "rates" else "deg"
            out.append(
                f"{name}: {self.fast} samples turn faster than {_MAX_PLAUSIBLE_RATE:g} rad/s "
                f"(first at line {self.fast_line}): rates look like deg/s: use --gyro-unit {unit}"
            )
        return out


def _unit_warnings(
    log: _CsvLog,
    layout: _ImuLayout,
    head: _Block,
    converter: _Converter,
    rate: _Rate,
    spec: SensorModel,
) -> list[str]:
    """Warnings about the units, from the first second of samples (in the chosen units)."""
    m = max(2, min(len(head), round(_PROBE_SECONDS * rate.hz)))
    first = _Block(head.values[:m], head.lines[:m])
    g, a = converter.rates(_steps(first.values[:, layout.t], None), *converter.si(first))
    out = []
    f_norm = np.linalg.norm(a, axis=1)
    f_mean = float(f_norm.mean())
    accel_option = "--accel-unit"
    if layout.accel_scale == 1.0 and 0.5 <= f_mean <= 1.5:
        out.append(
            f"{log.name}: specific force averages {_fmt(f_mean)} m/s^2 over the first second, "
            f"about 1 g if the log is in g: specific force looks like g: use {accel_option} g"
        )
    elif layout.accel_scale != 1.0 and 0.5 * units.G0 <= f_mean / units.G0 <= 1.5 * units.G0:
        si = "m/s2" if layout.form == "rates" else "m/s"
        out.append(
            f"{log.name}: specific force averages {_fmt(f_mean / units.G0)} g over the first "
            f"second, about 1 g if the log is in m/s^2: specific force looks like m/s^2: "
            f"use {accel_option} {si}"
        )
    # A resting gyro reads the Earth's rate (7.3e-5 rad/s) plus its bias; one in deg/s
    # read as rad/s shows 4.2e-3. Only when the grade's bias leaves the two apart.
    at_rest_max = OMEGA_IE + 3.0 * math.sqrt(3.0) * (
        spec.gyro.bias_sigma + spec.gyro.bias_instability
    )
    still = f_mean > 0.0 and float(f_norm.std()) <= 0.02 * f_mean
    w_mean = float(np.linalg.norm(g.mean(axis=0)))
    if (
        layout.gyro_scale == 1.0
        and still
        and at_rest_max < 1e-3
        and 0.5 * _EARTH_RATE_IN_DEG <= w_mean <= 2.0 * _EARTH_RATE_IN_DEG
    ):
        unit = "deg/s" if layout.form == "rates" else "deg"
        out.append(
            f"{log.name}: the resting start reads {_fmt(w_mean)} rad/s, about the Earth's rate "
            f"in deg/s ({_fmt(_EARTH_RATE_IN_DEG)}): rates look like deg/s: use --gyro-unit "
            f"{unit} (or, for a lower-grade IMU, a matching --imu-grade)"
        )
    return out


def _source_text(
    imu: _CsvLog,
    layout: _ImuLayout,
    options: ImportOptions,
    rate: _Rate,
    frame: Frame,
    gnss: GnssLog | None,
) -> str:
    """The data set's description of its source, as TOML (``/scenario``)."""

    def toml(value: Any) -> str:
        if isinstance(value, bool):
            return "true" if value else "false"
        if isinstance(value, int | float):
            return repr(value)
        if isinstance(value, list | tuple):
            return "[" + ", ".join(toml(x) for x in value) + "]"
        return json.dumps(str(value))  # a JSON string is a TOML basic string

    imu_keys: dict[str, Any] = {
        "file": imu.name,
        "size_bytes": imu.path.stat().st_size,
        "form": layout.form,
        "gyro_unit": layout.gyro_unit,
        "accel_unit": layout.accel_unit,
        "body_frame": options.body_frame,
        "rate_hz": rate.hz,
        "rate_from": rate.source,
        "step_s": rate.step,
        "first_interval": "measured step" if layout.form == "rates" else "given",
    }
    if layout.form == "increments":
        imu_keys["increments_after_gap"] = options.increments_after_gap
    imu_keys["imu_grade"] = options.imu_grade
    imu_keys["ignore_columns"] = list(options.ignore_columns)
    head: dict[str, Any] = {"frame": frame}
    if options.gravity is not None:
        head["gravity"] = float(options.gravity)
    parts = [
        "# flexobs import: the source logs and the options they were read with",
        "[import]",
        *(f"{k} = {toml(v)}" for k, v in head.items()),
        "",
        "[import.imu]",
        *(f"{k} = {toml(v)}" for k, v in imu_keys.items()),
    ]
    if gnss is not None:
        parts += ["", "[import.gnss]", *(f"{k} = {toml(v)}" for k, v in gnss.description.items())]
    return "\n".join(parts) + "\n"


@dataclass(frozen=True)
class _Written:
    """What :func:`_write_imu` appended: sample count and first and last time, s."""

    samples: int
    t_first: float
    t_last: float


def _write_imu(
    writer: DatasetWriter,
    blocks: Iterator[_Block],
    converter: _Converter,
    counter: _GapCounter,
) -> _Written:
    """Convert every block (the probed start first), count its gaps and append it."""
    n = 0
    t_prev: float | None = None
    t_first = math.nan
    for block in blocks:
        t = block.values[:, converter.layout.t]
        steps = _steps(t, t_prev)
        g, a = converter.si(block)
        w_norm = np.linalg.norm(converter.rates(steps, g, a)[0], axis=1)
        counter.observe(steps, block.lines, w_norm, np.linalg.norm(a, axis=1))
        for chunk in converter.samples(t, steps, g, a):
            writer.append_imu(chunk)
            if n == 0:
                t_first = float(chunk.t[0])
            n += len(chunk)
        t_prev = float(t[-1])
    assert t_prev is not None  # the probed start has two rows or more
    return _Written(n, t_first, t_prev)


def _sensor_model(options: ImportOptions) -> SensorModel:
    return stated_sensor_model(
        options.imu_grade,
        gyro_arw_deg_per_sqrt_hr=options.gyro_arw_deg_per_sqrt_hr,
        gyro_bias_deg_per_hr=options.gyro_bias_deg_per_hr,
        accel_vrw_micro_g_per_sqrt_hz=options.accel_vrw_micro_g_per_sqrt_hz,
        accel_bias_micro_g=options.accel_bias_micro_g,
    )


def import_logs(
    imu_csv: str | os.PathLike[str],
    output: str | os.PathLike[str],
    gnss_csv: str | os.PathLike[str] | None = None,
    options: ImportOptions = ImportOptions(),  # frozen
    *,
    initial_state: InitialStateOptions | None = None,
    block_bytes: int = BLOCK_BYTES,
) -> ImportSummary:
    """Import an IMU log (and a GNSS log) into the data set ``output``, atomically.

    Parameters
    ----------
    imu_csv : path
        IMU log: header ``t`` (s) and either :data:`IMU_RATE_COLUMNS` or
        :data:`IMU_INCREMENT_COLUMNS`, any order, comma-separated.
    output : path
        The HDF5 data set to write; it appears only if the whole import succeeds.
    gnss_csv : path, optional
        GNSS log (:func:`read_gnss_csv`).
    options : ImportOptions
    initial_state : InitialStateOptions, optional
        The stated initial state, stored at the start of the first IMU interval.
    block_bytes : int
        CSV text parsed at a time.

    Returns
    -------
    ImportSummary

    Raises
    ------
    DataError
        For the first problem in either log or the options that do not fit them,
        naming the file, column and line; nothing is written then.
    """
    gnss = None if gnss_csv is None else read_gnss_csv(gnss_csv, options, block_bytes=block_bytes)
    frame: Frame = (
        gnss.frame if gnss is not None else ("flat" if options.gravity is not None else "wgs84")
    )
    spec = _sensor_model(options)
    with _CsvLog(imu_csv, block_bytes) as log:
        layout = _imu_layout(log, options)
        blocks = _time_blocks(log)
        head = _probe(log, blocks)
        rate, warnings = _infer_rate(log, head.values[:_PROBE_ROWS, layout.t], options.rate_hz)
        converter = _Converter(layout, options, rate)
        warnings += _unit_warnings(log, layout, head, converter, rate, spec)
        counter = _GapCounter(log, rate, layout.form, options.increments_after_gap)
        info = DatasetInfo(
            frame=frame,
            imu_rate_hz=rate.hz,
            gravity=0.0 if options.gravity is None else float(options.gravity),
            sensor_model=spec,
            scenario_name="import",
            scenario_text=_source_text(log, layout, options, rate, frame, gnss),
            seed=None,
        )
        if initial_state is not None:
            t0 = float(head.values[0, layout.t]) - 1.0 / rate.hz
            stated = initial_state.resolve(
                frame, t0, None if gnss is None else gnss.stream, log.name
            )
            info = dataclasses.replace(info, initial=stated)
        with DatasetWriter(output, info) as writer:
            written = _write_imu(writer, itertools.chain([head], blocks), converter, counter)
            if gnss is not None:
                lo = written.t_first - 1.0 / rate.hz
                _check_gnss_span(gnss, lo, written.t_last, rate.hz, log.name)
                writer.write_gnss(gnss.stream)
    return ImportSummary(
        output=Path(output),
        samples=written.samples,
        t_first=written.t_first,
        t_last=written.t_last,
        rate_hz=rate.hz,
        form=layout.form,
        frame=frame,
        gravity=info.gravity,
        gnss_fixes=0 if gnss is None else int(gnss.stream.t.shape[0]),
        gnss_velocity=gnss is not None and gnss.stream.velocity is not None,
        gaps=counter.gaps,
        largest_gap=counter.largest,
        warnings=(*warnings, *counter.warnings()),
    )


def _check_gnss_span(gnss: GnssLog, lo: float, hi: float, rate_hz: float, imu_name: str) -> None:
    tol = _SPAN_TOL_STEPS / rate_hz
    t = gnss.stream.t
    out = (t < lo - tol) | (t > hi + tol)
    if out.any():
        k = int(np.argmax(out))
        raise DataError(
            f"time {_fmt(t[k])} s outside the IMU span [{_fmt(lo)}, {_fmt(hi)}] s of {imu_name}",
            file=gnss.file,
            field="column t",
            row=f"line {gnss.lines[k]}",
        )
