r"""Consistency statistics over the runs of a campaign: NEES, NIS and parameter errors.

NEES: over ``N`` runs of ``n`` states, the run-average NEES at an epoch of a
consistent estimator is ``chi2(N n) / N``; it must lie in the two-sided 95%
interval ``[chi2.ppf(0.025, N n) / N, chi2.ppf(0.975, N n) / N]`` at most
epochs (:data:`GATE_FRACTION`, which leaves the binomial slack of the 5% that
fall outside by chance), and its time average in the band too. Each state:
its squared error over its own variance, averaged over the epochs of a run and
over the ``N`` runs, lies in ``[chi2.ppf(a/2, N) / N, chi2.ppf(1 - a/2, N) / N]``
with ``a = 0.05 / n`` (Bonferroni: all ``n`` states together at 95%; a weakly
observed state keeps its run's draw for the whole run, so a run counts as one
degree of freedom). NIS: the innovations of a consistent filter are
white with the covariance ``H P- H^T + R``, so the mean of ``M`` NIS values
of dimension ``d`` is ``chi2(M d) / M``. Parameters: the error of the
estimate against truth over its sigma is standard normal, within 3 sigma in
99.7% of the runs; the gate asks :data:`BETA_FRACTION` of the (run,
coefficient) pairs of the flexure coefficients. Blocks: the NEES of one state
block alone (the attitude, the flexure coefficients) against its marginal
covariance, of the block's dimension, with the band and epoch fraction of the
pooled NEES. Failed runs are counted and listed, never dropped; they fail the
gate.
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

BETA_FRACTION: Final = 0.99
"""(Run, coefficient) pairs of the flexure errors that must lie within 3 sigma."""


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


BLOCK_GATE: Final = ("attitude", "beta")
"""The state blocks whose own NEES the block gate checks (:func:`blocks_consistent`)."""


def block_summary(series: Sequence[FloatArray], dof: int) -> dict[str, Any]:
    """One state block's run-average NEES per epoch against the band of its ``dof``.

    As :func:`nees_summary` without the series: ``mean``, ``states`` (``dof``),
    ``epochs``, ``band``, ``fraction_in_band``.
    """
    out = nees_summary(series, np.zeros(0), dof)
    del out["t"], out["average"]
    return out


def blocks_consistent(blocks: dict[str, dict[str, Any]], failed: int) -> bool | None:
    """The block gate: no failed run, and the NEES of each block of :data:`BLOCK_GATE`
    in its band at :data:`GATE_FRACTION` of the epochs or more; None without them."""
    if not all(b in blocks for b in BLOCK_GATE):
        return None
    return failed == 0 and all(
        blocks[b]["epochs"] > 0 and blocks[b]["fraction_in_band"] >= GATE_FRACTION
        for b in BLOCK_GATE
    )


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
    lo, hi = band(count, dof)
    return {
        "mean": total / count,
        "dof": dof,
        "count": count,
        "band": [lo, hi],
        "inside": bool(lo <= total / count <= hi),
        "fraction_runs_in_band": inside / len(per_run),
    }


def state_summary(
    per_run: Sequence[FloatArray], names: Sequence[str] | None = None, level: float = LEVEL
) -> dict[str, Any]:
    """Each state's normalised squared error over the runs against its corrected band.

    Parameters
    ----------
    per_run : sequence of ndarray, each shape (n,)
        Per completed run, each state's squared error over its variance averaged over
        the run's epochs (dimensionless).
    names : sequence of str, optional
        The states' names, shape (n,); ``worst`` is then a name, else an index.
    level : float
        Probability that every one of the ``n`` states lies in its band together.

    Returns
    -------
    dict
        ``mean`` (n,) over the runs, ``band`` (the same for every state: ``N`` degrees
        of freedom, Bonferroni-corrected over the states), ``inside`` (n,) flags,
        ``all_inside``, and ``worst`` (the state furthest outside, by log ratio to the
        band) with its ``worst_mean``; ``names`` when given.
    """
    if not per_run or not len(per_run[0]):
        return {
            "names": None,
            "mean": [],
            "band": None,
            "inside": [],
            "all_inside": False,
            "worst": None,
            "worst_mean": None,
        }
    z2 = np.mean(np.array([np.asarray(r, dtype=float) for r in per_run]), axis=0)
    n, runs = z2.size, len(per_run)
    lo, hi = band(runs, 1, 1.0 - (1.0 - level) / n)
    inside = (z2 >= lo) & (z2 <= hi)
    with np.errstate(divide="ignore"):
        excess = np.maximum(np.log(lo / z2), np.log(z2 / hi))
    worst = int(np.argmax(excess))
    return {
        "names": list(names) if names is not None else None,
        "mean": [float(x) for x in z2],
        "band": [lo, hi],
        "inside": [bool(x) for x in inside],
        "all_inside": bool(np.all(inside)),
        "worst": names[worst] if names is not None else worst,
        "worst_mean": float(z2[worst]),
    }


def beta_within_3sigma(per_run: Sequence[FloatArray]) -> float | None:
    """Fraction of (run, coefficient) pairs whose flexure error is within 3 sigma.

    ``per_run`` items: the final error over sigma of each coefficient, shape (6,);
    None without any.
    """
    z = [np.abs(np.asarray(r, dtype=float)) for r in per_run if len(r)]
    if not z:
        return None
    return float(np.mean(np.concatenate(z) <= 3.0))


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


def consistent(
    nees: dict[str, Any],
    failed: int,
    *,
    states: dict[str, Any] | None = None,
    nis: dict[str, dict[str, Any]] | None = None,
    beta_within: float | None = None,
) -> bool:
    """The gate: every part given must pass.

    No failed run; the run-average NEES in its band at :data:`GATE_FRACTION` of the
    epochs or more, and its time average in the band too; with
    ``states`` (:func:`state_summary`) every state inside its band; with ``nis``
    (:func:`nis_summary` by stream) every stream's mean inside its band; with
    ``beta_within`` (:func:`beta_within_3sigma`) at least :data:`BETA_FRACTION`.
    """
    ok = bool(failed == 0 and nees["epochs"] and nees["fraction_in_band"] >= GATE_FRACTION)
    if ok:
        lo, hi = nees["band"]
        ok = bool(lo <= nees["mean"] <= hi)
    if states is not None:
        ok = ok and bool(states["all_inside"])
    if nis is not None:
        ok = ok and all(v["inside"] for v in nis.values())
    if beta_within is not None:
        ok = ok and beta_within >= BETA_FRACTION
    return ok
