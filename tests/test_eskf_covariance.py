"""The filter's propagated covariance against Monte Carlo runs of the nonlinear system.

The filter propagates ``P = Phi P0 Phi^T + Q`` over half a second of a
turning, vibrating flight. Monte Carlo: draw the initial error (navigation
and sensor parameters) from ``P0``, white gyro and accelerometer noise
(ARW, VRW) on every sample and a random walk of each bias, run the nonlinear
mechanization with the true parameters, and take the sample covariance of
the final errors. In correlation units (``D P D`` with ``D = diag(P)^-1/2``)
the relative Frobenius difference must stay below 0.1; its sampling error
for ``R`` runs and ``n`` states is about ``sqrt(n / R)`` (0.06 here), so the
bound leaves room for that and little else.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexobs.estimators.compensation import SensorEstimates, compensate
from flexobs.estimators.problem import Intervals
from flexobs.estimators.propagation import correct_nav, noise_vector, propagate_stretch
from flexobs.estimators.state import NAV, NAV_ERROR_SIZE, NAV_SIZE, OPTIONAL, StateLayout
from flexobs.models import units
from flexobs.models.earth import Wgs84
from flexobs.models.rotations import (
    dcm_to_quat,
    dcm_to_rotvec,
    quat_to_dcm,
    rotvec_to_dcm,
)
from flexobs.models.strapdown import NavigationIncrements

H = 1.0 / 2000.0
N = 20
T = N * H
STEPS = 50
RUNS = 6000


def _raw() -> tuple[np.ndarray, np.ndarray]:
    t = H * np.arange(1, N * STEPS + 1)
    nu = 2 * np.pi * 150.0
    integ = (np.cos(nu * (t - H)) - np.cos(nu * t))[:, None] / nu
    dtheta = np.array([0.05, -0.02, 0.1]) * H + np.array([0.01, 0.008, -0.006]) * integ
    dv = np.array([2.0, 1.0, -9.8]) * H + np.array([8.0, -5.0, 6.0]) * integ
    return dtheta, dv


def _run(
    nav0: np.ndarray,
    est: SensorEstimates,
    layout: StateLayout,
    d: np.ndarray,
    u: np.ndarray,
    P0: np.ndarray,
    noise: np.ndarray,
    q_sensor: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    c = compensate(d, u, H, est, N, None, "one-plus-previous")
    nav = nav0.copy()
    iv = Intervals(1, c.increments, c.regressor, np.zeros(STEPS))
    st = propagate_stretch(
        flat=False, gravity=0.0, T=T, nav=nav, intervals=iv, noise=noise,
        q_sensor=q_sensor, layout=layout, P0=P0,
    )  # fmt: skip
    return nav, st.Phi @ P0 @ st.Phi.T + st.Q, st.sigma[-1]


@pytest.mark.slow
def test_propagated_covariance_matches_monte_carlo() -> None:
    layout = StateLayout(["beta"])
    n = layout.size
    est = SensorEstimates(
        gyro_bias=np.array([0.01, -0.02, 0.015]) * units.DEG_PER_HR,
        accel_bias=np.array([50.0, -30.0, 80.0]) * units.MICRO_G,
    )
    nav0 = np.zeros(NAV_SIZE)
    nav0[NAV.position] = [37.5 * units.DEG, 126.9 * units.DEG, 3000.0]
    nav0[NAV.velocity] = [150.0, 80.0, -5.0]
    nav0[NAV.quaternion] = dcm_to_quat(rotvec_to_dcm(np.array([0.17, 0.09, 0.7])))
    nav0[NAV.previous_velocity] = nav0[NAV.velocity] - np.array([1.0, -0.5, 0.2]) * T
    nav0[NAV.has_previous] = 1.0
    # large enough that each source shows in half a second, small enough to stay linear
    sig0 = np.concatenate(
        [
            np.full(3, 20 * units.ARCSEC),
            np.full(3, 0.05),
            np.full(3, 0.5),
            np.full(3, 5.0 * units.DEG_PER_HR),
            np.full(3, 2000 * units.MICRO_G),
            np.full(6, 300 * units.ARCSEC_PER_G),
        ]
    )
    P0 = np.diag(sig0**2)
    arw, vrw = 0.5 * units.DEG_PER_SQRT_HR, 500 * units.MICRO_G_PER_SQRT_HZ
    q_bias = np.concatenate(
        [
            np.full(3, (20 * units.DEG_PER_HR) ** 2 / T),
            np.full(3, (500 * units.MICRO_G) ** 2 / T),
            np.zeros(6),
        ]
    )
    noise = noise_vector(arw, vrw, H)
    d, u = _raw()
    nav1, P, sig = _run(nav0, est, layout, d, u, P0, noise, q_bias)
    assert np.allclose(np.sqrt(np.diag(P))[:NAV_ERROR_SIZE], sig, rtol=1e-9)

    rng = np.random.default_rng(20261213)
    earth = Wgs84()
    errs = np.empty((RUNS, n))
    L0 = np.linalg.cholesky(P0)
    for r in range(RUNS):
        dx = L0 @ rng.standard_normal(n)
        nav = nav0.copy()
        correct_nav(nav, dx, earth)
        true = est.copy()
        true.correct(layout, dx)
        # the measured samples carry the noise; the true motion is what is left without it
        walk_g = np.cumsum(rng.standard_normal((N * STEPS, 3)) * np.sqrt(q_bias[0] * H), axis=0)
        walk_a = np.cumsum(rng.standard_normal((N * STEPS, 3)) * np.sqrt(q_bias[3] * H), axis=0)
        d_true = d - arw * np.sqrt(H) * rng.standard_normal(d.shape) - walk_g * H
        u_true = u - vrw * np.sqrt(H) * rng.standard_normal(u.shape) - walk_a * H
        out, _, _ = _run(nav, true, layout, d_true, u_true, P0, noise, q_bias)
        att = dcm_to_rotvec(quat_to_dcm(out[NAV.quaternion]) @ quat_to_dcm(nav1[NAV.quaternion]).T)
        dp = earth.offset(nav1[NAV.position], out[NAV.position])
        sens = dx[layout.sensors].copy()
        sens[0:3] += walk_g[-1]
        sens[3:6] += walk_a[-1]
        errs[r] = np.concatenate([att, out[NAV.velocity] - nav1[NAV.velocity], dp, sens])
    P_mc = np.cov(errs, rowvar=False)
    D = 1.0 / np.sqrt(np.diag(P))
    diff = np.linalg.norm(D[:, None] * (P_mc - P) * D[None, :]) / np.linalg.norm(
        D[:, None] * P * D[None, :]
    )
    print(f"relative Frobenius difference {diff:.4f}")
    assert diff < 0.1


@pytest.mark.parametrize("definite", [True, False])
def test_step_sigmas_and_noise_of_every_block_match_the_dense_products(definite: bool) -> None:
    """Every optional block carried (54 states), a correlated ``P0``: the kernel's 1-sigma
    after each step equals ``sqrt(diag(Phi_k P0 Phi_k^T + Q_k))`` of its own accumulated
    transition and noise (the first ``k`` steps run alone), and ``Q`` is symmetric. With
    ``P0`` only semi-definite (one state known exactly) the kernel cannot factor it and
    takes the dense product instead, with the same result."""
    layout = StateLayout(list(OPTIONAL))
    n = layout.size
    rng = np.random.default_rng(7)
    A = rng.standard_normal((n, n))
    corr = A @ A.T / n + 0.5 * np.eye(n)
    scale = np.full(n, 1e-4)
    P0 = corr * np.outer(scale, scale)
    if not definite:
        P0[5, :] = P0[:, 5] = 0.0
    est = SensorEstimates()
    nav0 = np.zeros(NAV_SIZE)
    nav0[NAV.position] = [37.5 * units.DEG, 126.9 * units.DEG, 3000.0]
    nav0[NAV.velocity] = [150.0, 80.0, -5.0]
    nav0[NAV.quaternion] = dcm_to_quat(rotvec_to_dcm(np.array([0.17, 0.09, 0.7])))
    q_sensor = np.full(layout.sensor_size, 1e-12)
    noise = noise_vector(0.01 * units.DEG_PER_SQRT_HR, 50 * units.MICRO_G_PER_SQRT_HZ, H)
    d, u = _raw()
    steps = 7
    d, u = d[: N * steps], u[: N * steps]
    c = compensate(d, u, H, est, N, None, "one-plus-previous")
    decay = np.ones(layout.sensor_size)
    decay[layout.slice("gyro_bias_gm").start - 9 : layout.slice("gyro_bias_gm").stop - 9] = np.exp(
        -T / 300.0
    )
    sig_all = None
    for k in (1, 3, steps):
        inc = NavigationIncrements(*(x[:k] for x in c.increments))
        iv = Intervals(1, inc, c.regressor[:k], np.zeros(k))
        st = propagate_stretch(
            flat=False, gravity=0.0, T=T, nav=nav0.copy(), intervals=iv, noise=noise,
            q_sensor=q_sensor, layout=layout, P0=P0, decay=decay,
        )  # fmt: skip
        np.testing.assert_array_equal(st.Q, st.Q.T)
        P = st.Phi @ P0 @ st.Phi.T + st.Q
        np.testing.assert_allclose(st.sigma[-1], np.sqrt(np.diag(P))[:NAV_ERROR_SIZE], rtol=1e-9)
        if sig_all is not None:  # the same steps give the same sigmas, however many follow
            np.testing.assert_allclose(st.sigma[: sig_all.shape[0]], sig_all, rtol=1e-12)
        sig_all = st.sigma
