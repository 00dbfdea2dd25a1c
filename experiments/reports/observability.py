"""Observability report of an estimation result: tables, JSON and figures.

The numbers come from :mod:`flexobs.estimators.observability`; this module reads
them out of a result file (``/covariance``, ``/linearisation``, the data set's
flight phases) and lays them out (``docs/estimation.md``, "Observability").
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from flexobs.atomic import write_bytes_atomic
from flexobs.errors import DataError
from flexobs.estimators import observability as ob
from flexobs.experiments.reports.html import figure_png
from flexobs.experiments.results import ResultFile
from flexobs.models import units

FloatArray = NDArray[np.float64]

UNIT = "arcsec/g"
BIAS_AXES = ("gyro_bias_x", "gyro_bias_y", "gyro_bias_z")


@dataclass(frozen=True)
class Segment:
    """A named stretch of the run: a flight phase (all its windows) or an equal slice."""

    name: str
    windows: tuple[tuple[float, float], ...]


def segments_of(r: ResultFile, count: int = 6) -> list[Segment]:
    """The data set's flight phases, or ``count`` equal slices of the run when it has none."""
    phases = (r.attrs.get("dataset") or {}).get("phases") or {}
    t = r.epochs["t"]
    if phases:
        return [
            Segment(str(name), tuple((float(a), float(b)) for a, b in windows))
            for name, windows in phases.items()
        ]
    t0 = float(t[0]) - float(t[1] - t[0]) if t.size > 1 else 0.0
    edges = np.linspace(t0, float(t[-1]), count + 1)
    return [
        Segment(f"segment {i + 1}", ((float(edges[i]), float(edges[i + 1])),)) for i in range(count)
    ]


def posterior_group(r: ResultFile) -> tuple[str, dict[str, FloatArray]]:
    """The per-epoch covariance to analyse: ``filtered`` (a filter), else ``smoothed``.

    A smoother that keeps only its own marginals fills ``/covariance/smoothed``; its
    last epoch holds every measurement as a filter's does.
    """
    for name in ("filtered", "smoothed"):
        g = r.covariance.get(name)
        if g and "beta" in g:
            return name, g
    return "", {}


def _require(r: ResultFile, path: Path) -> tuple[list[str], dict[str, FloatArray]]:
    if r.attrs.get("status") != "ok":
        raise DataError(
            f"the run failed ({r.attrs.get('reason', '')})", file=path, field="/@status"
        )
    names = [s for s in r.state_names if s.startswith("beta_")]
    if not names:
        raise DataError(
            "the result has no beta states (filter.states)", file=path, field="/@state_names"
        )
    _, cov = posterior_group(r)
    prior = r.covariance.get("prior")
    if not cov:
        raise DataError(
            "the result keeps no beta covariance (written by an older flexobs?)",
            file=path,
            field="/covariance",
        )
    if not prior or "beta" not in prior:
        raise DataError(
            "the result keeps no prior covariance of beta", file=path, field="/covariance/prior"
        )
    return names, cov


def _direction_json(d: ob.Direction, names: list[str]) -> dict[str, Any]:
    return {
        "weights": {n: round(float(w), 2) for n, w in zip(names, d.weights, strict=True)},
        "combination": ob.describe(d.weights, names),
        "ratio": d.ratio,
        "class": d.cls,
    }


def _information_json(bi: ob.BetaInformation, names: list[str]) -> dict[str, Any]:
    return {
        "rank": bi.rank,
        "condition": bi.condition if np.isfinite(bi.condition) else None,
        "directions": [_direction_json(d, names) for d in bi.directions],
    }


def linear_system_analysis(
    r: ResultFile, segments: list[Segment], beta_names: list[str]
) -> dict[str, Any] | None:
    """Point of view of the linear system (``/linearisation``), or None when the file has none."""
    lin = r.linearisation
    if lin is None:
        return None
    system = ob.LinearSystem(lin["Phi"], lin["Q"], lin["information"], lin["P0"])
    names = r.state_names
    beta = [names.index(n) for n in beta_names]
    t = lin["t"]
    prior_b = lin["P0"][np.ix_(beta, beta)]
    recursion = ob.covariance_recursion(system, beta)
    rec_ratio = ob.coefficient_ratios(recursion[-1], prior_b)
    filt_ratio = ob.coefficient_ratios(posterior_group(r)[1]["beta"][-1], prior_b)
    # the stretches in time order: every window of every segment
    windows = sorted((a, b, s.name) for s in segments for a, b in s.windows)
    edges = [float(t[0]) - 1.0] + [b for _, b, _ in windows[:-1]] + [float(t[-1]) + 1.0]
    bounds = ob.segment_bounds(t, edges)
    grams = ob.gramians(system, bounds)
    labels = []
    for lo in bounds[:-1]:
        tk = t[lo]
        label = next((nm for a, b, nm in windows if a <= tk <= b), windows[-1][2])
        labels.append(label)
    # prior information of the other states, normalised (the priors are diagonal here)
    prior_info = system.prior_information()
    total = np.zeros_like(grams[0])
    for G, lo in zip(grams, bounds[:-1], strict=True):
        M = ob.transition(system, -1, lo)  # from the initial state, where the prior is
        total += M.T @ G @ M
    stripped = sum(grams[1:], grams[0])
    per_segment = []
    for G, lo, hi, label in zip(grams, bounds[:-1], bounds[1:], labels, strict=True):
        item = {"name": label, "t": [float(t[lo]), float(t[hi - 1])]}
        item.update(_information_json(ob.beta_information(G, beta), beta_names))
        per_segment.append(item)
    rec_dirs = ob.directions(ob.normalised(recursion[-1], prior_b))
    return {
        "recursion": {
            "coefficients": {
                n: {"ratio": float(x), "class": ob.classify(float(x))}
                for n, x in zip(beta_names, rec_ratio, strict=True)
            },
            "directions": [_direction_json(d, beta_names) for d in rec_dirs],
            "max_ratio_difference_from_filter": float(np.max(np.abs(rec_ratio - filt_ratio))),
        },
        "whole_run": _information_json(ob.beta_information(total, beta), beta_names),
        "whole_run_with_priors": _information_json(
            ob.beta_information(total, beta, prior_info), beta_names
        ),
        "stripped": _information_json(ob.beta_information(stripped, beta), beta_names),
        "segments": per_segment,
    }


def analyse(r: ResultFile, path: Path, *, segment_count: int = 6) -> dict[str, Any]:
    """The whole report as one JSON-ready dict (see ``flexobs observability --json``)."""
    names, cov = _require(r, path)
    prior = r.covariance["prior"]
    P0, P = prior["beta"], cov["beta"][-1]
    scale = units.ARCSEC_PER_G
    ratios = ob.coefficient_ratios(P, P0)
    coefficients = {
        n: {
            "prior_sigma": float(np.sqrt(P0[i, i]) / scale),
            "posterior_sigma": float(np.sqrt(max(P[i, i], 0.0)) / scale),
            "ratio": float(ratios[i]),
            "class": ob.classify(float(ratios[i])),
            "unit": UNIT,
        }
        for i, n in enumerate(names)
    }
    dirs = ob.directions(ob.normalised(P, P0))
    corr = ob.bias_correlation(P, cov["beta_gyro_bias"][-1], cov["gyro_bias"][-1])
    segs = segments_of(r, segment_count)
    S_t = ob.normalised(cov["beta"], P0)
    vectors = np.array([d.weights for d in dirs])
    seg_json = []
    for s in segs:
        red_c, red_d = ob.window_reduction(cov["t"], S_t, s.windows, vectors)
        seg_json.append(
            {
                "name": s.name,
                "windows": [list(w) for w in s.windows],
                "coefficients": dict(zip(names, map(float, red_c), strict=True)),
                "directions": [float(x) for x in red_d],
            }
        )
    out: dict[str, Any] = {
        "result": str(path),
        "source": posterior_group(r)[0],
        "coefficients": coefficients,
        "directions": [_direction_json(d, names) for d in dirs],
        "bias_correlation": {
            n: dict(zip(BIAS_AXES, map(float, corr[i]), strict=True)) for i, n in enumerate(names)
        },
        "segments": seg_json,
    }
    lin = linear_system_analysis(r, segs, names)
    if lin is not None:
        out["linear_system"] = lin
    return out


def text(report: dict[str, Any]) -> str:
    """The report as plain text for the terminal."""
    lines = [f"{report['result']}: observability of the flexure coefficients (prior-normalised)"]
    lines.append(f"{'':10s} {'prior':>8s} {'posterior':>10s} {'ratio':>6s}  class   ({UNIT})")
    for n, c in report["coefficients"].items():
        lines.append(
            f"{n:10s} {c['prior_sigma']:8.3f} {c['posterior_sigma']:10.3f} {c['ratio']:6.2f}  "
            f"{c['class']}"
        )
    lines.append("directions (combinations of beta_ij / prior sigma):")
    for d in report["directions"]:
        lines.append(f"  {d['ratio']:5.2f} {d['class']:12s} {d['combination']}")
    lines.append("largest correlation with a gyro bias:")
    for n, row in report["bias_correlation"].items():
        axis, c = max(row.items(), key=lambda kv: abs(kv[1]))
        lines.append(f"  {n:10s} {c:+.2f} ({axis})")
    lines.append("variance removed per segment (of the prior variance):")
    names = list(report["coefficients"])
    lines.append("  " + f"{'':16s}" + " ".join(f"{n[5:]:>6s}" for n in names))
    for s in report["segments"]:
        vals = " ".join(f"{s['coefficients'][n]:6.3f}" for n in names)
        lines.append(f"  {s['name'][:16]:16s}{vals}")
    lin = report.get("linear_system")
    if lin is not None:
        w = lin["whole_run"]
        cond = "inf" if w["condition"] is None else f"{w['condition']:.3g}"
        rec = lin["recursion"]
        lines.append(
            "linear system alone (covariance recursion, within "
            f"{rec['max_ratio_difference_from_filter']:.1e} of the filter's ratios):"
        )
        for d in rec["directions"]:
            lines.append(f"  {d['ratio']:5.2f} {d['class']:12s} {d['combination']}")
        lines.append(
            f"observability Gramian of beta (no process noise), whole run: rank {w['rank']} "
            f"of {len(names)}, condition {cond}; per segment:"
        )
        for sg in lin["segments"]:
            c = "inf" if sg["condition"] is None else f"{sg['condition']:.3g}"
            lines.append(f"  {sg['name'][:16]:16s} rank {sg['rank']}, condition {c}")
    return "\n".join(lines)


def figures(r: ResultFile, report: dict[str, Any]) -> dict[str, Figure]:
    """Ratio against time, variance removed per segment, directions: ``{file stem: figure}``."""
    names = list(report["coefficients"])
    source, cov = posterior_group(r)
    P0 = r.covariance["prior"]["beta"]
    out: dict[str, Figure] = {}

    fig = Figure(figsize=(9, 5), layout="constrained")
    ax = fig.subplots()
    ratio = ob.coefficient_ratios(cov["beta"], P0)
    for i, n in enumerate(names):
        (line,) = ax.plot(cov["t"], ratio[:, i], label=n)
        sm = r.covariance.get("smoothed")
        if source == "filtered" and sm and "beta" in sm:
            ax.plot(
                sm["t"],
                ob.coefficient_ratios(sm["beta"], P0)[:, i],
                ls="--",
                color=line.get_color(),
                lw=0.8,
            )
    for y in (ob.OBSERVABLE_MAX, ob.WEAK_MAX):
        ax.axhline(y, color="0.6", lw=0.6, ls=":")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("posterior / prior sigma")
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=8, ncol=3)
    ax.set_title("flexure coefficients: sigma ratio (filter solid, smoother dashed)")
    out["ratio_vs_time"] = fig

    fig = Figure(figsize=(9, 5), layout="constrained")
    ax = fig.subplots()
    segs = report["segments"]
    width = 0.8 / max(len(segs), 1)
    x = np.arange(len(names))
    for j, s in enumerate(segs):
        ax.bar(x + j * width, [s["coefficients"][n] for n in names], width, label=s["name"])
    ax.set_xticks(x + 0.4 - width / 2, names)
    ax.set_ylabel("variance removed (fraction of the prior)")
    ax.legend(fontsize=8)
    ax.set_title("where the information came from")
    out["information_per_segment"] = fig

    fig = Figure(figsize=(9, 5), layout="constrained")
    ax = fig.subplots()
    W = np.array([[d["weights"][n] for n in names] for d in report["directions"]])
    im = ax.imshow(W, cmap="RdBu_r", vmin=-1, vmax=1, aspect="auto")
    ax.set_xticks(range(len(names)), names)
    ax.set_yticks(
        range(len(report["directions"])),
        [f"{d['ratio']:.2f} {d['class']}" for d in report["directions"]],
    )
    fig.colorbar(im, ax=ax, label="weight")
    ax.set_title("directions of the prior-normalised beta covariance")
    out["directions"] = fig
    return out


def write_figures(r: ResultFile, report: dict[str, Any], folder: Path) -> list[Path]:
    """The :func:`figures` as ``FOLDER/NAME.png``, each written atomically."""
    folder.mkdir(parents=True, exist_ok=True)
    return [
        write_bytes_atomic(folder / f"{name}.png", figure_png(fig))
        for name, fig in figures(r, report).items()
    ]
