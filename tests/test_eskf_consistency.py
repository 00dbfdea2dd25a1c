"""Consistency of the filter over seeded runs, every error of the grade on: the small gate.

A campaign of the Monte Carlo runner (``benchmarks/campaigns/consistency-shaker.toml``
cut short): ten runs of the first 140 s of ``shaker-sine-dwell`` at 1 kHz (rest,
then the x dwells), campaign seed 7, each run with its own seed, every error of
the navigation grade on (the filter carries its default states, the 51 the
grade selects), true flexure coefficients drawn from the filter's prior and
initial errors drawn from its initial covariance. Bounds, all two-sided 95%
chi-square intervals for N = 10 runs: the pooled NEES of 51 states in
``[chi2.ppf(0.025, 510) / 10, chi2.ppf(0.975, 510) / 10] = [44.9, 57.4]`` at
90% of the epochs or more and on average; each state's mean squared error in
``[chi2.ppf(a/2, 10) / 10, chi2.ppf(1 - a/2, 10) / 10]`` with ``a = 0.05 / 51``
(all states together at 95%); each stream's mean NIS in the interval of all its
innovations, corrected in the same way for the three streams; every beta error
within 3 sigma for 99% of the pairs. The same
runs through a filter without the flexure states (every other block kept, 45
states; the flexure then shows up as unmodelled gyro drift under the in-phase
dwell) must fail the gate. ``make bench`` runs the full gate with 50 runs on
two scenarios (``benchmarks/campaigns/``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from scipy.stats import chi2

from flexobs.experiments.montecarlo import Cluster, load_campaign, run_campaign

RUNS = 10
STATES = 51
SPEC = Path(__file__).resolve().parents[1] / "benchmarks" / "campaigns" / "consistency-shaker.toml"
NO_FLEXURE = """
[[estimator]]
name = "no-flexure"
method = "eskf"
set = { "filter.states" = [
    "gyro_bias_gm", "accel_bias_gm", "gyro_scale_factor", "gyro_misalignment",
    "accel_scale_factor", "accel_misalignment", "accel_g2_sensitivity",
    "accel_cross_coupling",
] }
"""


@pytest.fixture(scope="module")
def gate_summary(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    tmp_path = tmp_path_factory.mktemp("gate")
    text = (
        SPEC.read_text(encoding="utf-8")
        .replace(
            'scenario = "shaker-sine-dwell"', 'scenario = "shaker-sine-dwell"\nduration_s = 140'
        )
        .replace("[[draw]]", '[set]\n"imu.rate_hz" = 1000.0\n\n[[draw]]', 1)
    )
    spec = tmp_path / "gate.toml"
    spec.write_text(text + NO_FLEXURE, encoding="utf-8")
    return run_campaign(
        load_campaign(spec, runs=RUNS, seed=7), tmp_path / "out", Cluster(workers=2), report=False
    )


@pytest.mark.slow
def test_every_error_on_nees_state_errors_and_nis_are_inside_their_intervals(
    gate_summary: dict[str, Any],
) -> None:
    good, plain = gate_summary["estimators"]
    assert good["failed"] == 0, good["failures"]
    n = good["nees"]
    assert n["states"] == STATES
    assert n["band"] == pytest.approx(
        [chi2.ppf(0.025, RUNS * STATES) / RUNS, chi2.ppf(0.975, RUNS * STATES) / RUNS]
    )
    assert n["fraction_in_band"] >= 0.9
    assert n["band"][0] < n["mean"] < n["band"][1]
    st = good["states"]
    a = 0.05 / STATES
    assert st["band"] == pytest.approx(
        [chi2.ppf(a / 2, RUNS) / RUNS, chi2.ppf(1 - a / 2, RUNS) / RUNS]
    )
    assert len(st["mean"]) == STATES
    assert st["all_inside"], (st["worst"], st["worst_mean"], st["band"])
    assert good["beta_within_3sigma"] >= 0.99
    # the unmodelled flexure: the gate catches it
    assert plain["nees"]["states"] == STATES - 6
    assert plain["beta_within_3sigma"] is None
    assert not plain["consistent"]


@pytest.mark.slow
def test_each_streams_nis_is_inside_its_interval_the_streams_together_at_95_percent(
    gate_summary: dict[str, Any],
) -> None:
    """Each stream's mean NIS over every innovation of the ten runs against the two-sided
    chi-square interval of its count, at ``1 - 0.05 / 3`` per stream, so that the three
    together hold at 95% (three separate 95% intervals would reject a consistent filter
    one time in seven).

    The zero-velocity stream (1 mm/s, 1 Hz, 60 s at rest per run) is nearly all its own
    noise: the prior velocity 1-sigma at an update is 0.27 mm/s (the fixed position at
    10 Hz holds it), so ``R`` is 93% of ``S`` and the mean NIS follows the noise drawn.
    The draws of these ten runs alone, ``|n / sigma|^2`` from the runs' seeds, average 3.23,
    above the single-stream interval [2.81, 3.20] by themselves (eight of the ten runs
    above 3); the filter's mean NIS is 3.22, what a consistent filter gives with that
    noise (``0.93 * 3.23 + 0.07 * 3``).
    """
    good, _ = gate_summary["estimators"]
    streams = good["nis"]
    assert set(streams) == {"fixed_position", "attitude", "zero_velocity"}
    a = 0.05 / len(streams)
    for name, v in streams.items():
        n, dof = v["count"], v["dof"]
        assert dof == 3
        lo, hi = chi2.ppf(a / 2, n * dof) / n, chi2.ppf(1 - a / 2, n * dof) / n
        assert lo < v["mean"] < hi, (name, v["mean"], (lo, hi))
