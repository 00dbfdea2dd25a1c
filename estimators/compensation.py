r"""The filters' model of the IMU: estimated sensor parameters and the kHz stage.

This is the *estimation* model, kept apart from the truth model of
:mod:`flexobs.models.sensors` (which makes data and is never used here): it
holds only what a filter estimates, and a filter can run with a model that
is deliberately wrong.

Measurement model of one IMU sample (``h`` the sample interval):

.. math::
    \Delta\theta_m &= (I + \mathrm{diag}\,s_g + M_g)(\Delta\theta + \Delta\Phi\,B)
      + (b_g + x_g) h + G\,\Delta v \\
    \Delta v_m &= (I + \mathrm{diag}\,s_a + M_a)\,(\Delta v + \Delta v_r
      + K_2 \circ \Delta\Psi + K_c \circ \Delta\Psi_p) + (b_a + x_a) h

with ``Delta Phi_i = integral of f_i w_i`` over the sample, ``B[i, j] =
beta_ij`` (eqs. 25-26, ``docs/physics.md``) and the misalignments ``M[j, i]``
(zero diagonal: the part of body axis ``i`` that sensor ``j`` senses); ``b``
are the turn-on biases and ``x`` their first-order Gauss-Markov parts where
carried. ``Delta v_r`` is the size effect: accelerometer ``j`` at lever arm
``r_j`` senses ``e_j . (w_dot x r_j + w x (w x r_j))`` besides the specific
force of the navigation reference point. The lever arms are the unit's
design values, stated by the data set's sensor model and not estimated; the
stage removes the effect with the measured rates, ``dw x r_j`` with ``dw``
the change of the rate across the sample (the rates at its ends extrapolated
from the sample means, :func:`size_effect`) and ``W r_j - tr(W) r_j`` with
``W = Delta theta Delta theta^T / h``.
``K2`` is each accelerometer's vibration rectification (``Delta Psi_j``
the integral of ``f_j^2`` over the sample, formed as ``Delta v_j^2 / h``),
and ``K_c`` its cross-coupling with its pendulum axis ``p`` (z, x, y for the
x, y, z accelerometer), on ``Delta Psi_p``, formed as ``Delta v_j Delta v_p / h``.
The kHz stage (:func:`compensate`, which every estimator reaches
through the front end's :class:`~flexobs.estimators.problem.KhzStage`) inverts
it with the current estimates, sample by sample, and forms ``Delta Phi`` from
the measured samples as ``Delta v_m * Delta theta_m / h`` per axis: the mean of
the product over each sample, not the product of means over a navigation
interval, which would lose the rectified part.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Final

import numba
import numpy as np
from numpy.typing import NDArray

from flexobs.estimators.state import OFF_DIAGONAL, StateLayout
from flexobs.models.flexure import BETA_NAMES, FlexureCoefficients
from flexobs.models.strapdown import (
    NavigationIncrements,
    check_increments,
    navigation_increments,
)

FloatArray = NDArray[np.float64]


# B[i, j] = beta_ij in BETA_NAMES order, as FlexureCoefficients.matrix places them
_B = FlexureCoefficients(**{n: float(k + 1) for k, n in enumerate(BETA_NAMES)}).matrix()
_BETA_ROWS, _BETA_COLS = (
    np.array(x)
    for x in zip(*(tuple(np.argwhere(_B == k + 1)[0]) for k in range(len(BETA_NAMES))), strict=True)
)


_OFF_ROWS, _OFF_COLS = (np.array(x) for x in zip(*OFF_DIAGONAL, strict=True))
_DIAGONAL = (np.arange(3), np.arange(3))
_MATRIX_BLOCKS = ("gyro_misalignment", "accel_misalignment")
PENDULUM: Final = (2, 0, 1)
"""Pendulum axis of the x, y, z accelerometer: z, x, y (the truth model's convention)."""


def _z3() -> FloatArray:
    return np.zeros(3)


def _z33() -> FloatArray:
    return np.zeros((3, 3))


@dataclass
class SensorEstimates:
    """Current estimates of the sensor parameters a filter carries, SI.

    ``beta`` is ``B[i, j] = beta_ij``; ``gyro_g_sensitivity`` is ``G[j, i]``; the
    misalignments are ``M[j, i]`` with a zero diagonal.
    """

    gyro_bias: FloatArray = field(default_factory=_z3)
    accel_bias: FloatArray = field(default_factory=_z3)
    gyro_bias_gm: FloatArray = field(default_factory=_z3)
    accel_bias_gm: FloatArray = field(default_factory=_z3)
    beta: FloatArray = field(default_factory=_z33)
    gyro_scale_factor: FloatArray = field(default_factory=_z3)
    gyro_misalignment: FloatArray = field(default_factory=_z33)
    accel_scale_factor: FloatArray = field(default_factory=_z3)
    accel_misalignment: FloatArray = field(default_factory=_z33)
    accel_g2_sensitivity: FloatArray = field(default_factory=_z3)
    accel_cross_coupling: FloatArray = field(default_factory=_z3)
    gyro_g_sensitivity: FloatArray = field(default_factory=_z33)

    def copy(self) -> SensorEstimates:
        """An independent copy (its arrays are not shared)."""
        return SensorEstimates(**{k: np.array(v) for k, v in vars(self).items()})

    def decay(self, dt: float, gyro_tau: float, accel_tau: float) -> None:
        """Carry the Gauss-Markov parts forward by ``dt`` s: their expectation decays."""
        if math.isfinite(gyro_tau):
            self.gyro_bias_gm = self.gyro_bias_gm * math.exp(-dt / gyro_tau)
        if math.isfinite(accel_tau):
            self.accel_bias_gm = self.accel_bias_gm * math.exp(-dt / accel_tau)

    def gyro_gain_inverse(self) -> FloatArray:
        """``(I + diag(s_g) + M_g)^-1``, shape (3, 3): undoes the gyros' scale and axes."""
        return _inverse_gain(self.gyro_scale_factor, self.gyro_misalignment)

    def accel_gain_inverse(self) -> FloatArray:
        """``(I + diag(s_a) + M_a)^-1``, shape (3, 3)."""
        return _inverse_gain(self.accel_scale_factor, self.accel_misalignment)

    def vector(self, layout: StateLayout) -> FloatArray:
        """The sensor part of a state vector in ``layout`` order, shape (layout.sensor_size,)."""
        out = np.zeros(layout.size)
        for b in layout.sensor_blocks:
            out[layout.slice(b.name)] = self._get(b.name)
        return out[layout.sensors]

    def correct(self, layout: StateLayout, dx: FloatArray) -> None:
        """Add the sensor part of an error-state estimate (closed-loop feedback)."""
        for b in layout.sensor_blocks:
            self._set(b.name, self._get(b.name) + dx[layout.slice(b.name)])

    def _get(self, name: str) -> FloatArray:
        if name == "beta":
            return self.beta[_BETA_ROWS, _BETA_COLS]
        if name in _MATRIX_BLOCKS:
            out: FloatArray = getattr(self, name)[_OFF_ROWS, _OFF_COLS]
            return out
        value: FloatArray = getattr(self, name)
        return value.reshape(-1).copy()

    def _set(self, name: str, values: FloatArray) -> None:
        if name == "beta":
            beta = np.zeros((3, 3))
            beta[_BETA_ROWS, _BETA_COLS] = values
            self.beta = beta
        elif name in _MATRIX_BLOCKS:
            m = np.zeros((3, 3))
            m[_OFF_ROWS, _OFF_COLS] = values
            setattr(self, name, m)
        elif name == "gyro_g_sensitivity":
            self.gyro_g_sensitivity = np.asarray(values, dtype=float).reshape(3, 3)
        else:
            setattr(self, name, np.asarray(values, dtype=float).copy())


def _inverse_gain(scale_factor: FloatArray, misalignment: FloatArray) -> FloatArray:
    gain = np.array(misalignment, dtype=np.float64)
    gain[_DIAGONAL] += 1.0 + scale_factor
    return np.asarray(np.linalg.inv(gain), dtype=np.float64)


@dataclass(frozen=True)
class Compensated:
    """The output of the kHz stage for a run of whole navigation intervals."""

    increments: NavigationIncrements
    """Compensated increments per interval (``dp_b`` in metres)."""
    regressor: FloatArray
    """``Phi_i`` per interval, shape (m, 3), (m/s^2) rad."""
    rectification: FloatArray
    """``Psi_j = integral of f_j^2 dt``, then the integrals of ``f_j f_p``, per interval,
    shape (m, 6), (m/s^2)^2 s."""
    last: tuple[FloatArray, FloatArray]
    """The last compensated sample, for the next run's previous-sample terms."""
    before_last: FloatArray | None = None
    """The compensated gyro sample before it (the size effect's rate extrapolation)."""


def compensate(
    dtheta: FloatArray,
    dv: FloatArray,
    h: float,
    est: SensorEstimates,
    samples: int,
    previous: tuple[FloatArray, FloatArray] | None,
    algorithm: str,
    lever_arms: FloatArray | None = None,
    before: FloatArray | None = None,
) -> Compensated:
    """Apply the estimates to raw samples and form the navigation-rate increments.

    Parameters
    ----------
    dtheta, dv : ndarray, shape (n, 3)
        Raw IMU increments (rad, m/s), ``n`` a multiple of ``samples``.
    h : float
        Sample interval, s.
    est : SensorEstimates
    samples : int
        IMU samples per navigation interval.
    previous : (dtheta, dv) or None
        The compensated sample before ``dtheta[0]``.
    algorithm : str
        Coning and sculling algorithm (:func:`navigation_increments`).
    lever_arms : ndarray, shape (3, 3), optional
        Row ``j``: lever arm of accelerometer ``j`` from the navigation
        reference point, m (default zero: no size effect).
    before : ndarray, shape (3,), optional
        The compensated gyro sample before ``previous`` (the size effect's rate
        extrapolation; None: as ``previous``).

    Returns
    -------
    Compensated

    Raises
    ------
    ValueError
        For increments of different shapes, or ``n`` not a multiple of ``samples``.
    """
    check_increments(dtheta, dv, samples)
    d, u, reg, psi = _apply_estimates(
        np.ascontiguousarray(dtheta, dtype=np.float64),
        np.ascontiguousarray(dv, dtype=np.float64),
        float(h),
        samples,
        est.gyro_bias + est.gyro_bias_gm,
        np.ascontiguousarray(est.gyro_g_sensitivity, dtype=np.float64),
        est.gyro_gain_inverse(),
        np.ascontiguousarray(est.beta, dtype=np.float64),
        est.accel_bias + est.accel_bias_gm,
        est.accel_gain_inverse(),
        np.asarray(est.accel_g2_sensitivity, dtype=np.float64),
        np.asarray(est.accel_cross_coupling, dtype=np.float64),
        np.array(PENDULUM, dtype=np.int64),
    )
    if lever_arms is not None and np.any(lever_arms != 0.0):
        u = u - size_effect(d, h, np.asarray(lever_arms, dtype=float), previous, before)
    inc = navigation_increments(d, u, samples, previous, algorithm=algorithm)
    return Compensated(
        NavigationIncrements(inc.phi, inc.dv_b, inc.dp_b * h),
        reg,
        psi,
        (d[-1].copy(), u[-1].copy()),
        d[-2].copy() if d.shape[0] > 1 else (None if previous is None else previous[0].copy()),
    )


@numba.njit(cache=True)
def _apply_estimates(
    dtheta: FloatArray,
    dv: FloatArray,
    h: float,
    samples: int,
    gyro_bias: FloatArray,
    G: FloatArray,
    gyro_inverse: FloatArray,
    B: FloatArray,
    accel_bias: FloatArray,
    accel_inverse: FloatArray,
    k2: FloatArray,
    kc: FloatArray,
    pendulum: NDArray[np.int64],
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The inverse measurement model of :func:`compensate`, sample by sample (compiled).

    Returns the compensated ``d``, ``u`` (n, 3) (``u`` before the size effect) and
    per navigation interval the sums of ``Delta Phi`` (m, 3) and ``Delta Psi``
    (m, 6). Per sample: ``Delta Phi = Delta v_m * Delta theta_m / h``; ``d =
    (I + S_g + M_g)^-1 (Delta theta_m - b_g h - G Delta v_m) - B^T Delta Phi``;
    ``u = (I + S_a + M_a)^-1 (Delta v_m - b_a h)``, ``Delta Psi`` from it, then
    ``u - K_2 Delta Psi_j - K_c Delta Psi_p``. One pass instead of a dozen
    array calls on each run of samples.
    """
    n = dtheta.shape[0]
    m = n // samples
    d = np.empty((n, 3))
    u = np.empty((n, 3))
    reg = np.zeros((m, 3))
    psi = np.zeros((m, 6))
    x = np.empty(3)
    y = np.empty(3)
    phi = np.empty(3)
    for k in range(n):
        s = k // samples
        for a in range(3):
            phi[a] = dv[k, a] * dtheta[k, a] / h
            reg[s, a] += phi[a]
            x[a] = (
                dtheta[k, a]
                - gyro_bias[a] * h
                - (dv[k, 0] * G[a, 0] + dv[k, 1] * G[a, 1] + dv[k, 2] * G[a, 2])
            )
            y[a] = dv[k, a] - accel_bias[a] * h
        for a in range(3):
            d[k, a] = (
                x[0] * gyro_inverse[a, 0] + x[1] * gyro_inverse[a, 1] + x[2] * gyro_inverse[a, 2]
            ) - (phi[0] * B[0, a] + phi[1] * B[1, a] + phi[2] * B[2, a])
            u[k, a] = (
                y[0] * accel_inverse[a, 0] + y[1] * accel_inverse[a, 1] + y[2] * accel_inverse[a, 2]
            )
        for a in range(3):
            p = pendulum[a]
            sq = u[k, a] * u[k, a] / h
            cp = u[k, a] * u[k, p] / h
            psi[s, a] += sq
            psi[s, 3 + a] += cp
            y[a] = u[k, a] - (sq * k2[a] + cp * kc[a])
        for a in range(3):
            u[k, a] = y[a]
    return d, u, reg, psi


def size_effect(
    d: FloatArray,
    h: float,
    lever_arms: FloatArray,
    previous: tuple[FloatArray, FloatArray] | None = None,
    before: FloatArray | None = None,
) -> FloatArray:
    """Velocity the accelerometers' lever arms add to each sample, from the rates, m/s.

    Accelerometer ``j`` senses, along its axis ``e_j``, ``w_dot x r_j + w x (w x
    r_j)`` beyond the specific force of the reference point. Over a sample that
    is ``e_j . (dw x r_j + W r_j - tr(W) r_j)``, with ``W = d d^T / h`` and ``dw``
    the change of the rate across the sample, the rates at the sample's ends
    extrapolated from the sample means ``wbar`` (``w(t_k) = (3 wbar_k -
    wbar_{k-1}) / 2``): ``dw = (3 wbar_k - 4 wbar_{k-1} + wbar_{k-2}) / 2``, exact
    for a rate linear in time and without the half-sample delay of the plain
    difference of means.

    Parameters
    ----------
    d : ndarray, shape (n, 3)
        Compensated angle increments, rad.
    h : float
        Sample interval, s.
    lever_arms : ndarray, shape (3, 3)
        Row ``j``: lever arm of accelerometer ``j``, m.
    previous : (dtheta, dv) or None
        The compensated sample before ``d[0]`` (None: the rate is taken as
        steady into the first sample).
    before : ndarray, shape (3,), optional
        The compensated gyro sample before that (None: as ``previous``).

    Returns
    -------
    ndarray, shape (n, 3)
    """
    w1 = d[0] if previous is None else previous[0]
    w2 = w1 if before is None else before
    return _size_effect(
        np.ascontiguousarray(d, dtype=np.float64),
        float(h),
        np.ascontiguousarray(lever_arms, dtype=np.float64),
        np.asarray(w1, dtype=np.float64),
        np.asarray(w2, dtype=np.float64),
    )


@numba.njit(cache=True)
def _size_effect(
    d: FloatArray, h: float, r: FloatArray, d1: FloatArray, d2: FloatArray
) -> FloatArray:
    """:func:`size_effect` sample by sample (compiled): ``d1``, ``d2`` the gyro samples
    before ``d[0]``; the arithmetic of the array form, one sample at a time instead of
    a dozen array calls (and a broadcast cross product) per run of samples."""
    n = d.shape[0]
    out = np.empty((n, 3))
    # the rates of the two samples before the current one
    a0, a1, a2 = d2[0] / h, d2[1] / h, d2[2] / h
    b0, b1, b2 = d1[0] / h, d1[1] / h, d1[2] / h
    for k in range(n):
        w0, w1, w2 = d[k, 0] / h, d[k, 1] / h, d[k, 2] / h
        g0 = 0.5 * (3.0 * w0 - 4.0 * b0 + a0)
        g1 = 0.5 * (3.0 * w1 - 4.0 * b1 + a1)
        g2 = 0.5 * (3.0 * w2 - 4.0 * b2 + a2)
        ww = w0 * w0 + w1 * w1 + w2 * w2
        # component j of dw x r_j, accelerometer j's axis
        t0 = g1 * r[0, 2] - g2 * r[0, 1]
        t1 = g2 * r[1, 0] - g0 * r[1, 2]
        t2 = g0 * r[2, 1] - g1 * r[2, 0]
        # e_j . (W r_j - tr(W) r_j) h
        c0 = (w0 * (w0 * r[0, 0] + w1 * r[0, 1] + w2 * r[0, 2]) - ww * r[0, 0]) * h
        c1 = (w1 * (w0 * r[1, 0] + w1 * r[1, 1] + w2 * r[1, 2]) - ww * r[1, 1]) * h
        c2 = (w2 * (w0 * r[2, 0] + w1 * r[2, 1] + w2 * r[2, 2]) - ww * r[2, 2]) * h
        out[k, 0] = t0 + c0
        out[k, 1] = t1 + c1
        out[k, 2] = t2 + c2
        a0, a1, a2 = b0, b1, b2
        b0, b1, b2 = w0, w1, w2
    return out
