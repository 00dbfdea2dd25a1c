r"""The error state of the navigation filters: blocks, named slices, user units.

One convention for the whole project (``docs/estimation.md``): the error
``dx`` is *truth minus estimate*, and the estimate is corrected by adding it,

.. math::
    C_{nb} &= \exp([\delta\theta\times])\,\hat C_{nb}
      \quad\text{(attitude error in navigation axes, left side)} \\
    v_n &= \hat v_n + \delta v, \qquad
    p = \hat p \oplus \delta r \quad\text{(north-east-down metres)} \\
    s &= \hat s + \delta s \quad\text{for every sensor parameter } s.

The navigation blocks (attitude, velocity, position) come first, then the
sensor blocks; :class:`StateLayout` gives each block a slice and each
component a name (``attitude_n``, ``gyro_bias_x``, ``beta_xy``, ...), so no
code indexes the covariance by hand.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from flexobs.models import units
from flexobs.models.flexure import BETA_NAMES

FloatArray = NDArray[np.float64]

_XYZ: Final = ("x", "y", "z")
_NED: Final = ("n", "e", "d")


@dataclass(frozen=True)
class Block:
    """A block of the error state.

    Attributes
    ----------
    name : str
    components : tuple of str
        Names of the components, e.g. ``("gyro_bias_x", ...)``.
    unit : str
        The user unit of the components (what ``--json`` and reports print).
    scale : float
        SI value of one user unit.
    """

    name: str
    components: tuple[str, ...]
    unit: str
    scale: float

    @property
    def size(self) -> int:
        return len(self.components)


def _triad(name: str, axes: Sequence[str], unit: str, scale: float) -> Block:
    return Block(name, tuple(f"{name}_{a}" for a in axes), unit, scale)


OFF_DIAGONAL: Final = ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))
"""``(sensor j, body axis i)`` of each misalignment component in state order (``_xy`` ...)."""


def _pairs(name: str, unit: str, scale: float) -> Block:
    return Block(name, tuple(f"{name}_{_XYZ[j]}{_XYZ[i]}" for j, i in OFF_DIAGONAL), unit, scale)


BLOCKS: Final = {
    b.name: b
    for b in (
        _triad("attitude", _NED, "deg", units.DEG),
        _triad("velocity", _NED, "m/s", 1.0),
        _triad("position", _NED, "m", 1.0),
        _triad("gyro_bias", _XYZ, "deg/hr", units.DEG_PER_HR),
        _triad("accel_bias", _XYZ, "micro-g", units.MICRO_G),
        _triad("gyro_bias_gm", _XYZ, "deg/hr", units.DEG_PER_HR),
        _triad("accel_bias_gm", _XYZ, "micro-g", units.MICRO_G),
        Block("beta", BETA_NAMES, "arcsec/g", units.ARCSEC_PER_G),
        _triad("gyro_scale_factor", _XYZ, "ppm", units.PPM),
        _pairs("gyro_misalignment", "arcsec", units.ARCSEC),
        _triad("accel_scale_factor", _XYZ, "ppm", units.PPM),
        _pairs("accel_misalignment", "arcsec", units.ARCSEC),
        _triad("accel_g2_sensitivity", _XYZ, "micro-g/g^2", units.MICRO_G / units.G0**2),
        _triad("accel_cross_coupling", _XYZ, "micro-g/g^2", units.MICRO_G / units.G0**2),
        Block(
            "gyro_g_sensitivity",
            tuple(f"gyro_g_sensitivity_{j}{i}" for j in _XYZ for i in _XYZ),
            "deg/hr/g",
            units.DEG_PER_HR / units.G0,
        ),
    )
}
"""Every block a filter can carry, in state order."""

NAVIGATION: Final = ("attitude", "velocity", "position")
"""The navigation blocks, always present and always first (:data:`NAV_ERROR_SIZE` states)."""

NAV_ERROR_SIZE: Final = sum(BLOCKS[b].size for b in NAVIGATION)
"""Size of the navigation part of the error state (attitude, velocity, position): 9."""


def _navigation_slices() -> dict[str, slice]:
    out, start = {}, 0
    for name in NAVIGATION:
        out[name] = slice(start, start + BLOCKS[name].size)
        start += BLOCKS[name].size
    return out


NAV_ERROR: Final = _navigation_slices()
"""The slice of each navigation error block, the same in every layout (they come first):
``x[NAV_ERROR["velocity"]]``, also the columns of a navigation 1-sigma array (m, 9)."""

BASE: Final = (*NAVIGATION, "gyro_bias", "accel_bias")
"""The classical 15-state error model."""

OPTIONAL: Final = (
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
"""Blocks selected by configuration. ``gyro_g_sensitivity`` is ``G[j, i]``, the bias of
gyro ``j`` per m/s^2 along ``i``: the form sensor-level flexure takes
(``docs/physics.md``). The misalignment blocks are ``M[j, i]`` (``_ji``), the part
of body axis ``i`` that sensor ``j`` senses: misalignment and non-orthogonality of
the triad together (six per triad). ``accel_g2_sensitivity`` is the
second-order coefficient ``K2`` of each accelerometer, whose output gains
``K2 f_j^2``: the rectification of linear vibration into a bias that follows
the vibration level (``docs/estimation.md``); ``accel_cross_coupling`` is
the coupling ``K_ip`` of each accelerometer ``i`` with its pendulum axis
``p``, its output gaining ``K_ip f_i f_p`` (``p`` is z, x, y for the x, y, z
accelerometer, as the truth model's ``PENDULUM_AXES``). The
``_gm`` blocks are the first-order Gauss-Markov parts of the biases; with them the
``gyro_bias`` and ``accel_bias`` blocks are the turn-on constants alone."""


class StateLayout:
    """The blocks of one filter's error state and their slices.

    Parameters
    ----------
    optional : iterable of str
        Optional blocks to carry (any of :data:`OPTIONAL`); the order of the
        state is always that of :data:`BLOCKS`.

    Examples
    --------
    >>> x = StateLayout(["beta"])
    >>> x.size, x.slice("beta")
    (21, slice(15, 21, None))
    >>> x.index("gyro_bias_z")
    11
    >>> x.navigation, x.sensors, x.sensor_size
    (slice(0, 9, None), slice(9, 21, None), 12)
    """

    def __init__(self, optional: Iterable[str] = ()) -> None:
        chosen = set(optional)
        unknown = sorted(chosen - set(OPTIONAL))
        if unknown:
            raise ValueError(
                f"unknown state block {unknown[0]!r}; expected one of {', '.join(OPTIONAL)}"
            )
        self.blocks: tuple[Block, ...] = tuple(
            b for name, b in BLOCKS.items() if name in BASE or name in chosen
        )
        self._slices: dict[str, slice] = {}
        start = 0
        for b in self.blocks:
            self._slices[b.name] = slice(start, start + b.size)
            start += b.size
        self.size = start
        self.names: tuple[str, ...] = tuple(c for b in self.blocks for c in b.components)
        self._index = {c: i for i, c in enumerate(self.names)}
        self.navigation = slice(0, NAV_ERROR_SIZE)
        """The navigation errors (attitude, velocity, position)."""
        self.sensors = slice(NAV_ERROR_SIZE, self.size)
        """The sensor states after them (biases, beta, ...)."""
        self.sensor_size = self.size - NAV_ERROR_SIZE
        self.sensor_blocks: tuple[Block, ...] = self.blocks[len(NAVIGATION) :]

    @property
    def optional(self) -> tuple[str, ...]:
        """The optional blocks carried, in state order."""
        return tuple(b.name for b in self.blocks if b.name in OPTIONAL)

    def has(self, block: str) -> bool:
        return block in self._slices

    def slice(self, block: str) -> slice:
        """The slice of ``block``; KeyError names the blocks there are."""
        try:
            return self._slices[block]
        except KeyError:
            raise KeyError(
                f"no block {block!r} in this state; it has {', '.join(self._slices)}"
            ) from None

    def start(self, block: str) -> int:
        """First index of ``block``, or -1 when it is not carried (for compiled code)."""
        s = self._slices.get(block)
        return -1 if s is None else int(s.start)

    def index(self, component: str) -> int:
        return self._index[component]

    def block(self, name: str) -> Block:
        self.slice(name)
        return BLOCKS[name]

    def user_scale(self) -> FloatArray:
        """SI value of one user unit per component, shape (size,)."""
        return np.concatenate([np.full(b.size, b.scale) for b in self.blocks])

    def units(self) -> tuple[str, ...]:
        """User unit per component."""
        return tuple(b.unit for b in self.blocks for _ in b.components)

    def __repr__(self) -> str:
        return f"StateLayout({list(self.optional)!r})  # {self.size} states"


class NavVector:
    """Where each quantity sits in the navigation vector of the filter's strapdown loop.

    The vector has :data:`NAV_SIZE` entries: position (model coordinates,
    ``(lat, lon, h)`` in rad, rad, m or north-east-down m), ``v_n`` (m/s),
    ``q_nb`` (scalar-last), the velocity after the previous navigation step
    (m/s, for the mid-interval extrapolation) and a flag that it exists. The
    first :data:`NAV_SOLUTION_SIZE` entries are the reported solution, the
    rows of the compiled loop's per-step output.
    """

    position: Final = slice(0, 3)
    velocity: Final = slice(3, 6)
    quaternion: Final = slice(6, 10)
    solution: Final = slice(0, 10)
    previous_velocity: Final = slice(10, 13)
    has_previous: Final = 13


NAV: Final = NavVector()
"""The layout of the navigation vector (``nav[NAV.velocity]``)."""

NAV_SIZE: Final = 14
"""Length of the navigation vector."""

NAV_SOLUTION_SIZE: Final = 10
"""Position, velocity and quaternion: the navigation solution recorded at every step."""
