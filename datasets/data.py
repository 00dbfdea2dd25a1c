"""The data types every estimator reads, whether the data were simulated or imported.

A data set is IMU increments at full rate, aiding streams, optional truth and
the metadata that say how to interpret them. Estimators use these types only
and never know where the data came from (``flexobs simulate`` or ``flexobs
import``). ``docs/data-format.md`` gives the HDF5 layout they are stored in.

Conventions (``docs/conventions.md``): time in float64 seconds; IMU sample
``k`` covers ``(t[k-1], t[k]]``, so ``t`` holds the end of each interval and
``t[0] - 1 / rate_hz`` is the start of the first; body axes are
forward-right-down; positions are geodetic ``(lat, lon, h)`` in rad, rad, m in
``"wgs84"`` data sets and local north-east-down offsets in m in ``"flat"``
ones; velocities are north-east-down in m/s; attitudes are scalar-last
quaternions of ``C_nb``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Final, Literal

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
Frame = Literal["wgs84", "flat"]

SCHEMA_VERSION: Final = 1
"""Version of the data-set layout; readers refuse files with a newer one."""


@dataclass(frozen=True)
class ImuChunk:
    """A run of consecutive IMU samples.

    Attributes
    ----------
    t : ndarray, shape (n,)
        End time of each sample interval, s.
    dtheta : ndarray, shape (n, 3)
        Angle increments over each interval, rad, body axes.
    dv : ndarray, shape (n, 3)
        Velocity increments (integral of specific force), m/s, body axes.
    """

    t: FloatArray
    dtheta: FloatArray
    dv: FloatArray

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True)
class GnssStream:
    """GNSS position (and optionally velocity) fixes.

    Attributes
    ----------
    t : ndarray, shape (m,)
        Time of validity, s.
    position : ndarray, shape (m, 3)
        ``(lat, lon, h)`` in rad, rad, m (``"wgs84"``) or north-east-down m
        (``"flat"``), of the antenna.
    position_sigma : ndarray, shape (m, 3)
        1-sigma of the position, m, north-east-down.
    velocity, velocity_sigma : ndarray, shape (m, 3), optional
        North-east-down velocity of the antenna and its 1-sigma, m/s.
    lever_arm_b : ndarray, shape (3,)
        Antenna position from the IMU in body axes, m.
    """

    t: FloatArray
    position: FloatArray
    position_sigma: FloatArray
    velocity: FloatArray | None = None
    velocity_sigma: FloatArray | None = None
    lever_arm_b: FloatArray = field(default_factory=lambda: np.zeros(3))


@dataclass(frozen=True)
class AttitudeStream:
    """An attitude reference: ``C_nb`` quaternions (scalar-last) and 1-sigma (rad, 3 axes)."""

    t: FloatArray
    q_nb: FloatArray
    sigma: FloatArray


@dataclass(frozen=True)
class ZeroVelocityStream:
    """Zero-velocity updates: times, 1-sigma (m/s) and, optionally, the measured velocity.

    ``velocity`` (north-east-down m/s, shape (m, 3)) is what a velocity sensor
    or a simulator read at each update, with the stated 1-sigma; without it
    the velocity is declared zero and ``sigma`` stands for the residual motion.
    """

    t: FloatArray
    sigma: FloatArray
    velocity: FloatArray | None = None


@dataclass(frozen=True)
class FixedPositionStream:
    """Fixed-position updates: times, the known position (as GNSS) and its 1-sigma (m)."""

    t: FloatArray
    position: FloatArray
    sigma: FloatArray


@dataclass(frozen=True)
class Truth:
    """Reference trajectory at the truth rate, where known.

    ``position`` as in :class:`GnssStream` (of the IMU), ``velocity_n``
    north-east-down m/s, ``q_nb`` scalar-last quaternions of ``C_nb``;
    optionally the total sensor biases at those times (turn-on plus the
    Gauss-Markov part, body axes): ``gyro_bias`` rad/s, ``accel_bias`` m/s^2.
    """

    t: FloatArray
    position: FloatArray
    velocity_n: FloatArray
    q_nb: FloatArray
    gyro_bias: FloatArray | None = None
    accel_bias: FloatArray | None = None


@dataclass(frozen=True)
class DatasetInfo:
    """What a data set is and how to read it.

    Attributes
    ----------
    frame : {"wgs84", "flat"}
        ``"flat"``: local north-east-down frame, constant gravity, no Earth rate.
    imu_rate_hz : float
        Nominal IMU sample rate.
    gravity : float
        Gravity magnitude of a ``"flat"`` data set, m/s^2 (unused for ``"wgs84"``).
    imu_model : dict
        The sensor grade, as the statistical error description the data set was
        made with or that the importer was told (SI, by name), so estimators
        start from a sensible model.
    truth_parameters : dict
        True sensor parameters where known (SI, by name: drawn biases, the six
        ``beta_ij``, ...), empty otherwise.
    scenario_name, scenario_text : str
        The scenario (name and TOML text) a simulated data set came from, or
        the importer's description of the source files.
    seed : int or None
        Root seed of every random stream of a simulation.
    flexobs_version : str
    schema_version : int
    initial : dict
        Initial state and its 1-sigma where stated (SI, by name), empty otherwise.
    phases : dict
        Flight phases by name, each a list of ``[start, end]`` times in s
        (empty for data without phases).
    """

    frame: Frame
    imu_rate_hz: float
    gravity: float = 0.0
    imu_model: dict[str, Any] = field(default_factory=dict)
    truth_parameters: dict[str, Any] = field(default_factory=dict)
    scenario_name: str = ""
    scenario_text: str = ""
    seed: int | None = None
    flexobs_version: str = ""
    schema_version: int = SCHEMA_VERSION
    initial: dict[str, Any] = field(default_factory=dict)
    phases: dict[str, Any] = field(default_factory=dict)
