"""Figures and the HTML report of the paper reproduction.

The figure functions are shared by ``notebooks/01_paper_reproduction.py`` and
:func:`write_paper_report`; they build :class:`matplotlib.figure.Figure`
objects directly, so no pyplot state or interactive backend is involved.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from flexobs.atomic import write_text_atomic
from flexobs.experiments.reports.html import Page, table_html
from flexobs.experiments.studies import paper
from flexobs.experiments.studies.paper import run_paper_study
from flexobs.models import units
from flexobs.models.flexure import AXES

_CASE_LABEL = {
    paper.SensorLevelCase.name: "sensor level (eq. 20)",
    paper.ConstantAccelerationCase.name: "system level, constant (eq. 28)",
    paper.SinusoidalAccelerationCase.name: "system level, sinusoidal (eq. 30)",
}


def drift_time_figure(rows: list[paper.CaseResult], runs: dict[str, paper.Simulated]) -> Figure:
    """Attitude error that flexure adds over time, exact simulation against closed form."""
    fig = Figure(figsize=(11, 3.6), layout="constrained")
    axes = fig.subplots(1, len(rows))
    for ax, row in zip(np.atleast_1d(axes), rows, strict=True):
        run = runs[row.case]
        k = AXES.index(row.axis)
        t = run.flexed.time
        added = (run.flexed.error[:, k] - run.unflexed.error[:, k]) / units.ARCSEC
        ax.plot(t, added * 1e3, color="C0", lw=0.8, label="exact simulation")
        line = row.formula_deg_per_hr * units.DEG_PER_HR * t / units.ARCSEC
        ax.plot(t, line * 1e3, "--", color="C3", lw=1.5, label="closed form")
        ax.set_title(_CASE_LABEL[row.case], fontsize=10)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(f"added {row.axis} attitude error [milliarcsec]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Attitude error that flexure adds (flexure on minus off, same algorithm)")
    return fig


_SWEEP_LABELS = {
    "phase_deg": ("x drift, 2 g at 60 Hz, 0.3 arcsec/g", "phase tau of linear vibration [deg]"),
    "tau0_deg": ("z drift, sensor level", "phase tau0 of coning against dither [deg]"),
    "vibration_hz": ("x drift, 2 g, 100 arcsec cone", "vibration frequency [Hz]"),
    "dither_hz": ("z drift, sensor level", "dither frequency [Hz]"),
}


def sweep_figure(sweeps: list[paper.Sweep], title: str) -> Figure:
    """Closed form (line) and exact simulation (points) of sweeps side by side."""
    fig = Figure(figsize=(10, 3.8), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(sweeps)))
    for ax, sw in zip(axes, sweeps, strict=True):
        panel, xlabel = _SWEEP_LABELS[sw.field]
        ax.plot(sw.values, sw.formula, "-", color="C3", label="closed form")
        ax.plot(sw.values, sw.simulated, "o", color="C0", ms=4, label="exact simulation")
        ax.set_title(panel, fontsize=10)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("drift [deg/hr]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    return fig


def phase_figure(phase: dict[str, paper.Sweep]) -> Figure:
    """Drift against the phase between linear (or dither) and angular vibration."""
    return sweep_figure(
        [phase[paper.SinusoidalAccelerationCase.name], phase[paper.SensorLevelCase.name]],
        "Drift against the phase between linear and angular vibration",
    )


def frequency_figure(frequency: dict[str, paper.Sweep]) -> Figure:
    """Drift against vibration (or dither) frequency, amplitudes held."""
    return sweep_figure(
        [frequency[paper.SinusoidalAccelerationCase.name], frequency[paper.SensorLevelCase.name]],
        "Drift against vibration frequency (amplitudes held)",
    )


def validity_figure(validity: dict[str, paper.Sweep]) -> Figure:
    """Where the small-angle closed forms stop holding: relative error against amplitude."""
    fig = Figure(figsize=(10, 3.8), layout="constrained")
    axes = fig.subplots(1, 2)
    sin_sw = validity[paper.SinusoidalAccelerationCase.name]
    sen_sw = validity[paper.SensorLevelCase.name]
    sen_ex = validity[paper.SensorLevelCase.name + ":exact"]
    rel = sin_sw.simulated / sin_sw.formula - 1.0
    axes[0].semilogx(sin_sw.values, 100 * rel, "o-", color="C0", ms=4)
    axes[0].set_xlabel("cone angle [arcsec]")
    axes[0].set_title("eq. (30): exact / closed form - 1", fontsize=10)
    axes[1].semilogx(
        sen_sw.values,
        100 * (sen_sw.simulated / sen_sw.formula - 1.0),
        "o-",
        color="C0",
        ms=4,
        label="against eq. (20)",
    )
    axes[1].semilogx(
        sen_ex.values,
        100 * (sen_ex.simulated / sen_ex.formula - 1.0),
        "s--",
        color="C2",
        ms=4,
        label="against the Bessel form",
    )
    axes[1].set_xlabel("dither amplitude [deg]")
    axes[1].set_title("eq. (20): exact / closed form - 1", fontsize=10)
    axes[1].legend(fontsize=8)
    for ax in axes:
        ax.set_ylabel("difference [%]")
        ax.axhline(-1.0, color="0.5", lw=0.8, ls=":")
        ax.axhline(1.0, color="0.5", lw=0.8, ls=":")
        ax.grid(alpha=0.3)
    fig.suptitle("Where the small-angle closed forms stop holding")
    return fig


def paper_table_html(rows: list[paper.CaseResult]) -> str:
    """The table of the three cases: the paper's figure, closed form, exact simulation."""
    head = (
        "case",
        "axis",
        "paper [deg/hr]",
        "closed form [deg/hr]",
        "exact simulation [deg/hr]",
        "note",
    )
    cells = [(*paper.row_cells(r), r.note) for r in rows]
    return table_html(head, cells, flagged=[r.flagged for r in rows])


def write_paper_report(folder: Path, *, quick: bool = False) -> Path:
    """Run the study and write ``index.html``, the figures and the table.

    Each file is written atomically; ``index.html`` last, so a complete
    ``index.html`` always refers to complete figures.

    Returns
    -------
    Path
        The ``index.html`` written.
    """
    study = run_paper_study(points=7 if quick else 13)
    folder = Path(folder)
    page = Page(
        folder,
        "flexure results of the source paper",
        "Flexure drift: the source paper's results recomputed",
    )
    page.intro(
        "Each case is computed from its closed form "
        "and from an exact-kinematics simulation (rotation vectors, no small-angle "
        "approximation; four-sample attitude algorithm; flexure on minus flexure off). "
        "Rows whose printed figure disagrees with the paper's own formula by more than "
        f"{100 * paper.FLAG_TOLERANCE:.0f}% are shaded."
    )
    page.html(paper_table_html(study.rows))
    page.figures(
        {
            "drift_vs_time.png": drift_time_figure(study.rows, study.runs),
            "drift_vs_phase.png": phase_figure(study.phase),
            "drift_vs_frequency.png": frequency_figure(study.frequency),
            "small_angle_validity.png": validity_figure(study.validity),
        },
        dpi=110,
    )
    write_text_atomic(
        folder / "table.json", json.dumps([r.as_json() for r in study.rows], indent=2) + "\n"
    )
    write_text_atomic(folder / "table.txt", paper.format_table(study.rows) + "\n")
    return page.write()
