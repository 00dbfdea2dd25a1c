"""NEES consistency of the filter over seeded runs: the small gate of the test suite.

A campaign of the Monte Carlo runner: ten runs of the first 140 s of
``shaker-sine-dwell`` at 1 kHz (rest, then the x dwells), each with its own
seed, the IMU with only the errors the filter models, true flexure
coefficients drawn from the filter's prior (1 arcsec/g) and initial errors
drawn from its initial covariance. The bound is the two-sided 95% chi-square
interval for N = 10 runs of 21 states, ``[chi2.ppf(0.025, 210) / 10,
chi2.ppf(0.975, 210) / 10] = [17.2, 25.2]``; the average NEES must lie in it at
90% of the epochs or more, and every beta error within 3 sigma. The same runs
through a filter without the flexure states (which then shows up as unmodelled
gyro drift under the in-phase dwell) must fail the gate. ``make bench`` runs
the full gate with 50 runs on two scenarios (``benchmarks/campaigns/``).
"""

from __future__ import annotations

from pathlib import Path

import pytest
from scipy.stats import chi2

from flexobs.experiments.montecarlo import Cluster, load_campaign, run_campaign

RUNS = 10
SPEC = Path(__file__).resolve().parents[1] / "benchmarks" / "campaigns" / "consistency-shaker.toml"
NO_FLEXURE = """
[[estimator]]
name = "no-flexure"
method = "eskf"
set = { "filter.states" = [] }
"""


@pytest.mark.slow
def test_average_nees_is_inside_the_chi_square_interval(tmp_path: Path) -> None:
    text = (
        SPEC.read_text(encoding="utf-8")
        .replace(
            'scenario = "shaker-sine-dwell"', 'scenario = "shaker-sine-dwell"\nduration_s = 140'
        )
        .replace("[set]", '[set]\n"imu.rate_hz" = 1000.0')
    )
    spec = tmp_path / "gate.toml"
    spec.write_text(text + NO_FLEXURE, encoding="utf-8")
    s = run_campaign(
        load_campaign(spec, runs=RUNS, seed=7), tmp_path / "out", Cluster(workers=2), report=False
    )
    good, plain = s["estimators"]
    assert good["failed"] == 0, good["failures"]
    n = good["nees"]
    assert n["states"] == 21
    assert n["band"] == pytest.approx(
        [chi2.ppf(0.025, RUNS * 21) / RUNS, chi2.ppf(0.975, RUNS * 21) / RUNS]
    )
    assert n["fraction_in_band"] >= 0.9
    assert 17.2 < n["mean"] < 25.2
    assert good["consistent"]
    for name, p in good["parameters"].items():
        if name.startswith("beta_"):
            assert p["fraction_within_3sigma"] == 1.0, name
    # the unmodelled flexure: the gate catches it
    assert plain["nees"]["states"] == 15
    assert not plain["consistent"]
