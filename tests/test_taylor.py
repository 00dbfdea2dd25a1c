"""Taylor jets: derivatives of compositions against closed forms."""

from __future__ import annotations

import numpy as np

from flexobs.models import taylor
from flexobs.models.taylor import Jet


def _poly_jet(t: np.ndarray) -> Jet:
    """g(t) = 0.3 + 0.5 t - 0.2 t^2 + 0.1 t^3 with its derivatives."""
    return Jet(
        [
            0.3 + 0.5 * t - 0.2 * t**2 + 0.1 * t**3,
            0.5 - 0.4 * t + 0.3 * t**2,
            -0.4 + 0.6 * t,
            0.6 + 0 * t,
        ]
    )


def _fd(f, t: np.ndarray, k: int, h: float = 1e-3) -> np.ndarray:  # type: ignore[no-untyped-def]
    """k-th derivative by central differences of order h^4."""
    if k == 0:
        return f(t)
    return (
        _fd(f, t - 2 * h, k - 1)
        - 8 * _fd(f, t - h, k - 1)
        + 8 * _fd(f, t + h, k - 1)
        - _fd(f, t + 2 * h, k - 1)
    ) / (12 * h)


def test_elementary_functions_and_products() -> None:
    t = np.linspace(-1.0, 2.0, 7)
    g = _poly_jet(t)

    def gv(x: np.ndarray) -> np.ndarray:
        return 0.3 + 0.5 * x - 0.2 * x**2 + 0.1 * x**3

    cases = {
        "sin": (taylor.sin(g), lambda x: np.sin(gv(x))),
        "cos": (taylor.cos(g), lambda x: np.cos(gv(x))),
        "atan": (taylor.arctan(g), lambda x: np.arctan(gv(x))),
        "product": (taylor.sin(g) * g, lambda x: np.sin(gv(x)) * gv(x)),
        "quotient": (g / (g * g + 1.0), lambda x: gv(x) / (gv(x) ** 2 + 1)),
    }
    for name, (jet, f) in cases.items():
        for k in range(4):
            tol = 1e-8 * 10**k
            assert np.abs(jet.d[k] - _fd(f, t, k)).max() < tol, (name, k)


def test_derivative_shifts_and_orders_mix() -> None:
    t = np.linspace(0, 1, 5)
    g = _poly_jet(t)
    d = g.derivative()
    assert d.order == 2 and np.array_equal(d.value, g.d[1])
    mixed = g * d  # order 2
    assert mixed.order == 2
    assert np.allclose(mixed.d[1], g.d[1] * g.d[1] + g.value * g.d[2])
