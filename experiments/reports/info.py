"""What a data-set file holds, as ``flexobs info`` prints it (and ``Dataset.summary``).

:func:`summarize` builds the JSON-ready summary of an open data set (metadata, IMU span,
rate and gaps, streams, truth, true flexure, initial state, flight phases) and
:func:`format_summary` lays it out as text.
"""

from __future__ import annotations

import math
from typing import Any, Final

import numpy as np

from flexobs.datasets.data import DatasetInfo, FloatArray
from flexobs.datasets.h5io import CHUNK_ROWS, DatasetReader
from flexobs.experiments.reports import quicklook
from flexobs.models import units
from flexobs.models.rotations import dcm_to_euler, quat_to_dcm

__all__ = ["format_summary", "summarize"]

FLEXURE_PREFIX: Final = "flexure_beta_"
"""Keys of ``truth_parameters`` holding the true ``beta_ij``, rad/(m/s^2)."""


def _rate_of(t: FloatArray) -> float | None:
    """Median rate of a stream, Hz (None with fewer than two times)."""
    if t.shape[0] < 2:
        return None
    return float(1.0 / np.median(np.diff(t)))


def _stream(t: FloatArray | None) -> dict[str, Any] | None:
    if t is None:
        return None
    return {"count": int(t.shape[0]), "rate_hz": _rate_of(t)}


def _imu_median_step(reader: DatasetReader) -> float | None:
    """Median IMU step, s: exact within a chunk, the median of chunk medians beyond."""
    medians: list[float] = []
    t_prev: float | None = None
    for chunk in reader.iter_imu(CHUNK_ROWS):
        t = chunk.t if t_prev is None else np.concatenate([[t_prev], chunk.t])
        if t.shape[0] >= 2:
            medians.append(float(np.median(np.diff(t))))
        t_prev = float(chunk.t[-1])
    return float(np.median(medians)) if medians else None


def summarize(reader: DatasetReader) -> dict[str, Any]:
    """What ``flexobs info --json`` prints: a JSON-ready summary of an open data set.

    Times in s, rates in Hz, flexure in arcsec/g. Absent streams are ``None``.
    """
    info = reader.info
    span = quicklook.imu_span(reader)
    step = _imu_median_step(reader)
    gaps = reader.gaps
    largest = max(gaps, key=lambda g: g[2] - g[1]) if gaps else None
    gnss = reader.gnss
    attitude = reader.attitude_reference
    zero_velocity = reader.zero_velocity
    fixed = reader.fixed_position
    truth = reader.truth
    betas = {
        k.removeprefix("flexure_"): float(v) / units.ARCSEC_PER_G
        for k, v in sorted(info.truth_parameters.items())
        if k.startswith(FLEXURE_PREFIX) and isinstance(v, int | float) and not isinstance(v, bool)
    }
    grade = info.sensor_model.grade or None
    phases = {
        name: {"windows": [list(w) for w in ws], "total_s": sum(e - s for s, e in ws)}
        for name, ws in quicklook.phase_windows(reader).items()
    }
    return {
        "file": str(reader.path),
        "schema_version": info.schema_version,
        "flexobs_version": info.flexobs_version,
        "frame": info.frame,
        "gravity": info.gravity if info.frame == "flat" else None,
        "scenario_name": info.scenario_name,
        "seed": info.seed,
        "start_s": span.start,
        "end_s": span.t_last,
        "duration_s": span.t_last - span.start,
        "imu": {
            "samples": reader.imu_count,
            "nominal_rate_hz": info.imu_rate_hz,
            "measured_median_rate_hz": None if step is None else 1.0 / step,
        },
        "gaps": {
            "count": len(gaps),
            "largest_s": None if largest is None else largest[2] - largest[1],
            "largest_from_s": None if largest is None else largest[1],
            "largest_to_s": None if largest is None else largest[2],
        },
        "streams": {
            "gnss_position": _stream(None if gnss is None else gnss.t),
            "gnss_velocity": _stream(None if gnss is None or gnss.velocity is None else gnss.t),
            "attitude_reference": _stream(None if attitude is None else attitude.t),
            "zero_velocity": _stream(None if zero_velocity is None else zero_velocity.t),
            "fixed_position": _stream(None if fixed is None else fixed.t),
        },
        "truth": _stream(None if truth is None else truth.t),
        "flexure_arcsec_per_g": betas or None,
        "imu_grade": grade,
        "initial_state": _initial(info),
        "phases": phases,
    }


def _initial(info: DatasetInfo) -> dict[str, Any] | None:
    """The stated initial state in user units (deg, m/s, m), or None."""
    s = info.initial
    if s is None:
        return None
    position = s.position.tolist()
    if info.frame == "wgs84":
        position = [math.degrees(position[0]), math.degrees(position[1]), position[2]]

    def sigma(x: Any, scale: float = 1.0) -> list[float] | None:
        return None if x is None else (np.asarray(x) / scale).tolist()

    return {
        "t_s": s.t,
        "attitude_deg": None
        if s.q_nb is None
        else np.degrees(dcm_to_euler(quat_to_dcm(s.q_nb))).tolist(),
        "velocity_m_per_s": s.velocity_n.tolist(),
        "position": position,
        "attitude_sigma_deg": sigma(s.attitude_sigma, units.DEG),
        "velocity_sigma_m_per_s": sigma(s.velocity_sigma),
        "position_sigma_m": sigma(s.position_sigma),
    }


def _vec(x: list[float]) -> str:
    return "(" + ", ".join(f"{v:.6g}" for v in x) + ")"


def _hz(rate: float | None) -> str:
    return "-" if rate is None else f"{rate:.6g} Hz"


_STREAM_LABELS: Final = {
    "gnss_position": "GNSS position",
    "gnss_velocity": "GNSS velocity",
    "attitude_reference": "attitude reference",
    "zero_velocity": "zero velocity",
    "fixed_position": "fixed position",
}


def format_summary(s: dict[str, Any]) -> str:
    """The text ``flexobs info`` prints for a :func:`summarize` result."""
    frame = s["frame"] if s["gravity"] is None else f"flat (gravity {s['gravity']:.6g} m/s^2)"
    imu = s["imu"]
    gaps = s["gaps"]
    lines = [
        f"file         {s['file']}",
        f"schema       {s['schema_version']} (written by flexobs {s['flexobs_version']})",
        f"frame        {frame}",
        f"scenario     {s['scenario_name'] or '-'}",
        f"seed         {'-' if s['seed'] is None else s['seed']}",
        f"duration     {s['duration_s']:.6g} s ({s['start_s']:.6g} to {s['end_s']:.6g} s)",
        f"IMU          {imu['samples']} samples, nominal {_hz(imu['nominal_rate_hz'])}, "
        f"measured {_hz(imu['measured_median_rate_hz'])} (median)",
        "gaps         none"
        if gaps["count"] == 0
        else f"gaps         {gaps['count']}, largest {gaps['largest_s']:.6g} s "
        f"({gaps['largest_from_s']:.6g} to {gaps['largest_to_s']:.6g} s)",
        "streams",
    ]
    for key, label in _STREAM_LABELS.items():
        st = s["streams"][key]
        text = "absent" if st is None else f"{st['count']} at {_hz(st['rate_hz'])}"
        lines.append(f"  {label:<20} {text}")
    truth = s["truth"]
    lines.append(
        "truth        absent"
        if truth is None
        else f"truth        {truth['count']} rows at {_hz(truth['rate_hz'])}"
    )
    betas = s["flexure_arcsec_per_g"]
    if betas:
        lines.append("true flexure [arcsec/g]")
        lines.extend(f"  {name:<20} {value:.6g}" for name, value in betas.items())
    else:
        lines.append("true flexure -")
    lines.append(f"IMU grade    {s['imu_grade'] or '-'}")
    ini = s["initial_state"]
    if ini is None:
        lines.append("initial      -")
    else:
        att = ini["attitude_deg"]
        where = "lat, lon deg, h m" if s["gravity"] is None else "NED m"
        lines.append(
            f"initial      at {ini['t_s']:.6g} s: "
            + ("no attitude" if att is None else "roll, pitch, yaw " + _vec(att) + " deg")
            + f", velocity {_vec(ini['velocity_m_per_s'])} m/s, position "
            + f"{_vec(ini['position'])} ({where})"
        )
    if s["phases"]:
        lines.append("phases")
        for name, p in s["phases"].items():
            windows = ", ".join(f"{a:.6g}-{b:.6g} s" for a, b in p["windows"])
            lines.append(f"  {name:<20} {windows} (total {p['total_s']:.6g} s)")
    else:
        lines.append("phases       -")
    return "\n".join(lines)
