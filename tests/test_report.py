"""The paper report: its table holds the documented figures, its figures draw the closed forms.

Reference values in ``tests/_paper_figures.py`` (from ``docs/paper.md`` and
``docs/physics.md``).
"""

from __future__ import annotations

import base64
import html
import json
import re
from pathlib import Path

import pytest
from _figures import describe_figure
from _paper_figures import (
    DOCUMENTED,
    check_drift_time,
    check_frequency,
    check_phase,
    check_validity,
)

from flexobs.experiments.cli import main
from flexobs.experiments.reports import paper as report
from flexobs.experiments.studies import paper
from flexobs.models.flexure import BETA_NAMES


@pytest.mark.slow
def test_demo_writes_the_reports_with_the_documented_numbers(tmp_path: Path) -> None:
    assert main(["demo", "--out", str(tmp_path), "--quick", "--duration", "200"]) == 0
    flight = json.loads((tmp_path / "flight" / "summary.json").read_text())
    assert [r["name"] for r in flight["beta_arcsec_per_g"]] == list(BETA_NAMES)
    folder = tmp_path / "paper"
    figures = {
        "drift_vs_time.png",
        "drift_vs_phase.png",
        "drift_vs_frequency.png",
        "small_angle_validity.png",
    }
    assert {p.name for p in folder.iterdir()} == {"index.html", "table.json", "table.txt"} | figures
    rows = json.loads((folder / "table.json").read_text())
    assert [r["case"] for r in rows] == list(DOCUMENTED)
    page = (folder / "index.html").read_text()
    cells = [
        (m.group(1) is not None, re.findall(r"<td>(.*?)</td>", m.group(2)))
        for m in re.finditer(r"<tr( class=\"flag\")?>(.*?)</tr>", page)
        if "<td>" in m.group(2)
    ]
    assert len(cells) == 3
    text = (folder / "table.txt").read_text()
    for r, (flagged, row_cells) in zip(rows, cells, strict=True):
        axis, printed, formula = DOCUMENTED[r["case"]]
        assert r["axis"] == axis and r["paper_deg_per_hr"] == printed
        assert r["formula_deg_per_hr"] == pytest.approx(formula, rel=1e-4)
        assert r["simulated_deg_per_hr"] == pytest.approx(formula, rel=0.01)
        # the page shows the same numbers, and shades the row whose print is off by > 5%
        assert row_cells[:5] == [
            r["case"],
            axis,
            f"{printed:g}",
            f"{r['formula_deg_per_hr']:.5g}",
            f"{r['simulated_deg_per_hr']:.5g}",
        ]
        assert html.unescape(row_cells[5]) == r["note"]
        assert flagged == (abs(printed / abs(formula) - 1) > paper.FLAG_TOLERANCE)
        # and the text table, in the same format
        line = next(ln for ln in text.splitlines() if ln.startswith(r["case"] + " "))
        assert line.split()[1:5] == row_cells[1:5]
    # every figure embedded in the page is the PNG file written beside it
    embedded = dict(re.findall(r"<img alt='([^']+)' src='data:image/png;base64,([^']+)'>", page))
    assert set(embedded) == figures
    for name, b64 in embedded.items():
        png = (folder / name).read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and base64.b64decode(b64) == png


@pytest.fixture(scope="module")
def study() -> paper.PaperStudy:
    return paper.run_paper_study(paper.Simulation(samples_per_period=48, periods=60), points=5)


def test_drift_time_figure_shows_the_closed_form_slope(study: paper.PaperStudy) -> None:
    check_drift_time(describe_figure(report.drift_time_figure(study.rows, study.runs)))


def test_phase_figure_follows_the_closed_forms_phase_law(study: paper.PaperStudy) -> None:
    check_phase(describe_figure(report.phase_figure(study.phase)))


def test_frequency_figure_grows_linearly(study: paper.PaperStudy) -> None:
    check_frequency(describe_figure(report.frequency_figure(study.frequency)))


def test_validity_figure_shows_where_the_small_angle_forms_stop(study: paper.PaperStudy) -> None:
    check_validity(describe_figure(report.validity_figure(study.validity)))
