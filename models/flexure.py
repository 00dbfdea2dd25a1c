r"""Gyro flexure: how acceleration bends sensing and dither axes.

System level (the source paper's eqs. 22-26). Specific force along body axis
``i`` tilts the sensing axis of gyro ``j`` toward ``i`` by
``gamma_ij = beta_ij * f_i``. To first order the triad measures

.. math:: \omega_f = (I + \Gamma(f))\,\omega_b,\qquad
          \Gamma_{ji} = \beta_{ij} f_i \;(i \ne j),\quad \Gamma_{jj} = 0,

so the error on axis ``j`` is :math:`\sum_{i\ne j}\beta_{ij} f_i \omega_i`,
bilinear in specific force and rate. The exact form keeps the rotations of
eqs. (22)-(24) and measures along unit sensing axes.

Sensor level (eqs. 10-17). The dither axis of a gyro bends by
``gamma = beta_f * a`` (eq. 10), so its dither rotation vector is
``alpha sin(nu t) [gamma_x, gamma_y, 1]`` (eq. 12) in that gyro's axes.

The six system-level coefficients are named ``beta_<acceleration
axis><sensing axis>`` and held in rad/(m/s^2); users give them in arcsec/g
(:data:`flexobs.models.units.ARCSEC_PER_G`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flexobs.models import units
from flexobs.models.rotations import body_rate, rotvec_to_dcm

FloatArray = NDArray[np.float64]

AXES: Final = "xyz"
BETA_NAMES: Final = ("beta_xy", "beta_xz", "beta_yx", "beta_yz", "beta_zx", "beta_zy")
"""The six system-level coefficients, ``beta_<acceleration axis><sensing axis>``."""

_INDEX: Final = {name: (AXES.index(name[5]), AXES.index(name[6])) for name in BETA_NAMES}


@dataclass(frozen=True)
class FlexureCoefficients:
    """The six system-level flexure coefficients ``beta_ij`` in rad/(m/s^2).

    ``beta_ij`` is the tilt of the sensing axis of gyro ``j`` toward body axis
    ``i`` per unit specific force along ``i``.
    """

    beta_xy: float = 0.0
    beta_xz: float = 0.0
    beta_yx: float = 0.0
    beta_yz: float = 0.0
    beta_zx: float = 0.0
    beta_zy: float = 0.0

    @classmethod
    def from_arcsec_per_g(
        cls, values: Mapping[str, float] | None = None, **kwargs: float
    ) -> FlexureCoefficients:
        """Build from coefficients in arcsec/g, by name.

        >>> FlexureCoefficients.from_arcsec_per_g(beta_yx=0.3).beta_yx  # doctest: +ELLIPSIS
        1.48...e-07
        """
        given = dict(values or {}, **kwargs)
        unknown = sorted(set(given) - set(BETA_NAMES))
        if unknown:
            raise ValueError(
                f"unknown flexure coefficient {unknown[0]!r}; expected one of "
                f"{', '.join(BETA_NAMES)}"
            )
        return cls(**{k: float(v) * units.ARCSEC_PER_G for k, v in given.items()})

    @classmethod
    def uniform_arcsec_per_g(cls, value: float) -> FlexureCoefficients:
        """All six coefficients equal, in arcsec/g."""
        return cls.from_arcsec_per_g({name: value for name in BETA_NAMES})

    @classmethod
    def from_matrix(cls, B: ArrayLike) -> FlexureCoefficients:
        """Inverse of :meth:`matrix`; the diagonal must be zero."""
        B = np.asarray(B, dtype=float)
        if B.shape != (3, 3) or np.any(np.diag(B) != 0.0):
            raise ValueError("flexure matrix must be 3x3 with a zero diagonal")
        return cls(**{name: float(B[i, j]) for name, (i, j) in _INDEX.items()})

    def matrix(self) -> FloatArray:
        """``B[i, j] = beta_ij`` (row: acceleration axis, column: sensing axis).

        With it the first-order rate error is ``(f * w) @ B``.
        """
        B = np.zeros((3, 3))
        for name, (i, j) in _INDEX.items():
            B[i, j] = getattr(self, name)
        return B

    def as_arcsec_per_g(self) -> dict[str, float]:
        """The coefficients by name, in arcsec/g."""
        return {name: getattr(self, name) / units.ARCSEC_PER_G for name in BETA_NAMES}


def flexure_angles(beta: FlexureCoefficients, f_b: ArrayLike) -> FloatArray:
    """Tilt angles ``gamma[..., i, j] = beta_ij * f_i`` (eq. 10, 22-24).

    Parameters
    ----------
    beta : FlexureCoefficients
    f_b : array_like, shape (..., 3)
        Specific force in body axes, m/s^2.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``gamma[..., i, j]``: tilt of sensing axis ``j`` toward ``i`` in rad.
    """
    f_b = np.asarray(f_b, dtype=float)
    return f_b[..., :, None] * beta.matrix()


def gamma_matrix(beta: FlexureCoefficients, f_b: ArrayLike) -> FloatArray:
    r"""First-order flexure matrix :math:`\Gamma` of eq. (26): ``C_v^f = I + Gamma``.

    ``Gamma[..., j, i] = beta_ij * f_i``.

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    return np.swapaxes(flexure_angles(beta, f_b), -1, -2)


def sensed_rate_first_order(
    beta: FlexureCoefficients, f_b: ArrayLike, w_b: ArrayLike
) -> FloatArray:
    """Rates measured by the flexed triad to first order, eqs. (25)-(26).

    ``w_f = w_b + (f_b * w_b) @ B``: the error on axis ``j`` is
    ``sum_i beta_ij f_i w_i``.

    Parameters
    ----------
    beta : FlexureCoefficients
    f_b : array_like, shape (..., 3)
        Specific force in body axes, m/s^2.
    w_b : array_like, shape (..., 3)
        Body rate in rad/s.

    Returns
    -------
    ndarray, shape (..., 3)
    """
    f_b = np.asarray(f_b, dtype=float)
    w_b = np.asarray(w_b, dtype=float)
    return w_b + (f_b * w_b) @ beta.matrix()


def sensing_axes_exact(beta: FlexureCoefficients, f_b: ArrayLike) -> FloatArray:
    """Unit sensing axes of the flexed triad from the rotations of eqs. (22)-(24).

    The product ``M = M_z M_y M_x`` of the printed matrices (acceleration along
    x bends y and z, then y bends x and z, then z bends x and y) has rows that
    are the sensing axes; its rows are unit only to first order in ``gamma``
    (the eq. 23 and 24 rows combine already tilted, non-orthogonal axes), so
    each row is normalized: a gyro measures the rate along a unit axis.

    Parameters
    ----------
    beta : FlexureCoefficients
    f_b : array_like, shape (..., 3)

    Returns
    -------
    ndarray, shape (..., 3, 3)
        Row ``j`` is the sensing axis of gyro ``j`` in body coordinates.
    """
    f_b = np.asarray(f_b, dtype=float)
    B = beta.matrix()
    sc = {}
    for name, (i, j) in _INDEX.items():
        g = B[i, j] * f_b[..., i]
        sc[name[5:]] = (np.sin(g), np.cos(g))
    (s_xy, c_xy), (s_xz, c_xz) = sc["xy"], sc["xz"]
    (s_yx, c_yx), (s_yz, c_yz) = sc["yx"], sc["yz"]
    (s_zx, c_zx), (s_zy, c_zy) = sc["zx"], sc["zy"]
    zero = np.zeros_like(s_xy)
    # rows of My @ Mx: eq. (23) applied to the axes of eq. (22)
    r0 = (c_yx + s_yx * s_xy, s_yx * c_xy, zero)
    r1 = (s_xy, c_xy, zero)
    r2 = (s_yz * s_xy + c_yz * s_xz, s_yz * c_xy, c_yz * c_xz)
    # eq. (24): z acceleration bends the x and y axes toward z
    rows = (
        tuple(c_zx * a + s_zx * b for a, b in zip(r0, r2, strict=True)),
        tuple(c_zy * a + s_zy * b for a, b in zip(r1, r2, strict=True)),
        r2,
    )
    m = np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)
    return m / np.linalg.norm(m, axis=-1, keepdims=True)


def sensed_rate_exact(beta: FlexureCoefficients, f_b: ArrayLike, w_b: ArrayLike) -> FloatArray:
    """Rates measured along the exact sensing axes of :func:`sensing_axes_exact`.

    Returns
    -------
    ndarray, shape (..., 3)
    """
    axes = sensing_axes_exact(beta, f_b)
    return np.einsum("...ji,...i->...j", axes, np.asarray(w_b, dtype=float))


def dither_rotvec(
    t: ArrayLike, amplitude: float, frequency_hz: float, gamma_x: ArrayLike, gamma_y: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    r"""Dither rotation vector about a bent axis and its rate, eq. (12).

    :math:`\phi = \alpha\sin(\nu t)\,[\gamma_x, \gamma_y, 1]` in the axes of
    the dithered gyro (sensing axis z), with :math:`\nu = 2\pi` ``frequency_hz``.

    Parameters
    ----------
    t : array_like, shape (n,)
        Time in s.
    amplitude : float
        Dither amplitude ``alpha`` in rad.
    frequency_hz : float
        Dither frequency in Hz.
    gamma_x, gamma_y : array_like, scalar or shape (n,)
        Dither-axis bend toward x and y in rad (eq. 10: ``beta_f * a``).

    Returns
    -------
    phi, phi_dot : ndarray, shape (n, 3)
        Rotation vector (rad) and its time derivative (rad/s).
    """
    t = np.asarray(t, dtype=float)
    nu = units.HZ_TO_RAD_PER_S * frequency_hz
    axis = np.stack(
        np.broadcast_arrays(
            np.asarray(gamma_x, float), np.asarray(gamma_y, float), np.ones_like(t)
        ),
        axis=-1,
    )
    s = amplitude * np.sin(nu * t)
    ds = amplitude * nu * np.cos(nu * t)
    return s[:, None] * axis, ds[:, None] * axis  # eq. (12), (13) when gamma is constant


def dither_bend(beta_f: float, f_b: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Bend of the z gyro's dither axis toward x and y, eq. (10): ``gamma = beta_f * a``.

    Parameters
    ----------
    beta_f : float
        Dither-axis flexure constant, rad/(m/s^2).
    f_b : array_like, shape (..., 3)
        Specific force in the gyro's axes, m/s^2; only x and y bend the axis.

    Returns
    -------
    gamma_x, gamma_y : ndarray, shape (...)
    """
    f_b = np.asarray(f_b, dtype=float)
    return beta_f * f_b[..., 0], beta_f * f_b[..., 1]


def dithered_frame_rate(w_ic_c: ArrayLike, phi_cf: ArrayLike, phi_cf_dot: ArrayLike) -> FloatArray:
    """Rate of the dithered frame ``f`` in its own axes, eq. (11).

    ``w_if_f = C_fc w_ic_c + w_cf_f``: the block rate turned into the dithered
    frame by ``C_fc = exp(-[phi x])`` (not the ``I + [phi x]`` of eq. 17,
    which is ``C_cf``), plus the dither rate of eq. (9).

    Parameters
    ----------
    w_ic_c : array_like, shape (n, 3)
        Block rate, rad/s.
    phi_cf, phi_cf_dot : array_like, shape (n, 3)
        Dither rotation vector of ``C_cf`` and its rate (:func:`dither_rotvec`).

    Returns
    -------
    ndarray, shape (n, 3), rad/s
    """
    C_fc = np.swapaxes(rotvec_to_dcm(phi_cf), -1, -2)
    w_cf_f = body_rate(phi_cf, phi_cf_dot)
    return np.einsum("...ij,...j->...i", C_fc, np.asarray(w_ic_c, dtype=float)) + w_cf_f
