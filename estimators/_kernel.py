r"""Compiled navigation-rate loop of the error-state filter.

Between two filter epochs the filter only propagates, so the whole stretch
runs here in one call: the strapdown step of
:class:`flexobs.models.strapdown.Mechanization` (the same equations, in
scalar form, tested against it), the error-state transition of each step and
its process noise, accumulated into the transition ``Phi`` and noise ``Q`` of
the stretch, and the 1-sigma of the navigation errors at every step.

Error convention (:mod:`flexobs.estimators.state`): ``C = exp([dth x]) C_hat``,
``v = v_hat + dv``, ``p = p_hat (+) dr`` with ``dr`` in north-east-down
metres, sensor parameters ``s = s_hat + ds``. With the compensated increments
in error by ``eps = computed - true``, one step of the mechanization gives, to
first order (``R = exp(-[zeta x])``, ``J_l`` the left Jacobian of SO(3)),

.. math::
    \delta\theta^+ &= R\,\delta\theta - \delta\zeta - R\,\hat C J_l(\phi)\,\epsilon_\theta \\
    \delta v^+ &= \delta v - (I - \tfrac12[\zeta\times])\bigl([\Delta v_n\times]\,\delta\theta
      + \hat C\epsilon_v\bigr) + \tfrac12[\Delta v_n\times]\,\delta\zeta
      + (\delta g - \delta\omega\times v - \omega\times\delta v)\,T \\
    \delta r^+ &= \delta r + T\,\delta v - [(\hat C\Delta p_b)\times]\,\delta\theta
      - \hat C\epsilon_p

where ``delta zeta`` is the error of the navigation-frame rotation through
the transport and Earth rates. Terms below 1e-6 of the largest effect of a
typical error (Earth-rate and gravity dependence on latitude, the
curvature of the local frame over one step) are left out; the Jacobian
tests in ``tests/test_eskf_jacobians.py`` hold the rest to finite
differences of the nonlinear step.

The transition of a step is ``[[A, B], [0, D]]`` (9 navigation states over
``ns`` sensor states, whose own dynamics are random walks, constants and
first-order Gauss-Markov processes: ``D`` diagonal, ``exp(-T/tau)`` for the
latter and 1 for the others), so the accumulated transition
``[[X, Y], [0, D_acc]]`` and noise are updated blockwise.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from flexobs.models.earth import E2 as _E2
from flexobs.models.earth import GAMMA_E as _GAMMA_E
from flexobs.models.earth import OMEGA_IE as _OMEGA
from flexobs.models.earth import A as _A
from flexobs.models.earth import F as _F
from flexobs.models.earth import K as _K
from flexobs.models.earth import M as _M

# layout vector: start of each sensor block in the full state, -1 when absent
L_BG, L_BA, L_BETA, L_SG, L_SA, L_G, L_MG, L_MA, L_XG, L_XA, L_K2, L_KC = range(12)
# noise vector
N_ARW2, N_VRW2, N_GAP_RATE2, N_GAP_ACCEL2, N_H = range(5)
# beta_<acceleration axis i><sensing axis j> in BETA_NAMES order
_BETA_I = (0, 0, 1, 1, 2, 2)
_BETA_J = (1, 2, 0, 2, 0, 1)
# misalignment M[j, i] (sensor j, body axis i) in state order _xy, _xz, _yx, _yz, _zx, _zy
_MIS_J = (0, 0, 1, 1, 2, 2)
_MIS_I = (1, 2, 0, 2, 0, 1)


@numba.njit(cache=True)
def _skew(v: np.ndarray, out: np.ndarray) -> None:
    out[0, 0] = 0.0
    out[0, 1] = -v[2]
    out[0, 2] = v[1]
    out[1, 0] = v[2]
    out[1, 1] = 0.0
    out[1, 2] = -v[0]
    out[2, 0] = -v[1]
    out[2, 1] = v[0]
    out[2, 2] = 0.0


@numba.njit(cache=True)
def _cross(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    x = a[1] * b[2] - a[2] * b[1]
    y = a[2] * b[0] - a[0] * b[2]
    z = a[0] * b[1] - a[1] * b[0]
    out[0] = x
    out[1] = y
    out[2] = z


@numba.njit(cache=True)
def _rotvec_quat(v: np.ndarray, sign: float, out: np.ndarray) -> None:
    a2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    a = math.sqrt(a2)
    if a < 1e-4:
        s = 0.5 - a2 / 48.0 + a2 * a2 / 3840.0
        c = 1.0 - a2 / 8.0 + a2 * a2 / 384.0
    else:
        s = math.sin(0.5 * a) / a
        c = math.cos(0.5 * a)
    out[0] = sign * s * v[0]
    out[1] = sign * s * v[1]
    out[2] = sign * s * v[2]
    out[3] = c


@numba.njit(cache=True)
def _qmul(p: np.ndarray, q: np.ndarray, out: np.ndarray) -> None:
    # Hamilton product, scalar-last
    x = p[3] * q[0] + p[0] * q[3] + p[1] * q[2] - p[2] * q[1]
    y = p[3] * q[1] - p[0] * q[2] + p[1] * q[3] + p[2] * q[0]
    z = p[3] * q[2] + p[0] * q[1] - p[1] * q[0] + p[2] * q[3]
    w = p[3] * q[3] - p[0] * q[0] - p[1] * q[1] - p[2] * q[2]
    out[0] = x
    out[1] = y
    out[2] = z
    out[3] = w


@numba.njit(cache=True)
def _dcm(q: np.ndarray, C: np.ndarray) -> None:
    x, y, z, w = q[0], q[1], q[2], q[3]
    C[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    C[0, 1] = 2.0 * (x * y - z * w)
    C[0, 2] = 2.0 * (x * z + y * w)
    C[1, 0] = 2.0 * (x * y + z * w)
    C[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    C[1, 2] = 2.0 * (y * z - x * w)
    C[2, 0] = 2.0 * (x * z - y * w)
    C[2, 1] = 2.0 * (y * z + x * w)
    C[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@numba.njit(cache=True)
def _radii(lat: float) -> tuple[float, float]:
    s = math.sin(lat)
    w2 = 1.0 - _E2 * s * s
    R_E = _A / math.sqrt(w2)
    return R_E * (1.0 - _E2) / w2, R_E


@numba.njit(cache=True)
def _position_rate(flat: bool, p: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
    if flat:
        out[0] = v[0]
        out[1] = v[1]
        out[2] = v[2]
        return
    R_N, R_E = _radii(p[0])
    h = p[2]
    out[0] = v[0] / (R_N + h)
    out[1] = v[1] / ((R_E + h) * math.cos(p[0]))
    out[2] = -v[2]


@numba.njit(cache=True)
def _gravity(lat: float, h: float) -> tuple[float, float]:
    """Normal gravity (TR8350.2 eqs. 4-1, 4-3) and its derivative along height."""
    s2 = math.sin(lat) ** 2
    g0 = _GAMMA_E * (1.0 + _K * s2) / math.sqrt(1.0 - _E2 * s2)
    c1 = 2.0 / _A * (1.0 + _F + _M - 2.0 * _F * s2)
    return g0 * (1.0 - c1 * h + 3.0 * h * h / _A**2), g0 * (-c1 + 6.0 * h / _A**2)


@numba.njit(cache=True)
def _cholesky(P: np.ndarray, L: np.ndarray) -> bool:
    """Lower Cholesky factor of ``P`` into ``L``; False (``L`` unusable) if not definite."""
    n = P.shape[0]
    for j in range(n):
        s = P[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            s = P[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / d
    return True


@numba.njit(cache=True)
def advance_stretch(
    flat: bool,
    gravity_flat: float,
    T: float,
    nav: np.ndarray,
    phi: np.ndarray,
    dv_b: np.ndarray,
    dp_b: np.ndarray,
    reg: np.ndarray,
    gap: np.ndarray,
    noise: np.ndarray,
    q_sensor: np.ndarray,
    decay: np.ndarray,
    layout: np.ndarray,
    X: np.ndarray,
    Y: np.ndarray,
    dacc: np.ndarray,
    Qnn: np.ndarray,
    Qns: np.ndarray,
    qss: np.ndarray,
    P0: np.ndarray,
    out_nav: np.ndarray,
    out_sigma: np.ndarray,
) -> None:
    """Advance ``m`` navigation intervals and accumulate the error transition.

    Parameters
    ----------
    flat : bool
        Flat frame (constant gravity ``gravity_flat``, no Earth or transport rate).
    T : float
        Navigation interval, s.
    nav : ndarray, shape (NAV_SIZE,)
        In/out: position (3), ``v_n`` (3), ``q_nb`` (4, scalar-last), the
        velocity of the previous epoch (3) and a flag (1) saying it exists
        (:class:`flexobs.estimators.state.NavVector`).
    phi, dv_b, dp_b : ndarray, shape (m, 3)
        Compensated navigation increments (``dp_b`` in metres).
    reg : ndarray, shape (m, 9)
        Flexure regressors ``Phi_i = integral of f_i w_i`` per interval, (m/s^2) rad,
        then the rectification regressors ``Psi_j = integral of f_j^2`` and the
        integrals of ``f_j f_p`` (``p`` accelerometer ``j``'s pendulum axis), (m/s^2)^2 s.
    gap : ndarray, shape (m,)
        Number of IMU samples of each interval that bridge a gap.
    noise : ndarray, shape (5,)
        ARW^2 (rad^2/s), VRW^2 ((m/s)^2/s), gap rate and acceleration
        variances ((rad/s)^2, (m/s^2)^2) and the IMU sample interval (s).
    q_sensor : ndarray, shape (ns,)
        Driving-noise PSD of each sensor state (zero for constants), unit^2/s.
    decay : ndarray, shape (ns,)
        Per-step transition of each sensor state: ``exp(-T/tau)`` for a
        Gauss-Markov state, 1 for the others.
    layout : ndarray of int, shape (10,)
        Start index of gyro bias, accel bias, beta, gyro and accel scale
        factor, gyro g-sensitivity, gyro and accel misalignment and the
        Gauss-Markov parts of the gyro and accel biases and the accelerometers'
        ``K2`` and cross-coupling, -1 when not carried.
    X, Y, dacc : ndarray, shapes (9, 9), (9, ns), (ns,)
        In/out: the accumulated transition ``[[X, Y], [0, diag(dacc)]]``.
    Qnn, Qns, qss : ndarray, shapes (9, 9), (9, ns), (ns,)
        In/out: the accumulated process noise (its sensor block is diagonal).
    P0 : ndarray, shape (9 + ns, 9 + ns)
        Covariance at the start of the stretch, for the 1-sigma outputs.
    out_nav : ndarray, shape (m, 10)
        Position, velocity, quaternion after each interval.
    out_sigma : ndarray, shape (m, 9)
        1-sigma of attitude (rad), velocity (m/s), position (m) errors.
    """
    m = phi.shape[0]
    ns = qss.shape[0]
    p = nav[0:3]
    v = nav[3:6]
    q = nav[6:10]
    v_last = nav[10:13]
    vm = np.empty(3)
    rate = np.empty(3)
    pm = np.empty(3)
    w_ie = np.zeros(3)
    w_en = np.zeros(3)
    zeta = np.empty(3)
    C = np.empty((3, 3))
    dvn0 = np.empty(3)
    tmp = np.empty(3)
    acc = np.empty(3)
    dq = np.empty(4)
    q1 = np.empty(4)
    dr = np.empty(3)
    ph = np.empty(3)
    S = np.empty((3, 3))
    R = np.empty((3, 3))
    J = np.empty((3, 3))
    Jl = np.empty((3, 3))
    Mth = np.empty((3, 3))
    Mv = np.empty((3, 3))
    Wv = np.zeros((3, 3))
    Amat = np.zeros((9, 9))
    Bmat = np.zeros((9, ns))
    T1 = np.empty((9, 9))
    U = np.empty((9, ns))
    V = np.empty((9, ns))
    Xn = np.empty((9, 9))
    Yn = np.empty((9, ns))
    rowP = np.empty(9 + ns)
    Zt = np.empty((ns, 9))
    Mt = np.empty((9, 9))
    cdp = np.empty(3)
    usum = np.empty(3)
    i_bg, i_ba, i_beta = layout[L_BG] - 9, layout[L_BA] - 9, layout[L_BETA] - 9
    i_sg, i_sa, i_G = layout[L_SG] - 9, layout[L_SA] - 9, layout[L_G] - 9
    i_mg, i_ma = layout[L_MG] - 9, layout[L_MA] - 9
    i_xg, i_xa = layout[L_XG] - 9, layout[L_XA] - 9
    i_k2, i_kc = layout[L_K2] - 9, layout[L_KC] - 9
    h_imu = noise[N_H]
    Lc = np.zeros((9 + ns, 9 + ns))
    factored = _cholesky(P0, Lc)

    for k in range(m):
        # --- the strapdown step, as Mechanization.step -----------------------------------
        if nav[13] > 0.0:
            for a in range(3):
                vm[a] = v[a] + 0.5 * (v[a] - v_last[a])
        else:
            vm[:] = v
        _position_rate(flat, p, vm, rate)
        for a in range(3):
            pm[a] = p[a] + 0.5 * T * rate[a]
        if flat:
            lat, hgt = pm[0], -pm[2]
            g, dg_dh = gravity_flat, 0.0
            R_N, R_E = 1.0, 1.0
        else:
            lat, hgt = pm[0], pm[2]
            g, dg_dh = _gravity(lat, hgt)
            R_N, R_E = _radii(lat)
            cl, sl = math.cos(lat), math.sin(lat)
            w_ie[0] = _OMEGA * cl
            w_ie[2] = -_OMEGA * sl
            w_en[0] = vm[1] / (R_E + hgt)
            w_en[1] = -vm[0] / (R_N + hgt)
            w_en[2] = -w_en[0] * math.tan(lat)
        for a in range(3):
            zeta[a] = (w_ie[a] + w_en[a]) * T
        _dcm(q, C)
        for a in range(3):
            dvn0[a] = C[a, 0] * dv_b[k, 0] + C[a, 1] * dv_b[k, 1] + C[a, 2] * dv_b[k, 2]
        _cross(zeta, dvn0, tmp)
        for a in range(3):
            tmp[a] = 2.0 * w_ie[a] + w_en[a]
        _cross(tmp, vm, acc)
        acc[0] = -acc[0]
        acc[1] = -acc[1]
        acc[2] = g - acc[2]
        _cross(zeta, dvn0, tmp)
        for a in range(3):
            cdp[a] = C[a, 0] * dp_b[k, 0] + C[a, 1] * dp_b[k, 1] + C[a, 2] * dp_b[k, 2]
            dr[a] = v[a] * T + cdp[a] + 0.5 * acc[a] * T * T
            v_last[a] = v[a]
            v[a] = v[a] + dvn0[a] - 0.5 * tmp[a] + acc[a] * T
        _rotvec_quat(zeta, -1.0, dq)
        _qmul(dq, q, q1)
        _rotvec_quat(phi[k], 1.0, dq)
        _qmul(q1, dq, q)
        nq = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        for a in range(4):
            q[a] /= nq
        for a in range(3):
            dr[a] /= T  # mean velocity over the interval
        _position_rate(flat, p, dr, rate)
        for a in range(3):
            ph[a] = p[a] + 0.5 * T * rate[a]
        _position_rate(flat, ph, dr, rate)
        for a in range(3):
            p[a] = p[a] + T * rate[a]
        nav[13] = 1.0
        out_nav[k, 0:3] = p
        out_nav[k, 3:6] = v
        out_nav[k, 6:10] = q

        # --- the error transition of the step --------------------------------------------
        for a in range(3):
            tmp[a] = -zeta[a]
        _rotvec_quat(tmp, 1.0, dq)
        _dcm(dq, R)
        ph_ = phi[k]
        a2 = ph_[0] * ph_[0] + ph_[1] * ph_[1] + ph_[2] * ph_[2]
        if a2 < 1e-8:
            c1 = 0.5 - a2 / 24.0
            c2 = 1.0 / 6.0 - a2 / 120.0
        else:
            an = math.sqrt(a2)
            c1 = (1.0 - math.cos(an)) / a2
            c2 = (an - math.sin(an)) / (a2 * an)
        _skew(ph_, S)
        for r in range(3):
            for c in range(3):
                s2 = S[r, 0] * S[0, c] + S[r, 1] * S[1, c] + S[r, 2] * S[2, c]
                J[r, c] = (1.0 if r == c else 0.0) + c1 * S[r, c] + c2 * s2
                Jl[r, c] = J[r, c]
        # Mth = -R C J_l ;  Mv = -(I - [zeta x]/2) C
        for r in range(3):
            for c in range(3):
                acc_rc = 0.0
                for j in range(3):
                    acc_rc += C[r, j] * J[j, c]
                T1[r, c] = acc_rc
        _skew(zeta, S)
        for r in range(3):
            for c in range(3):
                s1 = 0.0
                s2 = 0.0
                for j in range(3):
                    s1 += R[r, j] * T1[j, c]
                    s2 += ((1.0 if r == j else 0.0) - 0.5 * S[r, j]) * C[j, c]
                Mth[r, c] = -s1
                Mv[r, c] = -s2
        Amat[:, :] = 0.0
        for a in range(9):
            Amat[a, a] = 1.0
        for r in range(3):
            for c in range(3):
                Amat[r, c] = R[r, c]
        if not flat:
            Wv[:, :] = 0.0
            Wv[1, 0] = -1.0 / (R_N + hgt)
            Wv[0, 1] = 1.0 / (R_E + hgt)
            Wv[2, 1] = -math.tan(lat) / (R_E + hgt)
            for r in range(3):
                for c in range(3):
                    Amat[r, 3 + c] = -T * Wv[r, c]
            # latitude and height dependence of the frame rate
            cl2 = math.cos(lat) ** 2
            Amat[0, 6] = -T * (-_OMEGA * math.sin(lat)) / (R_N + hgt)
            Amat[2, 6] = -T * (-_OMEGA * math.cos(lat) - vm[1] / ((R_E + hgt) * cl2)) / (R_N + hgt)
            Amat[0, 8] = T * (-vm[1] / (R_E + hgt) ** 2)
            Amat[1, 8] = T * (vm[0] / (R_N + hgt) ** 2)
            Amat[2, 8] = T * (vm[1] * math.tan(lat) / (R_E + hgt) ** 2)
        # velocity rows
        _skew(dvn0, S)
        # -(I - [zeta x]/2)[dvn0 x]
        _skew(zeta, J)
        for r in range(3):
            for c in range(3):
                s1 = 0.0
                for j in range(3):
                    s1 += ((1.0 if r == j else 0.0) - 0.5 * J[r, j]) * S[j, c]
                Amat[3 + r, c] = -s1
        # I - T[(2 w_ie + w_en) x] + T [vm x] Wv + T/2 [dvn0 x] Wv
        for a in range(3):
            tmp[a] = 2.0 * w_ie[a] + w_en[a]
        _skew(tmp, J)
        _skew(vm, R)
        for r in range(3):
            for c in range(3):
                s1 = 0.0
                for j in range(3):
                    s1 += (R[r, j] + 0.5 * S[r, j]) * Wv[j, c]
                Amat[3 + r, 3 + c] = (1.0 if r == c else 0.0) - T * J[r, c] + T * s1
        Amat[5, 8] = -T * dg_dh
        # position rows
        _skew(cdp, S)
        for r in range(3):
            for c in range(3):
                Amat[6 + r, c] = -S[r, c]
            Amat[6 + r, 3 + r] = T
        # sensor columns
        Bmat[:, :] = 0.0
        if i_bg >= 0:
            for r in range(3):
                for c in range(3):
                    Bmat[r, i_bg + c] = Mth[r, c] * T
                    if i_xg >= 0:  # the Gauss-Markov part adds to the bias
                        Bmat[r, i_xg + c] = Mth[r, c] * T
        if i_beta >= 0:
            for b in range(6):
                for r in range(3):
                    Bmat[r, i_beta + b] = Mth[r, _BETA_J[b]] * reg[k, _BETA_I[b]]
        if i_sg >= 0:
            for c in range(3):
                for r in range(3):
                    Bmat[r, i_sg + c] = Mth[r, c] * phi[k, c]
        if i_mg >= 0:
            # gyro j senses M[j, i] of the rotation about body axis i
            for b in range(6):
                for r in range(3):
                    Bmat[r, i_mg + b] = Mth[r, _MIS_J[b]] * phi[k, _MIS_I[b]]
        # the sum of the velocity samples in their own axes, J_l(phi)^-1 dv_b to first order
        _cross(ph_, dv_b[k], tmp)
        for a in range(3):
            usum[a] = dv_b[k, a] - 0.5 * tmp[a]
        if i_G >= 0:
            for jj in range(3):
                for ii in range(3):
                    for r in range(3):
                        Bmat[r, i_G + 3 * jj + ii] = Mth[r, jj] * usum[ii]
        if i_ba >= 0:
            # a constant error integrated while the body turns by phi: C J_l(phi) T
            for r in range(3):
                for c in range(3):
                    s1 = 0.0
                    for j in range(3):
                        s1 += Mv[r, j] * Jl[j, c]
                    Bmat[3 + r, i_ba + c] = s1 * T
                    Bmat[6 + r, i_ba + c] = -C[r, c] * 0.5 * T * T
                    if i_xa >= 0:
                        Bmat[3 + r, i_xa + c] = s1 * T
                        Bmat[6 + r, i_xa + c] = -C[r, c] * 0.5 * T * T
        for i_r, col in ((i_k2, 3), (i_kc, 6)):
            if i_r < 0:
                continue
            # K2 (cross-coupling) acts like a bias that is Psi_j / T over the interval
            for r in range(3):
                for c in range(3):
                    s1 = 0.0
                    for j in range(3):
                        s1 += Mv[r, j] * Jl[j, c]
                    Bmat[3 + r, i_r + c] = s1 * reg[k, col + c]
                    Bmat[6 + r, i_r + c] = -C[r, c] * 0.5 * T * reg[k, col + c]
        if i_sa >= 0:
            # the scale factor acts on each sample in its own axes, integrated as the body
            # turns (C J_l)
            for c in range(3):
                u_c = usum[c]
                for r in range(3):
                    s1 = 0.0
                    for j in range(3):
                        s1 += Mv[r, j] * Jl[j, c]
                    Bmat[3 + r, i_sa + c] = s1 * u_c
                    Bmat[6 + r, i_sa + c] = -C[r, c] * dp_b[k, c]
        if i_ma >= 0:
            # accelerometer j senses M[j, i] of the specific force along body axis i
            for b in range(6):
                jj, ii = _MIS_J[b], _MIS_I[b]
                u_i = usum[ii]
                for r in range(3):
                    s1 = 0.0
                    for j in range(3):
                        s1 += Mv[r, j] * Jl[j, jj]
                    Bmat[3 + r, i_ma + b] = s1 * u_i
                    Bmat[6 + r, i_ma + b] = -C[r, jj] * dp_b[k, ii]

        # --- accumulate: Phi <- Phi_k Phi,  Q <- Phi_k Q Phi_k' + Q_k ----------------------
        # products with A as sums of rows scaled by A's entries (a contiguous loop, which
        # the compiler vectorizes; A is half zeros, skipped)
        for r in range(9):
            for c in range(9):
                Xn[r, c] = 0.0
                T1[r, c] = 0.0
            for c in range(ns):
                Yn[r, c] = Bmat[r, c] * dacc[c]
                U[r, c] = 0.0
            for j in range(9):
                a = Amat[r, j]
                if a == 0.0:
                    continue
                for c in range(9):
                    Xn[r, c] += a * X[j, c]
                    T1[r, c] += a * Qnn[j, c]
                for c in range(ns):
                    Yn[r, c] += a * Y[j, c]
                    U[r, c] += a * Qns[j, c]
        X[:, :] = Xn
        Y[:, :] = Yn
        # Qnn <- A Qnn A' + U B' + B U' + B diag(qss) B' = A Qnn A' + M + M', M = Z B' with
        # Z = U + B diag(qss) / 2 (as transposes, so that the loops run along rows); B is
        # more than half zeros, skipped
        for r in range(9):
            for c in range(ns):
                V[r, c] = Bmat[r, c] * qss[c]
                Zt[c, r] = U[r, c] + 0.5 * V[r, c]
            for c in range(9):
                Mt[r, c] = 0.0
        for c in range(9):
            for j in range(ns):
                b = Bmat[c, j]
                if b == 0.0:
                    continue
                for r in range(9):
                    Mt[c, r] += b * Zt[j, r]
        for r in range(9):
            for c in range(r, 9):
                s1 = 0.0
                for j in range(9):
                    s1 += T1[r, j] * Amat[c, j]
                s1 += Mt[c, r] + Mt[r, c]
                Qnn[r, c] = s1
                Qnn[c, r] = s1
            for c in range(ns):
                Qns[r, c] = (U[r, c] + V[r, c]) * decay[c]
        for c in range(ns):
            dc = decay[c]
            if dc < 1.0:
                # exact discrete Gauss-Markov noise: sigma^2 (1 - d^2), sigma^2 = q tau / 2
                qk = q_sensor[c] * T * (1.0 - dc * dc) / (-2.0 * math.log(dc))
            else:
                qk = q_sensor[c] * T
            qss[c] = qss[c] * dc * dc + qk
            dacc[c] *= dc
        g_rate = gap[k] * noise[N_GAP_RATE2] * h_imu * h_imu
        g_acc = gap[k] * noise[N_GAP_ACCEL2] * h_imu * h_imu
        for a in range(3):
            Qnn[a, a] += noise[N_ARW2] * T + g_rate
            Qnn[3 + a, 3 + a] += noise[N_VRW2] * T + g_acc
            Qnn[6 + a, 3 + a] += noise[N_VRW2] * T * T / 2.0
            Qnn[3 + a, 6 + a] += noise[N_VRW2] * T * T / 2.0
            Qnn[6 + a, 6 + a] += noise[N_VRW2] * T * T * T / 3.0

        # --- 1-sigma of the navigation errors: diag(Phi P0 Phi' + Q) ------------------------
        # row i of Phi = [X_i, Y_i]; with P0 = L L' the variance is |g_i L|^2, half the work
        # of g_i P0 g_i'. Both as sums of rows of L (or P0) scaled by g_ij: contiguous
        # loops without a chain of dependent additions, which the compiler vectorizes
        n = 9 + ns
        for i in range(9):
            for c in range(n):
                rowP[c] = 0.0
            for j in range(n):
                g = X[i, j] if j < 9 else Y[i, j - 9]
                if g == 0.0:
                    continue
                if factored:
                    for c in range(j + 1):
                        rowP[c] += g * Lc[j, c]
                else:
                    for c in range(n):
                        rowP[c] += g * P0[j, c]
            s1 = 0.0
            if factored:
                for c in range(n):
                    s1 += rowP[c] * rowP[c]
            else:
                for j in range(9):
                    s1 += rowP[j] * X[i, j]
                for j in range(ns):
                    s1 += rowP[9 + j] * Y[i, j]
            var = s1 + Qnn[i, i]
            out_sigma[k, i] = math.sqrt(var) if var > 0.0 else -1.0
