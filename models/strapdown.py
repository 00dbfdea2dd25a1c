r"""Strapdown navigation from IMU increments, at two rates.

The kHz stage (:func:`navigation_increments`, array code) folds the ``N``
samples of each navigation interval into the body rotation vector and the
body velocity increment of that interval. Each sample ``i`` is first given
its own one-plus-previous-sample coning and sculling terms (Savage,
*Strapdown Analytics*, 2nd ed., sec. 7.1.1.1 and 7.2.2.2),

.. math::
    \phi_i &= \Delta\theta_i + \tfrac{1}{12}\,\Delta\theta_{i-1}\times\Delta\theta_i \\
    u_i &= \Delta v_i + \tfrac12\,\Delta\theta_i\times\Delta v_i
      + \tfrac{1}{12}\bigl(\Delta\theta_{i-1}\times\Delta v_i
      + \Delta v_{i-1}\times\Delta\theta_i\bigr),

and the samples are then composed exactly over the interval: the body turns
by ``q_i = q_{i-1} exp(phi_i)`` and ``Delta v_b = sum_i C(q_{i-1}) u_i``. So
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

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flexobs.models.earth import EarthModel
from flexobs.models.rotations import (
    cross,
    quat_multiply,
    quat_rotate,
    quat_to_dcm,
    quat_to_rotvec,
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


def navigation_increments(
    dtheta: ArrayLike,
    dv: ArrayLike,
    samples: int,
    previous: tuple[ArrayLike, ArrayLike] | None = None,
) -> NavigationIncrements:
    """Coning- and sculling-compensated increments of navigation intervals.

    Parameters
    ----------
    dtheta, dv : array_like, shape (n, 3)
        IMU increments (rad, m/s); ``n`` a multiple of ``samples``.
    samples : int
        IMU samples per navigation interval.
    previous : (dtheta, dv), optional
        The increments before ``dtheta[0]``, for the previous-sample
        corrections; zero when omitted.

    Returns
    -------
    NavigationIncrements
        ``dp_b`` is in units of m/s times one sample interval: multiply by the
        sample interval ``h`` to get metres.
    """
    d = np.asarray(dtheta, dtype=float)
    u = np.asarray(dv, dtype=float)
    if d.shape != u.shape or d.ndim != 2 or d.shape[1] != 3:
        raise ValueError("dtheta and dv must both have shape (n, 3)")
    if d.shape[0] % samples:
        raise ValueError(f"{d.shape[0]} samples are not a multiple of {samples}")
    prev_d = np.zeros(3) if previous is None else np.asarray(previous[0], dtype=float)
    prev_u = np.zeros(3) if previous is None else np.asarray(previous[1], dtype=float)
    d_prev = np.concatenate([prev_d[None], d[:-1]])
    u_prev = np.concatenate([prev_u[None], u[:-1]])
    phi_i = d + cross(d_prev, d) / 12.0
    u_i = u + 0.5 * cross(d, u) + (cross(d_prev, u) + cross(u_prev, d)) / 12.0
    m = d.shape[0] // samples
    q_i = rotvec_to_quat(phi_i).reshape(m, samples, 4)
    u_i = u_i.reshape(m, samples, 3)
    q = np.zeros((m, 4))
    q[:, 3] = 1.0
    dv_b = np.zeros((m, 3))
    dp_b = np.zeros((m, 3))
    for j in range(samples):
        step = quat_rotate(q, u_i[:, j])
        dp_b += dv_b + 0.5 * step
        dv_b += step
        q = quat_multiply(q, q_i[:, j])
    return NavigationIncrements(quat_to_rotvec(q), dv_b, dp_b)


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
