"""Figures and the HTML report of a Monte Carlo campaign, from ``runs.csv`` and ``summary.json``.

The figure functions take the rows of ``runs.csv`` (:func:`read_runs`) and the
summary (:func:`read_summary`), so ``notebooks/04_monte_carlo.py`` and the
campaign's ``report.html`` (one page, figures embedded, written last) draw the
same pictures from the same files.
"""

from __future__ import annotations

import base64
import csv
import html
import json
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from flexobs import __version__
from flexobs.atomic import write_text_atomic
from flexobs.experiments.reports.html import STYLE, figure_png
from flexobs.models.flexure import BETA_NAMES

Row = dict[str, Any]


def _number(text: str) -> Any:
    if text == "":
        return None
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def read_runs(path: str | Path) -> list[Row]:
    """The rows of a ``runs.csv``, numbers as numbers and empty cells as None."""
    with open(path, newline="", encoding="utf-8") as f:
        return [
            {
                k: (v if k in ("status", "reason", "estimator", "method") else _number(v))
                for k, v in r.items()
            }
            for r in csv.DictReader(f)
        ]


def read_summary(path: str | Path) -> dict[str, Any]:
    """A campaign's ``summary.json``."""
    with open(path, encoding="utf-8") as f:
        out: dict[str, Any] = json.load(f)
    return out


def _label(entry: dict[str, Any]) -> str:
    sweep = ", ".join(f"{k.split('.')[-1]}={v}" for k, v in entry["sweep"].items())
    return entry["estimator"] + (f" [{sweep}]" if sweep else "")


def _groups(rows: list[Row]) -> dict[tuple[str, int], list[Row]]:
    out: dict[tuple[str, int], list[Row]] = {}
    for r in rows:
        if r["status"] == "ok":
            out.setdefault((r["estimator"], r["point"]), []).append(r)
    return out


def beta_error_figure(rows: list[Row]) -> Figure:
    """Each run's beta error (estimate minus truth) against its 3-sigma, per coefficient."""
    fig = Figure(figsize=(11, 3.8), layout="constrained")
    axes = fig.subplots(1, len(BETA_NAMES), sharey=True)
    groups = _groups(rows)
    for c, (key, rs) in enumerate(groups.items()):
        for ax, name in zip(axes, BETA_NAMES, strict=True):
            have = [r for r in rs if r.get(f"{name}_true") is not None]
            if not have:
                continue
            z = np.array([(r[name] - r[f"{name}_true"]) / r[f"{name}_sigma"] for r in have])
            x = c + 0.15 * np.linspace(-1.0, 1.0, z.size)
            ax.plot(x, z, "o", ms=3, color=f"C{c}", label=f"{key[0]} p{key[1]}")
    for ax, name in zip(axes, BETA_NAMES, strict=True):
        ax.axhline(3.0, color="0.4", ls="--", lw=0.8)
        ax.axhline(-3.0, color="0.4", ls="--", lw=0.8)
        ax.axhline(0.0, color="0.7", lw=0.6)
        ax.set_title(name, fontsize=10)
        ax.set_xticks([])
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("(estimate - truth) / sigma")
    if groups:
        axes[-1].legend(fontsize=7)
    fig.suptitle("Flexure-coefficient errors over their 1-sigma (dashed: 3 sigma)")
    return fig


def nees_figure(summary: dict[str, Any]) -> Figure:
    """The run-average NEES per epoch against its 95% band."""
    fig = Figure(figsize=(11, 3.8), layout="constrained")
    ax = fig.subplots()
    for c, e in enumerate(summary["estimators"]):
        n = e["nees"]
        if not n["epochs"]:
            continue
        ax.plot(
            n["t"],
            n["average"],
            lw=0.9,
            color=f"C{c}",
            label=f"{_label(e)}: {100 * n['fraction_in_band']:.0f}% in band",
        )
        lo, hi = n["band"]
        ax.axhspan(lo, hi, color=f"C{c}", alpha=0.12)
    ax.set_yscale("log")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("run-average NEES")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.suptitle("NEES averaged over the runs (shaded: two-sided 95% chi-square band)")
    return fig


def nis_figure(summary: dict[str, Any]) -> Figure:
    """Mean NIS of each aiding stream over its dimension, with its 95% band."""
    fig = Figure(figsize=(11, 3.6), layout="constrained")
    ax = fig.subplots()
    labels = []
    x = 0
    for c, e in enumerate(summary["estimators"]):
        for stream, s in e["nis"].items():
            lo, hi = s["band"]
            d = s["dof"]
            ax.plot([x, x], [lo / d, hi / d], color="0.5", lw=6, alpha=0.4)
            ax.plot([x], [s["mean"] / d], "o", color=f"C{c}")
            labels.append(f"{_label(e)}\n{stream}")
            x += 1
    ax.set_xticks(range(len(labels)), labels, fontsize=7)
    ax.axhline(1.0, color="0.6", lw=0.6)
    ax.set_ylabel("mean NIS / dimension")
    ax.grid(alpha=0.3)
    fig.suptitle("NIS per aiding stream (grey: 95% band of the mean)")
    return fig


def rmse_crlb_figure(summary: dict[str, Any]) -> Figure:
    """Root-mean-square beta error against the Cramér-Rao bound and the mean sigma."""
    fig = Figure(figsize=(11, 3.8), layout="constrained")
    ax = fig.subplots()
    entries = summary["estimators"]
    width = 0.8 / max(1, len(entries))
    x = np.arange(len(BETA_NAMES))
    entries = [e for e in entries if any(n in e["parameters"] for n in BETA_NAMES)]
    width = 0.8 / max(1, len(entries))
    for c, e in enumerate(entries):
        p = e["parameters"]
        rmse = [p.get(n, {}).get("rmse", np.nan) for n in BETA_NAMES]
        crlb = [p.get(n, {}).get("crlb") for n in BETA_NAMES]
        xs = x + (c - 0.5 * (len(entries) - 1)) * width
        ax.bar(xs, rmse, width * 0.9, color=f"C{c}", alpha=0.7, label=f"{_label(e)}: RMSE")
        ax.plot(xs, [np.nan if v is None else v for v in crlb], "k_", ms=14, mew=2)
    ax.plot([], [], "k_", ms=14, mew=2, label="CRLB (the filter's covariance)")
    ax.set_xticks(x, BETA_NAMES)
    ax.set_yscale("log")
    ax.set_ylabel("arcsec/g")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    fig.suptitle("Flexure coefficients: RMS error over the runs against the Cramér-Rao bound")
    return fig


def drift_figure(rows: list[Row]) -> Figure:
    """Attitude drift over each free-inertial window, by estimator (tilt and heading)."""
    fig = Figure(figsize=(11, 3.6), layout="constrained")
    axes = fig.subplots(1, 2)
    groups = _groups(rows)
    names = [f"{k[0]} p{k[1]}" for k in groups]
    found = False
    for c, rs in enumerate(groups.values()):
        for ax, what in zip(axes, ("tilt", "heading"), strict=True):
            cols = sorted(
                {
                    k
                    for r in rs
                    for k in r
                    if k.startswith("drift") and k.endswith(f"_{what}_arcsec")
                }
            )
            for j, col in enumerate(cols):
                v = np.array([abs(r[col]) for r in rs if r.get(col) is not None])
                x = c + 0.25 * (j - 0.5 * (len(cols) - 1)) / max(1, len(cols))
                ax.plot(
                    np.full(v.size, x),
                    v,
                    "o",
                    ms=4,
                    color=f"C{j}",
                    label=f"window {j}" if c == 0 else None,
                )
                found = True
    for ax, what in zip(axes, ("tilt", "heading"), strict=True):
        ax.set_xticks(range(len(names)), names, fontsize=8)
        ax.set_ylabel(f"|{what} drift| [arcsec]")
        ax.grid(alpha=0.3)
        if not found:
            ax.text(
                0.5,
                0.5,
                "no free-inertial windows in this campaign",
                ha="center",
                va="center",
                transform=ax.transAxes,
            )
        elif ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.suptitle("Attitude drift over the free-inertial windows (no aiding), per run")
    return fig


def _png64(fig: Figure) -> str:
    return base64.b64encode(figure_png(fig)).decode("ascii")


def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.4g}"
    return html.escape(str(v))


def write_report(path: Path, campaign: Any, rows: list[Row], summary: dict[str, Any]) -> Path:
    """``report.html``: the figures (embedded) and the summary's tables."""
    figures = {
        "flexure-coefficient errors": beta_error_figure(rows),
        "NEES": nees_figure(summary),
        "NIS": nis_figure(summary),
        "RMSE against the Cramér-Rao bound": rmse_crlb_figure(summary),
        "residual drift": drift_figure(rows),
    }
    body = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        "<title>flexobs: Monte Carlo campaign</title>",
        f"<style>{STYLE}</style></head><body>",
        "<h1>Monte Carlo campaign</h1>",
        f"<p>flexobs {html.escape(__version__)}; scenario <code>{html.escape(summary['scenario'])}"
        f"</code>, campaign seed {summary['seed']}; {summary['runs']} runs, "
        f"{summary['completed']} completed, {summary['failed']} failed.</p>",
        "<h2>Consistency</h2><table><tr><th>estimator</th><th>completed</th><th>failed</th>"
        "<th>mean NEES</th><th>states</th><th>95% band</th><th>epochs in band</th>"
        "<th>gate</th></tr>",
    ]
    for e in summary["estimators"]:
        n = e["nees"]
        b = "" if n["band"] is None else f"{n['band'][0]:.2f} - {n['band'][1]:.2f}"
        cls = "" if e["consistent"] else " class='flag'"
        body.append(
            f"<tr{cls}><td>{html.escape(_label(e))}</td><td>{e['completed']}</td>"
            f"<td>{e['failed']}</td><td>{_fmt(n['mean'])}</td><td>{n['states']}</td>"
            f"<td>{b}</td><td>{100 * n['fraction_in_band']:.0f}%</td>"
            f"<td>{'passed' if e['consistent'] else 'not passed'}</td></tr>"
        )
    body.append(
        "</table><h2>Flexure coefficients (arcsec/g)</h2><table><tr><th>estimator</th>"
        "<th>coefficient</th><th>RMSE</th><th>mean error</th><th>mean sigma</th>"
        "<th>CRLB</th><th>within 3 sigma</th></tr>"
    )
    for e in summary["estimators"]:
        for name in BETA_NAMES:
            p = e["parameters"].get(name)
            if p is None:
                continue
            body.append(
                f"<tr><td>{html.escape(_label(e))}</td><td>{name}</td><td>{_fmt(p['rmse'])}</td>"
                f"<td>{_fmt(p['mean_error'])}</td><td>{_fmt(p['mean_sigma'])}</td>"
                f"<td>{_fmt(p['crlb'])}</td><td>{100 * p['fraction_within_3sigma']:.0f}%</td></tr>"
            )
    body.append("</table>")
    if summary["failures"]:
        body.append("<h2>Failed runs</h2><table><tr><th>run</th><th>seed</th><th>reason</th></tr>")
        for f in summary["failures"]:
            body.append(
                f"<tr><td>{f['key']}</td><td>{f['seed']}</td>"
                f"<td style='text-align:left'>{html.escape(f['reason'])}</td></tr>"
            )
        body.append("</table>")
    for title, fig in figures.items():
        body.append(f"<h2>{html.escape(title)}</h2>")
        body.append(f"<img alt='{html.escape(title)}' src='data:image/png;base64,{_png64(fig)}'>")
    body.append("</body></html>")
    return write_text_atomic(path, "\n".join(body) + "\n")
