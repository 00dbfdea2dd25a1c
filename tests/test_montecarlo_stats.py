r"""The campaign's statistics on cases with known answers.

A linear Gaussian system (a constant-velocity track with noisy position fixes,
the textbook case) filtered by the exact Kalman filter: the NEES of each run is
chi-square with 2 degrees of freedom, and the NIS chi-square with 1, so the
gate must pass; the same filter fed fixes with an unmodelled bias of two sigma,
or assuming a fix noise four times too small, is inconsistent and the gate must
catch it. The covariance of a linear filter does not depend on the data, so one
covariance recursion serves every run.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2, kstest

from flexobs.estimators.evaluation import nees
from flexobs.experiments.montecarlo import stats

DT = 0.1
F = np.array([[1.0, DT], [0.0, 1.0]])
Q = 0.01 * np.array([[DT**3 / 3, DT**2 / 2], [DT**2 / 2, DT]])  # white-acceleration PSD 0.01
H = np.array([[1.0, 0.0]])
R_TRUE = 0.25
EPOCHS = 200


def _campaign(
    runs: int, seed: int, *, bias: float = 0.0, r_assumed: float = R_TRUE
) -> tuple[list[np.ndarray], list[dict[str, float]], np.ndarray]:
    """NEES series, NIS sums and final errors over sigma of ``runs`` runs."""
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    P0 = np.diag([1.0, 0.1])
    x = rng.standard_normal((runs, 2)) @ np.linalg.cholesky(P0).T  # truth
    xh = np.zeros((runs, 2))  # estimate: the prior mean
    P = P0.copy()
    Lq = np.linalg.cholesky(Q)
    out = np.empty((EPOCHS, runs))
    nis = np.zeros(runs)
    for k in range(EPOCHS):
        x = x @ F.T + rng.standard_normal((runs, 2)) @ Lq.T
        xh = xh @ F.T
        P = F @ P @ F.T + Q
        z = x[:, 0] + bias + np.sqrt(R_TRUE) * rng.standard_normal(runs)
        S = float(P[0, 0]) + r_assumed  # H P H^T with H = [1, 0]
        K = (P @ H.T / S)[:, 0]
        y = z - xh[:, 0]
        nis += y**2 / S
        xh = xh + np.outer(y, K)
        P = (np.eye(2) - np.outer(K, H)) @ P
        err = x - xh
        out[k] = nees(err, np.broadcast_to(P, (runs, 2, 2)))
    final_z = (x - xh)[:, 0] / np.sqrt(P[0, 0])
    sums = [{"sum": float(s), "count": EPOCHS, "dof": 1} for s in nis]
    return [out[:, i] for i in range(runs)], sums, final_z


def test_band_is_the_chi_square_interval_of_the_mean() -> None:
    # the reference figure of the consistency gate: n = 21 states, N = 50 runs
    lo, hi = stats.band(50, 21)
    assert lo == pytest.approx(chi2.ppf(0.025, 1050) / 50)
    assert (round(lo, 1), round(hi, 1)) == (19.2, 22.8)
    # a mean of many chi-square values concentrates at the degrees of freedom
    lo, hi = stats.band(10**6, 3)
    assert 2.99 < lo < 3.0 < hi < 3.01


def test_exact_filter_nees_is_chi_square_and_passes_the_gate() -> None:
    series, sums, _ = _campaign(50, 1)
    summary = stats.nees_summary(series, DT * np.arange(1.0, EPOCHS + 1.0), 2)
    assert summary["band"] == list(stats.band(50, 2))
    assert summary["fraction_in_band"] >= stats.GATE_FRACTION
    assert stats.consistent(summary, failed=0)
    assert not stats.consistent(summary, failed=1)  # a failed run fails the gate
    # each run's final NEES (independent runs) follows chi2(2): KS test at the 0.1% level
    more, _, _ = _campaign(400, 2)
    assert kstest([s[-1] for s in more], chi2(2).cdf).pvalue > 1e-3
    # NIS: mean over 50 x 200 innovations of dimension 1, inside its band
    n = stats.nis_summary(sums)
    assert n["dof"] == 1 and n["count"] == 50 * EPOCHS
    assert n["band"][0] <= n["mean"] <= n["band"][1]
    assert n["fraction_runs_in_band"] >= 0.9


@pytest.mark.parametrize(
    ("bias", "r_assumed"), [(2.0 * np.sqrt(R_TRUE), R_TRUE), (0.0, R_TRUE / 4.0)]
)
def test_an_inconsistent_filter_is_caught(bias: float, r_assumed: float) -> None:
    series, _, _ = _campaign(50, 1, bias=bias, r_assumed=r_assumed)
    summary = stats.nees_summary(series, DT * np.arange(1.0, EPOCHS + 1.0), 2)
    assert summary["mean"] > summary["band"][1]
    assert not stats.consistent(summary, failed=0)


def test_nis_catches_an_understated_innovation_covariance() -> None:
    # NIS values of a filter whose S is a quarter of the truth: four times chi2(1)
    rng = np.random.default_rng(np.random.SeedSequence(4))
    sums = [
        {"sum": float(np.sum(4.0 * rng.chisquare(1, 200))), "count": 200, "dof": 1}
        for _ in range(20)
    ]
    n = stats.nis_summary(sums)
    assert n["mean"] > n["band"][1] and n["fraction_runs_in_band"] == 0.0


def test_parameter_figures() -> None:
    rng = np.random.default_rng(np.random.SeedSequence(3))
    true = rng.normal(0.0, 1.0, 2000)
    sigma = np.full(2000, 0.2)
    value = true + sigma * rng.standard_normal(2000)
    p = stats.parameter_summary(value, sigma, true, bound=True)
    # RMSE of a consistent estimate is its sigma; 99.73% within 3 sigma (binomial sd 0.12%)
    assert p["rmse"] == pytest.approx(0.2, rel=0.05)
    assert p["crlb"] == pytest.approx(0.2)
    assert p["fraction_within_3sigma"] > 0.99
    # a constant error of 4 sigma: RMSE is the error, no run within 3 sigma
    q = stats.parameter_summary(true + 0.8, sigma, true, bound=False)
    assert q["rmse"] == pytest.approx(0.8) and q["mean_error"] == pytest.approx(0.8)
    assert q["fraction_within_3sigma"] == 0.0 and q["crlb"] is None


def test_no_completed_run_has_no_nees() -> None:
    s = stats.nees_summary([], np.zeros(0), 21)
    assert s["epochs"] == 0 and not stats.consistent(s, failed=0)


def test_per_state_band_is_bonferroni_corrected_and_catches_one_bad_state() -> None:
    # a weakly observed state keeps its run's draw: its squared error over its variance,
    # averaged over a run's epochs, is chi2(1); over N runs the mean is chi2(N) / N
    rng = np.random.default_rng(np.random.SeedSequence(5))
    runs, n = 50, 45
    per_run = [rng.chisquare(1, n) for _ in range(runs)]
    names = [f"s{i}" for i in range(n)]
    s = stats.state_summary(per_run, names)
    a = 0.05 / n
    assert s["band"] == pytest.approx(
        [chi2.ppf(a / 2, runs) / runs, chi2.ppf(1 - a / 2, runs) / runs]
    )
    assert s["all_inside"] and s["names"] == names
    # one state whose sigma is understated by two: its mean is four times chi2(N) / N
    bad = [np.where(np.arange(n) == 17, 4.0 * r, r) for r in per_run]
    s = stats.state_summary(bad, names)
    assert not s["all_inside"] and s["worst"] == "s17" and not s["inside"][17]
    assert sum(s["inside"]) == n - 1
    nees = {"epochs": 1, "fraction_in_band": 1.0, "band": [44.0, 46.0], "mean": 45.0}
    assert not stats.consistent(nees, failed=0, states=s)
    assert stats.consistent(nees, failed=0, states=stats.state_summary(per_run))


def test_beta_pairs_and_the_other_parts_of_the_gate() -> None:
    z = [np.zeros(6), np.array([0.0, 0.0, 0.0, 0.0, 0.0, 3.5])]
    assert stats.beta_within_3sigma(z) == pytest.approx(11 / 12)
    assert stats.beta_within_3sigma([np.zeros(0)]) is None
    nees = {"epochs": 1, "fraction_in_band": 1.0, "band": [44.0, 46.0], "mean": 45.0}
    assert not stats.consistent(nees, failed=0, beta_within=11 / 12)
    assert stats.consistent(nees, failed=0, beta_within=1.0)
    # a stream's NIS outside its band fails the gate
    nis = {"attitude": {"inside": True}, "fixed_position": {"inside": False}}
    assert not stats.consistent(nees, failed=0, nis=nis)
    # the time-averaged NEES outside its band fails it, though most epochs are inside
    assert not stats.consistent({**nees, "mean": 47.0}, failed=0)
