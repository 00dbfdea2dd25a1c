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
    campaign = dr.drift_montecarlo(
        str(scenario), tmp_path / "mc", runs=RUNS, seed=SEED, outages=WINDOWS, workers=2
    )
    assert [r["status"] for r in campaign.records.values()] == ["ok"] * RUNS
    assert len(campaign.consistency) == len(WINDOWS)
    for w in campaign.consistency:
        assert w["runs"] == RUNS and w["dof"] == 3
        lo, hi = w["ratio_band"]
        for axis, ratio in zip("NED", w["ratio"], strict=True):
            assert lo <= ratio <= hi, f"{w['start_s']}-{w['end_s']} s {axis}: {ratio:.2f}"
        lo, hi = w["mahalanobis_band"]
        assert lo <= w["mahalanobis"] <= hi, w
    # the engine committed every run and the seeds are the recorded campaign's
    again = dr.drift_montecarlo(
        str(scenario), tmp_path / "mc", runs=RUNS, seed=SEED, outages=WINDOWS, workers=1
    )
    assert again.consistency == campaign.consistency
