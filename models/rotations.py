r"""Rotations, vectorized over time.

Conventions (see ``docs/conventions.md``):

* A direction-cosine matrix ``C_ab`` maps coordinates in frame ``b`` to
  coordinates in frame ``a``: ``v_a = C_ab @ v_b``.
* A rotation vector ``phi`` gives ``C = exp([phi x])``, the closed form of the
  source paper's eq. (7). ``C_ab`` built from ``phi`` turns the axes of ``a``
  into the axes of ``b``; for a body frame ``b`` moving against a reference
  ``a`` the body rate obeys ``dC_ab/dt = C_ab [w_ab_b x]``.
* Quaternions are Hamilton, stored scalar-last ``(x, y, z, w)`` as in
  :class:`scipy.spatial.transform.Rotation`; ``q_ac = q_ab * q_bc`` composes like
  ``C_ac = C_ab @ C_bc``.

Every function takes arrays whose last axis (or last two axes) hold the vector
(or matrix), so a time series of shape ``(n, 3)`` is processed in one call.
The trigonometric coefficients of eqs. (7)-(9) have removable singularities at
zero angle; below :data:`SERIES_ANGLE` they are evaluated from their Taylor
series, whose truncation error there is below 1e-16.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

SERIES_ANGLE: Final = 0.1
"""Angle in rad below which the coefficients of eqs. (7)-(9) use their series."""


HALF_ANGLE_SERIES: Final = (0.5, -1 / 48, 1 / 3840, -1 / 645120, 1 / 185794560)
"""Coefficients of ``phi^0, phi^2, ...`` in the series of ``sin(phi / 2) / phi``, the vector
part of :func:`rotvec_to_quat`."""


def _angle(phi: FloatArray) -> FloatArray:
    return np.sqrt(dot(phi, phi))


def _coefficient(
    angle: FloatArray,
    exact: Callable[[FloatArray], FloatArray],
    series: tuple[float, ...],
) -> FloatArray:
    """Evaluate ``exact(angle)`` or, below :data:`SERIES_ANGLE`, its even series.

    ``series`` holds the coefficients of ``angle**0, angle**2, angle**4, ...``.
    """

    def horner(a2: FloatArray) -> FloatArray:
        acc = np.full_like(a2, series[-1])
        for c in reversed(series[:-1]):
            acc *= a2
            acc += c
        return acc

    small = angle < SERIES_ANGLE
    if small.all():
        return horner(angle * angle)
    out = np.asarray(exact(np.where(small, 1.0, angle)), dtype=float)
    if small.any():
        out[small] = horner(angle[small] ** 2)
    return out


def sin_over_angle(angle: ArrayLike) -> FloatArray:
    r""":math:`\sin\phi / \phi`, the first coefficient of eq. (7)."""
    a = np.asarray(angle, dtype=float)
    return _coefficient(a, lambda x: np.sin(x) / x, (1.0, -1 / 6, 1 / 120, -1 / 5040, 1 / 362880))


def one_minus_cos_over_angle2(angle: ArrayLike) -> FloatArray:
    r""":math:`(1 - \cos\phi) / \phi^2`, the second coefficient of eq. (7)."""
    a = np.asarray(angle, dtype=float)
    return _coefficient(
        a,
        lambda x: 2.0 * np.sin(0.5 * x) ** 2 / x**2,
        (0.5, -1 / 24, 1 / 720, -1 / 40320, 1 / 3628800),
    )


def one_minus_sinc_over_angle2(angle: ArrayLike) -> FloatArray:
    r""":math:`(1 - \sin\phi/\phi) / \phi^2`, the last coefficient of eq. (9)."""
    a = np.asarray(angle, dtype=float)
    return _coefficient(
        a,
        lambda x: (1.0 - np.sin(x) / x) / x**2,
        (1 / 6, -1 / 120, 1 / 5040, -1 / 362880, 1 / 39916800),
    )


def bortz_coefficient(angle: ArrayLike) -> FloatArray:
    r""":math:`\phi^{-2}\,(1 - \phi\sin\phi / (2(1-\cos\phi)))`, the last coefficient of eq. (8).

    Equal to :math:`(1 - (\phi/2)\cot(\phi/2))/\phi^2`.
    """
    a = np.asarray(angle, dtype=float)
    return _coefficient(
        a,
        lambda x: (1.0 - 0.5 * x / np.tan(0.5 * x)) / x**2,
        (1 / 12, 1 / 720, 1 / 30240, 1 / 1209600, 1 / 47900160),
    )


def cross(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Cross product over the last axis, shape ``(..., 3)``; faster than :func:`numpy.cross`."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    np.multiply(a1, b2, out=out[..., 0])
    out[..., 0] -= a2 * b1
    np.multiply(a2, b0, out=out[..., 1])
    out[..., 1] -= a0 * b2
    np.multiply(a0, b1, out=out[..., 2])
    out[..., 2] -= a1 * b0
    return out


def dot(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Dot product over the last axis."""
    return np.einsum("...i,...i->...", np.asarray(a, dtype=float), np.asarray(b, dtype=float))


def skew(v: ArrayLike) -> FloatArray:
    """Cross-product matrix ``[v x]``: ``skew(v) @ u == cross(v, u)``.

    Parameters
    ----------
    v : array_like, shape (..., 3)

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    v = np.asarray(v, dtype=float)
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def rotvec_to_dcm(phi: ArrayLike) -> FloatArray:
    r"""Direction-cosine matrix of a rotation vector, eq. (7).

    :math:`C = I + \frac{\sin\phi}{\phi}[\phi\times]
    + \frac{1-\cos\phi}{\phi^2}[\phi\times]^2`.

    Parameters
    ----------
    phi : array_like, shape (..., 3)
        Rotation vectors in rad.

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    phi = np.asarray(phi, dtype=float)
    angle2 = dot(phi, phi)
    angle = np.sqrt(angle2)
    a = sin_over_angle(angle)
    b = one_minus_cos_over_angle2(angle)
    x, y, z = phi[..., 0], phi[..., 1], phi[..., 2]
    # eq. (7) with [phi x]^2 = phi phi^T - |phi|^2 I
    out = np.empty((*phi.shape[:-1], 3, 3))
    diag = 1.0 - b * angle2
    out[..., 0, 0] = diag + b * x * x
    out[..., 1, 1] = diag + b * y * y
    out[..., 2, 2] = diag + b * z * z
    bxy, bxz, byz = b * x * y, b * x * z, b * y * z
    ax, ay, az = a * x, a * y, a * z
    out[..., 0, 1] = bxy - az
    out[..., 1, 0] = bxy + az
    out[..., 0, 2] = bxz + ay
    out[..., 2, 0] = bxz - ay
    out[..., 1, 2] = byz - ax
    out[..., 2, 1] = byz + ax
    return out


def rotvec_to_quat(phi: ArrayLike) -> FloatArray:
    """Quaternion (scalar-last) of a rotation vector.

    Parameters
    ----------
    phi : array_like, shape (..., 3)

    Returns
    -------
    ndarray, shape (..., 4)
        ``(sin(|phi|/2) phi/|phi|, cos(|phi|/2))``.
    """
    phi = np.asarray(phi, dtype=float)
    angle = _angle(phi)
    half = _coefficient(
        angle,
        lambda x: np.sin(0.5 * x) / x,
        HALF_ANGLE_SERIES,
    )
    out = np.empty((*phi.shape[:-1], 4))
    out[..., :3] = half[..., None] * phi
    out[..., 3] = np.cos(0.5 * angle)
    return out


def quat_to_rotvec(q: ArrayLike) -> FloatArray:
    """Rotation vector of a quaternion (scalar-last), angle in ``[0, pi]``.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Quaternions; they need not be exactly unit.

    Returns
    -------
    ndarray, shape (..., 3)
    """
    q = np.asarray(q, dtype=float)
    sign = np.where(q[..., 3] < 0.0, -1.0, 1.0)[..., None]
    v = q[..., :3] * sign
    w = q[..., 3] * sign[..., 0]
    s = _angle(v)
    # 2 atan2(s, w) / s, with its series in s/w where s is tiny
    small = s < 1e-6 * np.maximum(w, 1e-300)
    factor = np.empty_like(s)
    ws = w[small]
    ratio2 = (s[small] / ws) ** 2
    factor[small] = 2.0 / ws * (1.0 - ratio2 / 3.0)
    big = ~small
    factor[big] = 2.0 * np.arctan2(s[big], w[big]) / s[big]
    return factor[..., None] * v


def quat_multiply(p: ArrayLike, q: ArrayLike) -> FloatArray:
    """Hamilton product ``p * q`` of scalar-last quaternions (broadcasting).

    Parameters
    ----------
    p, q : array_like, shape (..., 4)

    Returns
    -------
    ndarray, shape (..., 4)
    """
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    px, py, pz, pw = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qx, qy, qz, qw = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        (
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
            pw * qw - px * qx - py * qy - pz * qz,
        ),
        axis=-1,
    )


def quat_rotate(q: ArrayLike, v: ArrayLike) -> FloatArray:
    """``C(q) @ v`` for unit quaternions (scalar-last) without forming the matrix.

    Parameters
    ----------
    q : array_like, shape (..., 4)
    v : array_like, shape (..., 3)

    Returns
    -------
    ndarray, shape (..., 3)
    """
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    r = q[..., :3]
    t = 2.0 * cross(r, v)
    return v + q[..., 3:4] * t + cross(r, t)


def quat_conjugate(q: ArrayLike) -> FloatArray:
    """Conjugate (the inverse of a unit quaternion), scalar-last."""
    q = np.array(q, dtype=float)
    q[..., :3] *= -1.0
    return q


def quat_to_dcm(q: ArrayLike) -> FloatArray:
    """Direction-cosine matrix of a unit quaternion (scalar-last).

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    q = np.asarray(q, dtype=float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty((*q.shape[:-1], 3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - z * w)
    out[..., 0, 2] = 2 * (x * z + y * w)
    out[..., 1, 0] = 2 * (x * y + z * w)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - x * w)
    out[..., 2, 0] = 2 * (x * z - y * w)
    out[..., 2, 1] = 2 * (y * z + x * w)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def dcm_to_quat(C: ArrayLike) -> FloatArray:
    """Unit quaternion (scalar-last, ``w >= 0``) of a direction-cosine matrix.

    Shepperd's method: the largest of ``w, x, y, z`` is found from the trace
    and diagonal first, so no division by a small number occurs.

    Parameters
    ----------
    C : array_like, shape (..., 3, 3)

    Returns
    -------
    ndarray, shape (..., 4)
    """
    C = np.asarray(C, dtype=float)
    shape = C.shape[:-2]
    m = C.reshape(-1, 3, 3)
    tr = np.trace(m, axis1=1, axis2=2)
    diag = np.stack((m[:, 0, 0], m[:, 1, 1], m[:, 2, 2], tr), axis=1)
    choice = np.argmax(diag, axis=1)
    q = np.empty((m.shape[0], 4))
    # case w largest
    i = choice == 3
    s = 2.0 * np.sqrt(1.0 + tr[i])
    q[i, 3] = 0.25 * s
    q[i, 0] = (m[i, 2, 1] - m[i, 1, 2]) / s
    q[i, 1] = (m[i, 0, 2] - m[i, 2, 0]) / s
    q[i, 2] = (m[i, 1, 0] - m[i, 0, 1]) / s
    for k in range(3):
        i = choice == k
        j, l = (k + 1) % 3, (k + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, k, k] - m[i, j, j] - m[i, l, l])
        q[i, k] = 0.25 * s
        q[i, 3] = (m[i, l, j] - m[i, j, l]) / s
        q[i, j] = (m[i, j, k] + m[i, k, j]) / s
        q[i, l] = (m[i, l, k] + m[i, k, l]) / s
    q *= np.where(q[:, 3] < 0.0, -1.0, 1.0)[:, None]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(*shape, 4)


def dcm_to_rotvec(C: ArrayLike) -> FloatArray:
    """Rotation vector of a direction-cosine matrix, the inverse of eq. (7).

    Returns
    -------
    ndarray, shape (..., 3)
    """
    return quat_to_rotvec(dcm_to_quat(C))


def rotvec_rate(phi: ArrayLike, w: ArrayLike) -> FloatArray:
    r"""Rotation-vector rate from body rate, eq. (8) (Bortz).

    :math:`\dot\phi = \omega + \tfrac12\,\phi\times\omega
    + \frac{1}{\phi^2}\bigl(1 - \frac{\phi\sin\phi}{2(1-\cos\phi)}\bigr)
    \phi\times(\phi\times\omega)`.

    Parameters
    ----------
    phi : array_like, shape (..., 3)
        Rotation vector of ``C_ab`` in rad.
    w : array_like, shape (..., 3)
        Body rate ``w_ab_b`` in rad/s.

    Returns
    -------
    ndarray, shape (..., 3)
        ``d phi / dt`` in rad/s.
    """
    phi = np.asarray(phi, dtype=float)
    w = np.asarray(w, dtype=float)
    angle2 = dot(phi, phi)
    c = bortz_coefficient(np.sqrt(angle2))
    # phi x (phi x w) = phi (phi . w) - |phi|^2 w
    out = w * (1.0 - c * angle2)[..., None]
    out += 0.5 * cross(phi, w)
    out += (c * dot(phi, w))[..., None] * phi
    return out  # eq. (8)


def body_rate(phi: ArrayLike, phi_dot: ArrayLike) -> FloatArray:
    r"""Body rate from rotation vector and its derivative, eq. (9).

    :math:`\omega = \dot\phi - \frac{1-\cos\phi}{\phi^2}\,\phi\times\dot\phi
    + \frac{1}{\phi^2}\bigl(1 - \frac{\sin\phi}{\phi}\bigr)
    \phi\times(\phi\times\dot\phi)`.

    Parameters
    ----------
    phi : array_like, shape (..., 3)
        Rotation vector of ``C_ab`` in rad.
    phi_dot : array_like, shape (..., 3)
        Its time derivative in rad/s.

    Returns
    -------
    ndarray, shape (..., 3)
        Body rate ``w_ab_b`` in rad/s, so that ``dC_ab/dt = C_ab [w x]``.
    """
    phi = np.asarray(phi, dtype=float)
    phi_dot = np.asarray(phi_dot, dtype=float)
    angle2 = dot(phi, phi)
    angle = np.sqrt(angle2)
    b = one_minus_cos_over_angle2(angle)
    c = one_minus_sinc_over_angle2(angle)
    # phi x (phi x phi_dot) = phi (phi . phi_dot) - |phi|^2 phi_dot
    out = phi_dot * (1.0 - c * angle2)[..., None]
    out -= b[..., None] * cross(phi, phi_dot)
    out += (c * dot(phi, phi_dot))[..., None] * phi
    return out  # eq. (9)


def quat_cumprod(q: ArrayLike, q0: ArrayLike | None = None) -> FloatArray:
    """Running Hamilton product ``Q_k = q0 * q_0 * q_1 * ... * q_k``.

    The strapdown attitude update ``C_{k+1} = C_k exp([phi_k x])`` for a whole
    series at once. The product is formed by blocks: a sequential pass of
    length ``B ~ sqrt(n)`` that is vectorized across the ``n / B`` blocks, then
    the same recursively for the block totals, so the work is ``O(n)`` array
    operations with ``O(sqrt(n))`` Python steps.

    Parameters
    ----------
    q : array_like, shape (n, 4)
        Increments, unit quaternions (scalar-last).
    q0 : array_like, shape (4,), optional
        Initial attitude; identity when omitted.

    Returns
    -------
    ndarray, shape (n, 4)
        Unit quaternions.
    """
    q = np.asarray(q, dtype=float)
    n = q.shape[0]
    out = _cumprod(q) if n else q.copy()
    if q0 is not None:
        out = quat_multiply(np.asarray(q0, dtype=float), out)
    out /= np.linalg.norm(out, axis=-1, keepdims=True)
    return out


def _cumprod(q: FloatArray) -> FloatArray:
    n = q.shape[0]
    if n <= 64:
        out = np.empty_like(q)
        acc = q[0]
        out[0] = acc
        for k in range(1, n):
            acc = quat_multiply(acc, q[k])
            out[k] = acc
        return out
    block = int(np.ceil(np.sqrt(n)))
    nblocks = -(-n // block)
    padded = np.zeros((nblocks * block, 4))
    padded[:, 3] = 1.0
    padded[:n] = q
    p = padded.reshape(nblocks, block, 4)
    for k in range(1, block):
        p[:, k] = quat_multiply(p[:, k - 1], p[:, k])
    totals = _cumprod(p[:, -1].copy())
    p[1:] = quat_multiply(totals[:-1, None, :], p[1:])
    return p.reshape(-1, 4)[:n]


def euler_to_dcm(roll: float, pitch: float, yaw: float) -> FloatArray:
    """``C_nb`` of z-y-x Euler angles, ``Rz(yaw) Ry(pitch) Rx(roll)`` (Groves sec. 2.2.2).

    Parameters
    ----------
    roll, pitch, yaw : float
        rad; yaw from north towards east, pitch nose up, roll right wing down.

    Returns
    -------
    ndarray, shape (3, 3)
    """
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    out: FloatArray = Rz @ Ry @ Rx
    return out


def dcm_to_euler(C: ArrayLike) -> FloatArray:
    """Roll, pitch, yaw (rad) of ``C_nb`` in the aerospace z-y-x sequence.

    ``C_nb = R_z(yaw) R_y(pitch) R_x(roll)``; pitch in [-pi/2, pi/2], roll
    and yaw in (-pi, pi].

    Parameters
    ----------
    C : array_like, shape (..., 3, 3)

    Returns
    -------
    ndarray, shape (..., 3)
    """
    C = np.asarray(C, dtype=float)
    roll = np.arctan2(C[..., 2, 1], C[..., 2, 2])
    pitch = -np.arcsin(np.clip(C[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(C[..., 1, 0], C[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)
