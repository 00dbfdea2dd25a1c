r"""Marginal covariances of a factor graph by QR elimination and a backward recursion.

GTSAM's ``Marginals`` uses Cholesky, whose pivot test rejects well-posed IMU
graphs. Here the graph, linearized at the solution, is eliminated with QR in
a given ordering into a Bayes net of conditionals
``R x_f + S x_P = d + e`` (``e`` unit Gaussian), and the joint covariance of
each frontal variable with the variables already processed follows in reverse
order from

.. math::
    \Sigma_{fa} = -R^{-1} S\,\Sigma_{Pa}, \qquad
    \Sigma_{ff} = R^{-1} R^{-T} + R^{-1} S\,\Sigma_{PP} S^T R^{-T},

keeping only the variables a later step still needs (for a keyframe chain in
time order with the flexure vector last, a few keyframes' worth), so the
whole pass is linear in the number of keyframes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import gtsam
import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

FloatArray = NDArray[np.float64]


def backward_covariances(
    graph: gtsam.GaussianFactorGraph,
    ordering: Sequence[int],
    dims: dict[int, int],
    want: Sequence[Sequence[int]],
    on_joint: Callable[[int, FloatArray], None],
) -> None:
    """Eliminate ``graph`` with QR in ``ordering``; report the joint covariance of key groups.

    Parameters
    ----------
    graph : gtsam.GaussianFactorGraph
        The linearized graph.
    ordering : sequence of int
        Elimination order (every key of the graph).
    dims : dict
        Tangent dimension of each key.
    want : sequence of key groups
        ``on_joint(g, cov)`` is called once for each group ``g`` with the joint
        covariance of its keys in the given order, as soon as all are processed.
    on_joint : callable
    """
    order = gtsam.Ordering()
    for k in ordering:
        order.push_back(k)
    net = graph.eliminateSequential(order, gtsam.EliminateQR)
    n = net.size()
    conds = [net.at(i) for i in range(n)]
    frontal = [int(c.firstFrontalKey()) for c in conds]
    parents = [[int(k) for k in c.keys()][1:] for c in conds]
    last_use: dict[int, int] = {}
    for i, ps in enumerate(parents):
        for k in ps:
            last_use[k] = min(last_use.get(k, i), i)
    group_of: dict[int, list[int]] = {}
    for g, keys in enumerate(want):
        for k in keys:
            group_of.setdefault(k, []).append(g)
    pending = [len(keys) for keys in want]
    active: list[int] = []
    offset: dict[int, int] = {}
    cov = np.zeros((0, 0))
    held: dict[int, int] = {}  # key -> groups started and not yet reported that hold it
    for i in range(n - 1, -1, -1):
        c, f = conds[i], frontal[i]
        R = np.array(c.R(), copy=True)
        S = np.array(c.S(), copy=True) if parents[i] else np.zeros((R.shape[0], 0))
        model = c.get_model()
        if model is not None:
            sig = np.asarray(model.sigmas(), dtype=float)
            R, S = R / sig[:, None], S / sig[:, None]
        idx = np.concatenate(
            [np.arange(offset[k], offset[k] + dims[k]) for k in parents[i]]
            or [np.zeros(0, dtype=int)]
        ).astype(int)
        Rinv = np.linalg.inv(R)
        A = -Rinv @ S  # x_f = A x_P + noise
        cross = A @ cov[idx, :] if idx.size else np.zeros((R.shape[0], cov.shape[0]))
        ff = Rinv @ Rinv.T
        if idx.size:
            ff = ff + A @ cov[np.ix_(idx, idx)] @ A.T
        ff = 0.5 * (ff + ff.T)
        m = cov.shape[0]
        d = dims[f]
        new = np.empty((m + d, m + d))
        new[:m, :m] = cov
        new[m:, :m] = cross
        new[:m, m:] = cross.T
        new[m:, m:] = ff
        cov = new
        offset[f] = m
        active.append(f)
        for g in group_of.get(f, []):
            if pending[g] == len(want[g]):
                for k in want[g]:
                    held[k] = held.get(k, 0) + 1
            pending[g] -= 1
            if pending[g] == 0:
                sel = np.concatenate([np.arange(offset[k], offset[k] + dims[k]) for k in want[g]])
                on_joint(g, cov[np.ix_(sel, sel)].copy())
                for k in want[g]:
                    held[k] -= 1
        # drop what no earlier conditional and no open group needs
        keep = [k for k in active if last_use.get(k, -1) < i and last_use.get(k, -1) >= 0]
        keep += [k for k in active if held.get(k, 0) > 0 and k not in keep]
        if len(keep) < len(active):
            sel = np.concatenate(
                [np.arange(offset[k], offset[k] + dims[k]) for k in keep] or [np.zeros(0, int)]
            ).astype(int)
            cov = cov[np.ix_(sel, sel)]
            offset, pos = {}, 0
            for k in keep:
                offset[k] = pos
                pos += dims[k]
            active = keep
    del net


def causal_covariances(
    stages: Sequence[gtsam.NonlinearFactorGraph],
    values: gtsam.Values,
    frontier: Callable[[int], Sequence[int]],
    on_joint: Callable[[int, FloatArray], None],
    start: int = 1,
) -> None:
    """Joint covariance of each stage's frontier given the stages up to it (a filter's).

    A square-root information filter over the graph linearized at ``values``:
    stage ``e``'s factors join what is left of the earlier ones, every key not
    in ``frontier(e)`` is eliminated with QR (none of them appears in a later
    stage), and the joint covariance of the frontier follows from the QR
    factor of what remains, never from the information matrix, whose dynamic
    range at navigation grade is far too wide to invert. Linear in the number
    of stages.

    Parameters
    ----------
    stages : sequence of gtsam.NonlinearFactorGraph
        What each keyframe adds, in time order.
    values : gtsam.Values
        The linearization point (every key of every stage).
    frontier : callable
        ``frontier(e)``: the keys whose joint covariance is wanted after stage
        ``e``, which are also the only ones that later stages may share.
    on_joint : callable
        ``on_joint(e, cov)`` with the covariance in the order of ``frontier(e)``.
    start : int
        First stage whose covariance is reported (earlier ones are only filtered).
    """
    carry = gtsam.GaussianFactorGraph()
    for e, stage in enumerate(stages):
        carry.push_back(stage.linearize(values))
        keep = [int(k) for k in frontier(e)]
        kept = set(keep)
        old = sorted({int(k) for k in carry.keyVector()} - kept)
        if old:
            order = gtsam.Ordering()
            for k in old:
                order.push_back(k)
            _, carry = carry.eliminatePartialSequential(order, gtsam.EliminateQR)
        if e < start:
            continue
        if not kept <= {int(k) for k in carry.keyVector()}:
            raise RuntimeError(f"stage {e} leaves no information on some frontier keys")
        order = gtsam.Ordering()
        for k in keep:
            order.push_back(k)
        A, _ = carry.jacobian(order)  # whitened, columns in the frontier's order
        R: FloatArray = np.asarray(np.linalg.qr(A, mode="r"))
        Rinv, info = lapack.dtrtri(R)  # triangular inverse (scipy's solve_triangular is slower)
        if info != 0 or R.shape[0] < R.shape[1]:
            raise np.linalg.LinAlgError(f"stage {e}: the frontier's QR factor is singular")
        on_joint(e, Rinv @ Rinv.T)
