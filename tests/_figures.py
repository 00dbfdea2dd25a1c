"""What a matplotlib figure says: titles, axis labels and the data of its lines.

Shared by the tests of the reports and the notebooks (whose kernel runs
:func:`describe_figure` from its source), so that they check the content of a
figure rather than that an image exists.
"""

from __future__ import annotations

from typing import Any


def describe_figure(fig: Any) -> dict[str, Any]:
    """``{"suptitle", "axes": [{"title", "xlabel", "ylabel", "lines": {label: [x, y]}}]}``.

    Lines without a label (matplotlib's ``_child`` names) are listed under their
    index; the data are plain lists, so the description is JSON.
    """
    sup = getattr(fig, "_suptitle", None)
    axes = []
    for ax in fig.axes:
        lines = {}
        for k, line in enumerate(ax.get_lines()):
            label = line.get_label()
            key = str(k) if label.startswith("_") else label
            lines[key] = [
                [float(v) for v in line.get_xdata()],
                [float(v) for v in line.get_ydata()],
            ]
        axes.append(
            {
                "title": ax.get_title(),
                "xlabel": ax.get_xlabel(),
                "ylabel": ax.get_ylabel(),
                "lines": lines,
            }
        )
    return {"suptitle": "" if sup is None else sup.get_text(), "axes": axes}
