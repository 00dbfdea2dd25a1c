r"""Strapdown navigation from IMU increments, at two rates.

The kHz stage (:func:`navigation_increments`, array code) folds the samples
of each navigation interval into the body rotation vector and the body
velocity increment of that interval. The samples are grouped into
sub-intervals of the ``N`` samples a coning algorithm of
:data:`~flexobs.models.attitude.CONING_ALGORITHMS` works on, and each
sub-interval gets its coning and sculling terms with the algorithm's
coefficients ``k_ij`` (Savage, *Strapdown Analytics*, 2nd ed., sec. 7.1.1.1
and 7.2.2.2). With :math:`\theta = \sum_l\Delta\theta_l` and
:math:`v = \sum_l\Delta v_l` over the sub-interval,

.. math::
    \phi &= \theta + \sum k_{ij}\,\Delta\theta_i\times\Delta\theta_j \\
    u &= v + \tfrac12\,\theta\times v + \tfrac16\,\theta\times(\theta\times v)
      + \sum k_{ij}\bigl(\Delta\theta_i\times\Delta v_j + \Delta v_i\times\Delta\theta_j\bigr),

the :math:`\tfrac16` term only for ``N > 1`` (see below).

The sculling term is the coning term polarised. To second order the coning
integral is the quadratic form
:math:`Q(\omega) = \tfrac12\int\alpha\times\omega\,dt`, and the sculling
integral :math:`\tfrac12\int(\alpha\times f + v\times\omega)\,dt` (Savage
sec. 7.2.2.2; here ``alpha`` and ``v`` are the running angle and velocity
from the start of the sub-interval) is :math:`Q(\omega + f) - Q(\omega) - Q(f)`;
polarising the algorithm's :math:`\sum k_{ij}\Delta\theta_i\times\Delta\theta_j`
the same way gives the pairs above, each with weight ``k_ij`` (not
``k_ij / 2``): Ignagni's (1998) duality, Savage's coning/sculling
equivalence. A single-frequency rate pair has the same antisymmetric
structure as classical coning, so under classical sculling the velocity error
is the sculling rate times the coning residual
:func:`~flexobs.models.attitude.coning_residual` of the same algorithm.

The rotation terms are the series of :math:`\int\exp([\omega t\times])f\,dt`
for constant rates (Savage's :math:`(1-\cos\theta)/\theta^2` and
:math:`(1-\sin\theta/\theta)/\theta^2`, to leading order). Stopping at the
half leaves :math:`\tfrac16\,\omega\times(\omega\times f)\,(Nh)^2` per unit
time (``h`` the sample interval), ``N^2`` times the single sample's. In the
10 s vibration round trip of ``tests/test_strapdown_algorithms.py`` (4 kHz)
the four-sample velocity error is 1.8e-7 m/s without the term and 3.0e-9 m/s
with it, against the default's 4.0e-8 m/s. Single-sample algorithms
(``N = 1``, among them the default) leave the third-order term out, as the
default always has, so that it stays unchanged bit for bit. The default
``"one-plus-previous"`` pairs each sample ``i`` with the one before:
:math:`\phi_i = \Delta\theta_i + \tfrac{1}{12}\Delta\theta_{i-1}\times\Delta\theta_i`.

The sub-intervals are then composed exactly over the interval: the body turns
by ``q_s = q_{s-1} exp(phi_s)`` and ``Delta v_b = sum_s C(q_{s-1}) u_s``. So
the interval adds no truncation of its own (a second-order running sum over a
10 ms interval leaves micrometres per second under angular vibration).

The navigation-rate stage (:class:`Mechanization`) advances attitude,
velocity and position on an :class:`~flexobs.models.earth.EarthModel`:

.. math::
    C_{nb}^+ &= \exp(-[\zeta\times])\,C_{nb}\,\exp([\phi\times]),
      \quad \zeta = \omega_{in,n}\,T \\
    v_n^+ &= v_n + (I - \tfrac12[\zeta\times])\,C_{nb}\,\Delta v_b
      + (g_n - (2\omega_{ie,n} + \omega_{en,n})\times v_n)\,T

with the Earth terms at the middle of the interval (extrapolated from the
previous one) and the position advanced with the mean velocity.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Final, NamedTuple

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from flexobs.models.attitude import get_algorithm
from flexobs.models.earth import EarthModel
from flexobs.models.rotations import (
    HALF_ANGLE_SERIES,
    SERIES_ANGLE,
    cross,
    quat_multiply,
    quat_to_dcm,
    rotvec_to_quat,
)

FloatArray = NDArray[np.float64]


class NavigationIncrements(NamedTuple):
    """Per navigation interval, in the body axes at its start; shapes (m, 3)."""

    phi: FloatArray
    """Rotation vector of the body over the interval, rad."""
    dv_b: FloatArray
    """Integral of the specific force, m/s."""
    dp_b: FloatArray
    """Integral over the interval of the running ``dv_b``, m (trapezoid per sample)."""


_HALF_ANGLE_SERIES: Final = np.array(HALF_ANGLE_SERIES)


@functools.cache
def _terms(algorithm: str) -> tuple[NDArray[np.int64], NDArray[np.int64], FloatArray]:
    """An algorithm's terms as the compiled loop takes them: ``i``, ``j`` and ``1 / k_ij``."""
    terms = get_algorithm(algorithm).terms
    return (
        np.array([i for i, _, _ in terms], dtype=np.int64),
        np.array([j for _, j, _ in terms], dtype=np.int64),
        # dividing by 1/k (exactly 12 for 1/12) rounds the default as x / 12 always has
        np.array([1.0 / k for _, _, k in terms], dtype=np.float64),
    )


def _rotated(theta: FloatArray, v: FloatArray) -> FloatArray:
    """``v + (1/2) theta x v + (1/6) theta x (theta x v)``, shapes (..., 3)."""
    return v + 0.5 * cross(theta, v) + cross(theta, cross(theta, v)) / 6.0


def navigation_increments(
    dtheta: ArrayLike,
    dv: ArrayLike,
    samples: int,
    previous: tuple[ArrayLike, ArrayLike] | None = None,
    *,
    algorithm: str = "one-plus-previous",
) -> NavigationIncrements:
    """Coning- and sculling-compensated increments of navigation intervals.

    Parameters
    ----------
    dtheta, dv : array_like, shape (n, 3)
        IMU increments (rad, m/s); ``n`` a multiple of ``samples``.
    samples : int
        IMU samples per navigation interval; a multiple of the algorithm's
        ``N`` samples per sub-interval.
    previous : (dtheta, dv), optional
        The increments before ``dtheta[0]``, for the previous-sample
        corrections of ``"one-plus-previous"`` (unused by the others); zero
        when omitted.
    algorithm : str
        Name of the coning algorithm in
        :data:`~flexobs.models.attitude.CONING_ALGORITHMS`; its coefficients
        serve for the sculling terms too (see the module docstring).

    Returns
    -------
    NavigationIncrements
        ``dp_b`` is in units of m/s times one sample interval: multiply by the
        sample interval ``h`` to get metres. It is a trapezoid per sample on
        the running velocity. At the end of each sub-interval that velocity
        is the compensated one, so ``dp_b`` and ``dv_b`` agree. At the inner
        sample ends of an ``N``-sample sub-interval it is rotation-compensated
        through third order but lacks the sculling of the partial
        sub-interval. Under classical sculling of rate ``s`` at ``nu`` that
        term averages ``s (tau - sin(nu tau) / nu) ~ s nu^2 tau^3 / 6`` at
        the partial length ``tau``. So the position drifts at
        ``(s / N) sum_{l<N} (l h - sin(nu l h) / nu)``: ``1.5 s nu^2 h^3`` for
        four samples, 7e-8 m/s for 1e-3 m/s^2 at 100 Hz and 2 kHz. That is
        small beside what the velocity residual ``s R`` of the two-sample
        class does to position within seconds.

    Raises
    ------
    ValueError
        For an unknown algorithm, ``samples`` not a multiple of its ``N``, or
        ``n`` not a multiple of ``samples``.
    """
    alg = get_algorithm(algorithm)
    per_sub = alg.samples
    d = np.asarray(dtheta, dtype=float)
    u = np.asarray(dv, dtype=float)
    check_increments(d, u, samples)
    if samples % per_sub:
        raise ValueError(
            f"samples={samples} per navigation interval is not a multiple of the "
            f"{per_sub} samples per update of the {alg.name!r} algorithm"
        )
    prev_d = np.zeros(3) if previous is None else np.asarray(previous[0], dtype=float)
    prev_u = np.zeros(3) if previous is None else np.asarray(previous[1], dtype=float)
    d_blk = d.reshape(-1, per_sub, 3)
    u_blk = u.reshape(-1, per_sub, 3)
    q_s, u_s = _subintervals(
        np.ascontiguousarray(d_blk),
        np.ascontiguousarray(u_blk),
        prev_d,
        prev_u,
        *_terms(alg.name),
        SERIES_ANGLE,
        _HALF_ANGLE_SERIES,
    )
    m = d.shape[0] // samples
    subs = samples // per_sub
    q_s = q_s.reshape(m, subs, 4)
    u_s = u_s.reshape(m, subs, 3)
    inner: FloatArray | None = None
    if per_sub > 1:
        running = _rotated(np.cumsum(d_blk[:, :-1], axis=1), np.cumsum(u_blk[:, :-1], axis=1))
        inner = running.sum(axis=1).reshape(m, subs, 3)
    has_inner = inner is not None
    q, dv_b, dp_b = _compose(
        np.ascontiguousarray(q_s),
        np.ascontiguousarray(u_s),
        np.ascontiguousarray(inner) if has_inner else np.zeros((1, 1, 3)),
        float(per_sub),
        has_inner,
    )
    return NavigationIncrements(_rotvecs(q), dv_b, dp_b)


def check_increments(dtheta: FloatArray, dv: FloatArray, samples: int) -> None:
    """Refuse increments the compiled loops would read out of bounds.

    Raises
    ------
    ValueError
        Unless ``dtheta`` and ``dv`` both have shape (n, 3) with ``n`` a multiple of
        ``samples``.
    """
    if dtheta.shape != dv.shape or dtheta.ndim != 2 or dtheta.shape[1] != 3:
        raise ValueError("dtheta and dv must both have shape (n, 3)")
    if dtheta.shape[0] % samples:
        raise ValueError(f"{dtheta.shape[0]} samples are not a multiple of {samples}")


@numba.njit(cache=True, inline="always")
def cross_components(
    a0: float, a1: float, a2: float, b0: float, b1: float, b2: float
) -> tuple[float, float, float]:
    """``a x b`` of two vectors given by their components (compiled, for other kernels),
    in the order of :func:`~flexobs.models.rotations.cross`."""
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@numba.njit(cache=True)
def _subintervals(
    d_blk: FloatArray,
    u_blk: FloatArray,
    prev_d: FloatArray,
    prev_u: FloatArray,
    term_i: NDArray[np.int64],
    term_j: NDArray[np.int64],
    term_scale: FloatArray,
    series_angle: float,
    series: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Each sub-interval's quaternion ``exp(phi_s)`` and sculled ``u_s`` (compiled).

    ``d_blk``, ``u_blk`` (k, N, 3): the samples of each sub-interval; term ``t``
    pairs samples ``term_i[t]`` (-1: the last of the sub-interval before, ``prev``
    for the first) and ``term_j[t]``, divided by ``term_scale[t] = 1 / k_ij``. The
    operations and their order are those of the array form (the sums over the
    sub-interval, :func:`_rotated` or its first-order part for ``N = 1``, the
    terms, then :func:`~flexobs.models.rotations.rotvec_to_quat` with its
    ``series`` below ``series_angle``), one sub-interval at a time.
    """
    k_n, per_sub = d_blk.shape[0], d_blk.shape[1]
    q_out = np.empty((k_n, 4))
    u_out = np.empty((k_n, 3))
    d_i = np.empty(3)
    u_i = np.empty(3)
    for k in range(k_n):
        t0 = t1 = t2 = 0.0
        v0 = v1 = v2 = 0.0
        for l in range(per_sub):
            t0 += d_blk[k, l, 0]
            t1 += d_blk[k, l, 1]
            t2 += d_blk[k, l, 2]
            v0 += u_blk[k, l, 0]
            v1 += u_blk[k, l, 1]
            v2 += u_blk[k, l, 2]
        c0, c1, c2 = cross_components(t0, t1, t2, v0, v1, v2)
        if per_sub == 1:
            s0, s1, s2 = v0 + 0.5 * c0, v1 + 0.5 * c1, v2 + 0.5 * c2
        else:
            e0, e1, e2 = cross_components(t0, t1, t2, c0, c1, c2)
            s0 = v0 + 0.5 * c0 + e0 / 6.0
            s1 = v1 + 0.5 * c1 + e1 / 6.0
            s2 = v2 + 0.5 * c2 + e2 / 6.0
        p0, p1, p2 = t0, t1, t2
        for t in range(term_i.shape[0]):
            i, j, scale = term_i[t], term_j[t], term_scale[t]
            for a in range(3):
                if i >= 0:
                    d_i[a], u_i[a] = d_blk[k, i, a], u_blk[k, i, a]
                elif k > 0:
                    d_i[a], u_i[a] = d_blk[k - 1, per_sub - 1, a], u_blk[k - 1, per_sub - 1, a]
                else:
                    d_i[a], u_i[a] = prev_d[a], prev_u[a]
            dj0, dj1, dj2 = d_blk[k, j, 0], d_blk[k, j, 1], d_blk[k, j, 2]
            uj0, uj1, uj2 = u_blk[k, j, 0], u_blk[k, j, 1], u_blk[k, j, 2]
            x0, x1, x2 = cross_components(d_i[0], d_i[1], d_i[2], dj0, dj1, dj2)
            p0, p1, p2 = p0 + x0 / scale, p1 + x1 / scale, p2 + x2 / scale
            x0, x1, x2 = cross_components(d_i[0], d_i[1], d_i[2], uj0, uj1, uj2)
            y0, y1, y2 = cross_components(u_i[0], u_i[1], u_i[2], dj0, dj1, dj2)
            s0, s1, s2 = s0 + (x0 + y0) / scale, s1 + (x1 + y1) / scale, s2 + (x2 + y2) / scale
        # rotvec_to_quat: sin(|phi| / 2) / |phi| by its series below series_angle
        angle = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
        if angle < series_angle:
            a2 = angle * angle
            half = series[-1]
            for c in range(series.shape[0] - 2, -1, -1):
                half = half * a2 + series[c]
        else:
            half = math.sin(0.5 * angle) / angle
        q_out[k, 0], q_out[k, 1], q_out[k, 2] = half * p0, half * p1, half * p2
        q_out[k, 3] = math.cos(0.5 * angle)
        u_out[k, 0], u_out[k, 1], u_out[k, 2] = s0, s1, s2
    return q_out, u_out


@numba.njit(cache=True)
def _rotvecs(q: FloatArray) -> FloatArray:
    """:func:`~flexobs.models.rotations.quat_to_rotvec` of each row of ``q`` (m, 4), its
    operations one quaternion at a time (compiled)."""
    m = q.shape[0]
    out = np.empty((m, 3))
    for k in range(m):
        sign = -1.0 if q[k, 3] < 0.0 else 1.0
        v0, v1, v2, w = q[k, 0] * sign, q[k, 1] * sign, q[k, 2] * sign, q[k, 3] * sign
        s = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        # 2 atan2(s, w) / s, with its series in s/w where s is tiny
        if s < 1e-6 * max(w, 1e-300):
            ratio2 = (s / w) ** 2
            factor = 2.0 / w * (1.0 - ratio2 / 3.0)
        else:
            factor = 2.0 * math.atan2(s, w) / s
        out[k, 0], out[k, 1], out[k, 2] = factor * v0, factor * v1, factor * v2
    return out


@numba.njit(cache=True, inline="always")
def _rotate(
    qx: float, qy: float, qz: float, qw: float, a0: float, a1: float, a2: float
) -> tuple[float, float, float]:
    """``quat_rotate``'s arithmetic for one vector: ``t = 2 r x v``, ``v + w t + r x t``."""
    t0 = 2.0 * (qy * a2 - qz * a1)
    t1 = 2.0 * (qz * a0 - qx * a2)
    t2 = 2.0 * (qx * a1 - qy * a0)
    return (
        a0 + qw * t0 + (qy * t2 - qz * t1),
        a1 + qw * t1 + (qz * t0 - qx * t2),
        a2 + qw * t2 + (qx * t1 - qy * t0),
    )


@numba.njit(cache=True)
def _compose(
    q_s: FloatArray, u_s: FloatArray, inner: FloatArray, per_sub: float, has_inner: bool
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Compose the sub-intervals of each navigation interval exactly (compiled).

    Per interval, over its sub-intervals ``j``: ``dp_b += dv_b + step / 2`` (plus
    the rotated inner sum for multi-sample sub-intervals), ``dv_b += step`` with
    ``step = C(q) u_j``, then ``q <- q q_j``. The operations and their order are
    those of :func:`~flexobs.models.rotations.quat_rotate` and
    :func:`~flexobs.models.rotations.quat_multiply`, so the result is theirs; the
    loop over sub-intervals runs at compiled speed instead of one array call each.
    """
    m, subs = q_s.shape[0], q_s.shape[1]
    q_out = np.empty((m, 4))
    dv_out = np.empty((m, 3))
    dp_out = np.empty((m, 3))
    for k in range(m):
        qx, qy, qz, qw = 0.0, 0.0, 0.0, 1.0
        v0 = v1 = v2 = 0.0
        p0 = p1 = p2 = 0.0
        for j in range(subs):
            s0, s1, s2 = _rotate(qx, qy, qz, qw, u_s[k, j, 0], u_s[k, j, 1], u_s[k, j, 2])
            if has_inner:
                r0, r1, r2 = _rotate(qx, qy, qz, qw, inner[k, j, 0], inner[k, j, 1], inner[k, j, 2])
                p0 += per_sub * v0 + 0.5 * s0 + r0
                p1 += per_sub * v1 + 0.5 * s1 + r1
                p2 += per_sub * v2 + 0.5 * s2 + r2
            else:
                p0 += v0 + 0.5 * s0
                p1 += v1 + 0.5 * s1
                p2 += v2 + 0.5 * s2
            v0 += s0
            v1 += s1
            v2 += s2
            # quat_multiply(q, q_j)
            px, py, pz, pw = q_s[k, j, 0], q_s[k, j, 1], q_s[k, j, 2], q_s[k, j, 3]
            nx = qw * px + qx * pw + qy * pz - qz * py
            ny = qw * py - qx * pz + qy * pw + qz * px
            nz = qw * pz + qx * py - qy * px + qz * pw
            nw = qw * pw - qx * px - qy * py - qz * pz
            qx, qy, qz, qw = nx, ny, nz, nw
        q_out[k, 0], q_out[k, 1], q_out[k, 2], q_out[k, 3] = qx, qy, qz, qw
        dv_out[k, 0], dv_out[k, 1], dv_out[k, 2] = v0, v1, v2
        dp_out[k, 0], dp_out[k, 1], dp_out[k, 2] = p0, p1, p2
    return q_out, dv_out, dp_out


@dataclass
class NavState:
    """Navigation solution: position (model coordinates), NED velocity, ``C_nb`` quaternion."""

    position: FloatArray
    v_n: FloatArray
    q_nb: FloatArray


class Mechanization:
    """Navigation-rate strapdown integration on an Earth model.

    Parameters
    ----------
    earth : EarthModel
    interval : float
        Navigation interval ``T``, s.
    state : NavState
        Initial state.
    sample_interval : float
        IMU sample interval ``h``, s (scales ``dp_b``).
    """

    def __init__(
        self, earth: EarthModel, interval: float, state: NavState, sample_interval: float
    ) -> None:
        self.earth = earth
        self.T = float(interval)
        self.h = float(sample_interval)
        self.state = NavState(
            np.array(state.position, dtype=float),
            np.array(state.v_n, dtype=float),
            np.array(state.q_nb, dtype=float),
        )
        self._last_rate: FloatArray | None = None
        self._last_v: FloatArray | None = None

    def step(self, phi: FloatArray, dv_b: FloatArray, dp_b: FloatArray) -> NavState:
        """Advance one interval with its increments (``dp_b`` in metres)."""
        s, T, earth = self.state, self.T, self.earth
        # mid-interval estimates from the previous interval's rate of change
        v_mid = s.v_n if self._last_v is None else s.v_n + 0.5 * (s.v_n - self._last_v)
        rate = earth.position_rate(s.position, v_mid)
        p_mid = s.position + 0.5 * T * rate
        lat, h = earth.lat_h(p_mid)
        w_ie = earth.earth_rate_n(lat)
        w_en = earth.transport_rate_n(lat, h, v_mid)
        zeta = (w_ie + w_en) * T
        C_nb = quat_to_dcm(s.q_nb)
        dv_n = C_nb @ dv_b
        dv_n = dv_n - 0.5 * cross(zeta, dv_n)
        g = earth.gravity_n(lat, h)
        accel = g - cross(2.0 * w_ie + w_en, v_mid)
        v_new = s.v_n + dv_n + accel * T
        q_new = quat_multiply(quat_multiply(rotvec_to_quat(-zeta), s.q_nb), rotvec_to_quat(phi))
        q_new /= np.linalg.norm(q_new)
        # displacement over the interval from the sample-level integral of the velocity
        dr_n = s.v_n * T + C_nb @ dp_b + 0.5 * accel * T * T
        v_mean = dr_n / T
        p_half = s.position + 0.5 * T * earth.position_rate(s.position, v_mean)
        p_new = s.position + T * earth.position_rate(p_half, v_mean)
        self._last_v = s.v_n
        self.state = NavState(p_new, v_new, q_new)
        return self.state

    def run(self, increments: NavigationIncrements) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Advance over every interval; returns positions, velocities, quaternions (m, ...)."""
        m = increments.phi.shape[0]
        pos, vel, quat = np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 4))
        for k in range(m):
            s = self.step(increments.phi[k], increments.dv_b[k], increments.dp_b[k] * self.h)
            pos[k], vel[k], quat[k] = s.position, s.v_n, s.q_nb
        return pos, vel, quat
