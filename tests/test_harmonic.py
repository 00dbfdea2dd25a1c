"""Exact-kinematics gyro data: increments, dither geometry, chunking, floors."""

from __future__ import annotations

import numpy as np
import pytest

from flexobs.datasets import harmonic
from flexobs.datasets.harmonic import (
    DitheredGyro,
    drift_rate,
    increments,
    integrate_against_truth,
)
from flexobs.models import units
from flexobs.models.attitude import CONING_ALGORITHMS
from flexobs.models.vibration import HarmonicMotion


def test_increments_of_polynomials_and_sinusoids() -> None:
    def poly(t: np.ndarray) -> np.ndarray:
        return np.stack([t**7, 3 * t**2 - 1, np.ones_like(t)], axis=1)

    got = increments(poly, 0.5, 0.25, 6)
    edges = 0.5 + 0.25 * np.arange(7)
    prim = np.stack([edges**8 / 8, edges**3 - edges, edges], axis=1)
    assert np.abs(got - np.diff(prim, axis=0)).max() < 1e-14  # degree 7 is exact at 4 nodes

    nu = 2 * np.pi * 400.0

    def sine(t: np.ndarray) -> np.ndarray:
        return np.stack([np.cos(nu * t)] * 3, axis=1)

    h = 1 / (64 * 400.0)
    got = increments(sine, 0.0, h, 64)
    edges = h * np.arange(65)
    assert np.abs(got[:, 0] - np.diff(np.sin(nu * edges)) / nu).max() < 1e-18


def test_unbent_dither_leaves_the_block_rate() -> None:
    block = HarmonicMotion.coning(0.01 * units.DEG, 0.01 * units.DEG, 400.0, phase=0.3)
    gyro = DitheredGyro(0.2 * units.DEG, 400.0)
    t = np.linspace(0.0, 0.01, 333)
    w = block.body_rate(t)
    # identical up to the rounding of turning w by the dither and back
    assert np.abs(gyro.rate(block)(t) - w).max() < 1e-14 * np.abs(w).max()


def test_chunking_does_not_change_the_result(monkeypatch: pytest.MonkeyPatch) -> None:
    eps = 100 * units.ARCSEC
    m = HarmonicMotion.coning(eps, eps, 60.0, accel_amplitude=2 * units.G0)
    alg = CONING_ALGORITHMS["two-sample"]
    whole = integrate_against_truth(m, m.body_rate, alg, 3840.0, 0.5)
    monkeypatch.setattr(harmonic, "CHUNK_SAMPLES", 96)
    pieces = integrate_against_truth(m, m.body_rate, alg, 3840.0, 0.5)
    assert np.array_equal(whole.time, pieces.time)
    assert np.abs(whole.error - pieces.error).max() < 1e-15


def test_noise_free_round_trip_floor() -> None:
    """No flexure, four-sample algorithm at 80 samples per period: the truth comes back.

    Floor: Omega_c R(lambda) with lambda = 2 pi / 80 is ~1e-12 of the coning rate,
    plus float64 rounding of ~1e-16 rad per update.
    """
    eps = 0.01 * units.DEG
    m = HarmonicMotion.coning(eps, eps, 400.0)
    series = integrate_against_truth(m, m.body_rate, CONING_ALGORITHMS["four-sample"], 32000.0, 0.5)
    assert np.abs(series.error).max() < 1e-13
    assert np.abs(drift_rate(series, 400.0)).max() < 1e-10 * units.DEG_PER_HR
