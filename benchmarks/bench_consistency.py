"""Consistency gate: 50 seeded runs each on the whole `shaker-sine-dwell` and `flight-vibration`.

Two Monte Carlo campaigns of the project's runner (``flexobs montecarlo``),
specified in ``benchmarks/campaigns/consistency-*.toml``: every error of the
navigation grade is on, the true flexure coefficients are drawn uniformly with
the variance of the filter's prior (not from the prior itself), the shaker's
gyros sense along the exact flexed axes of eqs. (22)-(24), and the filter
carries its default states (the 51 the grade selects); the shaker campaign runs
the GTSAM smoother on the same runs. The gate (``docs/montecarlo.md``, "The
consistency gate"): for the filter, the pooled NEES in its 95% chi-square band
at 90% of the epochs or more and on average, every state's mean squared error
inside its band, every aiding stream's NIS inside its band, and the beta errors
within 3 sigma for 99% of the (run, coefficient) pairs; for the smoother, the
NEES of its attitude and of its beta block each in its band at 90% of the
keyframes or more. Every run's seed comes from the campaign seed and its index,
so the figures do not depend on the number of workers.

``python -m benchmarks.bench_consistency NAME=FOLDER ...`` prints the figures
of campaigns already run with ``flexobs montecarlo`` (``NAME`` the scenario),
with the run times of their committed runs.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks.common import Figure, print_figure
from flexobs.experiments.montecarlo import Cluster, load_campaign, run_campaign

CAMPAIGNS = Path(__file__).resolve().parent / "campaigns"
CASES = {
    "shaker-sine-dwell": CAMPAIGNS / "consistency-shaker.toml",
    "flight-vibration": CAMPAIGNS / "consistency-flight.toml",
}
WORKERS = 2


def _band(b: list[float] | None, digits: int = 2) -> str:
    lo, hi = b or [float("nan")] * 2
    return f"[{lo:.{digits}f}, {hi:.{digits}f}]"


def _outside(e: dict[str, Any]) -> str:
    st = e["states"]
    if not st["names"]:
        return "no states"
    out = [
        f"{n} {m:.2f}"
        for n, m, ok in zip(st["names"], st["mean"], st["inside"], strict=True)
        if not ok
    ]
    return ("outside: " + ", ".join(out)) if out else "every state inside"


def figures_of(name: str, summary: dict[str, Any], timing: str) -> list[Figure]:
    """The figures of one campaign's ``summary.json``; ``timing`` goes into the notes."""
    figures = []
    for e in summary["estimators"]:
        label = f"{name}, {e['method']}"
        nees, st = e["nees"], e["states"]
        head = f"{e['runs']} runs, {e['failed']} failed"
        if e["method"] == "eskf":
            pairs = e["beta_within_3sigma"]
            nis = ", ".join(
                f"{k} {v['mean']:.4f} in {_band(v['band'], 4)}{'' if v['inside'] else ' (outside)'}"
                for k, v in e["nis"].items()
            )
            figures += [
                Figure(
                    f"{label}: epochs with pooled NEES in the 95% interval",
                    100.0 * nees["fraction_in_band"],
                    "%",
                    note=f"{head}; {nees['states']} states, interval {_band(nees['band'])}; "
                    f"gate >= 90%; whole gate {'passed' if e['consistent'] else 'NOT passed'}; "
                    f"{timing}",
                ),
                Figure(
                    f"{label}: time-averaged pooled NEES",
                    nees["mean"] if nees["mean"] is not None else float("nan"),
                    "",
                    note=f"expected {nees['states']}",
                ),
                Figure(
                    f"{label}: worst state's mean normalised squared error",
                    st["worst_mean"] if st["worst_mean"] is not None else float("nan"),
                    "",
                    note=f"{st['worst']}; interval {_band(st['band'])} for each state; "
                    + _outside(e),
                ),
                Figure(
                    f"{label}: beta errors within 3 sigma",
                    100.0 * (pairs or 0.0),
                    "%",
                    note=f"{e['completed'] * 6} (run, coefficient) pairs; gate >= 99%; NIS: {nis}",
                ),
            ]
        for block in ("attitude", "beta"):
            b = e["blocks"].get(block)
            if b is None:
                continue
            gate = e["method"] != "eskf"
            figures.append(
                Figure(
                    f"{label}: {'keyframes' if gate else 'epochs'} with {block} NEES in the "
                    "95% interval",
                    100.0 * b["fraction_in_band"],
                    "%",
                    note=f"mean {b['mean']:.2f}, {b['states']} states, interval "
                    f"{_band(b['band'])}"
                    + (
                        f"; {head}; block gate "
                        f"{'passed' if e['blocks_consistent'] else 'NOT passed'}; {timing}"
                        if gate and block == "attitude"
                        else ""
                    ),
                )
            )
    return figures


def _timing(folder: Path, workers: int, wall: float | None = None) -> str:
    """Median worker time per run and per estimator, from the committed run records."""
    runs = [json.loads(p.read_text()) for p in sorted((folder / "runs").glob("*.json"))]
    per: dict[str, list[float]] = {}
    total = []
    for r in runs:
        rec = r["record"]
        total.append(rec.get("seconds", float("nan")))
        for est, got in rec["rows"].items():
            if "seconds" in got:
                per.setdefault(est, []).append(got["seconds"])

    def med(x: list[float]) -> float:
        return sorted(x)[len(x) // 2] if x else float("nan")

    parts = [f"median {med(total):.0f} s per run"]
    parts += [f"{k} {med(v):.0f} s" for k, v in per.items()]
    text = ", ".join(parts) + f" on {workers} worker{'s' if workers > 1 else ''}"
    return text + (f", {wall:.0f} s in all" if wall is not None else "")


def run() -> list[Figure]:
    figures = []
    for name, spec in CASES.items():
        t = time.perf_counter()
        campaign = load_campaign(spec)
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp) / "campaign"
            s = run_campaign(campaign, folder, Cluster(workers=WORKERS), report=False)
            timing = _timing(folder, WORKERS, time.perf_counter() - t)
        figures += figures_of(name, s, timing)
    return figures


def main(argv: list[str]) -> None:
    """Figures of campaigns already run: ``NAME=FOLDER[:WORKERS]`` each."""
    for arg in argv:
        name, _, rest = arg.partition("=")
        path, _, workers = rest.partition(":")
        folder = Path(path)
        s = json.loads((folder / "summary.json").read_text())
        for f in figures_of(name, s, _timing(folder, int(workers or WORKERS))):
            print_figure(f)
            print(f"    {f.note}")


if __name__ == "__main__":
    main(sys.argv[1:])
