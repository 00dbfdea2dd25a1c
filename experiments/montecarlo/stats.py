r"""Consistency statistics over the runs of a campaign: NEES, NIS and parameter errors.

NEES: over ``N`` runs of ``n`` states, the run-average NEES at an epoch of a
consistent estimator is ``chi2(N n) / N``; it must lie in the two-sided 95%
interval ``[chi2.ppf(0.025, N n) / N, chi2.ppf(0.975, N n) / N]`` at most
epochs (:data:`GATE_FRACTION`, which leaves the binomial slack of the 5% that
fall outside by chance). NIS: the innovations of a consistent filter are
white with the covariance ``H P- H^T + R``, so the mean of ``M`` NIS values
of dimension ``d`` is ``chi2(M d) / M``. Parameters: the error of the
estimate against truth over its sigma is standard normal, within 3 sigma in
99.7% of the runs. Failed runs are counted and listed, never dropped; they
fail the gate.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

FloatArray = NDArray[np.float64]

LEVEL: Final = 0.95
"""Two-sided probability of the NEES and NIS bands."""

GATE_FRACTION: Final = 0.9
"""Epochs whose run-average NEES must lie in the band for the gate to pass."""


def band(samples: int, dof: int, level: float = LEVEL) -> tuple[float, float]:
    """Two-sided interval of the mean of ``samples`` chi-square values with ``dof`` each."""
    a = 0.5 * (1.0 - level)
    return (
        float(chi2.ppf(a, samples * dof) / samples),
        float(chi2.ppf(1.0 - a, samples * dof) / samples),
    )


def nees_summary(series: Sequence[FloatArray], t: FloatArray, states: int) -> dict[str, Any]:
    """The run-average NEES per epoch against its band.

    Parameters
    ----------
    series : sequence of ndarray, each shape (K_i,)
        NEES per epoch of each completed run (the shortest length is used).
    t : ndarray, shape (>= min K_i,)
        Epoch times, s.
    states : int
        Number of states in the NEES.

    Returns
    -------
    dict
        ``mean`` (time average of the run average), ``states``, ``epochs``, ``band``,
        ``fraction_in_band``, ``t`` and ``average`` (the run average per epoch).
    """
    if not series:
        return {
            "mean": None,
            "states": states,
            "epochs": 0,
            "band": None,
            "fraction_in_band": 0.0,
            "t": [],
            "average": [],
        }
    m = min(len(s) for s in series)
    avg = np.mean(np.array([np.asarray(s[:m]) for s in series]), axis=0)
    lo, hi = band(len(series), states)
    inside = (avg >= lo) & (avg <= hi)
    return {
        "mean": float(np.mean(avg)),
        "states": states,
        "epochs": m,
        "band": [lo, hi],
        "fraction_in_band": float(np.mean(inside)) if m else 0.0,
        "t": [float(x) for x in t[:m]],
        "average": [float(x) for x in avg],
    }


def nis_summary(per_run: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """One stream's NIS over the runs: ``per_run`` items hold ``sum``, ``count``, ``dof``.

    Returns ``mean`` (over every innovation), ``dof``, ``count``, ``band`` of that mean,
    and ``fraction_runs_in_band`` (runs whose own mean lies in its own band).
    """
    dof = int(per_run[0]["dof"])
    total = float(sum(r["sum"] for r in per_run))
    count = int(sum(r["count"] for r in per_run))
    inside = 0
    for r in per_run:
        lo, hi = band(int(r["count"]), dof)
        inside += lo <= r["sum"] / r["count"] <= hi
    return {
        "mean": total / count,
        "dof": dof,
        "count": count,
        "band": list(band(count, dof)),
        "fraction_runs_in_band": inside / len(per_run),
    }


def parameter_summary(
    value: FloatArray, sigma: FloatArray, true: FloatArray, *, bound: bool
) -> dict[str, Any]:
    """Errors of one parameter over the runs, shapes (N,), in the parameter's unit.

    ``crlb`` is the root-mean-square sigma where the sigma is the method's posterior
    Cramér-Rao bound (``bound``), else None; an efficient, consistent estimator has
    ``rmse`` close to it.
    """
    err = np.asarray(value) - np.asarray(true)
    sigma = np.asarray(sigma)
    return {
        "rmse": float(np.sqrt(np.mean(err**2))),
        "mean_error": float(np.mean(err)),
        "mean_sigma": float(np.mean(sigma)),
        "fraction_within_3sigma": float(np.mean(np.abs(err) <= 3.0 * sigma)),
        "crlb": float(np.sqrt(np.mean(sigma**2))) if bound else None,
    }


def consistent(nees: dict[str, Any], failed: int) -> bool:
    """The gate: no failed run, and the run-average NEES in its band at most epochs."""
    return bool(failed == 0 and nees["epochs"] and nees["fraction_in_band"] >= GATE_FRACTION)
