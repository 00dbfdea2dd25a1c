"""Residual attitude drift (``flexobs drift``, ``docs/drift.md``).

A static IMU on a shaker at a surveyed place (WGS-84, so Earth rate), aided by a fixed
position and an attitude reference at 10 Hz: sine dwells along x, y and z (each with the
fixture's rocking about the same axis, in phase, so ``f_i w_i`` rectifies) teach the
filter beta; from 27 s all three axes vibrate together, and two windows of that stretch
are free inertial. The IMU is navigation grade without the errors the flexure filter
does not carry (bias instability, scale factors, misalignments), so the filter's model is
the simulation's and its beta covariance must state the spread of its beta error.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import flexobs
from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.datasets.h5io import open_dataset
from flexobs.experiments import drift as dr
from flexobs.experiments.cli import main
from flexobs.models import units
from flexobs.models.flexure import BETA_NAMES, FlexureCoefficients
from flexobs.models.rotations import quat_to_dcm

LAB = """
name = "lab-drift"
description = "static IMU on a shaker: sine dwells teach beta, then free-inertial windows"
seed = 5

[earth]
model = "wgs84"

[mission]
initial_heading_deg = 30.0

[[mission.segment]]
phase = "rest"
duration_s = 50.0

[imu]
rate_hz = 400.0
grade = "navigation"
quantization = false
gyro_bias_instability_deg_per_hr = 0.0
gyro_scale_factor_ppm = 0.0
gyro_misalignment_arcsec = 0.0
accel_bias_instability_micro_g = 0.0
accel_scale_factor_ppm = 0.0
accel_misalignment_arcsec = 0.0

[imu.flexure_arcsec_per_g]
beta_xy = 0.8
beta_xz = -0.5
beta_yx = 0.6
beta_yz = 0.3
beta_zx = -0.7
beta_zy = 0.4

[fixed_position]
rate_hz = 10.0
sigma_m = 0.001

[attitude_reference]
rate_hz = 10.0
sigma_arcsec = [0.5, 0.5, 0.5]

[truth]
rate_hz = 100.0
""" + "".join(
    f"""
[[vibration.sine]]
frequency_hz = 20.0
accel_g = {acc}
rotation_arcsec = {rot}
rotation_phase_deg = {[-90.0 if r else 0.0 for r in rot]}
window_s = {win}
"""
    for acc, rot, win in (
        ([3.0, 0.0, 0.0], [240.0, 0.0, 0.0], [2.0, 9.0]),
        ([0.0, 3.0, 0.0], [0.0, 240.0, 0.0], [10.0, 17.0]),
        ([0.0, 0.0, 3.0], [0.0, 0.0, 240.0], [18.0, 25.0]),
        ([3.0, 2.0, 1.0], [240.0, 240.0, 240.0], [27.0, 50.0]),
    )
)

WINDOWS = [(32.0, 40.0), (42.0, 49.0)]
"""The Monte Carlo windows: 8 and 7 s, so that each run gives two independent looks."""
LONG = [(29.0, 49.0)]
OUTAGES = "29:49"
"""The command's window: 20 s, long enough for the drift to stand out of the angle random
walk (a rate of ``ARW / sqrt(T)``, 0.027 deg/hr per axis for 0.002 deg/sqrt(hr))."""


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("drift")
    data = folder / "lab.h5"
    sm.run(sm.prepare(sc.parse(LAB, "lab-drift"), LAB), data)
    return data


@pytest.fixture(scope="module")
def report(lab: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path]:
    out = tmp_path_factory.mktemp("drift-out")
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["drift", str(lab), "--outages", OUTAGES, "--json", "-o", str(out)])
    assert code == 0
    return json.loads(buf.getvalue()), out


def test_drift_regressor_is_the_flexure_error_rotated_and_averaged() -> None:
    """``J d`` against the first-order flexure error of the models: ``(f * w) @ B``."""
    rng = np.random.default_rng(42)
    K, T = 50, 0.01
    phi = rng.normal(0.0, 0.02, (K, 3))  # (m/s^2) rad per interval
    d = rng.normal(0.0, units.ARCSEC_PER_G, 6)
    q = rng.normal(size=(K, 4))
    C = quat_to_dcm(q / np.linalg.norm(q, axis=1, keepdims=True))
    B = FlexureCoefficients(**dict(zip(BETA_NAMES, d, strict=True))).matrix()
    expected = -sum(C[k] @ (phi[k] @ B) for k in range(K)) / (K * T)
    J = dr.drift_regressor(phi, C, K * T)
    np.testing.assert_allclose(J @ d, expected, rtol=1e-12, atol=0.0)
    # predicted covariance is the linear map of P
    P = np.diag(rng.uniform(0.5, 2.0, 6)) * units.ARCSEC_PER_G**2
    np.testing.assert_allclose(dr.predicted_covariance(J, P), J @ P @ J.T, rtol=1e-12)


def test_parse_windows() -> None:
    assert dr.parse_windows("1:2, 3.5:10") == [(1.0, 2.0), (3.5, 10.0)]
    for bad in ("5-3", "3:2", "a:b", ",", "1:inf"):
        with pytest.raises(ValueError):
            dr.parse_windows(bad)


def test_the_three_filters_and_the_flexure_parts(
    lab: Path, report: tuple[dict[str, Any], Path]
) -> None:
    doc, out = report
    with open_dataset(lab) as src:
        arw = src.info.sensor_model.gyro.arw  # rad/sqrt(s)
    assert doc["runs"] == ["plain", "flexure", "oracle"]
    assert doc["status"] == dict.fromkeys(doc["runs"], "ok")
    assert doc["windows_from"] == "given"
    assert [(w["start_s"], w["end_s"]) for w in doc["windows"]] == LONG
    true = doc["beta_true_arcsec_per_g"]
    assert true["beta_xy"] == pytest.approx(0.8)
    for w in doc["windows"]:
        u = np.array(w["uncorrected"])
        # the plain filter compensates nothing: all of flexure is left; the oracle leaves none
        np.testing.assert_allclose(w["flexure"]["plain"], u, rtol=1e-12)
        np.testing.assert_allclose(w["flexure"]["oracle"], 0.0, atol=1e-15)
        assert set(w["predicted_sigma"]) == {"flexure"}
        # under 3 g x 240 arcsec at 20 Hz, flexure drifts the attitude by ~0.1 deg/hr,
        # twenty times the grade's gyro bias
        assert np.linalg.norm(u) > 0.05
        # each filter's measured drift (the integrated attitude) is its flexure part from the
        # regressors plus its gyro-bias error, up to the angle random walk: within 4 sigma of
        # the grade's ARW over the window, per axis
        sigma_arw = arw / np.sqrt(w["end_s"] - w["start_s"]) / units.DEG_PER_HR
        for run in doc["runs"]:
            explained = np.array(w["flexure"][run]) + np.array(w["gyro_bias"][run])
            assert np.all(np.abs(np.array(w["drift"][run]) - explained) < 4 * sigma_arw), run
        # the flexure filter learned beta in the dwells: what it leaves is within 3 sigma
        left = np.array(w["flexure"]["flexure"])
        sigma = np.array(w["predicted_sigma"]["flexure"])
        assert np.all(np.abs(left) < 3.0 * sigma)
        assert np.all(sigma < 0.5 * np.abs(u).max())
    assert sorted(p.name for p in out.iterdir()) == [
        "drift.json",
        "drift.png",
        "result-flexure.h5",
        "result-oracle.h5",
        "result-plain.h5",
    ]
    assert json.loads((out / "drift.json").read_text()) == doc
    assert (out / "drift.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_api_table_holds_the_reports_numbers(
    lab: Path, report: tuple[dict[str, Any], Path]
) -> None:
    doc, _ = report
    table = flexobs.drift(lab, outages=LONG)
    assert len(table) == len(LONG) * 3 * 3
    assert list(table.columns) == [
        "window",
        "start_s",
        "end_s",
        "run",
        "axis",
        "drift_deg_per_hr",
        "flexure_deg_per_hr",
        "uncorrected_deg_per_hr",
        "predicted_sigma_deg_per_hr",
    ]
    for k, w in enumerate(doc["windows"]):
        for run in ("plain", "flexure", "oracle"):
            rows = table[(table["window"] == k) & (table["run"] == run)]
            assert list(rows["axis"]) == ["N", "E", "D"]
            np.testing.assert_allclose(rows["drift_deg_per_hr"], w["drift"][run], rtol=1e-12)
            np.testing.assert_allclose(rows["flexure_deg_per_hr"], w["flexure"][run], rtol=1e-9)
            if run == "flexure":
                np.testing.assert_allclose(
                    rows["predicted_sigma_deg_per_hr"], w["predicted_sigma"][run], rtol=1e-12
                )
            else:
                assert rows["predicted_sigma_deg_per_hr"].isna().all()


def test_bad_input_is_one_line(lab: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["drift", str(lab), "--outages", "40-32"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["flexobs: error: --outages: window '40-32' is not START:END in seconds"]
    # no GNSS and no window given: nothing to measure
    assert main(["drift", str(lab)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no free-inertial window" in err[0] and str(lab) in err[0]
    assert main(["drift", str(lab.with_name("missing.h5")), "--outages", OUTAGES]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing.h5: no such file" in err[0]
    with pytest.raises(flexobs.FlexobsError, match="no window inside"):
        flexobs.drift(lab, outages=[(60.0, 70.0)])


CAMPAIGN_WINDOW = (28.0, 33.0)
"""A 5-s window under vibration on all axes, the data simulated to 34 s only: cheap."""


@pytest.fixture(scope="module")
def lab_scenario(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("campaign") / "lab.toml"
    path.write_text(LAB)
    return path


def test_the_campaign_command_reports_the_spread_of_its_seeds(
    lab_scenario: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``flexobs drift SCENARIO --seeds 2``: the report's numbers from its committed records.

    The observed sigma is the RMS of the two seeds' residuals, the predicted the RMS of
    their predicted sigmas, the variance ratio the mean of ``r^2 / (J P J^T)_kk``, its
    band the 99% interval of ``chi2(2) / 2`` (``scipy``), each recomputed here from the
    records the engine wrote; ``flexobs.drift_campaign`` on the same folder resumes with
    nothing left to run and returns the same numbers as a table.
    """
    from scipy.stats import chi2

    out = tmp_path / "campaign"
    a, b = CAMPAIGN_WINDOW
    argv = ["drift", str(lab_scenario), "--seeds", "2", "--workers", "1", "--duration", "34"]
    argv += ["--outages", f"{a:g}:{b:g}", "--json", "-o", str(out)]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    assert json.loads((out / "drift.json").read_text()) == doc
    assert (doc["scenario"], doc["seed"], doc["seeds"], doc["completed"]) == (
        str(lab_scenario),
        5,  # the scenario's own seed
        2,
        2,
    )
    assert doc["failed"] == [] and doc["filters"] == ["plain", "flexure", "oracle"]
    files = sorted((out / "runs").glob("run*.json"))
    records = [json.loads(p.read_text())["record"] for p in files]
    assert len(records) == 2 and len({r["seed"] for r in records}) == 2
    (w,) = doc["windows"]
    assert (w["start_s"], w["end_s"], w["runs"]) == (a, b, 2)
    rec = [r["windows"][0] for r in records]
    r = np.array([x["residual"] for x in rec])
    S = np.array([np.diag(x["predicted"]) for x in rec])
    deg_hr = units.DEG_PER_HR
    np.testing.assert_allclose(w["observed_sigma"], np.sqrt(np.mean(r**2, 0)) / deg_hr, rtol=1e-12)
    np.testing.assert_allclose(w["predicted_sigma"], np.sqrt(np.mean(S, 0)) / deg_hr, rtol=1e-12)
    np.testing.assert_allclose(w["ratio"], np.mean(r**2 / S, 0), rtol=1e-12)
    np.testing.assert_allclose(w["ratio_band"], chi2.ppf([0.005, 0.995], 2) / 2, rtol=1e-12)
    for run in doc["filters"]:
        d = np.array([x["drift"][run] for x in rec])
        np.testing.assert_allclose(w["rms_drift"][run], np.sqrt(np.mean(d**2, 0)) / deg_hr)
    # the plain filter keeps all of flexure: its drift is the uncorrected flexure part and
    # more; the oracle's is the smallest
    assert np.linalg.norm(w["rms_drift"]["plain"]) > np.linalg.norm(w["rms_drift"]["oracle"])
    table = flexobs.drift_campaign(
        lab_scenario, out, seeds=2, outages=[CAMPAIGN_WINDOW], duration_s=34.0, workers=1
    )
    assert table.attrs["report"] == doc
    assert list(table["axis"]) == ["N", "E", "D"]
    np.testing.assert_allclose(table["variance_ratio"], w["ratio"], rtol=1e-12)
    np.testing.assert_allclose(table["rms_drift_flexure_deg_per_hr"], w["rms_drift"]["flexure"])
    assert list(table["in_band"]) == [
        lo <= x <= hi for x in w["ratio"] for lo, hi in [w["ratio_band"]]
    ]
    assert "observed / predicted var." in table.attrs["text"]


def test_the_campaign_refuses_bad_input_in_one_line(
    lab_scenario: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cases = [
        (["--seeds", "1"], "--seeds: must be at least 2, not 1"),
        (["--seeds", "2", "--seed", "-3"], "--seed: must be at least 0, not -3"),
        (["--seeds", "2", "--workers", "0"], "--workers: must be at least 1, not 0"),
        (["--seeds", "2", "--duration", "0"], "--duration: must be positive, not 0"),
        (["--seed", "4"], "--seed: only with --seeds"),
        (["--seeds", "2", "--config", "a.toml"], "--config: not with --seeds"),
    ]
    for extra, message in cases:
        assert main(["drift", str(lab_scenario), *extra]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], (extra, err)
    # an unknown scenario and an unknown configuration key: one line, before any seed runs
    assert main(["drift", "no-such-scenario", "--seeds", "2", "-o", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no built-in scenario 'no-such-scenario'" in err[0]
    assert main(["drift", str(lab_scenario), "--seeds", "2", "--set", "noise.nope=1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "noise.nope" in err[0]
    assert not (tmp_path / "x").exists()
    for bad in (
        {"seeds": 1},
        {"seeds": True},
        {"seeds": 2, "workers": 0},
        {"seeds": 2, "seed": -1},
    ):
        with pytest.raises(flexobs.FlexobsError, match="must be a whole number"):
            flexobs.drift_campaign(lab_scenario, **bad)
    with pytest.raises(flexobs.FlexobsError, match="flexure filter"):
        flexobs.drift_campaign(lab_scenario, seeds=2, filters=("plain",))


RUNS = 20
SEED = 7


@pytest.mark.slow
def test_predicted_residual_matches_the_observed_spread(tmp_path: Path) -> None:
    """Over 20 seeds (campaign seed 7), beta drawn from the filter's prior each run.

    Per window, axis by axis, the mean of ``r^2 / (J P J^T)_kk`` (observed variance of the
    residual flexure drift over the predicted) is ``chi2(20) / 20`` for a consistent
    filter, and the mean Mahalanobis ``r^T (J P J^T)^+ r`` is ``chi2(20 d) / 20``; each
    must lie in its two-sided 99% band (``residual_consistency``): 0.37-2.0 per axis and
    1.78-4.6 for the Mahalanobis mean (d = 3). A filter whose beta sigma were wrong by a
    factor 1.5 either way would leave the Mahalanobis band of a window with probability
    0.97 (too small) or 0.96 (too large). This campaign gives per-axis ratios 0.5-1.5 and
    Mahalanobis means 2.6 and 2.8.
    """
    scenario = tmp_path / "lab.toml"
    scenario.write_text(LAB)
    table = flexobs.drift_campaign(
        scenario,
        tmp_path / "mc",
        seeds=RUNS,
        seed=SEED,
        outages=WINDOWS,
        workers=2,
        filters=("flexure",),
    )
    doc = table.attrs["report"]
    assert (doc["completed"], doc["failed"]) == (RUNS, [])
    assert len(doc["windows"]) == len(WINDOWS)
    assert table["in_band"].all(), table
    for w in doc["windows"]:
        assert w["runs"] == RUNS and w["dof"] == 3
        lo, hi = w["mahalanobis_band"]
        assert lo <= w["mahalanobis"] <= hi, w
    # the engine committed every run and the seeds are the recorded campaign's
    again = dr.drift_montecarlo(
        str(scenario),
        tmp_path / "mc",
        runs=RUNS,
        seed=SEED,
        outages=WINDOWS,
        workers=1,
    )
    assert again.consistency == doc["windows"]


def test_the_rms_ratio_interval_holds_the_true_ratio() -> None:
    """The 99% interval of ``rms_ratio`` over 2000 synthetic campaigns of 24 paired runs.

    The oracle's drift normal with sigmas (0.003, 0.003, 0.0065) deg/hr, the flexure
    filter's that plus an independent normal excess (0.002, 0.0015, 0.002): the true
    ratio of their RMS norms is ``sqrt((|s_o|^2 + |s_e|^2) / |s_o|^2)`` = 1.0817. The
    interval must hold it in 97-99.7% of the campaigns (seed 20261222 gives 98.0%; the
    binomial sd at 98% is 0.3%): an interval without the pairing's covariance would hold
    it nearly always, one on the normal quantile instead of Student's about 97%.
    """
    rng = np.random.default_rng(np.random.SeedSequence(20261222))
    so, se = np.array([0.003, 0.003, 0.0065]), np.array([0.002, 0.0015, 0.002])
    true = float(np.sqrt((so @ so + se @ se) / (so @ so)))
    hits = 0
    for _ in range(2000):
        o = rng.standard_normal((24, 3)) * so
        f = o + rng.standard_normal((24, 3)) * se
        r, low, high = dr.rms_ratio(f, o)
        assert low is not None and high is not None and low < r < high
        hits += low <= true <= high
    assert 0.97 <= hits / 2000 <= 0.997, hits
    assert dr.rms_ratio(f[:1], o[:1])[1:] == (None, None)


def _synthetic_records(
    rng: np.random.Generator, runs: int, S: dict[str, np.ndarray], window: tuple[float, float]
) -> dict[str, dict[str, Any]]:
    """Campaign records whose drifts are drawn from ``N(0, S[filter])``, rad/s."""
    records = {}
    for k in range(runs):
        drift = {f: (np.linalg.cholesky(P) @ rng.standard_normal(3)).tolist() for f, P in S.items()}
        records[f"run{k:04d}"] = {
            "status": "ok",
            "windows": [
                {
                    "start_s": window[0],
                    "end_s": window[1],
                    "residual": drift["flexure"],
                    "predicted": S["flexure"].tolist(),
                    "drift": drift,
                    "uncorrected": drift["plain"],
                }
            ],
        }
    return records


def test_each_filter_s_drift_is_held_to_its_prediction() -> None:
    """``residual_consistency`` with a prediction: 40 runs drawn from the predicted spread.

    With the drifts drawn from the covariances the prediction states, each filter's mean
    ``d^T S^-1 d`` lies in the 99% band of ``chi2(120) / 40`` (2.10-4.09) and the
    reported sigmas and ratios are the prediction's; a prediction a factor 2 too small
    in sigma puts the mean near 12, far above it. Seed 11.
    """
    rng = np.random.default_rng(np.random.SeedSequence(11))
    r = units.DEG_PER_HR
    S = {
        "plain": np.diag([0.03, 0.04, 0.045]) ** 2 * r**2,
        "flexure": np.array([[1.0, 0.3, 0.0], [0.3, 1.1, 0.2], [0.0, 0.2, 4.6]]) * (0.003 * r) ** 2,
        "oracle": np.diag([0.0028, 0.0029, 0.0065]) ** 2 * r**2,
    }
    window = (2830.0, 4630.0)
    records = _synthetic_records(rng, 40, S, window)
    (w,) = dr.residual_consistency(records, predicted={window: S})
    lo, hi = w["drift_mahalanobis_band"]
    assert (round(lo, 2), round(hi, 2)) == (2.1, 4.09)
    for f, P in S.items():
        assert lo <= w["drift_mahalanobis"][f] <= hi, (f, w["drift_mahalanobis"])
        np.testing.assert_allclose(w["predicted_drift"][f], np.sqrt(np.diag(P)) / r, rtol=1e-12)
    for pair, ratio in w["ratios"].items():
        num, den = pair.split("/")
        d = {f: np.array([rec["windows"][0]["drift"][f] for rec in records.values()]) for f in S}
        observed = np.sqrt(np.mean(np.sum(d[num] ** 2, 1)) / np.mean(np.sum(d[den] ** 2, 1)))
        assert ratio["observed"] == pytest.approx(observed, rel=1e-12)
        assert ratio["predicted"] == pytest.approx(np.sqrt(np.trace(S[num]) / np.trace(S[den])))
    small = {f: P / 4.0 for f, P in S.items()}
    (w,) = dr.residual_consistency(records, predicted={window: small})
    assert all(m > 2 * hi for m in w["drift_mahalanobis"].values()), w["drift_mahalanobis"]
    # without a prediction: the observed ratios only
    (w,) = dr.residual_consistency(records)
    assert w["drift_mahalanobis"] == {} and w["predicted_drift"] == {}
    assert w["drift_mahalanobis_band"] is None
    assert all(r["predicted"] is None for r in w["ratios"].values())


@pytest.mark.slow
def test_a_campaign_on_the_scenario_s_outages_carries_the_flight_s_prediction(
    tmp_path: Path,
) -> None:
    """``flexobs drift SCENARIO --seeds 2`` on the scenario's own GNSS outage: the report's
    predicted sigmas and ratios are those of the flight's covariance recursion
    (``design.predicted_leg_drift`` with beta drawn from the prior), and each filter's
    drift Mahalanobis mean is recomputed from the records. A profile of cruise, a half
    orbit and cruise under the cruise PSD at 400 Hz, GNSS out over 150-230 s."""
    from flexobs.estimators.config import load_config
    from flexobs.experiments.studies import design as de

    segs = [de._seg("cruise", 120.0), de._seg("turn", 60.0, heading_change_deg=180.0)]
    random = [de._random(["cruise", "turn"], de.CRUISE_PSD)]
    scn = de._scenario("outage", [*segs, de._seg("cruise", 60.0)], random=random)
    assert scn.gnss is not None
    scn = scn.model_copy(
        update={
            "imu": scn.imu.model_copy(update={"rate_hz": 400.0}),
            "gnss": scn.gnss.model_copy(update={"outages_s": [(150.0, 230.0)]}),
        }
    )
    path = tmp_path / "outage.toml"
    path.write_text(de.scenario_toml(scn), encoding="utf-8")
    table = flexobs.drift_campaign(path, tmp_path / "mc", seeds=2, workers=1)
    (w,) = table.attrs["report"]["windows"]
    (leg,) = de.predicted_leg_drift(sc.load(str(path))[0], load_config(None))
    assert (w["start_s"], w["end_s"]) == (leg.start, leg.end) == (150.0, 230.0)
    S = {"plain": leg.S_uncorrected, "flexure": leg.S_flexure, "oracle": leg.S_oracle}
    r = units.DEG_PER_HR
    records = [
        json.loads(p.read_text())["record"]["windows"][0]
        for p in sorted((tmp_path / "mc" / "runs").glob("run*.json"))
    ]
    for f, P in S.items():
        np.testing.assert_allclose(w["predicted_drift"][f], np.sqrt(np.diag(P)) / r, rtol=1e-9)
        d = [np.array(rec["drift"][f]) for rec in records]
        want = np.mean([x @ np.linalg.solve(P, x) for x in d])
        assert w["drift_mahalanobis"][f] == pytest.approx(want, rel=1e-9)
        np.testing.assert_allclose(
            table[f"predicted_drift_{f}_deg_per_hr"], np.sqrt(np.diag(P)) / r, rtol=1e-9
        )
    assert w["ratios"]["flexure/oracle"]["predicted"] == pytest.approx(
        leg.flexure_prior / leg.oracle
    )
    assert w["ratios"]["flexure/plain"]["predicted"] == pytest.approx(
        leg.flexure_prior / leg.uncorrected_prior
    )
    assert "RMS drift flexure/oracle" in table.attrs["text"]
