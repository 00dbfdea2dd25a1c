"""The main job's flight study, on a shortened flight: every output there and consistent."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from flexobs.experiments.reports.flight import write_flight_report
from flexobs.experiments.results import read_result


def test_flight_report_holds_the_table_the_figures_and_both_filters(tmp_path: Path) -> None:
    index = write_flight_report(tmp_path, duration=300.0)
    html = index.read_text()
    for part in ("beta_xy", "attitude_error.png", "beta_convergence.png", "plain filter"):
        assert part in html
    summary = json.loads((tmp_path / "summary.json").read_text())
    table = {row["name"]: row for row in summary["beta_arcsec_per_g"]}
    # the scenario's true values, and the estimates within 3 sigma of them
    assert table["beta_yx"]["true"] == pytest.approx(0.9)
    for row in table.values():
        assert abs(row["estimate"] - row["true"]) < 3 * row["sigma"]
    plain, flex = (read_result(tmp_path / f"result-{n}.h5") for n in ("plain", "flexure"))
    assert len(plain.state_names) == 15 and len(flex.state_names) == 21
    assert plain.attrs["status"] == flex.attrs["status"] == "ok"
    # the per-phase flexure drift: taxi vibration and turns drive it harder than ground idle
    drift = summary["flexure_drift_deg_per_hr_by_phase"]
    assert np.linalg.norm(drift["taxi"]) > np.linalg.norm(drift["ground-idle"])
