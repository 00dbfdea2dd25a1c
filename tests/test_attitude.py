"""Coning algorithms: the closed-form residual and the integration that must meet it."""

from __future__ import annotations

import numpy as np
import pytest

from flexobs.datasets.harmonic import drift_rate, integrate_against_truth
from flexobs.models import units
from flexobs.models.attitude import (
    CONING_ALGORITHMS,
    coning_residual,
    get_algorithm,
    integrate_attitude,
    update_rotvecs,
)
from flexobs.models.closed_forms import mean_body_rate
from flexobs.models.vibration import HarmonicMotion


@pytest.mark.parametrize(
    ("name", "order"),
    [
        ("one-sample", 2),
        ("one-plus-previous", 4),
        ("two-sample", 4),
        ("three-sample", 6),
        ("four-sample", 8),
    ],
)
def test_residual_order(name: str, order: int) -> None:
    alg = CONING_ALGORITHMS[name]
    lam = np.array([0.08, 0.04])
    r = coning_residual(alg, lam)
    assert np.log2(r[0] / r[1]) == pytest.approx(order, abs=0.02)


def test_two_sample_residual_is_lambda4_over_30() -> None:
    """Series of R(lambda) for k = 2/3 (see coning_residual's docstring)."""
    lam = 0.01
    assert coning_residual(CONING_ALGORITHMS["two-sample"], lam) == pytest.approx(
        lam**4 / 30, rel=1e-3
    )


@pytest.mark.parametrize(
    ("name", "rate_hz", "physics_md"),
    [
        # docs/physics.md, error budget: "one-sample ... at 400 Hz 1.3 deg/hr"
        ("one-sample", 400.0, 1.3),
        # docs/physics.md, error budget: "two-sample ... at 2 kHz 4e-4 deg/hr"
        ("two-sample", 2000.0, 4e-4),
        ("one-plus-previous", 400.0, None),
        ("three-sample", 1200.0, None),
        ("four-sample", 960.0, None),
    ],
)
def test_integration_leaves_the_closed_form_residual(
    name: str, rate_hz: float, physics_md: float | None
) -> None:
    """Classical coning, 100 arcsec at 60 Hz, no flexure: drift = Omega_c R(lambda)."""
    eps = 100 * units.ARCSEC
    motion = HarmonicMotion.coning(eps, eps, 60.0)
    alg = CONING_ALGORITHMS[name]
    series = integrate_against_truth(motion, motion.body_rate, alg, rate_hz, 2.0)
    drift = drift_rate(series, 60.0)
    expected = mean_body_rate(motion)[2] * coning_residual(alg, 2 * np.pi * 60.0 / rate_hz)
    assert drift[2] == pytest.approx(expected, rel=5e-3)
    assert np.abs(drift[:2]).max() < 1e-4 * abs(expected)
    if physics_md is not None:
        assert 0.5 * physics_md < drift[2] / units.DEG_PER_HR < 1.5 * physics_md


def test_previous_increment_carries_across_a_split() -> None:
    rng = np.random.default_rng(1)
    d = rng.normal(size=(100, 3)) * 1e-3
    alg = get_algorithm("one-plus-previous")
    whole = integrate_attitude(d, alg)
    first = integrate_attitude(d[:40], alg)
    second = integrate_attitude(d[40:], alg, q0=first[-1], previous=d[39])
    assert np.abs(np.concatenate([first, second]) - whole).max() < 1e-15


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="multiple of 4"):
        update_rotvecs(np.zeros((6, 3)), CONING_ALGORITHMS["four-sample"])
    with pytest.raises(ValueError, match="unknown coning algorithm 'five'"):
        get_algorithm("five")
