"""Scenarios and `flexobs simulate`: validation, determinism, the physics of the data sets."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.datasets.h5io import open_dataset
from flexobs.errors import DataError
from flexobs.models import closed_forms, units
from flexobs.models.earth import FlatEarth
from flexobs.models.flexure import FlexureCoefficients
from flexobs.models.rotations import quat_conjugate, quat_multiply, quat_to_rotvec
from flexobs.models.strapdown import Mechanization, NavState, navigation_increments
from flexobs.models.vibration import HarmonicMotion

MINIMAL = """
name = "minimal"
[mission]
[[mission.segment]]
phase = "rest"
duration_s = 2.0
"""


def _flexobs(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "flexobs", *args], capture_output=True, text=True, timeout=600
    )


def test_every_builtin_loads_and_shows_round_trip() -> None:
    names = sc.builtin_names()
    assert {
        "paper-system-sinusoidal",
        "shaker-sine-dwell",
        "flight-vibration",
        "flight-vibration-outage",
    } <= set(names)
    for name in names:
        scn, text = sc.load(name)
        assert scn.name == name
        assert sc.parse(text, name) == scn  # extends resolves to the same scenario
    outage, _ = sc.load("flight-vibration-outage")
    base, _ = sc.load("flight-vibration")
    assert outage.mission == base.mission and outage.gnss is not None
    assert outage.gnss.outages_s and not (base.gnss and base.gnss.outages_s)
    assert 35 * 60 <= base.duration_s <= 45 * 60  # "about 40 minutes"


@pytest.mark.parametrize(
    ("text", "field", "problem"),
    [
        (MINIMAL + "bogus = 1\n", "bogus", "unknown key"),
        ('name = "x"\n', "mission", "missing key"),
        (MINIMAL + "[imu]\nrate_hz = 'fast'\n", "imu.rate_hz", "valid number"),
        (MINIMAL + "[imu]\nrate_hz = 10.0\n", "imu.rate_hz", "greater than or equal"),
        (
            MINIMAL + "[gnss]\nposition_sigma_m = [1.0, -1.0, 1.0]\n",
            "gnss.position_sigma_m",
            "greater than",
        ),
        (MINIMAL + "[imu]\ngrade = 'military'\n", "imu.grade", "Input should be"),
        (
            MINIMAL + "[[vibration.random]]\nphases = ['cruise']\npsd_hz = [10.0, 100.0]\n"
            "psd_g2_per_hz = [0.01, 0.01]\n",
            None,
            "unknown phase 'cruise'",
        ),
        (
            MINIMAL + "[[vibration.random]]\nphases = ['rest']\npsd_hz = [100.0, 10.0]\n"
            "psd_g2_per_hz = [0.01, 0.01]\n",
            "vibration.random[0]",
            "must increase",
        ),
        (
            MINIMAL + "[imu.flexure_arcsec_per_g]\nbeta_xx = 1.0\n",
            "imu.flexure_arcsec_per_g.beta_xx",
            "",
        ),
        ("name = \n", None, "not valid TOML"),
    ],
)
def test_bad_scenarios_name_the_file_and_key(
    tmp_path: Path, text: str, field: str | None, problem: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(DataError) as exc:
        sc.load(str(path))
    message = str(exc.value)
    assert message.startswith(str(path)) and "\n" not in message
    if field:
        assert field in message
    assert problem in message


def test_overrides_and_extends(tmp_path: Path) -> None:
    scn, _ = sc.load("paper-system-sinusoidal", dict([sc.parse_override("imu.rate_hz=2400")]))
    assert scn.imu.rate_hz == 2400.0
    with pytest.raises(DataError, match="expected key=value"):
        sc.parse_override("imu.rate_hz")
    child = tmp_path / "child.toml"
    child.write_text(
        'extends = "paper-system-sinusoidal"\nname = "child"\n[imu]\nrate_hz = 960.0\n'
    )
    scn, _ = sc.load(str(child))
    assert scn.name == "child" and scn.imu.rate_hz == 960.0 and scn.vibration.sine
    loop = tmp_path / "loop.toml"
    loop.write_text(f'extends = "{loop}"\nname = "loop"\n')
    with pytest.raises(DataError, match="circular"):
        sc.load(str(loop))
    with pytest.raises(DataError, match="no built-in scenario"):
        sc.load("no-such-scenario")


def _simulate(
    tmp_path: Path,
    name: str,
    duration: float,
    seed: int | None = None,
    overrides: dict[str, object] | None = None,
) -> Path:
    scn, text = sc.load(name, overrides)
    out = tmp_path / f"{name}-{seed}-{duration}.h5"
    sm.run(sm.prepare(scn, text, seed=seed, duration=duration), out)
    return out


def test_same_seed_same_bytes(tmp_path: Path) -> None:
    a = _simulate(tmp_path / "a", "shaker-sine-dwell", 62.0)
    b = _simulate(tmp_path / "b", "shaker-sine-dwell", 62.0)
    c = _simulate(tmp_path / "c", "shaker-sine-dwell", 62.0, seed=99)
    digest = [hashlib.sha256(p.read_bytes()).hexdigest() for p in (a, b, c)]
    assert digest[0] == digest[1] != digest[2]


def test_paper_sinusoidal_data_set_drifts_as_the_closed_form(tmp_path: Path) -> None:
    """Integrate the flexed gyros of the data set; compare with eq. (30) (all terms)."""
    path = _simulate(tmp_path, "paper-system-sinusoidal", 10.0)
    with open_dataset(path) as r:
        imu = r.read_imu()
        info, truth = r.info, r.truth
    assert truth is not None
    h = 1 / info.imu_rate_hz
    per = 48
    nav = navigation_increments(imu.dtheta, imu.dv, per)
    init = info.initial
    assert init is not None and init.q_nb is not None
    mech = Mechanization(
        FlatEarth(info.gravity),
        per * h,
        NavState(init.position, init.velocity_n, init.q_nb),
        h,
    )
    _, _, quat = mech.run(nav)
    # navigation epochs every 10 ms coincide with the 100 Hz truth
    t_nav = per * h * np.arange(1, nav.phi.shape[0] + 1)
    idx = np.rint(t_nav * 100.0).astype(int)
    assert np.abs(truth.t[idx] - t_nav).max() < 1e-9
    err = quat_to_rotvec(quat_multiply(quat_conjugate(truth.q_nb[idx]), quat))
    drift = np.polyfit(t_nav, err, 1)[0]
    eps = 100 * units.ARCSEC
    motion = HarmonicMotion.coning(
        eps, eps, 60.0, accel_mean=[0.0, 0.0, -units.G0], accel_amplitude=2 * units.G0
    )
    beta = FlexureCoefficients.uniform_arcsec_per_g(0.3)
    expected = closed_forms.harmonic_flexure_drift(beta, motion).total
    assert drift[0] == pytest.approx(expected[0], rel=0.01)
    assert drift[2] == pytest.approx(expected[2], rel=0.01)
    assert abs(drift[0]) / units.DEG_PER_HR == pytest.approx(0.0548, abs=0.001)


def test_flight_data_set_streams_phases_and_outages(tmp_path: Path) -> None:
    path = _simulate(
        tmp_path, "flight-vibration-outage", 12.0, overrides={"gnss.outages_s": [[3.0, 6.0]]}
    )
    with open_dataset(path) as r:
        assert r.imu_count == 24000
        assert r.info.frame == "wgs84" and r.info.phases["ground-idle"][0] == [0.0, 120.0]
        gnss = r.gnss
        assert gnss is not None and gnss.velocity is not None
        assert not np.any((gnss.t >= 3.0) & (gnss.t <= 6.0)) and gnss.t.size == 8
        assert r.truth is not None and r.truth.t[-1] == pytest.approx(12.0)
        tp = r.info.truth_parameters
        # the true beta of the scenario, stored in SI
        assert tp["flexure_beta_yx"] == pytest.approx(0.9 * units.ARCSEC_PER_G, rel=1e-12)
        assert tp["flexure_beta_zx"] == pytest.approx(-0.7 * units.ARCSEC_PER_G, rel=1e-12)
        assert r.info.sensor_model.grade == "navigation"


def test_simulate_command(tmp_path: Path) -> None:
    out = tmp_path / "run.h5"
    proc = _flexobs(
        "simulate",
        "paper-system-sinusoidal",
        "-o",
        str(out),
        "--duration",
        "1",
        "--seed",
        "5",
        "--set",
        "imu.rate_hz=2400",
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count("\n") == 1 and "2400 samples" in proc.stdout
    bad = _flexobs("simulate", "paper-system-sinusoidal", "-o", str(out), "--duration", "1e6")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
    assert "--duration" in bad.stderr and "Traceback" not in bad.stderr
    listing = _flexobs("scenarios")
    assert listing.returncode == 0 and "flight-vibration" in listing.stdout
    shown = _flexobs("scenarios", "--show", "shaker-sine-dwell")
    assert sc.parse(shown.stdout, "shown") == sc.load("shaker-sine-dwell")[0]


def test_streams_have_no_duplicate_times_across_chunks(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Truth and aiding times stay strictly increasing where IMU chunks meet."""
    # chunks of 0.41 s end on truth times: with rounding that differs at the two ends
    # of a chunk, 1 in 20 such boundaries would repeat a time
    monkeypatch.setattr(sm, "CHUNK", 820)
    path = _simulate(tmp_path, "shaker-sine-dwell", 30.0)
    with open_dataset(path) as r:
        assert r.truth is not None and np.all(np.diff(r.truth.t) > 0)
        assert r.truth.t.size == 3001
        assert r.fixed_position is not None and r.fixed_position.t.size == 300


@pytest.mark.slow
def test_noise_free_flight_vibration_round_trip(tmp_path: Path) -> None:
    """Ten minutes of flight-vibration (idle, taxi, take-off, climb), error-free IMU.

    The reference mechanization gives the truth back to the floor of its
    sample-level coning and sculling under vibration up to the 2 kHz sample
    rate: measured 2.2e-8 rad, 6.6e-5 m/s and 1.2 cm (the first seven minutes
    of the same data at 8 kHz: 2.4e-9 rad, 2e-6 m/s; the mission without
    vibration: 2e-10 rad, 4e-7 m/s, test_truth_and_strapdown). Bounds: the
    measured floor times 3.
    """
    from flexobs.models import earth
    from flexobs.models.earth import Wgs84

    zero = {
        f"imu.flexure_arcsec_per_g.beta_{ij}": 0.0 for ij in ("xy", "xz", "yx", "yz", "zx", "zy")
    }
    path = _simulate(
        tmp_path,
        "flight-vibration",
        300.0,
        overrides={"imu.grade": "perfect", "imu.quantization": False, **zero},
    )
    with open_dataset(path) as r:
        imu, info, truth = r.read_imu(), r.info, r.truth
    assert truth is not None
    h, per = 1 / info.imu_rate_hz, 20
    nav = navigation_increments(imu.dtheta, imu.dv, per)
    init = info.initial
    assert init is not None and init.q_nb is not None
    mech = Mechanization(
        Wgs84(),
        per * h,
        NavState(init.position, init.velocity_n, init.q_nb),
        h,
    )
    pos, vel, quat = mech.run(nav)
    t_nav = per * h * np.arange(1, nav.phi.shape[0] + 1)
    idx = np.rint(t_nav * 100.0).astype(int)
    att = quat_to_rotvec(quat_multiply(quat_conjugate(truth.q_nb[idx]), quat))
    R_N, R_E = earth.radii(truth.position[idx, 0])
    scale = np.stack([R_N, R_E * np.cos(truth.position[idx, 0]), np.ones_like(R_N)], axis=1)
    assert np.abs(att).max() < 7e-8
    assert np.abs(vel - truth.velocity_n[idx]).max() < 2e-4
    assert np.abs((pos - truth.position[idx]) * scale).max() < 4e-2


def test_few_nodes_per_knot_interval_suffice() -> None:
    """With the quadrature cut at the spline knots, the integrands are polynomials there.

    Take-off vibration of flight-vibration: 3 nodes per knot interval against 9,
    per sample and summed over 2 s (the flexure regressor's rectified part, and the
    accelerometers' products ``w_i w_j`` and ``f_i f_j`` likewise; ``f_i f_j`` is of
    twice the spline's degree, and three nodes miss about 1e-9 of its integral over
    the 2 s, 1e-7 micro-g through a ``K2`` of 20 micro-g/g^2; the rate change comes
    from the sample edges, not the nodes).
    """
    scn, text = sc.load("flight-vibration")
    sim = sm.prepare(scn, text)
    assert sim.nodes == sm.RANDOM_NODES and sim.pieces == 4
    h = sim.h
    t_end = 520.0 + h * np.arange(1, 4001)
    used = sim.truth.increments(t_end, h, sim.nodes, sim.pieces)
    more = sim.truth.increments(t_end, h, 9, sim.pieces)
    for a, b, tol in zip(used, more, (1e-13, 1e-12, 1e-10, 1e-10, 1e-7, 1e-13), strict=True):
        assert np.abs(a - b).max() < tol * np.abs(b).max()
        assert np.abs((a - b).sum(axis=0)).max() < 10 * tol * np.abs(b).max()


def test_imu_and_truth_do_not_depend_on_the_chunk_size(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The IMU, truth and GNSS streams of a seed are the same numbers for any chunk size.

    Increments place their nodes by index, vibration comes in fixed noise
    blocks, the sensor model carries its states and the GNSS noise is drawn
    per epoch in epoch order, so the cut between chunks leaves no trace.
    """
    runs = []
    for chunk in (sm.CHUNK, 7001, 2048):
        monkeypatch.setattr(sm, "CHUNK", chunk)
        path = _simulate(tmp_path / str(chunk), "flight-vibration", 20.0)
        with open_dataset(path) as r:
            imu, truth, gnss = r.read_imu(), r.truth, r.gnss
        assert truth is not None and gnss is not None and gnss.velocity is not None
        runs.append(
            (imu.dtheta, imu.dv, truth.position, truth.velocity_n, truth.q_nb, gnss.position,
             gnss.velocity)
        )  # fmt: skip
    for other in runs[1:]:
        for a, b in zip(runs[0], other, strict=True):
            assert np.array_equal(a, b)
