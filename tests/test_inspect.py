r"""``flexobs info`` and ``flexobs plot``: summaries, quick-look arrays against closed forms.

The test files hold a few seconds at 1 kHz of harmonic vibration, per axis ``i`` and
phase: ``f_i = a_i + A_i sin(2 pi F_i t)``, ``w_i = B_i sin(2 pi F_i t + p_i)``. The
increments are the exact integrals of these over each sample interval ``(t[k-1], t[k]]``,
so ``dv / dt`` and ``dtheta / dt`` are interval means, each a sinusoid scaled by
``sinc(pi F h) = sin(pi F h) / (pi F h)`` (h = 1 ms) and delayed by h/2. Hence, over
whole cycles (every 1-s bin holds 1000 samples, an integral number of cycles of each
integral frequency),

.. math:: \overline{f_i w_i} = \tfrac12 A_i B_i \cos p_i \, \mathrm{sinc}^2(\pi F_i h),

the constant ``a_i`` multiplying a zero-mean sinusoid drops out; the discrete sums over
whole cycles are exact, so only rounding separates the computed means from this.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from flexobs.datasets.data import (
    SCHEMA_VERSION,
    DatasetInfo,
    GnssStream,
    ImuChunk,
    SensorModel,
    Truth,
)
from flexobs.datasets.h5io import DatasetWriter, open_dataset
from flexobs.errors import DataError
from flexobs.experiments.commands import Parser, UsageError
from flexobs.experiments.commands import inspect as cmd_inspect
from flexobs.experiments.reports import quicklook
from flexobs.models import units
from flexobs.models.sensors import GyroSpec

RATE_HZ = 1000.0
H = 1.0 / RATE_HZ
SECONDS = 4
A0 = np.array([0.5, -0.3, -units.G0])  # constant specific force, m/s^2
PHASES = {"taxi": [[0.0, 2.0]], "cruise": [[2.0, 4.0]]}
# per phase and axis: frequency Hz, f amplitude m/s^2, w amplitude rad/s, phase of w rad
VIB = {
    "taxi": (np.array([50.0, 120.0, 200.0]), np.array([2.0, 1.0, 4.0]),
             np.array([0.02, 0.01, 0.03]), np.array([0.3, 1.2, -0.5])),
    "cruise": (np.array([80.0, 150.0, 230.0]), np.array([3.0, 0.5, 2.5]),
               np.array([0.01, 0.04, 0.02]), np.array([1.0, 0.0, 2.0])),
}  # fmt: skip
BETA_ARCSEC_PER_G = {"xy": 0.3, "xz": -0.2, "yx": 0.1, "yz": 0.0, "zx": 1.5, "zy": -0.7}


def _interval_integral(t0: np.ndarray, t1: np.ndarray, freq: np.ndarray, phase: Any) -> Any:
    """Integral of sin(2 pi F s + phase) over (t0, t1], per row and axis."""
    nu = 2.0 * np.pi * freq
    return (np.cos(nu * t0[:, None] + phase) - np.cos(nu * t1[:, None] + phase)) / nu


def make_imu(seconds: int = SECONDS, drop: tuple[tuple[int, int], ...] = ()) -> ImuChunk:
    """The harmonic IMU at 1 kHz; ``drop`` removes samples k in [lo, hi) (1-based) for gaps."""
    k = np.arange(1, seconds * 1000 + 1)
    t = k / RATE_HZ
    t_prev = np.concatenate([[t[0] - H], t[:-1]])
    dv = A0 * (t - t_prev)[:, None]
    dtheta = np.zeros_like(dv)
    taxi = t <= 2.0
    for name, rows in (("taxi", taxi), ("cruise", ~taxi)):
        freq, amp_f, amp_w, p = VIB[name]
        dv[rows] += amp_f * _interval_integral(t_prev[rows], t[rows], freq, 0.0)
        dtheta[rows] = amp_w * _interval_integral(t_prev[rows], t[rows], freq, p)
    keep = np.ones(k.shape, bool)
    for lo, hi in drop:
        keep &= (k < lo) | (k >= hi)
    return ImuChunk(t[keep], dtheta[keep], dv[keep])


def expected_product_mean(name: str) -> np.ndarray:
    """The closed form of the module docstring, (m/s^2)(rad/s), per axis."""
    freq, amp_f, amp_w, p = VIB[name]
    sinc = np.sinc(freq * H)  # numpy's sinc(x) = sin(pi x) / (pi x)
    return 0.5 * amp_f * amp_w * np.cos(p) * sinc**2


def make_file(
    path: Path,
    *,
    frame: str = "flat",
    aiding: bool = True,
    phases: dict[str, Any] | None = None,
    seconds: int = SECONDS,
    drop: tuple[tuple[int, int], ...] = (),
) -> Path:
    info = DatasetInfo(
        frame=frame,  # type: ignore[arg-type]
        imu_rate_hz=RATE_HZ,
        gravity=units.G0 if frame == "flat" else 0.0,
        sensor_model=SensorModel("navigation", GyroSpec(arw=1e-5)),
        truth_parameters={
            **{f"flexure_beta_{k}": v * units.ARCSEC_PER_G for k, v in BETA_ARCSEC_PER_G.items()},
            "gyro_bias": [1e-7, 0.0, 0.0],
        },
        scenario_name="harmonic-test",
        seed=1234,
        phases=PHASES if phases is None else phases,
    )
    with DatasetWriter(path, info) as w:
        w.append_imu(make_imu(seconds, drop))
        if aiding:
            tt = np.arange(0, 100 * seconds + 1) / 100.0  # truth at 100 Hz
            vel = np.tile([50.0, 0.0, -2.0], (tt.size, 1))
            if frame == "flat":
                pos = np.column_stack([50.0 * tt, 0.0 * tt, -100.0 - 2.0 * tt])
            else:  # about 37.5 N, 127 E; 50 m/s north is 50 / 6.36e6 rad/s
                pos = np.column_stack(
                    [
                        np.radians(37.5) + 50.0 * tt / 6.36e6,
                        np.radians(127.0) + 0 * tt,
                        100 + 2 * tt,
                    ]
                )
            quat = np.tile([0.0, 0.0, 0.0, 1.0], (tt.size, 1))
            w.write_truth(Truth(tt, pos, vel, quat))
            g = slice(None, None, 100)  # GNSS at 1 Hz, t = 0, 1, ..., seconds
            w.write_gnss(
                GnssStream(
                    t=tt[g],
                    position=pos[g],
                    position_sigma=np.full((tt[g].size, 3), 2.0),
                    velocity=vel[g],
                    velocity_sigma=np.full((tt[g].size, 3), 0.1),
                )
            )
    return path


@pytest.fixture(scope="module")
def flat_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_file(tmp_path_factory.mktemp("inspect") / "harmonic.h5")


def _parse(*argv: str) -> argparse.Namespace:
    parser = Parser(prog="flexobs")
    sub = parser.add_subparsers(dest="command")
    cmd_inspect.register(sub)
    return parser.parse_args(argv)


def _run(*argv: str) -> int:
    args = _parse(*argv)
    status: int = args.func(args)
    return status


# --- info -----------------------------------------------------------------------------------


def test_info_json(flat_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _run("info", str(flat_file), "--json") == 0
    s = json.loads(capsys.readouterr().out)  # stdout holds the JSON object and nothing else
    assert s["file"] == str(flat_file)
    assert (s["schema_version"], s["frame"], s["gravity"]) == (SCHEMA_VERSION, "flat", units.G0)
    assert (s["scenario_name"], s["seed"]) == ("harmonic-test", 1234)
    # duration from the start of the first interval (t[0] - 1 ms = 0) to the last t
    assert s["start_s"] == pytest.approx(0.0, abs=1e-12)
    assert s["duration_s"] == pytest.approx(4.0, rel=1e-12)
    assert s["imu"]["samples"] == 4000
    assert s["imu"]["nominal_rate_hz"] == 1000.0
    assert s["imu"]["measured_median_rate_hz"] == pytest.approx(1000.0, rel=1e-9)
    assert s["gaps"] == {
        "count": 0,
        "largest_s": None,
        "largest_from_s": None,
        "largest_to_s": None,
    }
    st = s["streams"]
    assert st["gnss_position"] == {"count": 5, "rate_hz": pytest.approx(1.0)}
    assert st["gnss_velocity"] == {"count": 5, "rate_hz": pytest.approx(1.0)}
    assert st["attitude_reference"] is None and st["zero_velocity"] is None
    assert st["fixed_position"] is None
    assert s["truth"] == {"count": 401, "rate_hz": pytest.approx(100.0)}
    flex = s["flexure_arcsec_per_g"]
    assert set(flex) == {f"beta_{k}" for k in BETA_ARCSEC_PER_G}
    for k, v in BETA_ARCSEC_PER_G.items():
        assert flex[f"beta_{k}"] == pytest.approx(v, abs=1e-12)
    assert s["imu_grade"] == "navigation"
    assert s["phases"] == {
        "taxi": {"windows": [[0.0, 2.0]], "total_s": 2.0},
        "cruise": {"windows": [[2.0, 4.0]], "total_s": 2.0},
    }


def test_info_text(flat_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _run("info", str(flat_file)) == 0
    out = capsys.readouterr().out
    for fact in (
        str(flat_file),
        "flat (gravity 9.80665 m/s^2)",
        "harmonic-test",
        "1234",
        "4 s",
        "4000 samples, nominal 1000 Hz, measured 1000 Hz",
        "gaps         none",
        "GNSS position        5 at 1 Hz",
        "attitude reference   absent",
        "truth        401 rows at 100 Hz",
        "beta_zx              1.5",
        "navigation",
        "taxi                 0-2 s",
        "cruise               2-4 s",
    ):
        assert fact in out, fact


def test_info_gaps_and_no_phases(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # samples k = 1501..1600 (t 1.501-1.600) and 2001..3300 (t 2.001-3.300) removed
    path = make_file(
        tmp_path / "gaps.h5", phases={}, seconds=5, drop=((1501, 1601), (2001, 3301)), aiding=False
    )
    assert _run("info", str(path), "--json") == 0
    s = json.loads(capsys.readouterr().out)
    assert s["gaps"]["count"] == 2
    assert s["gaps"]["largest_s"] == pytest.approx(1.301, rel=1e-9)
    assert s["gaps"]["largest_from_s"] == pytest.approx(2.0)
    assert s["gaps"]["largest_to_s"] == pytest.approx(3.301)
    assert s["imu"]["samples"] == 5000 - 100 - 1300
    assert s["duration_s"] == pytest.approx(5.0)
    assert s["imu"]["measured_median_rate_hz"] == pytest.approx(1000.0, rel=1e-9)
    assert s["truth"] is None and s["streams"]["gnss_position"] is None
    assert s["phases"] == {}
    assert _run("info", str(path)) == 0
    out = capsys.readouterr().out
    assert "gaps         2, largest 1.301 s (2 to 3.301 s)" in out
    assert "truth        absent" in out and "phases       -" in out


def test_info_wgs84(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = make_file(tmp_path / "geo.h5", frame="wgs84", seconds=2)
    assert _run("info", str(path), "--json") == 0
    s = json.loads(capsys.readouterr().out)
    assert s["frame"] == "wgs84" and s["gravity"] is None


def test_bad_files_give_the_readers_error(tmp_path: Path) -> None:
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not an HDF5 file at all")
    for argv in (("info", str(junk)), ("plot", str(junk), "-o", str(tmp_path / "x.png"))):
        with pytest.raises(DataError, match="not a readable HDF5 file"):
            _run(*argv)
    with pytest.raises(DataError, match="no such file"):
        _run("info", str(tmp_path / "missing.h5"))
    with pytest.raises(DataError, match="no such file"):
        _run("plot", str(tmp_path / "missing.h5"), "-o", str(tmp_path / "x.png"))
    assert not (tmp_path / "x.png").exists()


def test_malformed_phases_are_refused(tmp_path: Path) -> None:
    path = make_file(tmp_path / "bad.h5", phases={"cruise": [[3.0, 1.0]]}, aiding=False)
    with pytest.raises(DataError, match=r"bad\.h5: /phases/cruise: index 0: window"):
        _run("info", str(path))


# --- quick-look arrays ----------------------------------------------------------------------


def test_rectified_products_match_the_closed_form(flat_file: Path) -> None:
    with open_dataset(flat_file) as ds:
        r = quicklook.rectified_products_per_second(ds)
        small = quicklook.rectified_products_per_second(ds, chunk_size=333)
    np.testing.assert_allclose(r.t_start, [0.0, 1.0, 2.0, 3.0], atol=1e-12)
    assert r.counts.tolist() == [1000] * 4
    expected = np.vstack([expected_product_mean(n) for n in ("taxi",) * 2 + ("cruise",) * 2])
    np.testing.assert_allclose(r.mean, expected, rtol=1e-6)
    # chunk boundaries anywhere give the same sums, to rounding
    np.testing.assert_allclose(small.mean, r.mean, rtol=1e-12)
    assert small.counts.tolist() == r.counts.tolist()


def test_rectified_products_across_gaps(tmp_path: Path) -> None:
    path = make_file(tmp_path / "gaps.h5", seconds=5, drop=((1501, 1601), (2001, 3301)))
    with open_dataset(path) as ds:
        r = quicklook.rectified_products_per_second(ds)
    assert r.counts.tolist() == [1000, 900, 0, 700, 1000]
    assert np.isnan(r.mean[2]).all() and np.isfinite(r.mean[[0, 1, 3, 4]]).all()
    # whole bins away from the gaps keep the closed form
    np.testing.assert_allclose(r.mean[0], expected_product_mean("taxi"), rtol=1e-6)
    np.testing.assert_allclose(r.mean[4], expected_product_mean("cruise"), rtol=1e-6)


def test_phase_psds_peak_at_the_vibration_frequencies(flat_file: Path) -> None:
    with open_dataset(flat_file) as ds:
        psds = quicklook.phase_psds(ds)
    assert list(psds) == ["taxi", "cruise"]
    for name, p in psds.items():
        freq, amp_f, _, _ = VIB[name]
        assert p.samples == 2000
        assert p.psd_g2_per_hz.shape == (p.frequency_hz.size, 3)
        peaks = p.frequency_hz[np.argmax(p.psd_g2_per_hz, axis=0)]
        np.testing.assert_allclose(peaks, freq)
        # Parseval: the PSD integrates to the variance (A sinc / g0)^2 / 2 of each axis
        df = p.frequency_hz[1] - p.frequency_hz[0]
        variance = 0.5 * (amp_f * np.sinc(freq * H) / units.G0) ** 2
        np.testing.assert_allclose(p.psd_g2_per_hz.sum(axis=0) * df, variance, rtol=0.02)


def test_psd_cap_and_whole_run(tmp_path: Path) -> None:
    path = make_file(tmp_path / "nophase.h5", phases={}, aiding=False)
    with open_dataset(path) as ds:
        whole = quicklook.phase_psds(ds)
        capped = quicklook.phase_psds(ds, max_seconds=1.0)
    assert list(whole) == ["whole run"] and whole["whole run"].samples == 4000
    # the middle second of [0, 4] s: samples with t in (1.5, 2.5]
    assert capped["whole run"].window == pytest.approx((1.5, 2.5))
    assert capped["whole run"].samples == 1000


def test_index_search_matches_searchsorted(tmp_path: Path) -> None:
    path = make_file(tmp_path / "gaps.h5", seconds=5, drop=((1501, 1601), (2001, 3301)))
    with open_dataset(path) as ds:
        t = ds.read_imu().t  # a small file: whole-array reference
        span = quicklook.imu_span(ds)
        for time in (-1.0, 0.0, 0.0005, 0.001, 1.0, 1.55, 1.6, 1.6005, 2.5, 3.3, 3.301, 4.9999,
                     5.0, 7.0):  # fmt: skip
            got = quicklook._count_at_or_before(ds, time, span)
            assert got == np.searchsorted(t, time, side="right"), time


def test_ground_track(tmp_path: Path, flat_file: Path) -> None:
    with open_dataset(flat_file) as ds:
        track = quicklook.ground_track(ds)
    assert track.source == "truth" and track.t.size == 401
    np.testing.assert_allclose(track.horizontal[-1], [0.0, 200.0])  # east, north
    np.testing.assert_allclose(track.up[[0, -1]], [100.0, 108.0])  # up = -down
    with open_dataset(make_file(tmp_path / "none.h5", aiding=False)) as ds:
        assert quicklook.ground_track(ds).source == "none"
    with open_dataset(make_file(tmp_path / "geo.h5", frame="wgs84", seconds=2)) as ds:
        geo = quicklook.ground_track(ds)
    np.testing.assert_allclose(geo.horizontal[0], [127.0, 37.5])  # lon, lat in degrees
    np.testing.assert_allclose(geo.up[[0, -1]], [100.0, 104.0])


# --- plot -----------------------------------------------------------------------------------

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("kind", ["flat", "wgs84", "bare"])
def test_plot_writes_a_png(tmp_path: Path, kind: str, capsys: pytest.CaptureFixture[str]) -> None:
    if kind == "flat":
        path = make_file(tmp_path / "run.h5")
    elif kind == "wgs84":
        path = make_file(tmp_path / "run.h5", frame="wgs84", seconds=2)
    else:  # no truth, no GNSS, no phases
        path = make_file(tmp_path / "run.h5", aiding=False, phases={})
    out = tmp_path / "new" / "folder" / "quick.png"
    assert _run("plot", str(path), "-o", str(out), "--dpi", "60") == 0
    data = out.read_bytes()
    assert data[:8] == PNG_MAGIC
    assert str(out) in capsys.readouterr().out
    assert [p.name for p in out.parent.iterdir()] == ["quick.png"]  # no temporary left


def test_plot_output_problems(tmp_path: Path, flat_file: Path) -> None:
    with pytest.raises(UsageError, match="is a folder"):
        _run("plot", str(flat_file), "-o", str(tmp_path))
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(UsageError, match="is not a folder"):
        _run("plot", str(flat_file), "-o", str(blocker / "sub" / "q.png"))
    with pytest.raises(UsageError, match="--dpi"):
        _run("plot", str(flat_file), "-o", str(tmp_path / "q.png"), "--dpi", "0")
    with pytest.raises(UsageError):
        _run("plot", str(flat_file))  # -o is required
    assert not (tmp_path / "q.png").exists()


def test_quicklook_of_a_still_unit_draws_without_warnings(tmp_path: Path) -> None:
    """A unit at rest on WGS-84 with clean sensors: its track spans nanodegrees (full
    coordinates would need 14 digits a tick), its PSD is zero, and most of its eight phase
    windows are too short. The figure is drawn with no warning (matplotlib's layout used
    to give up on it) and says what it cannot show."""
    import warnings

    n = 4000
    t = H * np.arange(1, n + 1)
    info = DatasetInfo(
        frame="wgs84",
        imu_rate_hz=RATE_HZ,
        phases={
            "rest": [[0.0, 4.0]],
            **{f"dwell-{k}-in-phase-and-quadrature": [[0.1 * k, 0.1 * k + 0.01]] for k in range(7)},
        },
    )
    tt = np.arange(0.0, 4.001, 0.01)
    rng = np.random.default_rng(5)
    pos = np.column_stack(
        [np.full(tt.size, 0.6536), np.full(tt.size, 2.2166), np.full(tt.size, 40.0)]
    )
    pos[:, :2] += rng.normal(0.0, 1e-11, (tt.size, 2))  # millimetres of numerical jitter
    path = tmp_path / "still.h5"
    with DatasetWriter(path, info) as w:
        dv = np.tile([0.0, 0.0, -units.G0 * H], (n, 1))
        w.append_imu(ImuChunk(t, np.zeros((n, 3)), dv))
        w.write_truth(
            Truth(tt, pos, np.zeros((tt.size, 3)), np.tile([0.0, 0.0, 0.0, 1.0], (tt.size, 1)))
        )
    with open_dataset(path) as reader, warnings.catch_warnings():
        warnings.simplefilter("error")
        fig = quicklook.quicklook_figure(reader)
        quicklook.figure_png(fig)
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    # f_x and f_y are exactly zero; f_z, gravity, keeps its rounding after the mean
    assert texts.count("no vibration (PSD zero)") >= 2
    assert any(t.startswith("no PSD (too short): dwell-0") for t in texts)
