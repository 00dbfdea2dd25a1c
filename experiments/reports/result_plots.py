"""Figures of an estimation result: errors against truth with 3-sigma bounds, beta convergence."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure, SubFigure

from flexobs.estimators.state import NAV_ERROR, NAV_ERROR_SIZE
from flexobs.experiments.reports.html import figure_png
from flexobs.experiments.results import ResultFile
from flexobs.models import units
from flexobs.models.flexure import BETA_NAMES

_AXES = ("N", "E", "D")


def error_figure(
    r: ResultFile, fig: Figure | SubFigure | None = None, *, smoothed: bool = False
) -> Figure | SubFigure:
    """Attitude, velocity and position errors (truth minus estimate) with +-3 sigma.

    Without truth in the data set, only the 3-sigma bounds are drawn.
    """
    fig = fig or Figure(figsize=(12, 8), layout="constrained")
    axes = fig.subplots(3, 3, sharex=True)
    src = r.smoothed if smoothed and r.smoothed is not None else r.nav
    t_all = src["t"]
    sig = src["sigma"]
    err = r.errors.get("smoothed" if smoothed else "nav")
    rows = (
        ("attitude", units.ARCSEC, "arcsec"),
        ("velocity", 1.0, "m/s"),
        ("position", 1.0, "m"),
    )
    step = max(1, t_all.size // 4000)
    for i, (name, scale, unit) in enumerate(rows):
        for j in range(3):
            ax = axes[i, j]
            s = 3.0 * sig[::step, NAV_ERROR[name]][:, j] / scale
            ax.fill_between(t_all[::step], -s, s, color="0.85", label="3-sigma")
            if err is not None and err["t"].size:
                ax.plot(err["t"][::step], err[name][::step, j] / scale, lw=0.8, label="error")
            ax.set_title(f"{name} {_AXES[j]}", fontsize=9)
            if j == 0:
                ax.set_ylabel(unit)
            if i == 2:
                ax.set_xlabel("t (s)")
    axes[0, 0].legend(fontsize=8, loc="upper right")
    label = "smoothed" if smoothed else "filter"
    fig.suptitle(f"navigation errors against truth ({label}), with 3-sigma bounds")
    return fig


def beta_figure(r: ResultFile, fig: Figure | SubFigure | None = None) -> Figure | SubFigure:
    """Each beta estimate over time with its 1-sigma band, and the true value where known."""
    names = r.state_names
    fig = fig or Figure(figsize=(12, 6), layout="constrained")
    axes = fig.subplots(2, 3, sharex=True).ravel()
    if "beta_xy" not in names:
        fig.suptitle("this filter did not estimate the flexure coefficients")
        return fig
    t = r.epochs["t"]
    truth = r.attrs.get("truth_parameters") or {}
    for ax, name in zip(axes, BETA_NAMES, strict=True):
        k = names.index(name)
        v = r.epochs["params"][:, k - NAV_ERROR_SIZE] / units.ARCSEC_PER_G
        s = r.epochs["sigma"][:, k] / units.ARCSEC_PER_G
        ax.fill_between(t, v - s, v + s, color="C0", alpha=0.25, label="1-sigma")
        ax.plot(t, v, color="C0", lw=1.0, label="filter")
        if r.smoothed is not None:
            ax.axhline(
                r.smoothed["params"][-1, k - NAV_ERROR_SIZE] / units.ARCSEC_PER_G,
                color="C2",
                lw=1.0,
                label="smoothed",
            )
        if f"flexure_{name}" in truth:
            ax.axhline(
                truth[f"flexure_{name}"] / units.ARCSEC_PER_G,
                color="k",
                ls="--",
                lw=1.0,
                label="true",
            )
        ax.set_title(name, fontsize=9)
        ax.set_ylabel("arcsec/g")
        ax.set_xlabel("t (s)")
    axes[0].legend(fontsize=8)
    fig.suptitle("convergence of the flexure coefficients")
    return fig


def result_png(r: ResultFile, dpi: float = 100.0) -> bytes:
    """Both figures, one above the other, as one PNG."""
    fig = Figure(figsize=(12, 14), layout="constrained")
    top, bottom = np.asarray(fig.subfigures(2, 1, height_ratios=(8, 6))).ravel()
    error_figure(r, top)
    beta_figure(r, bottom)
    return figure_png(fig, dpi=dpi)
