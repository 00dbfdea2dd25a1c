r"""Observability of the flexure coefficients: from a covariance and from the linear system.

Two views of the same question, *which coefficients and which combinations of
them can the data teach* (``docs/estimation.md``, "Observability"):

**Covariance.** With the prior covariance ``P0_b`` of ``beta`` (Cholesky
factor ``L``) and a posterior ``P_b``, the prior-normalised covariance
``S = L^-1 P_b L^-T`` is the identity before any data. Its diagonal gives each
coefficient's sigma ratio ``sqrt(P_b[i, i] / P0_b[i, i])`` (for a diagonal
prior); its eigen-decomposition ``S = V diag(r^2) V^T`` gives the directions:
the combination ``sum_i V[i, k] beta_i / sigma0_i`` is known to ``r_k`` of its
prior sigma. A ratio <= 0.3 is ``observable``, 0.3-0.9 ``weak``, above 0.9
``unobservable``.

**Linear system, no noise realisation.** The filter's own linearisation along
the run: the transition ``Phi_k`` from epoch ``k-1`` to ``k``, the process
noise ``Q_k`` accumulated into that prediction, and the measurement
information ``Y_k = sum H^T R^-1 H`` of the measurements used at epoch ``k``.
From these alone:

- the covariance recursion ``P-_k = Phi_k P+_{k-1} Phi_k^T + Q_k``,
  ``P+_k = (I + P-_k Y_k)^-1 P-_k`` reproduces the filter's covariance (the
  filter's reset of the attitude error, a rotation by the applied correction,
  is left out: a relative change of the order of the attitude correction,
  1e-5 for navigation-grade runs);
- the observability Gramian of a stretch of epochs ``s .. e-1`` about the
  state at ``s``, without process noise,
  ``G = sum_k Phi(k, s)^T Y_k Phi(k, s)``, ``Phi(k, s) = Phi_k ... Phi_{s+1}``.
  Piecewise-constant analysis in the manner of Goshen-Meskin and Bar-Itzhack
  (IEEE Trans. AES 28(4), 1992): each segment's Gramian about its own start is
  the Gramian of that segment's observability matrix; their sum is the
  Gramian of the *stripped* observability matrix (the segments' matrices
  stacked without the transitions between them), which has the rank of the
  total one when, in every segment, the unobservable states of that segment
  are not moved by its transition (``Phi_j x = x`` on its null space). The
  total Gramian maps each segment back to the start of the run.

The information that a Gramian carries about ``beta`` with the other states
free is the Schur complement ``M = G_bb - G_bo G_oo^+ G_ob``; in prior-normalised
units its eigenvalues ``lambda`` are the information of each direction
relative to the prior, its rank and condition number say how many directions
the data fix at all, and ``1 / sqrt(1 + lambda)`` is the sigma ratio that
direction would reach with that information and the prior (the same classes).
All functions work in SI units and do no I/O.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Final

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

OBSERVABLE_MAX: Final = 0.3
"""Largest posterior/prior sigma ratio called ``observable``."""

WEAK_MAX: Final = 0.9
"""Largest ratio called ``weak``; above it, ``unobservable``."""

CLUSTER_TOL: Final = 0.02
"""Eigenvalues of the normalised covariance closer than this (in variance ratio)
span one subspace, whose directions are then chosen along the coefficients."""


def classify(ratio: float) -> str:
    """``observable`` (ratio <= 0.3), ``weak`` (<= 0.9) or ``unobservable``."""
    if ratio <= OBSERVABLE_MAX:
        return "observable"
    if ratio <= WEAK_MAX:
        return "weak"
    return "unobservable"


@dataclass(frozen=True)
class Direction:
    """A combination of prior-normalised coefficients and how well it is known.

    Attributes
    ----------
    weights : ndarray, shape (m,)
        Unit vector ``u``: the combination ``sum_i u_i beta_i / sigma0_i``,
        signed so that the largest weight is positive.
    ratio : float
        Posterior over prior sigma of the combination.
    """

    weights: FloatArray
    ratio: float

    @property
    def cls(self) -> str:
        return classify(self.ratio)


def _whitener(prior: FloatArray) -> FloatArray:
    """Lower Cholesky factor of a prior covariance, (m, m)."""
    return np.linalg.cholesky(np.asarray(prior, dtype=float))


def normalised(P: FloatArray, prior: FloatArray) -> FloatArray:
    """Prior-normalised covariance ``L^-1 P L^-T``, shape of ``P`` ((..., m, m))."""
    L = _whitener(prior)
    A = np.linalg.solve(L, np.asarray(P, dtype=float))  # L^-1 P
    S = np.swapaxes(np.linalg.solve(L, np.swapaxes(A, -1, -2)), -1, -2)  # (L^-1 P) L^-T
    return 0.5 * (S + np.swapaxes(S, -1, -2))


def coefficient_ratios(P: FloatArray, prior: FloatArray) -> FloatArray:
    """Posterior over prior sigma of each coefficient, (..., m)."""
    d = np.diagonal(np.asarray(P, dtype=float), axis1=-2, axis2=-1)
    return np.sqrt(np.maximum(d, 0.0) / np.diag(prior))


def _sign(u: FloatArray) -> FloatArray:
    return u if u[np.argmax(np.abs(u))] >= 0 else -u


def _along_axes(V: FloatArray) -> FloatArray:
    """An orthonormal basis of span(V) chosen greedily along the coordinate axes."""
    P = V @ V.T
    out = []
    for _ in range(V.shape[1]):
        norms = np.linalg.norm(P, axis=0)
        i = int(np.argmax(norms))
        v = P[:, i] / norms[i]
        out.append(v)
        P = P - np.outer(v, v)
    return np.column_stack(out)


def directions(S: FloatArray) -> list[Direction]:
    """Eigen-directions of a prior-normalised covariance, best known first.

    Parameters
    ----------
    S : ndarray, shape (m, m)
        ``normalised(P, prior)``.

    Returns
    -------
    list of Direction
        ``m`` directions. Within a cluster of (nearly) equal eigenvalues, where
        the eigenvectors are arbitrary, the basis is chosen along the
        coefficients (for example ``beta_zx``, ``beta_zy`` and
        ``(beta_xz - beta_yz) / sqrt 2`` for three unobservable ones).
    """
    w, V = np.linalg.eigh(0.5 * (S + S.T))
    w = np.maximum(w, 0.0)
    out: list[Direction] = []
    i = 0
    while i < w.size:
        j = i + 1
        while j < w.size and w[j] - w[i] < CLUSTER_TOL:
            j += 1
        block = V[:, i:j] if j - i == 1 else _along_axes(V[:, i:j])
        for c in range(block.shape[1]):
            u = _sign(block[:, c])
            var = float(u @ S @ u)
            out.append(Direction(u, float(np.sqrt(max(var, 0.0)))))
        i = j
    out.sort(key=lambda d: d.ratio)
    return out


def describe(
    weights: FloatArray, names: Sequence[str], digits: int = 2, smallest: float = 0.05
) -> str:
    """A direction as a named combination, e.g. ``0.71 beta_xz + 0.71 beta_yz``.

    Weights are rounded to ``digits`` decimals; those below ``smallest`` in magnitude
    are left out of the text (they stay in the weights).
    """
    terms = []
    rounded = [round(float(w), digits) for w in weights]
    order = sorted(range(len(rounded)), key=lambda i: (-abs(rounded[i]), i))
    for i in order:
        r, name = rounded[i], names[i]
        if r == 0.0 or abs(r) < smallest:
            continue
        sign = "-" if r < 0 else "+"
        mag = f"{abs(r):.{digits}f}"
        terms.append((sign, name if mag == f"{1:.{digits}f}" else f"{mag} {name}"))
    if not terms:
        return "0"
    text = ("-" if terms[0][0] == "-" else "") + terms[0][1]
    return text + "".join(f" {s} {t}" for s, t in terms[1:])


def bias_correlation(P_beta: FloatArray, P_cross: FloatArray, P_bias: FloatArray) -> FloatArray:
    """Correlation coefficients of each ``beta`` with each gyro bias, (6, 3)."""
    sb = np.sqrt(np.maximum(np.diag(P_beta), 0.0))
    sg = np.sqrt(np.maximum(np.diag(P_bias), 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        c = P_cross / np.outer(sb, sg)
    return np.where(np.isfinite(c), c, 0.0)


def window_reduction(
    t: FloatArray,
    S: FloatArray,
    windows: Sequence[tuple[float, float]],
    vectors: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Variance removed inside time windows, in units of the prior variance.

    Parameters
    ----------
    t : ndarray, shape (K,)
        Epoch times, s.
    S : ndarray, shape (K, m, m)
        Prior-normalised covariance at each epoch (the prior is the identity
        before the first epoch).
    windows : sequence of (start, end)
        Time windows, s; the reductions of several windows add.
    vectors : ndarray, shape (d, m)
        Unit directions (rows) in the normalised coordinates.

    Returns
    -------
    coefficients : ndarray, shape (m,)
        ``S[i, i]`` at the start of the windows minus at their end, summed.
    directions : ndarray, shape (d,)
        The same for ``u^T S u`` of each direction.
    """
    m = S.shape[-1]
    eye = np.eye(m)

    def at(time: float) -> FloatArray:
        k = int(np.searchsorted(t, time, side="right")) - 1
        return eye if k < 0 else S[k]

    red_c, red_d = np.zeros(m), np.zeros(vectors.shape[0])
    for a, b in windows:
        before, after = at(a), at(b)
        red_c += np.diag(before) - np.diag(after)
        red_d += np.einsum("di,ij,dj->d", vectors, before - after, vectors)
    return red_c, red_d


# --- the linear system along the run -------------------------------------------------------


@dataclass
class LinearSystem:
    """The filter's linearisation along a run, SI units.

    Attributes
    ----------
    Phi : ndarray, shape (K, n, n)
        Transition from epoch ``k-1`` (the start for ``k = 0``) to epoch ``k``.
    Q : ndarray, shape (K, n, n)
        Process noise of that prediction.
    information : ndarray, shape (K, n, n)
        ``sum H^T R^-1 H`` of the measurements used at epoch ``k``.
    P0 : ndarray, shape (n, n)
        Initial covariance.
    scale : ndarray, shape (n,)
        Prior sigma of every state (1 where it is zero): the unit of the
        normalised matrices the functions below work with.
    """

    Phi: FloatArray
    Q: FloatArray
    information: FloatArray
    P0: FloatArray
    scale: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        K, n = self.Phi.shape[0], self.P0.shape[0]
        for name in ("Phi", "Q", "information"):
            if getattr(self, name).shape != (K, n, n):
                raise ValueError(f"{name} has shape {getattr(self, name).shape}, not {(K, n, n)}")
        d = np.sqrt(np.diag(self.P0))
        self.scale = np.where(d > 0, d, 1.0)

    @property
    def epochs(self) -> int:
        return int(self.Phi.shape[0])

    def prior_information(self) -> FloatArray:
        """Inverse of the normalised initial covariance, (n, n)."""
        return np.asarray(np.linalg.inv(self._normalised()[3]), dtype=np.float64)

    def _normalised(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        d = self.scale
        Phi = self.Phi * (d[None, None, :] / d[None, :, None])  # D^-1 Phi D
        Q = self.Q / np.outer(d, d)[None]
        Y = self.information * np.outer(d, d)[None]
        P0 = self.P0 / np.outer(d, d)
        return Phi, Q, Y, P0


def covariance_recursion(system: LinearSystem, keep: Sequence[int]) -> FloatArray:
    """Posterior covariance of the ``keep`` states at every epoch from the linear system alone.

    Returns
    -------
    ndarray, shape (K, len(keep), len(keep))
        SI units.
    """
    Phi, Q, Y, P = system._normalised()
    n = P.shape[0]
    idx = np.asarray(keep, dtype=int)
    out = np.empty((system.epochs, idx.size, idx.size))
    eye = np.eye(n)
    for k in range(system.epochs):
        P = Phi[k] @ P @ Phi[k].T + Q[k]
        if np.any(Y[k]):
            P = np.linalg.solve(eye + P @ Y[k], P)
        P = 0.5 * (P + P.T)
        out[k] = P[np.ix_(idx, idx)]
    d = system.scale[idx]
    return out * np.outer(d, d)[None]


def gramians(system: LinearSystem, bounds: Sequence[int]) -> list[FloatArray]:
    """Observability Gramian of each stretch of epochs about its own start, normalised.

    Parameters
    ----------
    bounds : sequence of int
        Epoch indices ``0 = b_0 < b_1 < ... < b_J = K``: stretch ``j`` is
        epochs ``b_j .. b_{j+1} - 1``.

    Returns
    -------
    list of ndarray, shape (n, n)
        ``D G_j D`` with ``D`` the prior sigmas (information relative to the
        prior of each state), no process noise.
    """
    Phi, _, Y, _ = system._normalised()
    n = Phi.shape[1]
    out = []
    for s, e in itertools.pairwise(bounds):
        G = np.zeros((n, n))
        M = np.eye(n)
        for k in range(s, e):
            if k > s:
                M = Phi[k] @ M
            if np.any(Y[k]):
                G += M.T @ Y[k] @ M
        out.append(0.5 * (G + G.T))
    return out


def transition(system: LinearSystem, start: int, stop: int) -> FloatArray:
    """Normalised transition from epoch ``start`` to epoch ``stop``, (n, n).

    ``start = -1`` is the initial state (before ``Phi[0]``), where ``P0`` holds.
    """
    Phi = system._normalised()[0]
    M = np.eye(Phi.shape[1])
    for k in range(start + 1, stop + 1):
        M = Phi[k] @ M
    return M


@dataclass(frozen=True)
class BetaInformation:
    """What a Gramian says about ``beta``, prior-normalised.

    Attributes
    ----------
    matrix : ndarray, shape (m, m)
        Information on ``beta`` with the other states free (Schur complement),
        relative to the prior information of ``beta``.
    rank : int
        Numerical rank (eigenvalues above ``1e-9`` of the largest).
    condition : float
        Largest over smallest eigenvalue (``inf`` when singular).
    directions : list of Direction
        Eigen-directions with the ratio ``1 / sqrt(1 + lambda)``.
    """

    matrix: FloatArray
    rank: int
    condition: float
    directions: list[Direction]


def beta_information(
    G: FloatArray, beta: Sequence[int], nuisance_prior: FloatArray | None = None
) -> BetaInformation:
    """The information on ``beta`` in a normalised Gramian, the other states free.

    Parameters
    ----------
    G : ndarray, shape (n, n)
        Normalised Gramian (:func:`gramians`).
    beta : sequence of int
        Indices of the ``beta`` states.
    nuisance_prior : ndarray, shape (n, n), optional
        Normalised prior *information* to add to the other states (so that the
        result is what the data and the priors of the navigation and bias
        states leave; without it, the data alone).

    Notes
    -----
    The directions' ratios ``1 / sqrt(1 + lambda)`` take the prior of ``beta`` as
    the identity in the normalised units: a diagonal prior, independent of the
    other states (the filters' prior).
    """
    b = np.asarray(beta, dtype=int)
    o = np.setdiff1d(np.arange(G.shape[0]), b)
    Goo = G[np.ix_(o, o)]
    if nuisance_prior is not None:
        Goo = Goo + nuisance_prior[np.ix_(o, o)]
    Gob = G[np.ix_(o, b)]
    scale = max(float(np.max(np.abs(np.diag(Goo)))), 1e-300)
    X = scipy.linalg.pinv(Goo / scale, rtol=1e-12) @ (Gob / scale)
    M = G[np.ix_(b, b)] - Gob.T @ X
    M = 0.5 * (M + M.T)
    lam = np.linalg.eigvalsh(M)
    lam = np.maximum(lam, 0.0)
    top = float(lam[-1]) if lam.size else 0.0
    rank = int(np.count_nonzero(lam > 1e-9 * top)) if top > 0 else 0
    cond = float(top / lam[0]) if lam[0] > 1e-9 * top and top > 0 else float("inf")
    # the covariance this information leaves with the prior: (I + M)^-1, same directions
    S = np.linalg.inv(np.eye(b.size) + M)
    return BetaInformation(M, rank, cond, directions(S))


def segment_bounds(t: FloatArray, edges: Sequence[float]) -> list[int]:
    """Epoch index bounds of time segments: ``edges`` (J + 1,) times in s -> (J + 1,) indices.

    Epoch ``k`` belongs to the segment ``[edges[j], edges[j+1])`` that holds ``t[k]``;
    empty segments collapse.
    """
    idx = [int(np.searchsorted(t, e, side="left")) for e in edges]
    idx[0], idx[-1] = 0, int(t.size)
    out = [idx[0]]
    for i in idx[1:]:
        if i > out[-1]:
            out.append(i)
    return out
