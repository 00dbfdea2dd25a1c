r"""Write a data set as the CSV logs a vehicle's recorder would give, in real-log shapes.

The inverse of :mod:`flexobs.datasets.importer` for rehearsing an import: a
simulated data set (whose truth is known) becomes an IMU log of rates or
increments and a GNSS log of geodetic or local positions, in the columns and
units ``docs/import.md`` describes, with the shapes real recorders produce and
the estimators must survive:

* a start-up gap: after the first IMU sample the next ``startup_gap_s``
  seconds are missing (a logger that flushes its first line, then waits for
  its file system);
* sparse GNSS: fixes kept only every ``gnss_interval_s`` seconds, except in
  ``dense_windows_s`` where every fix is kept.

A rate row at time ``t[k]`` is the mean rate over its nominal sample,
``dtheta[k] / h`` and ``dv[k] / h``, as a sampled-and-averaged output is.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from flexobs.atomic import write_text_atomic
from flexobs.datasets.data import FloatArray, GnssStream
from flexobs.datasets.h5io import DatasetReader
from flexobs.models import units


@dataclass(frozen=True)
class LogShape:
    """How the written logs differ from the data set.

    Attributes
    ----------
    form : {"rates", "increments"}
        IMU columns ``wx, ..., az`` (deg/s and m/s^2) or ``dthx, ..., dvz``
        (rad and m/s).
    startup_gap_s : float
        Seconds of IMU samples dropped after the first one (0: none).
    gnss_interval_s : float
        Keep the GNSS fixes whose time is a multiple of this (0: every fix).
    dense_windows_s : sequence of (start, end)
        Windows in which every GNSS fix is kept, s.
    """

    form: Literal["rates", "increments"] = "rates"
    startup_gap_s: float = 0.0
    gnss_interval_s: float = 0.0
    dense_windows_s: Sequence[tuple[float, float]] = ()


def kept_gnss(t: FloatArray, shape: LogShape) -> NDArray[np.bool_]:
    """Which GNSS times ``t`` (s, shape (m,)) the logs keep, as a boolean mask (m,)."""
    keep = np.ones(t.shape, dtype=bool)
    if shape.gnss_interval_s > 0.0:
        k = t / shape.gnss_interval_s
        keep = np.abs(k - np.rint(k)) < 1e-6
        for a, b in shape.dense_windows_s:
            keep |= (t >= a) & (t <= b)
    return keep


def write_logs(
    src: DatasetReader,
    imu_csv: str | os.PathLike[str],
    gnss_csv: str | os.PathLike[str] | None,
    shape: LogShape = LogShape(),  # frozen
) -> None:
    """Write the IMU (and GNSS) log of a data set, each atomically.

    Parameters
    ----------
    src : DatasetReader
        A data set in the ``"wgs84"`` frame (positions as ``lat, lon, alt``
        in deg, deg, m) or the ``"flat"`` frame (``px, py, pz``, north-east-down m).
    imu_csv, gnss_csv : path
        Files to write; ``gnss_csv`` None (or a data set without GNSS) writes none.
    shape : LogShape
    """
    h = 1.0 / src.info.imu_rate_hz
    c = src.read_imu()
    keep = np.ones(c.t.shape, dtype=bool)
    if shape.startup_gap_s > 0.0:
        keep[1:] = c.t[1:] > c.t[0] + shape.startup_gap_s - 0.5 * h
    t, dth, dv = c.t[keep], c.dtheta[keep], c.dv[keep]
    if shape.form == "rates":
        header = "t,wx,wy,wz,ax,ay,az"
        body = np.column_stack([t, dth / h / units.DEG, dv / h])
    else:
        header = "t,dthx,dthy,dthz,dvx,dvy,dvz"
        body = np.column_stack([t, dth, dv])
    write_text_atomic(imu_csv, _table(header, body))
    g = src.gnss
    if gnss_csv is not None and g is not None:
        write_text_atomic(gnss_csv, _gnss_table(g, src.info.frame, kept_gnss(g.t, shape)))


def _gnss_table(g: GnssStream, frame: str, keep: NDArray[np.bool_]) -> str:
    if frame == "wgs84":
        names = "lat,lon,alt"
        pos = np.column_stack(
            [g.position[:, 0] / units.DEG, g.position[:, 1] / units.DEG, g.position[:, 2]]
        )
    else:
        names, pos = "px,py,pz", g.position
    cols = [g.t[:, None], pos, g.position_sigma]
    header = f"t,{names},sigma_n,sigma_e,sigma_d"
    if g.velocity is not None and g.velocity_sigma is not None:
        cols += [g.velocity, g.velocity_sigma]
        header += ",vx,vy,vz,sigma_vn,sigma_ve,sigma_vd"
    return _table(header, np.column_stack(cols)[keep])


def _table(header: str, rows: FloatArray) -> str:
    lines = [header]
    lines += [",".join(f"{x:.15g}" for x in row) for row in rows]
    return "\n".join(lines) + "\n"
