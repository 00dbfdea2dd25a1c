r"""Single-frequency vibration of an instrument block, as exact kinematics.

A :class:`HarmonicMotion` is angular and linear vibration at one frequency,
the motion behind every closed form of the source paper:

* attitude ``C_ab = exp([phi x])`` with the rotation vector
  :math:`\phi_k(t) = A_k \sin(\nu t + \psi_k)` per axis: with two axes in
  quadrature this is the coning of eqs. (18) and (27);
* specific force in body axes
  :math:`f_k(t) = a_k + g_k \sin(\nu t + \tau_k)`, eq. (29) plus a constant.

The body rate follows from eq. (9) with no small-angle approximation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flexobs.models import units
from flexobs.models.rotations import body_rate, rotvec_to_dcm

FloatArray = NDArray[np.float64]


def _vec(value: ArrayLike) -> FloatArray:
    v = np.asarray(value, dtype=float)
    if v.shape != (3,):
        v = np.broadcast_to(v, (3,)).copy()
    return v


@dataclass(frozen=True)
class HarmonicMotion:
    """Angular and linear vibration at one frequency.

    Parameters
    ----------
    frequency_hz : float
        Vibration frequency ``nu / 2 pi`` in Hz.
    rotvec_amplitude : array_like, shape (3,)
        ``A_k``, rotation-vector amplitude per body axis, rad.
    rotvec_phase : array_like, shape (3,)
        ``psi_k``, rad.
    accel_mean : array_like, shape (3,)
        ``a_k``, constant specific force in body axes, m/s^2.
    accel_amplitude : array_like, shape (3,)
        ``g_k``, m/s^2.
    accel_phase : array_like, shape (3,)
        ``tau_k``, rad.
    """

    frequency_hz: float
    rotvec_amplitude: FloatArray = field(default_factory=lambda: np.zeros(3))
    rotvec_phase: FloatArray = field(default_factory=lambda: np.zeros(3))
    accel_mean: FloatArray = field(default_factory=lambda: np.zeros(3))
    accel_amplitude: FloatArray = field(default_factory=lambda: np.zeros(3))
    accel_phase: FloatArray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        for name in (
            "rotvec_amplitude",
            "rotvec_phase",
            "accel_mean",
            "accel_amplitude",
            "accel_phase",
        ):
            object.__setattr__(self, name, _vec(getattr(self, name)))
        if not self.frequency_hz > 0.0:
            raise ValueError(f"frequency_hz must be positive, got {self.frequency_hz}")

    @classmethod
    def coning(
        cls,
        eps_x: float,
        eps_y: float,
        frequency_hz: float,
        *,
        phase: float = 0.0,
        accel_mean: ArrayLike = 0.0,
        accel_amplitude: ArrayLike = 0.0,
        accel_phase: ArrayLike = 0.0,
    ) -> HarmonicMotion:
        r"""Coning: ``phi = [eps_x sin(nu t + p), eps_y cos(nu t + p), 0]``.

        Its body rate is, to second order in the cone angles,
        :math:`[\nu\varepsilon_x\cos(\nu t+p),\,-\nu\varepsilon_y\sin(\nu t+p),\,
        \nu\varepsilon_x\varepsilon_y/2]`: eq. (27) for ``p = 0`` and eq. (18)
        (with ``eps_x = eps_y``) for ``p = tau_0``.
        """
        return cls(
            frequency_hz=frequency_hz,
            rotvec_amplitude=np.array([eps_x, eps_y, 0.0]),
            rotvec_phase=np.array([phase, phase + 0.5 * np.pi, 0.0]),
            accel_mean=_vec(accel_mean),
            accel_amplitude=_vec(accel_amplitude),
            accel_phase=_vec(accel_phase),
        )

    @property
    def omega(self) -> float:
        """Angular frequency ``nu`` in rad/s."""
        return units.HZ_TO_RAD_PER_S * self.frequency_hz

    @property
    def period(self) -> float:
        """Vibration period in s."""
        return 1.0 / self.frequency_hz

    def rotvec(self, t: ArrayLike) -> FloatArray:
        """Rotation vector of ``C_ab`` at times ``t``; shape ``(n, 3)``, rad."""
        t = np.asarray(t, dtype=float)
        return self.rotvec_amplitude * np.sin(self.omega * t[:, None] + self.rotvec_phase)

    def rotvec_rate(self, t: ArrayLike) -> FloatArray:
        """Time derivative of :meth:`rotvec`; shape ``(n, 3)``, rad/s."""
        t = np.asarray(t, dtype=float)
        return (self.omega * self.rotvec_amplitude) * np.cos(
            self.omega * t[:, None] + self.rotvec_phase
        )

    def dcm(self, t: ArrayLike) -> FloatArray:
        """Attitude ``C_ab`` at times ``t`` (eq. 7); shape ``(n, 3, 3)``."""
        return rotvec_to_dcm(self.rotvec(t))

    def body_rate(self, t: ArrayLike) -> FloatArray:
        """Exact body rate ``w_ab_b`` (eq. 9); shape ``(n, 3)``, rad/s."""
        return body_rate(self.rotvec(t), self.rotvec_rate(t))

    def specific_force(self, t: ArrayLike) -> FloatArray:
        """Specific force in body axes (eq. 29 plus the mean); shape ``(n, 3)``, m/s^2."""
        t = np.asarray(t, dtype=float)
        return self.accel_mean + self.accel_amplitude * np.sin(
            self.omega * t[:, None] + self.accel_phase
        )

    def rotvec_moments(self) -> FloatArray:
        r"""``P[a, b]``, the time mean of :math:`\phi_a\dot\phi_b`.

        :math:`P_{ab} = \tfrac12\nu A_a A_b\sin(\psi_a - \psi_b)`; shape (3, 3), rad^2/s.
        """
        A, psi = self.rotvec_amplitude, self.rotvec_phase
        return 0.5 * self.omega * np.outer(A, A) * np.sin(psi[:, None] - psi[None, :])
