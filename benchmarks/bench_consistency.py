"""Consistency gate: 50 seeded runs each on `shaker-sine-dwell` and the whole `flight-vibration`.

Two Monte Carlo campaigns of the project's runner (``flexobs montecarlo``),
specified in ``benchmarks/campaigns/consistency-*.toml``: every error of the
navigation grade is on and the filter carries its default states (the 45 the
grade selects); the true flexure coefficients are drawn from the filter's
prior and the initial errors from its initial covariance. The gate
(``consistent`` of the campaign summary): the average NEES inside the
two-sided 95% chi-square interval for 50 runs at 90% or more of the epochs
and on average, each state's average squared error inside its interval
(Bonferroni over the states), each aiding stream's mean NIS inside its
interval, and the beta errors within 3 sigma for at least 99% of the (run,
coefficient) pairs. The runs go to two local workers; every run's seed comes
from the campaign seed and its index, so the figures do not depend on the
number of workers.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from benchmarks.common import Figure
from flexobs.experiments.montecarlo import Cluster, load_campaign, run_campaign

CAMPAIGNS = Path(__file__).resolve().parent / "campaigns"
CASES = {
    "shaker-sine-dwell": CAMPAIGNS / "consistency-shaker.toml",
    "flight-vibration": CAMPAIGNS / "consistency-flight.toml",
}


def run() -> list[Figure]:
    figures = []
    for name, spec in CASES.items():
        t = time.perf_counter()
        campaign = load_campaign(spec)
        with tempfile.TemporaryDirectory() as tmp:
            s = run_campaign(campaign, Path(tmp) / "campaign", Cluster(workers=2), report=False)
        e = s["estimators"][0]
        nees, st = e["nees"], e["states"]
        lo, hi = nees["band"] or [float("nan")] * 2
        slo, shi = st["band"] or [float("nan")] * 2
        pairs = e["beta_within_3sigma"] or 0.0
        figures += [
            Figure(
                f"{name}: epochs with average NEES in the 95% interval",
                100.0 * nees["fraction_in_band"],
                "%",
                note=f"{e['runs']} runs, {e['failed']} failed; interval [{lo:.1f}, {hi:.1f}] "
                f"for {nees['states']} states; gate >= 90%; "
                f"{'passed' if e['consistent'] else 'NOT passed'}",
            ),
            Figure(
                f"{name}: time-averaged NEES",
                nees["mean"] or float("nan"),
                "",
                note=f"expected {nees['states']}",
            ),
            Figure(
                f"{name}: worst state's mean normalised squared error",
                st["worst_mean"] if st["worst_mean"] is not None else float("nan"),
                "",
                note=f"state {st['worst']}; interval "
                f"[{slo:.2f}, {shi:.2f}] for every state together; NIS means "
                + ", ".join(
                    f"{k} {v['mean']:.2f}{'' if v['inside'] else ' (outside)'}"
                    for k, v in e["nis"].items()
                ),
            ),
            Figure(
                f"{name}: beta errors within 3 sigma",
                100.0 * pairs,
                "%",
                note=f"{e['runs'] * 6} (run, coefficient) pairs; gate >= 99%; "
                f"{time.perf_counter() - t:.0f} s with 2 workers",
            ),
        ]
    return figures
