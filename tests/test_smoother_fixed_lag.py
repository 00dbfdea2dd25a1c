r"""The smoother's marginal covariances against independent references, fixed-lag mode first.

On the first 20 s of ``shaker-sine-dwell`` (1 kHz IMU, seed 2 of the
scenario, keyframes every 0.1 s):

- the batch marginals (:func:`~flexobs.estimators.smoother.marginals.backward_covariances`)
  are those of a dense Householder QR of the whole whitened graph;
- each keyframe ``j`` that the fixed-lag smoother reports at the update of
  keyframe ``e`` has the marginal of ``j`` given the data up to ``e``: that
  of a batch smoother over the stages up to ``e`` only. For the
  linear-Gaussian part the two are the same; what separates them is the
  linearization point (the fixed-lag smoother keeps its factors at the
  filter's attitudes, the truncated batch relinearizes at its optimum), and
  the IMU factors' Jacobians change with the attitude by relative amounts of
  the order of the difference, below 1e-5 rad here: every block's sigmas
  within 1e-4 (measured 1.2e-6 on 90 s with a 10 s lag, 51 states);
- the last keyframe of the last window is reported with the data up to it:
  its covariance is the causal (filtered) one.

Both on the grade's default (51 states, the constant sensor errors in the
static vector ``S``) and on 21 states (beta only).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import B, V, X
from scipy.linalg import solve_triangular

from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.datasets.h5io import open_dataset
from flexobs.estimators.config import load_config
from flexobs.estimators.smoother import run_smoother
from flexobs.estimators.smoother.batch import _Builder, _optimize, prepare, smoother_states
from flexobs.estimators.smoother.graph import F
from flexobs.estimators.smoother.incremental import run_fixed_lag
from flexobs.estimators.smoother.marginals import backward_covariances

pytestmark = pytest.mark.slow

LAG_S = 5.0
DURATION_S = 20.0
STATES = {"51": None, "21": ["beta"]}
BLOCKS = {
    "attitude": slice(0, 3),
    "position": slice(3, 6),
    "velocity": slice(6, 9),
    "accel bias": slice(9, 12),
    "gyro bias": slice(12, 15),
    "S": slice(15, None),
}
"""Blocks of the tangent ``(X, V, B, S)`` (GTSAM order: pose rotation, translation)."""


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    scn, text = sc.load("shaker-sine-dwell", {"imu.rate_hz": 1000.0})
    path = tmp_path_factory.mktemp("fixed_lag") / "shaker.h5"
    sm.run(sm.prepare(scn, text, duration=DURATION_S), path)
    return path


def _overrides(states: list[str] | None, mode: str) -> dict[str, Any]:
    ov: dict[str, Any] = {"smoother.mode": mode, "smoother.lag_s": LAG_S}
    if states is not None:
        ov["filter.states"] = states
    return ov


def _built(data: Path, states: list[str] | None, mode: str = "fixed-lag") -> Any:
    config = load_config(None, _overrides(states, mode))
    with open_dataset(data) as src:
        if states is None:
            config, _ = smoother_states(config, src.info.sensor_model)
        inp = prepare(src, config)
    b = _Builder(inp, config)
    b.build()
    return b, inp.t0 + inp.T * inp.keyframes.astype(np.float64)


def _truncated(b: Any, e: int) -> tuple[gtsam.GaussianFactorGraph, list[int], dict[int, int]]:
    """The graph of the stages up to ``e``, linearized at its batch solution; ordering, dims."""
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    for s in range(e + 1):
        graph.push_back(b.stage_graphs[s])
        values.insert(b.stage_values[s])
    sol, _, reason = _optimize(graph, values, 50)
    assert not reason, reason
    order, dims = [], {}
    for k in range(e + 1):
        for key, d in ((X(k), 6), (V(k), 3), (B(k), 6)):
            if sol.exists(key):
                order.append(key)
                dims[key] = d
    if b.has_static:
        order.append(F)
        dims[F] = b.sensors.p
    return graph.linearize(sol), order, dims


def _keys(b: Any, j: int) -> list[int]:
    return [X(j), V(j), B(min(j, b.K - 2))] + ([F] if b.has_static else [])


def _assert_sigmas(got: np.ndarray, ref: np.ndarray, rtol: float, what: str) -> None:
    s_got, s_ref = np.sqrt(np.diag(got)), np.sqrt(np.diag(ref))
    for name, sl in BLOCKS.items():
        np.testing.assert_allclose(s_got[sl], s_ref[sl], rtol=rtol, err_msg=f"{what}: {name}")


@pytest.mark.parametrize("states", ["51", "21"])
def test_batch_marginals_are_a_dense_qr(data: Path, states: str) -> None:
    """The backward recursion over the QR Bayes net against a dense QR of the same whitened
    graph (10 s of it), every block of every keyframe to 1e-8 (measured 6e-14). With a
    ``Constrained`` noise model in the graph (GTSAM's for any sigma below 1e-8) the vertical
    velocity and position sigmas were off by up to 97%."""
    b, _ = _built(data, STATES[states], "batch")
    e = 100
    lin, order, dims = _truncated(b, e)
    for i in range(lin.size()):
        model = lin.at(i).get_model() if hasattr(lin.at(i), "get_model") else None
        assert not isinstance(model, gtsam.noiseModel.Constrained)
    groups = [[X(j), V(j), B(min(j, e - 1))] + ([F] if b.has_static else []) for j in range(e + 1)]
    got: dict[int, np.ndarray] = {}
    backward_covariances(lin, order, dims, groups, got.__setitem__)
    ordering = gtsam.Ordering()
    for k in order:
        ordering.push_back(k)
    A, _ = lin.jacobian(ordering)
    R = np.linalg.qr(A, mode="r")
    Rinv = solve_triangular(R, np.eye(R.shape[0]))
    start = dict(zip(order, np.cumsum([0] + [dims[k] for k in order]), strict=False))
    for j, keys in enumerate(groups):
        idx = np.concatenate([np.arange(start[k], start[k] + dims[k]) for k in keys])
        _assert_sigmas(got[j], Rinv[idx] @ Rinv[idx].T, 1e-8, f"keyframe {j}")


@pytest.mark.parametrize("states", ["51", "21"])
def test_fixed_lag_covariance_is_the_truncated_batch(data: Path, states: str) -> None:
    """Every keyframe reported at two updates (mid-run and the last) against the batch
    smoother over the data up to that update: every block's sigmas within 1e-4."""
    b, t = _built(data, STATES[states])
    lagged, _ = run_fixed_lag(
        list(zip(b.stage_graphs, b.stage_values, strict=True)), t, LAG_S, b.has_static
    )
    assert sorted(lagged.covariance) == list(range(b.K))
    at: dict[int, list[int]] = {}
    for j, e in lagged.reported_at.items():
        at.setdefault(e, []).append(j)
    mid = min(e for e in at if e >= b.K // 2 + 25)
    assert len(at[mid]) >= 1 and len(at[b.K - 1]) > 40
    for e in (mid, b.K - 1):
        lin, order, dims = _truncated(b, e)
        got: dict[int, np.ndarray] = {}
        backward_covariances(lin, order, dims, [_keys(b, j) for j in at[e]], got.__setitem__)
        ref = {j: got[g] for g, j in enumerate(at[e])}
        for j in at[e]:
            # each keyframe leaves the window one lag after its time
            assert t[e] - LAG_S <= t[j] + 1e-9
            _assert_sigmas(lagged.covariance[j], ref[j], 1e-4, f"keyframe {j} at {e}")


@pytest.mark.parametrize("states", ["51", "21"])
def test_fixed_lag_last_keyframe_is_the_causal_covariance(data: Path, states: str) -> None:
    """What the result file holds: the last keyframe, reported with the data up to it, has
    the causal covariance of the same run (every state within 1e-4)."""
    config = load_config(None, _overrides(STATES[states], "fixed-lag"))
    with open_dataset(data) as src:
        r = run_smoother(src, config)
    assert r.ok, r.reason
    assert r.P_causal is not None
    s_post = np.sqrt(np.diag(r.P_post[-1]))
    s_causal = np.sqrt(np.diag(r.P_causal[-1]))
    np.testing.assert_allclose(s_post, s_causal, rtol=1e-4)
    np.testing.assert_allclose(r.epoch_sigma[-1], s_post)
