r"""Nominal vehicle motion: a mission of smooth segments.

A mission is a start point and a list of segments; each segment moves the
ground speed ``V``, the heading ``psi``, the flight-path angle ``gamma`` and
the angle of attack ``alpha`` from their values at its start to new ones, by
the septic smoothstep :math:`S(\tau) = 35\tau^4 - 84\tau^5 + 70\tau^6 - 20\tau^7`,
whose first three derivatives vanish at both ends. So velocity, specific force,
body rate and its derivative are continuous everywhere, as a real vehicle's
are.

From these the vehicle's north-east-down velocity is
``V [cos gamma cos psi, cos gamma sin psi, -sin gamma]`` and its attitude the
yaw-pitch-roll sequence ``(psi, gamma + alpha, phi)`` with the coordinated-turn
bank ``phi = atan(V psi' / g0)`` in the air (zero on the ground). Everything is
evaluated as :class:`~flexobs.models.taylor.Jet` objects, so rates and their
derivatives are exact.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flexobs.models import taylor, units
from flexobs.models.taylor import Jet

FloatArray = NDArray[np.float64]

_SMOOTHSTEP: Final = np.polynomial.Polynomial([0, 0, 0, 0, 35, -84, 70, -20])
_S_DERIVS: Final = [_SMOOTHSTEP.deriv(k) for k in range(taylor.ORDER + 1)]


@dataclass(frozen=True)
class Segment:
    """One leg of a mission; end values are reached smoothly over ``duration``.

    Parameters
    ----------
    duration : float
        s.
    speed : float
        Ground speed at the end, m/s.
    heading_change : float
        Heading change over the segment, rad (positive: turn to the right).
    flight_path : float
        Flight-path angle at the end, rad (positive: climbing).
    angle_of_attack : float
        Pitch minus flight-path angle at the end, rad.
    airborne : bool
        Whether turns bank the vehicle (coordinated turn); on the ground they
        do not.
    phase : str
        Flight-phase label (selects the vibration level).
    """

    duration: float
    speed: float
    heading_change: float = 0.0
    flight_path: float = 0.0
    angle_of_attack: float = 0.0
    airborne: bool = False
    phase: str = "ground"


@dataclass(frozen=True)
class VehicleState:
    """Nominal vehicle motion at a set of times (navigation frame n, vehicle axes v)."""

    v_n: FloatArray
    """North-east-down velocity, (n, 3), m/s."""
    a_n: FloatArray
    """Its time derivative, (n, 3), m/s^2."""
    euler: FloatArray
    """Roll, pitch, yaw, (n, 3), rad."""
    C_nv: FloatArray
    """Attitude, (n, 3, 3)."""
    w_nv_v: FloatArray
    """Rate of the vehicle against n in vehicle axes, (n, 3), rad/s."""
    w_nv_v_dot: FloatArray
    """Its time derivative, (n, 3), rad/s^2."""


@dataclass(frozen=True)
class Mission:
    """A start state and segments.

    Parameters
    ----------
    segments : list of Segment
    heading : float
        Initial heading, rad.
    speed : float
        Initial ground speed, m/s.
    """

    segments: tuple[Segment, ...]
    heading: float = 0.0
    speed: float = 0.0
    _starts: FloatArray = field(init=False, repr=False)
    _table: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not self.segments:
            raise ValueError("a mission needs at least one segment")
        starts = np.concatenate([[0.0], np.cumsum([s.duration for s in self.segments])])
        if np.any(np.diff(starts) <= 0):
            raise ValueError("segment durations must be positive")
        # per segment: start and end of (V, psi, gamma, alpha), airborne flag
        rows = []
        v, psi, gam, alp = self.speed, self.heading, 0.0, 0.0
        for s in self.segments:
            rows.append(
                [
                    v,
                    s.speed,
                    psi,
                    psi + s.heading_change,
                    gam,
                    s.flight_path,
                    alp,
                    s.angle_of_attack,
                    float(s.airborne),
                ]
            )
            v, psi, gam, alp = s.speed, psi + s.heading_change, s.flight_path, s.angle_of_attack
        object.__setattr__(self, "_starts", starts)
        object.__setattr__(self, "_table", np.array(rows))

    @property
    def duration(self) -> float:
        return float(self._starts[-1])

    def segment_index(self, t: ArrayLike) -> NDArray[np.intp]:
        """Index of the segment each time falls in (the last one past the end)."""
        t = np.asarray(t, dtype=float)
        i = np.searchsorted(self._starts, t, side="right") - 1
        return np.clip(i, 0, len(self.segments) - 1)

    def phase_names(self, t: ArrayLike) -> list[str]:
        return [self.segments[i].phase for i in self.segment_index(t)]

    def _profile(self, t: FloatArray) -> tuple[Jet, Jet, Jet, Jet, FloatArray]:
        i = self.segment_index(t)
        t0 = self._starts[i]
        T = self._starts[i + 1] - t0
        tau = np.clip((t - t0) / T, 0.0, 1.0)
        past_end = t > self._starts[-1]
        s = [p(tau) / T**k for k, p in enumerate(_S_DERIVS)]
        for k in range(1, len(s)):
            s[k] = np.where(past_end, 0.0, s[k])
        row = self._table[i]
        jets = []
        for col in (0, 2, 4, 6):
            a, b = row[:, col], row[:, col + 1]
            jets.append(Jet([a + (b - a) * s[0]] + [(b - a) * sk for sk in s[1:]]))
        return jets[0], jets[1], jets[2], jets[3], row[:, 8]

    def state(self, t: ArrayLike) -> VehicleState:
        """The vehicle's nominal motion at times ``t`` (shape (n,))."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        V, psi, gam, alp, airborne = self._profile(t)
        cg, sg = taylor.cos(gam), taylor.sin(gam)
        cp, sp = taylor.cos(psi), taylor.sin(psi)
        vN, vE, vD = V * cg * cp, V * cg * sp, -(V * sg)
        # coordinated turn: tan(phi) = V psi' / g0, airborne only
        turn = V * psi.derivative() * (airborne / units.G0)
        phi = taylor.arctan(turn)
        theta = gam + alp
        yaw = psi
        C_nv = _euler_dcm(phi.value, theta.value, yaw.value)
        w = _euler_rate(phi, theta, yaw)
        return VehicleState(
            v_n=np.stack([c.d[0] for c in (vN, vE, vD)], axis=-1),
            a_n=np.stack([c.d[1] for c in (vN, vE, vD)], axis=-1),
            euler=np.stack([phi.value, theta.value, yaw.value], axis=-1),
            C_nv=C_nv,
            w_nv_v=np.stack([c.value for c in w], axis=-1),
            w_nv_v_dot=np.stack([c.d[1] for c in w], axis=-1),
        )


def _euler_dcm(phi: FloatArray, theta: FloatArray, psi: FloatArray) -> FloatArray:
    """``C_nv = Rz(psi) Ry(theta) Rx(phi)``, shape (n, 3, 3)."""
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    C = np.empty((*phi.shape, 3, 3))
    C[..., 0, 0] = ct * cp
    C[..., 0, 1] = sf * st * cp - cf * sp
    C[..., 0, 2] = cf * st * cp + sf * sp
    C[..., 1, 0] = ct * sp
    C[..., 1, 1] = sf * st * sp + cf * cp
    C[..., 1, 2] = cf * st * sp - sf * cp
    C[..., 2, 0] = -st
    C[..., 2, 1] = sf * ct
    C[..., 2, 2] = cf * ct
    return C


def _euler_rate(phi: Jet, theta: Jet, psi: Jet) -> tuple[Jet, Jet, Jet]:
    """Body rate of ``Rz(psi) Ry(theta) Rx(phi)`` against n, in body axes (as jets)."""
    dphi, dtheta, dpsi = phi.derivative(), theta.derivative(), psi.derivative()
    cf, sf = taylor.cos(phi), taylor.sin(phi)
    ct, st = taylor.cos(theta), taylor.sin(theta)
    return (
        dphi - dpsi * st,
        dtheta * cf + dpsi * ct * sf,
        dpsi * ct * cf - dtheta * sf,
    )
