"""CSV import: unit and frame conversions, one-line errors with file, column and line, warnings.

The logs are built here from a simple analytic motion at 200 Hz: 2 s at rest, then 8 s of
turning and accelerating, with navigation-grade magnitudes (the Earth's rate at 45 deg
latitude on a level block, tenths of rad/s and m/s^2 of motion). Expected values are the
conversions written out by hand: ``dtheta[k] = w[k] (t[k] - t[k-1])`` with the first
interval, and one after a gap, one nominal step, deg -> rad by pi/180, g -> m/s^2 by
9.80665, flu -> frd by negating y and z, enu -> ned by ``(y, x, -z)``.
"""

from __future__ import annotations

import argparse
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from flexobs.datasets.h5io import open_dataset
from flexobs.datasets.importer import (
    ImportOptions,
    import_logs,
    nominal_rate_hz,
    read_gnss_csv,
    stated_sensor_model,
)
from flexobs.errors import DataError
from flexobs.experiments.commands import Parser, UsageError
from flexobs.experiments.commands import import_ as cmd_import
from flexobs.models import units
from flexobs.models.earth import OMEGA_IE

RATE_HZ = 200.0
N = 2000  # 10 s
G = units.G0
LAT = math.radians(45.0)
W_EARTH = OMEGA_IE * np.array([math.cos(LAT), 0.0, -math.sin(LAT)])  # level, facing north


def motion(n: int = N) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times (s), body rates w (rad/s) and specific force f (m/s^2), frd, of the test log."""
    t = np.arange(1, n + 1) / RATE_HZ
    s = np.clip(t - 2.0, 0.0, None)  # at rest for the first 2 s
    on = (t > 2.0).astype(float)
    w = W_EARTH + on[:, None] * np.stack(
        (0.1 * np.sin(np.pi * s), 0.05 * np.sin(0.5 * np.pi * s), 0.2 * np.sin(0.25 * np.pi * s)),
        axis=1,
    )
    f = np.array([0.0, 0.0, -G]) + on[:, None] * np.stack(
        (0.5 * np.sin(0.5 * np.pi * s), 0.3 * np.sin(np.pi * s), 0.2 * np.sin(0.2 * np.pi * s)),
        axis=1,
    )
    return t, w, f


def write_csv(path: Path, columns: dict[str, np.ndarray], order: list[str] | None = None) -> Path:
    names = order or list(columns)
    data = np.column_stack([columns[c] for c in names])
    np.savetxt(path, data, delimiter=",", header=",".join(names), comments="", fmt="%.17g")
    return path


def rate_columns(t: np.ndarray, w: np.ndarray, f: np.ndarray) -> dict[str, np.ndarray]:
    cols = {"t": t}
    cols.update({f"w{a}": w[:, i] for i, a in enumerate("xyz")})
    cols.update({f"a{a}": f[:, i] for i, a in enumerate("xyz")})
    return cols


def increment_columns(t: np.ndarray, dth: np.ndarray, dv: np.ndarray) -> dict[str, np.ndarray]:
    cols = {"t": t}
    cols.update({f"dth{a}": dth[:, i] for i, a in enumerate("xyz")})
    cols.update({f"dv{a}": dv[:, i] for i, a in enumerate("xyz")})
    return cols


def expected_increments() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t, w, f = motion()
    dt = np.diff(t, prepend=t[0] - 1.0 / RATE_HZ)
    return t, w * dt[:, None], f * dt[:, None]


def read(path: Path) -> tuple[object, np.ndarray, np.ndarray, np.ndarray]:
    with open_dataset(path) as ds:
        chunk = ds.read_imu()
        return ds.info, chunk.t, chunk.dtheta, chunk.dv


FLAT = ImportOptions(gravity=G)


@pytest.fixture
def imu_csv(tmp_path: Path) -> Path:
    return write_csv(tmp_path / "imu.csv", rate_columns(*motion()))


# --- conversions --------------------------------------------------------------------------------


def test_rates_in_si_become_increments(imu_csv: Path, tmp_path: Path) -> None:
    out = tmp_path / "run.h5"
    summary = import_logs(imu_csv, out, options=FLAT)
    assert summary.warnings == ()
    info, t, dth, dv = read(out)
    t_ref, dth_ref, dv_ref = expected_increments()
    np.testing.assert_array_equal(t, t_ref)
    np.testing.assert_allclose(dth, dth_ref, rtol=1e-9, atol=1e-18)
    np.testing.assert_allclose(dv, dv_ref, rtol=1e-9, atol=1e-15)
    assert info.frame == "flat" and info.gravity == G  # type: ignore[attr-defined]
    assert info.imu_rate_hz == RATE_HZ  # type: ignore[attr-defined]
    assert info.scenario_name == "import" and info.seed is None  # type: ignore[attr-defined]
    assert info.sensor_model.grade == "navigation"  # type: ignore[attr-defined]
    described = tomllib.loads(info.scenario_text)  # type: ignore[attr-defined]
    assert described["import"]["imu"]["file"] == str(imu_csv)
    assert described["import"]["imu"]["form"] == "rates"
    assert described["import"]["gravity"] == G
    assert summary.samples == N and summary.rate_hz == RATE_HZ
    assert math.isclose(summary.duration, 10.0)


def test_deg_per_s_and_g_in_any_column_order(tmp_path: Path) -> None:
    t, w, f = motion()
    cols = rate_columns(t, w / units.DEG, f / G)
    path = write_csv(tmp_path / "imu.csv", cols, ["az", "wy", "t", "ax", "wz", "ay", "wx"])
    out = tmp_path / "run.h5"
    summary = import_logs(
        path, out, options=ImportOptions(gravity=G, gyro_unit="deg/s", accel_unit="g")
    )
    assert summary.warnings == ()
    _, _, dth, dv = read(out)
    _, dth_ref, dv_ref = expected_increments()
    np.testing.assert_allclose(dth, dth_ref, rtol=1e-9, atol=1e-18)
    np.testing.assert_allclose(dv, dv_ref, rtol=1e-9, atol=1e-15)


def test_increments_in_deg_and_g_seconds_from_flu(tmp_path: Path) -> None:
    t, dth, dv = expected_increments()
    flu = np.array([1.0, -1.0, -1.0])
    path = write_csv(
        tmp_path / "imu.csv", increment_columns(t, dth * flu / units.DEG, dv * flu / G)
    )
    out = tmp_path / "run.h5"
    options = ImportOptions(gravity=G, gyro_unit="deg", accel_unit="g", body_frame="flu")
    summary = import_logs(path, out, options=options)
    assert summary.warnings == () and summary.form == "increments"
    _, t_out, dth_out, dv_out = read(out)
    np.testing.assert_array_equal(t_out, t)
    np.testing.assert_allclose(dth_out, dth, rtol=1e-12, atol=1e-20)
    np.testing.assert_allclose(dv_out, dv, rtol=1e-12, atol=1e-17)


def test_flu_rates_flip_y_and_z(tmp_path: Path) -> None:
    t, w, f = motion()
    flu = np.array([1.0, -1.0, -1.0])
    path = write_csv(tmp_path / "imu.csv", rate_columns(t, w * flu, f * flu))
    out = tmp_path / "run.h5"
    import_logs(path, out, options=ImportOptions(gravity=G, body_frame="flu"))
    _, _, dth, dv = read(out)
    _, dth_ref, dv_ref = expected_increments()
    np.testing.assert_allclose(dth, dth_ref, rtol=1e-9, atol=1e-18)
    np.testing.assert_allclose(dv, dv_ref, rtol=1e-9, atol=1e-15)


def test_first_interval_is_the_median_step_and_rate_option(imu_csv: Path, tmp_path: Path) -> None:
    out = tmp_path / "run.h5"
    summary = import_logs(imu_csv, out, options=ImportOptions(gravity=G, rate_hz=199.0))
    _, w, _ = motion(1)
    _, _, dth, _ = read(out)
    np.testing.assert_allclose(dth[0], w[0] / RATE_HZ, rtol=1e-9)  # median step, not 1/199
    assert summary.rate_hz == 199.0 and summary.warnings == ()


def test_nominal_rate_rounding() -> None:
    assert nominal_rate_hz(1 / 200.0 * (1 + 1e-6)) == 200.0
    assert nominal_rate_hz(1 / 1024.0) == 1024.0
    assert nominal_rate_hz(1 / 12.5) == 12.5


def test_blocks_give_the_same_file_and_comments_count_as_lines(
    imu_csv: Path, tmp_path: Path
) -> None:
    big, small = tmp_path / "big.h5", tmp_path / "small.h5"
    import_logs(imu_csv, big, options=FLAT)
    import_logs(imu_csv, small, options=FLAT, block_bytes=1000)
    assert big.read_bytes() == small.read_bytes()
    # comment and blank lines are skipped but counted: the bad cell is on physical line 9
    lines = imu_csv.read_text().splitlines()
    text = "# logger v2\n\n" + "\n".join([*lines[:5], "# note", "0.03,x,0,0,0,0,-9.8"]) + "\n"
    bad = tmp_path / "commented.csv"
    bad.write_text(text)
    with pytest.raises(DataError, match=r"commented\.csv: column wx: line 9: not a number"):
        import_logs(bad, tmp_path / "x.h5", options=FLAT)


def test_sensor_model_grade_and_overrides() -> None:
    model = stated_sensor_model("tactical", gyro_arw_deg_per_sqrt_hr=0.05, accel_bias_micro_g=200.0)
    assert model.grade == "tactical"
    assert model.overrides == ("gyro_arw", "accel_bias_sigma")
    assert math.isclose(model.gyro.arw, 0.05 * math.pi / 180 / 60)
    assert math.isclose(model.accel.bias_sigma, 200e-6 * G)
    assert math.isclose(model.gyro.bias_sigma, 1.0 * math.pi / 180 / 3600)  # preset


def test_grade_stored_in_the_data_set(imu_csv: Path, tmp_path: Path) -> None:
    out = tmp_path / "run.h5"
    import_logs(imu_csv, out, options=ImportOptions(gravity=G, imu_grade="industrial"))
    info, *_ = read(out)
    assert info.sensor_model == stated_sensor_model("industrial")  # type: ignore[attr-defined]


# --- GNSS ---------------------------------------------------------------------------------------


def gnss_truth() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.arange(0.0, 10.0 + 1e-9, 1.0)
    p_ned = np.stack((3.0 * t, 1.0 + 0.5 * t, -2.0 - 0.1 * t), axis=1)
    v_ned = np.tile([3.0, 0.5, -0.1], (t.shape[0], 1))
    return t, p_ned, v_ned


def test_gnss_ned_and_enu_give_the_same_stream(imu_csv: Path, tmp_path: Path) -> None:
    t, p, v = gnss_truth()
    ned = {"t": t, "px": p[:, 0], "py": p[:, 1], "pz": p[:, 2]}
    ned.update({"vx": v[:, 0], "vy": v[:, 1], "vz": v[:, 2]})
    ned.update({"sigma_n": np.full_like(t, 1.5), "sigma_e": np.full_like(t, 1.6)})
    ned.update({"sigma_d": np.full_like(t, 3.0)})
    enu = dict(ned, px=p[:, 1], py=p[:, 0], pz=-p[:, 2], vx=v[:, 1], vy=v[:, 0], vz=-v[:, 2])
    streams = []
    for name, cols, frame in (("ned", ned, "ned"), ("enu", enu, "enu")):
        path = write_csv(tmp_path / f"gnss_{name}.csv", cols)
        out = tmp_path / f"{name}.h5"
        options = ImportOptions(gravity=G, gnss_frame=frame, lever_arm_b=(0.5, 0.0, -1.0))
        summary = import_logs(imu_csv, out, path, options)
        assert summary.gnss_fixes == t.shape[0] and summary.gnss_velocity
        with open_dataset(out) as ds:
            assert ds.info.frame == "flat"
            streams.append(ds.gnss)
    for g in streams:
        assert g is not None and g.velocity is not None and g.velocity_sigma is not None
        np.testing.assert_allclose(g.position, p, rtol=1e-15)
        np.testing.assert_allclose(g.velocity, v, rtol=1e-15)
        np.testing.assert_array_equal(g.position_sigma[0], [1.5, 1.6, 3.0])
        np.testing.assert_array_equal(g.velocity_sigma, 0.1)  # the default
        np.testing.assert_array_equal(g.lever_arm_b, [0.5, 0.0, -1.0])


def test_gnss_lat_lon_is_wgs84_in_rad(imu_csv: Path, tmp_path: Path) -> None:
    t = np.arange(0.0, 10.5, 0.5)
    lat, lon, alt = 45.0 + 1e-5 * t, -122.5 + 2e-5 * t, 120.0 + 0.1 * t
    path = write_csv(tmp_path / "gnss.csv", {"t": t, "lat": lat, "lon": lon, "alt": alt})
    out = tmp_path / "run.h5"
    summary = import_logs(imu_csv, out, path, ImportOptions(gnss_sigma_m=3.0))
    assert summary.frame == "wgs84"
    with open_dataset(out) as ds:
        assert ds.info.frame == "wgs84" and ds.info.gravity == 0.0
        g = ds.gnss
    assert g is not None and g.velocity is None
    np.testing.assert_allclose(g.position[:, 0], np.radians(lat), rtol=1e-15)
    np.testing.assert_allclose(g.position[:, 1], np.radians(lon), rtol=1e-15)
    np.testing.assert_allclose(g.position[:, 2], alt, rtol=1e-15)
    np.testing.assert_array_equal(g.position_sigma, 3.0)


def test_read_gnss_csv_alone(tmp_path: Path) -> None:
    t, p, _ = gnss_truth()
    path = write_csv(tmp_path / "g.csv", {"t": t, "px": p[:, 0], "py": p[:, 1], "pz": p[:, 2]})
    log = read_gnss_csv(path, ImportOptions(gravity=9.8))
    assert log.frame == "flat" and log.lines.tolist() == list(range(2, 2 + t.shape[0]))


# --- bad input ----------------------------------------------------------------------------------


def _imu_text() -> list[str]:
    t, w, f = motion(400)
    rows = [",".join(f"{x:.17g}" for x in r) for r in np.column_stack((t, w, f))]
    return ["t,wx,wy,wz,ax,ay,az", *rows]


def _edit(row: int, column: int, value: str) -> list[str]:
    """The IMU log with the cell at physical line ``row`` (1-based), column ``column`` set."""
    lines = _imu_text()
    cells = lines[row - 1].split(",")
    cells[column] = value
    lines[row - 1] = ",".join(cells)
    return lines


def _t_of(row: int) -> str:
    return _imu_text()[row - 1].split(",")[0]


BAD_IMU = {
    "non-numeric": (_edit(120, 3, "abc"), r"column wz: line 120: not a number \('abc'\)"),
    "empty cell": (_edit(30, 5, ""), r"column ay: line 30: empty cell"),
    "nan": (_edit(57, 4, "nan"), r"column ax: line 57: not finite \(nan\)"),
    "inf": (_edit(300, 6, "-inf"), r"column az: line 300: not finite \(-inf\)"),
    "cells": (
        [*_imu_text()[:10], "0.5,1,2", *_imu_text()[10:]],
        r"line 11: 3 cells, expected 7",
    ),
    "missing column": (
        [ln.rsplit(",", 1)[0] for ln in _imu_text()],
        r"column az: line 1: missing",
    ),
    "unknown column": (
        [_imu_text()[0] + ",temp,status", *(ln + ",20,0" for ln in _imu_text()[1:])],
        r"columns temp, status: line 1: unknown .*--ignore-column",
    ),
    "both kinds": (
        [_imu_text()[0] + ",dthx", *(ln + ",0" for ln in _imu_text()[1:])],
        r"columns wx, wy, wz, ax, ay, az, dthx: line 1: both rates",
    ),
    "duplicate time": (_edit(200, 0, _t_of(199)), r"column t: line 200: duplicate time"),
    "decreasing time": (
        _edit(201, 0, "0.5"),
        r"column t: line 201: time 0.5 s goes back from .* \(line 200\)",
    ),
    "empty file": ([], r"empty file \(no header line\)"),
    "blank file": (["", "  ", "# only a comment"], r"empty file \(no header line\)"),
    "header only": (_imu_text()[:1], r"line 1: no data rows \(header only\)"),
}


@pytest.mark.parametrize("case", list(BAD_IMU))
@pytest.mark.parametrize("block_bytes", [1 << 20, 700])
def test_bad_imu_log_names_file_column_and_line(
    case: str, block_bytes: int, tmp_path: Path
) -> None:
    lines, message = BAD_IMU[case]
    path = tmp_path / "imu.csv"
    path.write_text("".join(ln + "\n" for ln in lines))
    out = tmp_path / "run.h5"
    with pytest.raises(DataError, match=r"^" + str(path).replace(".", r"\.") + ": " + message):
        import_logs(path, out, options=FLAT, block_bytes=block_bytes)
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["imu.csv"]  # no temporary left


def test_failed_import_leaves_an_existing_target_unchanged(tmp_path: Path) -> None:
    path = tmp_path / "imu.csv"
    path.write_text("".join(ln + "\n" for ln in _edit(350, 2, "nan")))
    out = tmp_path / "run.h5"
    out.write_bytes(b"old contents")
    with pytest.raises(DataError, match="line 350"):
        import_logs(path, out, options=FLAT, block_bytes=700)  # fails after writing blocks
    assert out.read_bytes() == b"old contents"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["imu.csv", "run.h5"]


def test_gnss_outside_imu_span(imu_csv: Path, tmp_path: Path) -> None:
    t, p, _ = gnss_truth()
    t = t.copy()
    t[-1] = 12.0
    gnss = write_csv(tmp_path / "gnss.csv", {"t": t, "px": p[:, 0], "py": p[:, 1], "pz": p[:, 2]})
    out = tmp_path / "run.h5"
    out.write_bytes(b"old")
    with pytest.raises(
        DataError,
        match=r"gnss\.csv: column t: line 12: time 12\.0 s outside the IMU span \[0\.0, 10\.0\]",
    ):
        import_logs(imu_csv, out, gnss, FLAT)
    assert out.read_bytes() == b"old"


def test_local_gnss_needs_gravity(imu_csv: Path, tmp_path: Path) -> None:
    t, p, _ = gnss_truth()
    gnss = write_csv(tmp_path / "gnss.csv", {"t": t, "px": p[:, 0], "py": p[:, 1], "pz": p[:, 2]})
    with pytest.raises(
        DataError, match=r"gnss\.csv: columns px, py, pz: line 1: .*give its gravity with --gravity"
    ):
        import_logs(imu_csv, tmp_path / "run.h5", gnss)
    assert not (tmp_path / "run.h5").exists()


@pytest.mark.parametrize(
    ("cols", "options", "message"),
    [
        ({"lat": 91.0}, ImportOptions(), r"column lat: line 4: 91\.0 outside \[-90, 90\] deg"),
        (
            {"sigma_n": 1.0, "sigma_e": -1.0, "sigma_d": 1.0},
            ImportOptions(),
            r"column sigma_e: line 4: sigma not positive \(-1\.0\)",
        ),
        ({}, ImportOptions(gravity=G), r"columns lat, lon, alt: line 1: --gravity is for local"),
        (
            {},
            ImportOptions(gnss_frame="enu"),
            r"columns lat, lon, alt: line 1: --gnss-frame enu is for local",
        ),
        ({"vx": "drop"}, ImportOptions(), r"columns vy, vz: line 1: missing"),
        ({"sigma_vn": 0.1}, ImportOptions(), r"columns sigma_ve, sigma_vd: line 1: missing"),
    ],
)
def test_bad_gnss_logs(
    cols: dict[str, object], options: ImportOptions, message: str, tmp_path: Path
) -> None:
    t = np.arange(0.0, 5.0)
    base: dict[str, np.ndarray] = {
        "t": t,
        "lat": np.full_like(t, 45.0),
        "lon": np.full_like(t, 7.0),
        "alt": np.full_like(t, 100.0),
    }
    if "vx" in cols:
        base["vx"] = np.zeros_like(t)
    for name, value in cols.items():
        if name in base and isinstance(value, float):
            base[name][2] = value
        elif isinstance(value, float):
            base[name] = np.full_like(t, 1.0)
            base[name][2] = value
    path = write_csv(tmp_path / "gnss.csv", base)
    with pytest.raises(DataError, match=r"gnss\.csv: " + message):
        read_gnss_csv(path, options)


def test_unit_option_must_fit_the_form(tmp_path: Path) -> None:
    t, dth, dv = expected_increments()
    path = write_csv(tmp_path / "imu.csv", increment_columns(t, dth, dv))
    with pytest.raises(DataError, match=r"imu\.csv: --gyro-unit: 'deg/s' does not fit increments"):
        import_logs(path, tmp_path / "run.h5", options=ImportOptions(gravity=G, gyro_unit="deg/s"))


def test_ignored_columns(tmp_path: Path) -> None:
    lines = _imu_text()
    path = tmp_path / "imu.csv"
    path.write_text(
        "".join(ln + "\n" for ln in [lines[0] + ",Temp", *(ln + ",21.5" for ln in lines[1:])])
    )
    summary = import_logs(
        path, tmp_path / "run.h5", options=ImportOptions(gravity=G, ignore_columns=("temp",))
    )
    assert summary.samples == 400


# --- warnings -----------------------------------------------------------------------------------


def test_specific_force_in_g_read_as_m_per_s2_warns(tmp_path: Path) -> None:
    t, w, f = motion()
    path = write_csv(tmp_path / "imu.csv", rate_columns(t, w, f / G))
    summary = import_logs(path, tmp_path / "run.h5", options=FLAT)
    assert len(summary.warnings) == 1
    assert "specific force looks like g: use --accel-unit g" in summary.warnings[0]


def test_specific_force_in_m_per_s2_read_as_g_warns(imu_csv: Path, tmp_path: Path) -> None:
    summary = import_logs(imu_csv, tmp_path / "run.h5", options=ImportOptions(accel_unit="g"))
    assert any("use --accel-unit m/s2" in w for w in summary.warnings)


def test_resting_deg_per_s_read_as_rad_per_s_warns(tmp_path: Path) -> None:
    t, w, f = motion(400)  # the resting part only: the Earth's rate, in deg/s
    path = write_csv(tmp_path / "imu.csv", rate_columns(t, w / units.DEG, f))
    summary = import_logs(path, tmp_path / "run.h5", options=FLAT)
    assert len(summary.warnings) == 1
    assert "rates look like deg/s: use --gyro-unit deg/s" in summary.warnings[0]
    # a consumer-grade bias could read that much at rest: no warning then
    consumer = ImportOptions(gravity=G, imu_grade="consumer")
    assert import_logs(path, tmp_path / "run2.h5", options=consumer).warnings == ()


def test_fast_deg_per_s_read_as_rad_per_s_warns(tmp_path: Path) -> None:
    t, w, f = motion()
    w = w.copy()
    w[t > 5.0, 2] = 0.6  # 34 deg/s for 5 s, written in deg/s
    path = write_csv(tmp_path / "imu.csv", rate_columns(t, w / units.DEG, f))
    options = ImportOptions(gravity=G, imu_grade="consumer")  # silences the resting rule
    summary = import_logs(path, tmp_path / "run.h5", options=options)
    assert len(summary.warnings) == 1
    assert "rates look like deg/s: use --gyro-unit deg/s" in summary.warnings[0]
    assert "first at line 1002" in summary.warnings[0]


def test_gaps_are_reported_not_refused(tmp_path: Path) -> None:
    t, w, f = motion()
    keep = np.ones(N, dtype=bool)
    keep[500:503] = False  # a 4-step interval
    keep[1000:1010] = False  # an 11-step interval
    path = write_csv(tmp_path / "imu.csv", rate_columns(t[keep], w[keep], f[keep]))
    out = tmp_path / "run.h5"
    summary = import_logs(path, out, options=FLAT)
    assert summary.gaps == 2 and math.isclose(summary.largest_gap, 11 / RATE_HZ)
    assert len(summary.warnings) == 1 and "2 gaps" in summary.warnings[0]
    assert "ending at line 999" in summary.warnings[0]
    with open_dataset(out) as ds:
        assert len(ds.gaps) == 2
        dth = ds.read_imu().dtheta
    # the rate after a gap covers one step; the rest of the gap stays a gap
    k = 1000 - 3
    np.testing.assert_allclose(dth[k], w[1010] / RATE_HZ, rtol=1e-9)
    np.testing.assert_allclose(dth[k - 1], w[999] / RATE_HZ, rtol=1e-9)


# --- the command line ---------------------------------------------------------------------------


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = Parser(prog="flexobs")
    cmd_import.register(parser.add_subparsers(dest="command"))
    return parser.parse_args(["import", *argv])


def test_cli_run_prints_summary_and_no_warnings(
    imu_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    t, p, _ = gnss_truth()
    cols = {"t": t, "px": p[:, 1], "py": p[:, 0], "pz": -p[:, 2]}
    gnss = write_csv(tmp_path / "gnss.csv", cols)
    out = tmp_path / "run.h5"
    gnss_options = ["--gnss", str(gnss), "--gnss-frame", "enu", "--lever-arm", "0.1", "0", "-0.3"]
    model = ["--imu-grade", "tactical", "--gyro-arw", "0.05"]
    args = _parse([str(imu_csv), *gnss_options, "--gravity", "9.80665", "-o", str(out), *model])
    assert args.func(args) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    assert captured.out.count("\n") == 1
    assert "2000 IMU samples" in captured.out and "10.0 s at 200.0 Hz" in captured.out
    assert "GNSS 11 fixes" in captured.out and "frame flat" in captured.out
    with open_dataset(out) as ds:
        assert ds.info.sensor_model.grade == "tactical"
        assert ds.info.sensor_model.overrides == ("gyro_arw",)
        assert ds.gnss is not None
        np.testing.assert_allclose(ds.gnss.position, p)
        np.testing.assert_array_equal(ds.gnss.lever_arm_b, [0.1, 0.0, -0.3])


def test_cli_warnings_go_to_stderr(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    t, w, f = motion()
    path = write_csv(tmp_path / "imu.csv", rate_columns(t, w, f / G))
    args = _parse([str(path), "-o", str(tmp_path / "run.h5"), "--gravity", "9.8"])
    assert cmd_import.run(args) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("flexobs: warning: ")
    assert "--accel-unit g" in err[0]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--gyro-arw", "-1"], "--gyro-arw"),
        (["--gyro-unit", "furlong"], "--gyro-unit"),
        (["--gravity", "0"], "--gravity"),
        (["--lever-arm", "1", "2"], "--lever-arm"),
        (["--gnss-frame", "enu"], "--gnss-frame needs --gnss"),
    ],
)
def test_cli_bad_options_are_usage_errors(
    imu_csv: Path, tmp_path: Path, argv: list[str], message: str
) -> None:
    with pytest.raises(UsageError, match=message):
        args = _parse([str(imu_csv), "-o", str(tmp_path / "run.h5"), *argv])
        cmd_import.run(args)
    assert not (tmp_path / "run.h5").exists()


def test_cli_refuses_to_overwrite_its_input(imu_csv: Path) -> None:
    args = _parse([str(imu_csv), "-o", str(imu_csv)])
    with pytest.raises(UsageError, match="input file"):
        cmd_import.run(args)


# --- rate inference and gaps --------------------------------------------------------------------


def vehicle_times(seed: int = 11) -> np.ndarray:
    """A 100 Hz logger's clock: a 1.9 s start-up gap after the first sample, two gaps of
    0.5 s and 3 s later, and 0.5 ms of timing jitter (1-sigma) on every stamp."""
    rng = np.random.default_rng(seed)
    k = np.arange(0, 6001)
    k = k[(k == 0) | (k >= 191)]  # 1.9 s between the first two samples
    k = k[(k < 2000) | (k >= 2050)]
    k = k[(k < 4000) | (k >= 4300)]
    return 1.0 + k / 100.0 + rng.normal(0.0, 5e-4, k.shape[0])


def test_start_up_gap_and_jitter_do_not_set_the_rate(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    t = vehicle_times()
    w = np.tile([1e-3, -2e-3, 0.05], (t.shape[0], 1))
    f = np.tile([0.3, 0.0, -G], (t.shape[0], 1))
    path = write_csv(tmp_path / "imu.csv", rate_columns(t, w, f))
    out = tmp_path / "run.h5"
    summary = import_logs(path, out, options=FLAT)
    assert summary.rate_hz == 100.0
    assert summary.gaps == 3 and summary.largest_gap == float(np.diff(t).max())
    start, gaps = summary.warnings
    assert "starts with a gap" in start and "between its first two samples (line 3)" in start
    assert "3 gaps longer than 1.5 nominal steps" in gaps
    # the sample after each gap holds one regular step of rate; the first row one too
    described = tomllib.loads(open_dataset(out).info.scenario_text)
    step = described["import"]["imu"]["step_s"]
    assert step == pytest.approx(0.01, rel=1e-4)  # jitter averaged over 5700 steps
    _, t_out, dth, dv = read(out)
    np.testing.assert_array_equal(t_out, t)
    dt = np.diff(t, prepend=np.nan)
    covered = np.where(np.isnan(dt) | (dt > 0.015), step, dt)
    np.testing.assert_allclose(dth, w * covered[:, None], rtol=1e-12)
    np.testing.assert_allclose(dv, f * covered[:, None], rtol=1e-12)
    # the data set lists the three gaps, and `flexobs info` shows the nominal 100 Hz
    from flexobs.experiments.cli import main

    assert main(["info", str(out), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["imu"]["nominal_rate_hz"] == 100.0
    assert s["imu"]["measured_median_rate_hz"] == pytest.approx(100.0, rel=1e-3)
    assert s["gaps"]["count"] == 3
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "nominal 100 Hz, measured 99.9" in text or "nominal 100 Hz, measured 100" in text


def test_rate_option_does_not_change_the_measured_step(imu_csv: Path, tmp_path: Path) -> None:
    import_logs(imu_csv, tmp_path / "a.h5", options=FLAT)
    summary = import_logs(imu_csv, tmp_path / "b.h5", options=ImportOptions(gravity=G, rate_hz=170))
    assert summary.rate_hz == 170.0
    assert (
        len(summary.warnings) == 1 and "--rate-hz 170.0 but the regular step" in summary.warnings[0]
    )
    np.testing.assert_array_equal(read(tmp_path / "a.h5")[2], read(tmp_path / "b.h5")[2])


def test_quantized_clock_gives_the_mean_step(tmp_path: Path) -> None:
    """128 Hz stamped in whole milliseconds: steps of 7 and 8 ms, median 8 ms (125 Hz)."""
    t = np.floor(1000.0 * np.arange(1, 1281) / 128.0) / 1000.0
    w = np.zeros((t.shape[0], 3))
    f = np.tile([0.0, 0.0, -G], (t.shape[0], 1))
    summary = import_logs(
        write_csv(tmp_path / "imu.csv", rate_columns(t, w, f)), tmp_path / "run.h5", options=FLAT
    )
    assert summary.rate_hz == 128.0 and summary.warnings == ()


def test_a_rate_that_changes_within_the_log_is_reported(tmp_path: Path) -> None:
    """The rows of the probed start at 200 Hz, the rest of the log at 50 Hz."""
    t = np.concatenate([np.arange(1, 70001) / 200.0, 350.0 + np.arange(1, 80001) / 50.0])
    w = np.zeros((t.shape[0], 3))
    f = np.tile([0.0, 0.0, -G], (t.shape[0], 1))
    path = write_csv(tmp_path / "imu.csv", rate_columns(t, w, f))
    summary = import_logs(path, tmp_path / "run.h5", options=FLAT)
    assert summary.rate_hz == 200.0
    assert any("only 69999 of 149999 steps" in w for w in summary.warnings)


def test_increments_after_a_gap_cover_it_or_one_step(tmp_path: Path) -> None:
    t, dth, dv = expected_increments()
    keep = np.ones(N, dtype=bool)
    keep[1:40] = False  # a start-up gap of 40 steps
    keep[1000:1010] = False  # 11 steps
    # an accumulating counter read late: the row after a gap holds the whole gap
    cum_th, cum_v = np.cumsum(dth, axis=0)[keep], np.cumsum(dv, axis=0)[keep]
    acc_th = np.diff(cum_th, axis=0, prepend=np.zeros((1, 3)))
    acc_v = np.diff(cum_v, axis=0, prepend=np.zeros((1, 3)))
    path = write_csv(tmp_path / "acc.csv", increment_columns(t[keep], acc_th, acc_v))
    summary = import_logs(path, tmp_path / "acc.h5", options=FLAT)
    assert summary.gaps == 2 and summary.samples == N
    assert any("spread evenly over it" in w for w in summary.warnings)
    assert not any("hold about" in w for w in summary.warnings)
    with open_dataset(tmp_path / "acc.h5") as ds:
        assert ds.gaps == []  # the whole interval is covered
        c = ds.read_imu()
    np.testing.assert_allclose(c.t, t, rtol=0, atol=1e-12)  # evenly spaced across each gap
    np.testing.assert_allclose(c.dtheta.sum(axis=0), dth.sum(axis=0), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(c.dv.sum(axis=0), dv.sum(axis=0), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(c.dv[1:41], np.tile(acc_v[1] / 40, (40, 1)), rtol=1e-12)
    # lost rows: each kept row holds its own step, the gaps stay for the estimators
    path = write_csv(tmp_path / "lost.csv", increment_columns(t[keep], dth[keep], dv[keep]))
    options = ImportOptions(gravity=G, increments_after_gap="step")
    summary = import_logs(path, tmp_path / "lost.h5", options=options)
    assert summary.samples == int(keep.sum())
    assert any("estimators bridge the rest" in w for w in summary.warnings)
    with open_dataset(tmp_path / "lost.h5") as ds:
        assert [g[0] for g in ds.gaps] == [1, 1000 - 39]
        np.testing.assert_array_equal(ds.read_imu().dv, dv[keep])
    assert not any("hold about" in w for w in summary.warnings)
    # each log read the other way says which way it looks
    summary = import_logs(path, tmp_path / "x.h5", options=FLAT)
    assert summary.warnings[-1].endswith(
        "2 of the velocity increments after gaps (first at line 3) hold about one step's "
        "worth, as if the rows of the gap were lost: use --increments-after-gap step"
    )
    summary = import_logs(tmp_path / "acc.csv", tmp_path / "x.h5", options=options)
    assert "hold about the whole gap's worth" in summary.warnings[-1]
    assert "use --increments-after-gap cover" in summary.warnings[-1]


def test_an_increment_over_a_long_gap_is_spread_in_bounded_pieces(tmp_path: Path) -> None:
    """A counter read after 2000 s at 100 Hz: 200 000 samples, made 65536 at a time."""
    h = 0.01
    t = np.concatenate([h * np.arange(1, 101), 1.0 + 2000.0 + h * np.arange(0, 100)])
    dv = np.tile([0.0, 0.0, -G * h], (t.shape[0], 1))
    dv[100] *= 200000.0  # the row after the gap covers its 200 000 steps
    dth = np.tile([1e-7, 0.0, 0.0], (t.shape[0], 1))
    dth[100] *= 200000.0
    path = write_csv(tmp_path / "imu.csv", increment_columns(t, dth, dv))
    summary = import_logs(path, tmp_path / "run.h5", options=FLAT)
    assert summary.samples == 100 + 200000 + 99 and summary.gaps == 1
    with open_dataset(tmp_path / "run.h5") as ds:
        assert ds.gaps == [] and ds.imu_count == summary.samples
        c = ds.read_imu()
    assert c.t[100 + 199999] == t[100]  # the spread ends at the row's own time
    np.testing.assert_allclose(np.diff(c.t[99 : 100 + 200000]), h, rtol=1e-6)
    # the sums of 200 000 equal shares, to their rounding
    np.testing.assert_allclose(c.dv.sum(axis=0), dv.sum(axis=0), rtol=1e-10)
    np.testing.assert_allclose(c.dtheta.sum(axis=0), dth.sum(axis=0), rtol=1e-10)
    np.testing.assert_array_equal(c.dv[150], dv[100] / 200000)
