r"""The smoother's own pieces of the graph against numerical derivatives and the mechanization.

- The flexure gain ``g`` (``estimators/smoother/graph.py``): the flexure of
  each navigation step changes the interval's rotation as the effective gyro
  bias ``g beta`` changes GTSAM's prediction, to first order. Both sides are
  central differences: the left of the exact rotation product with each
  step's increment less its flexure rotation ``M_s beta``; the right of
  GTSAM's prediction with the bias ``g beta`` (its first-order bias
  correction). The body
  rotates and the regressors change within the interval, so the plain mean
  of ``M_s`` (what a constant-rate approximation would give) is off by far
  more than the tolerance.
- The linear factors of the effective-bias formulation keep their constant
  term under relinearization when the linearization point is passed (and
  report zero error without it, the pitfall that made this test necessary).
"""

from __future__ import annotations

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B

from flexobs.estimators.smoother.graph import F, flexure_gain, flexure_rows, right_jacobian
from flexobs.models import units
from flexobs.models.rotations import dcm_to_rotvec, rotvec_to_dcm

T = 0.01
STEPS = 100


def _interval(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A rotating, accelerating body over one second: increments and flexure regressors."""
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    t = (np.arange(STEPS) + 0.5) * T
    # turn and roll at a few tenths of a rad/s, varying within the interval
    w = np.column_stack([0.3 * np.sin(2.0 * t), 0.2 + 0.1 * t, -0.25 * np.cos(3.0 * t)])
    phi = w * T + 1e-4 * rng.standard_normal((STEPS, 3)) * T
    dv = np.column_stack([0.5 + 0 * t, 0.2 * t, -9.8 + 0.1 * np.sin(t)]) * T
    # rectified products that switch on halfway (a dwell starting), (m/s^2) rad per step
    reg = np.zeros((STEPS, 3))
    reg[STEPS // 2 :] = np.array([2.0, -1.0, 0.5]) * 1e-3 * T
    reg += 2e-4 * T * rng.standard_normal((STEPS, 3))
    return phi, dv, reg


def _params() -> gtsam.PreintegrationParams:
    p = gtsam.PreintegrationParams.MakeSharedD(units.G0)
    p.setGyroscopeCovariance(1e-12 * np.eye(3))
    p.setAccelerometerCovariance(1e-8 * np.eye(3))
    p.setIntegrationCovariance(1e-14 * np.eye(3))
    return p


def _pim(phi: np.ndarray, dv: np.ndarray) -> gtsam.PreintegratedImuMeasurements:
    pim = gtsam.PreintegratedImuMeasurements(_params())
    for s in range(phi.shape[0]):
        pim.integrateMeasurement(dv[s] / T, phi[s] / T, T)
    return pim


def _predicted(pim: gtsam.PreintegratedImuMeasurements, gyro_bias: np.ndarray) -> np.ndarray:
    """GTSAM's predicted rotation with a gyro bias (its first-order bias correction), (3, 3)."""
    state = gtsam.NavState(gtsam.Rot3(), np.zeros(3), np.zeros(3))
    bias = gtsam.imuBias.ConstantBias(np.zeros(3), gyro_bias)
    return np.asarray(pim.predict(state, bias).attitude().matrix())


def _exact(phi: np.ndarray) -> np.ndarray:
    """The exact rotation of the increments, ``exp(phi_0) ... exp(phi_(m-1))``."""
    C = np.eye(3)
    for p in phi:
        C = C @ rotvec_to_dcm(p)
    return C


def test_right_jacobian_is_the_derivative_of_exp() -> None:
    """``exp(phi + d) = exp(phi) exp(J_r(phi) d)`` to first order (central differences)."""
    phi = np.array([0.3, -0.2, 0.5])
    J = right_jacobian(phi)
    eps = 1e-6
    num = np.empty((3, 3))
    for a in range(3):
        d = np.zeros(3)
        d[a] = eps
        plus = rotvec_to_dcm(phi).T @ rotvec_to_dcm(phi + d)
        minus = rotvec_to_dcm(phi).T @ rotvec_to_dcm(phi - d)
        num[:, a] = (dcm_to_rotvec(plus) - dcm_to_rotvec(minus)) / (2 * eps)
    np.testing.assert_allclose(J, num, rtol=0, atol=1e-9)


def test_flexure_gain_matches_the_numerical_derivative() -> None:
    phi, dv, reg = _interval(seed=81)
    pim = _pim(phi, dv)
    g = flexure_gain(phi, reg, T, pim)
    M = flexure_rows(reg)
    R_ex, R_g = _exact(phi), _predicted(pim, np.zeros(3))
    # step in beta: a rotation of about 1e-6 rad over the interval
    eps = 1e-4
    by_flexure = np.empty((3, 6))
    by_bias = np.empty((3, 6))
    for c in range(6):
        d = np.zeros(6)
        d[c] = eps
        # flexure in the measured increments is what the compensation would remove
        # both as rotations of the body at the interval's end
        plus = dcm_to_rotvec(R_ex.T @ _exact(phi - M @ d))
        minus = dcm_to_rotvec(R_ex.T @ _exact(phi + M @ d))
        by_flexure[:, c] = (plus - minus) / (2 * eps)
        plus = dcm_to_rotvec(R_g.T @ _predicted(pim, g @ d))
        minus = dcm_to_rotvec(R_g.T @ _predicted(pim, -(g @ d)))
        by_bias[:, c] = (plus - minus) / (2 * eps)
    scale = np.abs(by_flexure).max()
    np.testing.assert_allclose(by_bias, by_flexure, rtol=0, atol=1e-6 * scale)
    # the plain mean of the flexure rates would not pass
    g_mean = M.sum(axis=0) / (STEPS * T)
    assert np.abs(g_mean - g).max() > 100 * 1e-6 * np.abs(g).max()


def test_linear_factor_needs_its_linearization_point() -> None:
    """``LinearContainerFactor`` over a bias and beta: exact error with the point, zero without."""
    G = np.zeros((6, 6))
    G[3:6] = np.arange(18.0).reshape(3, 6) * 1e-2
    sigma = np.full(6, 1e-3)
    jf = gtsam.JacobianFactor(
        B(0), np.eye(6), F, -G, np.zeros(6), gtsam.noiseModel.Diagonal.Sigmas(sigma)
    )
    zero = gtsam.Values()
    zero.insert(B(0), gtsam.imuBias.ConstantBias())
    zero.insert(F, np.zeros(6))
    with_point = gtsam.LinearContainerFactor(jf, zero)
    without = gtsam.LinearContainerFactor(jf)
    x = gtsam.Values()
    acc, gyro, beta = (
        np.array([1e-4, 2e-4, -1e-4]),
        np.array([3e-6, -1e-6, 2e-6]),
        np.ones(6) * 1e-5,
    )
    x.insert(B(0), gtsam.imuBias.ConstantBias(acc, gyro))
    x.insert(F, beta)
    r = (np.concatenate([acc, gyro]) - G @ beta) / sigma
    assert with_point.error(x) == np.float64(0.5 * r @ r) or np.isclose(
        with_point.error(x), 0.5 * r @ r, rtol=1e-12
    )
    assert without.error(x) == 0.0
