"""The HTML report of the flight study (:mod:`flexobs.experiments.studies.flight`)."""

from __future__ import annotations

import html
import json
import math
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

from flexobs.atomic import write_text_atomic
from flexobs.experiments.reports.drift import drift_figure
from flexobs.experiments.reports.html import Page, table_html
from flexobs.experiments.reports.result_plots import beta_figure, error_figure
from flexobs.experiments.results import read_result
from flexobs.experiments.studies.flight import (
    SCENARIO,
    SMOOTHER,
    FlightStudy,
    beta_table,
    drift_summary,
    findings,
    run_flight_study,
    where_learned,
)
from flexobs.models import units

__all__ = ["attitude_figure", "report_flight_study", "write_flight_report"]

LABELS = {
    "plain": "plain filter",
    "flexure": "flexure filter",
    "oracle": "oracle filter",
    SMOOTHER: "GTSAM smoother",
}


def attitude_figure(study: FlightStudy) -> Figure:
    """Attitude error of every estimator over time, with the outages shaded."""
    fig = Figure(figsize=(11, 7), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    runs = dict(study.runs)
    if study.smoother is not None:
        runs[SMOOTHER] = study.smoother
    for name, est in runs.items():
        e = est.file.errors["nav"]
        step = max(1, e["t"].size // 5000)
        for k, ax in enumerate(axes):
            ax.plot(
                e["t"][::step],
                e["attitude"][::step, k] / units.ARCSEC,
                lw=0.8,
                label=LABELS.get(name, name),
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
    return "" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def _vec(v: list[float] | None, digits: int = 5) -> str:
    return "" if v is None else ", ".join(f"{x:+.{digits}f}" for x in v)


def write_flight_report(folder: Path, *, duration: float | None = None) -> Path:
    """Run the study into ``folder`` and write its report there (:func:`report_flight_study`)."""
    folder = Path(folder)
    return report_flight_study(run_flight_study(folder, duration=duration), folder)


def _metrics(study: FlightStudy) -> dict[str, dict[str, Any]]:
    out = {k: v.summary["metrics"].get("smoothed", {}) for k, v in study.runs.items()}
    if study.smoother is not None:
        out[SMOOTHER] = study.smoother.summary["metrics"].get("smoothed", {})
    return out


def report_flight_study(study: FlightStudy, folder: Path) -> Path:
    """Write the report of a study run into ``folder``; returns ``index.html``.

    Beside the study's data set and result files: the figures as PNG,
    ``summary.json`` with the tables' numbers (beta in arcsec/g, drifts in
    arcsec and deg/hr, the observability report, the findings in words) and
    ``index.html``, written last, so it never refers to missing files.
    """
    folder = Path(folder)
    flex = read_result(folder / "result-flexure.h5")
    table = beta_table(study)
    metrics = _metrics(study)
    drift = drift_summary(study)
    words = findings(study)
    obs = study.observability
    summary = {
        "scenario": SCENARIO,
        "findings": words,
        "beta_arcsec_per_g": table,
        "outages": [
            {"start_s": o.start, "end_s": o.end, "attitude_drift_arcsec": o.drift_arcsec}
            for o in study.outages
        ],
        "drift_deg_per_hr": drift,
        "observability": {
            "coefficients": obs.get("coefficients", {}),
            "directions": obs.get("directions", []),
            "where_learned": {n: list(v) for n, v in where_learned(obs).items()},
        },
        "metrics": metrics,
        "flexure_drift_deg_per_hr_by_phase": study.phase_drift,
        "rectified_products_by_phase": study.phase_products,
        "seconds": {"total": study.seconds, **study.seconds_by_step},
    }
    write_text_atomic(folder / "summary.json", json.dumps(summary, indent=2) + "\n")
    names = list(metrics)
    page = Page(
        folder, "flexure estimation in flight", "Estimating the flexure coefficients in flight"
    )
    page.intro(
        f"Scenario <code>{SCENARIO}</code>: the "
        "flight-vibration mission with flight-phase random vibration through the isolator, "
        "GNSS position and velocity at 1 Hz with GNSS outages, a navigation-grade RLG IMU "
        "with all its errors. Three error-state Kalman filters with RTS smoothing: "
        "<em>plain</em> (the grade's default states without beta), <em>flexure</em> (the "
        "default, with the six beta) and "
        "<em>oracle</em> (the plain filter's states, the gyros compensated with the true beta)"
        + (
            ", and the GTSAM batch smoother with the flexure filter's states"
            if study.smoother is not None
            else ""
        )
        + f". Study time {study.seconds:.0f} s."
    )
    page.heading("The answer in short")
    page.html("<ul>" + "".join(f"<li>{html.escape(w)}</li>" for w in words) + "</ul>")

    page.heading("Flexure coefficients (arcsec/g): filter (RTS) and smoother")
    head = ["coefficient", "true", "filter estimate", "filter 1-sigma"]
    if study.smoother is not None:
        head += ["smoother estimate", "smoother 1-sigma"]
    rows = []
    for r in table:
        cells = [r["name"], _fmt(r["true"]), _fmt(r["estimate"]), _fmt(r["sigma"])]
        if study.smoother is not None:
            cells += [_fmt(r["smoother_estimate"]), _fmt(r["smoother_sigma"])]
        rows.append(tuple(cells))
    page.html(table_html(tuple(head), rows))

    if obs:
        page.heading("What the flight makes observable")
        page.html(
            "<p>Posterior over prior sigma of each coefficient in the flexure filter "
            "(<code>flexobs observability</code>): <em>observable</em> at most 0.3, "
            "<em>weak</em> 0.3-0.9, <em>unobservable</em> above. The flight phase named is "
            "the one that removed most of the coefficient's prior variance.</p>"
        )
        learned = where_learned(obs)
        page.html(
            table_html(
                ("coefficient", "ratio", "class", "learned mostly in", "variance removed there"),
                [
                    (n, f"{c['ratio']:.2f}", c["class"], learned[n][0], f"{learned[n][1]:.3f}")
                    for n, c in obs["coefficients"].items()
                ],
            )
        )
        page.html("<p>The combinations (eigen-directions of the normalised covariance):</p>")
        page.html(
            table_html(
                ("combination", "ratio", "class"),
                [
                    (html.escape(d["combination"]), f"{d['ratio']:.2f}", d["class"])
                    for d in obs["directions"]
                ],
            )
        )

    page.heading("RMS errors of the smoothed solution")
    page.html(
        table_html(
            ("estimator", "tilt (arcsec)", "heading (arcsec)", "position (m)"),
            [
                (
                    LABELS.get(name, name),
                    _fmt(metrics[name].get("rms_tilt_error_arcsec"), 2),
                    _fmt(metrics[name].get("rms_heading_error_arcsec"), 2),
                    _fmt(metrics[name].get("rms_position_error_m"), 2),
                )
                for name in names
            ],
        )
    )

    if drift["outages"]:
        page.heading("Flexure drift left over the GNSS outages (deg/hr, N, E, D)")
        page.html(
            "<p>From the sensed regressors of each outage: <em>uncorrected</em> is "
            "<code>beta_true Phi</code>, what flexure does with no correction; each "
            "estimator's <em>left</em> is <code>(beta_true - beta_hat) Phi</code> with its "
            "own beta, and <em>predicted</em> the 1-sigma of it from its beta covariance, "
            "<code>sqrt diag(Phi P_beta Phi^T)</code> (<code>flexobs drift</code>). "
            "The oracle leaves none.</p>"
        )
        cols = [("uncorrected", "uncorrected"), ("flexure_flexure", "flexure filter left")]
        cols.append(("flexure_predicted_sigma", "predicted 1-sigma"))
        if study.smoother is not None:
            cols += [
                (f"{SMOOTHER}_flexure", "smoother left"),
                (f"{SMOOTHER}_predicted_sigma", "smoother 1-sigma"),
            ]
        page.html(
            table_html(
                ("outage", *(c[1] for c in cols)),
                [
                    (f"{o['start_s']:.0f}-{o['end_s']:.0f} s", *(_vec(o.get(k)) for k, _ in cols))
                    for o in drift["outages"]
                ],
            )
        )
        page.heading("Measured attitude drift rate over the outages (deg/hr, N, E, D)")
        page.html(
            "<p>The change of each filter's attitude error over the outage (free inertial) "
            "over its length: flexure and every other error together.</p>"
        )
        filters = [
            n for n in study.runs if drift["outages"] and f"{n}_drift" in drift["outages"][0]
        ]
        page.html(
            table_html(
                ("outage", *(LABELS[n] for n in filters)),
                [
                    (
                        f"{o['start_s']:.0f}-{o['end_s']:.0f} s",
                        *(_vec(o.get(f"{n}_drift")) for n in filters),
                    )
                    for o in drift["outages"]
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
    page.heading("Attitude error change over the GNSS outages (arcsec, N, E, D)")
    order = [n for n in names if study.outages and n in study.outages[0].drift_arcsec]
    page.html(
        "<p>The filters run free inertial in the outages; the smoother's solution there is "
        "bridged by the fixes after the outage, so its change is not a drift.</p>"
    )
    page.html(
        table_html(
            ("outage", *(LABELS.get(n, n) for n in order)),
            [
                (
                    f"{o.start:.0f}-{o.end:.0f} s",
                    *(", ".join(f"{v:+.1f}" for v in o.drift_arcsec[n]) for n in order),
                )
                for o in study.outages
            ],
        )
    )
    figures = {
        "attitude_error.png": attitude_figure(study),
        "beta_convergence.png": beta_figure(flex),
        "flexure_filter_errors.png": error_figure(flex),
    }
    if study.drift is not None and study.drift.windows:
        figures["outage_drift.png"] = drift_figure(study.drift)
    page.figures(figures)
    return page.write()
