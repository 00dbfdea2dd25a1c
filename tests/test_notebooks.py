"""The notebooks run top to bottom, and what they show is what the closed forms say.

Each notebook is a jupytext percent script executed with nbclient. A last
cell, added here, describes every figure the notebook displayed (titles,
axis labels, line data: ``tests/_figures.py``), and the paper-reproduction
notebook's figures and printed table are checked like the report's
(``tests/_paper_figures.py``).
"""

from __future__ import annotations

import inspect
import json
from pathlib import Path
from typing import Any

import _figures
import jupytext
import nbformat
import pytest
from _paper_figures import (
    DOCUMENTED,
    check_drift_time,
    check_frequency,
    check_phase,
    check_validity,
)
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.py"))
MARK = "figure descriptions: "

_DESCRIBE = (
    inspect.getsource(_figures)
    + "\nimport json as _json\n"
    + "print("
    + repr(MARK)
    + " + _json.dumps([describe_figure(o) for o in Out.values()"
    + " if type(o).__name__ == 'Figure']))\n"
)


def _run(path: Path) -> tuple[list[dict[str, Any]], str]:
    """Execute the notebook; its figures' descriptions and all it printed."""
    nb = jupytext.read(path)
    nb.cells.append(nbformat.v4.new_code_cell(_DESCRIBE))
    NotebookClient(nb, timeout=600, kernel_name="python3").execute()
    outputs = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
    line = next(ln for ln in text.splitlines() if ln.startswith(MARK))
    shown = [o for o in outputs if "image/png" in o.get("data", {})]
    figures: list[dict[str, Any]] = json.loads(line[len(MARK) :])
    assert len(figures) == len(shown)  # every figure displayed is described
    return figures, text


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes(path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FLEXOBS_NOTEBOOK_QUICK", "1")
    figures, text = _run(path)
    assert figures
    if path.stem == "03_observability":
        # the quick case flies the rest and the x dwells only: a known answer
        lines = text.splitlines()
        assert "observable:   beta_xy, beta_xz" in lines
        assert "unobservable: beta_yx, beta_yz, beta_zx, beta_zy" in lines
        assert "classes agree with the filter's: True" in lines
        assert any(ln.startswith("- Single-axis dwells") for ln in lines)  # the design's finding
        titles = [ax["title"] for fig in figures for ax in fig["axes"]]
        assert any("sigma ratio" in t for t in titles), titles
        return
    if path.stem != "01_paper_reproduction":
        return
    drift, phase, frequency, validity = figures
    check_drift_time(drift)
    check_phase(phase)
    check_frequency(frequency)
    check_validity(validity)
    # the printed table: each case with its axis, the paper's figure and the closed form
    for case, (axis, printed, formula) in DOCUMENTED.items():
        row = next(ln.split() for ln in text.splitlines() if ln.startswith(case + " "))
        assert row[1:4] == [axis, f"{printed:g}", f"{formula:.5g}"]
        assert float(row[4]) == pytest.approx(formula, rel=0.01)
    # a term eq. (28) misses: with it, the closed form matches the exact simulation
    vectors = {}
    for ln in text.splitlines():
        if "[deg/hr]:" in ln:
            name, values = ln.split("[deg/hr]:")
            vectors[name.strip()] = [float(v) for v in values.strip(" []").split(",")]
    note = next(ln for ln in text.splitlines() if ln.startswith("note: "))
    assert "eq. (28) alone gives 0, non-commutativity adds 0.00121" in note
    assert vectors["exact simulation"][0] == pytest.approx(0.001212, rel=0.01)
    assert vectors["closed form"][0] == pytest.approx(0.001212, rel=0.01)
