"""Stated initial states (import options, data-set group, ``[initial]`` keys) and the
alignment in motion from sparse GNSS position fixes.

The lab log is a fixture at rest on a tilted plate in a flat frame, as on a shaker or a
turntable: no Earth rate to gyrocompass and no GNSS, so nothing in the data gives the
heading; the lab knows the fixture's attitude. Rates are exact (zero) plus
navigation-grade white noise (ARW 0.002 deg/sqrt(hr), VRW 10 micro-g/sqrt(Hz)), the
specific force exactly ``-C_bn g_n``.

The moving vehicle is simulated (``flexobs.datasets.simulate``): a car on WGS-84 moving
at 5-9 m/s from its first sample, turning +60, -90 and +30 deg, with GNSS positions only
(1.5 m horizontal, 3 m vertical 1-sigma, lever arm 1.3 m), navigation-grade IMU.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.datasets.h5io import open_dataset
from flexobs.datasets.initial_state import InitialStateOptions
from flexobs.errors import DataError
from flexobs.estimators import evaluation as ev
from flexobs.estimators.alignment import initial_state
from flexobs.estimators.config import load_config
from flexobs.estimators.eskf import run_eskf
from flexobs.experiments.cli import main
from flexobs.models import units
from flexobs.models.rotations import dcm_to_euler, dcm_to_rotvec, euler_to_dcm, quat_to_dcm

G = units.G0
RATE = 200.0
ATTITUDE_DEG = (2.0, -1.0, 30.0)


@pytest.fixture(scope="module")
def lab_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """120 s at rest on a plate tilted by roll 2 deg, pitch -1 deg (yaw 30 deg)."""
    folder = tmp_path_factory.mktemp("lab")
    n = round(120.0 * RATE)
    t = np.arange(1, n + 1) / RATE
    C_nb = euler_to_dcm(*np.radians(ATTITUDE_DEG))
    f_b = C_nb.T @ np.array([0.0, 0.0, -G])
    rng = np.random.default_rng(2026)
    arw = 0.002 * units.DEG_PER_SQRT_HR
    vrw = 10.0 * units.MICRO_G_PER_SQRT_HZ
    w = arw * math.sqrt(RATE) * rng.standard_normal((n, 3))
    a = f_b + vrw * math.sqrt(RATE) * rng.standard_normal((n, 3))
    path = folder / "lab.csv"
    with path.open("w") as fh:
        fh.write("t,wx,wy,wz,ax,ay,az\n")
        np.savetxt(fh, np.column_stack([t, w, a]), delimiter=",", fmt="%.12g")
    return path


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def _import(csv: Path, out: Path, capsys: pytest.CaptureFixture[str], *extra: str) -> str:
    code, _, err = _run(["import", str(csv), "-o", str(out), "--gravity", str(G), *extra], capsys)
    assert code == 0, err
    return err


def _euler_deg(q: np.ndarray) -> np.ndarray:
    return np.degrees(dcm_to_euler(quat_to_dcm(q)))


# --- a static flat-frame lab log ----------------------------------------------------------------


def test_static_flat_log_runs_from_the_stated_attitude(
    lab_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Without a stated attitude the estimator stops (no heading to be had); with the
    fixture's attitude it runs, free inertial (nothing aids it), and stays there: the
    navigation-grade noise turns the attitude by well under 0.001 deg and moves the
    velocity by a few mm/s in 2 min."""
    bare = tmp_path / "bare.h5"
    _import(lab_csv, bare, capsys)
    code, _, err = _run(["estimate", str(bare), "-o", str(tmp_path / "r0.h5")], capsys)
    assert code == 2
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "no heading to gyrocompass" in err and "--initial-attitude-deg" in err

    data = tmp_path / "stated.h5"
    _import(lab_csv, data, capsys, "--initial-attitude-deg", "2", "-1", "30")
    with open_dataset(data) as ds:
        s = ds.info.initial
        assert s is not None and s.q_nb is not None
        assert s.t == pytest.approx(0.0, abs=1e-12)
        np.testing.assert_allclose(_euler_deg(s.q_nb), ATTITUDE_DEG, atol=1e-12)
        np.testing.assert_array_equal(s.velocity_n, np.zeros(3))
        np.testing.assert_array_equal(s.position, np.zeros(3))  # the origin: no GNSS
        assert s.attitude_sigma is None and s.velocity_sigma is None
    code, out, _ = _run(["info", str(data), "--json"], capsys)
    assert code == 0
    shown = json.loads(out)["initial_state"]
    np.testing.assert_allclose(shown["attitude_deg"], ATTITUDE_DEG, atol=1e-9)
    assert shown["velocity_m_per_s"] == [0.0, 0.0, 0.0] and shown["attitude_sigma_deg"] is None
    result = tmp_path / "r.h5"
    code, out, err = _run(["estimate", str(data), "-o", str(result), "--json"], capsys)
    assert code == 0, err
    summary = json.loads(out)
    assert summary["status"] == "ok"
    assert summary["initialization"] == (
        "stated initial state at t=0.0 s: attitude from the data set, velocity from the data "
        "set, position from the data set"
    )
    with open_dataset(data) as ds:
        r = run_eskf(ds, load_config(None, {}))
        accel_bias = ds.info.sensor_model.accel_bias_total
        accel_misalignment = ds.info.sensor_model.accel.misalignment_sigma
    assert r.ok and r.nav_t[-1] == pytest.approx(120.0)
    np.testing.assert_allclose(_euler_deg(r.nav_q[-1]), ATTITUDE_DEG, atol=1e-3)
    assert np.abs(r.nav_v[-1]).max() < 0.01
    # the default sigmas of a stated state, and their growth free inertial: the tilt sigma
    # of 0.005 deg makes g * 8.7e-5 * 120 s = 0.10 m/s of north velocity sigma, with the
    # 0.02 m/s of the start, the accelerometer bias prior over 120 s and the horizontal
    # accelerometers' misalignment prior (the grade's, carried by default) times g
    np.testing.assert_allclose(np.degrees(r.nav_sigma[0, :3]), [0.005, 0.005, 0.02], rtol=0.01)
    expected = np.linalg.norm(
        [
            G * math.radians(0.005) * 120.0,
            0.02,
            accel_bias * 120.0,
            G * accel_misalignment * 120.0,
        ]
    )
    assert r.nav_sigma[-1, 3] == pytest.approx(expected, rel=0.01)


def test_configuration_overrides_the_data_set(
    lab_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Precedence, part by part: [initial] keys, then the data set, then the defaults."""
    data = tmp_path / "stated.h5"
    _import(
        lab_csv,
        data,
        capsys,
        "--initial-attitude-deg",
        "2",
        "-1",
        "30",
        "--initial-velocity",
        "0.0",
        "0.0",
        "0.0",
        "--initial-position",
        "1",
        "2",
        "-3",
        "--initial-attitude-sigma-deg",
        "1",
        "1",
        "5",
    )
    h = 1.0 / RATE
    with open_dataset(data) as ds:
        stated = initial_state(ds, load_config(None, {}), h)
        assert stated.method == "stated" and stated.index == 0
        np.testing.assert_allclose(_euler_deg(stated.q_nb), ATTITUDE_DEG, atol=1e-12)
        np.testing.assert_allclose(stated.position, [1.0, 2.0, -3.0])
        # the data set's attitude sigma; the configuration's defaults for the rest
        np.testing.assert_allclose(stated.attitude_sigma, np.radians([1.0, 1.0, 5.0]))
        np.testing.assert_allclose(stated.velocity_sigma, [0.02, 0.02, 0.02])
        over = load_config(
            None,
            {
                "initial.attitude_deg": [0.0, 0.0, 45.0],
                "initial.position": [10.0, 0.0, 0.0],
                "initial.attitude_sigma_deg": [0.1, 0.1, 0.5],
            },
        )
        mine = initial_state(ds, over, h)
        np.testing.assert_allclose(_euler_deg(mine.q_nb), [0.0, 0.0, 45.0], atol=1e-12)
        np.testing.assert_allclose(mine.position, [10.0, 0.0, 0.0])
        np.testing.assert_allclose(mine.attitude_sigma, np.radians([0.1, 0.1, 0.5]))
        assert mine.description == (
            "stated initial state at t=0.0 s: attitude from the configuration, velocity from "
            "the data set, position from the configuration"
        )
        aligned = load_config(None, {"initial.source": "align"})
        with pytest.raises(DataError, match="no heading to gyrocompass"):
            initial_state(ds, aligned, h)
    # --set on the command line: the bare log runs from the configured attitude
    bare = tmp_path / "bare.h5"
    _import(lab_csv, bare, capsys)
    code, out, err = _run(
        [
            "estimate",
            str(bare),
            "--set",
            "initial.attitude_deg=[2.0, -1.0, 30.0]",
            "-o",
            str(tmp_path / "r.h5"),
            "--json",
        ],
        capsys,
    )
    assert code == 0, err
    assert json.loads(out)["initialization"] == (
        "stated initial state at t=0.0 s: attitude from the configuration, velocity from zero, "
        "position from the origin"
    )
    with open_dataset(bare) as ds:
        with pytest.raises(DataError, match=r"states no initial state"):
            initial_state(ds, load_config(None, {"initial.source": "file"}), h)
        with pytest.raises(DataError, match=r"initial\.velocity_m_per_s: a stated velocity needs"):
            initial_state(ds, load_config(None, {"initial.velocity_m_per_s": [1, 0, 0]}), h)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--initial-attitude-deg", "200", "0", "0"], "roll 200 deg outside [-180, 180]"),
        (["--initial-attitude-deg", "0", "91", "0"], "pitch 91 deg outside [-90, 90]"),
        (["--initial-attitude-deg", "0", "0", "nan"], "not finite"),
        (["--initial-attitude-deg", "0", "0"], "expected 3 arguments"),
        (["--initial-velocity", "1", "0", "0"], "--initial-velocity needs --initial-attitude-deg"),
        (
            ["--initial-attitude-deg", "0", "0", "0", "--initial-velocity", "4000", "0", "0"],
            "a component beyond 3000 m/s",
        ),
        (
            [
                "--initial-attitude-deg",
                "0",
                "0",
                "0",
                "--initial-attitude-sigma-deg",
                "0",
                "1",
                "1",
            ],
            "each 1-sigma must lie in (0, 180]",
        ),
        (["--initial-position-sigma", "1", "1", "1"], "--initial-position-sigma needs"),
    ],
)
def test_import_option_errors(
    lab_csv: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    args: list[str],
    message: str,
) -> None:
    out = tmp_path / "x.h5"
    code, _, err = _run(
        ["import", str(lab_csv), "-o", str(out), "--gravity", str(G), *args], capsys
    )
    assert code == 2
    assert err.count("\n") == 1 and message in err, err
    assert not out.exists()


def test_import_position_errors(
    lab_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Positions are checked against the frame; WGS-84 without GNSS needs one."""
    out = tmp_path / "x.h5"
    att = ["--initial-attitude-deg", "0", "0", "0"]
    code, _, err = _run(["import", str(lab_csv), "-o", str(out), *att], capsys)
    assert code == 2 and not out.exists()
    assert err == (
        f"flexobs: error: {lab_csv}: --initial-position: a WGS-84 data set without GNSS needs "
        "the start position: give --initial-position LAT_DEG LON_DEG HEIGHT_M\n"
    )
    code, _, err = _run(
        ["import", str(lab_csv), "-o", str(out), *att, "--initial-position", "95", "10", "0"],
        capsys,
    )
    assert code == 2 and not out.exists()
    assert "--initial-position: latitude 95 deg outside [-90, 90] for a wgs84 data set" in err
    code, _, err = _run(
        ["import", str(lab_csv), "-o", str(out), *att, "--initial-position", "37.5", "127", "40"],
        capsys,
    )
    assert code == 0, err
    with open_dataset(out) as ds:
        assert ds.info.frame == "wgs84" and ds.info.initial is not None
        np.testing.assert_allclose(
            ds.info.initial.position, [math.radians(37.5), math.radians(127), 40]
        )


def test_configuration_errors() -> None:
    with pytest.raises(DataError, match=r"initial\.attitude_deg.*pitch 95\.0 deg outside"):
        load_config(None, {"initial.attitude_deg": [0.0, 95.0, 0.0]})
    with pytest.raises(DataError, match=r"initial\.attitude_deg"):
        load_config(None, {"initial.attitude_deg": [0.0, 1.0]})
    with pytest.raises(DataError, match=r"source = 'align' would ignore it"):
        load_config(None, {"initial.attitude_deg": [0, 0, 0], "initial.source": "align"})
    with pytest.raises(DataError, match=r"initial\.velocity_m_per_s.*beyond 3000 m/s"):
        load_config(None, {"initial.velocity_m_per_s": [0, 5000, 0]})


def test_first_fix_sets_the_default_position() -> None:
    """The IMU is the antenna less the lever arm turned by the attitude, moved back to the
    start of the log with the stated velocity; the fix's sigma goes with it."""
    from flexobs.datasets.data import GnssStream

    lever = np.array([1.0, 0.5, -1.5])
    gnss = GnssStream(
        t=np.array([2.0, 3.0]),
        position=np.array([[100.0, 50.0, -2.0], [104.0, 50.0, -2.0]]),
        position_sigma=np.full((2, 3), 0.3),
        lever_arm_b=lever,
    )
    opts = InitialStateOptions(attitude_deg=(0.0, 0.0, 90.0), velocity=(4.0, 0.0, 0.0))
    s = opts.resolve("flat", -0.005, gnss, "imu.csv")
    # yaw 90: body x east, y south; lever (1, 0.5, -1.5) body -> (-0.5, 1, -1.5) NED
    expected = np.array([100.0, 50.0, -2.0]) - np.array([-0.5, 1.0, -1.5]) - [4.0 * 2.005, 0, 0]
    np.testing.assert_allclose(s.position, expected, atol=1e-12)
    np.testing.assert_array_equal(s.position_sigma, [0.3, 0.3, 0.3])


# --- moving from the first sample, GNSS positions only -----------------------------------------


def _car(interval: float) -> str:
    return f"""
name = "car-sparse-fixes"
seed = 11
[earth]
model = "wgs84"
start_lat_deg = 37.46
start_lon_deg = 126.44
start_alt_m = 30.0
[mission]
initial_heading_deg = 40.0
initial_speed_m_per_s = 7.0
[[mission.segment]]
phase = "drive"
duration_s = 15.0
speed_m_per_s = 9.0
heading_change_deg = 60.0
[[mission.segment]]
phase = "drive"
duration_s = 20.0
speed_m_per_s = 5.0
heading_change_deg = -90.0
[[mission.segment]]
phase = "drive"
duration_s = 25.0
speed_m_per_s = 8.0
heading_change_deg = 30.0
[imu]
rate_hz = 400.0
[gnss]
rate_hz = {1.0 / interval}
velocity = false
position_sigma_m = [1.5, 1.5, 3.0]
lever_arm_m = [0.5, 0.2, -1.2]
"""


@pytest.mark.parametrize(
    ("interval", "heading_sigma_max_deg"),
    # the heading sigma the fit states (GNSS sigmas inflated twice, crab 3 deg); measured
    # 2.5, 6.4 and 9.2 deg with errors of 0.66, 2.75 and 2.1 deg
    [(1.0, 3.0), (5.0, 7.0), (10.0, 10.0)],
)
def test_alignment_in_motion_from_sparse_fixes(
    tmp_path: Path, interval: float, heading_sigma_max_deg: float
) -> None:
    """Moving at 5-9 m/s from the first sample with fixes 1, 5 and 10 s apart and no GNSS
    velocity: the track of the first fixes, fitted with the IMU's motion between them,
    gives the state at the first sample; every error lies within its stated sigma (the
    heading within one, the rest within three), and the filter then runs."""
    text = _car(interval)
    path = tmp_path / "car.h5"
    sm.run(sm.prepare(sc.parse(text, "car.toml"), text, seed=5), path)
    config = load_config(None, {"initial.source": "align"})
    with open_dataset(path) as src:
        assert src.gnss is not None and src.gnss.velocity is None
        h = 1.0 / src.info.imu_rate_hz
        a = initial_state(src, config, h)
        truth = src.truth
        assert truth is not None
        assert a.method == "gnss-track" and a.index == 0 and a.t == pytest.approx(0.0, abs=1e-9)
        assert f"about {interval:.1f} s apart" in a.description
        k = int(np.argmin(np.abs(truth.t - a.t)))
        err = dcm_to_rotvec(quat_to_dcm(truth.q_nb[k]) @ quat_to_dcm(a.q_nb).T)
        assert abs(err[2]) < a.attitude_sigma[2] < math.radians(heading_sigma_max_deg)
        assert np.all(np.abs(err[:2]) < 3.0 * a.attitude_sigma[:2])
        assert np.all(np.abs(truth.velocity_n[k] - a.v_n) < 3.0 * a.velocity_sigma)
        d = ev.errors("wgs84", truth, np.array([a.t]), a.position[None], a.v_n[None], a.q_nb[None])
        assert np.all(np.abs(d["position"][0]) < 3.0 * a.position_sigma)
        # the fit's correlations go to the filter: heading with the horizontal velocity
        # (the crab allowance trades one for the other)
        R = a.correlation
        assert R is not None
        np.testing.assert_allclose(np.diag(R), 1.0)
        assert np.linalg.eigvalsh(R).min() > -1e-9
        assert np.abs(R[2, 3:5]).max() > 0.5
        r = run_eskf(src, config, initial=a)
    assert r.ok, r.reason
    assert r.counts["rejected"] == {}
    e = ev.errors(r.frame, truth, r.nav_t, r.nav_position, r.nav_v, r.nav_q)
    assert np.all(np.abs(e["attitude"][-1]) < 3.0 * r.nav_sigma[-1, :3])


def test_track_too_slow_is_refused() -> None:
    """A track that never averages the speed over its fixes is refused in one line."""
    from flexobs.datasets.data import GnssStream, ImuChunk, SensorModel
    from flexobs.estimators.alignment import coarse_alignment
    from flexobs.models.earth import FlatEarth

    n = round(80.0 * RATE)
    t = np.arange(1, n + 1) / RATE
    rng = np.random.default_rng(3)
    # turning slowly on the spot: not at rest, and the fixes do not move
    dtheta = np.tile([0.0, 0.0, 0.01 / RATE], (n, 1))
    dv = np.tile([0.0, 0.0, -G / RATE], (n, 1)) + 1e-4 * rng.standard_normal((n, 3))
    tg = np.arange(1.0, 80.0, 10.0)
    gnss = GnssStream(tg, rng.normal(0.0, 1.0, (tg.size, 3)), np.full((tg.size, 3), 1.0))
    with pytest.raises(DataError, match=r"GNSS track \(positions only, 8 fixes.*never averages"):
        coarse_alignment(ImuChunk(t, dtheta, dv), gnss, "flat", FlatEarth(), SensorModel())


def test_stated_position_alone_serves_a_static_alignment(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """At rest on WGS-84 without GNSS: --initial-position alone states where, the
    estimator gyrocompasses there (the gyros read the Earth rate at that latitude)."""
    from flexobs.models.earth import Wgs84

    lat, lon, hgt = 37.46, 126.44, 30.0
    earth = Wgs84()
    n = round(120.0 * RATE)
    t = np.arange(1, n + 1) / RATE
    C_nb = euler_to_dcm(*np.radians(ATTITUDE_DEG))
    w_b = C_nb.T @ earth.earth_rate_n(math.radians(lat))
    f_b = C_nb.T @ -earth.gravity_n(math.radians(lat), hgt)
    rng = np.random.default_rng(7)
    w = w_b + 0.002 * units.DEG_PER_SQRT_HR * math.sqrt(RATE) * rng.standard_normal((n, 3))
    a = f_b + 10.0 * units.MICRO_G_PER_SQRT_HZ * math.sqrt(RATE) * rng.standard_normal((n, 3))
    csv = tmp_path / "rest.csv"
    with csv.open("w") as fh:
        fh.write("t,wx,wy,wz,ax,ay,az\n")
        np.savetxt(fh, np.column_stack([t, w, a]), delimiter=",", fmt="%.15g")
    data = tmp_path / "rest.h5"
    code, _, err = _run(
        ["import", str(csv), "-o", str(data), "--initial-position", str(lat), str(lon), "30"],
        capsys,
    )
    assert code == 0, err
    with open_dataset(data) as ds:
        s = ds.info.initial
        assert s is not None and s.q_nb is None
        a0 = initial_state(ds, load_config(None, {}), 1.0 / RATE)
    assert a0.method == "static"
    np.testing.assert_allclose(a0.position, [math.radians(lat), math.radians(lon), hgt])
    err = dcm_to_rotvec(C_nb @ quat_to_dcm(a0.q_nb).T)
    assert np.all(np.abs(err) < 3.0 * a0.attitude_sigma)
    assert a0.attitude_sigma[2] < math.radians(0.5)
