r"""Closed forms of the flexure drift: the source paper's eqs. (19)-(20), (28), (30).

Every function returns drift rates in rad/s (convert with
:data:`flexobs.models.units.DEG_PER_HR`). Signs follow ``docs/conventions.md``;
where they differ from the paper's printed equations the docstring says why.

System level
    :func:`harmonic_flexure_drift` is the general form for a
    :class:`~flexobs.models.vibration.HarmonicMotion` (any amplitudes, axes and
    phases, angular and linear vibration at one frequency, plus a constant
    specific force). It returns two terms:

    * ``gyro_output``: the mean of the flexure error of the gyro outputs,
      :math:`\sum_i\beta_{ij}\,\overline{f_i\omega_i}`. This is what eqs. (28)
      and (30) print.
    * ``noncommutativity``: the attitude error ``delta`` obeys
      :math:`\dot\delta = \Gamma\omega + \delta\times\omega`, and with a
      constant flexure matrix :math:`\Gamma_0` the oscillating
      :math:`\delta \approx \Gamma_0\phi` rectifies against ``omega``:
      :math:`\overline{(\Gamma_0\phi)\times\dot\phi}`. It is of the same order
      as the gyro-output term under a constant acceleration and is missing from
      eq. (28): only the symmetric part of :math:`\Gamma_0` makes the attitude
      drift (a rotation of the triad cannot). For the paper's case
      (acceleration along the cone axis) it vanishes; for an acceleration
      across it, it does not.

    The oscillating flexure of a sinusoidal acceleration adds to
    ``noncommutativity`` only at third order (``gamma * eps^2``).

Sensor level
    :func:`sensor_level_drift`, eq. (20), with the sign that the transform
    ``C_c^f = exp(-[phi x])`` gives (the paper substitutes ``exp(+[phi x])``,
    eq. 17), and optionally exact in the dither amplitude.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.special import j0, j1

from flexobs.models import units
from flexobs.models.flexure import FlexureCoefficients, gamma_matrix
from flexobs.models.vibration import HarmonicMotion

FloatArray = NDArray[np.float64]


class DriftTerms(NamedTuple):
    """Attitude drift of a flexed triad in body axes, rad/s, by origin."""

    gyro_output: FloatArray
    """Mean flexure error of the gyro outputs (what eqs. 28 and 30 print)."""
    noncommutativity: FloatArray
    """Rectification of the oscillating attitude error against the body rate."""

    @property
    def total(self) -> FloatArray:
        """The attitude drift, shape (3,)."""
        return self.gyro_output + self.noncommutativity


def _axial(M: FloatArray) -> FloatArray:
    """``eps_jkl M[k, l]``: the vector whose cross-product matrix is ``M - M^T``."""
    return np.array([M[1, 2] - M[2, 1], M[2, 0] - M[0, 2], M[0, 1] - M[1, 0]])


def mean_body_rate(motion: HarmonicMotion) -> FloatArray:
    r"""Mean body rate of a harmonic angular vibration, second order: the coning rate.

    :math:`\bar\omega = -\tfrac12\,\overline{\phi\times\dot\phi}` (eq. 9 to
    second order); for :meth:`HarmonicMotion.coning` it is
    ``[0, 0, nu eps_x eps_y / 2]``, the z entry of eqs. (18) and (27).

    Returns
    -------
    ndarray, shape (3,), rad/s
    """
    return -0.5 * _axial(motion.rotvec_moments())


def rectified_products(motion: HarmonicMotion) -> FloatArray:
    r"""Time means of :math:`f_i\,\omega_i`, per body axis, in (m/s^2)(rad/s).

    :math:`\overline{f_i\omega_i} = a_i\bar\omega_i
    + \tfrac12 g_i\,\nu A_i\sin(\tau_i - \psi_i)`; for the coning of eq. (27)
    the second term is ``g_x nu eps_x sin(tau_x) / 2`` on x and
    ``-g_y nu eps_y cos(tau_y) / 2`` on y (eq. 30).
    """
    m = motion
    oscill = (
        0.5
        * m.accel_amplitude
        * m.omega
        * m.rotvec_amplitude
        * np.sin(m.accel_phase - m.rotvec_phase)
    )
    return m.accel_mean * mean_body_rate(m) + oscill


def harmonic_flexure_drift(beta: FlexureCoefficients, motion: HarmonicMotion) -> DriftTerms:
    r"""Attitude drift that system-level flexure adds under harmonic vibration.

    First order in ``beta``, second order in the vibration amplitudes.

    Parameters
    ----------
    beta : FlexureCoefficients
    motion : HarmonicMotion

    Returns
    -------
    DriftTerms
        ``gyro_output[j] = sum_i beta_ij mean(f_i w_i)`` (eqs. 28, 30) and
        ``noncommutativity = mean((Gamma_0 phi) x phi_dot)`` with
        ``Gamma_0 = Gamma(accel_mean)``; rad/s in body axes.
    """
    gyro = rectified_products(motion) @ beta.matrix()
    gamma0 = gamma_matrix(beta, motion.accel_mean)
    nc = _axial(gamma0 @ motion.rotvec_moments())
    return DriftTerms(gyro, nc)


def coning_rate(frequency_hz: float, eps_x: float, eps_y: float) -> float:
    """Coning drift ``nu eps_x eps_y / 2`` of eqs. (18)-(19), (27), rad/s."""
    return 0.5 * units.HZ_TO_RAD_PER_S * frequency_hz * eps_x * eps_y


def coning_amplitude_for_rate(rate: float, frequency_hz: float) -> float:
    """Cone angle ``eps = eps_x = eps_y`` whose coning drift is ``rate`` (rad/s)."""
    return float(np.sqrt(2.0 * abs(rate) / (units.HZ_TO_RAD_PER_S * frequency_hz)))


def constant_acceleration_drift(
    beta: FlexureCoefficients,
    f_b: NDArray[np.float64],
    frequency_hz: float,
    eps_x: float,
    eps_y: float,
) -> DriftTerms:
    r"""Eq. (28) with a constant specific force: coning drift seen by tilted axes.

    The gyro-output term is eq. (28)'s second term generalised,
    :math:`\Omega_c\,[\Gamma_{xz}, \Gamma_{yz}, 0]` with
    :math:`\Omega_c = \nu\varepsilon_x\varepsilon_y/2`; the attitude drift is
    :math:`\Omega_c\,[\Gamma_{xz}+\Gamma_{zx},\ \Gamma_{yz}+\Gamma_{zy},\ 0]`.
    With ``f`` along z only (the paper's case) the two agree.

    Parameters
    ----------
    beta : FlexureCoefficients
    f_b : array_like, shape (3,)
        Constant specific force, body axes, m/s^2.
    frequency_hz, eps_x, eps_y : float
        Coning of eq. (27): frequency in Hz, cone angles in rad.
    """
    motion = HarmonicMotion.coning(eps_x, eps_y, frequency_hz, accel_mean=f_b)
    return harmonic_flexure_drift(beta, motion)


def sinusoidal_acceleration_drift(
    beta: FlexureCoefficients,
    amplitude: NDArray[np.float64],
    phase: NDArray[np.float64],
    frequency_hz: float,
    eps_x: float,
    eps_y: float,
) -> DriftTerms:
    r"""Eq. (30): sinusoidal acceleration at the coning frequency rectifies.

    ``f_k = g_k sin(nu t + tau_k)`` (eq. 29) with the coning of eq. (27):

    .. math:: \bar\omega_{err} = \tfrac12\begin{bmatrix}
        -\beta_{yx} g_y\nu\varepsilon_y\cos\tau_y \\
        \beta_{xy} g_x\nu\varepsilon_x\sin\tau_x \\
        \beta_{xz} g_x\nu\varepsilon_x\sin\tau_x - \beta_{yz} g_y\nu\varepsilon_y\cos\tau_y
        \end{bmatrix}

    Parameters
    ----------
    amplitude, phase : array_like, shape (3,)
        ``g_k`` in m/s^2 and ``tau_k`` in rad.
    """
    motion = HarmonicMotion.coning(
        eps_x, eps_y, frequency_hz, accel_amplitude=amplitude, accel_phase=phase
    )
    return harmonic_flexure_drift(beta, motion)


def sensor_level_drift(
    amplitude: float,
    frequency_hz: float,
    eps: float,
    gamma_x: float,
    gamma_y: float,
    tau0: float,
    *,
    small_angle: bool = True,
) -> float:
    r"""Sensor-level flexure drift of the dithered (z) gyro, eq. (20).

    Dither ``alpha sin(nu t)`` about the bent axis ``[gamma_x, gamma_y, 1]``
    (eq. 12) of a block coning at the dither frequency with
    ``phi_ic = eps [sin(nu t + tau0), cos(nu t + tau0), 0]`` (rate eq. 18):

    .. math:: \dot\theta_z = \frac{\alpha\nu\varepsilon}{2}
              (\gamma_x\cos\tau_0 - \gamma_y\sin\tau_0).

    The paper's eq. (20) has the opposite sign because it transforms the block
    rate with :math:`I + [\phi\times]` (its eq. 17), which is
    :math:`C_f^c`; the rate into the dithered frame needs
    :math:`C_c^f = \exp(-[\phi\times])`.

    With ``small_angle=False`` the dither amplitude enters exactly:
    ``alpha / 2`` becomes ``J1(alpha') / sqrt(1 + gamma^2)`` with
    ``alpha' = alpha sqrt(1 + gamma^2)`` (the rectified part of
    ``sin(alpha' sin nu t)``), and the second-order change of the z-axis
    coning rate is included.

    Parameters
    ----------
    amplitude : float
        Dither amplitude ``alpha``, rad.
    frequency_hz : float
        Dither (and coning) frequency, Hz.
    eps : float
        Coning amplitude, rad.
    gamma_x, gamma_y : float
        Dither-axis bend, rad.
    tau0 : float
        Phase of the coning against the dither, rad.

    Returns
    -------
    float
        Drift of the z gyro, rad/s.
    """
    nu = units.HZ_TO_RAD_PER_S * frequency_hz
    bend = gamma_x * np.cos(tau0) - gamma_y * np.sin(tau0)
    if small_angle:
        return float(0.5 * amplitude * nu * eps * bend)  # eq. (20), sign per C_c^f
    g2 = gamma_x**2 + gamma_y**2
    a1 = amplitude * np.sqrt(1.0 + g2)
    rectified = nu * eps * float(j1(a1)) / np.sqrt(1.0 + g2) * bend
    z_rate = 0.5 * nu * eps**2
    return float(rectified - z_rate * (1.0 - float(j0(a1))) * g2 / (1.0 + g2))
