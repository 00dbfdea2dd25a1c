"""Flexure models: index convention, first order against an explicit sum, exact axes."""

from __future__ import annotations

import numpy as np
import pytest

from flexobs.models import units
from flexobs.models.flexure import (
    BETA_NAMES,
    FlexureCoefficients,
    gamma_matrix,
    sensed_rate_exact,
    sensed_rate_first_order,
    sensing_axes_exact,
)


def _random_beta(seed: int, scale_arcsec_per_g: float = 2.0) -> FlexureCoefficients:
    rng = np.random.default_rng(seed)
    values = rng.uniform(-1, 1, 6) * scale_arcsec_per_g
    return FlexureCoefficients.from_arcsec_per_g(dict(zip(BETA_NAMES, values, strict=True)))


def test_user_units_and_names() -> None:
    beta = FlexureCoefficients.from_arcsec_per_g(beta_yx=1.0)
    assert beta.beta_yx == pytest.approx(np.pi / 648000 / 9.80665, rel=1e-15)
    B = beta.matrix()
    assert B[1, 0] == beta.beta_yx and np.count_nonzero(B) == 1
    assert FlexureCoefficients.from_matrix(B) == beta
    assert beta.as_arcsec_per_g()["beta_yx"] == pytest.approx(1.0, rel=1e-15)
    with pytest.raises(ValueError, match="beta_xx"):
        FlexureCoefficients.from_arcsec_per_g(beta_xx=1.0)


def test_gamma_matrix_has_the_layout_of_eq26() -> None:
    """Eq. (26): C_v^f - I has rows [0, g_yx, g_zx], [g_xy, 0, g_zy], [g_xz, g_yz, 0]."""
    beta = _random_beta(1)
    f = np.array([3.0, -5.0, 7.0])
    G = gamma_matrix(beta, f)
    g = {n: getattr(beta, n) * f["xyz".index(n[5])] for n in BETA_NAMES}
    expected = np.array(
        [
            [0.0, g["beta_yx"], g["beta_zx"]],
            [g["beta_xy"], 0.0, g["beta_zy"]],
            [g["beta_xz"], g["beta_yz"], 0.0],
        ]
    )
    assert np.array_equal(G, expected)


def test_first_order_error_is_the_bilinear_sum() -> None:
    beta = _random_beta(2)
    rng = np.random.default_rng(3)
    f = rng.normal(size=(50, 3)) * 20.0
    w = rng.normal(size=(50, 3))
    got = sensed_rate_first_order(beta, f, w) - w
    expected = np.zeros_like(w)
    for name in BETA_NAMES:
        i, j = "xyz".index(name[5]), "xyz".index(name[6])
        expected[:, j] += getattr(beta, name) * f[:, i] * w[:, i]
    # got carries the rounding of w + error - w: 1e-16 of |w| ~ 1e-12 of the error
    assert np.abs(got - expected).max() < 1e-11 * np.abs(expected).max()


def test_single_tilt_is_exact() -> None:
    """Acceleration along x with only beta_xy: the y axis is [sin g, cos g, 0]."""
    beta = FlexureCoefficients.from_arcsec_per_g(beta_xy=3600.0)  # 1 deg per g
    axes = sensing_axes_exact(beta, np.array([2 * units.G0, 0.0, 0.0]))
    g = 2 * units.DEG
    assert np.abs(axes[1] - [np.sin(g), np.cos(g), 0.0]).max() < 1e-15
    assert np.abs(axes[0] - [1, 0, 0]).max() == 0 and np.abs(axes[2] - [0, 0, 1]).max() == 0


def test_exact_axes_are_unit_and_first_order_is_their_linearization() -> None:
    rng = np.random.default_rng(4)
    f = rng.normal(size=(20, 3)) * 30.0
    w = rng.normal(size=(20, 3))
    diffs = []
    for scale in (10.0, 100.0, 1000.0):
        beta = _random_beta(5, scale)
        axes = sensing_axes_exact(beta, f)
        assert np.abs(np.linalg.norm(axes, axis=-1) - 1.0).max() < 1e-15
        diffs.append(
            np.abs(sensed_rate_exact(beta, f, w) - sensed_rate_first_order(beta, f, w)).max()
        )
    # second order in gamma: ten times the flexure, a hundred times the difference
    assert diffs[1] / diffs[0] == pytest.approx(100.0, rel=0.05)
    assert diffs[2] / diffs[1] == pytest.approx(100.0, rel=0.05)


def test_exact_axes_are_the_product_of_the_printed_rotations() -> None:
    """Rows of M_z M_y M_x with the matrices exactly as printed in eqs. (22)-(24)."""
    beta = _random_beta(6, 20000.0)
    f = np.array([4.0, -9.0, 6.0]) * units.G0
    g = {n[5:]: getattr(beta, n) * f["xyz".index(n[5])] for n in BETA_NAMES}
    s = {k: np.sin(v) for k, v in g.items()}
    c = {k: np.cos(v) for k, v in g.items()}
    mx = np.array([[1, 0, 0], [s["xy"], c["xy"], 0], [s["xz"], 0, c["xz"]]])  # eq. (22)
    my = np.array([[c["yx"], s["yx"], 0], [0, 1, 0], [0, s["yz"], c["yz"]]])  # eq. (23)
    mz = np.array([[c["zx"], 0, s["zx"]], [0, c["zy"], s["zy"]], [0, 0, 1]])  # eq. (24)
    m = mz @ my @ mx
    expected = m / np.linalg.norm(m, axis=1, keepdims=True)
    assert np.abs(sensing_axes_exact(beta, f) - expected).max() < 1e-15
