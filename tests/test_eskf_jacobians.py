"""The filter's linearizations against finite differences of the nonlinear functions.

The transition of one navigation step and the measurement matrices are
compared, at a moving, rotating, vibrating state with non-zero biases, scale
factors and flexure, with central differences of the nonlinear step (the
compiled mechanization, itself held to :class:`flexobs.models.strapdown.Mechanization`)
and of the measurement predictions. Entries are compared in units of a
typical error of each state (``SCALE``): ``|S^-1 (Phi - Phi_fd) S| <= 1e-6``,
i.e. every term is right to a millionth of the effect a typical error has.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexobs.estimators import measurements as meas
from flexobs.estimators.compensation import SensorEstimates, compensate
from flexobs.estimators.problem import Intervals
from flexobs.estimators.propagation import correct_nav, noise_vector, propagate_stretch
from flexobs.estimators.state import NAV, NAV_ERROR, NAV_ERROR_SIZE, NAV_SIZE, OPTIONAL, StateLayout
from flexobs.models import units
from flexobs.models.earth import FlatEarth, Wgs84
from flexobs.models.rotations import (
    dcm_to_quat,
    dcm_to_rotvec,
    quat_multiply,
    quat_to_dcm,
    rotvec_to_dcm,
    rotvec_to_quat,
)
from flexobs.models.strapdown import Mechanization, NavState

H = 1.0 / 2000.0
N = 20
T = N * H

# typical error per block (SI): what a "1" means in the normalized comparison
SCALE = {
    "attitude": 1e-4,
    "velocity": 0.1,
    "position": 10.0,
    "gyro_bias": 1e-8,
    "accel_bias": 1e-4,
    "beta": 1e-7,
    "gyro_scale_factor": 1e-5,
    "accel_scale_factor": 1e-4,
    "gyro_g_sensitivity": 1e-9,
    "gyro_misalignment": 1e-5,
    "accel_misalignment": 1e-4,
    "gyro_bias_gm": 1e-8,
    "accel_bias_gm": 1e-4,
    "accel_g2_sensitivity": 1e-6,
    "accel_cross_coupling": 1e-6,
}


def _raw(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """One interval of samples: a turning, accelerating body with 150 Hz vibration."""
    rng = np.random.default_rng(seed)
    t = H * np.arange(1, N + 1)
    w0 = np.array([0.05, -0.02, 0.1])
    f0 = np.array([2.0, 1.0, -9.8])
    w_amp, f_amp = rng.normal(0, 0.01, 3), rng.normal(0, 10.0, 3)
    nu = 2 * np.pi * 150.0
    phase = rng.uniform(0, 2 * np.pi, 3)
    # exact integrals of constant + sinusoid over each sample
    integ = (np.cos(nu * (t[:, None] - H) + phase) - np.cos(nu * t[:, None] + phase)) / nu
    dtheta = w0 * H + w_amp * integ
    dv = f0 * H + f_amp * integ
    return dtheta, dv


def _estimates(layout: StateLayout) -> SensorEstimates:
    est = SensorEstimates(
        gyro_bias=np.array([0.01, -0.02, 0.015]) * units.DEG_PER_HR,
        accel_bias=np.array([50.0, -30.0, 80.0]) * units.MICRO_G,
    )
    if layout.has("beta"):
        est.correct(
            layout,
            np.concatenate(
                [
                    np.zeros(layout.start("beta")),
                    np.linspace(-0.8, 1.2, 6) * units.ARCSEC_PER_G,
                    np.zeros(layout.size - layout.start("beta") - 6),
                ]
            ),
        )
    if layout.has("gyro_scale_factor"):
        est.gyro_scale_factor = np.array([5.0, -3.0, 8.0]) * units.PPM
    if layout.has("accel_scale_factor"):
        est.accel_scale_factor = np.array([100.0, -60.0, 40.0]) * units.PPM
    if layout.has("gyro_bias_gm"):
        est.gyro_bias_gm = np.array([0.003, 0.002, -0.004]) * units.DEG_PER_HR
    if layout.has("accel_bias_gm"):
        est.accel_bias_gm = np.array([-5.0, 4.0, 6.0]) * units.MICRO_G
    if layout.has("gyro_misalignment"):
        est.gyro_misalignment = np.array([[0, 4, -2], [3, 0, 5], [-6, 1, 0]]) * units.ARCSEC
    if layout.has("accel_misalignment"):
        est.accel_misalignment = np.array([[0, -7, 3], [8, 0, -4], [2, 6, 0]]) * units.ARCSEC
    if layout.has("accel_g2_sensitivity"):
        est.accel_g2_sensitivity = np.array([20.0, -15.0, 10.0]) * units.MICRO_G / units.G0**2
    if layout.has("accel_cross_coupling"):
        est.accel_cross_coupling = np.array([-8.0, 12.0, 5.0]) * units.MICRO_G / units.G0**2
    if layout.has("gyro_g_sensitivity"):
        est.gyro_g_sensitivity = np.arange(9.0).reshape(3, 3) * 1e-3 * units.DEG_PER_HR / units.G0
    return est


def _nav0(flat: bool) -> np.ndarray:
    nav = np.zeros(NAV_SIZE)
    if flat:
        nav[NAV.position] = [120.0, -40.0, -300.0]
    else:
        nav[NAV.position] = [37.5 * units.DEG, 126.9 * units.DEG, 3000.0]
    C = rotvec_to_dcm(np.array([0.17, 0.09, 0.7]))
    nav[NAV.velocity] = [150.0, 80.0, -5.0]
    nav[NAV.quaternion] = dcm_to_quat(C)
    nav[NAV.previous_velocity] = nav[NAV.velocity] - np.array([1.0, -0.5, 0.2]) * T
    nav[NAV.has_previous] = 1.0
    return nav


def _step(
    nav: np.ndarray, est: SensorEstimates, layout: StateLayout, flat: bool, P0: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    dtheta, dv = _raw(1)
    prev = (dtheta[0] * 0.9, dv[0] * 1.1)
    c = compensate(dtheta, dv, H, est, N, prev, "one-plus-previous")
    nav = nav.copy()
    iv = Intervals(1, c.increments, c.regressor, np.zeros(1), c.rectification)
    st = propagate_stretch(
        flat=flat, gravity=9.80665, T=T, nav=nav, intervals=iv,
        noise=noise_vector(1e-6, 1e-5, H), q_sensor=np.full(layout.sensor_size, 1e-20),
        layout=layout, P0=P0,
    )  # fmt: skip
    return nav, st.Phi, st.sigma[0]


def _plus(
    nav: np.ndarray, est: SensorEstimates, layout: StateLayout, flat: bool, dx: np.ndarray
) -> tuple[np.ndarray, SensorEstimates]:
    out = nav.copy()
    correct_nav(out, dx, FlatEarth() if flat else Wgs84())
    e = est.copy()
    e.correct(layout, dx)
    return out, e


def _minus(a: np.ndarray, b: np.ndarray, flat: bool) -> np.ndarray:
    """Error of navigation state ``a`` relative to ``b`` (a = b (+) out), 9 entries."""
    att = dcm_to_rotvec(quat_to_dcm(a[6:10]) @ quat_to_dcm(b[6:10]).T)
    earth = FlatEarth() if flat else Wgs84()
    return np.concatenate(
        [att, a[NAV.velocity] - b[NAV.velocity], earth.offset(b[NAV.position], a[NAV.position])]
    )


def _scales(layout: StateLayout) -> np.ndarray:
    return np.concatenate([np.full(b.size, SCALE[b.name]) for b in layout.blocks])


@pytest.mark.parametrize("flat", [False, True], ids=["wgs84", "flat"])
@pytest.mark.parametrize("blocks", [("beta",), OPTIONAL], ids=["21-state", "all-blocks"])
def test_transition_matches_finite_differences(flat: bool, blocks: tuple[str, ...]) -> None:
    layout = StateLayout(blocks)
    est = _estimates(layout)
    nav = _nav0(flat)
    P0 = np.eye(layout.size) * 1e-12
    nav1, Phi, _ = _step(nav, est, layout, flat, P0)
    S = _scales(layout)
    n = layout.size
    Phi_fd = np.zeros((n, n))
    for j in range(n):
        eps = (1e-2 if j < NAV_ERROR_SIZE else 1.0) * S[j]
        cols = []
        for sign in (1.0, -1.0):
            dx = np.zeros(n)
            dx[j] = sign * eps
            nav_p, est_p = _plus(nav, est, layout, flat, dx)
            # the "true" run compensates with the true (perturbed) parameters
            out, _, _ = _step(nav_p, est_p, layout, flat, P0)
            cols.append(np.concatenate([_minus(out, nav1, flat), dx[layout.sensors]]))
        Phi_fd[:, j] = (cols[0] - cols[1]) / (2 * eps)
    err = (Phi - Phi_fd) * S[None, :] / S[:, None]
    worst = np.unravel_index(np.argmax(np.abs(err)), err.shape)
    assert np.abs(err).max() < 1e-6, (
        f"{layout.names[worst[0]]} / {layout.names[worst[1]]}: analytic "
        f"{Phi[worst]:.6e}, finite difference {Phi_fd[worst]:.6e}"
    )
    # One step's sensor columns are small in those units, so hold each to its own size
    # too, in the rows it drives directly (attitude for gyro errors, velocity for
    # accelerometer errors). The filter treats the interval's error as one error at the
    # end of the interval: exact for biases under a uniform rotation, first order in the
    # interval's rotation (1e-3 rad here) for errors that vary from sample to sample.
    gyro_side = {
        "gyro_bias",
        "gyro_bias_gm",
        "beta",
        "gyro_scale_factor",
        "gyro_misalignment",
        "gyro_g_sensitivity",
    }
    for b in layout.sensor_blocks:
        rows = slice(0, 3) if b.name in gyro_side else slice(3, 6)
        exact = b.name in ("gyro_bias", "accel_bias", "gyro_bias_gm", "accel_bias_gm")
        for j in range(layout.slice(b.name).start, layout.slice(b.name).stop):
            col, col_fd = Phi[rows, j], Phi_fd[rows, j]
            size = np.abs(col_fd).max()
            assert size > 0.0, layout.names[j]
            assert np.abs(col - col_fd).max() <= (5e-4 if exact else 2e-3) * size, (
                layout.names[j],
                col,
                col_fd,
            )


@pytest.mark.parametrize("flat", [False, True], ids=["wgs84", "flat"])
def test_compiled_step_matches_the_mechanization(flat: bool) -> None:
    """Same increments through the compiled loop and ``Mechanization.step`` (models/)."""
    layout = StateLayout(["beta"])
    est = _estimates(layout)
    dtheta, dv = _raw(1)
    prev = (dtheta[0] * 0.9, dv[0] * 1.1)
    c = compensate(dtheta, dv, H, est, N, prev, "one-plus-previous")
    nav = _nav0(flat)
    nav[NAV.has_previous] = 0.0  # no previous epoch: both extrapolate nothing
    nav1, _, _ = _step(nav, est, layout, flat, np.eye(layout.size) * 1e-12)
    earth = FlatEarth() if flat else Wgs84()
    mech = Mechanization(
        earth, T, NavState(nav[NAV.position], nav[NAV.velocity], nav[NAV.quaternion]), H
    )
    inc = c.increments
    s = mech.step(inc.phi[0], inc.dv_b[0], inc.dp_b[0])
    assert np.abs(_minus(nav1, np.concatenate([s.position, s.v_n, s.q_nb]), flat)).max() < 1e-9


def _point(flat: bool) -> meas.NavPoint:
    nav = _nav0(flat)
    return meas.NavPoint(
        10.0,
        nav[NAV.position],
        nav[NAV.velocity],
        nav[NAV.quaternion],
        np.array([1.0, -0.5, 0.2]),
        np.array([0.02, -0.03, 0.05]),
    )


def _shift(p: meas.NavPoint, dx: np.ndarray, flat: bool) -> meas.NavPoint:
    earth = FlatEarth() if flat else Wgs84()
    return meas.NavPoint(
        p.t,
        earth.displace(p.position, dx[NAV_ERROR["position"]]),
        p.v_n + dx[NAV_ERROR["velocity"]],
        quat_multiply(rotvec_to_quat(dx[NAV_ERROR["attitude"]]), p.q_nb),
        p.a_n,
        p.w_nb_b,
    )


@pytest.mark.parametrize("flat", [False, True], ids=["wgs84", "flat"])
@pytest.mark.parametrize(
    "kind", ["gnss_position", "gnss_velocity", "attitude", "zero_velocity", "fixed_position"]
)
def test_measurement_matrices_match_finite_differences(flat: bool, kind: str) -> None:
    """``y(x (+) dx) = y(x) - H dx``: the residual falls by what the error explains."""
    layout = StateLayout(["beta"])
    p = _point(flat)
    lever = np.array([2.0, -0.4, -1.2])
    earth = FlatEarth() if flat else Wgs84()
    z_pos = p.position.copy()
    # a reference near the extrapolated attitude: H is the linearization about zero residual
    q_pred = quat_multiply(p.q_nb, rotvec_to_quat(p.w_nb_b * 0.004))
    q_ref = quat_multiply(rotvec_to_quat(np.array([2e-5, -1e-5, 3e-5])), q_pred)
    t = p.t + 0.004

    def y(point: meas.NavPoint) -> tuple[np.ndarray, np.ndarray]:
        if kind == "gnss_position":
            m = meas.gnss_position(layout, earth, point, t, z_pos, np.ones(3), lever)
        elif kind == "gnss_velocity":
            m = meas.gnss_velocity(layout, point, t, np.zeros(3), np.ones(3), lever)
        elif kind == "attitude":
            m = meas.attitude(layout, point, t, q_ref, np.ones(3))
        elif kind == "zero_velocity":
            m = meas.zero_velocity(layout, point, t, 0.1)
        else:
            m = meas.fixed_position(layout, earth, point, t, z_pos, 0.1)
        return m.y, m.H

    _, H0 = y(p)
    S = _scales(layout)
    H_fd = np.zeros_like(H0)
    for j in range(9):
        eps = 1e-3 * S[j]
        dx = np.zeros(layout.size)
        dx[j] = eps
        yp, _ = y(_shift(p, dx, flat))
        dx[j] = -eps
        ym, _ = y(_shift(p, dx, flat))
        H_fd[:, j] = -(yp - ym) / (2 * eps)
    err = (H0 - H_fd) * S[None, :]
    assert np.abs(err).max() < 1e-6 * np.abs(H0 * S[None, :]).max()
    assert np.abs(H0).max() > 0.0
