"""What every report shares: figures as PNG, HTML tables, and the page written last.

A report is a folder: its figures as PNG files, its tables as JSON or text, and
``index.html``, which shows the tables and embeds the figures (base64), so that
the page alone can be mailed or archived. Every file is written atomically and
``index.html`` last, so a complete ``index.html`` always refers to complete files.
"""

from __future__ import annotations

import base64
import html
import io
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from flexobs import __version__
from flexobs.atomic import write_bytes_atomic, write_text_atomic

if TYPE_CHECKING:
    from matplotlib.figure import Figure, SubFigure

__all__ = ["STYLE", "Page", "figure_png", "table_html"]

STYLE = """
body { font-family: sans-serif; max-width: 1150px; margin: 2em auto; color: #222; }
table { border-collapse: collapse; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 4px 8px; vertical-align: top; }
td.num { text-align: right; }
th { background: #eee; }
tr.flag td { background: #fff3e0; }
img { max-width: 100%; }
"""


def figure_png(fig: Figure | SubFigure, *, dpi: float = 100.0) -> bytes:
    """The figure rendered as PNG bytes (no pyplot state involved).

    Parameters
    ----------
    fig : Figure or SubFigure
        A subfigure is rendered with the whole figure it belongs to.
    dpi : float
        Dots per inch.
    """
    from matplotlib.figure import Figure

    root = fig if isinstance(fig, Figure) else fig.figure
    buf = io.BytesIO()
    root.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def table_html(
    head: Sequence[str],
    rows: Iterable[Sequence[str]],
    *,
    flagged: Iterable[bool] | None = None,
) -> str:
    """An HTML table of already formatted cells (escaped here).

    Parameters
    ----------
    head : sequence of str
        Column headings.
    rows : iterable of sequences of str
        One sequence of cells per row, as long as ``head``.
    flagged : iterable of bool, optional
        Per row: shade it (``class="flag"``).
    """
    out = ["<table>", "<tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>"]
    rows = list(rows)
    flags = [False] * len(rows) if flagged is None else list(flagged)
    for cells, flag in zip(rows, flags, strict=True):
        if len(cells) != len(head):
            raise ValueError(f"a row has {len(cells)} cells, the table {len(head)} columns")
        cls = ' class="flag"' if flag else ""
        out.append(f"<tr{cls}>" + "".join(f"<td>{html.escape(c)}</td>" for c in cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


class Page:
    """One report folder: add text, tables and figures in order, then :meth:`write`.

    Parameters
    ----------
    folder : Path
        Where the report goes (created if missing).
    title : str
        The page title (shown as ``flexobs: TITLE``).
    heading : str, optional
        The first heading (default: the title).
    """

    def __init__(self, folder: Path, title: str, heading: str | None = None) -> None:
        self.folder = Path(folder)
        self.title = title
        self._body: list[str] = [f"<h1>{html.escape(heading or title)}</h1>"]

    def heading(self, text: str) -> None:
        """A section heading (escaped)."""
        self._body.append(f"<h2>{html.escape(text)}</h2>")

    def html(self, fragment: str) -> None:
        """A fragment of HTML as given (the caller escapes what it inserts)."""
        self._body.append(fragment)

    def intro(self, text_html: str) -> None:
        """A paragraph opening with the flexobs version; ``text_html`` is HTML."""
        self._body.append(f"<p>flexobs {html.escape(__version__)}. {text_html}</p>")

    def figures(self, figures: Mapping[str, Figure | SubFigure], *, dpi: float = 100.0) -> None:
        """Write each figure as ``folder/NAME`` (PNG, atomically) and embed it in the page.

        The section heading is the file name without ``.png``, underscores as spaces.
        """
        for name, fig in figures.items():
            data = figure_png(fig, dpi=dpi)
            write_bytes_atomic(self.folder / name, data)
            b64 = base64.b64encode(data).decode("ascii")
            self.heading(name.removesuffix(".png").replace("_", " "))
            self._body.append(f"<img alt='{html.escape(name)}' src='data:image/png;base64,{b64}'>")

    def write(self) -> Path:
        """Write ``folder/index.html`` (atomically); returns its path."""
        page = [
            "<!doctype html><html><head><meta charset='utf-8'>",
            f"<title>flexobs: {html.escape(self.title)}</title>",
            f"<style>{STYLE}</style></head><body>",
            *self._body,
            "</body></html>",
        ]
        return write_text_atomic(self.folder / "index.html", "\n".join(page) + "\n")
