"""Noise measured on a static stretch: the Allan fit, the detector and what the filter takes.

Reference values are the seeded inputs themselves: white noise of a stated
density, a stated vibration and bias, a stated motion. Statistical bounds are
three of the estimator's own relative sigmas (``white_noise_rel_sigma``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexobs.datasets.importer import stated_sensor_model
from flexobs.estimators import static_noise as sn
from flexobs.estimators.config import EskfConfig, load_config, resolve_model
from flexobs.models import units

H = 0.01
G = 9.80665


def _static_log(
    seconds: float, arw: float, vrw: float, seed: int, vib_m_per_s: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """A resting IMU: Earth-rate-sized constant rate, gravity, white noise, 25 Hz vibration."""
    rng = np.random.default_rng(seed)
    n = round(seconds / H)
    w = np.array([3e-5, -2e-5, 6e-5])
    f = np.array([0.02, -0.01, -G])
    dth = w * H + arw * math.sqrt(H) * rng.standard_normal((n, 3))
    dv = f * H + vrw * math.sqrt(H) * rng.standard_normal((n, 3))
    if vib_m_per_s:
        # a bounded vibration velocity v(t) = V sin(2 pi 25 t): its increments telescope
        t = H * np.arange(n + 1)
        v = vib_m_per_s * np.sin(2 * np.pi * 25.3 * t)
        dv[:, 2] += np.diff(v)
    return dth, dv


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_allan_fit_recovers_white_noise_within_three_sigma(seed: int) -> None:
    arw = 1.4 * units.DEG_PER_SQRT_HR
    vrw = 260.0 * units.MICRO_G_PER_SQRT_HZ
    dth, dv = _static_log(60.0, arw, vrw, seed, vib_m_per_s=0.003)
    got, sigma = sn.allan_white_noise(dth, H)
    assert abs(got - arw) < 3.0 * sigma and sigma < 0.1 * arw
    # the vibration (3 mm/s at 25 Hz, as an idling engine gives) is not taken for noise
    got, sigma = sn.allan_white_noise(dv, H)
    assert abs(got - vrw) < 3.0 * sigma and sigma < 0.1 * vrw
    # whereas the plain 1-s Allan deviation takes it in: the fit is what separates them
    one = math.sqrt(sn.allan_variance(dv, H, 100) * 1.0)
    assert one > vrw + 5.0 * sigma


@pytest.mark.parametrize(("vibration", "rel"), [(0.0, 0.034), (0.003, 0.063)])
def test_stated_sigma_of_the_fit_matches_its_scatter(vibration: float, rel: float) -> None:
    # 200 seeded minutes; the sigmas quoted in the module docstring
    vrw = 260.0 * units.MICRO_G_PER_SQRT_HZ
    fits = [
        sn.allan_white_noise(_static_log(60.0, 1e-4, vrw, 100 + s, vibration)[1], H)
        for s in range(200)
    ]
    got = np.array([f[0] for f in fits]) / vrw
    sigma = np.array([f[1] for f in fits]) / vrw
    z = (got - 1.0) / sigma
    # the standard deviation of 200 normal z-scores is within 1 +- 0.15 (3 of its sigmas, 0.05)
    assert abs(np.std(z) - 1.0) < 0.15
    # the non-negative quantization term takes up some white noise: the fit reads low by
    # about half its sigma (measured -0.46 and +0.05), never high
    assert -0.7 < np.mean(z) < 3.0 / math.sqrt(200)
    assert np.median(sigma) == pytest.approx(rel, rel=0.15)


def test_strong_vibration_leaves_the_white_noise_unresolved_and_says_so() -> None:
    vrw = 10.0 * units.MICRO_G_PER_SQRT_HZ  # navigation grade under 1 cm/s of vibration
    got, sigma = sn.allan_white_noise(_static_log(60.0, 1e-6, vrw, 9, 0.01)[1], H)
    assert got - 3.0 * sigma < vrw  # cannot show the grade optimistic


def test_detector_finds_the_rest_before_the_motion() -> None:
    rng = np.random.default_rng(5)
    n = round(100.0 / H)
    t = H * np.arange(1, n + 1)
    dth = 0.5 * units.DEG_PER_SQRT_HR * math.sqrt(H) * rng.standard_normal((n, 3))
    dv = np.tile([0.0, 0.0, -G * H], (n, 1)) + 1e-4 * rng.standard_normal((n, 3))
    # at rest for 40 s, then stop-and-go (0.5 m/s^2 over 8 s cycles) and weaving turns
    # (5 deg/s over 11 s cycles): a constant acceleration or turn would look like rest
    # to an IMU alone (the GNSS check of ``measure`` tells them apart)
    dv[:, 0] += np.where(t > 40.0, 0.5 * H * np.sin(2 * np.pi * (t - 40.0) / 8.0), 0.0)
    dth[:, 2] += np.where(t > 40.0, 5.0 * units.DEG * H * np.sin(2 * np.pi * t / 11.0), 0.0)
    found = sn.find_static(dth, dv, H, 20.0)
    assert found is not None
    a, b = found
    assert a == 0 and 39.0 <= b * H <= 40.0
    # nothing at rest of 50 s
    assert sn.find_static(dth, dv, H, 50.0) is None


def test_detector_ends_the_rest_where_a_vibration_starts() -> None:
    # a shaker dwell from 40 s: 1 g at 80 Hz, which the 1-s means do not see
    dth, dv = _static_log(100.0, 0.5 * units.DEG_PER_SQRT_HR, 50 * units.MICRO_G_PER_SQRT_HZ, 4)
    t = H * np.arange(dv.shape[0] + 1)
    v = np.where(t > 40.0, G / (2 * np.pi * 80.0), 0.0) * np.sin(2 * np.pi * 80.0 * t)
    dv[:, 0] += np.diff(v)
    found = sn.find_static(dth, dv, H, 20.0)
    assert found is not None
    assert found[0] == 0 and 38.0 <= found[1] * H <= 40.0


def _model_for(grade: str, config: EskfConfig | None = None):  # type: ignore[no-untyped-def]
    return resolve_model(config or load_config(None), stated_sensor_model(grade))


def _found(arw: float, vrw: float, g_bias: float, a_bias: float) -> sn.StaticNoise:
    # measured to 4 % (1-sigma), about what a minute gives
    return sn.StaticNoise(0.0, 60.0, arw, 0.04 * arw, vrw, 0.04 * vrw, g_bias, a_bias, {}, {})


def test_a_unit_that_meets_its_grade_keeps_the_grade() -> None:
    model = _model_for("automotive-mems")
    # measured 5 % above the data sheet (inside 3 sigma of the estimate), biases inside 3 sigma
    found = _found(1.05 * model.arw, 1.05 * model.vrw, 2.0 * units.DEG_PER_HR * 100, 0.0)
    out, rec = sn.apply(model, found, "inflate")
    assert out.arw == model.arw and out.vrw == model.vrw
    np.testing.assert_array_equal(out.prior_sigma, model.prior_sigma)
    assert rec.used == rec.grade


def test_a_worse_unit_gets_its_measured_noise_and_never_less_than_the_grade() -> None:
    model = _model_for("automotive-mems")
    L = model.layout
    found = _found(4.0 * model.arw, 0.5 * model.vrw, 0.0, 8000 * units.MICRO_G)
    out, rec = sn.apply(model, found, "inflate")
    assert out.arw == 4.0 * model.arw
    assert out.vrw == model.vrw  # lower than the data sheet: kept at the data sheet
    accel = out.prior_sigma[L.slice("accel_bias").start - 9 : L.slice("accel_bias").stop - 9]
    np.testing.assert_allclose(accel, 8000 * units.MICRO_G)  # beyond 3 sigma of 2000
    assert rec.report()["arw"]["used"] == pytest.approx(4.0 * 0.35, rel=0.01)
    # asked for: the measured white noise even below the data sheet
    out, _ = sn.apply(model, found, "replace")
    assert out.vrw == 0.5 * model.vrw


def test_a_worse_unit_gets_its_bias_instability_raised_by_its_white_noise_ratio() -> None:
    """ARW measured 4 times the sheet's, VRW 3 times: the Gauss-Markov sigma of each bias
    scales by that ratio and its driving noise (``2 sigma^2 / tau``) by the square; the
    turn-on biases keep their priors. A unit at its sheet keeps the sheet's instability."""
    model = _model_for("automotive-mems")
    L = model.layout
    found = _found(4.0 * model.arw, 3.0 * model.vrw, 0.0, 0.0)
    out, rec = sn.apply(model, found, "inflate")
    for block, ratio in (("gyro_bias_gm", 4.0), ("accel_bias_gm", 3.0)):
        part = slice(L.slice(block).start - 9, L.slice(block).stop - 9)
        np.testing.assert_allclose(out.prior_sigma[part], ratio * model.prior_sigma[part])
        np.testing.assert_allclose(out.random_walk[part], ratio**2 * model.random_walk[part])
    for block in ("gyro_bias", "accel_bias"):
        part = slice(L.slice(block).start - 9, L.slice(block).stop - 9)
        np.testing.assert_array_equal(out.prior_sigma[part], model.prior_sigma[part])
    assert rec.report()["bias_instability_ratio"] == pytest.approx({"gyro": 4.0, "accel": 3.0})
    assert "bias instability gyro x4, accel x3" in rec.line()
    # the instability carried in the bias block's random walk (no Gauss-Markov block)
    plain = _model_for("automotive-mems", load_config(None, {"filter.states": []}))
    out, _ = sn.apply(plain, found, "inflate")
    gb = slice(plain.layout.slice("gyro_bias").start - 9, plain.layout.slice("gyro_bias").stop - 9)
    np.testing.assert_allclose(out.random_walk[gb], 16.0 * plain.random_walk[gb])
    # at the sheet: nothing raised
    out, rec = sn.apply(model, _found(model.arw, model.vrw, 0.0, 0.0), "inflate")
    np.testing.assert_array_equal(out.random_walk, model.random_walk)
    assert rec.report()["bias_instability_ratio"] == {"gyro": 1.0, "accel": 1.0}


def test_static_estimate_is_a_configuration_key() -> None:
    assert load_config(None).noise.static_estimate == "inflate"
    cfg = load_config(None, {"noise.static_estimate": "off"})
    assert cfg.noise.static_estimate == "off"
