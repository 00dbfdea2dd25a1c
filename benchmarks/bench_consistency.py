"""Statistical consistency gate: 50 seeded runs each on `shaker-sine-dwell` and `flight-vibration`.

Two Monte Carlo campaigns of the project's runner (``flexobs montecarlo``),
specified in ``benchmarks/campaigns/consistency-*.toml``: the IMU keeps only
errors the filter models, the true flexure coefficients are drawn from the
filter's prior and the initial errors from its initial covariance. The gate:
the average NEES of the 21 states inside the two-sided 95% chi-square
interval for 50 runs at 90% or more of the epochs, and the beta errors within
3 sigma for at least 99% of the (run, coefficient) pairs. The runs go to two
local workers; every run's seed comes from the campaign seed and its index,
so the figures do not depend on the number of workers.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.common import Figure
from flexobs.experiments.montecarlo import Cluster, load_campaign, run_campaign

CAMPAIGNS = Path(__file__).resolve().parent / "campaigns"
CASES = {
    "shaker-sine-dwell": CAMPAIGNS / "consistency-shaker.toml",
    "flight-vibration, first 15 min": CAMPAIGNS / "consistency-flight.toml",
}


def run() -> list[Figure]:
    figures = []
    for name, spec in CASES.items():
        t = time.perf_counter()
        campaign = load_campaign(spec)
        with tempfile.TemporaryDirectory() as tmp:
            s = run_campaign(campaign, Path(tmp) / "campaign", Cluster(workers=2), report=False)
        e = s["estimators"][0]
        nees = e["nees"]
        lo, hi = nees["band"] or [float("nan")] * 2
        within = [
            p["fraction_within_3sigma"] for k, p in e["parameters"].items() if k.startswith("beta_")
        ]
        pairs = float(np.mean(within)) if within else 0.0
        passed = e["consistent"] and pairs >= 0.99
        figures += [
            Figure(
                f"{name}: epochs with average NEES in the 95% interval",
                100.0 * nees["fraction_in_band"],
                "%",
                note=f"{e['runs']} runs, {e['failed']} failed; interval [{lo:.1f}, {hi:.1f}] "
                f"for {nees['states']} states; gate >= 90%; {'passed' if passed else 'NOT passed'}",
            ),
            Figure(
                f"{name}: time-averaged NEES",
                nees["mean"] or float("nan"),
                "",
                note=f"expected {nees['states']}",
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
