r"""Truth motion of the IMU: a nominal mission plus vibration, on an Earth model.

The instrument block follows the vehicle of a :class:`~flexobs.datasets.mission.Mission`
displaced by the vibration ``dp`` (vehicle axes) and turned by ``dphi``:

.. math::
    C_{nb} &= C_{nv}\exp([\delta\phi\times]) \\
    v_n &= v_{v,n} + C_{nv}(\omega\times\delta p + \delta\dot p) \\
    \dot v_n &= \dot v_{v,n} + C_{nv}\bigl(\dot\omega\times\delta p
              + \omega\times(\omega\times\delta p) + 2\omega\times\delta\dot p
              + \delta\ddot p\bigr)

with ``omega = w_nv_v`` the vehicle's rate against the navigation frame. The
IMU then measures

.. math::
    \omega_{ib,b} &= \omega_{vb,b} + C_{bv}\,(\omega_{nv,v} + C_{vn}\,\omega_{in,n}) \\
    f_{ib,b} &= C_{bn}\,(\dot v_n + (2\omega_{ie,n} + \omega_{en,n})\times v_n - g_n)

(``w_vb_b`` from ``dphi`` by eq. 9). Velocity, its derivative and the
attitude are one definition, so the increments are consistent with the stored
truth to the accuracy of the quadrature. The vehicle's position comes from
integrating its nominal velocity once per data set (DOP853, relative
tolerance 1e-12); the block's adds the vibration displacement to first order
(:meth:`~flexobs.models.earth.EarthModel.displace`), which leaves the truth
position consistent with the velocity to well below a millimetre.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Final, NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import OdeSolution, solve_ivp

from flexobs.datasets.mission import Mission
from flexobs.datasets.vibration import SPLINE_DEGREE, BlockMotion, RandomVibration, VibrationSource
from flexobs.models.earth import EarthModel
from flexobs.models.rotations import (
    body_rate,
    cross,
    quat_multiply,
    rotvec_to_dcm,
    rotvec_to_quat,
)

FloatArray = NDArray[np.float64]

MAX_NODES: Final = 12
SLOW_STEP: Final = 0.002
"""Spacing of the vehicle terms interpolated to the quadrature nodes, s."""


def quadrature_nodes(top_frequency_hz: float, h: float, tolerance: float = 1e-10) -> int:
    """Gauss-Legendre nodes per interval that integrate content up to ``top_frequency_hz``.

    The ``n``-node rule's error for ``exp(i w t)`` over an interval ``h`` is
    ``(w h)^(2n) (n!)^4 / ((2n + 1) ((2n)!)^3)`` relative to ``h`` (the
    remainder term of the rule); products of two vibration components reach
    twice the top frequency, so ``w = 4 pi top_frequency_hz``. Returns the
    smallest ``n >= 2`` whose error is below ``tolerance``, at most
    :data:`MAX_NODES`.
    """
    x = 4.0 * np.pi * top_frequency_hz * h
    for n in range(2, MAX_NODES + 1):
        f = math.factorial
        if x ** (2 * n) * f(n) ** 4 / ((2 * n + 1) * f(2 * n) ** 3) < tolerance:
            return n
    return MAX_NODES


@functools.cache
def _gauss_legendre(nodes: int) -> tuple[FloatArray, FloatArray]:
    """Gauss-Legendre nodes and weights on [-1, 1] (read-only; computed once per count)."""
    x, w = np.polynomial.legendre.leggauss(nodes)
    x.setflags(write=False)
    w.setflags(write=False)
    return x, w


class Kinematics(NamedTuple):
    """The IMU's true motion at a set of times; shapes (n, ...)."""

    position: FloatArray
    """(lat, lon, h) or north-east-down m, (n, 3)."""
    v_n: FloatArray
    C_nb: FloatArray
    w_ib_b: FloatArray
    f_ib_b: FloatArray
    w_ie_n: FloatArray
    """Earth rate in n, (n, 3), rad/s."""
    w_en_n: FloatArray
    """Rate of the navigation frame against the Earth (that of the vehicle's path), rad/s."""


class SlowTerms(NamedTuple):
    """The vehicle's part of the IMU's motion, in vehicle axes; shapes (n, 3).

    The navigation frame follows the vehicle's nominal path: the block's
    millimetre displacements would turn it by 1e-10 rad, so its rate is that
    of the vehicle.
    """

    w: FloatArray
    """``w_nv_v``, rad/s."""
    w_dot: FloatArray
    """Its derivative, rad/s^2."""
    w_iv: FloatArray
    """``w_iv_v = w_nv_v + C_vn w_in_n``, rad/s."""
    f_v: FloatArray
    """Vehicle specific force, m/s^2."""
    cor_v: FloatArray
    """``C_vn (2 w_ie_n + w_en_n)``, rad/s, for the Coriolis term of the vibration velocity."""


_SlowValues = tuple[SlowTerms, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]


class Increments(NamedTuple):
    """Exact IMU increments over consecutive intervals; shapes (n, 3)."""

    dtheta: FloatArray
    dv: FloatArray
    dphi: FloatArray
    """Integral of the products ``f_i w_i`` over each interval (the flexure regressor)."""
    dww: FloatArray
    """Integral of ``w_i w_j`` over each interval, shape (n, 6): xx, yy, zz, xy, xz, yz,
    rad^2/s (the accelerometers' centripetal size effect)."""
    dff: FloatArray
    """Integral of ``f_i f_j`` over each interval, shape (n, 6): xx, yy, zz, xy, xz, yz,
    (m/s^2)^2 s (the accelerometers' vibration rectification and cross-coupling)."""
    dw: FloatArray
    """Change of the body rate across each interval, rad/s (the tangential size effect)."""

    def moments(self) -> dict[str, FloatArray]:
        """``dw``, ``dww`` and ``dff`` by name, as :meth:`ImuCorruptor.apply` takes them."""
        return {"dw": self.dw, "dww": self.dww, "dff": self.dff}


@dataclass(frozen=True)
class TruthTrajectory:
    """The true motion of the IMU over a mission.

    Parameters
    ----------
    mission : Mission
    earth : EarthModel
    start : array_like, shape (3,)
        Start position in the Earth model's coordinates.
    vibration : sequence of VibrationSource
    span : float, optional
        The nominal path is integrated over ``[0, span]``, s (default: the whole
        mission); a simulation of the first seconds need not integrate the rest.
    """

    mission: Mission
    earth: EarthModel
    start: FloatArray
    vibration: tuple[VibrationSource, ...] = ()
    span: float | None = None
    _path: OdeSolution = field(init=False, repr=False)
    _grid_memo: list[tuple[float, int, _SlowValues]] = field(
        init=False, repr=False, compare=False, default_factory=list
    )

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", np.asarray(self.start, dtype=float))
        object.__setattr__(self, "_path", self._integrate_path())

    def _integrate_path(self) -> OdeSolution:
        def rhs(t: float, p: FloatArray) -> FloatArray:
            v = self.mission.state(np.array([t])).v_n[0]
            return self.earth.position_rate(p, v)

        scale = np.abs(self.earth.position_rate(self.start, np.ones(3)))
        sol = solve_ivp(
            rhs,
            (0.0, self.mission.duration if self.span is None else self.span),
            self.start,
            method="DOP853",
            rtol=1e-12,
            atol=1e-9 * np.maximum(scale, 1e-12),
            dense_output=True,
        )
        if not sol.success or sol.sol is None:
            raise RuntimeError(f"nominal path integration failed: {sol.message}")
        path: OdeSolution = sol.sol
        return path

    def vehicle_position(self, t: FloatArray) -> FloatArray:
        """Nominal vehicle position at ``t``, (n, 3)."""
        return np.asarray(self._path(t), dtype=float).T

    def block_motion(self, t: FloatArray) -> BlockMotion:
        out = BlockMotion.zeros(t.shape[0])
        for source in self.vibration:
            out = out + source.motion(t)
        return out

    def vehicle_terms(
        self, t: FloatArray
    ) -> tuple[SlowTerms, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """The airframe's motion at ``t``, without the instrument block's vibration.

        Returns the vehicle terms; the airframe's attitude ``C_nv``, velocity
        and position; ``w_ie_n`` and ``w_en_n``. Aiding sensors mounted on the
        airframe (a GNSS antenna) follow this motion.
        """
        return self._slow(t)

    def _slow(self, t: FloatArray) -> _SlowValues:
        """Vehicle terms at ``t``; its attitude, velocity, position; ``w_ie_n``, ``w_en_n``."""
        memo = self._from_grid(t)
        if memo is not None:
            return memo
        veh = self.mission.state(t)
        position = self.vehicle_position(t)
        lat, h = self.earth.lat_h(position)
        w_ie_n = self.earth.earth_rate_n(lat)
        w_en_n = self.earth.transport_rate_n(lat, h, veh.v_n)
        cor_n = 2.0 * w_ie_n + w_en_n
        f_n = veh.a_n + cross(cor_n, veh.v_n) - self.earth.gravity_n(lat, h)
        C = veh.C_nv
        to_v = lambda x: np.einsum("nji,nj->ni", C, x)  # noqa: E731
        slow = SlowTerms(
            w=veh.w_nv_v,
            w_dot=veh.w_nv_v_dot,
            w_iv=veh.w_nv_v + to_v(w_ie_n + w_en_n),
            f_v=to_v(f_n),
            cor_v=to_v(cor_n),
        )
        return slow, C, veh.v_n, position, w_ie_n, w_en_n

    def _from_grid(self, t: FloatArray) -> _SlowValues | None:
        """The values at ``t`` from the last increments' vehicle-term grid, if all are on it.

        The truth and aiding times of a chunk are mostly points of that grid
        (``k / rate``, the same floats); the values are computed point by point,
        so taking them from the grid gives the same numbers.
        """
        if not self._grid_memo or t.ndim != 1 or t.size == 0:
            return None
        rate, g0, values = self._grid_memo[0]
        k = np.rint(t * rate)
        if not np.array_equal(k / rate, t):
            return None
        i = k.astype(np.intp) - g0
        if i.min() < 0 or i.max() >= values[1].shape[0]:
            return None
        slow = SlowTerms(*(x[i] for x in values[0]))
        return slow, *(x[i] for x in values[1:])  # type: ignore[return-value]

    def _measured(self, slow: SlowTerms, vib: BlockMotion | None) -> tuple[FloatArray, FloatArray]:
        """Body rate and specific force of the block from vehicle terms and vibration."""
        if vib is None:
            return slow.w_iv, slow.f_v
        w = slow.w
        w_x_dp = cross(w, vib.dp)
        rel_v = w_x_dp + vib.dp_dot
        rel_a = cross(slow.w_dot, vib.dp) + cross(w, w_x_dp) + 2.0 * cross(w, vib.dp_dot)
        rel_a += vib.dp_ddot
        f_v = slow.f_v + rel_a + cross(slow.cor_v, rel_v)
        C_vb = rotvec_to_dcm(vib.dphi)
        w_ib_b = body_rate(vib.dphi, vib.dphi_dot) + np.einsum("nji,nj->ni", C_vb, slow.w_iv)
        return w_ib_b, np.einsum("nji,nj->ni", C_vb, f_v)

    def kinematics(self, t: FloatArray) -> Kinematics:
        """Position, velocity, attitude, body rate and specific force at ``t``."""
        t = np.asarray(t, dtype=float)
        slow, C_nv, v_v, p_v, w_ie_n, w_en_n = self._slow(t)
        vib = self.block_motion(t) if self.vibration else None
        w_ib_b, f_ib_b = self._measured(slow, vib)
        position, v_n, C_nb = self._pose(slow.w, C_nv, v_v, p_v, vib)
        return Kinematics(position, v_n, C_nb, w_ib_b, f_ib_b, w_ie_n, w_en_n)

    def pose(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Position, velocity ``v_n`` and ``C_nb`` at ``t``: those of :meth:`kinematics`."""
        t = np.asarray(t, dtype=float)
        vib = self.block_motion(t) if self.vibration else None
        memo = self._from_grid(t)
        if memo is not None:
            return self._pose(memo[0].w, memo[1], memo[2], memo[3], vib)
        veh = self.mission.state(t)
        return self._pose(veh.w_nv_v, veh.C_nv, veh.v_n, self.vehicle_position(t), vib)

    def _pose(
        self,
        w_nv_v: FloatArray,
        C_nv: FloatArray,
        v_v: FloatArray,
        p_v: FloatArray,
        vib: BlockMotion | None,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        if vib is None:
            return p_v, v_v, C_nv
        rel_v = cross(w_nv_v, vib.dp) + vib.dp_dot
        v_n = v_v + np.einsum("nij,nj->ni", C_nv, rel_v)
        position = self.earth.displace(p_v, np.einsum("nij,nj->ni", C_nv, vib.dp))
        C_nb = C_nv @ rotvec_to_dcm(vib.dphi)
        return position, v_n, C_nb

    def increments(
        self,
        t_end: FloatArray,
        h: float,
        nodes: int = 4,
        pieces: int = 1,
        *,
        compiled: bool = True,
    ) -> Increments:
        """Increments over ``(t_end - h, t_end]`` by Gauss-Legendre quadrature.

        Each interval is cut into ``pieces`` equal parts with ``nodes`` nodes
        each; a part integrates polynomials of degree ``2 nodes - 1`` exactly.
        With random vibration, cut at the spline knots (``pieces`` = knot rate
        / sample rate, knots on the sample grid): the spline's derivatives jump
        there, and a rule spanning a jump is only as accurate as the jump allows.
        :func:`quadrature_nodes` picks the nodes for a vibration band.

        The vehicle terms vary slowly: they are evaluated every
        :data:`SLOW_STEP` seconds and interpolated to the nodes by cubic
        Lagrange polynomials, whose error (``H^4/24`` times the fourth
        derivative) is below 1e-12 of the terms for manoeuvres of seconds.

        With vibration, the node loop runs compiled (:mod:`flexobs.datasets._kernels`,
        the same arithmetic to rounding; ``compiled=False`` runs the array
        version); the samples must then be consecutive (``t_end`` evenly spaced
        by ``h`` on the grid ``k h``). It places the nodes by their index, so
        a sample's increments do not depend on the chunk it is computed in, and
        takes the vehicle terms on a grid of whole quadrature pieces no coarser
        than :data:`SLOW_STEP`.
        """
        t_end = np.asarray(t_end, dtype=float)
        n = t_end.shape[0]
        if n > 0:
            # the first edge as the previous chunk's last (k h on the sample grid)
            first = round(t_end[0] / h) - 1
            edge = first * h if abs(first * h - (t_end[0] - h)) <= 1e-9 * h else t_end[0] - h
            w_ends = self.body_rate(np.concatenate([[edge], t_end]))
            dw = np.diff(w_ends, axis=0)
        else:
            dw = np.zeros((0, 3))
        if self.vibration and compiled and n > 0:
            out = self._increments_compiled(t_end, h, nodes, pieces)
            if out is not None:
                return Increments(*out, dw)
        x, weights = _gauss_legendre(nodes)
        hp = h / pieces
        offsets = (hp * (np.arange(pieces)[:, None] + 0.5 * (x + 1.0))).ravel()
        t = ((t_end - h)[:, None] + offsets).ravel()
        slow = self._slow_interpolated(t)
        vib = self.block_motion(t) if self.vibration else None
        w_ib_b, f_ib_b = self._measured(slow, vib)
        m = offsets.size
        w = w_ib_b.reshape(n, m, 3)
        f = f_ib_b.reshape(n, m, 3)
        wt = np.tile(0.5 * hp * weights, pieces)
        ww = np.concatenate([w * w, w[..., [0, 0, 1]] * w[..., [1, 2, 2]]], axis=2)
        ff = np.concatenate([f * f, f[..., [0, 0, 1]] * f[..., [1, 2, 2]]], axis=2)
        return Increments(
            np.einsum("j,njk->nk", wt, w),
            np.einsum("j,njk->nk", wt, f),
            np.einsum("j,njk->nk", wt, f * w),
            np.einsum("j,njk->nk", wt, ww),
            np.einsum("j,njk->nk", wt, ff),
            dw,
        )

    def body_rate(self, t: FloatArray) -> FloatArray:
        """Body rate ``w_ib_b`` of the block at ``t``, rad/s, shape (n, 3).

        The array form of the node arithmetic (vehicle terms interpolated as in
        :meth:`increments`), so that its differences across samples match the
        sums of the quadrature.
        """
        t = np.asarray(t, dtype=float)
        slow = self._slow_interpolated(t)
        vib = self.block_motion(t) if self.vibration else None
        return self._measured(slow, vib)[0]

    def _increments_compiled(
        self, t_end: FloatArray, h: float, nodes: int, pieces: int
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray] | None:
        """The same sums by :mod:`flexobs.datasets._kernels`; None where it does not apply.

        Returns ``dtheta``, ``dv``, ``dphi``, ``dww`` and ``dff`` (:class:`Increments`).

        Nodes are placed by their global index (knot interval ``m`` from
        ``t = 0``, position ``u`` within it: ``t = (m + u) dt``), so a node's
        values do not depend on the chunk it is computed in.
        """
        from flexobs.datasets import _kernels

        splines = [v for v in self.vibration if isinstance(v, RandomVibration)]
        others = [v for v in self.vibration if not isinstance(v, RandomVibration)]
        if len(splines) > 1:
            return None
        n = t_end.shape[0]
        sample0 = round(t_end[0] / h) - 1
        if abs(sample0 * h - (t_end[0] - h)) > 1e-6 * h or nodes * pieces > _kernels.ROW:
            return None
        m0 = sample0 * pieces
        count = n * pieces
        x, weights = _gauss_legendre(nodes)
        uq = 0.5 * (x + 1.0)
        if splines:
            dt = 1.0 / splines[0].knot_rate_hz
            # samples on the knot grid, up to the rounding of times hours into a run
            if abs(pieces * dt - h) > 1e-12 * h:
                return None
            # up to the last sample's end: the truth and aiding of the chunk then reuse it
            j0, coef = splines[0].spline_coefficients(float(t_end[0] - h), float(t_end[-1]))
            if np.abs(coef[3:]).max(initial=0.0) > _kernels.MAX_ANGLE:
                return None
            coef_row = m0 - SPLINE_DEGREE - j0
            if coef_row < 0 or m0 + count - j0 > coef.shape[1]:
                return None
            coef = np.ascontiguousarray(coef)
            bw = _kernels.basis_weights(_kernels.BASIS, x, dt)
        else:
            dt = h / pieces
            coef_row, coef, bw = 0, np.zeros((6, 0)), np.zeros((nodes, 6, 3))
        extra = np.zeros((15, nodes, 0))
        if others:
            t = (np.arange(m0, m0 + count, dtype=float)[:, None] + uq).ravel() * dt
            vib = BlockMotion.zeros(t.shape[0])
            for source in others:
                vib = vib + source.motion(t)
            if np.abs(vib.dphi).max(initial=0.0) > _kernels.MAX_ANGLE:
                return None
            stacked = np.concatenate(vib, axis=1).reshape(count, nodes, 15)
            extra = np.ascontiguousarray(stacked.transpose(2, 1, 0))
        # the vehicle-term grid in whole pieces, so the nodes fall on it by index,
        # and no coarser than SLOW_STEP, whose accuracy the interpolation is held to
        K = round(SLOW_STEP / dt)
        if K * dt > SLOW_STEP * (1.0 + 1e-9):
            K -= 1
        if K < 1:
            return None
        g0 = m0 // K - 1
        g1 = (m0 + count - 1) // K + 2
        # grid times as k / rate, the way aiding and truth times are made
        rate = (1.0 / dt) / K
        values = self._slow(np.arange(g0, g1 + 1, dtype=float) / rate)
        self._grid_memo[:] = [(rate, g0, values)]
        slow = np.ascontiguousarray(np.concatenate(values[0], axis=1))
        u = (np.arange(K)[None, :] + uq[:, None]) / K
        # cubic Lagrange weights on the points j-1, j, j+1, j+2
        lag = np.ascontiguousarray(
            np.stack(
                (
                    -u * (u - 1) * (u - 2) / 6,
                    (u + 1) * (u - 1) * (u - 2) / 2,
                    -(u + 1) * u * (u - 2) / 2,
                    (u + 1) * u * (u - 1) / 6,
                ),
                axis=1,
            )
        )
        out = np.empty((7, n, 3))
        _kernels.increments_kernel(
            n,
            pieces,
            0.5 * (h / pieces) * weights,
            lag,
            m0 - g0 * K,
            slow,
            coef_row,
            coef,
            bw,
            extra,
            out,
        )
        cat = np.concatenate
        return out[0], out[1], out[2], cat([out[3], out[4]], axis=1), cat([out[5], out[6]], axis=1)

    def _slow_interpolated(self, t: FloatArray) -> SlowTerms:
        H = SLOW_STEP
        j0 = int(np.floor(t.min() / H)) - 1
        j1 = int(np.floor(t.max() / H)) + 2
        grid = H * np.arange(j0, j1 + 1, dtype=float)
        values = np.concatenate(self._slow(grid)[0], axis=1)  # (g, 15)
        # the place within the grid interval from t alone, so that a time gets the same
        # weights in any chunk
        pos = t / H
        whole = np.floor(pos)
        u = pos - whole
        j = np.clip(whole.astype(np.intp) - j0, 1, grid.size - 3)
        # cubic Lagrange weights on the points j-1, j, j+1, j+2
        wts = (
            -u * (u - 1) * (u - 2) / 6,
            (u + 1) * (u - 1) * (u - 2) / 2,
            -(u + 1) * u * (u - 2) / 2,
            (u + 1) * u * (u - 1) / 6,
        )
        out = sum(w[:, None] * values[j + k - 1] for k, w in enumerate(wts))
        return SlowTerms(*np.split(np.asarray(out), 5, axis=1))

    def attitude_quat(self, t: FloatArray) -> FloatArray:
        """``C_nb`` as scalar-last quaternions at ``t``, (n, 4), without forming matrices."""
        veh = self.mission.state(t)
        roll, pitch, yaw = veh.euler.T
        q = _euler_quat(roll, pitch, yaw)
        vib = self.block_motion(np.asarray(t, dtype=float))
        return quat_multiply(q, rotvec_to_quat(vib.dphi))


def _euler_quat(roll: FloatArray, pitch: FloatArray, yaw: FloatArray) -> FloatArray:
    """Quaternion of ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    cr, sr = np.cos(0.5 * roll), np.sin(0.5 * roll)
    cp, sp = np.cos(0.5 * pitch), np.sin(0.5 * pitch)
    cy, sy = np.cos(0.5 * yaw), np.sin(0.5 * yaw)
    return np.stack(
        (
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ),
        axis=-1,
    )
