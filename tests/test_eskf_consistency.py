"""NEES consistency of the filter over seeded runs: the small gate of the test suite.

Ten runs of the first 140 s of ``shaker-sine-dwell`` at 1 kHz (rest, then the
x dwells), each with its own seed, true flexure coefficients drawn from the
filter's prior and initial errors drawn from its initial covariance
(``experiments/studies/consistency.py``). The bound is the two-sided 95% chi-square
interval for N = 10 runs of 21 states, ``[chi2.ppf(0.025, 210) / 10,
chi2.ppf(0.975, 210) / 10] = [17.2, 25.2]``; the average NEES must lie in it at
90% of the epochs or more, and every beta error within 3 sigma for 99% of the
pairs. ``make bench`` runs the full gate with 50 runs on two scenarios.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

import pytest
from scipy.stats import chi2

from flexobs.experiments.studies.consistency import Case, gate, run_one

RUNS = 10


@pytest.mark.slow
def test_average_nees_is_inside_the_chi_square_interval() -> None:
    case = Case("lab", "shaker-sine-dwell", {"imu.rate_hz": 1000.0}, {}, 140.0)
    with ProcessPoolExecutor(2) as ex:
        runs = list(ex.map(run_one, [case] * RUNS, [7] * RUNS, range(RUNS)))
    g = gate(runs, 21)
    assert g["failed"] == 0, g["failures"]
    assert g["interval"] == pytest.approx(
        [chi2.ppf(0.025, RUNS * 21) / RUNS, chi2.ppf(0.975, RUNS * 21) / RUNS]
    )
    assert g["epochs_inside"] >= 0.9
    assert g["beta_within_3_sigma"] >= 0.99
    assert 17.2 < g["time_average_nees"] < 25.2
