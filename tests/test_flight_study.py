"""The main job's flight study over the whole mission: what it must show, and the report says it.

The ``flight-vibration-outage`` mission (40 min, seed 3) with the plain, flexure and
oracle filters (the grade's default states without beta, the default with the six beta,
and the first with the true beta; RTS) and the GTSAM batch smoother with the flexure
filter's states. The flight phases change the rectified products, so the data
make some coefficients observable and leave others near their prior. The bounds below are
those of this study (seed 3, prior 1 arcsec/g): ``beta_xy`` and ``beta_yx``, which the
horizontal gyros see through ``f_x w_x`` and ``f_y w_y`` and the well-observed tilt, reach
a smoothed sigma of 0.42 of the prior; ``beta_xz`` and ``beta_yz``, seen only through the
heading, 0.85; ``beta_zx`` and ``beta_zy`` stay near the prior (0.95). A filter that learns
nothing ends at 1.0 and fails.
"""

from __future__ import annotations

import html
import json
import re
from pathlib import Path

import numpy as np
import pytest
from _figures import describe_figure

from flexobs.datasets.h5io import open_dataset
from flexobs.estimators.config import load_config
from flexobs.estimators.observability import classify
from flexobs.experiments.reports import observability as rep
from flexobs.experiments.reports.flight import attitude_figure, report_flight_study
from flexobs.experiments.reports.result_plots import beta_figure, error_figure
from flexobs.experiments.results import ResultFile, read_result
from flexobs.experiments.studies.flight import FlightStudy, run_flight_study
from flexobs.models import units
from flexobs.models.flexure import BETA_NAMES, FlexureCoefficients
from flexobs.models.rotations import quat_to_dcm

pytestmark = pytest.mark.slow

OBSERVABLE = {"beta_xy": 0.5, "beta_yx": 0.5, "beta_xz": 0.92, "beta_yz": 0.92}
"""Upper bound of smoothed sigma / prior sigma (the study reaches 0.42, 0.42, 0.85, 0.85)."""


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, FlightStudy, Path]:
    folder = tmp_path_factory.mktemp("flight")
    study = run_flight_study(folder, log=lambda _: None)
    return folder, study, report_flight_study(study, folder)


def _summary(folder: Path) -> dict[str, dict[str, float]]:
    summary = json.loads((folder / "summary.json").read_text())
    return {row["name"]: row for row in summary["beta_arcsec_per_g"]}


def _smoothed_beta(r: ResultFile, name: str) -> tuple[float, float]:
    assert r.smoothed is not None
    k = r.state_names.index(name)
    value = r.smoothed["params"][0, k - 9] / units.ARCSEC_PER_G
    return float(value), float(r.smoothed["sigma"][0, k] / units.ARCSEC_PER_G)


def test_the_flight_makes_the_horizontal_coefficients_observable(
    flight: tuple[Path, FlightStudy, Path],
) -> None:
    folder, _, _ = flight
    prior = load_config(None).noise.beta_arcsec_per_g
    table = _summary(folder)
    for name, row in table.items():
        ratio = row["sigma"] / prior
        assert ratio <= 1.0 + 1e-9, name  # the data never make a coefficient less certain
        if name in OBSERVABLE:
            assert ratio < OBSERVABLE[name], f"{name}: sigma {ratio:.2f} of the prior"
        # the estimate is consistent with the truth at its (smaller) sigma
        assert abs(row["estimate"] - row["true"]) < 3 * row["sigma"], name
    # and where sigma fell, the estimate moved from the prior mean (0) toward the truth
    for name in ("beta_xy", "beta_yx"):
        assert abs(table[name]["estimate"] - table[name]["true"]) < abs(table[name]["true"])


def test_the_summary_and_the_page_hold_the_result_files_numbers(
    flight: tuple[Path, FlightStudy, Path],
) -> None:
    folder, study, index = flight
    flex = read_result(folder / "result-flexure.h5")
    plain = read_result(folder / "result-plain.h5")
    oracle = read_result(folder / "result-oracle.h5")
    # the grade's default (51 states) for the flexure filter, without the six beta otherwise
    assert len(plain.state_names) == len(oracle.state_names) == 45
    assert len(flex.state_names) == 51
    assert [n for n in flex.state_names if not n.startswith("beta_")] == plain.state_names
    assert plain.attrs["status"] == flex.attrs["status"] == oracle.attrs["status"] == "ok"
    truth = flex.attrs["truth_parameters"]
    table = _summary(folder)
    page = index.read_text()
    for name in BETA_NAMES:
        value, sigma = _smoothed_beta(flex, name)
        row = table[name]
        assert row["estimate"] == pytest.approx(value, rel=1e-12)
        assert row["sigma"] == pytest.approx(sigma, rel=1e-12)
        assert row["true"] == pytest.approx(truth[f"flexure_{name}"] / units.ARCSEC_PER_G)
        cells = [name, f"{row['true']:.3f}", f"{row['estimate']:.3f}", f"{row['sigma']:.3f}"]
        # the filter's columns first; the smoother's follow (test_filter_and_smoother_...)
        assert "<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "<td>" in page
    # the figures embedded in the page are the PNG files beside it
    pictures = (
        "attitude_error.png",
        "beta_convergence.png",
        "flexure_filter_errors.png",
        "outage_drift.png",
    )
    for name in pictures:
        assert f"alt='{name}'" in page
        assert (folder / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(re.findall(r"<img ", page)) == len(pictures)
    # the per-phase flexure drift: take-off vibration drives it harder than ground idle
    summary = json.loads((folder / "summary.json").read_text())
    drift = summary["flexure_drift_deg_per_hr_by_phase"]
    assert drift == {k: pytest.approx(v) for k, v in study.phase_drift.items()}
    assert np.linalg.norm(drift["takeoff"]) > 10 * np.linalg.norm(drift["ground-idle"])


def test_the_figures_draw_the_result_files_data(flight: tuple[Path, FlightStudy, Path]) -> None:
    folder, study, _ = flight
    flex = read_result(folder / "result-flexure.h5")
    truth = flex.attrs["truth_parameters"]

    beta = describe_figure(beta_figure(flex))
    assert beta["suptitle"] == "convergence of the flexure coefficients"
    assert [ax["title"] for ax in beta["axes"]] == list(BETA_NAMES)
    for ax, name in zip(beta["axes"], BETA_NAMES, strict=True):
        assert ax["ylabel"] == "arcsec/g"
        value, _ = _smoothed_beta(flex, name)
        assert ax["lines"]["smoothed"][1][0] == pytest.approx(value)
        assert ax["lines"]["true"][1][0] == pytest.approx(
            truth[f"flexure_{name}"] / units.ARCSEC_PER_G
        )
        k = flex.state_names.index(name)
        t, v = ax["lines"]["filter"]
        np.testing.assert_allclose(t, flex.epochs["t"])
        np.testing.assert_allclose(v, flex.epochs["params"][:, k - 9] / units.ARCSEC_PER_G)

    errors = describe_figure(error_figure(flex))
    titles = [ax["title"] for ax in errors["axes"]]
    assert titles == [f"{q} {a}" for q in ("attitude", "velocity", "position") for a in "NED"]
    e = flex.errors["nav"]
    step = max(1, flex.nav["t"].size // 4000)
    for i, (q, scale) in enumerate(
        (("attitude", units.ARCSEC), ("velocity", 1.0), ("position", 1.0))
    ):
        for j in range(3):
            t, y = errors["axes"][3 * i + j]["lines"]["error"]
            np.testing.assert_allclose(t, e["t"][::step])
            np.testing.assert_allclose(y, e[q][::step, j] / scale)

    att = describe_figure(attitude_figure(study))
    assert [ax["ylabel"] for ax in att["axes"]] == ["N (arcsec)", "E (arcsec)", "D (arcsec)"]
    assert study.smoother is not None
    drawn = {**{f"{n} filter": e for n, e in study.runs.items()}, "GTSAM smoother": study.smoother}
    for label, est in drawn.items():
        e = est.file.errors["nav"]
        step = max(1, e["t"].size // 5000)
        for k, ax in enumerate(att["axes"]):
            t, y = ax["lines"][label]
            np.testing.assert_allclose(y, e["attitude"][::step, k] / units.ARCSEC)


def _flexure_drift_independently(
    data: Path, beta: dict[str, float], a: float, b: float
) -> np.ndarray:
    """``beta_true Phi`` over a window from the raw samples and the true attitude, deg/hr.

    Per IMU sample: the first-order flexure angle error ``(dv * dtheta / h) @ B`` (the
    models' ``(f * w) @ B`` times ``h``), turned into navigation axes by the true attitude
    at that sample and summed, with the sign of truth minus estimate; over ``b - a``.
    """
    B = FlexureCoefficients(**beta).matrix()
    total = np.zeros(3)
    with open_dataset(data) as src:
        h = 1.0 / src.info.imu_rate_hz
        truth = src.truth
        assert truth is not None
        for chunk in src.iter_imu():
            sel = (chunk.t > a) & (chunk.t <= b)
            if not sel.any():
                continue
            err = (chunk.dv[sel] * chunk.dtheta[sel] / h) @ B
            k = np.clip(np.searchsorted(truth.t, chunk.t[sel]), 0, truth.t.size - 1)
            total -= np.einsum("kij,kj->i", quat_to_dcm(truth.q_nb[k]), err)
    return total / (b - a) / units.DEG_PER_HR


def test_the_answer_in_words_holds_the_observability_numbers(
    flight: tuple[Path, FlightStudy, Path],
) -> None:
    folder, _, index = flight
    summary = json.loads((folder / "summary.json").read_text())
    words = summary["findings"]
    page = index.read_text()
    # the study's observability is the command's on the flexure filter's result
    path = folder / "result-flexure.h5"
    again = rep.analyse(read_result(path), path)
    coefficients = summary["observability"]["coefficients"]
    assert coefficients == again["coefficients"]
    phases = set(read_result(path).attrs["dataset"]["phases"])
    for name, c in coefficients.items():
        assert c["class"] == classify(c["ratio"])
        line = next(w for w in words if w.startswith(c["class"].capitalize()))
        assert f"{name} ({c['ratio']:.2f})" in line
        phase, removed = summary["observability"]["where_learned"][name]
        assert phase in phases and 0.0 <= removed <= 1.0
        # the phase named removed the most variance of every phase
        best = max(s["coefficients"][name] for s in again["segments"])
        assert removed == pytest.approx(best)
    # the flight teaches the horizontal pair best; the z-axis pair stays near its prior
    assert coefficients["beta_xy"]["ratio"] < 0.5 and coefficients["beta_yx"]["ratio"] < 0.5
    assert coefficients["beta_zx"]["class"] == coefficients["beta_zy"]["class"] == "unobservable"
    best, worst = again["directions"][0], again["directions"][-1]
    assert any(best["combination"] in w and worst["combination"] in w for w in words)
    # and why: <f_x w_x> / <f_y w_y> near -1 in every phase (the isolator's mount)
    products = summary["rectified_products_by_phase"]
    assert set(products) == phases
    ratios = [p[0] / p[1] for p in products.values()]
    assert all(-1.5 < r < -0.7 for r in ratios), ratios
    why = next(w for w in words if w.startswith("Why:"))
    assert f"between {min(ratios):+.2f} and {max(ratios):+.2f}" in why
    for w in words:
        assert html.escape(w) in page


def test_the_drift_left_over_the_outages(flight: tuple[Path, FlightStudy, Path]) -> None:
    folder, study, _ = flight
    summary = json.loads((folder / "summary.json").read_text())
    drift = summary["drift_deg_per_hr"]
    truth = read_result(folder / "result-flexure.h5").attrs["truth_parameters"]
    beta = {n: float(truth[f"flexure_{n}"]) for n in BETA_NAMES}
    outages = [(o["start_s"], o["end_s"]) for o in summary["outages"]]
    assert [(o["start_s"], o["end_s"]) for o in drift["outages"]] == outages
    assert len(outages) == 3
    for o in drift["outages"]:
        u = np.array(o["uncorrected"])
        # the regressor from the front end's intervals against the raw samples and the truth
        np.testing.assert_allclose(
            u,
            _flexure_drift_independently(study.data, beta, o["start_s"], o["end_s"]),
            rtol=0.02,
            atol=1e-3 * np.abs(u).max(),
        )
        np.testing.assert_allclose(o["plain_flexure"], u, rtol=1e-12)
        np.testing.assert_allclose(o["oracle_flexure"], 0.0, atol=1e-15)
        # what each estimator leaves is within 3 of its own predicted sigma
        for name in ("flexure", "gtsam"):
            left = np.array(o[f"{name}_flexure"])
            sigma = np.array(o[f"{name}_predicted_sigma"])
            assert np.all(np.abs(left) <= 3.0 * sigma), (name, left, sigma)
    # the words name every outage and axis where the correction left more than none
    worse = [
        f"{o['start_s']:.0f}-{o['end_s']:.0f} s {axis}"
        for o in drift["outages"]
        for axis, left, u in zip("NED", o["flexure_flexure"], o["uncorrected"], strict=True)
        if abs(left) > abs(u)
    ]
    line = [w for w in summary["findings"] if "leaves more flexure drift than none" in w]
    assert line == ([] if not worse else [line[0]])
    if worse:
        assert f"than none: {', '.join(worse)} (at most" in line[0]
    # the words quote the RMS numbers of the table
    rms = drift["rms"]
    text = next(w for w in summary["findings"] if w.startswith("Flexure drift over the outages"))
    assert f"{rms['uncorrected']:.5f} deg/hr uncorrected" in text
    assert f"{rms['flexure_flexure']:.5f} deg/hr left after the filter's correction" in text
    assert f"predicted {rms['flexure_predicted_sigma']:.5f}" in text
    assert f"{rms['gtsam_flexure']:.5f} deg/hr with the smoother's calibration" in text


def test_filter_and_smoother_side_by_side(flight: tuple[Path, FlightStudy, Path]) -> None:
    folder, _, index = flight
    smoother = read_result(folder / "result-gtsam.h5")
    assert smoother.attrs["method"] == "gtsam" and smoother.attrs["status"] == "ok"
    assert [n for n in smoother.state_names if n.startswith("beta_")] == list(BETA_NAMES)
    table = _summary(folder)
    page = index.read_text()
    k0 = smoother.state_names.index("beta_xy")
    for i, name in enumerate(BETA_NAMES):
        row = table[name]
        value = smoother.epochs["params"][-1, k0 - 9 + i] / units.ARCSEC_PER_G
        sigma = smoother.epochs["sigma"][-1, k0 + i] / units.ARCSEC_PER_G
        assert row["smoother_estimate"] == pytest.approx(value, rel=1e-12)
        assert row["smoother_sigma"] == pytest.approx(sigma, rel=1e-12)
        # two estimators of one problem: the same sigma within 25%, estimates within 1 sigma
        assert row["smoother_sigma"] == pytest.approx(row["sigma"], rel=0.25), name
        assert abs(row["smoother_estimate"] - row["estimate"]) < max(row["sigma"], 0.05), name
        cells = [
            name,
            f"{row['true']:.3f}",
            f"{row['estimate']:.3f}",
            f"{row['sigma']:.3f}",
            f"{row['smoother_estimate']:.3f}",
            f"{row['smoother_sigma']:.3f}",
        ]
        assert "<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>" in page
    m = json.loads((folder / "summary.json").read_text())["metrics"]
    assert set(m) == {"plain", "flexure", "oracle", "gtsam"}
    for name in m:
        assert m[name]["rms_tilt_error_arcsec"] > 0.0
    assert "GTSAM smoother" in page
