r"""The smoother's sensor states (``estimators/smoother/sensors.py``) against numerical derivatives.

- The gain ``G`` of an interval: a constant sensor error (scale factor,
  misalignment, g-sensitivity, flexure) adds ``Mg_s S`` to each step's
  rotation increment and ``Ma_s S`` to its velocity increment; the effective
  bias ``G S`` must change GTSAM's prediction as those excesses do, to first
  order: the gyro columns on the predicted attitude, the accelerometer
  columns on the predicted velocity. Both sides are central differences: the
  left of the exact rotation product and velocity sum of the perturbed
  increments, the right of GTSAM's prediction with the bias (its first-order
  bias correction); relative tolerance 1e-6. The body turns, accelerates and
  vibrates within the interval, and the start attitude is not the identity
  (the accelerometer effect is in navigation axes).
- The map between the filter's sensor states and ``(B, S)`` and the
  Gauss-Markov transition against their closed forms.
"""

from __future__ import annotations

import math

import gtsam
import numpy as np

from flexobs.estimators.config import FilterModel
from flexobs.estimators.smoother.sensors import ACCEL_LINEAR, GYRO_LINEAR, SensorMap
from flexobs.estimators.state import StateLayout
from flexobs.models import units
from flexobs.models.rotations import dcm_to_rotvec, rotvec_to_dcm

T = 0.01
STEPS = 100
ALL = (
    "gyro_bias_gm",
    "accel_bias_gm",
    "beta",
    "gyro_scale_factor",
    "gyro_misalignment",
    "accel_scale_factor",
    "accel_misalignment",
    "accel_g2_sensitivity",
    "accel_cross_coupling",
    "gyro_g_sensitivity",
)


def _model(blocks: tuple[str, ...]) -> FilterModel:
    L = StateLayout(blocks)
    ns = L.sensor_size
    tau = np.full(ns, math.inf)
    rw = np.zeros(ns)
    for name, t in (("gyro_bias_gm", 3600.0), ("accel_bias_gm", 600.0)):
        if L.has(name):
            sl = slice(L.slice(name).start - 9, L.slice(name).stop - 9)
            tau[sl] = t
            rw[sl] = 2.0 * 1e-8**2 / t
    return FilterModel(L, 1e-6, 1e-5, np.full(ns, 1e-5), rw, tau)


def _interval(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A turning, accelerating, vibrating body over one second: increments and regressors."""
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    t = (np.arange(STEPS) + 0.5) * T
    w = np.column_stack([0.3 * np.sin(2.0 * t), 0.2 + 0.1 * t, -0.25 * np.cos(3.0 * t)])
    phi = w * T + 1e-4 * rng.standard_normal((STEPS, 3)) * T
    f = np.column_stack([0.5 + 0.3 * np.sin(40.0 * t), 0.2 * t, -9.8 + 0.1 * np.sin(t)])
    dv = f * T + 1e-3 * rng.standard_normal((STEPS, 3)) * T
    reg = np.array([2.0, -1.0, 0.5]) * 1e-3 * T + 2e-4 * T * rng.standard_normal((STEPS, 3))
    return phi, dv, reg


def _pim(phi: np.ndarray, dv: np.ndarray) -> gtsam.PreintegratedImuMeasurements:
    p = gtsam.PreintegrationParams.MakeSharedD(units.G0)
    p.setGyroscopeCovariance(1e-12 * np.eye(3))
    p.setAccelerometerCovariance(1e-8 * np.eye(3))
    p.setIntegrationCovariance(1e-14 * np.eye(3))
    pim = gtsam.PreintegratedImuMeasurements(p)
    for s in range(phi.shape[0]):
        pim.integrateMeasurement(dv[s] / T, phi[s] / T, T)
    return pim


START = gtsam.NavState(
    gtsam.Rot3(rotvec_to_dcm(np.array([0.1, -0.2, 2.0]))), np.zeros(3), np.array([50.0, 5.0, 0.0])
)


def _predicted(
    pim: gtsam.PreintegratedImuMeasurements, bias: np.ndarray
) -> tuple[gtsam.Rot3, np.ndarray]:
    b = gtsam.imuBias.ConstantBias(bias[0:3], bias[3:6])
    s = pim.predict(START, b)
    return s.attitude(), np.asarray(s.velocity())


def _exact(phi: np.ndarray, dv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The exact rotation product of the increments and the velocity they add (nav axes)."""
    C = np.eye(3)
    v = np.zeros(3)
    for p, u in zip(phi, dv, strict=True):
        v = v + C @ u
        C = C @ rotvec_to_dcm(p)
    return C, START.attitude().matrix() @ v


def test_sensor_gain_matches_the_numerical_derivative() -> None:
    sm = _model(ALL)
    smap = SensorMap(sm, np.zeros(sm.layout.sensor_size))
    phi, dv, reg = _interval(seed=82)
    pim = _pim(phi, dv)
    # the accelerometers' rectification regressors: f_i^2 and f_i f_p per step, (m, 6)
    f = dv / T
    rect = np.column_stack([f**2, f * f[:, [2, 0, 1]]]) * T
    G = smap.gain(phi, dv, reg, pim, START, rectification=rect)
    Mg, Ma = smap.rows(phi, dv, reg, rect)
    R0, v0 = _predicted(pim, np.zeros(6))
    R_ex, v_ex = _exact(phi, dv)
    by_increments = np.zeros((6, smap.p))
    by_bias = np.zeros((6, smap.p))
    eps = 1e-3  # about 1e-6 rad and 1e-5 m/s over the interval per unit
    for c in range(smap.p):
        d = np.zeros(smap.p)
        d[c] = eps
        sides = []
        for sign in (1.0, -1.0):
            # the excess in the compensated increments, and the bias that removes it
            R, v = _exact(phi + sign * Mg @ d, dv + sign * Ma @ d)
            Rb, vb = _predicted(pim, -sign * G @ d)
            sides.append(
                (
                    dcm_to_rotvec(R_ex.T @ R),
                    v - v_ex,
                    gtsam.Rot3.Logmap(R0.between(Rb)),
                    vb - v0,
                )
            )
        (a1, v1, ab1, vb1), (a2, v2, ab2, vb2) = sides
        by_increments[0:3, c], by_increments[3:6, c] = (a1 - a2) / (2 * eps), (v1 - v2) / (2 * eps)
        by_bias[0:3, c], by_bias[3:6, c] = (ab1 - ab2) / (2 * eps), (vb1 - vb2) / (2 * eps)
    checked = 0
    for blocks, rows in ((GYRO_LINEAR, slice(0, 3)), (ACCEL_LINEAR, slice(3, 6))):
        for name in blocks:
            cols = smap.columns(name)
            ref = by_increments[rows, cols]
            assert np.abs(ref).max() > 0.0, name
            np.testing.assert_allclose(
                by_bias[rows, cols], ref, rtol=0, atol=1e-6 * np.abs(ref).max(), err_msg=name
            )
            checked += cols.size
    assert checked == 6 + 3 + 6 + 9 + 3 + 6 + 3 + 3
    # the plain mean of the excess rates (a constant-rate approximation) would not pass
    mean = Mg.sum(axis=0) / (STEPS * T)
    cols = smap.columns("gyro_scale_factor")
    assert np.abs(mean[:, cols] - G[3:6, cols]).max() > 100 * 1e-6 * np.abs(G[3:6, cols]).max()


def test_sensor_states_map_onto_moving_parts_and_the_static_vector() -> None:
    """``B = x + G S``: the states read back from ``(B, S)`` through the Jacobian and by hand."""
    sm = _model(ALL)
    L = sm.layout
    assert L.size == 9 + 6 + 6 + 6 + 3 + 6 + 3 + 6 + 3 + 3 + 9
    smap = SensorMap(sm, np.zeros(L.sensor_size))
    # the turn-on constants join S, the Gauss-Markov parts move
    assert smap.p == L.sensor_size - 6
    names = [L.names[9 + i] for i in smap.moving]
    assert names == [f"accel_bias_gm_{a}" for a in "xyz"] + [f"gyro_bias_gm_{a}" for a in "xyz"]
    rng = np.random.default_rng(np.random.SeedSequence(5))
    G = rng.standard_normal((6, smap.p))
    for row, col in smap.constant_of.items():
        G[row, :] = 0.0
        G[row, col] = 1.0
    r = rng.standard_normal(L.sensor_size)
    x, S = smap.split(r)
    B_ = x + G @ S
    J = smap.sensor_jacobian(G)
    np.testing.assert_allclose(J @ np.concatenate([B_, S]), r, atol=1e-12)
    np.testing.assert_allclose(smap.join(x, S), r)
    # the total gyro bias (constant plus Gauss-Markov part) is what B carries in gyro rows
    const = [L.index(f"gyro_bias_{a}") - 9 for a in "xyz"]
    gm = [L.index(f"gyro_bias_gm_{a}") - 9 for a in "xyz"]
    np.testing.assert_allclose(
        B_[3:6] - (G[3:6] @ S - S[[smap.constant_of[3 + a] for a in range(3)]]), r[const] + r[gm]
    )
    # without Gauss-Markov blocks the biases themselves move and S is the rest
    plain = SensorMap(_model(("beta",)), np.zeros(12))
    assert plain.p == 6 and not plain.constant_of


def test_gauss_markov_transition_keeps_the_stationary_variance() -> None:
    sm = _model(ALL)
    fixed = np.zeros(sm.layout.sensor_size)
    fixed[sm.layout.index("gyro_bias_gm_x") - 9] = 2e-8
    smap = SensorMap(sm, fixed)
    dt = 0.7
    a, sig, c = smap.transition(dt)
    tau = np.array([600.0] * 3 + [3600.0] * 3)
    np.testing.assert_allclose(a, np.exp(-dt / tau))
    # a^2 s^2 + q_d = s^2: the prior is the stationary variance
    np.testing.assert_allclose(a**2 * smap.sigma_moving**2 + sig**2, smap.sigma_moving**2)
    # the relation holds for the whole part (fixed estimate plus correction)
    np.testing.assert_allclose(c[3], -(1.0 - a[3]) * 2e-8)
    assert np.all(c[[0, 1, 2, 4, 5]] == 0.0)
    # a random walk: A = 1 and sqrt(q dt), never below 1e-6 of the prior
    walk = SensorMap(_model(("beta",)), np.zeros(12))
    a, sig, c = walk.transition(dt)
    assert np.all(a == 1.0) and np.all(c == 0.0)
    np.testing.assert_allclose(sig, 1e-6 * walk.sigma_moving)
