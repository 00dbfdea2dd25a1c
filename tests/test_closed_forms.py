"""Closed forms against hand arithmetic, numerical means and exact simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexobs.datasets.harmonic import drift_rate, flexed_triad_rate, integrate_against_truth
from flexobs.models import closed_forms as cf
from flexobs.models import units
from flexobs.models.attitude import CONING_ALGORITHMS
from flexobs.models.flexure import BETA_NAMES, FlexureCoefficients
from flexobs.models.vibration import HarmonicMotion

RAD_S_TO_DEG_HR = 180 / math.pi * 3600


def test_eq30_at_the_papers_inputs_by_hand() -> None:
    """-(1/2) beta_yx g_y nu eps_y with 0.3 arcsec/g, 2 g, 2 pi 60 rad/s, 100 arcsec."""
    hand = -0.5 * (0.6 * math.pi / 648000) * (2 * math.pi * 60) * (100 * math.pi / 648000)
    beta = FlexureCoefficients.uniform_arcsec_per_g(0.3)
    eps = 100 * units.ARCSEC
    d = cf.sinusoidal_acceleration_drift(beta, np.full(3, 2 * units.G0), np.zeros(3), 60, eps, eps)
    assert d.total[0] == pytest.approx(hand, rel=1e-12)
    assert d.total[0] * RAD_S_TO_DEG_HR == pytest.approx(-0.05483, abs=1e-5)
    assert d.total[1] == 0.0  # sin(tau_x) = 0
    assert d.total[2] == pytest.approx(hand, rel=1e-12)  # -beta_yz g_y nu eps_y cos(0) / 2
    assert np.all(d.noncommutativity == 0.0)


def test_eq28_at_the_papers_inputs_by_hand() -> None:
    """5 deg/hr of coning seen through a 50 arcsec tilt: 5 * 50 / 206264.8 deg/hr."""
    rate = 5 * units.DEG_PER_HR
    eps = cf.coning_amplitude_for_rate(rate, 60.0)
    assert cf.coning_rate(60.0, eps, eps) == pytest.approx(rate, rel=1e-14)
    beta = FlexureCoefficients.from_arcsec_per_g(beta_zx=5.0, beta_zy=5.0)
    d = cf.constant_acceleration_drift(beta, np.array([0, 0, 10 * units.G0]), 60.0, eps, eps)
    hand = 5 * 50 * math.pi / 648000
    assert d.total[0] * RAD_S_TO_DEG_HR == pytest.approx(hand, rel=1e-12)
    assert d.total[1] * RAD_S_TO_DEG_HR == pytest.approx(hand, rel=1e-12)
    assert np.all(d.noncommutativity == 0.0)


def test_eq28_misses_the_noncommutativity_term_across_the_cone_axis() -> None:
    rate = 5 * units.DEG_PER_HR
    eps = cf.coning_amplitude_for_rate(rate, 60.0)
    beta = FlexureCoefficients.from_arcsec_per_g(beta_xz=5.0)
    d = cf.constant_acceleration_drift(beta, np.array([10 * units.G0, 0, 0]), 60.0, eps, eps)
    assert d.gyro_output[0] == 0.0
    assert d.noncommutativity[0] == pytest.approx(rate * 50 * units.ARCSEC, rel=1e-12)


def test_eq20_by_hand() -> None:
    """(alpha nu eps / 2) gamma with 0.01 deg, 2 pi 400 rad/s, 0.01 deg, 100 arcsec."""
    a = 0.01 * math.pi / 180
    hand = 0.5 * a * (2 * math.pi * 400) * a * (100 * math.pi / 648000)
    got = cf.sensor_level_drift(a, 400.0, a, 100 * units.ARCSEC, 0.0, 0.0)
    assert got == pytest.approx(hand, rel=1e-12)
    assert got * RAD_S_TO_DEG_HR == pytest.approx(0.003828, abs=1e-6)
    # the bend toward y enters with -sin(tau0)
    assert cf.sensor_level_drift(a, 400.0, a, 0.0, 1e-4, 0.5 * math.pi) == pytest.approx(
        -0.5 * a * 2 * math.pi * 400 * a * 1e-4, rel=1e-12
    )
    # small amplitude: the Bessel form reduces to eq. (20)
    exact = cf.sensor_level_drift(a, 400.0, a, 100 * units.ARCSEC, 0.0, 0.0, small_angle=False)
    assert exact == pytest.approx(got, rel=1e-8)


def _numeric_means(m: HarmonicMotion, n: int = 4096) -> tuple[np.ndarray, np.ndarray]:
    """Means over one period by the trapezoid rule (spectrally exact for periodic data)."""
    t = np.arange(n) * (m.period / n)
    w = m.body_rate(t)
    f = m.specific_force(t)
    return w.mean(axis=0), (f * w).mean(axis=0)


def test_mean_rate_and_rectified_products_against_numerical_means() -> None:
    rng = np.random.default_rng(11)
    for _ in range(5):
        m = HarmonicMotion(
            frequency_hz=rng.uniform(5, 200),
            rotvec_amplitude=rng.uniform(0, 1, 3) * 1e-4,
            rotvec_phase=rng.uniform(0, 2 * np.pi, 3),
            accel_mean=rng.normal(size=3) * 20,
            accel_amplitude=rng.uniform(0, 30, 3),
            accel_phase=rng.uniform(0, 2 * np.pi, 3),
        )
        w_mean, fw_mean = _numeric_means(m)
        scale = m.omega * 1e-8
        # closed forms are second order in the 1e-4 rad amplitudes: relative error ~1e-8
        assert np.abs(cf.mean_body_rate(m) - w_mean).max() < 1e-6 * scale
        fw_scale = 30 * m.omega * 1e-4
        assert np.abs(cf.rectified_products(m) - fw_mean).max() < 1e-6 * fw_scale


@pytest.mark.parametrize("seed", [21, 22, 23])
def test_general_closed_form_against_exact_simulation(seed: int) -> None:
    """Random amplitudes, phases, constant and sinusoidal acceleration, six betas."""
    rng = np.random.default_rng(seed)
    m = HarmonicMotion(
        frequency_hz=rng.uniform(20, 120),
        rotvec_amplitude=rng.uniform(0.3, 1, 3) * 300 * units.ARCSEC,
        rotvec_phase=rng.uniform(0, 2 * np.pi, 3),
        accel_mean=rng.normal(size=3) * 5 * units.G0,
        accel_amplitude=rng.uniform(0.5, 3, 3) * units.G0,
        accel_phase=rng.uniform(0, 2 * np.pi, 3),
    )
    beta = FlexureCoefficients.from_arcsec_per_g(
        dict(zip(BETA_NAMES, rng.uniform(-2, 2, 6), strict=True))
    )
    alg = CONING_ALGORITHMS["four-sample"]
    fs, duration = 64 * m.frequency_hz, 100 * m.period
    on = integrate_against_truth(m, flexed_triad_rate(m, beta, exact=False), alg, fs, duration)
    off = integrate_against_truth(m, m.body_rate, alg, fs, duration)
    simulated = drift_rate(on, m.frequency_hz) - drift_rate(off, m.frequency_hz)
    terms = cf.harmonic_flexure_drift(beta, m)
    scale = np.abs(terms.total).max()
    assert np.abs(simulated - terms.total).max() < 1e-3 * scale
    # what the gyro-output term leaves is the non-commutativity term, to 2% of it
    nc = np.abs(terms.noncommutativity).max()
    assert nc > 1e-4 * scale
    assert np.abs(simulated - terms.total).max() < 2e-2 * nc


def test_a_rotated_triad_does_not_drift() -> None:
    """An antisymmetric Gamma is a rotation of the triad: both terms cancel."""
    eps = 200 * units.ARCSEC
    beta = FlexureCoefficients.from_arcsec_per_g(beta_xz=3.0, beta_zx=-3.0)
    m = HarmonicMotion.coning(eps, eps, 50.0, accel_mean=np.array([1.0, 0, 1.0]) * 8 * units.G0)
    terms = cf.harmonic_flexure_drift(beta, m)
    assert np.abs(terms.gyro_output).max() > 0
    assert np.abs(terms.total).max() < 1e-12 * np.abs(terms.gyro_output).max()
