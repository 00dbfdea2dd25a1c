"""The filter's sensor model: which errors a grade makes it carry, and the Gauss-Markov blocks.

The Gauss-Markov parts of the biases are exact first-order processes: over
``m`` navigation steps of ``T`` the transition is ``exp(-m T / tau)`` and the
driving noise ``sigma^2 (1 - exp(-2 m T / tau))`` (the discrete process of the
truth model, :mod:`flexobs.models.sensors`), which the per-step noise
``sigma^2 (1 - exp(-2 T / tau))`` accumulates to exactly that.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexobs.datasets.data import SensorModel
from flexobs.estimators.compensation import SensorEstimates, compensate
from flexobs.estimators.config import load_config, resolve_model
from flexobs.estimators.problem import Intervals
from flexobs.estimators.propagation import noise_vector, propagate_stretch
from flexobs.estimators.state import NAV, NAV_SIZE, StateLayout
from flexobs.models import units
from flexobs.models.rotations import dcm_to_quat, rotvec_to_dcm
from flexobs.models.sensors import ImuErrorSpec

H = 1.0 / 2000.0
N = 20
T = N * H


def _grade() -> SensorModel:
    return SensorModel.from_spec(ImuErrorSpec.preset("navigation"), "navigation")


def test_navigation_grade_carries_every_error_it_states() -> None:
    model = resolve_model(load_config(None), _grade())
    assert model.layout.optional == (
        "gyro_bias_gm",
        "accel_bias_gm",
        "beta",
        "gyro_scale_factor",
        "gyro_misalignment",
        "accel_scale_factor",
        "accel_misalignment",
        "accel_g2_sensitivity",
        "accel_cross_coupling",
    )  # no g-sensitivity: the grade states none
    L = model.layout
    names = L.names[L.sensors]
    sig = dict(zip(names, model.prior_sigma, strict=True))
    tau = dict(zip(names, model.correlation_time, strict=True))
    psd = dict(zip(names, model.random_walk, strict=True))
    # the data sheet of ImuErrorSpec.navigation, SI
    assert sig["gyro_bias_x"] == pytest.approx(0.005 * units.DEG_PER_HR)
    assert sig["gyro_bias_gm_x"] == pytest.approx(0.003 * units.DEG_PER_HR)
    assert tau["gyro_bias_gm_x"] == 3600.0 and math.isinf(tau["gyro_bias_x"])
    assert psd["gyro_bias_x"] == 0.0
    assert psd["accel_bias_gm_z"] == pytest.approx(2 * (5.0 * units.MICRO_G) ** 2 / 600.0)
    assert sig["gyro_misalignment_zx"] == pytest.approx(3.0 * units.ARCSEC)
    assert sig["accel_misalignment_xy"] == pytest.approx(5.0 * units.ARCSEC)
    assert sig["accel_scale_factor_z"] == pytest.approx(50.0 * units.PPM)


def test_configured_blocks_and_zeroed_errors_shape_the_state() -> None:
    g = _grade()
    assert resolve_model(load_config(None, {"filter.states": ["beta"]}), g).layout.size == 21
    # an error set to zero in [noise] is not carried by default
    cfg = load_config(None, {"noise.gyro_misalignment_arcsec": 0.0})
    assert not resolve_model(cfg, g).layout.has("gyro_misalignment")
    # without a Gauss-Markov part the bias is one random walk (the classical model)
    cfg = load_config(None, {"noise.accel_bias_instability_micro_g": 0.0})
    m = resolve_model(cfg, g)
    assert not m.layout.has("accel_bias_gm") and m.layout.has("gyro_bias_gm")
    assert m.prior_sigma[m.layout.index("accel_bias_x") - m.layout.sensors.start] == pytest.approx(
        25.0 * units.MICRO_G
    )


def test_gauss_markov_blocks_propagate_as_the_exact_process() -> None:
    layout = StateLayout(["gyro_bias_gm", "accel_bias_gm"])
    tau_g, tau_a = 3600.0, 600.0
    sg, sa = 0.003 * units.DEG_PER_HR, 5.0 * units.MICRO_G
    ns, s0 = layout.sensor_size, layout.sensors.start
    q = np.zeros(ns)
    tau = np.full(ns, math.inf)
    for name, s, t in (("gyro_bias_gm", sg, tau_g), ("accel_bias_gm", sa, tau_a)):
        k = layout.slice(name)
        q[k.start - s0 : k.stop - s0] = 2 * s * s / t
        tau[k.start - s0 : k.stop - s0] = t
    steps = 500
    dtheta = np.tile(np.array([1e-3, -2e-3, 5e-3]) * H, (N * steps, 1))
    dv = np.tile(np.array([0.1, 0.2, -9.8]) * H, (N * steps, 1))
    c = compensate(dtheta, dv, H, SensorEstimates(), N, None, "one-plus-previous")
    nav = np.zeros(NAV_SIZE)
    nav[NAV.position] = [37.5 * units.DEG, 126.9 * units.DEG, 100.0]
    nav[NAV.quaternion] = dcm_to_quat(rotvec_to_dcm(np.array([0.01, 0.02, 0.5])))
    iv = Intervals(1, c.increments, c.regressor, np.zeros(steps))
    st = propagate_stretch(
        flat=False, gravity=0.0, T=T, nav=nav, intervals=iv,
        noise=noise_vector(0.0, 0.0, H), q_sensor=q, layout=layout,
        P0=np.eye(layout.size) * 1e-20, decay=np.exp(-T / tau),
    )  # fmt: skip
    span = steps * T
    for name, s, t in (("gyro_bias_gm", sg, tau_g), ("accel_bias_gm", sa, tau_a)):
        k = layout.slice(name)
        assert np.allclose(np.diag(st.Phi[k, k]), math.exp(-span / t), rtol=1e-12, atol=0)
        exact = s * s * -math.expm1(-2 * span / t)
        assert np.allclose(np.diag(st.Q[k, k]), exact, rtol=1e-9, atol=0)
    # the turn-on constants keep their value
    k = layout.slice("gyro_bias")
    assert np.array_equal(np.diag(st.Phi[k, k]), np.ones(3))
    # a Gauss-Markov bias drives the attitude as the bias does: same columns
    kb, kx = layout.slice("gyro_bias"), layout.slice("gyro_bias_gm")
    decay_g = math.exp(-T / tau_g)
    # the first step's column is the same; later ones see the decayed state
    assert np.allclose(st.Phi[0:3, kx], st.Phi[0:3, kb], rtol=2 * (1 - decay_g) * steps)


def test_decay_of_the_estimates() -> None:
    est = SensorEstimates(
        gyro_bias=np.ones(3), gyro_bias_gm=np.full(3, 2.0), accel_bias_gm=np.full(3, 3.0)
    )
    est.decay(60.0, 3600.0, math.inf)
    assert np.allclose(est.gyro_bias_gm, 2.0 * math.exp(-60.0 / 3600.0))
    assert np.array_equal(est.accel_bias_gm, np.full(3, 3.0))
    assert np.array_equal(est.gyro_bias, np.ones(3))
