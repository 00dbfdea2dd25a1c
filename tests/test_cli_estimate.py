"""``flexobs estimate``, ``export`` and ``plot`` of a result: outputs, and bad input."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from flexobs.experiments.cli import main
from flexobs.experiments.results import read_result


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("estimate") / "lab.h5"
    assert (
        main(
            [
                "simulate",
                "shaker-sine-dwell",
                "--duration",
                "70",
                "--set",
                "imu.rate_hz=1000",
                "-o",
                str(path),
            ]
        )
        == 0
    )
    return path


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_estimate_writes_a_result_and_a_json_summary(
    data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    result = tmp_path / "r.h5"
    code, out, err = _run(["estimate", str(data), "--smooth", "-o", str(result), "--json"], capsys)
    assert code == 0, err
    s = json.loads(out)
    assert s["status"] == "ok"
    assert s["parameters"]["beta_xy"]["unit"] == "arcsec/g"
    assert s["parameters"]["gyro_bias_x"]["unit"] == "deg/hr"
    assert s["parameters"]["accel_bias_z"]["unit"] == "micro-g"
    for row in s["parameters"].values():
        assert row["sigma"] > 0 and "true" in row
    m = s["metrics"]
    assert m["filter"]["rms_position_error_m"] < 0.1
    assert m["smoothed"]["rms_tilt_error_arcsec"] < m["filter"]["rms_tilt_error_arcsec"] * 1.5
    r = read_result(result)
    assert r.attrs["status"] == "ok" and r.attrs["dataset"]["scenario"] == "shaker-sine-dwell"
    # the blocks the navigation grade calls for, written out as run
    assert r.attrs["config"]["filter"]["states"] == [
        "gyro_bias_gm",
        "accel_bias_gm",
        "beta",
        "gyro_scale_factor",
        "gyro_misalignment",
        "accel_scale_factor",
        "accel_misalignment",
        "accel_g2_sensitivity",
        "accel_cross_coupling",
    ]
    assert r.nav["t"].size == 7000 and r.smoothed is not None
    assert set(r.innovations) == {"attitude", "fixed_position", "zero_velocity"}
    # NIS per stream is stored for every innovation
    for inn in r.innovations.values():
        assert inn["nis"].shape == inn["t"].shape == inn["accepted"].shape

    csv_path = tmp_path / "nav.csv"
    code, _, err = _run(["export", str(result), "--csv", str(csv_path)], capsys)
    assert code == 0, err
    with csv_path.open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 7000
    assert float(rows[-1]["yaw_deg"]) == pytest.approx(30.0, abs=0.01)  # the lab's heading
    assert float(rows[-1]["latitude_deg"]) == pytest.approx(37.4563, abs=1e-6)
    assert float(rows[-1]["sigma_attitude_d_deg"]) > 0

    png = tmp_path / "r.png"
    code, _, err = _run(["plot", str(result), "-o", str(png)], capsys)
    assert code == 0, err
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_configuration_errors_name_the_file_and_key(
    data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[filter]\nnav_rate_hz = 100.0\nstatez = ['beta']\n")
    code, _, err = _run(
        ["estimate", str(data), "--config", str(cfg), "-o", str(tmp_path / "x.h5")], capsys
    )
    assert code == 2
    assert err.count("\n") == 1 and str(cfg) in err and "filter.statez" in err
    assert "Traceback" not in err
    code, _, err = _run(
        ["estimate", str(data), "--set", "filter.states=['bogus']", "-o", str(tmp_path / "x.h5")],
        capsys,
    )
    assert code == 2 and "bogus" in err and err.count("\n") == 1
    # 1000 Hz over 300 Hz is not a whole number of samples per navigation interval
    code, _, err = _run(
        ["estimate", str(data), "--set", "filter.nav_rate_hz=300", "-o", str(tmp_path / "x.h5")],
        capsys,
    )
    assert code == 2 and "filter.nav_rate_hz" in err
    code, _, err = _run(
        [
            "estimate",
            str(data),
            "--set",
            "noise.beta_arcsec_per_g=-1",
            "-o",
            str(tmp_path / "x.h5"),
        ],
        capsys,
    )
    assert code == 2 and "noise.beta_arcsec_per_g" in err
    assert not (tmp_path / "x.h5").exists()


def test_bad_data_files_give_one_line_and_no_output(
    data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "x.h5"
    code, _, err = _run(["estimate", str(tmp_path / "missing.h5"), "-o", str(out)], capsys)
    assert code == 2 and "missing.h5" in err and err.count("\n") == 1
    # a NaN sample and a decreasing time, each named by the reader with its row
    for field, row, value in (("dtheta", 123, np.nan), ("t", 500, 0.1)):
        bad = tmp_path / f"bad-{field}.h5"
        bad.write_bytes(data.read_bytes())
        with h5py.File(bad, "r+") as f:
            ds = f["imu"][field]
            v = ds[row]
            ds[row] = np.full_like(v, value) if np.ndim(v) else value
        code, _, err = _run(["estimate", str(bad), "-o", str(out)], capsys)
        assert code == 2, err
        assert str(bad) in err and f"/imu/{field}" in err and str(row) in err
        assert err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


def test_watchdog_stops_a_diverging_run_with_its_reason(
    data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    result = tmp_path / "r.h5"
    code, out, _ = _run(
        [
            "estimate",
            str(data),
            "-o",
            str(result),
            "--json",
            "--set",
            "watchdog.max_attitude_sigma_deg=0.001",
        ],
        capsys,
    )
    assert code == 1
    s = json.loads(out)
    assert s["status"] == "failed" and "attitude 1-sigma" in s["reason"]
    # the solution up to the stop is kept, marked failed
    r = read_result(result)
    assert r.attrs["status"] == "failed" and r.nav["t"].size > 0
    # a failed result exports and plots; asked for a smoothed solution, it says why not
    code, out, err = _run(["export", str(result), "--csv", str(tmp_path / "n.csv")], capsys)
    assert code == 0, err
    assert len((tmp_path / "n.csv").read_text().splitlines()) == r.nav["t"].size + 1
    code, out, err = _run(
        ["export", str(result), "--csv", str(tmp_path / "s.csv"), "--smoothed"], capsys
    )
    assert code == 2 and err.count("\n") == 1
    assert (
        "no smoothed solution (estimate it with --smooth or smooth=True; this run failed: diverged"
        in err
    )
    code, _, err = _run(["plot", str(result), "-o", str(tmp_path / "r.png")], capsys)
    assert code == 0 and (tmp_path / "r.png").stat().st_size > 0, err
    # read as a data set, it is named for what it is
    code, _, err = _run(["info", str(result)], capsys)
    assert code == 2 and err.count("\n") == 1
    assert "/@kind: a flexobs-estimate file (an estimation result), not a data set" in err


def test_gaps_are_bridged_and_reported(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A static log with 0.5 s of samples missing: bridged, counted, the run goes on."""
    rate, h = 200.0, 1.0 / 200.0
    t = h * np.arange(1, 12001)
    keep = (t < 30.0) | (t >= 30.5)
    g = 9.80665
    rng = np.random.default_rng(3)
    dth = rng.normal(0.0, 1e-7, (t.size, 3))
    dv = np.column_stack([np.zeros_like(t), np.zeros_like(t), np.full_like(t, -g)]) * h
    dv += rng.normal(0.0, 1e-6, dv.shape)
    imu = tmp_path / "imu.csv"
    with imu.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "dthx", "dthy", "dthz", "dvx", "dvy", "dvz"])
        for row in np.column_stack([t, dth, dv])[keep]:
            w.writerow([f"{x:.12g}" for x in row])
    gnss = tmp_path / "gnss.csv"
    with gnss.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "px", "py", "pz", "vx", "vy", "vz"])
        for k in range(1, 61):
            w.writerow([float(k), 0, 0, 0, 0, 0, 0])
    data = tmp_path / "gap.h5"
    code, _, err = _run(
        [
            "import",
            str(imu),
            "--gnss",
            str(gnss),
            "-o",
            str(data),
            "--gravity",
            str(g),
            "--gnss-sigma-m",
            "0.5",
            "--rate-hz",
            str(rate),
            "--increments-after-gap",
            "step",  # the rows of the gap were lost
        ],
        capsys,
    )
    assert code == 0, err
    # flat frame, never moving: no heading to align to, so start from the known state
    from flexobs.datasets.h5io import open_dataset
    from flexobs.estimators.alignment import InitialState
    from flexobs.estimators.config import load_config
    from flexobs.estimators.eskf import run_eskf

    init = InitialState(
        0,
        0.0,
        np.zeros(3),
        np.zeros(3),
        np.array([0.0, 0.0, 0.0, 1.0]),
        np.full(3, 1e-4),
        np.full(3, 0.01),
        np.full(3, 0.5),
        "known",
    )
    with open_dataset(data) as src:
        assert len(src.gaps) == 1
        r = run_eskf(src, load_config(None, {}), initial=init)
    assert r.ok, r.reason
    assert r.counts["gaps"] == 1 and r.counts["bridged_samples"] == 100
    assert r.nav_t[-1] == pytest.approx(60.0)
    # the bridged samples add their noise to the heading (unobservable here): 100 samples
    # of (1 deg/s * 5 ms)^2
    k = np.searchsorted(r.nav_t, [29.99, 30.51])
    added = r.nav_sigma[k[1], 2] ** 2 - r.nav_sigma[k[0], 2] ** 2
    assert added == pytest.approx(100 * (np.radians(1.0) * h) ** 2, rel=0.05)


def test_static_alignment_on_wgs84_data(
    data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The lab log's first minute at rest: levelling and gyrocompassing, then the filter."""
    result = tmp_path / "r.h5"
    code, out, err = _run(
        ["estimate", str(data), "--set", "initial.source='align'", "-o", str(result), "--json"],
        capsys,
    )
    assert code == 0, err
    s = json.loads(out)
    assert s["status"] == "ok"
    assert s["initialization"].startswith("coarse alignment: static")
    # navigation-grade gyrocompassing over 60 s: heading to a few hundredths of a degree,
    # inside the 0.2 deg the alignment states
    assert s["metrics"]["filter"]["rms_heading_error_arcsec"] < 0.2 * 3600
    r = read_result(result)
    e, sig = r.errors["nav"], r.nav["sigma"]
    assert np.all(np.abs(e["attitude"][:, 2]) < 3 * sig[-e["t"].size :, 2])


def _copy_with(src: Path, dst: Path, **streams: object) -> Path:
    """``src`` with some aiding streams replaced (None: left out)."""
    from flexobs.datasets.h5io import DatasetWriter, open_dataset

    with open_dataset(src) as ds, DatasetWriter(dst, ds.info) as w:
        for c in ds.iter_imu():
            w.append_imu(c)
        current = {
            "gnss": ds.gnss,
            "attitude_reference": ds.attitude_reference,
            "zero_velocity": ds.zero_velocity,
            "fixed_position": ds.fixed_position,
        }
        current.update(streams)
        for name, stream in current.items():
            if stream is not None:
                getattr(w, f"write_{name}")(stream)
        if ds.truth is not None:
            w.write_truth(ds.truth)
    return dst


@pytest.mark.parametrize("case", ["empty GNSS", "one GNSS fix", "empty zero velocity"])
def test_odd_but_valid_streams_go_through_every_command(
    case: str, data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Streams the format allows but no simulation writes: each command reads them."""
    from flexobs.datasets.data import GnssStream, ZeroVelocityStream
    from flexobs.datasets.h5io import open_dataset

    with open_dataset(data) as ds:
        fixed = ds.fixed_position
        zv = ds.zero_velocity
    assert fixed is not None and zv is not None
    if case == "empty zero velocity":
        empty = ZeroVelocityStream(zv.t[:0], zv.sigma[:0])
        odd = _copy_with(data, tmp_path / "odd.h5", zero_velocity=empty)
    else:
        k = slice(0, 0) if case == "empty GNSS" else slice(5, 6)
        gnss = GnssStream(fixed.t[k], fixed.position[k], np.full((len(fixed.t[k]), 3), 0.5))
        odd = _copy_with(data, tmp_path / "odd.h5", gnss=gnss)
    result = tmp_path / "r.h5"
    for argv in (
        ["info", str(odd)],
        ["plot", str(odd), "-o", str(tmp_path / "d.png")],
        ["estimate", str(odd), "-o", str(result)],
        ["export", str(result), "--csv", str(tmp_path / "r.csv")],
        ["plot", str(result), "-o", str(tmp_path / "r.png")],
    ):
        code, _, err = _run(argv, capsys)
        assert code == 0 and "Traceback" not in err, (argv, err)
    assert read_result(result).attrs["status"] == "ok"
