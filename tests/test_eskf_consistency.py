"""Consistency of the filter over seeded runs, every error of the grade on: the small gate.

Ten runs of the first 140 s of ``shaker-sine-dwell`` at 1 kHz (rest, then the
x dwells), each with its own seed, every error of the navigation grade on
(the filter carries the 45 states the grade selects), true flexure
coefficients drawn from the filter's prior and initial errors drawn from its
initial covariance (``experiments/studies/consistency.py``). Bounds, all
two-sided 95% chi-square intervals for N = 10 runs: the pooled NEES of 45
states in ``[chi2.ppf(0.025, 450) / 10, chi2.ppf(0.975, 450) / 10] = [39.3,
51.1]`` at 90% of the epochs or more and on average; each state's mean
squared error in ``[chi2.ppf(a/2, 10) / 10, chi2.ppf(1 - a/2, 10) / 10]`` with
``a = 0.05 / 45`` (all states together at 95%); each stream's mean NIS in the
interval of all its innovations; every beta error within 3 sigma for 99% of
the pairs. ``make bench`` runs the full gate with 50 runs on two scenarios.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

import pytest
from scipy.stats import chi2

from flexobs.experiments.studies.consistency import Case, gate, run_one

RUNS = 10


@pytest.mark.slow
def test_every_error_on_nees_state_errors_and_nis_are_inside_their_intervals() -> None:
    case = Case("lab", "shaker-sine-dwell", {"imu.rate_hz": 1000.0}, {}, 140.0)
    with ProcessPoolExecutor(2) as ex:
        runs = list(ex.map(run_one, [case] * RUNS, [7] * RUNS, range(RUNS)))
    g = gate(runs)
    assert g["failed"] == 0, g["failures"]
    assert g["states"] == 45
    n = RUNS * 45
    assert g["interval"] == pytest.approx([chi2.ppf(0.025, n) / RUNS, chi2.ppf(0.975, n) / RUNS])
    assert g["epochs_inside"] >= 0.9
    assert g["interval"][0] < g["time_average_nees"] < g["interval"][1]
    assert g["states_inside"], (g["worst_state"], g["worst_state_mean"], g["state_interval"])
    assert set(g["nis"]) == {"fixed_position", "attitude", "zero_velocity"}
    for name, v in g["nis"].items():
        assert v["inside"], (name, v)
    assert g["beta_within_3_sigma"] >= 0.99
