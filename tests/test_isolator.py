"""Isolator: limits of the transmissibility and the rocking coupling."""

from __future__ import annotations

import numpy as np
import pytest

from flexobs.models.isolator import Isolator


def test_block_follows_the_base_at_low_frequency() -> None:
    iso = Isolator()
    w = 2 * np.pi * 0.5
    H = iso.response([0.5])[0]
    # displacement per unit acceleration of a rigidly carried block: -1 / w^2
    assert np.abs(H[:3] * -(w**2) - np.eye(3)).max() < 2e-3


def test_no_rocking_without_cg_offset_or_mounting() -> None:
    iso = Isolator(cg_offset=np.zeros(3), mounting=np.zeros(3))
    H = iso.response(np.geomspace(1, 2000, 50))
    assert np.abs(H[:, 3:]).max() == 0.0
    # each axis alone: resonance at its translation frequency, peak near 1 / (2 zeta)
    # with the stiffness-proportional damping ratio zeta f / f_ref at that mode
    f = np.linspace(50, 80, 3001)
    T = np.abs(iso.response(f)[:, 0, 0] * (2 * np.pi * f) ** 2)
    assert f[np.argmax(T)] == pytest.approx(55.0, rel=0.02)
    zeta = 0.08 * 55.0 / np.mean([55.0, 60.0, 70.0])
    assert T.max() == pytest.approx(np.sqrt(1 + (2 * zeta) ** 2) / (2 * zeta), rel=0.02)


def test_high_frequency_isolation_and_coupling() -> None:
    iso = Isolator()
    H = iso.response([2000.0])[0]
    acc = np.abs(H[:3] * (2 * np.pi * 2000.0) ** 2)
    assert acc.max() < 0.01  # well above the modes the block is isolated
    coupled = iso.response([60.0])[0]
    assert np.abs(coupled[3:]).max() > 0  # the CG offset rocks the block


def test_bad_parameters() -> None:
    with pytest.raises(ValueError, match="positive"):
        Isolator(mass=0.0)
    with pytest.raises(ValueError, match="damping"):
        Isolator(damping_ratio=1.5)
