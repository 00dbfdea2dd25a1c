"""The initial state a user states for an imported log, completed and checked.

``flexobs import --initial-attitude-deg ROLL PITCH YAW [--initial-velocity VN VE VD]
[--initial-position P1 P2 P3]`` (``docs/import.md``) gives the state of the vehicle at
the start of the log in user units; :meth:`InitialStateOptions.resolve` turns it into
the data set's :class:`~flexobs.datasets.data.StatedInitialState` (SI, at the start of
the first IMU interval), which the estimators start from.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np

from flexobs.datasets.data import FloatArray, Frame, GnssStream, StatedInitialState
from flexobs.errors import DataError
from flexobs.models.earth import FlatEarth, Wgs84
from flexobs.models.rotations import dcm_to_quat, euler_to_dcm

__all__ = [
    "ATTITUDE_LIMITS_DEG",
    "MAX_SPEED",
    "POSITION_LIMITS",
    "InitialStateOptions",
    "user_position",
]

ATTITUDE_LIMITS_DEG: Final = ((-180.0, 180.0), (-90.0, 90.0), (-180.0, 360.0))
"""Accepted roll, pitch and yaw, deg."""

MAX_SPEED: Final = 3000.0
"""Largest accepted velocity component, m/s (beyond any vehicle that carries an INS)."""

POSITION_LIMITS: Final[dict[str, tuple[tuple[float, float], ...]]] = {
    "wgs84": ((-90.0, 90.0), (-180.0, 360.0), (-1.0e4, 1.0e5)),
    "flat": ((-1.0e7, 1.0e7),) * 3,
}
"""Accepted positions: lat deg, lon deg, height m (WGS-84); north, east, down m (flat)."""

_POSITION_NAMES: Final = {
    "wgs84": ("latitude", "longitude", "height"),
    "flat": ("north", "east", "down"),
}
_POSITION_UNITS: Final = {"wgs84": ("deg", "deg", "m"), "flat": ("m", "m", "m")}

MAX_SIGMA: Final = {"attitude": 180.0, "velocity": 1000.0, "position": 1.0e6}
"""Largest accepted 1-sigma: deg, m/s, m."""


def _three(value: tuple[float, ...] | None, option: str) -> tuple[float, float, float] | None:
    if value is None:
        return None
    out = tuple(float(x) for x in value)
    if len(out) != 3 or not all(map(math.isfinite, out)):
        raise ValueError(f"{option}: expected 3 finite numbers, got {value!r}")
    return out[0], out[1], out[2]


@dataclass(frozen=True)
class InitialStateOptions:
    """The initial state as stated on the command line, user units.

    Each field is the ``flexobs import`` option of the same name.

    Attributes
    ----------
    attitude_deg : (roll, pitch, yaw), optional
        Z-Y-X Euler angles of the body in the data set's navigation frame (NED), deg:
        ``C_nb = Rz(yaw) Ry(pitch) Rx(roll)``. None: not stated (an estimator aligns).
    velocity : (vn, ve, vd), optional
        m/s, north-east-down; None: zero. Needs ``attitude_deg``.
    position : (p1, p2, p3), optional
        Of the IMU: latitude deg, longitude deg, height m above the WGS-84
        ellipsoid, or north, east, down m in a flat frame. None: the first GNSS fix
        (moved to the IMU by the lever arm and back to the start with the velocity),
        else the origin of a flat frame.
    attitude_sigma_deg : (north, east, down), optional
        1-sigma of the attitude error about the navigation axes, deg.
    velocity_sigma : (vn, ve, vd), optional
        m/s.
    position_sigma : (north, east, down), optional
        m.
    """

    attitude_deg: tuple[float, float, float] | None = None
    velocity: tuple[float, float, float] | None = None
    position: tuple[float, float, float] | None = None
    attitude_sigma_deg: tuple[float, float, float] | None = None
    velocity_sigma: tuple[float, float, float] | None = None
    position_sigma: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        for name, option in (
            ("attitude_deg", "--initial-attitude-deg"),
            ("velocity", "--initial-velocity"),
            ("position", "--initial-position"),
            ("attitude_sigma_deg", "--initial-attitude-sigma-deg"),
            ("velocity_sigma", "--initial-velocity-sigma"),
            ("position_sigma", "--initial-position-sigma"),
        ):
            object.__setattr__(self, name, _three(getattr(self, name), option))
        if self.attitude_deg is not None:
            for what, x, (lo, hi) in zip(
                ("roll", "pitch", "yaw"), self.attitude_deg, ATTITUDE_LIMITS_DEG, strict=True
            ):
                if not lo <= x <= hi:
                    raise ValueError(
                        f"--initial-attitude-deg: {what} {x:g} deg outside [{lo:g}, {hi:g}]"
                    )
        if self.velocity is not None:
            if self.attitude_deg is None:
                raise ValueError("--initial-velocity needs --initial-attitude-deg")
            if max(map(abs, self.velocity)) > MAX_SPEED:
                raise ValueError(
                    f"--initial-velocity: a component beyond {MAX_SPEED:g} m/s "
                    f"({', '.join(f'{x:g}' for x in self.velocity)})"
                )
        for name, option, what in (
            ("attitude_sigma_deg", "--initial-attitude-sigma-deg", "attitude"),
            ("velocity_sigma", "--initial-velocity-sigma", "velocity"),
            ("position_sigma", "--initial-position-sigma", "position"),
        ):
            value = getattr(self, name)
            if value is not None and not all(0.0 < x <= MAX_SIGMA[what] for x in value):
                raise ValueError(
                    f"{option}: each 1-sigma must lie in (0, {MAX_SIGMA[what]:g}], got "
                    f"{', '.join(f'{x:g}' for x in value)}"
                )
        if (self.attitude_sigma_deg or self.velocity_sigma) and self.attitude_deg is None:
            raise ValueError("an attitude or velocity sigma needs --initial-attitude-deg")
        if self.position_sigma is not None and self.attitude_deg is None and self.position is None:
            raise ValueError("--initial-position-sigma needs --initial-position")

    def resolve(
        self, frame: Frame, t0: float, gnss: GnssStream | None, source: str
    ) -> StatedInitialState:
        """The stated initial state of a data set in ``frame`` whose IMU span starts at ``t0``.

        Parameters
        ----------
        frame : {"wgs84", "flat"}
        t0 : float
            Start of the first IMU interval, s: the state's time.
        gnss : GnssStream, optional
            For the default position, the first fix.
        source : str
            The IMU log's name, for messages.

        Raises
        ------
        DataError
            A position outside the frame's range (latitude in [-90, 90] deg, ...), or
            no position on WGS-84 without GNSS.
        """
        velocity = np.zeros(3) if self.velocity is None else np.array(self.velocity)
        C_nb = None if self.attitude_deg is None else euler_to_dcm(*np.radians(self.attitude_deg))
        q = None if C_nb is None else dcm_to_quat(C_nb)
        position_sigma = None if self.position_sigma is None else np.array(self.position_sigma)
        if self.position is not None:
            position = user_position(self.position, frame, "--initial-position", source)
        elif gnss is not None and gnss.t.size:
            earth = FlatEarth() if frame == "flat" else Wgs84()
            dt = float(gnss.t[0]) - t0
            lever_n = np.zeros(3) if C_nb is None else C_nb @ gnss.lever_arm_b
            position = earth.displace(gnss.position[0], -lever_n - velocity * dt)
            if position_sigma is None:
                position_sigma = np.array(gnss.position_sigma[0], dtype=float)
        elif frame == "flat":
            position = np.zeros(3)
        else:
            raise DataError(
                "a WGS-84 data set without GNSS needs the start position: give "
                "--initial-position LAT_DEG LON_DEG HEIGHT_M",
                file=source,
                field="--initial-position",
            )
        return StatedInitialState(
            t=t0,
            position=np.asarray(position, dtype=np.float64),
            velocity_n=velocity,
            q_nb=q,
            attitude_sigma=(
                None
                if self.attitude_sigma_deg is None
                else np.radians(np.array(self.attitude_sigma_deg))
            ),
            velocity_sigma=None if self.velocity_sigma is None else np.array(self.velocity_sigma),
            position_sigma=position_sigma,
        )


def user_position(
    p: tuple[float, float, float], frame: Frame, field: str, source: str | None = None
) -> FloatArray:
    """A position in user units (lat deg, lon deg, height m, or NED m) in the data set's
    coordinates (rad, rad, m, or NED m).

    Raises
    ------
    DataError
        Naming ``source`` and ``field``, for a value outside :data:`POSITION_LIMITS`.
    """
    for x, (lo, hi), name, unit in zip(
        p, POSITION_LIMITS[frame], _POSITION_NAMES[frame], _POSITION_UNITS[frame], strict=True
    ):
        if not lo <= x <= hi:
            raise DataError(
                f"{name} {x:g} {unit} outside [{lo:g}, {hi:g}] for a {frame} data set"
                + (
                    " (lat deg, lon deg, height m)"
                    if frame == "wgs84"
                    else " (north, east, down m)"
                ),
                file=source,
                field=field,
            )
    if frame == "wgs84":
        return np.array([math.radians(p[0]), math.radians(p[1]), p[2]])
    return np.array(p, dtype=np.float64)
