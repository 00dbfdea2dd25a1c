"""Figure of the excitation-design sweep: every profile's coefficient ratios at a glance."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.colors import BoundaryNorm, ListedColormap
from matplotlib.figure import Figure

from flexobs.atomic import write_bytes_atomic
from flexobs.estimators import observability as ob
from flexobs.experiments.reports.html import figure_png


def ratio_figure(frame: Any) -> Figure:
    """Posterior/prior sigma of each coefficient (columns) per profile (rows), by class colour.

    ``frame`` is the table of :func:`flexobs.design`.
    """
    coef = frame[frame["kind"] == "coefficient"]
    profiles = list(dict.fromkeys(coef["profile"]))
    names = list(dict.fromkeys(coef["name"]))
    table = coef.pivot(index="profile", columns="name", values="ratio").loc[profiles, names]
    values = table.to_numpy(dtype=float)
    fig = Figure(figsize=(8.5, 0.26 * len(profiles) + 1.6), layout="constrained")
    ax = fig.subplots()
    cmap = ListedColormap(["#4c9f70", "#e0b040", "#c8553d"])
    norm = BoundaryNorm([0.0, ob.OBSERVABLE_MAX, ob.WEAK_MAX, 1.0001], cmap.N)
    ax.imshow(values, cmap=cmap, norm=norm, aspect="auto")
    for (i, j), v in np.ndenumerate(values):
        ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=7)
    ax.set_xticks(range(len(names)), names, fontsize=8)
    ax.set_yticks(range(len(profiles)), profiles, fontsize=7)
    ax.set_title(
        "posterior / prior sigma (green observable <= 0.3, amber weak <= 0.9, red unobservable)",
        fontsize=9,
    )
    return fig


def write_figure(frame: Any, folder: Path) -> Path:
    """``folder/design.png``, written atomically."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "design.png"
    write_bytes_atomic(path, figure_png(ratio_figure(frame)))
    return path
