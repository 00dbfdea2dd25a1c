"""The incremental modes: iSAM2 fed keyframe by keyframe, and the incremental fixed-lag smoother.

Both take the graph the batch smoother builds, in the stages in which it
becomes known (what each keyframe adds: its IMU factor, bias random walk,
new variables and aiding), and use QR factorization (the Cholesky path of
GTSAM 4.3 rejects well-posed IMU graphs as indeterminate). The flexure vector
``beta`` appears in linear factors only, so it is never relinearized; in the
fixed-lag smoother its timestamp is refreshed at every update so that it is
never marginalized.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, V, X
from numpy.typing import NDArray

from flexobs.estimators.smoother.graph import F

FloatArray = NDArray[np.float64]


RELINEARIZE_ROTATION = 1e-3
"""Attitude step (rad) above which a pose is relinearized.

An attitude left off by ``d`` rad misplaces the velocity change of a
one-second interval (about ``g`` times a second) by ``d^2 g / 2`` to second
order: 5e-6 m/s at 1e-3 rad, a twentieth of the velocity noise of a
navigation-grade interval; GTSAM's default of 0.1 rad would allow 5e-2 m/s."""

RELINEARIZE_LINEAR = 1e3
"""Step (m, m/s, bias units) above which a position, velocity or bias is relinearized.

The IMU factor is linear in the positions and velocities for a fixed
attitude (its Jacobians by them depend on the attitudes only), the GNSS and
velocity factors are linear in them too, and the bias enters the IMU factor
through GTSAM's first-order bias correction, which is linear: relinearizing
them changes nothing but costs a re-elimination from each relinearized
keyframe to the root. With one threshold for everything (GTSAM's 0.1), every
smoothed position that moves a decimetre from the filter's pulls its part of
the tree into each update (measured: about 60 variables relinearized and
110 re-eliminated per keyframe on an hour of flight, against the new
keyframe's own few)."""


RELINEARIZE_SKIP = 10
"""Updates between two relinearization checks."""

RELINEARIZE_ROTATION_FIXED_LAG = 0.1
"""The fixed-lag smoother's threshold for every variable: its covariances are those at its
linearization point, which must follow the estimate."""


def _thresholds(static_size: int) -> gtsam.ISAM2ThresholdMap:
    """Relinearization threshold per variable type (pose, velocity, bias, static vector)."""
    m = gtsam.ISAM2ThresholdMap()
    lin = RELINEARIZE_LINEAR
    m.insert(("x", np.array([RELINEARIZE_ROTATION] * 3 + [lin] * 3)))
    m.insert(("v", np.full(3, lin)))
    m.insert(("b", np.full(6, lin)))
    if static_size:
        m.insert(("f", np.full(static_size, lin)))
    return m


def _static_size(stages: list[tuple[gtsam.NonlinearFactorGraph, gtsam.Values]]) -> int:
    """Size of the static vector ``F`` (0 when the graph has none)."""
    first = stages[0][1] if stages else gtsam.Values()
    return int(first.atVector(F).size) if first.exists(F) else 0


def _params(full_backsubstitution: bool, static_size: int) -> gtsam.ISAM2Params:
    p = gtsam.ISAM2Params()
    p.setFactorization("QR")
    if full_backsubstitution:
        # the fixed-lag smoother: every estimate it reports is read with its covariance at
        # that update, so everything is relinearized (GTSAM's threshold, at every update)
        p.setRelinearizeThreshold(RELINEARIZE_ROTATION_FIXED_LAG)
        p.relinearizeSkip = 1
    else:
        p.setRelinearizeThreshold(_thresholds(static_size))
        # the relinearization check visits every variable: at every update its cost grows
        # with the graph; the attitudes it looks for move far slower than one keyframe
        p.relinearizeSkip = RELINEARIZE_SKIP
    if full_backsubstitution:
        # GTSAM's default wildfire threshold (1e-3) leaves the biases and flexure
        # coefficients, whose steps are far smaller, at stale values in each estimate
        p.setOptimizationParams(gtsam.ISAM2GaussNewtonParams(0.0))
    return p


def _timing(times: list[float], cpu: list[float]) -> dict[str, float]:
    """Median and maximum update time, wall and process CPU, ms."""
    out = {}
    for name, values in (("update_ms", times), ("update_ms_cpu", cpu)):
        t = np.asarray(values) * 1e3
        out[f"{name}_median"] = float(np.median(t)) if t.size else 0.0
        out[f"{name}_max"] = float(t.max()) if t.size else 0.0
    return out


def run_isam2(
    stages: list[tuple[gtsam.NonlinearFactorGraph, gtsam.Values]],
    progress: Callable[[int], None] | None = None,
) -> tuple[gtsam.Values, dict[str, Any]]:
    """Feed the stages to iSAM2 one by one; the estimate after the last.

    Returns the estimate and ``update_ms_median`` / ``update_ms_max`` (wall
    time of each keyframe's update) and ``update_ms_cpu_median`` /
    ``update_ms_cpu_max`` (its process CPU time, which a shared machine's
    load does not stretch).
    """
    # partial back-substitution while feeding (its cost does not grow with the graph), one
    # full back-substitution for the estimate at the end
    isam = gtsam.ISAM2(_params(False, _static_size(stages)))
    times, cpu = [], []
    for e, (graph, values) in enumerate(stages):
        t, c = time.perf_counter(), time.process_time()
        isam.update(graph, values)
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
        if progress is not None:
            progress(e)
    # let the last relinearizations settle
    for _ in range(3):
        isam.update()
    return isam.calculateBestEstimate(), _timing(times, cpu)


@dataclass
class LaggedEstimates:
    """What a fixed-lag smoother gave for each keyframe as it left the window."""

    values: gtsam.Values = field(default_factory=gtsam.Values)
    """``X``, ``V``, ``B`` of each keyframe (``F``: its final estimate)."""
    beta: dict[int, FloatArray] = field(default_factory=dict)
    """``beta`` at the time each keyframe was reported."""
    covariance: dict[int, FloatArray] = field(default_factory=dict)
    """Joint covariance of ``X, V, B(, F)`` of each keyframe then (GTSAM tangent order)."""
    reported_at: dict[int, int] = field(default_factory=dict)
    """The keyframe at whose update each keyframe was reported."""


def run_fixed_lag(
    stages: list[tuple[gtsam.NonlinearFactorGraph, gtsam.Values]],
    t: FloatArray,
    lag: float,
    has_beta: bool,
    progress: Callable[[int], None] | None = None,
) -> tuple[LaggedEstimates, dict[str, Any]]:
    """Run GTSAM's incremental fixed-lag smoother over the stages (keyframe times ``t``).

    Each keyframe is reported by the last update before it leaves the window
    (``t_e - lag`` passes it), with the joint marginal covariance of its
    variables and beta: what an online user would have had then. The
    keyframes still in the window at the end are reported by the last update.
    """
    # every reported estimate must be current: full back-substitution (over the window only)
    smoother = gtsam.IncrementalFixedLagSmoother(lag, _params(True, _static_size(stages)))
    K = len(stages)
    last_error = float("nan")
    out = LaggedEstimates()
    times, cpu = [], []
    reported = 0
    for e, (graph, values) in enumerate(stages):
        stamps: dict[Any, Any] = {}
        for k in values.keys():
            stamps[int(k)] = float(t[e])
        if has_beta:
            stamps[int(F)] = float(t[e])
        tic, c = time.perf_counter(), time.process_time()
        res = smoother.update(graph, values, stamps)
        times.append(time.perf_counter() - tic)
        cpu.append(time.process_time() - c)
        last_error = float(res.getError())
        nxt = t[e + 1] - lag if e + 1 < K else np.inf
        est = None
        while reported < K and reported <= e and (t[reported] < nxt or e == K - 1):
            if reported == K - 1 and e < K - 1:
                break
            if est is None:
                est = smoother.calculateEstimate()
            j = reported
            bj = B(min(j, K - 2))
            if not est.exists(bj):
                break
            keys = [X(j), V(j), bj] + ([F] if has_beta else [])
            out.values.insert(X(j), est.atPose3(X(j)))
            out.values.insert(V(j), est.atVector(V(j)))
            if j < K - 1:
                out.values.insert(bj, est.atConstantBias(bj))
            if has_beta:
                out.beta[j] = np.asarray(est.atVector(F), dtype=float)
            out.covariance[j] = _joint(smoother.getISAM2(), keys)
            out.reported_at[j] = e
            reported += 1
        if progress is not None:
            progress(e)
    if has_beta:
        out.values.insert(F, smoother.calculateEstimate().atVector(F))
    return out, {**_timing(times, cpu), "window_error": last_error}


def _joint(isam: gtsam.ISAM2, keys: list[int]) -> FloatArray:
    """Joint marginal covariance of ``keys`` from iSAM2's Bayes tree, in the order given.

    A pass from the keys' cliques to the root, over the fixed-lag window only
    (the window's length, not the run's, sets its cost); it agrees with a
    batch smoother over the same data (``tests/test_smoother_fixed_lag.py``).
    """
    kv = gtsam.KeyVector(keys)
    jm = isam.jointMarginalCovariance(kv)
    sizes = [jm.at(k, k).shape[0] for k in keys]
    n = sum(sizes)
    cov = np.empty((n, n))
    off = np.concatenate([[0], np.cumsum(sizes)])
    for a, ka in enumerate(keys):
        for b, kb in enumerate(keys):
            cov[off[a] : off[a + 1], off[b] : off[b + 1]] = jm.at(ka, kb)
    return cov
