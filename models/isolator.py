r"""An instrument block on elastic isolators: how base vibration becomes block motion.

The block is a rigid body (mass ``m``, principal inertias ``J``) on isolators
whose stiffness acts at the elastic centre; its centre of gravity sits
``cg_offset`` from that centre. With the generalised coordinates
``q = [u, theta]`` (translation of the centre of gravity and small rotation,
isolator axes), the elastic centre moves by ``T q`` with
``T = [[I, [c x]], [0, I]]`` (``c`` the CG offset, because a point at ``-c``
from the CG moves ``u + theta x (-c)``), so

.. math:: M\ddot q + T^\top K^*(T q - q_b) = 0,\qquad
          K^* = K(1 + i\omega\beta),

with ``q_b = [x_b, 0]`` the base translation and stiffness-proportional
damping ``beta = 2 zeta / omega_ref``. A CG offset from the elastic centre
couples translation into rotation: these are the rocking modes that make
linear and angular vibration of the block correlated, with the phase the
dynamics give. The sensor axes may be turned against the isolator's principal
axes (``mounting``), which spreads the rocking into same-axis products
``f_i w_i`` that drive flexure.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flexobs.models.rotations import rotvec_to_dcm, skew

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]


def _vec3(x: ArrayLike) -> FloatArray:
    return np.broadcast_to(np.asarray(x, dtype=float), (3,)).copy()


@dataclass(frozen=True)
class Isolator:
    """Rigid instrument block on isolators.

    Parameters
    ----------
    mass : float
        kg.
    inertia : array_like, shape (3,)
        Principal moments of inertia about the CG, kg m^2 (isolator axes).
    translation_hz : array_like, shape (3,)
        Natural frequency of each translation alone, Hz: stiffness
        ``m (2 pi f)^2`` along that isolator axis.
    rotation_hz : array_like, shape (3,)
        Natural frequency of each rotation alone about the elastic centre, Hz:
        rotational stiffness ``J (2 pi f)^2``.
    damping_ratio : float
        Modal damping ratio at the mean translation frequency.
    cg_offset : array_like, shape (3,)
        Centre of gravity from the elastic centre, m, isolator axes.
    imu_offset : array_like, shape (3,)
        IMU from the centre of gravity, m, isolator axes.
    mounting : array_like, shape (3,)
        Rotation vector of ``C_bi``, the isolator axes in body (sensor) axes, rad.
    """

    mass: float = 10.0
    inertia: FloatArray = field(default_factory=lambda: np.array([0.05, 0.06, 0.07]))
    translation_hz: FloatArray = field(default_factory=lambda: np.array([55.0, 60.0, 70.0]))
    rotation_hz: FloatArray = field(default_factory=lambda: np.array([85.0, 90.0, 100.0]))
    damping_ratio: float = 0.08
    cg_offset: FloatArray = field(default_factory=lambda: np.array([0.002, -0.0015, -0.015]))
    imu_offset: FloatArray = field(default_factory=lambda: np.zeros(3))
    mounting: FloatArray = field(default_factory=lambda: np.array([0.02, -0.015, np.pi / 4]))

    def __post_init__(self) -> None:
        for name in (
            "inertia",
            "translation_hz",
            "rotation_hz",
            "cg_offset",
            "imu_offset",
            "mounting",
        ):
            object.__setattr__(self, name, _vec3(getattr(self, name)))
        if not self.mass > 0 or np.any(self.inertia <= 0):
            raise ValueError("isolator mass and inertias must be positive")
        if np.any(self.translation_hz <= 0) or np.any(self.rotation_hz <= 0):
            raise ValueError("isolator frequencies must be positive")
        if not 0 <= self.damping_ratio < 1:
            raise ValueError("isolator damping ratio must be in [0, 1)")

    def _matrices(self) -> tuple[FloatArray, FloatArray, FloatArray, float]:
        M = np.diag(np.concatenate([np.full(3, self.mass), self.inertia]))
        k_t = self.mass * (2 * np.pi * self.translation_hz) ** 2
        k_r = self.inertia * (2 * np.pi * self.rotation_hz) ** 2
        K = np.diag(np.concatenate([k_t, k_r]))
        T = np.eye(6)
        T[:3, 3:] = skew(self.cg_offset)
        beta = 2 * self.damping_ratio / (2 * np.pi * float(np.mean(self.translation_hz)))
        return M, K, T, beta

    def response(self, frequency_hz: ArrayLike) -> ComplexArray:
        """Block motion per unit base acceleration, body axes.

        Parameters
        ----------
        frequency_hz : array_like, shape (nf,)
            Positive frequencies.

        Returns
        -------
        ndarray, shape (nf, 6, 3), complex
            Rows 0-2: displacement of the IMU point (m per m/s^2); rows 3-5:
            rotation vector of the block (rad per m/s^2); columns: base
            acceleration along body x, y, z.
        """
        f = np.atleast_1d(np.asarray(frequency_hz, dtype=float))
        w = 2 * np.pi * f
        M, K, T, beta = self._matrices()
        C_bi = rotvec_to_dcm(self.mounting)
        Kc = K[None] * (1 + 1j * w[:, None, None] * beta)
        Z = -(w**2)[:, None, None] * M + T.T @ Kc @ T
        # base translation x_b = A_b / (-w^2) drives the springs at the elastic centre
        drive = T.T @ Kc[:, :, :3] @ C_bi.T  # (nf, 6, 3) per unit base displacement (body)
        q = np.linalg.solve(Z, drive) / (-(w**2))[:, None, None]
        u, theta = q[:, :3], q[:, 3:]
        imu = u - skew(self.imu_offset) @ theta  # u + theta x r_imu
        return np.concatenate([C_bi @ imu, C_bi @ theta], axis=1)


def rectified_products(
    isolator: Isolator, frequency_hz: ArrayLike, base_psd: ArrayLike
) -> FloatArray:
    r"""Mean same-axis products ``E[f_i w_i]`` of the block under random base vibration.

    For base acceleration along body axis ``j`` with one-sided PSD ``S_j(f)``
    (independent axes), the block's IMU acceleration is ``a = -w^2 u`` and its
    rate ``w = i w theta`` (:meth:`Isolator.response`), so

    .. math:: E[a_i \omega_i] = \sum_j \int_0^\infty
              \mathrm{Re}\bigl(a_{ij}(f)\,\overline{\omega_{ij}(f)}\bigr) S_j(f)\,df .

    These are the rectified products that drive flexure (``docs/physics.md``);
    the block's rotation of the steady specific force and its coning rate add
    terms smaller by the rotation per unit acceleration (about 1e-4 here),
    which are left out.

    Parameters
    ----------
    isolator : Isolator
    frequency_hz : array_like, shape (nf,)
        Increasing positive frequencies, Hz, fine enough for the isolator's modes.
    base_psd : array_like, shape (nf, 3)
        Base-acceleration PSD per body axis at those frequencies, (m/s^2)^2/Hz.

    Returns
    -------
    ndarray, shape (3,)
        ``E[f_i w_i]``, (m/s^2)(rad/s).
    """
    f = np.asarray(frequency_hz, dtype=float)
    S = np.asarray(base_psd, dtype=float)
    w = 2 * np.pi * f
    R = isolator.response(f)  # (nf, 6, 3)
    a = -(w**2)[:, None, None] * R[:, :3]
    rate = 1j * w[:, None, None] * R[:, 3:]
    density = np.einsum("fij,fj->fi", np.real(a * np.conj(rate)), S)
    out: FloatArray = np.trapezoid(density, f, axis=0)
    return out


def motion_covariance(
    isolator: Isolator, frequency_hz: ArrayLike, base_psd: ArrayLike, derivative: int
) -> FloatArray:
    r"""Covariance of the IMU point's velocity or acceleration under random base vibration.

    With ``x_ij(f) = (i w)^d u_ij(f)`` the ``d``-th derivative of the IMU point's
    displacement along body axis ``i`` per unit base acceleration along ``j``
    (:meth:`Isolator.response`) and independent base axes of one-sided PSD ``S_j``,

    .. math:: E[x_i x_k] = \sum_j \int_0^\infty
              \mathrm{Re}\bigl(x_{ij}(f)\,\overline{x_{kj}(f)}\bigr) S_j(f)\,df .

    ``derivative`` 1 gives the block's vibration velocity, (m/s)^2, which a GNSS antenna
    on the airframe does not see; 2 its acceleration, (m/s^2)^2, the fluctuation of the
    specific force that the accelerometers' rectification ``K2 f_j^2`` and
    cross-coupling ``K_ip f_i f_p`` take as a mean (``docs/estimation.md``).

    Parameters
    ----------
    isolator : Isolator
    frequency_hz : array_like, shape (nf,)
        Increasing positive frequencies, Hz, fine enough for the isolator's modes.
    base_psd : array_like, shape (nf, 3)
        Base-acceleration PSD per body axis at those frequencies, (m/s^2)^2/Hz.
    derivative : int
        1 (velocity) or 2 (acceleration).

    Returns
    -------
    ndarray, shape (3, 3)
    """
    if derivative not in (1, 2):
        raise ValueError(f"derivative must be 1 or 2, not {derivative!r}")
    f = np.asarray(frequency_hz, dtype=float)
    S = np.asarray(base_psd, dtype=float)
    x = (1j * 2 * np.pi * f)[:, None, None] ** derivative * isolator.response(f)[:, :3]
    density = np.einsum("fij,fkj,fj->fik", x, np.conj(x), S).real
    out: FloatArray = np.trapezoid(density, f, axis=0)
    return 0.5 * (out + out.T)
