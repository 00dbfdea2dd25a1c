"""Figures of the residual-drift analysis (:mod:`flexobs.experiments.drift`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from flexobs.atomic import write_bytes_atomic, write_text_atomic
from flexobs.experiments.drift import AXES, DriftStudy, drift_json
from flexobs.experiments.reports.html import figure_png
from flexobs.experiments.results import write_result
from flexobs.models import units

__all__ = ["drift_figure", "write_drift_outputs"]


def drift_figure(study: DriftStudy) -> Figure:
    """Per window and axis: each filter's drift rate, the flexure part and its predicted sigma.

    One panel per navigation axis; in each window a group of bars: the measured drift
    rate of each filter (solid), the flexure part left by each (hatched), and the flexure
    filter's predicted 1-sigma of it as an error bar on its hatched bar.
    """
    fig = Figure(figsize=(11, 7), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    runs = list(study.runs)
    bars = [(n, "drift") for n in runs] + [(n, "flexure") for n in runs if n != "oracle"]
    width = 0.8 / max(len(bars), 1)
    x = np.arange(len(study.windows))
    colours = {n: f"C{i}" for i, n in enumerate(runs)}
    for k, ax in enumerate(axes):
        for b, (name, what) in enumerate(bars):
            values, errors = [], []
            for w in study.windows:
                v = (w.rate if what == "drift" else w.flexure).get(name)
                values.append(np.nan if v is None else v[k] / units.DEG_PER_HR)
                P = w.predicted.get(name) if what == "flexure" else None
                errors.append(0.0 if P is None else np.sqrt(max(P[k, k], 0.0)) / units.DEG_PER_HR)
            ax.bar(
                x + b * width,
                values,
                width,
                yerr=errors if any(errors) else None,
                color=colours[name],
                hatch="//" if what == "flexure" else None,
                alpha=0.5 if what == "flexure" else 1.0,
                label=f"{name} filter: {what if what == 'drift' else 'flexure part'}",
            )
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.set_ylabel(f"{AXES[k]} (deg/hr)")
    axes[0].legend(fontsize=8, ncol=3)
    axes[-1].set_xticks(
        x + 0.4 - width / 2, [f"{w.start:.0f}-{w.end:.0f} s" for w in study.windows]
    )
    axes[-1].set_xlabel("free-inertial window; error bars: predicted 1-sigma of the residual")
    fig.suptitle("attitude drift rate in the free-inertial windows")
    return fig


def write_drift_outputs(study: DriftStudy, folder: Path) -> list[Path]:
    """``drift.json``, ``drift.png`` and each filter's result file into ``folder``."""
    import json

    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for name, est in study.runs.items():
        path = folder / f"result-{name}.h5"
        write_result(path, est.file)
        out.append(path)
    out.append(
        write_text_atomic(folder / "drift.json", json.dumps(drift_json(study), indent=2) + "\n")
    )
    out.append(write_bytes_atomic(folder / "drift.png", figure_png(drift_figure(study))))
    return out
