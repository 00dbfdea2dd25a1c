"""The main job's flight study over the whole mission: what it must show, and the report says it.

The ``flight-vibration-outage`` mission (40 min, seed 3) with the flexure
filter (21 states, RTS). The flight phases change the rectified products, so
the data make some coefficients observable and leave others near their prior.
The bounds below are those of this study (seed 3, prior 1 arcsec/g):
``beta_xy`` and ``beta_yx``, which the horizontal gyros see through ``f_x w_x``
and ``f_y w_y`` and the well-observed tilt, reach a smoothed sigma of 0.42 of
the prior; ``beta_xz`` and ``beta_yz``, seen only through the heading, 0.85;
``beta_zx`` and ``beta_zy`` stay near the prior (0.95). A filter that learns
nothing ends at 1.0 and fails.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from _figures import describe_figure

from flexobs.estimators.config import load_config
from flexobs.experiments.reports.flight import attitude_figure, report_flight_study
from flexobs.experiments.reports.result_plots import beta_figure, error_figure
from flexobs.experiments.results import ResultFile, read_result
from flexobs.experiments.studies.flight import FlightStudy, run_flight_study
from flexobs.models import units
from flexobs.models.flexure import BETA_NAMES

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
    assert len(plain.state_names) == 15 and len(flex.state_names) == 21
    assert plain.attrs["status"] == flex.attrs["status"] == "ok"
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
        assert "<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>" in page
    # the figures embedded in the page are the PNG files beside it
    for name in ("attitude_error.png", "beta_convergence.png", "flexure_filter_errors.png"):
        assert f"alt='{name}'" in page
        assert (folder / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(re.findall(r"<img ", page)) == 3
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
    for name, est in study.runs.items():
        e = est.file.errors["nav"]
        step = max(1, e["t"].size // 5000)
        for k, ax in enumerate(att["axes"]):
            t, y = ax["lines"][f"{name} filter"]
            np.testing.assert_allclose(y, e["attitude"][::step, k] / units.ARCSEC)
