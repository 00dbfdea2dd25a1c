r"""The factor graph of the smoother: keyframes, GTSAM preintegration, flexure as a linear term.

Variables (GTSAM keys): at each keyframe ``k`` the pose ``X(k)`` (``C_nb`` and
the position in a local north-east-down chart, below) and the velocity
``V(k)`` (NED, m/s); over each keyframe interval the *effective* IMU bias
``B(k)`` (GTSAM's ``[accelerometer; gyro]``), and one 6-vector ``F`` of
flexure corrections ``beta`` (rad/(m/s^2)). Every factor is native C++:

- ``ImuFactor`` between consecutive keyframes, fed with the front end's
  compensated navigation-rate increments (``integrateMeasurement`` takes
  rates: increment / ``T``);
- flexure in linear factors only: over interval ``k`` its attitude effect is
  that of an extra gyro bias ``g_k beta``, so the bias the IMU factor sees is
  ``B_k = b_k + [0; g_k beta]`` with ``b_k`` the physical bias. ``g_k`` (3x6,
  1/s) is exact to first order for the rotation of the interval:
  with ``W_s = dR_(s+1) J_r(phi_s)`` (``dR_(s+1)`` the preintegrated rotation
  after step ``s``, ``J_r`` the right Jacobian of SO(3)) and ``M_s beta`` the
  flexure rotation of step ``s`` (``M_s[j, ij] = Phi_i``),

  .. math:: g_k = \Bigl(\sum_s W_s T\Bigr)^{-1} \sum_s W_s M_s

  (the first-order effect of a per-step rate error ``e_s`` on the
  preintegrated rotation is ``sum_s dR_(s+1,j)^T J_r(phi_s) e_s``, and of a
  bias ``-sum_s dR_(s+1,j)^T J_r(phi_s) T b``); its effect on velocity and
  position through that rotation is left to the bias form (below 1e-8 m/s
  per interval for navigation-grade flexure);
- the bias random walk written on ``B``: ``(B_(k+1) - G_(k+1) beta) - (B_k -
  G_k beta) ~ N(0, q dt)`` (``G_k = [0; g_k]``), a prior on ``B_0 - G_0
  beta`` and on ``beta``: ``LinearContainerFactor`` over ``JacobianFactor``,
  with the linearization point given (without it ``error()`` is zero);
- ``beta`` carried as a copy per run of keyframes, each tied to the previous
  one by a step far below its prior (:func:`flexure_key`): the bias factor of
  interval ``k`` uses the copy of keyframe ``k + 1``, so that no variable is
  in every factor;
- GNSS position with lever arm (``GPSFactorArm``), GNSS velocity and zero
  velocity (priors on ``V``), attitude reference (``PoseRotationPrior3D``,
  body-axis sigma), fixed position (``GPSFactor``), each optionally with a
  Huber kernel at the gate's chi-square quantile.

**Frames.** GTSAM's preintegration assumes a fixed navigation frame with
constant gravity and, optionally, a constant Coriolis rate. On WGS-84 each
keyframe interval gets its own parameters: the frame rate
``w_ie + w_en`` at the interval's start on the nominal path, as GTSAM's
Coriolis rate, which gives the factor the first-order coupling of attitude
and velocity errors with the rotating frame (gyrocompassing, Coriolis). What
GTSAM's first-order Coriolis model leaves out over an interval (the frame's
rotation of the specific-force integral, ``w_en x v``, the change of gravity
with position, the curvature of the local frame, and position terms of the
increments), is added as a correction: the filter's mechanization
(:mod:`flexobs.estimators._kernel`) is run over the interval from the
nominal state and the difference to GTSAM's prediction from the same state
is put into the first and last increments. At the nominal path the factor
therefore predicts what the mechanization does. How the frame rate and
gravity change with the state's departure from the nominal (the Schuler
coupling of velocity into attitude through the transport rate, the
Coriolis and transport terms of the velocity, gravity's change with height
and latitude) enters the effective bias as ``H_k [dr_k; dv_k]``
(:func:`frame_bias_gain`), the state's departure from the interval's
nominal path (the mechanization from the nominal at its start) at the
interval's end: the physical bias is ``B_k - G_k beta - H_k [dr_k; dv_k]``,
and the bias factors that carry it are linear factors over the keyframes'
poses and velocities too (:func:`linear_factor`). Positions are in a chart: keyframe ``k`` sits at
``p_k`` metres, its geodetic position is the nominal one displaced by
``p - p_nom_k`` north-east-down (``EarthModel.displace``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import gtsam
import numpy as np
from numpy.typing import NDArray

from flexobs.estimators.problem import Intervals
from flexobs.estimators.propagation import noise_vector, propagate_stretch
from flexobs.estimators.smoother.inputs import SmootherInput
from flexobs.estimators.state import NAV, NAV_SIZE, StateLayout
from flexobs.models import earth as E
from flexobs.models.rotations import (
    quat_to_dcm,
    skew,
)
from flexobs.models.strapdown import NavigationIncrements

FloatArray = NDArray[np.float64]

F = gtsam.symbol("f", 0)
"""Key of the flexure vector ``beta`` (its copy at the first keyframe, :func:`flexure_key`)."""

CHAIN_SIGMA = 1e-6
"""1-sigma of the step between consecutive copies of ``beta``, relative to its prior sigma."""

FLEXURE_SEGMENT = 10
"""Keyframes that share one copy of ``beta`` (:func:`flexure_key`)."""


def flexure_key(e: int, segment: int = FLEXURE_SEGMENT) -> int:
    """Key of the copy of ``beta`` that the factors of keyframe ``e`` use (``F`` for the first).

    ``beta`` is one constant of the whole data set; the graph carries a copy
    for each run of :data:`FLEXURE_SEGMENT` keyframes, tied to the previous
    copy by a step of :data:`CHAIN_SIGMA` times its prior sigma (over an hour
    of one-second keyframes the copies may part by 2e-5 of it). Each factor
    then touches a copy of its own part of the flight. With one variable in
    every bias factor, iSAM2 visits all of them at every update (``beta``
    sits in the root clique with the newest keyframe), and its update time
    grew with the length of the graph, about 50 times over an hour of flight;
    with a copy per keyframe, every keyframe carries 21 variables instead of
    15 and each update costs twice the plain graph's. The copies serve iSAM2
    only; batch and the fixed-lag smoother keep one vector (``segment`` at
    least the number of keyframes): the fixed-lag marginalization eliminates
    with Cholesky, which takes the tight link between two copies for an
    indeterminate system, and a covariance that holds two copies needs twice
    the dynamic range.
    """
    return int(gtsam.symbol("f", e // segment))


def flexure_copy_starts(e: int, segment: int = FLEXURE_SEGMENT) -> bool:
    """Whether keyframe ``e`` is the first of a new copy of ``beta`` (not the first copy)."""
    return e > 0 and e % segment == 0


def flexure_copy_ends(e: int, K: int, segment: int = FLEXURE_SEGMENT) -> bool:
    """Whether keyframe ``e`` (of ``K``) is the last that uses its copy of ``beta``."""
    return (e + 1) % segment == 0 or e == K - 1


BETA_I = (0, 0, 1, 1, 2, 2)
"""Acceleration axis ``i`` of each ``beta_ij`` in ``BETA_NAMES`` order."""
BETA_J = (1, 2, 0, 2, 0, 1)
"""Sensing axis ``j`` of each ``beta_ij``."""

INTEGRATION_SIGMA = 1e-7
"""Root-PSD of GTSAM's integration noise, m/sqrt(s): far below the accelerometer's."""


def flexure_rows(regressor: FloatArray) -> FloatArray:
    """``M`` of each step: flexure rotation ``M @ beta`` (rad), shape (m, 3, 6)."""
    m = regressor.shape[0]
    M = np.zeros((m, 3, 6))
    for c, (i, j) in enumerate(zip(BETA_I, BETA_J, strict=True)):
        M[:, j, c] = regressor[:, i]
    return M


def right_jacobian(phi: FloatArray) -> FloatArray:
    """``J_r(phi)`` of SO(3), shape (..., 3, 3)."""
    a2 = np.sum(phi * phi, axis=-1)[..., None, None]
    a = np.sqrt(a2)
    small = a2 < 1e-8
    safe = np.where(small, 1.0, a)
    c1 = np.where(small, 0.5 - a2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    c2 = np.where(small, 1.0 / 6.0 - a2 / 120.0, (safe - np.sin(safe)) / safe**3)
    S = skew(phi)
    return np.eye(3) - c1 * S + c2 * (S @ S)


def flexure_gain(
    phi: FloatArray,
    regressor: FloatArray,
    T: float,
    pim: gtsam.PreintegratedImuMeasurements,
    start: gtsam.NavState | None = None,
) -> FloatArray:
    r"""``g`` of one interval (module docstring): effective gyro bias per ``beta``, (3, 6), 1/s.

    The flexure's first-order effect on the interval's rotation is taken from
    the exact rotation products, the bias's from GTSAM's own prediction with
    ``pim`` (whose tangent-space integration departs from the exact products
    by about 1e-4 relative at body rates of tenths of a rad/s), both as
    rotations of the body at the interval's end, so that the factor's bias
    term reproduces the flexure's effect on the predicted attitude:
    ``D g = -dR^T sum_s W_s M_s`` with ``D`` the derivative of the predicted
    attitude by the gyro bias.

    Parameters
    ----------
    phi : ndarray, shape (m, 3)
        Rotation increments of the interval's navigation steps, rad.
    regressor : ndarray, shape (m, 3)
        ``Phi_i`` of each step, (m/s^2) rad.
    T : float
        Navigation interval, s.
    pim : gtsam.PreintegratedImuMeasurements
        The interval's preintegration (of ``phi``), bias estimate zero.
    start : gtsam.NavState, optional
        The state the prediction starts from (its attitude enters GTSAM's
        Coriolis correction); identity when omitted.
    """
    del T
    cum = np.empty((phi.shape[0], 3, 3))
    R = gtsam.Rot3()
    for s_, p in enumerate(phi):
        R = R.compose(gtsam.Rot3.Expmap(p))
        cum[s_] = R.matrix()
    W = cum @ right_jacobian(phi)
    effect = cum[-1].T @ np.einsum("sab,sbc->ac", W, flexure_rows(regressor))
    return -np.linalg.solve(gyro_bias_jacobian(pim, start), effect)


def gyro_bias_jacobian(
    pim: gtsam.PreintegratedImuMeasurements, start: gtsam.NavState | None = None
) -> FloatArray:
    """Derivative of the predicted attitude (right perturbation) by the gyro bias, (3, 3)."""
    state = start if start is not None else gtsam.NavState(gtsam.Rot3(), np.zeros(3), np.zeros(3))
    z = np.zeros(3)
    R0 = pim.predict(state, gtsam.imuBias.ConstantBias()).attitude()
    d = 1e-7
    out = np.empty((3, 3))
    for a in range(3):
        e = np.zeros(3)
        e[a] = d
        plus = R0.between(pim.predict(state, gtsam.imuBias.ConstantBias(z, e)).attitude())
        minus = R0.between(pim.predict(state, gtsam.imuBias.ConstantBias(z, -e)).attitude())
        out[:, a] = (gtsam.Rot3.Logmap(plus) - gtsam.Rot3.Logmap(minus)) / (2 * d)
    return out


def step_offset(frame: str, p_from: FloatArray, p_to: FloatArray) -> FloatArray:
    """NED metres from ``p_from`` to ``p_to`` measured at their midpoint, shapes (..., 3)."""
    d = np.asarray(p_to, dtype=float) - np.asarray(p_from, dtype=float)
    if frame == "flat":
        return d
    mid = 0.5 * (np.asarray(p_from) + np.asarray(p_to))
    R_N, R_E = E.radii(mid[..., 0])
    h = mid[..., 2]
    return np.stack(
        (d[..., 0] * (R_N + h), d[..., 1] * (R_E + h) * np.cos(mid[..., 0]), -d[..., 2]), axis=-1
    )


def mechanize(
    inp: SmootherInput,
    start: FloatArray,
    previous_v: FloatArray | None,
    phi: FloatArray,
    dv_b: FloatArray,
    dp_b: FloatArray,
) -> FloatArray:
    """The filter's mechanization over navigation steps from a state, no error propagation.

    Parameters
    ----------
    inp : SmootherInput
        Its frame, gravity and intervals.
    start : ndarray, shape (10,)
        Position, velocity, quaternion at the start.
    previous_v : ndarray, shape (3,), optional
        The velocity one step before (the mechanization's mid-step extrapolation).
    phi, dv_b, dp_b : ndarray, shape (m, 3)
        Increments of the steps (rad, m/s, m).

    Returns
    -------
    ndarray, shape (m, 10)
        The state after each step.
    """
    nav = np.zeros(NAV_SIZE)
    nav[0:10] = start
    if previous_v is not None:
        nav[NAV.previous_velocity] = previous_v
        nav[NAV.has_previous] = 1.0
    m = phi.shape[0]
    intervals = Intervals(0, NavigationIncrements(phi, dv_b, dp_b), np.zeros((m, 3)), np.zeros(m))
    st = propagate_stretch(
        flat=inp.frame == "flat",
        gravity=inp.gravity if inp.frame == "flat" else 0.0,
        T=inp.T,
        nav=nav,
        intervals=intervals,
        noise=noise_vector(0.0, 0.0, inp.h),
        q_sensor=np.zeros(6),
        layout=_PLAIN,
        P0=np.zeros((_PLAIN.size, _PLAIN.size)),
    )
    out: FloatArray = st.nav
    return out


_PLAIN = StateLayout([])


def earth_model(frame: str, gravity: float) -> E.Wgs84 | E.FlatEarth:
    return E.FlatEarth(gravity) if frame == "flat" else E.Wgs84()


@dataclass
class Interval:
    """One keyframe interval: its preintegration and flexure gain."""

    pim: gtsam.PreintegratedImuMeasurements
    g: FloatArray
    """Effective gyro bias per ``beta``, (3, 6), 1/s."""
    dt: float
    correction: FloatArray
    """Frame correction put into the increments: rotation (rad), velocity, position (NED)."""
    residual: float
    """Largest remaining difference to the mechanization at the nominal (rad, m/s, m)."""
    frame: FloatArray = field(default_factory=lambda: np.zeros((6, 6)))
    """Effective bias per departure ``[dr; dv]`` of the state from the interval's nominal
    path, (6, 6) (:func:`frame_bias_gain`; zero on a flat frame)."""
    jump: FloatArray = field(default_factory=lambda: np.zeros(6))
    """The next keyframe's nominal less where the mechanization from this interval's start
    ends, ``[dr (NED m); dv (m/s)]``: the filter's correction at that epoch, by which the
    nominal path jumps there (zero on a flat frame, where it is not needed)."""


@dataclass
class Chart:
    """The nominal keyframes in GTSAM's coordinates."""

    C: FloatArray
    """``C_nb`` of each keyframe, (K, 3, 3)."""
    p: FloatArray
    """Chart position of each keyframe, (K, 3), m."""
    v: FloatArray
    """Velocity, (K, 3)."""
    position: FloatArray
    """Model coordinates of each keyframe, (K, 3)."""

    def geodetic(self, k: int, p: FloatArray, earth: E.EarthModel) -> FloatArray:
        return earth.displace(self.position[k], p - self.p[k])


def make_chart(inp: SmootherInput) -> Chart:
    nom = inp.nominal[inp.keyframes]
    K = nom.shape[0]
    p = np.zeros((K, 3))
    if K > 1:
        p[1:] = np.cumsum(step_offset(inp.frame, nom[:-1, 0:3], nom[1:, 0:3]), axis=0)
    return Chart(quat_to_dcm(nom[:, 6:10]), p, nom[:, 3:6].copy(), nom[:, 0:3].copy())


@dataclass
class Preintegrator:
    """Builds the preintegration of each keyframe interval (module docstring)."""

    inp: SmootherInput
    chart: Chart
    arw: float
    vrw: float
    gap_rate: float
    gap_accel: float
    g0: FloatArray = field(init=False)
    earth: E.Wgs84 | E.FlatEarth = field(init=False)

    def __post_init__(self) -> None:
        inp = self.inp
        self.earth = earth_model(inp.frame, inp.gravity)
        if inp.frame == "flat":
            self.g0 = np.array([0.0, 0.0, inp.gravity])
        else:
            p0 = inp.nominal[0, 0:3]
            self.g0 = E.gravity_n(p0[0], p0[2])

    def params(self, k0: int, k1: int) -> gtsam.PreintegrationParams:
        inp = self.inp
        p = gtsam.PreintegrationParams(self.g0)
        dt = (k1 - k0) * inp.T
        # bridged samples: their extra noise spread over the interval
        n_gap = float(inp.gap[k0:k1].sum())
        q_g = self.arw**2 + self.gap_rate**2 * inp.h * n_gap / dt * inp.h
        q_a = self.vrw**2 + self.gap_accel**2 * inp.h * n_gap / dt * inp.h
        p.setGyroscopeCovariance(q_g * np.eye(3))
        p.setAccelerometerCovariance(q_a * np.eye(3))
        p.setIntegrationCovariance(INTEGRATION_SIGMA**2 * np.eye(3))
        if inp.frame != "flat":
            n = inp.nominal[k0]
            w = E.earth_rate_n(n[0]) + E.transport_rate_n(n[0], n[2], n[3:6])
            p.setOmegaCoriolis(w)
        return p

    def exact(self, k0: int, k1: int) -> FloatArray:
        """The mechanization from the nominal state at step ``k0`` to ``k1``: (10,)."""
        inp = self.inp
        previous = inp.nominal[k0 - 1, 3:6] if k0 > 0 else None
        sl = slice(k0, k1)
        out = mechanize(inp, inp.nominal[k0], previous, inp.phi[sl], inp.dv_b[sl], inp.dp_b[sl])
        return out[-1]

    def _integrate(
        self, params: gtsam.PreintegrationParams, phi: FloatArray, dv: FloatArray
    ) -> tuple[gtsam.PreintegratedImuMeasurements, FloatArray]:
        T = self.inp.T
        pim = gtsam.PreintegratedImuMeasurements(params)
        before_last = np.eye(3)
        m = phi.shape[0]
        for s in range(m):
            if s == m - 1:
                before_last = pim.deltaRij().matrix()
            pim.integrateMeasurement(dv[s] / T, phi[s] / T, T)
        return pim, before_last

    def interval(self, e: int) -> Interval:
        """Preintegration of keyframe interval ``e`` with its frame correction."""
        inp, ch = self.inp, self.chart
        k0, k1 = int(inp.keyframes[e]), int(inp.keyframes[e + 1])
        T, m = inp.T, k1 - k0
        params = self.params(k0, k1)
        phi = inp.phi[k0:k1].copy()
        dv = inp.dv_b[k0:k1].copy()
        ex = self.exact(k0, k1)
        R_ex = gtsam.Rot3(quat_to_dcm(ex[6:10]))
        p_ex = ch.p[e] + step_offset(inp.frame, ch.position[e], ex[0:3])
        v_ex = ex[3:6]
        start = gtsam.NavState(gtsam.Rot3(ch.C[e]), ch.p[e], ch.v[e])
        zero = gtsam.imuBias.ConstantBias()
        total = np.zeros(9)
        residual = np.inf
        pim = None
        for _ in range(3):
            pim, before_last = self._integrate(params, phi, dv)
            pred = pim.predict(start, zero)
            eps = gtsam.Rot3.Logmap(pred.attitude().between(R_ex))
            d_v = v_ex - pred.velocity()
            d_p = p_ex - pred.position()
            residual = float(max(np.abs(eps).max(), np.abs(d_v).max(), np.abs(d_p).max()))
            if residual < 1e-12:
                break
            total += np.concatenate([eps, d_v, d_p])
            Ci = ch.C[e]
            dvb, dpb = Ci.T @ d_v, Ci.T @ d_p
            if m >= 2:
                x = (dpb - 0.5 * T * dvb) / ((m - 1) * T)
                y = before_last.T @ (dvb - x)
                dv[0] += x
                dv[-1] += y
            else:
                dv[0] += dvb
            phi[-1] = gtsam.Rot3.Logmap(gtsam.Rot3.Expmap(phi[-1]).compose(gtsam.Rot3.Expmap(eps)))
        assert pim is not None
        g = flexure_gain(phi, inp.regressor[k0:k1], T, pim, start)
        iv = Interval(pim, g, m * T, total, residual)
        if inp.frame != "flat":
            n = inp.nominal[k0]
            jac = frame_jacobians(float(n[0]), float(n[2]), n[3:6])
            iv.frame = frame_bias_gain(quat_to_dcm(inp.nominal[k0:k1, 6:10]), jac)
            iv.jump = np.concatenate([ch.p[e + 1] - p_ex, ch.v[e + 1] - v_ex])
        return iv


def frame_jacobians(
    lat: float, h: float, v: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    r"""How the navigation frame's rate and the mechanization's force change with the state.

    The mechanization turns the frame at ``w_in = w_ie + w_en`` and adds
    ``a = -(2 w_ie + w_en) x v + g`` to the sensed force; an IMU factor with
    GTSAM's Coriolis rate ``w = w_in`` held at the nominal state adds
    ``-2 w x v + g_0``. Their first-order change with the state's departure
    (``dr`` north-east-down metres, ``dv`` m/s) from the nominal is
    ``d w_in = W_r dr + W_v dv`` and ``d a - d a_GTSAM = A_r dr + A_v dv``:
    the transport-rate coupling of velocity into attitude (Schuler's), the
    Coriolis and transport terms GTSAM's form leaves out
    (``A_v = [w_en x] + [v x] W_v``), the latitude dependence of the Earth
    and transport rates (with that of the radii) and the change of gravity
    with height and latitude.

    Parameters
    ----------
    lat, h : float
        Geodetic latitude (rad) and height (m) of the nominal state.
    v : ndarray, shape (3,)
        Its NED velocity, m/s.

    Returns
    -------
    W_r, W_v, A_r, A_v : ndarray, shape (3, 3)
        rad/s per m, rad/s per m/s, m/s^2 per m, m/s^2 per m/s.
    """
    s, c = math.sin(lat), math.cos(lat)
    w2 = 1.0 - E.E2 * s * s
    R_E = E.A / math.sqrt(w2)
    R_N = R_E * (1.0 - E.E2) / w2
    dR_E = R_E * E.E2 * s * c / w2  # d/dlat
    dR_N = 3.0 * R_N * E.E2 * s * c / w2
    rn, re = R_N + h, R_E + h
    vN, vE = float(v[0]), float(v[1])
    t = s / c
    w_ie = E.OMEGA_IE * np.array([c, 0.0, -s])
    w_en = np.array([vE / re, -vN / rn, -vE * t / re])
    W_v = np.zeros((3, 3))
    W_v[0, 1] = 1.0 / re
    W_v[1, 0] = -1.0 / rn
    W_v[2, 1] = -t / re
    # by latitude (per rad) and height (per m)
    ie_lat = E.OMEGA_IE * np.array([-s, 0.0, -c])
    e1_lat = -vE * dR_E / re**2
    en_lat = np.array([e1_lat, vN * dR_N / rn**2, -e1_lat * t - (vE / re) / (c * c)])
    en_h = np.array([-vE / re**2, vN / rn**2, vE * t / re**2])
    # normal gravity (TR8350.2 eqs. 4-1, 4-3) and its partials by sin^2(lat) and h
    s2 = s * s
    g0 = E.GAMMA_E * (1.0 + E.K * s2) / math.sqrt(1.0 - E.E2 * s2)
    dg0 = E.GAMMA_E * (
        E.K / math.sqrt(1.0 - E.E2 * s2) + 0.5 * E.E2 * (1.0 + E.K * s2) / (1.0 - E.E2 * s2) ** 1.5
    )
    c1 = 2.0 / E.A * (1.0 + E.F + E.M - 2.0 * E.F * s2)
    P = 1.0 - c1 * h + 3.0 * h * h / E.A**2
    g_lat = (dg0 * P + g0 * 4.0 * E.F * h / E.A) * 2.0 * s * c
    g_h = g0 * (-c1 + 6.0 * h / E.A**2)
    # per north-east-down metre: d lat = dr_N / (R_N + h), d h = -dr_D
    W_r = np.zeros((3, 3))
    W_r[:, 0] = (ie_lat + en_lat) / rn
    W_r[:, 2] = -en_h
    en_r = np.zeros((3, 3))
    en_r[:, 0] = en_lat / rn
    en_r[:, 2] = -en_h
    ie_r = np.zeros((3, 3))
    ie_r[:, 0] = ie_lat / rn
    Sv = skew(np.asarray(v, dtype=float))
    A_r = Sv @ (2.0 * ie_r + en_r)
    A_r[2, 0] += g_lat / rn
    A_r[2, 2] -= g_h
    A_v = skew(w_en) + Sv @ W_v
    del w_ie
    return W_r, W_v, A_r, A_v


def frame_bias_gain(
    C: FloatArray, jac: tuple[FloatArray, FloatArray, FloatArray, FloatArray]
) -> FloatArray:
    r"""Effective bias per departure of the state from an interval's nominal path, (6, 6).

    A change ``d w`` of the frame rate over an interval turns the attitude as
    a gyro bias ``(mean C)^-1 d w`` does, a change ``d a`` of the force moves
    the velocity as an accelerometer bias ``-(mean C)^-1 d a`` (``C`` the
    body attitude at each step), so that an IMU factor whose effective bias
    holds ``H [dr; dv]`` follows the mechanization from a departed state to
    first order. Rows in GTSAM's order ``[accelerometer; gyro]``, columns
    ``[dr (NED m); dv (m/s)]``.

    Parameters
    ----------
    C : ndarray, shape (m, 3, 3)
        ``C_nb`` at the interval's steps.
    jac : tuple of ndarray
        :func:`frame_jacobians` at the interval's start.
    """
    W_r, W_v, A_r, A_v = jac
    Mi = np.linalg.inv(C.mean(axis=0))
    H = np.empty((6, 6))
    H[0:3, 0:3], H[0:3, 3:6] = -Mi @ A_r, -Mi @ A_v
    H[3:6, 0:3], H[3:6, 3:6] = Mi @ W_r, Mi @ W_v
    return H


_AUX = [int(gtsam.symbol("w", i)) for i in range(16)]
"""Auxiliary keys of :func:`linear_factor`, eliminated before it returns."""

AUX_SIGMA = 1e-4
"""1-sigma of the auxiliary links of :func:`linear_factor`, relative to the factor's own."""


def linear_factor(
    terms: list[tuple[int, FloatArray]], sigma: FloatArray, b: FloatArray | None = None
) -> gtsam.JacobianFactor:
    """The linear factor ``sum_k A_k x_k - b ~ N(0, diag sigma^2)`` over any number of keys.

    GTSAM's Python ``JacobianFactor`` takes at most three keys. A longer sum
    is written as a chain through auxiliary variables ``w`` (``A_1 x_1 + A_2
    x_2 - w_1``, ``w_1 + A_3 x_3 - w_2``, ..., ``w_(n-2) + A_n x_n``), the
    links with a sigma ``AUX_SIGMA`` times ``sigma`` and the last with what
    makes the sum of variances ``sigma^2``; eliminating the ``w`` (QR) leaves
    exactly the wanted factor over the ``x``.
    """
    n = len(terms)
    b = np.zeros(sigma.size) if b is None else np.asarray(b, dtype=float)
    zero = np.zeros(sigma.size)
    if n <= 3:
        return _whitened(terms, b, sigma)
    eye = -np.eye(sigma.size)
    link = AUX_SIGMA * sigma
    w = _AUX[: n - 2]
    gfg = gtsam.GaussianFactorGraph()
    gfg.add(_whitened([terms[0], terms[1], (w[0], eye)], zero, link))
    for j in range(1, n - 2):
        gfg.add(_whitened([(w[j - 1], -eye), terms[j + 1], (w[j], eye)], zero, link))
    last = np.sqrt(sigma**2 * (1.0 - (n - 2) * AUX_SIGMA**2))
    gfg.add(_whitened([(w[-1], -eye), terms[-1]], b, last))
    order = gtsam.Ordering()
    for k in w:
        order.push_back(k)
    _, rest = gfg.eliminatePartialSequential(order, gtsam.EliminateQR)
    return gtsam.JacobianFactor(rest)


def _whitened(
    terms: list[tuple[int, FloatArray]], b: FloatArray, sigma: FloatArray
) -> gtsam.JacobianFactor:
    """``sum_k A_k x_k - b ~ N(0, diag sigma^2)`` (at most three keys) with the rows whitened.

    GTSAM's ``Diagonal.Sigmas`` turns a model with any sigma below 1e-8 into a
    ``Constrained`` one, whose QR elimination is a weighted Gram-Schmidt on
    the precisions ``1 / sigma^2``: with the bias transitions of the grade's
    Gauss-Markov gyro bias (1e-10 rad/s per keyframe) it lost most of the
    vertical channel's information (the marginal sigmas of vertical velocity
    and position off by up to a factor of two against a dense QR of the same
    graph). Whitened rows with a unit model are eliminated by Householder QR.
    """
    unit = gtsam.noiseModel.Unit.Create(sigma.size)
    w = [(k, np.asarray(A, dtype=float) / sigma[:, None]) for k, A in terms]
    rhs = b / sigma
    if len(w) == 1:
        return gtsam.JacobianFactor(w[0][0], w[0][1], rhs, unit)
    if len(w) == 2:
        return gtsam.JacobianFactor(w[0][0], w[0][1], w[1][0], w[1][1], rhs, unit)
    return gtsam.JacobianFactor(w[0][0], w[0][1], w[1][0], w[1][1], w[2][0], w[2][1], rhs, unit)
