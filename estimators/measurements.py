r"""Measurement models of the filters: each returns ``(residual, H, R)`` for one update.

A measurement at time ``t_m`` is predicted from the navigation state of the
last navigation epoch ``t_k <= t_m``, carried forward over ``dt = t_m - t_k``
(less than one navigation interval) with the current velocity, acceleration
and body rate, so it is applied at its own time. Residuals are *measured
minus predicted*; with the error convention of :mod:`flexobs.estimators.state`
(``C = exp([dth x]) C_hat``, truth minus estimate), the linearizations are

- GNSS position of an antenna at lever arm ``l`` (body axes):
  ``y = dr + dt dv - [(C l) x] dth``, in north-east-down metres;
- GNSS velocity of the antenna: ``y = dv - [(C (w_nb x l)) x] dth``;
- attitude reference ``C_ref = C exp([nu_b x])``: ``y = log(C_ref C_hat^T) = dth + C nu_b``;
- zero velocity: ``y = v_m - v_hat = dv`` (``v_m`` the measured velocity, zero if not
  given); fixed position: ``y = dr``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flexobs.estimators.state import StateLayout
from flexobs.models.earth import EarthModel
from flexobs.models.rotations import dcm_to_rotvec, quat_to_dcm, rotvec_to_dcm, skew

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Measurement:
    """One linearized measurement: residual ``y`` (d,), ``H`` (d, n), ``R`` (d, d)."""

    stream: str
    t: float
    y: FloatArray
    H: FloatArray
    R: FloatArray


@dataclass(frozen=True)
class NavPoint:
    """The navigation state a measurement is predicted from.

    Attributes
    ----------
    t : float
        Time of the state, s.
    position : ndarray, shape (3,)
        Model coordinates (``(lat, lon, h)`` or north-east-down m).
    v_n : ndarray, shape (3,)
    q_nb : ndarray, shape (4,)
    a_n : ndarray, shape (3,)
        Acceleration over the last interval, m/s^2.
    w_nb_b : ndarray, shape (3,)
        Body rate relative to the navigation frame over the last interval, rad/s.
    """

    t: float
    position: FloatArray
    v_n: FloatArray
    q_nb: FloatArray
    a_n: FloatArray
    w_nb_b: FloatArray


def vibration_variance(v_n: FloatArray) -> FloatArray:
    r"""Mean square of the velocities of a stretch about a quadratic in time, (3,), (m/s)^2.

    The instrument block's vibration velocity about the airframe's smooth
    motion, which an antenna on the airframe does not see; zero for fewer than
    8 navigation steps (``v_n`` shape (m, 3)).

    The residuals' sum of squares is divided by ``m``, not ``m - 3``: for a
    stationary velocity of covariance ``Sigma`` over the stretch it has the
    expectation ``tr((I - P) Sigma)`` (``P`` the projection on the quadratics),
    which is ``(m - 3) sigma^2`` only for samples uncorrelated from one step to
    the next. The block's vibration lies at tens of Hz (the isolator's modes,
    the base input above 10 Hz), far above what a quadratic over the stretch
    follows, and its samples at the navigation rate are correlated: the fit
    takes ``tr(P Sigma)`` = 0.1-0.26 % of ``m sigma^2`` on the flight, where
    ``m / (m - 3)`` would add 3 % (``m`` = 100) to the variance.
    """
    m = v_n.shape[0]
    if m < 8:
        return np.zeros(3)
    s = np.linspace(-1.0, 1.0, m)
    V = np.vander(s, 3)
    coef, *_ = np.linalg.lstsq(V, v_n, rcond=None)
    out: FloatArray = np.mean((v_n - V @ coef) ** 2, axis=0)
    return out


def _H(layout: StateLayout, rows: int) -> FloatArray:
    return np.zeros((rows, layout.size))


def _diagonal(sigma: FloatArray | float) -> FloatArray:
    """``R`` of three independent axes from one 1-sigma for all or one per axis."""
    return np.diag(np.square(np.broadcast_to(np.asarray(sigma, dtype=float), (3,))))


def gnss_position(
    layout: StateLayout,
    earth: EarthModel,
    nav: NavPoint,
    t: float,
    position: FloatArray,
    sigma: FloatArray,
    lever_arm_b: FloatArray,
) -> Measurement:
    """A GNSS position fix of the antenna (model coordinates, 1-sigma NED m)."""
    dt = t - nav.t
    C = quat_to_dcm(nav.q_nb)
    arm_n = C @ lever_arm_b
    predicted = nav.v_n * dt + 0.5 * nav.a_n * dt * dt + arm_n
    y = earth.offset(nav.position, position) - predicted
    H = _H(layout, 3)
    H[:, layout.slice("position")] = np.eye(3)
    H[:, layout.slice("velocity")] = dt * np.eye(3)
    H[:, layout.slice("attitude")] = -skew(arm_n)
    return Measurement("gnss_position", t, y, H, np.diag(np.square(sigma)))


def gnss_velocity(
    layout: StateLayout,
    nav: NavPoint,
    t: float,
    velocity: FloatArray,
    sigma: FloatArray,
    lever_arm_b: FloatArray,
) -> Measurement:
    """A GNSS velocity of the antenna (NED m/s, 1-sigma m/s)."""
    dt = t - nav.t
    C = quat_to_dcm(nav.q_nb)
    arm_v = C @ np.cross(nav.w_nb_b, lever_arm_b)
    y = velocity - (nav.v_n + nav.a_n * dt + arm_v)
    H = _H(layout, 3)
    H[:, layout.slice("velocity")] = np.eye(3)
    H[:, layout.slice("attitude")] = -skew(arm_v)
    return Measurement("gnss_velocity", t, y, H, np.diag(np.square(sigma)))


def attitude(
    layout: StateLayout, nav: NavPoint, t: float, q_nb: FloatArray, sigma_b: FloatArray
) -> Measurement:
    """An attitude reference ``C_ref = C exp([nu_b x])`` (1-sigma of ``nu_b`` in rad, body axes).

    The reference's error is stated per body axis, so ``R = C diag(sigma^2) C^T``.
    """
    dt = t - nav.t
    C = quat_to_dcm(nav.q_nb) @ rotvec_to_dcm(nav.w_nb_b * dt)
    y = dcm_to_rotvec(quat_to_dcm(q_nb) @ C.T)
    H = _H(layout, 3)
    # log(exp(y) exp(-dth)) = y - J_r^-1(y) dth: exact away from zero residual
    a2 = float(y @ y)
    c = 1.0 / 12.0 + a2 / 720.0
    if a2 > 1e-6:
        a = np.sqrt(a2)
        c = (1.0 - 0.5 * a * np.sin(a) / (1.0 - np.cos(a))) / a2
    Y = skew(y)
    H[:, layout.slice("attitude")] = np.eye(3) + 0.5 * Y + c * (Y @ Y)
    return Measurement("attitude", t, y, H, (C * np.square(sigma_b)) @ C.T)


def zero_velocity(
    layout: StateLayout,
    nav: NavPoint,
    t: float,
    sigma: FloatArray | float,
    velocity: FloatArray | None = None,
) -> Measurement:
    """A zero-velocity update of a measured ``velocity`` (NED m/s; zero if not given).

    ``sigma``: 1-sigma m/s, one for all axes or per NED axis, shape (3,).
    """
    measured = np.zeros(3) if velocity is None else np.asarray(velocity, dtype=float)
    y = measured - (nav.v_n + nav.a_n * (t - nav.t))
    H = _H(layout, 3)
    H[:, layout.slice("velocity")] = np.eye(3)
    return Measurement("zero_velocity", t, y, H, _diagonal(sigma))


def fixed_position(
    layout: StateLayout,
    earth: EarthModel,
    nav: NavPoint,
    t: float,
    position: FloatArray,
    sigma: FloatArray | float,
) -> Measurement:
    """A known position of the IMU (model coordinates; 1-sigma m, scalar or NED (3,))."""
    dt = t - nav.t
    y = earth.offset(nav.position, position) - nav.v_n * dt
    H = _H(layout, 3)
    H[:, layout.slice("position")] = np.eye(3)
    H[:, layout.slice("velocity")] = dt * np.eye(3)
    return Measurement("fixed_position", t, y, H, _diagonal(sigma))
