"""The HTML report of the flight study (:mod:`flexobs.experiments.studies.flight`)."""

from __future__ import annotations

import json
from pathlib import Path

from matplotlib.figure import Figure

from flexobs.atomic import write_text_atomic
from flexobs.experiments.reports.html import Page, table_html
from flexobs.experiments.reports.result_plots import beta_figure, error_figure
from flexobs.experiments.results import read_result
from flexobs.experiments.studies.flight import (
    FILTERS,
    SCENARIO,
    FlightStudy,
    beta_table,
    run_flight_study,
)
from flexobs.models import units

__all__ = ["attitude_figure", "report_flight_study", "write_flight_report"]


def attitude_figure(study: FlightStudy) -> Figure:
    """Attitude error of both filters over time, with the outages shaded."""
    fig = Figure(figsize=(11, 7), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    for name, est in study.runs.items():
        e = est.file.errors["nav"]
        step = max(1, e["t"].size // 5000)
        for k, ax in enumerate(axes):
            ax.plot(
                e["t"][::step],
                e["attitude"][::step, k] / units.ARCSEC,
                lw=0.8,
                label=f"{name} filter",
            )
    for k, ax in enumerate(axes):
        for o in study.outages:
            ax.axvspan(o.start, o.end, color="0.9")
        ax.set_ylabel(f"{'NED'[k]} (arcsec)")
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("t (s); shaded: GNSS outages")
    fig.suptitle("attitude error against truth (truth minus estimate)")
    return fig


def _fmt(x: float | None, digits: int = 3) -> str:
    return "" if x is None else f"{x:.{digits}f}"


def write_flight_report(folder: Path, *, duration: float | None = None) -> Path:
    """Run the study into ``folder`` and write its report there (:func:`report_flight_study`)."""
    folder = Path(folder)
    return report_flight_study(run_flight_study(folder, duration=duration), folder)


def report_flight_study(study: FlightStudy, folder: Path) -> Path:
    """Write the report of a study run into ``folder``; returns ``index.html``.

    Beside the study's data set and result files: the figures as PNG,
    ``summary.json`` with the tables' numbers (beta in arcsec/g, drifts in
    arcsec and deg/hr) and ``index.html``, written last, so it never refers to
    missing files.
    """
    folder = Path(folder)
    flex = read_result(folder / "result-flexure.h5")
    table = beta_table(study)
    summary = {
        "scenario": SCENARIO,
        "beta_arcsec_per_g": table,
        "outages": [
            {"start_s": o.start, "end_s": o.end, "attitude_drift_arcsec": o.drift_arcsec}
            for o in study.outages
        ],
        "metrics": {k: v.summary["metrics"] for k, v in study.runs.items()},
        "flexure_drift_deg_per_hr_by_phase": study.phase_drift,
    }
    write_text_atomic(folder / "summary.json", json.dumps(summary, indent=2) + "\n")
    m = {k: v.summary["metrics"].get("smoothed", {}) for k, v in study.runs.items()}
    page = Page(
        folder, "flexure estimation in flight", "Estimating the flexure coefficients in flight"
    )
    page.intro(
        f"Scenario <code>{SCENARIO}</code>: the "
        "flight-vibration mission with flight-phase random vibration through the isolator, "
        "GNSS position and velocity at 1 Hz with GNSS outages, a navigation-grade RLG IMU "
        "with all its errors. Two error-state Kalman filters with RTS smoothing: "
        "<em>plain</em> (15 states) and <em>flexure</em> (21 states, the six beta added). "
        f"Study time {study.seconds:.0f} s."
    )
    page.heading("Flexure coefficients (arcsec/g), smoothed")
    page.html(
        table_html(
            ("coefficient", "true", "estimate", "1-sigma"),
            [(r["name"], _fmt(r["true"]), _fmt(r["estimate"]), _fmt(r["sigma"])) for r in table],
        )
    )
    page.heading("RMS errors of the smoothed solution")
    page.html(
        table_html(
            ("filter", "tilt (arcsec)", "heading (arcsec)", "position (m)"),
            [
                (
                    name,
                    _fmt(m[name].get("rms_tilt_error_arcsec"), 2),
                    _fmt(m[name].get("rms_heading_error_arcsec"), 2),
                    _fmt(m[name].get("rms_position_error_m"), 2),
                )
                for name in FILTERS
            ],
        )
    )
    page.heading("What the true flexure does in each flight phase")
    page.html(
        "<p>Drift of each gyro from the true beta and the mean rectified products of the "
        "phase (eqs. 25-26), in deg/hr. Turns add gravity times the yaw rate to "
        "<code>f_z w_z</code>; the random vibration adds what the isolator's rocking "
        "modes correlate. For comparison, the gyro bias of this grade is 0.005 deg/hr.</p>"
    )
    page.html(
        table_html(
            ("phase", "x gyro", "y gyro", "z gyro"),
            [(name, *(f"{v:+.5f}" for v in d)) for name, d in study.phase_drift.items()],
        )
    )
    page.heading("Attitude drift over the GNSS outages (arcsec, N, E, D)")
    page.html(
        table_html(
            ("outage", *(f"{n} filter" for n in FILTERS)),
            [
                (
                    f"{o.start:.0f}-{o.end:.0f} s",
                    *(", ".join(f"{v:+.1f}" for v in o.drift_arcsec[n]) for n in FILTERS),
                )
                for o in study.outages
            ],
        )
    )
    page.figures(
        {
            "attitude_error.png": attitude_figure(study),
            "beta_convergence.png": beta_figure(flex),
            "flexure_filter_errors.png": error_figure(flex),
        }
    )
    return page.write()
