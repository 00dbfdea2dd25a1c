r"""Exact-kinematics gyro data for harmonic vibration, and the attitude it integrates to.

The source paper's cases as data: an instrument block in a
:class:`~flexobs.models.vibration.HarmonicMotion`, gyros whose sensing (or
dither) axes are bent by flexure, their angle increments over each sample
interval, and the attitude a strapdown algorithm computes from them compared
with the true attitude. Nothing here is linearised: attitudes come from
rotation vectors by eq. (7), rates from eq. (9), flexed axes from the
rotations of eqs. (22)-(24) or the dither rotation of eq. (12).

Increments are integrals of the rate over each sample interval by
Gauss-Legendre quadrature with :data:`QUADRATURE_NODES` nodes, exact for
polynomials of degree ``2 * nodes - 1``: for a rate of frequency ``nu`` and
sample interval ``h`` the relative error is of order
``(nu h / 2)**(2 * nodes) / (2 * nodes)!``, below 1e-17 at 64 samples per
period. Long runs are processed in chunks, so memory does not grow with the
duration.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from flexobs.models import units
from flexobs.models.attitude import ConingAlgorithm, update_rotvecs
from flexobs.models.flexure import (
    FlexureCoefficients,
    dither_rotvec,
    dithered_frame_rate,
    sensed_rate_exact,
    sensed_rate_first_order,
)
from flexobs.models.rotations import (
    quat_conjugate,
    quat_cumprod,
    quat_multiply,
    quat_to_rotvec,
    rotvec_to_quat,
)
from flexobs.models.vibration import HarmonicMotion

FloatArray = NDArray[np.float64]
RateFunction = Callable[[FloatArray], FloatArray]

QUADRATURE_NODES: Final = 4
CHUNK_SAMPLES: Final = 1 << 16
"""Samples processed at once; a multiple of every coning algorithm's length."""

_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(QUADRATURE_NODES)


def increments(rate: RateFunction, t0: float, h: float, n: int) -> FloatArray:
    """Integrals of ``rate`` over ``n`` intervals ``[t0 + k h, t0 + (k+1) h]``.

    Parameters
    ----------
    rate : callable
        Maps times, shape (m,), to rates, shape (m, 3).
    t0, h : float
        Start time and sample interval in s.
    n : int
        Number of intervals.

    Returns
    -------
    ndarray, shape (n, 3)
        Increments (rad for a body rate, m/s for a specific force).
    """
    k = np.arange(n, dtype=float)
    t = t0 + h * (k[:, None] + 0.5 * (_NODES[None, :] + 1.0))
    values = rate(t.ravel()).reshape(n, QUADRATURE_NODES, 3)
    return 0.5 * h * np.einsum("j,njk->nk", _WEIGHTS, values)


def flexed_triad_rate(
    motion: HarmonicMotion, beta: FlexureCoefficients, *, exact: bool = True
) -> RateFunction:
    """Rates measured by a triad with system-level flexure in ``motion``.

    ``exact`` selects the sensing axes of eqs. (22)-(24); otherwise the
    first-order model of eqs. (25)-(26).
    """
    sensed = sensed_rate_exact if exact else sensed_rate_first_order

    def rate(t: FloatArray) -> FloatArray:
        return sensed(beta, motion.specific_force(t), motion.body_rate(t))

    return rate


@dataclass(frozen=True)
class DitheredGyro:
    """The z gyro of the sensor-level case: dither about an axis bent by flexure.

    Parameters
    ----------
    amplitude : float
        Dither amplitude ``alpha``, rad.
    frequency_hz : float
        Dither frequency, Hz.
    gamma_x, gamma_y : float
        Bend of the dither axis toward x and y, rad (eq. 10: ``beta_f * a``).
    """

    amplitude: float
    frequency_hz: float
    gamma_x: float = 0.0
    gamma_y: float = 0.0

    def rate(self, block: HarmonicMotion) -> RateFunction:
        """Triad output on a block in ``block`` motion, dither stripped.

        x and y: the block rate. z: the rate of the dithered frame ``f``
        along its own z axis, ``w_if_f = C_fc w_ic_c + w_cf_f`` (eq. 11) with
        ``C_fc = exp(-[phi x])`` for the dither rotation vector ``phi`` of
        eq. (12), less the dither rate ``alpha nu cos(nu t)`` that dither
        stripping removes. Without bend the z output is the block's z rate
        exactly.
        """

        def rate(t: FloatArray) -> FloatArray:
            w_ic_c = block.body_rate(t)
            phi, phi_dot = dither_rotvec(
                t, self.amplitude, self.frequency_hz, self.gamma_x, self.gamma_y
            )
            w_if_f = dithered_frame_rate(w_ic_c, phi, phi_dot)  # eq. (11)
            nu = units.HZ_TO_RAD_PER_S * self.frequency_hz
            out = w_ic_c.copy()
            out[:, 2] = w_if_f[:, 2] - self.amplitude * nu * np.cos(nu * t)
            return out

        return rate


@dataclass(frozen=True)
class AttitudeErrorSeries:
    """Computed-minus-true attitude at every attitude update.

    ``error[k]`` is the rotation vector of ``C_true^T C_computed`` (body axes,
    rad) at ``time[k]``.
    """

    time: FloatArray
    error: FloatArray


def _chunks(n: int, size: int) -> Iterator[tuple[int, int]]:
    for start in range(0, n, size):
        yield start, min(size, n - start)


def integrate_against_truth(
    motion: HarmonicMotion,
    rate: RateFunction,
    algorithm: ConingAlgorithm,
    sample_rate_hz: float,
    duration: float,
) -> AttitudeErrorSeries:
    """Integrate gyro increments and compare with the true attitude.

    The attitude starts at the truth at ``t = 0`` and is advanced by
    ``algorithm`` from the increments of ``rate``; the true attitude at each
    update comes straight from the motion's rotation vector.

    Parameters
    ----------
    motion : HarmonicMotion
        The true motion of the block.
    rate : callable
        The gyro rates to integrate (see :func:`flexed_triad_rate`).
    algorithm : ConingAlgorithm
    sample_rate_hz : float
        Gyro sample rate, Hz.
    duration : float
        Seconds; rounded down to whole updates.

    Returns
    -------
    AttitudeErrorSeries
    """
    h = 1.0 / sample_rate_hz
    n_per = algorithm.samples
    n = round(duration * sample_rate_hz) // n_per * n_per
    if n == 0:
        raise ValueError("duration shorter than one attitude update")
    chunk = CHUNK_SAMPLES // n_per * n_per
    q = rotvec_to_quat(motion.rotvec(np.zeros(1)))[0]
    previous = np.zeros(3)
    times, errors = [], []
    for start, count in _chunks(n, chunk):
        d = increments(rate, start * h, h, count)
        q_hat = quat_cumprod(rotvec_to_quat(update_rotvecs(d, algorithm, previous)), q)
        q, previous = q_hat[-1], d[-1]
        t_upd = (start + n_per * np.arange(1, count // n_per + 1)) * h
        q_true = rotvec_to_quat(motion.rotvec(t_upd))
        errors.append(quat_to_rotvec(quat_multiply(quat_conjugate(q_true), q_hat)))
        times.append(t_upd)
    return AttitudeErrorSeries(np.concatenate(times), np.concatenate(errors))


def drift_rate(series: AttitudeErrorSeries, frequency_hz: float) -> FloatArray:
    """Drift of an attitude error series, rad/s per body axis.

    Least-squares slope of a fit of ``a + b t`` plus the first two harmonics
    of ``frequency_hz``, so bounded oscillation does not leak into the slope.

    Returns
    -------
    ndarray, shape (3,)
    """
    t = series.time
    nu = units.HZ_TO_RAD_PER_S * frequency_hz
    X = np.column_stack(
        [np.ones_like(t), t, np.sin(nu * t), np.cos(nu * t), np.sin(2 * nu * t), np.cos(2 * nu * t)]
    )
    coef, *_ = np.linalg.lstsq(X, series.error, rcond=None)
    return np.asarray(coef[1], dtype=float)
