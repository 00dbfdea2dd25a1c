"""Truncated Taylor arithmetic: a value and its first time derivatives, carried together.

A :class:`Jet` holds ``f, f', f'', ...`` (up to :data:`ORDER`) as arrays over
time and propagates them exactly through sums, products and elementary
functions (Leibniz and Faa di Bruno rules). The truth simulator uses it so that
attitude rates, their derivatives and the accelerations of a smooth trajectory
come from one definition, and so are consistent with each other to rounding.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from math import comb
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

ORDER: Final = 3
"""Highest derivative a jet carries."""


class Jet:
    """``f`` and its derivatives ``f^(1) .. f^(k)`` with respect to time.

    Parameters
    ----------
    d : sequence of array_like
        ``d[k]`` is the k-th derivative, all of one shape.
    """

    __slots__ = ("d",)

    def __init__(self, d: Sequence[ArrayLike]) -> None:
        self.d: list[FloatArray] = [np.asarray(x, dtype=float) for x in d]

    @classmethod
    def constant(cls, value: ArrayLike, order: int = ORDER) -> Jet:
        v = np.asarray(value, dtype=float)
        return cls([v] + [np.zeros_like(v)] * order)

    @property
    def order(self) -> int:
        return len(self.d) - 1

    @property
    def value(self) -> FloatArray:
        return self.d[0]

    def derivative(self) -> Jet:
        """The jet of ``f'`` (one order less)."""
        return Jet(self.d[1:])

    def _lift(self, other: Jet | ArrayLike) -> Jet:
        return other if isinstance(other, Jet) else Jet.constant(other, self.order)

    def __add__(self, other: Jet | ArrayLike) -> Jet:
        o = self._lift(other)
        n = min(self.order, o.order) + 1
        return Jet([a + b for a, b in zip(self.d[:n], o.d[:n], strict=True)])

    __radd__ = __add__

    def __neg__(self) -> Jet:
        return Jet([-a for a in self.d])

    def __sub__(self, other: Jet | ArrayLike) -> Jet:
        return self + (-self._lift(other))

    def __rsub__(self, other: Jet | ArrayLike) -> Jet:
        return self._lift(other) - self

    def __mul__(self, other: Jet | ArrayLike) -> Jet:
        if not isinstance(other, Jet):
            s = np.asarray(other, dtype=float)
            return Jet([a * s for a in self.d])
        n = min(self.order, other.order)
        out = []
        for k in range(n + 1):  # Leibniz
            acc = self.d[0] * other.d[k]
            for j in range(1, k + 1):
                acc = acc + comb(k, j) * self.d[j] * other.d[k - j]
            out.append(acc)
        return Jet(out)

    __rmul__ = __mul__

    def __truediv__(self, other: Jet | ArrayLike) -> Jet:
        if not isinstance(other, Jet):
            return self * (1.0 / np.asarray(other, dtype=float))
        return self * other.reciprocal()

    def compose(self, derivs: Callable[[FloatArray], list[FloatArray]]) -> Jet:
        """``F(self)`` given ``F, F', F'', F'''`` at the value (Faa di Bruno)."""
        F = derivs(self.d[0])
        g = self.d
        out = [F[0]]
        if self.order >= 1:
            out.append(F[1] * g[1])
        if self.order >= 2:
            out.append(F[2] * g[1] ** 2 + F[1] * g[2])
        if self.order >= 3:
            out.append(F[3] * g[1] ** 3 + 3 * F[2] * g[1] * g[2] + F[1] * g[3])
        if self.order > 3:
            raise NotImplementedError("jets carry at most third derivatives")
        return Jet(out)

    def reciprocal(self) -> Jet:
        return self.compose(lambda x: [1 / x, -1 / x**2, 2 / x**3, -6 / x**4])


def sin(x: Jet) -> Jet:
    return x.compose(lambda v: [np.sin(v), np.cos(v), -np.sin(v), -np.cos(v)])


def cos(x: Jet) -> Jet:
    return x.compose(lambda v: [np.cos(v), -np.sin(v), -np.cos(v), np.sin(v)])


def arctan(x: Jet) -> Jet:
    def d(v: FloatArray) -> list[FloatArray]:
        q = 1.0 / (1.0 + v * v)
        return [np.arctan(v), q, -2 * v * q**2, (6 * v * v - 2) * q**3]

    return x.compose(d)
