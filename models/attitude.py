r"""Strapdown attitude integration from gyro increments, with coning compensation.

The attitude ``C_ab`` of a body ``b`` is advanced once per update interval of
``N`` gyro samples by ``C <- C exp([phi x])``, where the update rotation vector
``phi`` is formed from the angle increments ``dtheta_1 .. dtheta_N`` of the
interval by an N-sample coning algorithm,

.. math:: \phi = \sum_k \Delta\theta_k + \sum_{i<j} k_{ij}\,\Delta\theta_i\times\Delta\theta_j,

with coefficients chosen so that the classical-coning error of
:func:`coning_residual` vanishes through order :math:`\lambda^{2N-2}`
(``lambda`` the coning phase per sample), leaving :math:`O(\lambda^{2N})`.
Classical coning fixes only the sum of ``k_ij`` per sample separation
``j - i`` (two samples: 2/3; three: 27/20, 9/20; four: 214/105, 92/105,
54/105); it is shared equally among the pairs of one separation, which for
two and three samples gives the familiar 2/3 and 27/40, 9/20. The
``"one-plus-previous"`` algorithm uses one sample per update and the previous
one: :math:`\phi = \Delta\theta_k + \tfrac{1}{12}\Delta\theta_{k-1}\times\Delta\theta_k`.

:func:`coning_residual` is the closed-form drift each algorithm leaves under
classical coning, against which the integration is tested.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flexobs.models.rotations import cross, quat_cumprod, rotvec_to_quat

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ConingAlgorithm:
    """An attitude algorithm: samples per update and its cross-product terms.

    ``terms`` holds ``(i, j, k_ij)`` with sample indices counted from the first
    sample of the update interval; ``i = -1`` is the last sample of the
    previous interval.
    """

    name: str
    samples: int
    terms: tuple[tuple[int, int, float], ...]

    def separation_sums(self) -> dict[int, float]:
        """Sum of ``k_ij`` per sample separation ``j - i`` (what classical coning sees)."""
        out: dict[int, float] = {}
        for i, j, k in self.terms:
            out[j - i] = out.get(j - i, 0.0) + k
        return out


CONING_ALGORITHMS: Final = {
    a.name: a
    for a in (
        ConingAlgorithm("one-sample", 1, ()),
        ConingAlgorithm("one-plus-previous", 1, ((-1, 0, 1 / 12),)),
        ConingAlgorithm("two-sample", 2, ((0, 1, 2 / 3),)),
        ConingAlgorithm("three-sample", 3, ((0, 1, 27 / 40), (1, 2, 27 / 40), (0, 2, 9 / 20))),
        ConingAlgorithm(
            "four-sample",
            4,
            (
                (0, 1, 214 / 315),
                (1, 2, 214 / 315),
                (2, 3, 214 / 315),
                (0, 2, 46 / 105),
                (1, 3, 46 / 105),
                (0, 3, 54 / 105),
            ),
        ),
    )
}
"""The coning algorithms by name."""


def get_algorithm(name: str) -> ConingAlgorithm:
    """Look up a coning algorithm by name, with a clear error for a wrong one."""
    try:
        return CONING_ALGORITHMS[name]
    except KeyError:
        raise ValueError(
            f"unknown coning algorithm {name!r}; expected one of {', '.join(CONING_ALGORITHMS)}"
        ) from None


def update_rotvecs(
    dtheta: ArrayLike, algorithm: ConingAlgorithm, previous: ArrayLike | None = None
) -> FloatArray:
    """Update rotation vectors from gyro angle increments.

    Parameters
    ----------
    dtheta : array_like, shape (n, 3)
        Angle increments in rad; ``n`` a multiple of ``algorithm.samples``.
    algorithm : ConingAlgorithm
    previous : array_like, shape (3,), optional
        The increment before ``dtheta[0]`` (for algorithms that use it);
        zero when omitted.

    Returns
    -------
    ndarray, shape (n // N, 3)
    """
    d = np.asarray(dtheta, dtype=float)
    n_per = algorithm.samples
    if d.shape[0] % n_per:
        raise ValueError(f"{d.shape[0]} increments are not a multiple of {n_per}")
    blocks = d.reshape(-1, n_per, 3)
    phi = blocks.sum(axis=1)
    for i, j, k in algorithm.terms:
        if i >= 0:
            phi += k * cross(blocks[:, i], blocks[:, j])
        else:
            prev = np.empty_like(blocks[:, -1])
            prev[1:] = blocks[:-1, -1]
            prev[0] = 0.0 if previous is None else np.asarray(previous, dtype=float)
            phi += k * cross(prev, blocks[:, j])
    return phi


def integrate_attitude(
    dtheta: ArrayLike,
    algorithm: ConingAlgorithm,
    q0: ArrayLike | None = None,
    previous: ArrayLike | None = None,
) -> FloatArray:
    """Attitude quaternions at the end of every update interval.

    Parameters
    ----------
    dtheta : array_like, shape (n, 3)
        Gyro angle increments in rad.
    algorithm : ConingAlgorithm
    q0 : array_like, shape (4,), optional
        Attitude at the start (scalar-last); identity when omitted.
    previous : array_like, shape (3,), optional
        The increment before ``dtheta[0]``.

    Returns
    -------
    ndarray, shape (n // N, 4)
    """
    phi = update_rotvecs(dtheta, algorithm, previous)
    return quat_cumprod(rotvec_to_quat(phi), q0)


def coning_residual(algorithm: ConingAlgorithm, phase_per_sample: ArrayLike) -> FloatArray:
    r"""Drift an algorithm leaves under classical coning, per unit coning rate.

    For a body rate whose transverse part rotates at angular frequency
    ``nu`` with the mean rate ``Omega_c`` along the cone axis, the computed
    attitude drifts about that axis at ``Omega_c * R(lambda)`` with
    ``lambda = nu h`` (``h`` the sample interval), ``Lambda = N lambda`` and

    .. math:: R(\lambda) = 1 - \frac{\sin\Lambda}{\Lambda}
              - \frac{8}{\Lambda}\sin^2\frac{\lambda}{2}
                \sum_{i<j} k_{ij}\sin\bigl((j-i)\lambda\bigr).

    Derivation: the true update rotation vector exceeds the summed increments
    by :math:`\tfrac12\int\alpha\times\omega\,dt = -\Omega_c(T - \sin\Lambda/\nu)`
    along the axis (Bortz, second order), and two increments ``m`` samples apart
    have the cross product :math:`-(8\Omega_c/\nu)\sin^2(\lambda/2)\sin(m\lambda)`.
    Exact in ``lambda``, second order in the cone angle. For ``"two-sample"``
    it expands to :math:`\lambda^4/30`.

    Parameters
    ----------
    algorithm : ConingAlgorithm
    phase_per_sample : array_like
        ``lambda = 2 pi f_coning / f_sample`` in rad.

    Returns
    -------
    ndarray
        ``R(lambda)``, dimensionless; multiply by the coning rate.
    """
    lam = np.asarray(phase_per_sample, dtype=float)
    big = lam * algorithm.samples
    cross = sum(
        (k * np.sin(m * lam) for m, k in algorithm.separation_sums().items()),
        start=np.zeros_like(lam),
    )
    return 1.0 - np.sin(big) / big - 8.0 / big * np.sin(0.5 * lam) ** 2 * cross
