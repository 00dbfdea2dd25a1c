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

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any, Final, Literal

import numpy as np
from numpy.typing import NDArray

from flexobs.errors import DataError
from flexobs.models.flexure import FlexureCoefficients
from flexobs.models.sensors import AccelSpec, GyroSpec, ImuErrorSpec

FloatArray = NDArray[np.float64]
Frame = Literal["wgs84", "flat"]

SCHEMA_VERSION: Final = 2
"""Version of the data-set layout; readers refuse files with a newer one (2: the stated
initial state became the group ``/initial_state``)."""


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
class SensorModel:
    """The stated statistical model of a data set's IMU: what its errors are like, SI.

    What the data set was simulated with, or what the importer was told (a preset
    grade with data-sheet figures replaced); estimators start from it (the filter's
    noise and priors, the alignment's sigmas and steadiness tolerances). Stored in
    the file as the JSON object ``/imu_model`` (``docs/data-format.md``) and parsed
    and checked once, by :meth:`from_mapping`, when the data set is read.

    Attributes
    ----------
    grade : str
        Name of the grade (``"navigation"``, ...), or ``""`` when none is stated.
    gyro : GyroSpec
        Gyro triad: turn-on bias (rad/s), Gauss-Markov bias instability (rad/s) and
        its correlation time (s), ARW (rad/sqrt(s)), scale factor (1),
        misalignment (rad), g-sensitivity ((rad/s)/(m/s^2)), quantization (rad).
    accel : AccelSpec
        Accelerometer triad, likewise (m/s^2, m/s/sqrt(s), m/s).
    flexure : FlexureCoefficients
        Stated flexure coefficients ``beta_ij``, rad/(m/s^2) (zero when unknown).
    overrides : tuple of str
        Keys (``gyro_arw``, ...) whose values replaced the preset's on import.
    """

    grade: str = ""
    gyro: GyroSpec = field(default_factory=GyroSpec)
    accel: AccelSpec = field(default_factory=AccelSpec)
    flexure: FlexureCoefficients = field(default_factory=FlexureCoefficients)
    overrides: tuple[str, ...] = ()

    @classmethod
    def from_spec(
        cls, spec: ImuErrorSpec, grade: str, overrides: tuple[str, ...] = ()
    ) -> SensorModel:
        """The statistical part of a simulation's error specification."""
        return cls(grade, spec.gyro, spec.accel, spec.flexure, tuple(overrides))

    @property
    def gyro_bias_total(self) -> float:
        """Turn-on bias and the current Gauss-Markov value together, 1-sigma, rad/s."""
        return math.hypot(self.gyro.bias_sigma, self.gyro.bias_instability)

    @property
    def accel_bias_total(self) -> float:
        """Turn-on bias and the current Gauss-Markov value together, 1-sigma, m/s^2."""
        return math.hypot(self.accel.bias_sigma, self.accel.bias_instability)

    def to_mapping(self) -> dict[str, Any]:
        """The model by name as the file stores it: ``grade``, ``gyro_<field>``,
        ``accel_<field>``, ``flexure_<beta_ij>`` and ``overrides``."""
        out: dict[str, Any] = {"grade": self.grade}
        for prefix, part in (("gyro", self.gyro), ("accel", self.accel)):
            for f in fields(part):
                out[f"{prefix}_{f.name}"] = float(getattr(part, f.name))
        for f in fields(self.flexure):
            out[f"flexure_{f.name}"] = float(getattr(self.flexure, f.name))
        out["overrides"] = list(self.overrides)
        return out

    @classmethod
    def from_mapping(cls, m: Mapping[str, Any], field_name: str = "imu_model") -> SensorModel:
        """Parse and check the stored form (:meth:`to_mapping`); missing values are 0.

        Raises
        ------
        DataError
            Naming ``field_name.KEY`` for an unknown key, a value that is not a
            number, a negative or non-finite sigma, or an instability without its
            correlation time.
        """
        if not isinstance(m, Mapping):
            raise DataError(f"not a mapping ({type(m).__name__})", field=field_name)
        parts: dict[str, dict[str, float]] = {"gyro": {}, "accel": {}, "flexure": {}}
        names = {
            "gyro": {f.name for f in fields(GyroSpec)},
            "accel": {f.name for f in fields(AccelSpec)},
            "flexure": {f.name for f in fields(FlexureCoefficients)},
        }
        grade = m.get("grade", "")
        if not isinstance(grade, str):
            raise DataError(f"not text ({grade!r})", field=f"{field_name}.grade")
        overrides = m.get("overrides", [])
        if not isinstance(overrides, list | tuple) or not all(
            isinstance(x, str) for x in overrides
        ):
            raise DataError(f"not a list of names ({overrides!r})", field=f"{field_name}.overrides")
        for key, value in m.items():
            if key in ("grade", "overrides"):
                continue
            prefix, _, name = str(key).partition("_")
            if prefix not in parts or name not in names[prefix]:
                raise DataError("unknown key", field=f"{field_name}.{key}")
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise DataError(f"not a number ({value!r})", field=f"{field_name}.{key}")
            x = float(value)
            signed = prefix == "flexure" or name.startswith("lever_arm_")
            if not math.isfinite(x) or (not signed and x < 0.0):
                raise DataError(f"must be finite and >= 0 ({x!r})", field=f"{field_name}.{key}")
            parts[prefix][name] = x
        try:
            gyro = GyroSpec(**parts["gyro"])
            accel = AccelSpec(**parts["accel"])
        except ValueError as exc:  # an instability without its correlation time
            raise DataError(str(exc), field=field_name) from None
        return cls(grade, gyro, accel, FlexureCoefficients(**parts["flexure"]), tuple(overrides))


@dataclass(frozen=True, eq=False)
class StatedInitialState:
    """The navigation state a data set states for its start, SI.

    Attributes
    ----------
    t : float
        Time of validity, s: an IMU sample boundary, normally the start of the
        first sample's interval, ``imu.t[0] - 1 / imu_rate_hz``.
    position : ndarray, shape (3,)
        Position of the IMU, as :class:`GnssStream` positions (``(lat, lon, h)``
        in rad, rad, m, or north-east-down m).
    velocity_n : ndarray, shape (3,)
        North-east-down velocity, m/s.
    q_nb : ndarray, shape (4,), optional
        Scalar-last quaternion of ``C_nb``; None when only the position and
        velocity are stated (an alignment then finds the attitude).
    attitude_sigma, velocity_sigma, position_sigma : ndarray, shape (3,), optional
        1-sigma of the attitude error about north, east and down (rad), of the
        velocity (m/s, NED) and of the position (m, NED); None leaves them to the
        estimator's configuration.
    """

    t: float
    position: FloatArray
    velocity_n: FloatArray
    q_nb: FloatArray | None = None
    attitude_sigma: FloatArray | None = None
    velocity_sigma: FloatArray | None = None
    position_sigma: FloatArray | None = None

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, StatedInitialState):
            return NotImplemented
        for f in fields(self):
            x, y = getattr(self, f.name), getattr(other, f.name)
            if (x is None) != (y is None) or (x is not None and not np.array_equal(x, y)):
                return False
        return True

    __hash__ = None  # type: ignore[assignment]  # holds arrays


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
    sensor_model : SensorModel
        The stated statistical model of the IMU (the grade the data set was made
        with or that the importer was told), so estimators start from a sensible
        model.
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
    initial : StatedInitialState or None
        The stated initial state, where the data set has one.
    phases : dict
        Flight phases by name, each a list of ``[start, end]`` times in s
        (empty for data without phases).
    """

    frame: Frame
    imu_rate_hz: float
    gravity: float = 0.0
    sensor_model: SensorModel = field(default_factory=SensorModel)
    truth_parameters: dict[str, Any] = field(default_factory=dict)
    scenario_name: str = ""
    scenario_text: str = ""
    seed: int | None = None
    flexobs_version: str = ""
    schema_version: int = SCHEMA_VERSION
    initial: StatedInitialState | None = None
    phases: dict[str, Any] = field(default_factory=dict)
