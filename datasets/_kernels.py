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

The loops are written for the compiler's vectoriser: one scratch array whose
rows lie a constant apart (so it can see that stores never overlap loads),
helpers inlined, and unsigned indices where an index is not negative (numba
wraps negative indices, and that test in a loop stops vectorisation). The node
arithmetic may fuse multiplies and adds (``fastmath={"contract"}``, nothing
else): that changes the rounding, not the values; the fusing is fixed when
compiling, alike in a loop's vector and scalar paths, so a node gets the same
operations in any chunk (the chunking tests hold this, bit for bit).

The module also holds the compiled steps of the random vibration's noise
shaping (:func:`shape_kernel`, :func:`standard_normal_by_axis`).
"""

from __future__ import annotations

from fractions import Fraction
from math import comb, factorial
from typing import Final

import numba
import numpy as np
from numpy.typing import NDArray

from flexobs.models.strapdown import cross_components as _cross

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


ROW: Final = 1024
"""Nodes per block of :func:`increments_kernel` (its scratch, 21 rows of them, stays in cache)."""


@numba.njit(cache=True)
def basis_weights(basis: FloatArray, gl_x: FloatArray, knot_dt: float) -> FloatArray:
    """Spline weights at the nodes of a knot interval: (nodes, 6, 3), value, rate, second."""
    nodes = gl_x.shape[0]
    bw = np.empty((nodes, 6, 3))
    for q in range(nodes):
        uq = 0.5 * (gl_x[q] + 1.0)
        for r in range(6):
            bw[q, r, 0] = _poly(basis, r, uq, 0)
            bw[q, r, 1] = _poly(basis, r, uq, 1) / knot_dt
            bw[q, r, 2] = _poly(basis, r, uq, 2) / (knot_dt * knot_dt)
    return bw


@numba.njit(cache=True, inline="always", fastmath={"contract"})
def _taps(
    c0: float,
    c1: float,
    c2: float,
    c3: float,
    c4: float,
    c5: float,
    x0: float,
    x1: float,
    x2: float,
    x3: float,
    x4: float,
    x5: float,
) -> float:
    return 0.0 + c0 * x0 + c1 * x1 + c2 * x2 + c3 * x3 + c4 * x4 + c5 * x5


@numba.njit(cache=True, inline="always", fastmath={"contract"})
def _node(
    w0: float,
    w1: float,
    w2: float,
    wd0: float,
    wd1: float,
    wd2: float,
    wi0: float,
    wi1: float,
    wi2: float,
    fs0: float,
    fs1: float,
    fs2: float,
    co0: float,
    co1: float,
    co2: float,
    dp0: float,
    dp1: float,
    dp2: float,
    dv0: float,
    dv1: float,
    dv2: float,
    da0: float,
    da1: float,
    da2: float,
    p0: float,
    p1: float,
    p2: float,
    pd0: float,
    pd1: float,
    pd2: float,
) -> tuple[float, float, float, float, float, float]:
    """Body rate and specific force at one node (``TruthTrajectory._measured``)."""
    # relative velocity and acceleration of the block
    t10, t11, t12 = _cross(w0, w1, w2, dp0, dp1, dp2)
    rv0, rv1, rv2 = t10 + dv0, t11 + dv1, t12 + dv2
    t20, t21, t22 = _cross(wd0, wd1, wd2, dp0, dp1, dp2)
    t30, t31, t32 = _cross(w0, w1, w2, t10, t11, t12)
    ra0, ra1, ra2 = t20 + t30, t21 + t31, t22 + t32
    t20, t21, t22 = _cross(w0, w1, w2, dv0, dv1, dv2)
    ra0 = ra0 + (2.0 * t20 + da0)
    ra1 = ra1 + (2.0 * t21 + da1)
    ra2 = ra2 + (2.0 * t22 + da2)
    t30, t31, t32 = _cross(co0, co1, co2, rv0, rv1, rv2)
    fv0 = fs0 + ra0 + t30
    fv1 = fs1 + ra1 + t31
    fv2 = fs2 + ra2 + t32
    # C_vb = exp([phi x]) and the body rate of eq. (9), by their series; products
    # with the reciprocals, as a vector division costs as much as the rest of a
    # node (their rounding is far below the truncation, 1e-15 at MAX_ANGLE)
    th2 = p0 * p0 + p1 * p1 + p2 * p2
    sa = 1.0 - th2 * (1.0 / 6.0) * (1.0 - th2 * (1.0 / 20.0) * (1.0 - th2 * (1.0 / 42.0)))
    sb = 0.5 - th2 * (1.0 / 24.0) * (1.0 - th2 * (1.0 / 30.0) * (1.0 - th2 * (1.0 / 56.0)))
    sc = 1.0 / 6.0 - th2 * (1.0 / 120.0) * (1.0 - th2 * (1.0 / 42.0) * (1.0 - th2 * (1.0 / 72.0)))
    dg = 1.0 - sb * th2
    C00 = sb * p0 * p0 + dg
    C11 = sb * p1 * p1 + dg
    C22 = sb * p2 * p2 + dg
    C01 = sb * p0 * p1 - sa * p2
    C10 = sb * p1 * p0 + sa * p2
    C02 = sb * p0 * p2 + sa * p1
    C20 = sb * p2 * p0 - sa * p1
    C12 = sb * p1 * p2 - sa * p0
    C21 = sb * p2 * p1 + sa * p0
    t10, t11, t12 = _cross(p0, p1, p2, pd0, pd1, pd2)
    pd = p0 * pd0 + p1 * pd1 + p2 * pd2
    e = 1.0 - sc * th2
    f = sc * pd
    return (
        (pd0 * e - sb * t10 + f * p0) + C00 * wi0 + C10 * wi1 + C20 * wi2,
        (pd1 * e - sb * t11 + f * p1) + C01 * wi0 + C11 * wi1 + C21 * wi2,
        (pd2 * e - sb * t12 + f * p2) + C02 * wi0 + C12 * wi1 + C22 * wi2,
        C00 * fv0 + C10 * fv1 + C20 * fv2,
        C01 * fv0 + C11 * fv1 + C21 * fv2,
        C02 * fv0 + C12 * fv1 + C22 * fv2,
    )


@numba.njit(cache=True, fastmath={"contract"})
def increments_kernel(
    n: int,
    pieces: int,
    wt: FloatArray,
    lag: FloatArray,
    slow_offset: int,
    slow: FloatArray,
    coef_row: int,
    coef: FloatArray,
    bw: FloatArray,
    extra: FloatArray,
    out: FloatArray,
) -> None:
    """Fill ``out`` (7, n, 3) with the integrals of each sample.

    Rows: ``dtheta``, ``dv``, ``dphi`` (``f_i w_i``), ``w_i^2``, ``w_x w_y, w_x w_z,
    w_y w_z``, ``f_i^2`` and ``f_x f_y, f_x f_z, f_y f_z``.

    Nodes are placed by index, not by time: sample ``k`` holds the pieces
    (knot intervals) ``k pieces .. k pieces + pieces - 1`` of the call, and
    node ``q`` sits at the same place in each, so a node is computed the same
    way whatever the chunk it falls in. ``wt`` (nodes,): quadrature weights of
    a piece; ``nodes * pieces`` must not exceed :data:`ROW`.

    ``slow`` (G, 15): the vehicle terms ``w, w_dot, w_iv, f_v, cor_v`` on a
    grid of ``K`` pieces, the first piece of the call ``slow_offset`` pieces
    after its first point; ``lag`` (nodes, 4, K): cubic Lagrange weights of
    the points ``j-1 .. j+2`` for a node ``s`` pieces after point ``j``.
    ``coef`` (6, C): spline coefficients, rows ``dp`` then ``dphi`` (no
    columns: no spline), column ``coef_row`` the first tap of the first piece;
    ``bw`` from :func:`basis_weights`. ``extra`` (15, nodes, n pieces): other
    vibration at the nodes (``dp, dp_dot, dp_ddot, dphi, dphi_dot``), or
    empty.

    Per block of samples: the vibration at all nodes, then, for each grid
    interval and node position, the vehicle terms and the node arithmetic of
    ``TruthTrajectory._measured`` as one vectorised loop (grid values and
    weights are the same along it), then each sample's sums, nodes in time
    order.
    """
    nodes = wt.shape[0]
    K = lag.shape[2]
    has_spline = coef.shape[1] > 0
    block = ROW // (nodes * pieces)
    # scratch rows: body rate and specific force (0-5) and vibration (6-20) of a
    # block's nodes, position-major; rows a constant apart, so the compiler sees
    # that the stores never overlap the loads
    X = np.zeros(21 * ROW)
    for k0 in range(0, n, block):
        bs = min(block, n - k0)
        bi = bs * pieces
        b0 = k0 * pieces
        if has_spline:
            # value and two derivatives of dp, value and rate of dphi
            row = coef_row + b0
            for a in range(6):
                first = 6 + a if a < 3 else 12 + a
                for q in range(nodes):
                    c0, c1, c2 = bw[q, 0, 0], bw[q, 1, 0], bw[q, 2, 0]
                    c3, c4, c5 = bw[q, 3, 0], bw[q, 4, 0], bw[q, 5, 0]
                    d0, d1, d2 = bw[q, 0, 1], bw[q, 1, 1], bw[q, 2, 1]
                    d3, d4, d5 = bw[q, 3, 1], bw[q, 4, 1], bw[q, 5, 1]
                    e0, e1, e2 = bw[q, 0, 2], bw[q, 1, 2], bw[q, 2, 2]
                    e3, e4, e5 = bw[q, 3, 2], bw[q, 4, 2], bw[q, 5, 2]
                    base = first * ROW + q * bi
                    if a < 3:
                        for m in range(bi):
                            x0, x1, x2 = (
                                coef[a, np.uint64(row + m)],
                                coef[a, np.uint64(row + m + 1)],
                                coef[a, np.uint64(row + m + 2)],
                            )
                            x3, x4 = (
                                coef[a, np.uint64(row + m + 3)],
                                coef[a, np.uint64(row + m + 4)],
                            )
                            x5 = coef[a, np.uint64(row + m + 5)]
                            X[np.uint64(base + m)] = _taps(
                                c0, c1, c2, c3, c4, c5, x0, x1, x2, x3, x4, x5
                            )
                            X[np.uint64(base + 3 * ROW + m)] = _taps(
                                d0, d1, d2, d3, d4, d5, x0, x1, x2, x3, x4, x5
                            )
                            X[np.uint64(base + 6 * ROW + m)] = _taps(
                                e0, e1, e2, e3, e4, e5, x0, x1, x2, x3, x4, x5
                            )
                    else:
                        for m in range(bi):
                            x0, x1, x2 = (
                                coef[a, np.uint64(row + m)],
                                coef[a, np.uint64(row + m + 1)],
                                coef[a, np.uint64(row + m + 2)],
                            )
                            x3, x4 = (
                                coef[a, np.uint64(row + m + 3)],
                                coef[a, np.uint64(row + m + 4)],
                            )
                            x5 = coef[a, np.uint64(row + m + 5)]
                            X[np.uint64(base + m)] = _taps(
                                c0, c1, c2, c3, c4, c5, x0, x1, x2, x3, x4, x5
                            )
                            X[np.uint64(base + 3 * ROW + m)] = _taps(
                                d0, d1, d2, d3, d4, d5, x0, x1, x2, x3, x4, x5
                            )
        if extra.shape[2] > 0:
            for c in range(15):
                for q in range(nodes):
                    base = (6 + c) * ROW + q * bi
                    if has_spline:
                        for m in range(bi):
                            X[np.uint64(base + m)] += extra[c, q, np.uint64(b0 + m)]
                    else:
                        for m in range(bi):
                            X[np.uint64(base + m)] = 0.0 + extra[c, q, np.uint64(b0 + m)]
        i = 0
        while i < bi:
            r = slow_offset + b0 + i
            j = r // K
            s = r - j * K
            cnt = min(K - s, bi - i)
            # the interval's four grid points as scalars: loads inside the loop could
            # alias its stores, which would keep it scalar
            g0a, g0b, g0c, g0d = slow[j - 1, 0], slow[j, 0], slow[j + 1, 0], slow[j + 2, 0]
            g1a, g1b, g1c, g1d = slow[j - 1, 1], slow[j, 1], slow[j + 1, 1], slow[j + 2, 1]
            g2a, g2b, g2c, g2d = slow[j - 1, 2], slow[j, 2], slow[j + 1, 2], slow[j + 2, 2]
            g3a, g3b, g3c, g3d = slow[j - 1, 3], slow[j, 3], slow[j + 1, 3], slow[j + 2, 3]
            g4a, g4b, g4c, g4d = slow[j - 1, 4], slow[j, 4], slow[j + 1, 4], slow[j + 2, 4]
            g5a, g5b, g5c, g5d = slow[j - 1, 5], slow[j, 5], slow[j + 1, 5], slow[j + 2, 5]
            g6a, g6b, g6c, g6d = slow[j - 1, 6], slow[j, 6], slow[j + 1, 6], slow[j + 2, 6]
            g7a, g7b, g7c, g7d = slow[j - 1, 7], slow[j, 7], slow[j + 1, 7], slow[j + 2, 7]
            g8a, g8b, g8c, g8d = slow[j - 1, 8], slow[j, 8], slow[j + 1, 8], slow[j + 2, 8]
            g9a, g9b, g9c, g9d = slow[j - 1, 9], slow[j, 9], slow[j + 1, 9], slow[j + 2, 9]
            g10a, g10b, g10c, g10d = slow[j - 1, 10], slow[j, 10], slow[j + 1, 10], slow[j + 2, 10]
            g11a, g11b, g11c, g11d = slow[j - 1, 11], slow[j, 11], slow[j + 1, 11], slow[j + 2, 11]
            g12a, g12b, g12c, g12d = slow[j - 1, 12], slow[j, 12], slow[j + 1, 12], slow[j + 2, 12]
            g13a, g13b, g13c, g13d = slow[j - 1, 13], slow[j, 13], slow[j + 1, 13], slow[j + 2, 13]
            g14a, g14b, g14c, g14d = slow[j - 1, 14], slow[j, 14], slow[j + 1, 14], slow[j + 2, 14]
            for q in range(nodes):
                base = q * bi + i
                for m in range(cnt):
                    l0, l1 = lag[q, 0, np.uint64(s + m)], lag[q, 1, np.uint64(s + m)]
                    l2, l3 = lag[q, 2, np.uint64(s + m)], lag[q, 3, np.uint64(s + m)]
                    # vehicle terms: cubic Lagrange on the grid points j-1 .. j+2
                    S0 = l0 * g0a + l1 * g0b + l2 * g0c + l3 * g0d
                    S1 = l0 * g1a + l1 * g1b + l2 * g1c + l3 * g1d
                    S2 = l0 * g2a + l1 * g2b + l2 * g2c + l3 * g2d
                    S3 = l0 * g3a + l1 * g3b + l2 * g3c + l3 * g3d
                    S4 = l0 * g4a + l1 * g4b + l2 * g4c + l3 * g4d
                    S5 = l0 * g5a + l1 * g5b + l2 * g5c + l3 * g5d
                    S6 = l0 * g6a + l1 * g6b + l2 * g6c + l3 * g6d
                    S7 = l0 * g7a + l1 * g7b + l2 * g7c + l3 * g7d
                    S8 = l0 * g8a + l1 * g8b + l2 * g8c + l3 * g8d
                    S9 = l0 * g9a + l1 * g9b + l2 * g9c + l3 * g9d
                    S10 = l0 * g10a + l1 * g10b + l2 * g10c + l3 * g10d
                    S11 = l0 * g11a + l1 * g11b + l2 * g11c + l3 * g11d
                    S12 = l0 * g12a + l1 * g12b + l2 * g12c + l3 * g12d
                    S13 = l0 * g13a + l1 * g13b + l2 * g13c + l3 * g13d
                    S14 = l0 * g14a + l1 * g14b + l2 * g14c + l3 * g14d
                    dp0, dp1, dp2 = (
                        X[np.uint64(6 * ROW + base + m)],
                        X[np.uint64(7 * ROW + base + m)],
                        X[np.uint64(8 * ROW + base + m)],
                    )
                    dv0, dv1, dv2 = (
                        X[np.uint64(9 * ROW + base + m)],
                        X[np.uint64(10 * ROW + base + m)],
                        X[np.uint64(11 * ROW + base + m)],
                    )
                    da0, da1, da2 = (
                        X[np.uint64(12 * ROW + base + m)],
                        X[np.uint64(13 * ROW + base + m)],
                        X[np.uint64(14 * ROW + base + m)],
                    )
                    p0, p1, p2 = (
                        X[np.uint64(15 * ROW + base + m)],
                        X[np.uint64(16 * ROW + base + m)],
                        X[np.uint64(17 * ROW + base + m)],
                    )
                    pd0, pd1, pd2 = (
                        X[np.uint64(18 * ROW + base + m)],
                        X[np.uint64(19 * ROW + base + m)],
                        X[np.uint64(20 * ROW + base + m)],
                    )
                    wb0, wb1, wb2, fb0, fb1, fb2 = _node(
                        S0,
                        S1,
                        S2,
                        S3,
                        S4,
                        S5,
                        S6,
                        S7,
                        S8,
                        S9,
                        S10,
                        S11,
                        S12,
                        S13,
                        S14,
                        dp0,
                        dp1,
                        dp2,
                        dv0,
                        dv1,
                        dv2,
                        da0,
                        da1,
                        da2,
                        p0,
                        p1,
                        p2,
                        pd0,
                        pd1,
                        pd2,
                    )
                    X[np.uint64(base + m)] = wb0
                    X[np.uint64(ROW + base + m)] = wb1
                    X[np.uint64(2 * ROW + base + m)] = wb2
                    X[np.uint64(3 * ROW + base + m)] = fb0
                    X[np.uint64(4 * ROW + base + m)] = fb1
                    X[np.uint64(5 * ROW + base + m)] = fb2
            i += cnt
        # weighted sums per sample, nodes in time order
        for k in range(bs):
            s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = s8 = 0.0
            u0 = u1 = u2 = u3 = u4 = u5 = u6 = u7 = u8 = u9 = u10 = u11 = 0.0
            for p in range(pieces):
                for q in range(nodes):
                    g = wt[q]
                    m = q * bi + k * pieces + p
                    wb0, wb1, wb2 = (
                        X[np.uint64(m)],
                        X[np.uint64(ROW + m)],
                        X[np.uint64(2 * ROW + m)],
                    )
                    fb0, fb1, fb2 = (
                        X[np.uint64(3 * ROW + m)],
                        X[np.uint64(4 * ROW + m)],
                        X[np.uint64(5 * ROW + m)],
                    )
                    s0 += g * wb0
                    s1 += g * wb1
                    s2 += g * wb2
                    s3 += g * fb0
                    s4 += g * fb1
                    s5 += g * fb2
                    s6 += g * fb0 * wb0
                    s7 += g * fb1 * wb1
                    s8 += g * fb2 * wb2
                    u0 += g * wb0 * wb0
                    u1 += g * wb1 * wb1
                    u2 += g * wb2 * wb2
                    u3 += g * wb0 * wb1
                    u4 += g * wb0 * wb2
                    u5 += g * wb1 * wb2
                    u6 += g * fb0 * fb0
                    u7 += g * fb1 * fb1
                    u8 += g * fb2 * fb2
                    u9 += g * fb0 * fb1
                    u10 += g * fb0 * fb2
                    u11 += g * fb1 * fb2
            o = k0 + k
            out[0, o, 0], out[0, o, 1], out[0, o, 2] = s0, s1, s2
            out[1, o, 0], out[1, o, 1], out[1, o, 2] = s3, s4, s5
            out[2, o, 0], out[2, o, 1], out[2, o, 2] = s6, s7, s8
            out[3, o, 0], out[3, o, 1], out[3, o, 2] = u0, u1, u2
            out[4, o, 0], out[4, o, 1], out[4, o, 2] = u3, u4, u5
            out[5, o, 0], out[5, o, 1], out[5, o, 2] = u6, u7, u8
            out[6, o, 0], out[6, o, 1], out[6, o, 2] = u9, u10, u11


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

    ``out`` (n, 3, R): value, rate, second derivative of each of the R rows
    of ``coef`` (coefficients from global index ``coef_j0``, knot spacing
    ``knot_dt``). The same arithmetic as ``increments_kernel``'s, at any times.
    """
    n = t.shape[0]
    ncol = coef.shape[0]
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
                v = coef[c, row]
                out[i, 0, c] += b0 * v
                out[i, 1, c] += b1 * v
                out[i, 2, c] += b2 * v


@numba.njit(cache=True)
def shape_kernel(H_re: FloatArray, H_im: FloatArray, X: FloatArray, Y: FloatArray) -> None:
    """``Y[6b + i] = sum_j H[i, j] X[3b + j]`` per frequency, for each block ``b``.

    ``H_re``, ``H_im`` (6, 3, F): the filter's planes; ``X`` (3 B, 2F) and ``Y``
    (6 B, 2F): complex spectra viewed as interleaved floats. The products and
    sums are those of ``einsum("fij,fj->fi")`` on the complex arrays,
    operation for operation; unsigned indices let the compiler vectorise.
    """
    F = H_re.shape[2]
    for b in range(X.shape[0] // 3):
        for i in range(6):
            for f in range(F):
                u, v, w = np.uint64(f), np.uint64(2 * f), np.uint64(2 * f + 1)
                re = 0.0
                im = 0.0
                for j in range(3):
                    hr, hi = H_re[i, j, u], H_im[i, j, u]
                    xr, xi = X[3 * b + j, v], X[3 * b + j, w]
                    re = re + (hr * xr - hi * xi)
                    im = im + (hr * xi + hi * xr)
                Y[6 * b + i, v] = re
                Y[6 * b + i, w] = im


@numba.njit(cache=True)
def standard_normal_by_axis(rng: np.random.Generator, out: FloatArray) -> None:
    """Fill ``out`` (3, m) with ``rng.standard_normal((m, 3)).T``: the same draws, in order."""
    for i in range(out.shape[1]):
        for c in range(out.shape[0]):
            out[c, i] = rng.standard_normal()
