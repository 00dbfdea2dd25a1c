"""Data sets as HDF5 files: one file per data set, written atomically, validated on open.

The layout is documented in ``docs/data-format.md``. Writing goes through
:class:`DatasetWriter`, which writes a temporary file beside the target and
renames it into place only when its ``with`` block ends without an exception,
so a reader sees the old file or the new one, never half of one. Reading goes
through :func:`open_dataset`, which checks the whole file before it returns
(the IMU and truth chunk by chunk, so memory stays bounded for hours of kHz
data) and raises a one-line :class:`~flexobs.errors.DataError` naming
the file, the HDF5 path and the row for the first problem it finds.

The same checks run on the data handed to the writer, so a writer cannot
produce a file the reader refuses; the writer and the reader share one table
of what each data set holds (:data:`_GROUPS`).

Files are reproducible: the writer turns off HDF5's object timestamps and
writes the IMU and truth in fixed blocks of :data:`CHUNK_ROWS` rows whatever
the sizes of the appended chunks, so the same data give a byte-identical file.

Examples
--------
>>> import tempfile, pathlib
>>> import numpy as np
>>> from flexobs.datasets.data import DatasetInfo, ImuChunk
>>> path = pathlib.Path(tempfile.mkdtemp()) / "run.h5"
>>> t = np.arange(1, 2001) / 2000.0
>>> with DatasetWriter(path, DatasetInfo(frame="flat", imu_rate_hz=2000.0, gravity=9.80665)) as w:
...     w.append_imu(ImuChunk(t, np.full((2000, 3), 1e-6), np.full((2000, 3), 5e-3)))
>>> with open_dataset(path) as ds:
...     print(ds.imu_count, ds.info.frame, ds.gaps)
2000 flat []
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
from collections.abc import Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Final, Literal

import h5py
import numpy as np

from flexobs import __version__
from flexobs.atomic import atomic_path
from flexobs.datasets.data import (
    SCHEMA_VERSION,
    AttitudeStream,
    DatasetInfo,
    FixedPositionStream,
    FloatArray,
    GnssStream,
    ImuChunk,
    SensorModel,
    StatedInitialState,
    Truth,
    ZeroVelocityStream,
)
from flexobs.errors import DataError

__all__ = [
    "CHUNK_ROWS",
    "COMPRESSION",
    "GAP_STEPS",
    "QUAT_NORM_TOL",
    "DatasetReader",
    "DatasetWriter",
    "open_dataset",
]

CHUNK_ROWS: Final = 1 << 16
"""Rows per HDF5 chunk of the IMU and truth data sets (1.5 MiB for an ``(n, 3)`` float64 one)."""

COMPRESSION: Final = None
"""HDF5 filter of the IMU and truth data sets: none. IMU increments are mostly sensor noise
in their low bits; for an hour at 2 kHz lzf saves 6 % and gzip 15 % of the size at about 3
and 12 times the write time (``docs/data-format.md``), so the data are stored as they are."""

GAP_STEPS: Final = 1.5
"""A step between consecutive IMU times longer than this many nominal steps is a gap."""

QUAT_NORM_TOL: Final = 1e-6
"""Largest accepted deviation of a stored quaternion's norm from one."""

_SPAN_TOL_STEPS: Final = 1e-3
"""Slack, in nominal IMU steps, of the IMU-span check of aiding times (rounding of ``t``)."""

_CACHE_BYTES: Final = 16 << 20
"""HDF5 chunk cache per data set: several chunks, so unaligned chunked reads stay cheap."""

_POSITION_UNITS: Final[dict[str, tuple[str, str]]] = {
    "wgs84": ("rad, rad, m", "geodetic (lat, lon, h)"),
    "flat": ("m", "ned"),
}

_JSON_FIELDS: Final = ("imu_model", "truth_parameters", "phases")
_ROOT_TEXT: Final = ("scenario", *_JSON_FIELDS)
_ROOT_TEXT_V1: Final = (*_ROOT_TEXT, "initial")
"""Schema 1 stored the initial state as the JSON object ``/initial``."""
_ROOT_REQUIRED_ATTRS: Final = (
    "schema_version",
    "flexobs_version",
    "frame",
    "imu_rate_hz",
    "scenario_name",
)


# --- what each group holds ----------------------------------------------------------------------

Kind = Literal["value", "sigma", "quat", "position"]


@dataclass(frozen=True)
class _Field:
    """One time-indexed data set of a group: its per-row widths (0 for ``(n,)``), units, frame."""

    name: str
    widths: tuple[int, ...]
    units: str
    frame: str | None
    kind: Kind = "value"
    optional: bool = False

    def units_for(self, frame: str) -> str:
        return _POSITION_UNITS[frame][0] if self.kind == "position" else self.units

    def frame_for(self, frame: str) -> str | None:
        return _POSITION_UNITS[frame][1] if self.kind == "position" else self.frame


@dataclass(frozen=True)
class _Group:
    name: str
    fields: tuple[_Field, ...]
    aiding: bool  # times must lie within the IMU span
    attrs: tuple[str, ...] = ()

    @property
    def path(self) -> str:
        return "/" + self.name


_BODY = "body frd"
_NED = "ned"
_QUAT = "C_nb, Hamilton, scalar-last (x, y, z, w)"
_T = _Field("t", (0,), "s", None)
_POSITION = _Field("position", (3,), "", None, "position")

_IMU = _Group(
    "imu",
    (_T, _Field("dtheta", (3,), "rad", _BODY), _Field("dv", (3,), "m/s", _BODY)),
    aiding=False,
)
_GNSS = _Group(
    "gnss",
    (
        _T,
        _POSITION,
        _Field("position_sigma", (3,), "m", _NED, "sigma"),
        _Field("velocity", (3,), "m/s", _NED, optional=True),
        _Field("velocity_sigma", (3,), "m/s", _NED, "sigma", optional=True),
    ),
    aiding=True,
    attrs=("lever_arm_b",),
)
_ATTITUDE = _Group(
    "attitude_reference",
    (_T, _Field("q_nb", (4,), "1", _QUAT, "quat"), _Field("sigma", (3,), "rad", _BODY, "sigma")),
    aiding=True,
)
_ZERO_VELOCITY = _Group(
    "zero_velocity",
    (
        _T,
        _Field("sigma", (0, 3), "m/s", _NED, "sigma"),
        _Field("velocity", (3,), "m/s", _NED, optional=True),
    ),
    aiding=True,
)
_FIXED_POSITION = _Group(
    "fixed_position",
    (_T, _POSITION, _Field("sigma", (0, 3), "m", _NED, "sigma")),
    aiding=True,
)
_TRUTH = _Group(
    "truth",
    (
        _T,
        _POSITION,
        _Field("velocity_n", (3,), "m/s", _NED),
        _Field("q_nb", (4,), "1", _QUAT, "quat"),
        _Field("gyro_bias", (3,), "rad/s", _BODY, optional=True),
        _Field("accel_bias", (3,), "m/s^2", _BODY, optional=True),
    ),
    aiding=False,
)
_INITIAL = _Group(
    "initial_state",
    (
        _T,
        _POSITION,
        _Field("velocity_n", (3,), "m/s", _NED),
        _Field("q_nb", (4,), "1", _QUAT, "quat", optional=True),
        _Field("attitude_sigma", (3,), "rad", _NED, "sigma", optional=True),
        _Field("velocity_sigma", (3,), "m/s", _NED, "sigma", optional=True),
        _Field("position_sigma", (3,), "m", _NED, "sigma", optional=True),
    ),
    aiding=True,
)
"""The stated initial state: one row, at a time in the IMU span."""
_GROUPS: Final = (_IMU, _GNSS, _ATTITUDE, _ZERO_VELOCITY, _FIXED_POSITION, _TRUTH, _INITIAL)


@dataclass(frozen=True)
class _InitialRow:
    """A :class:`StatedInitialState` as the one-row stream the group stores."""

    t: FloatArray
    position: FloatArray
    velocity_n: FloatArray
    q_nb: FloatArray | None
    attitude_sigma: FloatArray | None
    velocity_sigma: FloatArray | None
    position_sigma: FloatArray | None

    @classmethod
    def of(cls, s: StatedInitialState) -> _InitialRow:
        def row(x: Any) -> Any:
            return None if x is None else np.asarray(x)[None, ...]

        return cls(
            np.asarray([s.t]),
            row(s.position),
            row(s.velocity_n),
            row(s.q_nb),
            row(s.attitude_sigma),
            row(s.velocity_sigma),
            row(s.position_sigma),
        )

    @staticmethod
    def state(cols: Mapping[str, FloatArray]) -> StatedInitialState:
        def get(name: str) -> FloatArray | None:
            return None if name not in cols else np.asarray(cols[name][0], dtype=np.float64)

        pos, vel = get("position"), get("velocity_n")
        assert pos is not None and vel is not None
        return StatedInitialState(
            t=float(cols["t"][0]),
            position=pos,
            velocity_n=vel,
            q_nb=get("q_nb"),
            attitude_sigma=get("attitude_sigma"),
            velocity_sigma=get("velocity_sigma"),
            position_sigma=get("position_sigma"),
        )


# --- checks shared by the writer and the reader -------------------------------------------------


def _fmt(x: float) -> str:
    """A number for a message: 12 significant digits, Python's float spelling (``812.0``)."""
    return repr(float(f"{float(x):.12g}"))


def _row(index: int, t: float | None) -> str:
    return (
        f"index {index}"
        if t is None or not math.isfinite(t)
        else f"index {index} (t = {_fmt(t)} s)"
    )


def _shape_text(widths: tuple[int, ...], n: int | str) -> str:
    return " or ".join(f"({n},)" if w == 0 else f"({n}, {w})" for w in widths)


class _Checker:
    """Checks blocks of one group's rows in order, remembering what it needs across blocks.

    ``offset`` counts the rows already checked, so errors give indices in the whole
    data set; the IMU checker also collects gaps.
    """

    def __init__(
        self, group: _Group, frame: str, file: str, rate_hz: float, collect_gaps: bool = False
    ) -> None:
        self.group = group
        self.frame = frame
        self.file = file
        self.max_step = GAP_STEPS / rate_hz
        self.collect_gaps = collect_gaps
        self.offset = 0
        self.t_first: float | None = None
        self.t_last: float | None = None
        self.gaps: list[tuple[int, float, float]] = []

    def error(self, problem: str, name: str, index: int | None = None, t: Any = None) -> DataError:
        row = None if index is None else _row(index, None if t is None else float(t))
        return DataError(problem, file=self.file, field=f"{self.group.path}/{name}", row=row)

    def check(self, t: FloatArray, columns: Mapping[str, FloatArray]) -> None:
        """Check one block: ``t`` (m,) and each present field's (m, ...) array."""
        self._check_time(t)
        for f in self.group.fields[1:]:
            a = columns.get(f.name)
            if a is not None:
                self._check_values(f, t, a)
        if t.shape[0]:
            if self.t_first is None:
                self.t_first = float(t[0])
            self.t_last = float(t[-1])
        self.offset += int(t.shape[0])

    def _check_time(self, t: FloatArray) -> None:
        finite = np.isfinite(t)
        if not finite.all():
            k = int(np.argmin(finite))
            raise self.error(f"time not finite ({t[k]})", "t", self.offset + k)
        if t.shape[0] == 0:
            return
        if self.t_last is not None and not t[0] > self.t_last:
            raise self.error(
                f"time not strictly increasing (previous sample at {_fmt(self.t_last)} s)",
                "t",
                self.offset,
                t[0],
            )
        dt = np.diff(t)
        bad = dt <= 0.0
        if bad.any():
            k = int(np.argmax(bad))
            raise self.error(
                f"time not strictly increasing (previous sample at {_fmt(t[k])} s)",
                "t",
                self.offset + k + 1,
                t[k + 1],
            )
        if self.collect_gaps:
            if self.t_last is not None and t[0] - self.t_last > self.max_step:
                self.gaps.append((self.offset, self.t_last, float(t[0])))
            ks = np.flatnonzero(dt > self.max_step)
            self.gaps.extend(
                zip(
                    (ks + self.offset + 1).tolist(), t[ks].tolist(), t[ks + 1].tolist(), strict=True
                )
            )

    def _check_values(self, f: _Field, t: FloatArray, a: FloatArray) -> None:
        ok = np.isfinite(a)
        if not ok.all():
            k, v = self._first_bad(ok, a)
            raise self.error(f"not finite ({v})", f.name, self.offset + k, t[k])
        if f.kind == "sigma":
            ok = a > 0.0
            if not ok.all():
                k, v = self._first_bad(ok, a)
                raise self.error(f"sigma not positive ({_fmt(v)})", f.name, self.offset + k, t[k])
        elif f.kind == "quat":
            err = np.abs(np.sqrt(np.einsum("ij,ij->i", a, a)) - 1.0)
            bad = err > QUAT_NORM_TOL
            if bad.any():
                k = int(np.argmax(bad))
                norm = float(np.linalg.norm(a[k]))
                raise self.error(
                    f"quaternion not unit (norm {norm:.9g}, tolerance {QUAT_NORM_TOL:g})",
                    f.name,
                    self.offset + k,
                    t[k],
                )
        elif f.kind == "position" and self.frame == "wgs84":
            # Latitude and longitude in degrees are the likely mistake; they fall outside these.
            lat_ok = np.abs(a[:, 0]) <= 0.5 * np.pi
            lon_ok = (a[:, 1] >= -np.pi) & (a[:, 1] <= 2.0 * np.pi)
            for ok1, what, limits in (
                (lat_ok, "latitude", "[-pi/2, pi/2]"),
                (lon_ok, "longitude", "[-pi, 2 pi]"),
            ):
                if not ok1.all():
                    k = int(np.argmin(ok1))
                    value = a[k, 0] if what == "latitude" else a[k, 1]
                    raise self.error(
                        f"{what} {_fmt(value)} outside {limits} rad (degrees?)",
                        f.name,
                        self.offset + k,
                        t[k],
                    )

    @staticmethod
    def _first_bad(ok: np.ndarray, a: FloatArray) -> tuple[int, float]:
        row_ok = ok if ok.ndim == 1 else ok.all(axis=1)
        k = int(np.argmin(row_ok))
        v = a[k] if a.ndim == 1 else a[k][~ok[k]][0]
        return k, float(v)

    def check_span(self, lo: float, hi: float, tol: float, t: FloatArray) -> None:
        """Check that every time lies in ``[lo, hi]`` (with slack ``tol``); ``t`` from row 0."""
        bad = (t < lo - tol) | (t > hi + tol)
        if bad.any():
            k = int(np.argmax(bad))
            raise self.error(
                f"time {_fmt(t[k])} s outside the IMU span [{_fmt(lo)}, {_fmt(hi)}] s",
                "t",
                self.offset + k,
                t[k],
            )
        self.offset += int(t.shape[0])


def _as_float_array(value: Any, group: _Group, f: _Field, n: int | None, file: str) -> FloatArray:
    """``value`` as float64 of one of ``f``'s shapes (``n`` rows if given), else DataError."""
    field = f"{group.path}/{f.name}"
    a = np.asarray(value)
    if a.dtype.kind not in "fiu" or a.dtype == np.bool_:
        raise DataError(f"dtype {a.dtype}, expected float64", file=file, field=field)
    a = a.astype(np.float64, copy=False)
    rows = a.shape[0] if a.ndim else 0
    shapes = [(rows,) if w == 0 else (rows, w) for w in f.widths]
    if a.shape not in shapes:
        expect = _shape_text(f.widths, "n" if n is None else n)
        raise DataError(f"shape {a.shape}, expected {expect}", file=file, field=field)
    if n is not None and rows != n:
        raise DataError(f"length {rows}, expected {n} (as {group.path}/t)", file=file, field=field)
    return a


def _columns(group: _Group, stream: Any, file: str) -> dict[str, FloatArray]:
    """The arrays of a stream dataclass, checked for shape, as float64, keyed by field name."""
    t = _as_float_array(stream.t, group, group.fields[0], None, file)
    cols = {"t": t}
    for f in group.fields[1:]:
        v = getattr(stream, f.name)
        if v is None:
            if not f.optional:
                raise DataError("missing", file=file, field=f"{group.path}/{f.name}")
            continue
        cols[f.name] = _as_float_array(v, group, f, t.shape[0], file)
    return cols


def _to_json(name: str, value: Mapping[str, Any], file: str) -> str:
    def default(o: Any) -> Any:
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, np.generic):
            return o.item()
        raise TypeError(f"{type(o).__name__} is not JSON serializable")

    if not isinstance(value, Mapping):
        raise DataError(f"not a dict ({type(value).__name__})", file=file, field=name)
    try:
        return json.dumps(dict(value), default=default)
    except (TypeError, ValueError) as exc:
        raise DataError(f"not JSON-encodable ({exc})", file=file, field=name) from None


# --- writer -------------------------------------------------------------------------------------


class _Appender:
    """Writes a group's rows into resizable chunked data sets in blocks of exactly CHUNK_ROWS.

    Whatever the sizes of the appended pieces, the data sets see the same sequence of
    resizes and writes, so equal data give equal bytes.
    """

    def __init__(self, h5group: Any, group: _Group, frame: str, present: Collection[str]) -> None:
        fields = [f for f in group.fields if f.name in present]
        self.names = [f.name for f in fields]
        self.dsets = []
        self.buffers = []
        for f in fields:
            w = f.widths[0]
            tail = () if w == 0 else (w,)
            ds = h5group.create_dataset(
                f.name,
                shape=(0, *tail),
                maxshape=(None, *tail),
                chunks=(CHUNK_ROWS, *tail),
                dtype=np.float64,
                compression=COMPRESSION,
                track_times=False,
            )
            _set_field_attrs(ds, f, frame)
            self.dsets.append(ds)
            self.buffers.append(np.empty((CHUNK_ROWS, *tail)))
        self.fill = 0
        self.n = 0

    def append(self, cols: Mapping[str, FloatArray], file: str) -> None:
        if set(cols) != set(self.names):
            odd = sorted(set(cols) ^ set(self.names))[0]
            raise DataError(
                "an appended piece must have the fields of the first", file=file, field=odd
            )
        arrays = [cols[name] for name in self.names]
        m = arrays[0].shape[0]
        i = 0
        while i < m:
            if self.fill == 0 and m - i >= CHUNK_ROWS:
                self._write([a[i : i + CHUNK_ROWS] for a in arrays])
                i += CHUNK_ROWS
                continue
            k = min(CHUNK_ROWS - self.fill, m - i)
            for buf, a in zip(self.buffers, arrays, strict=True):
                buf[self.fill : self.fill + k] = a[i : i + k]
            self.fill += k
            i += k
            if self.fill == CHUNK_ROWS:
                self._write(self.buffers)
                self.fill = 0

    def finish(self) -> None:
        if self.fill:
            self._write([b[: self.fill] for b in self.buffers])
            self.fill = 0

    def _write(self, arrays: Sequence[FloatArray]) -> None:
        m = arrays[0].shape[0]
        for ds, a in zip(self.dsets, arrays, strict=True):
            ds.resize(self.n + m, axis=0)
            ds[self.n : self.n + m] = a
        self.n += m


def _create_group(parent: Any, name: str) -> Any:
    """A subgroup without timestamps (older h5py's ``create_group`` has no ``track_times``)."""
    gcpl = h5py.h5p.create(h5py.h5p.GROUP_CREATE)
    gcpl.set_obj_track_times(False)
    return h5py.Group(h5py.h5g.create(parent.id, name.encode("utf-8"), gcpl=gcpl))


def _set_field_attrs(ds: Any, f: _Field, frame: str) -> None:
    ds.attrs["units"] = f.units_for(frame)
    axes = f.frame_for(frame)
    if axes is not None:
        ds.attrs["frame"] = axes


class DatasetWriter:
    """Write one data set to an HDF5 file, atomically.

    Use as a context manager. The file appears at ``path`` only when the ``with``
    block ends without an exception; otherwise nothing is left at ``path`` (an older
    file there stays as it was) and no temporary file remains. Every piece of data is
    checked as it is handed over (shapes, finite values, strictly increasing times,
    positive sigmas, unit quaternions; aiding times within the IMU span when the
    block ends), with the same one-line :class:`DataError` the reader gives.

    Parameters
    ----------
    path : path
        The target file.
    info : DatasetInfo
        Metadata. An empty ``flexobs_version`` is written as this flexobs's version;
        ``schema_version`` is always written as :data:`SCHEMA_VERSION` (the layout this
        writer produces); ``gravity`` is stored for ``"flat"`` data sets only.

    Examples
    --------
    See the module docstring.
    """

    def __init__(self, path: str | os.PathLike[str], info: DatasetInfo) -> None:
        self.path = Path(path)
        self.info = info
        self._file_name = os.fspath(path)
        self._stack: contextlib.ExitStack | None = None
        self._h5: Any = None
        self._appenders: dict[str, _Appender] = {}
        self._checkers: dict[str, _Checker] = {}
        self._aiding_t: dict[str, FloatArray] = {}
        self._written: set[str] = set()
        self._used = False
        self._check_info()

    # context management

    def __enter__(self) -> DatasetWriter:
        if self._used:
            raise RuntimeError("a DatasetWriter writes one file once; make a new one")
        self._used = True
        stack = contextlib.ExitStack()
        try:
            tmp = stack.enter_context(atomic_path(self.path))
            # track_order=False keeps version-1 object headers, which hold no timestamps.
            self._h5 = h5py.File(tmp, "w", track_order=False, rdcc_nbytes=_CACHE_BYTES)
            stack.callback(self._h5.close)
            self._stack = stack
            self._write_info()
            self._appenders["imu"] = self._new_appender(_IMU, [f.name for f in _IMU.fields])
        except BaseException as exc:
            self._stack = None
            stack.__exit__(type(exc), exc, exc.__traceback__)  # removes the temporary
            raise
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> bool:
        stack, self._stack = self._stack, None
        if stack is None:
            return False
        if exc_type is not None:
            return bool(stack.__exit__(exc_type, exc, tb))
        with stack:  # an error in _finish removes the temporary like any other
            self._finish()
        return False

    # data

    def append_imu(self, chunk: ImuChunk) -> None:
        """Append IMU samples; their times must continue after those already appended."""
        self._append(_IMU, chunk)

    def append_truth(self, truth: Truth) -> None:
        """Append truth rows; their times must continue after those already appended."""
        if "truth" in self._written:
            raise RuntimeError("truth was written whole with write_truth; cannot append")
        self._append(_TRUTH, truth)

    def write_truth(self, truth: Truth) -> None:
        """Write the whole truth trajectory."""
        if "truth" in self._appenders or "truth" in self._written:
            raise RuntimeError("truth already written")
        self._append(_TRUTH, truth)
        self._written.add("truth")

    def write_gnss(self, gnss: GnssStream) -> None:
        """Write the GNSS fixes (velocity and its sigma both or neither)."""
        if (gnss.velocity is None) != (gnss.velocity_sigma is None):
            missing = "velocity" if gnss.velocity is None else "velocity_sigma"
            raise DataError(
                "missing (velocity and velocity_sigma go together)",
                file=self._file_name,
                field=f"/gnss/{missing}",
            )
        lever = np.asarray(gnss.lever_arm_b, dtype=np.float64)
        if lever.shape != (3,) or not np.isfinite(lever).all():
            raise DataError(
                f"expected 3 finite values in m, got {lever.tolist()}",
                file=self._file_name,
                field="/gnss@lever_arm_b",
            )
        g = self._write_stream(_GNSS, gnss)
        g.attrs["lever_arm_b"] = lever

    def write_attitude_reference(self, stream: AttitudeStream) -> None:
        """Write the attitude reference."""
        self._write_stream(_ATTITUDE, stream)

    def write_zero_velocity(self, stream: ZeroVelocityStream) -> None:
        """Write the zero-velocity updates (``sigma`` of shape (m,) or (m, 3))."""
        self._write_stream(_ZERO_VELOCITY, stream)

    def write_fixed_position(self, stream: FixedPositionStream) -> None:
        """Write the fixed-position updates (``sigma`` of shape (m,) or (m, 3))."""
        self._write_stream(_FIXED_POSITION, stream)

    # internals

    def _require_open(self) -> Any:
        if self._stack is None:
            raise RuntimeError("DatasetWriter is not open: use it in a with block")
        return self._h5

    def _checker(self, group: _Group) -> _Checker:
        if group.name not in self._checkers:
            self._checkers[group.name] = _Checker(
                group, self.info.frame, self._file_name, self.info.imu_rate_hz
            )
        return self._checkers[group.name]

    def _new_appender(self, group: _Group, present: Collection[str]) -> _Appender:
        return _Appender(_create_group(self._h5, group.name), group, self.info.frame, present)

    def _append(self, group: _Group, stream: Any) -> None:
        self._require_open()
        cols = _columns(group, stream, self._file_name)
        self._checker(group).check(cols["t"], cols)
        if group.name not in self._appenders:
            self._appenders[group.name] = self._new_appender(group, cols)
        self._appenders[group.name].append(cols, self._file_name)

    def _write_stream(self, group: _Group, stream: Any) -> Any:
        h5 = self._require_open()
        if group.name in self._written:
            raise RuntimeError(f"{group.path} already written")
        cols = _columns(group, stream, self._file_name)
        self._checker(group).check(cols["t"], cols)
        g = _create_group(h5, group.name)
        for f in group.fields:
            if f.name in cols:
                ds = g.create_dataset(f.name, data=cols[f.name], track_times=False)
                _set_field_attrs(ds, f, self.info.frame)
        self._aiding_t[group.name] = cols["t"]
        self._written.add(group.name)
        return g

    def _check_info(self) -> None:
        info, file = self.info, self._file_name
        if info.frame not in _POSITION_UNITS:
            raise DataError(
                f"frame {info.frame!r}, expected 'wgs84' or 'flat'", file=file, field="/@frame"
            )
        rate = float(info.imu_rate_hz)
        if not (math.isfinite(rate) and rate > 0.0):
            raise DataError(f"not positive ({rate})", file=file, field="/@imu_rate_hz")
        if info.frame == "flat":
            g = float(info.gravity)
            if not (math.isfinite(g) and g > 0.0):
                raise DataError(
                    f"not positive ({g}) for a 'flat' data set", file=file, field="/@gravity"
                )
        if info.seed is not None and (
            not isinstance(info.seed, int | np.integer) or isinstance(info.seed, bool)
        ):
            raise DataError(f"not an integer ({info.seed!r})", file=file, field="/@seed")
        if info.seed is not None and info.seed < 0:
            raise DataError(f"negative ({info.seed})", file=file, field="/@seed")
        if not isinstance(info.sensor_model, SensorModel):
            raise DataError(
                f"not a SensorModel ({type(info.sensor_model).__name__})",
                file=file,
                field="/imu_model",
            )
        if info.initial is not None and not isinstance(info.initial, StatedInitialState):
            raise DataError(
                f"not a StatedInitialState ({type(info.initial).__name__})",
                file=file,
                field="/initial_state",
            )
        for name, value in self._json_values().items():
            _to_json(f"/{name}", value, file)

    def _json_values(self) -> dict[str, Any]:
        info = self.info
        return {
            "imu_model": info.sensor_model.to_mapping(),
            "truth_parameters": info.truth_parameters,
            "phases": info.phases,
        }

    def _write_info(self) -> None:
        info, h5 = self.info, self._h5
        a = h5.attrs
        a["schema_version"] = np.int64(SCHEMA_VERSION)
        a["flexobs_version"] = str(info.flexobs_version or __version__)
        a["frame"] = str(info.frame)
        if info.frame == "flat":
            a["gravity"] = np.float64(info.gravity)
        a["imu_rate_hz"] = np.float64(info.imu_rate_hz)
        if info.seed is not None:
            seed = int(info.seed)
            # Seeds of numpy's SeedSequence can exceed 64 bits; those are stored as text.
            a["seed"] = np.int64(seed) if seed < 2**63 else str(seed)
        a["scenario_name"] = str(info.scenario_name)
        text = h5py.string_dtype("utf-8")
        ds = h5.create_dataset(
            "scenario", data=str(info.scenario_text), dtype=text, track_times=False
        )
        ds.attrs["encoding"] = "toml"
        for name, value in self._json_values().items():
            encoded = _to_json(f"/{name}", value, self._file_name)
            ds = h5.create_dataset(name, data=encoded, dtype=text, track_times=False)
            ds.attrs["encoding"] = "json"
        if info.initial is not None:
            self._write_stream(_INITIAL, _InitialRow.of(info.initial))

    def _finish(self) -> None:
        for app in self._appenders.values():
            app.finish()
        imu = self._checkers.get("imu")
        if imu is None or imu.t_first is None or imu.t_last is None:
            raise DataError("no IMU samples appended", file=self._file_name, field="/imu/t")
        step = 1.0 / self.info.imu_rate_hz
        lo, hi = imu.t_first - step, imu.t_last
        for name, t in self._aiding_t.items():
            group = next(g for g in _GROUPS if g.name == name)
            _Checker(group, self.info.frame, self._file_name, self.info.imu_rate_hz).check_span(
                lo, hi, _SPAN_TOL_STEPS * step, t
            )


# --- reader -------------------------------------------------------------------------------------


@contextlib.contextmanager
def _reading(file: str, field: str | None) -> Iterator[None]:
    """Turn HDF5 read failures (a damaged file) into a DataError naming the file and path."""
    try:
        yield
    except DataError:
        raise
    except (OSError, RuntimeError, KeyError, ValueError, TypeError) as exc:
        raise DataError(
            f"not a readable HDF5 file (truncated?) ({exc})", file=file, field=field
        ) from None


def open_dataset(path: str | os.PathLike[str]) -> DatasetReader:
    """Open and validate a data set written by :class:`DatasetWriter`.

    Every check runs here, the IMU and truth chunk by chunk, and the first problem
    raises :class:`DataError` (``FILE: /hdf5/path: index K (t = T s): problem``).

    Returns
    -------
    DatasetReader
        Open; use it as a context manager (or call ``close``).
    """
    return DatasetReader(path)


class DatasetReader:
    """A validated data set file, open for reading. See :func:`open_dataset`.

    Attributes
    ----------
    info : DatasetInfo
    imu_count : int
        Number of IMU samples.
    gaps : list of (int, float, float)
        ``(k, t[k-1], t[k])`` for every ``k`` where consecutive IMU times are more than
        :data:`GAP_STEPS` nominal steps apart. Reported, not refused: an estimator
        decides whether to split the run or inflate the noise.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self._file = os.fspath(path)
        self._cache: dict[str, Any] = {}
        if not self.path.exists():
            raise DataError("no such file", file=self._file)
        if not self.path.is_file():
            raise DataError("not a file", file=self._file)
        try:
            self._h5 = h5py.File(self.path, "r", rdcc_nbytes=_CACHE_BYTES)
        except OSError:
            raise DataError("not a readable HDF5 file (truncated?)", file=self._file) from None
        try:
            with _reading(self._file, None):  # inner ones name the HDF5 path
                self.info = self._read_info()
                self._groups = self._check_members()
                self.imu_count, self.gaps = self._validate()
                if "initial_state" in self._groups:
                    cols = self._stream(_INITIAL)
                    assert cols is not None
                    self.info = dataclasses.replace(self.info, initial=_InitialRow.state(cols))
        except BaseException:
            self._h5.close()
            raise

    def __enter__(self) -> DatasetReader:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Close the file; the streams already read stay usable."""
        self._h5.close()

    def _require_open(self) -> None:
        if not self._h5:
            raise RuntimeError(f"{self._file} is closed")

    # IMU

    def iter_imu(self, chunk_size: int = CHUNK_ROWS) -> Iterator[ImuChunk]:
        """Yield the IMU samples in order, ``chunk_size`` at a time (the last may be shorter)."""
        if chunk_size < 1:
            raise ValueError(f"chunk_size must be positive, got {chunk_size}")
        for start in range(0, self.imu_count, chunk_size):
            yield self.read_imu(start, start + chunk_size)

    def read_imu(self, start: int = 0, stop: int | None = None) -> ImuChunk:
        """IMU samples ``start:stop`` (Python slice rules, step 1)."""
        self._require_open()
        lo, hi, _ = slice(start, stop).indices(self.imu_count)
        hi = max(lo, hi)
        g = self._h5["imu"]
        with _reading(self._file, "/imu"):
            return ImuChunk(t=g["t"][lo:hi], dtheta=g["dtheta"][lo:hi], dv=g["dv"][lo:hi])

    # streams

    @property
    def gnss(self) -> GnssStream | None:
        """GNSS fixes, or None if the data set has none."""
        cols = self._stream(_GNSS)
        if cols is None:
            return None
        return GnssStream(
            t=cols["t"],
            position=cols["position"],
            position_sigma=cols["position_sigma"],
            velocity=cols.get("velocity"),
            velocity_sigma=cols.get("velocity_sigma"),
            lever_arm_b=cols["lever_arm_b"],
        )

    @property
    def attitude_reference(self) -> AttitudeStream | None:
        """Attitude reference, or None."""
        cols = self._stream(_ATTITUDE)
        return None if cols is None else AttitudeStream(**cols)

    @property
    def zero_velocity(self) -> ZeroVelocityStream | None:
        """Zero-velocity updates, or None."""
        cols = self._stream(_ZERO_VELOCITY)
        return None if cols is None else ZeroVelocityStream(**cols)

    @property
    def fixed_position(self) -> FixedPositionStream | None:
        """Fixed-position updates, or None."""
        cols = self._stream(_FIXED_POSITION)
        return None if cols is None else FixedPositionStream(**cols)

    @property
    def truth(self) -> Truth | None:
        """Truth trajectory (loaded whole on first access), or None."""
        cols = self._stream(_TRUTH)
        return None if cols is None else Truth(**cols)

    def _stream(self, group: _Group) -> dict[str, FloatArray] | None:
        if group.name not in self._groups:
            return None
        if group.name not in self._cache:
            self._require_open()
            g = self._h5[group.name]
            with _reading(self._file, group.path):
                cols = {f.name: g[f.name][...] for f in group.fields if f.name in g}
                for name in group.attrs:  # lever_arm_b
                    cols[name] = np.asarray(g.attrs[name], dtype=np.float64)
            self._cache[group.name] = cols
        cached: dict[str, FloatArray] = self._cache[group.name]
        return cached

    # validation

    def _error(self, problem: str, field: str | None = None) -> DataError:
        return DataError(problem, file=self._file, field=field)

    def _read_info(self) -> DatasetInfo:
        a = self._h5.attrs
        if "schema_version" not in a:
            kind = a.get("kind")
            if isinstance(kind, str) and kind.startswith("flexobs"):  # another flexobs file
                raise self._error(
                    f"a {kind} file (an estimation result), not a data set; "
                    "`flexobs export` and `flexobs plot` read it",
                    "/@kind",
                )
            raise self._error("missing attribute (not a flexobs data set?)", "/@schema_version")
        schema = a["schema_version"]
        if not isinstance(schema, np.integer | int) or isinstance(schema, bool | np.bool_):
            raise self._error(f"not an integer ({schema!r})", "/@schema_version")
        if schema > SCHEMA_VERSION:
            raise self._error(
                f"written by a newer flexobs (schema {int(schema)}; this one reads up to "
                f"{SCHEMA_VERSION})",
                "/@schema_version",
            )
        if schema < 1:
            raise self._error(f"invalid schema version {int(schema)}", "/@schema_version")
        for name in _ROOT_REQUIRED_ATTRS:
            if name not in a:
                raise self._error("missing attribute", f"/@{name}")
        known = {*_ROOT_REQUIRED_ATTRS, "gravity", "seed"}
        for name in a:
            if name not in known:
                raise self._error("unknown attribute", f"/@{name}")
        frame = self._str_attr("frame")
        if frame not in _POSITION_UNITS:
            raise self._error(f"frame {frame!r}, expected 'wgs84' or 'flat'", "/@frame")
        rate = self._float_attr("imu_rate_hz")
        if not rate > 0.0:
            raise self._error(f"not positive ({rate})", "/@imu_rate_hz")
        gravity = 0.0
        if frame == "flat":
            if "gravity" not in a:
                raise self._error("missing attribute (required for a 'flat' data set)", "/@gravity")
            gravity = self._float_attr("gravity")
            if not gravity > 0.0:
                raise self._error(f"not positive ({gravity})", "/@gravity")
        elif "gravity" in a:
            raise self._error(
                "given for a 'wgs84' data set (gravity comes from the model)", "/@gravity"
            )
        seed: int | None = None
        if "seed" in a:
            raw = a["seed"]
            try:
                seed = int(raw) if isinstance(raw, np.integer | str) else None
            except ValueError:
                seed = None
            if seed is None or isinstance(raw, bool | np.bool_):
                raise self._error(f"not an integer ({raw!r})", "/@seed")
        return DatasetInfo(
            frame=frame,  # type: ignore[arg-type]  # checked above
            imu_rate_hz=rate,
            gravity=gravity,
            sensor_model=self._sensor_model(),
            truth_parameters=self._json("truth_parameters"),
            scenario_name=self._str_attr("scenario_name"),
            scenario_text=self._text("scenario"),
            seed=seed,
            flexobs_version=self._str_attr("flexobs_version"),
            schema_version=int(schema),
            initial=self._initial_v1() if schema == 1 else None,
            phases=self._json("phases"),
        )

    def _str_attr(self, name: str) -> str:
        v = self._h5.attrs[name]
        if isinstance(v, bytes):
            v = v.decode("utf-8", errors="replace")
        if not isinstance(v, str):
            raise self._error(f"not text ({v!r})", f"/@{name}")
        return v

    def _float_attr(self, name: str) -> float:
        v = self._h5.attrs[name]
        if not isinstance(v, np.floating | np.integer | float | int) or isinstance(
            v, bool | np.bool_
        ):
            raise self._error(f"not a number ({v!r})", f"/@{name}")
        x = float(v)
        if not math.isfinite(x):
            raise self._error(f"not finite ({x})", f"/@{name}")
        return x

    def _text(self, name: str) -> str:
        if name not in self._h5:
            raise self._error("missing", f"/{name}")
        ds = self._h5[name]
        if not isinstance(ds, h5py.Dataset) or ds.shape != () or ds.dtype.kind not in "OS":
            raise self._error("expected a scalar text data set", f"/{name}")
        v = ds[()]
        return v.decode("utf-8", errors="replace") if isinstance(v, bytes) else str(v)

    def _json(self, name: str) -> dict[str, Any]:
        text = self._text(name)
        try:
            value = json.loads(text)
        except json.JSONDecodeError as exc:
            raise self._error(f"not valid JSON ({exc})", f"/{name}") from None
        if not isinstance(value, dict):
            raise self._error(f"not a JSON object ({type(value).__name__})", f"/{name}")
        return value

    def _sensor_model(self) -> SensorModel:
        try:
            return SensorModel.from_mapping(self._json("imu_model"), "/imu_model")
        except DataError as exc:
            raise self._error(exc.problem, exc.field) from None

    def _initial_v1(self) -> StatedInitialState | None:
        """The initial state of a schema-1 file (JSON ``/initial``: t, position, velocity_n,
        q_nb, as simulations wrote it), or None when it states none."""
        d = self._json("initial")
        if not d:
            return None
        try:
            t = float(d["t"])
            pos, vel, q = (
                np.asarray(d[k], dtype=np.float64) for k in ("position", "velocity_n", "q_nb")
            )
        except (KeyError, TypeError, ValueError):
            raise self._error("expected t, position, velocity_n and q_nb", "/initial") from None
        ok = pos.shape == (3,) and vel.shape == (3,) and q.shape == (4,)
        if not ok or not all(np.isfinite(x).all() for x in (pos, vel, q)) or not math.isfinite(t):
            raise self._error("wrong shapes or non-finite values", "/initial")
        if abs(float(np.linalg.norm(q)) - 1.0) > QUAT_NORM_TOL:
            raise self._error("q_nb not a unit quaternion", "/initial")
        return StatedInitialState(t=t, position=pos, velocity_n=vel, q_nb=q)

    def _check_members(self) -> set[str]:
        """Check the root's members; return the names of the groups present."""
        h5 = self._h5
        known = {g.name: g for g in _GROUPS}
        if self.info.schema_version < 2:
            known.pop("initial_state")
        text = _ROOT_TEXT if self.info.schema_version >= 2 else _ROOT_TEXT_V1
        present: set[str] = set()
        for name in h5:
            if name in text:
                continue
            if name not in known:
                raise self._error("unknown member", f"/{name}")
            if not isinstance(h5[name], h5py.Group):
                raise self._error("expected a group", f"/{name}")
            present.add(name)
        if "imu" not in present:
            raise self._error("missing group", "/imu")
        return present

    def _validate(self) -> tuple[int, list[tuple[int, float, float]]]:
        """Check every group present, chunk-wise; return the IMU count and gaps."""
        frame = self.info.frame
        rate = self.info.imu_rate_hz
        imu = _Checker(_IMU, frame, self._file, rate, collect_gaps=True)
        n = self._validate_group(_IMU, imu)
        if n == 0:
            raise self._error("no IMU samples", "/imu/t")
        assert imu.t_first is not None and imu.t_last is not None
        step = 1.0 / rate
        lo, hi = imu.t_first - step, imu.t_last
        for group in _GROUPS[1:]:
            if group.name not in self._groups:
                continue
            rows = self._validate_group(group, _Checker(group, frame, self._file, rate))
            if group is _INITIAL and rows != 1:
                raise self._error(f"{rows} rows, expected 1", f"{group.path}/t")
            if group.aiding:
                span = _Checker(group, frame, self._file, rate)
                t = self._h5[group.name]["t"]
                for start in range(0, t.shape[0], CHUNK_ROWS):
                    with _reading(self._file, f"{group.path}/t"):
                        block = t[start : start + CHUNK_ROWS]
                    span.check_span(lo, hi, _SPAN_TOL_STEPS * step, block)
        return n, imu.gaps

    def _validate_group(self, group: _Group, checker: _Checker) -> int:
        g = self._h5[group.name]
        path = group.path
        fields = {f.name: f for f in group.fields}
        for name in g:
            if name not in fields:
                raise self._error("unknown member", f"{path}/{name}")
        for name in g.attrs:
            if name not in group.attrs:
                raise self._error("unknown attribute", f"{path}@{name}")
        for name in group.attrs:
            if name not in g.attrs:
                raise self._error("missing attribute", f"{path}@{name}")
        if group is _GNSS:
            lever = np.asarray(g.attrs["lever_arm_b"])
            if lever.shape != (3,) or lever.dtype.kind != "f" or not np.isfinite(lever).all():
                raise self._error(
                    f"expected 3 finite values in m, got {lever!r}", f"{path}@lever_arm_b"
                )
            if ("velocity" in g) != ("velocity_sigma" in g):
                missing = "velocity" if "velocity" not in g else "velocity_sigma"
                raise self._error(
                    "missing (velocity and velocity_sigma go together)", f"{path}/{missing}"
                )
        dsets: dict[str, Any] = {}
        n = -1
        for f in group.fields:
            field = f"{path}/{f.name}"
            if f.name not in g:
                if f.optional:
                    continue
                raise self._error("missing data set", field)
            ds = g[f.name]
            if not isinstance(ds, h5py.Dataset):
                raise self._error("expected a data set", field)
            if ds.dtype != np.float64:
                raise self._error(f"dtype {ds.dtype}, expected float64", field)
            rows = ds.shape[0] if ds.shape else -1
            shapes = [(rows,) if w == 0 else (rows, w) for w in f.widths]
            if ds.shape not in shapes:
                expect = _shape_text(f.widths, "n" if n < 0 else n)
                raise self._error(f"shape {ds.shape}, expected {expect}", field)
            if n < 0:
                n = rows
            elif rows != n:
                raise self._error(f"length {rows}, expected {n} (as {path}/t)", field)
            for attr in ds.attrs:
                if attr not in ("units", "frame"):
                    raise self._error(f"unknown attribute '{attr}'", field)
            for attr, expected in (
                ("units", f.units_for(self.info.frame)),
                ("frame", f.frame_for(self.info.frame)),
            ):
                if expected is None:
                    continue
                if attr not in ds.attrs:
                    raise self._error(f"missing attribute '{attr}' (expected {expected!r})", field)
                got = ds.attrs[attr]
                if isinstance(got, bytes):
                    got = got.decode("utf-8", errors="replace")
                if got != expected:
                    raise self._error(f"{attr} {got!r}, expected {expected!r}", field)
            dsets[f.name] = ds
        for start in range(0, n, CHUNK_ROWS):
            stop = min(start + CHUNK_ROWS, n)
            with _reading(self._file, path):
                cols = {name: ds[start:stop] for name, ds in dsets.items()}
            checker.check(cols["t"], cols)
        return n
