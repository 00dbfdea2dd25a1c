"""Consistency gate: 50 seeded runs each on `shaker-sine-dwell` and the whole `flight-vibration`.

Each run draws its flexure coefficients from the filter's prior and its
initial errors from the filter's initial covariance (`experiments/studies/consistency.py`);
every error of the navigation grade is on and the filter carries the blocks
the grade selects (45 states). The gate: the average NEES inside the
two-sided 95% chi-square interval for 50 runs at 90% or more of the epochs,
each state's average squared error inside its interval (Bonferroni over the
states), each aiding stream's mean NIS inside its interval, and the beta
errors within 3 sigma for at least 99% of the (run, coefficient) pairs.
Runs go to a pool of worker processes; every run's seed comes from the root
seed and its index, so the figures do not depend on the number of workers.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ProcessPoolExecutor

from benchmarks.common import Figure
from flexobs.experiments.studies.consistency import Case, gate, run_one

RUNS = 50
ROOT_SEED = 20261213
CASES = (
    Case("shaker-sine-dwell", "shaker-sine-dwell", {}, {}),
    # the whole 40-minute mission: phases of different vibration, turns, climb and descent
    Case("flight-vibration", "flight-vibration", {}, {}),
)


def run() -> list[Figure]:
    figures = []
    workers = max(1, min(2, os.cpu_count() or 1))
    for case in CASES:
        t = time.perf_counter()
        with ProcessPoolExecutor(workers) as ex:
            runs = list(ex.map(run_one, [case] * RUNS, [ROOT_SEED] * RUNS, range(RUNS)))
        g = gate(runs)
        n = g.get("states", 0)
        lo, hi = g.get("interval", [float("nan")] * 2)
        slo, shi = g.get("state_interval", [float("nan")] * 2)
        figures += [
            Figure(
                f"{case.name}: epochs with average NEES in the 95% interval",
                100.0 * g.get("epochs_inside", 0.0),
                "%",
                note=f"{g['runs']} runs, {g['failed']} failed; interval [{lo:.1f}, {hi:.1f}] "
                f"for {n} states; gate >= 90%; {'passed' if g['passed'] else 'NOT passed'}",
            ),
            Figure(
                f"{case.name}: time-averaged NEES",
                g.get("time_average_nees", float("nan")),
                "",
                note=f"expected {n}",
            ),
            Figure(
                f"{case.name}: worst state's mean normalised squared error",
                g.get("worst_state_mean", float("nan")),
                "",
                note=f"state {g.get('worst_state')}; interval "
                f"[{slo:.2f}, {shi:.2f}] for every state together; NIS means "
                + ", ".join(
                    f"{k} {v['mean']:.2f}{'' if v['inside'] else ' (outside)'}"
                    for k, v in g.get("nis", {}).items()
                ),
            ),
            Figure(
                f"{case.name}: beta errors within 3 sigma",
                100.0 * g.get("beta_within_3_sigma", 0.0),
                "%",
                note=f"{RUNS * 6} (run, coefficient) pairs; gate >= 99%; "
                f"{time.perf_counter() - t:.0f} s with {workers} workers",
            ),
        ]
    return figures
