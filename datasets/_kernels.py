"""Compiled twin of the truth simulator's inner loop over quadrature nodes.

:meth:`flexobs.datasets.truth.TruthTrajectory.increments` evaluates, at every
quadrature node, the vehicle terms (cubic Lagrange from a coarse grid), the
random vibration (a uniform quintic B-spline) and their combination into body
rate and specific force (``TruthTrajectory._measured``), then sums the
weighted values per sample. With vibration up to 2 kHz that is tens of nodes
per sample, so the array version spends its time on temporaries; this kernel
(numba) does the same arithmetic per node without them. The tests hold it to
the array version within rounding.

Vibration rotations are small (arcseconds to arcminutes); the kernel uses the
Taylor series of the eq. (7) and eq. (9) coefficients, accurate to 1e-15 below
:data:`MAX_ANGLE`, and the caller falls back to the array version above it.
"""

from __future__ import annotations

from fractions import Fraction
from math import comb, factorial
from typing import Final

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

MAX_ANGLE: Final = 0.05
"""Largest vibration rotation (rad) the kernel's series cover."""


def _quintic_pieces() -> FloatArray:
    """Polynomial coefficients (ascending) of the 6 pieces of the cardinal quintic B-spline.

    ``basis[r]`` is the weight of coefficient ``m - 5 + r`` at ``u`` in knot
    interval ``m``: the piece ``5 - r`` of the B-spline on knots 0..6. Exact
    (rational arithmetic) from the truncated-power form
    ``B(x) = (1/5!) sum_i (-1)^i C(6, i) (x - i)_+^5``.
    """
    k = 5
    pieces = []
    for s in range(k + 1):
        coefs = [Fraction(0)] * (k + 1)
        for i in range(s + 1):
            sign = (-1) ** i * comb(k + 1, i)
            for p in range(k + 1):
                coefs[p] += sign * comb(k, p) * Fraction(s - i) ** (k - p)
        pieces.append([float(c / factorial(k)) for c in coefs])
    return np.ascontiguousarray(np.array(pieces[::-1]))


BASIS: Final = _quintic_pieces()
"""(6, 6): weight polynomials of the six active coefficients, ascending powers of ``u``."""


@numba.njit(cache=True, fastmath=False)
def _poly(c: FloatArray, r: int, u: float, deriv: int) -> float:
    out = 0.0
    for p in range(5, deriv - 1, -1):
        coef = c[r, p]
        for d in range(deriv):
            coef *= p - d
        out = out * u + coef
    return out


@numba.njit(cache=True)
def _cross(a: FloatArray, b: FloatArray, out: FloatArray) -> None:
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@numba.njit(cache=True)
def increments_kernel(
    t_start: float,
    h: float,
    n: int,
    pieces: int,
    gl_x: FloatArray,
    gl_w: FloatArray,
    slow_t0: float,
    slow_step: float,
    slow: FloatArray,
    knot_dt: float,
    knot_start: int,
    coef_j0: int,
    coef: FloatArray,
    basis: FloatArray,
    extra: FloatArray,
    out: FloatArray,
) -> None:
    """Fill ``out`` (n, 9) with ``dtheta``, ``dv`` and ``dphi`` of each sample.

    ``slow`` (G, 15): the vehicle terms ``w, w_dot, w_iv, f_v, cor_v`` on the
    grid ``slow_t0 + slow_step * i``; ``coef`` (C, 6): spline coefficients
    ``dp, dphi`` from global index ``coef_j0`` (empty: no spline), with knot
    ``knot_start`` at ``t_start`` and ``pieces`` knot intervals per sample, so
    the position of a node within its knot interval is exact (from time
    itself it would carry the rounding of ``t / dt``, 1e-10 of an interval an
    hour into a run); ``extra``
    (n * pieces * nodes, 15): other vibration at the nodes (``dp, dp_dot,
    dp_ddot, dphi, dphi_dot``), or empty.
    """
    nodes = gl_x.shape[0]
    hp = h / pieces
    has_spline = coef.shape[0] > 0
    # every node sits at the same place within its knot interval: weights once
    bw = np.empty((nodes, 6, 3))
    for q in range(nodes):
        uq = 0.5 * (gl_x[q] + 1.0)
        for r in range(6):
            bw[q, r, 0] = _poly(basis, r, uq, 0)
            bw[q, r, 1] = _poly(basis, r, uq, 1) / knot_dt
            bw[q, r, 2] = _poly(basis, r, uq, 2) / (knot_dt * knot_dt)
    has_extra = extra.shape[0] > 0
    S = np.empty(15)
    vib = np.zeros(15)
    t1 = np.empty(3)
    t2 = np.empty(3)
    t3 = np.empty(3)
    rel_v = np.empty(3)
    rel_a = np.empty(3)
    fv = np.empty(3)
    wvb = np.empty(3)
    C = np.empty((3, 3))
    G = slow.shape[0]
    acc = np.empty(9)
    for k in range(n):
        for c in range(9):
            acc[c] = 0.0
        node = 0
        for p in range(pieces):
            for q in range(nodes):
                t = t_start + k * h + p * hp + 0.5 * (gl_x[q] + 1.0) * hp
                wt = 0.5 * hp * gl_w[q]
                # vehicle terms: cubic Lagrange on points j-1 .. j+2
                pos = (t - slow_t0) / slow_step
                j = int(np.floor(pos))
                if j < 1:
                    j = 1
                if j > G - 3:
                    j = G - 3
                u = pos - j
                l0 = -u * (u - 1.0) * (u - 2.0) / 6.0
                l1 = (u + 1.0) * (u - 1.0) * (u - 2.0) / 2.0
                l2 = -(u + 1.0) * u * (u - 2.0) / 2.0
                l3 = (u + 1.0) * u * (u - 1.0) / 6.0
                for c in range(15):
                    S[c] = (
                        l0 * slow[j - 1, c]
                        + l1 * slow[j, c]
                        + l2 * slow[j + 1, c]
                        + l3 * slow[j + 2, c]
                    )
                for c in range(15):
                    vib[c] = 0.0
                if has_spline:
                    m = knot_start + k * pieces + p
                    for r in range(6):
                        i = m - 5 + r - coef_j0
                        b0 = bw[q, r, 0]
                        b1 = bw[q, r, 1]
                        b2 = bw[q, r, 2]
                        for a in range(3):
                            cp = coef[i, a]
                            cr = coef[i, 3 + a]
                            vib[a] += b0 * cp
                            vib[3 + a] += b1 * cp
                            vib[6 + a] += b2 * cp
                            vib[9 + a] += b0 * cr
                            vib[12 + a] += b1 * cr
                if has_extra:
                    for c in range(15):
                        vib[c] += extra[k * pieces * nodes + node, c]
                node += 1
                w = S[0:3]
                w_dot = S[3:6]
                w_iv = S[6:9]
                dp = vib[0:3]
                dpd = vib[3:6]
                dpdd = vib[6:9]
                phi = vib[9:12]
                phid = vib[12:15]
                # relative velocity and acceleration of the block (truth._measured)
                _cross(w, dp, t1)
                for a in range(3):
                    rel_v[a] = t1[a] + dpd[a]
                _cross(w_dot, dp, t2)
                _cross(w, t1, t3)
                for a in range(3):
                    rel_a[a] = t2[a] + t3[a]
                _cross(w, dpd, t2)
                for a in range(3):
                    rel_a[a] += 2.0 * t2[a] + dpdd[a]
                _cross(S[12:15], rel_v, t3)
                for a in range(3):
                    fv[a] = S[9 + a] + rel_a[a] + t3[a]
                # C_vb = exp([phi x]) and the body rate of eq. (9), by their series
                th2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
                sa = 1.0 - th2 / 6.0 * (1.0 - th2 / 20.0 * (1.0 - th2 / 42.0))
                sb = 0.5 - th2 / 24.0 * (1.0 - th2 / 30.0 * (1.0 - th2 / 56.0))
                sc = 1.0 / 6.0 - th2 / 120.0 * (1.0 - th2 / 42.0 * (1.0 - th2 / 72.0))
                for r in range(3):
                    for c in range(3):
                        C[r, c] = sb * phi[r] * phi[c]
                    C[r, r] += 1.0 - sb * th2
                C[0, 1] -= sa * phi[2]
                C[1, 0] += sa * phi[2]
                C[0, 2] += sa * phi[1]
                C[2, 0] -= sa * phi[1]
                C[1, 2] -= sa * phi[0]
                C[2, 1] += sa * phi[0]
                _cross(phi, phid, t1)
                pd = phi[0] * phid[0] + phi[1] * phid[1] + phi[2] * phid[2]
                for a in range(3):
                    wvb[a] = phid[a] * (1.0 - sc * th2) - sb * t1[a] + sc * pd * phi[a]
                for a in range(3):
                    wb = wvb[a] + C[0, a] * w_iv[0] + C[1, a] * w_iv[1] + C[2, a] * w_iv[2]
                    fb = C[0, a] * fv[0] + C[1, a] * fv[1] + C[2, a] * fv[2]
                    acc[a] += wt * wb
                    acc[3 + a] += wt * fb
                    acc[6 + a] += wt * fb * wb
        for c in range(9):
            out[k, c] = acc[c]


@numba.njit(cache=True)
def spline_kernel(
    t: FloatArray,
    knot_dt: float,
    coef_j0: int,
    coef: FloatArray,
    basis: FloatArray,
    out: FloatArray,
) -> None:
    """Values, first and second derivatives of the quintic spline at times ``t``.

    ``out`` (n, 3, C): value, rate, second derivative of each of the C columns
    of ``coef`` (coefficients from global index ``coef_j0``, knot spacing
    ``knot_dt``). The same arithmetic as ``increments_kernel``'s, at any times.
    """
    n = t.shape[0]
    ncol = coef.shape[1]
    inv = 1.0 / knot_dt
    for i in range(n):
        x = t[i] * inv
        m = int(np.floor(x))
        u = x - m
        for c in range(ncol):
            out[i, 0, c] = 0.0
            out[i, 1, c] = 0.0
            out[i, 2, c] = 0.0
        for r in range(6):
            row = m - 5 + r - coef_j0
            b0 = _poly(basis, r, u, 0)
            b1 = _poly(basis, r, u, 1) * inv
            b2 = _poly(basis, r, u, 2) * inv * inv
            for c in range(ncol):
                v = coef[row, c]
                out[i, 0, c] += b0 * v
                out[i, 1, c] += b1 * v
                out[i, 2, c] += b2 * v
