r"""Where a filter starts: a stated initial state, or a coarse alignment of the log.

:func:`initial_state` picks, from the configuration's ``[initial]`` and the data set
(``docs/estimation.md``): a state stated by the configuration or the data set
(:class:`InitialState` with ``method = "stated"``), or :func:`coarse_alignment`, which
finds the attitude in one of three ways, chosen from the data:

``"static"``
    The vehicle is at rest for the first ``static_s`` seconds of the log
    (the GNSS speed stays below :data:`STATIC_GNSS_SPEED` and the IMU's
    1-s mean specific force and rate stay steady). *Levelling* finds roll and
    pitch from the mean specific force, *gyrocompassing* finds the heading from
    the horizontal part of the mean body rate, which at rest is the Earth rate
    (Groves, *Principles of GNSS, Inertial, and Multisensor Integrated
    Navigation Systems*, 2nd ed., 2013, sec. 5.6.2). It needs Earth rate, so
    only the ``"wgs84"`` frame supports it.
``"gnss-velocity"``
    At the first GNSS epoch with a horizontal speed above ``min_speed``, the
    heading is the track angle ``atan2(v_E, v_N)`` of the GNSS velocity, on the
    assumption that **the body x axis points along the horizontal velocity** (no
    sideslip, no crab; covered by :data:`CRAB_SIGMA`). Roll and pitch come from
    levelling against the mean specific force over a few seconds around that
    epoch minus the acceleration the GNSS shows (``f_n = a_n - g_n`` plus the
    Coriolis term).
``"gnss-track"``
    Without GNSS velocity: the first fixes (at least :data:`TRACK_MIN_FIXES`,
    however sparse) are fitted by least squares to the IMU's motion between them,
    for the attitude, velocity and position at the start of the log (or of the
    first stretch faster than ``min_speed``), with the same no-crab assumption
    at that instant (:func:`_fit_track`). The flat frame, with no Earth rate,
    always aligns from GNSS.

Vibration
---------
The data carry broadband vibration of several m/s^2 rms at the sample level,
and the instrument block rocks on its isolators by tens of arcsec. Nothing
here uses sample variances. The static solution works on the running sums:

* the body rotation since the start of the window, ``phi(t)``, from the
  coning-compensated increments (:func:`~flexobs.models.strapdown.navigation_increments`)
  composed exactly, and the running velocity sum;
* the body rate is the least-squares *slope* of ``phi(t)``; the straight line
  itself defines a mean, non-vibrating body frame ``m`` (fixed to the Earth
  at rest); each velocity increment is resolved in ``m`` before summing, so
  the rocking neither tilts nor rectifies into the mean specific force
  (a sculling-like product of rocking angle and linear vibration), and the
  specific force is the slope of the resolved running sum;
* a slope, unlike the end-to-end difference ``sum / T``, does not pick up the
  vibration velocity (or angle) at the two ends of the window: for a
  component of amplitude ``V`` at angular frequency ``omega`` the error falls
  from ``V / T`` to about ``12 V / (omega T^2)``. The price is 10 % in the
  white-noise part: the slope of a random walk over ``T`` has the variance
  ``(6/5) q / T``, against ``q / T`` for ``sum / T``;
* the attitude returned is that of the *actual* body at the end of the
  window: ``C_nb = C_nm C_mb(t_end)``, where ``C_mb(t_end)`` is the measured
  rocking at that instant.

Error state and sigmas
----------------------
``attitude_sigma`` is the 1-sigma of the small rotation ``psi`` (n frame,
N-E-D) in ``C_nb_true = exp(-[psi x]) C_nb_est``, i.e. of the rotation vector of
``C_nb_est C_nb_true^T``. First order, for a static alignment at latitude
``L`` with gravity ``g`` and Earth rate ``Omega`` (errors ``b`` resolved in
the n frame; cf. Titterton & Weston, *Strapdown Inertial Navigation
Technology*, 2nd ed., 2004, sec. 10.3):

.. math::
    \psi_N = -b_{a,E}/g, \qquad \psi_E = b_{a,N}/g, \qquad
    \psi_D = -\frac{b_{g,E}}{\Omega\cos L} - \psi_N \tan L .

The static sigmas add, in quadrature, the modelled sensor errors of
the stated sensor model (turn-on bias plus the current Gauss-Markov value; misalignment;
gyro g-sensitivity and scale factor), the white noise over the window (the
larger of the model's and an empirical one: the spread of the slopes over
sub-segments of the window, which also sees vibration and whatever the model
leaves out) and the gyro random walk at the end of the window, which the
rocking correction cannot tell from rocking (``sqrt(2 T / 15) ARW``, 0.34 arcsec
for navigation grade and a minute).

The GNSS-velocity sigmas add the GNSS noise through the fits (with the antenna's
lever-arm velocity ``|w| |l|`` under vibration counted as noise on every fix),
the accelerometer errors, and, for the heading, :data:`CRAB_SIGMA`; a heading
error turns the GNSS acceleration and so tilts the levelling, which the tilt
sigma carries. The track sigmas are the fit's covariance with the GNSS sigmas
inflated, the no-crab allowance and the accelerometer and gyro errors added.

The modelled parts are multiplied by :data:`SIGMA_INFLATION` and the results
floored: these formulas miss what the model does not describe (bias
instability beyond its Gauss-Markov sigma, flexure and other vibration
rectification, time-correlated GNSS errors). A filter started with too small a
covariance can lock onto a wrong attitude; one started with a somewhat large
one converges a little later, which is the cheaper mistake.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import chi2

from flexobs.datasets.data import DatasetInfo, GnssStream, ImuChunk, SensorModel
from flexobs.datasets.initial_state import user_position
from flexobs.errors import DataError
from flexobs.estimators.compensation import SensorEstimates
from flexobs.estimators.config import (
    ATTITUDE_SIGMA_DEG,
    POSITION_SIGMA_M,
    VELOCITY_SIGMA_M_PER_S,
    EskfConfig,
)
from flexobs.models import earth as em
from flexobs.models import units
from flexobs.models.earth import EarthModel, FlatEarth, Wgs84
from flexobs.models.rotations import (
    dcm_to_quat,
    euler_to_dcm,
    quat_conjugate,
    quat_cumprod,
    quat_multiply,
    quat_rotate,
    quat_to_dcm,
    quat_to_rotvec,
    rotvec_to_dcm,
    rotvec_to_quat,
    skew,
)
from flexobs.models.strapdown import navigation_increments

FloatArray = NDArray[np.float64]

# --- static detection ------------------------------------------------------------------------

SUBWINDOW_S: Final = 1.0
"""Length of the sub-windows whose summed increments must stay steady at rest, s."""

STEADY_SPECIFIC_FORCE: Final = 0.1
"""Largest departure of a 1-s mean specific force from the window mean at rest, m/s^2.

The ground idle of ``flight-vibration`` (isolated block, several m/s^2 rms at the
sample level) shows 0.04 m/s^2; starting, braking or being pushed gives 0.3 or more.
Raised to six times the 1-s white noise of the model when that is larger."""

STEADY_RATE: Final = 1e-3
"""Largest departure of a 1-s mean body rate from the window mean at rest, rad/s.

The rocking on the isolators of ``flight-vibration`` shows 2e-4 rad/s; a taxi turn
is 4e-2 rad/s. Raised to six times the 1-s white noise of the model when larger."""

STATIC_GNSS_SPEED: Final = 0.5
"""GNSS speed below which the vehicle may be at rest, m/s."""

GRAVITY_TOLERANCE: Final = 0.1
"""Largest difference between the magnitudes of the mean specific force and gravity, m/s^2."""

EARTH_RATE_TOLERANCE: Final = 1e-5
"""Largest difference between the magnitudes of the mean body rate and the Earth rate, rad/s.

About 2 deg/hr: a body turning steadily (which the 1-s means cannot see) is not at
rest. Raised to five gyro-bias sigmas when that is larger."""

# --- sigmas ----------------------------------------------------------------------------------

SIGMA_INFLATION: Final = 2.0
"""Factor on the modelled attitude sigmas, for the error sources the model leaves out."""

TILT_SIGMA_FLOOR: Final = 1e-5
"""Smallest stated roll/pitch sigma, rad (2 arcsec): below the reach of any coarse alignment."""

HEADING_SIGMA_FLOOR: Final = 1e-4
"""Smallest stated heading sigma, rad (21 arcsec)."""

CRAB_SIGMA: Final = 3.0 * units.DEG
"""Sideslip or crab between the body x axis and the horizontal velocity, 1-sigma, rad.

A few degrees for a wheeled or taxiing vehicle; an aircraft in a crosswind crabs more,
and a vehicle reversing points the other way: neither is covered."""

STATIC_VELOCITY_SIGMA: Final = 0.05
"""1-sigma of the zero velocity of a static alignment, m/s: vibration velocities are
mm/s, and creep within the steadiness tolerances stays below this over a minute."""

VELOCITY_MARGIN: Final = 0.05
"""Added in quadrature to a GNSS velocity sigma, m/s (latency, time-correlated errors)."""

POSITION_SIGMA_FLOOR: Final = 0.05
"""Smallest stated position sigma, m."""

STATIC_HEADING_SIGMA_MAX: Final = 5.0 * units.DEG
"""A static heading with a larger sigma (gyros too poor to gyrocompass) gives way to a
GNSS alignment when the GNSS allows one."""

# --- windows ---------------------------------------------------------------------------------

VELOCITY_FIT_HALF_S: Final = 2.0
"""Half-width of the window around the alignment epoch when GNSS velocity is logged, s.

The GNSS acceleration is the slope of a line fitted to the velocities in it; the
IMU specific force is averaged over the same window. 1 Hz fixes of 0.05 m/s give an
acceleration of 0.016 m/s^2 (1.6 mrad of tilt): a longer window would average more
noise but blur manoeuvres."""

TRACK_SPAN_S: Final = 30.0
"""Span of the GNSS fixes a position-only (track) alignment fits, from the start of its
window, s; sparser fixes take :data:`TRACK_MIN_FIXES` however long they span. 30 s of
1.5-m fixes at 7 m/s give the heading to about 0.5 deg; the gyros and accelerometers of
any grade above consumer add less than that over the span."""

TRACK_MIN_FIXES: Final = 4
"""Fewest fixes of a track alignment. Nine unknowns against three equations per fix and two
from the no-crab assumption: three fixes would leave two degrees of freedom, and a heading
10 s fixes pin to no better than 10 deg; a fourth brings that to a few degrees."""

TRACK_HEADING_SIGMA_MAX: Final = 30.0 * units.DEG
"""A track window whose heading sigma exceeds this gives way to a later one (and, the last,
is refused): the track left the heading open."""

TRACK_CHORD_S: Final = 10.0
"""Shortest chord of the path whose mean speed must exceed ``min_speed``, s: 1.5-m fixes
add about 0.3 m/s to the speed along 10-s chords of a vehicle at rest."""

CRAB_SPEED_FLOOR: Final = 1.0
"""Speed below which the no-crab assumption's velocity sigma stops shrinking, m/s."""

MISFIT_PROBABILITY: Final = 0.99
"""A track fit whose chi-square exceeds this quantile widens its covariance by it."""

MAX_ITERATIONS: Final = 30
"""Gauss-Newton iterations of a track alignment (it converges in three to five)."""

SEGMENT_S: Final = 10.0
"""Length of the sub-segments whose spread gives the empirical noise of a static window, s."""


@dataclass(frozen=True)
class InitialState:
    """Where a filter starts: a navigation state at an IMU sample boundary and its 1-sigma.

    Attributes
    ----------
    index : int
        The first IMU sample the filter integrates (0: the whole log); the state is
        valid at the start of its interval, after sample ``index - 1``.
    t : float
        That time, s: ``imu.t[index - 1]``, or ``imu.t[0] - h`` for ``index = 0``.
    position : ndarray, shape (3,)
        Position of the IMU in the model's coordinates (``(lat, lon, h)`` in
        rad, rad, m for ``"wgs84"``, north-east-down m for ``"flat"``).
    v_n : ndarray, shape (3,)
        North-east-down velocity, m/s.
    q_nb : ndarray, shape (4,)
        Scalar-last quaternion of ``C_nb``.
    attitude_sigma : ndarray, shape (3,)
        1-sigma of the attitude error about north, east and down (n frame), rad.
    velocity_sigma : ndarray, shape (3,)
        1-sigma of the velocity, NED, m/s.
    position_sigma : ndarray, shape (3,)
        1-sigma of the position, NED, m.
    method : str
        How it was found: ``"static"``, ``"gnss-velocity"``, ``"gnss-track"``
        (coarse alignments), ``"stated"`` (given by the data set or the
        configuration), or a caller's own word.
    description : str
        One line for a user: what was done and why (empty: ``method`` says it).
    sensors : SensorEstimates, optional
        Starting sensor estimates; None starts them at zero.
    correlation : ndarray, shape (9, 9), optional
        Correlation of the attitude, velocity and position errors (in that order, each
        north-east-down), as a fit finds them (a heading error goes with a velocity
        error across the track); None: uncorrelated.
    """

    index: int
    t: float
    position: FloatArray
    v_n: FloatArray
    q_nb: FloatArray
    attitude_sigma: FloatArray
    velocity_sigma: FloatArray
    position_sigma: FloatArray
    method: str
    description: str = ""
    sensors: SensorEstimates | None = None
    correlation: FloatArray | None = None

    @property
    def summary(self) -> str:
        """The one line a result records."""
        return self.description or self.method

    def covariance(self) -> FloatArray:
        """Covariance of the attitude, velocity and position errors, shape (9, 9), SI."""
        sigma = np.concatenate([self.attitude_sigma, self.velocity_sigma, self.position_sigma])
        R = np.eye(9) if self.correlation is None else self.correlation
        out: FloatArray = sigma[:, None] * R * sigma[None, :]
        return out


# --- the parts of the stated sensor model that bound an alignment ----------------------------


def _accel_error(model: SensorModel, g: float) -> float:
    """Constant horizontal specific-force error at rest, m/s^2 (a misalignment tilts g)."""
    return math.hypot(model.accel_bias_total, model.accel.misalignment_sigma * g)


def _gyro_error(model: SensorModel, g: float, earth_rate: float) -> float:
    """Constant rate error at rest, rad/s."""
    gyro = model.gyro
    return float(
        np.linalg.norm(
            [
                model.gyro_bias_total,
                gyro.g_sensitivity_sigma * g,
                gyro.misalignment_sigma * earth_rate,
                gyro.scale_factor_sigma * earth_rate,
            ]
        )
    )


def _rate_noise(model: SensorModel, T: float) -> float:
    """White noise of a mean rate over ``T`` s (ARW and the two quantization ends), rad/s."""
    return math.sqrt(model.gyro.arw**2 / T + model.gyro.quantization**2 / (6.0 * T * T))


def _force_noise(model: SensorModel, T: float) -> float:
    """White noise of a mean specific force over ``T`` s, m/s^2."""
    return math.sqrt(model.accel.vrw**2 / T + model.accel.quantization**2 / (6.0 * T * T))


# --- small helpers ---------------------------------------------------------------------------


def level(f_b: ArrayLike) -> tuple[float, float]:
    r"""Roll and pitch that make ``f_b`` point straight up (Groves sec. 5.6.2).

    At rest ``f_b = C_bn (-g_n) = g [sin(pitch), -cos(pitch) sin(roll), -cos(pitch) cos(roll)]``,
    so ``roll = atan2(-f_y, -f_z)`` and ``pitch = atan2(f_x, sqrt(f_y^2 + f_z^2))``.

    Parameters
    ----------
    f_b : array_like, shape (3,)
        Specific force (or minus gravity) in body axes, m/s^2.

    Returns
    -------
    roll, pitch : float
        rad.
    """
    fx, fy, fz = (float(x) for x in np.asarray(f_b, dtype=float))
    return math.atan2(-fy, -fz), math.atan2(fx, math.hypot(fy, fz))


def gyrocompass(w_b: ArrayLike, roll: float, pitch: float, w_ie_n: ArrayLike) -> float:
    """Heading from the body rate at rest, given roll and pitch (Groves sec. 5.6.2).

    The rate resolved in the levelled, not yet yawed frame ``L`` (``C_nb = Rz(yaw) C_Lb``)
    is ``Rz(yaw)^T w_ie_n``; its horizontal part points along the horizontal Earth
    rate (north), turned by ``-yaw``.

    Parameters
    ----------
    w_b : array_like, shape (3,)
        Mean body rate against inertial space, body axes, rad/s.
    roll, pitch : float
        rad.
    w_ie_n : array_like, shape (3,)
        Earth rate in NED, rad/s; its horizontal part must not vanish.

    Returns
    -------
    float
        Yaw in rad, in ``(-pi, pi]``.
    """
    w_L = euler_to_dcm(roll, pitch, 0.0) @ np.asarray(w_b, dtype=float)
    w_ie_n = np.asarray(w_ie_n, dtype=float)
    yaw = math.atan2(-w_L[1], w_L[0]) + math.atan2(w_ie_n[1], w_ie_n[0])
    return math.atan2(math.sin(yaw), math.cos(yaw))


def _line(t: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Least-squares intercept (at ``t = 0``) and slope of ``y`` (n, 3) against ``t`` (n,)."""
    tm = t.mean()
    dt = t - tm
    slope = dt @ (y - y.mean(axis=0)) / (dt @ dt)
    return y.mean(axis=0) - slope * tm, slope


def _poly_fit(
    dt: FloatArray, y: FloatArray, sigma: FloatArray, degree: int
) -> tuple[FloatArray, FloatArray]:
    """Weighted polynomial fit per axis, ``y[:, a] = sum_k c[k, a] dt^k``.

    Returns the coefficients ``c`` (degree + 1, 3) and their variances (degree + 1, 3)
    from the stated sigmas (white errors assumed).
    """
    A = np.vander(dt, degree + 1, increasing=True)
    coef = np.empty((degree + 1, 3))
    var = np.empty((degree + 1, 3))
    for a in range(3):
        w = 1.0 / np.maximum(sigma[:, a], 1e-9) ** 2
        N = A.T @ (w[:, None] * A)
        cov = np.linalg.inv(N)
        coef[:, a] = cov @ (A.T @ (w * y[:, a]))
        var[:, a] = np.diag(cov)
    return coef, var


def _local_ned(p: FloatArray, ref: FloatArray, frame: str) -> FloatArray:
    """North-east-down offsets (m) of positions ``p`` (n, 3) from ``ref`` (3,)."""
    if frame == "wgs84":
        return em.ned_from_lla(p[:, 0], p[:, 1], p[:, 2], (ref[0], ref[1], ref[2]))
    return p - ref


def _seconds(t: float) -> str:
    """A time for a message, without the "-0.0" that rounding leaves at the start of a log."""
    return f"{round(t, 3) + 0.0:.1f}"


def _norm(x: ArrayLike) -> float:
    return float(np.linalg.norm(np.asarray(x, dtype=float)))


# --- the alignment ---------------------------------------------------------------------------

_STATE_IT: Final = (
    "state the initial attitude: flexobs import --initial-attitude-deg ROLL PITCH YAW, or "
    "initial.attitude_deg"
)


def coarse_alignment(
    imu: ImuChunk,
    gnss: GnssStream | None,
    frame: str,
    earth: EarthModel,
    model: SensorModel,
    *,
    static_s: float = 60.0,
    min_speed_m_per_s: float = 3.0,
    position: ArrayLike | None = None,
    position_sigma_m: ArrayLike = 10.0,
) -> InitialState:
    """Initial attitude, velocity and position from the start of a log.

    Static if the vehicle is at rest over the first ``static_s`` seconds and the
    model has Earth rate (levelling and gyrocompassing); otherwise, or in the
    flat frame, from the first GNSS epoch faster than ``min_speed_m_per_s``
    (heading from the GNSS velocity or track, the body x axis assumed along
    the horizontal velocity). See the module docstring for the methods and
    the sigmas.

    Parameters
    ----------
    imu : ImuChunk
        The first part of the log (a few minutes are plenty), samples ``(n,)``.
    gnss : GnssStream or None
        GNSS fixes; only those within the IMU's time span are used.
    frame : {"wgs84", "flat"}
        Coordinates of the positions.
    earth : EarthModel
        Gravity, Earth and transport rate, position arithmetic.
    model : SensorModel
        The data set's stated sensor model (biases, noise, misalignment, ...).
        Used to state the sigmas and to widen the steadiness tolerances for
        noisy sensors.
    static_s : float
        Length of the static window at the start, s (at least 3 s).
    min_speed_m_per_s : float
        Horizontal speed above which the GNSS velocity gives the heading, m/s.
    position : array_like, shape (3,), optional
        Known IMU position (model coordinates) for a static alignment without GNSS.
    position_sigma_m : float or array_like, shape (3,)
        Its 1-sigma, NED, m.

    Returns
    -------
    InitialState
        With ``method`` ``"static"``, ``"gnss-velocity"`` or ``"gnss-track"``.

    Raises
    ------
    DataError
        When the log allows no alignment: not static (or too short for the
        static window) and no GNSS, or a GNSS that never gets faster than
        ``min_speed_m_per_s``; a flat frame without GNSS; a static WGS-84 start
        without GNSS or ``position``.
    ValueError
        For a bad ``frame``, ``static_s`` or ``min_speed_m_per_s``.
    """
    if frame not in ("wgs84", "flat"):
        raise ValueError(f"frame must be 'wgs84' or 'flat', not {frame!r}")
    if not static_s >= 3.0 * SUBWINDOW_S:
        raise ValueError(f"static_s must be at least {3.0 * SUBWINDOW_S} s, not {static_s}")
    if not min_speed_m_per_s > 0.0:
        raise ValueError(f"min_speed_m_per_s must be > 0, not {min_speed_m_per_s}")
    n = len(imu)
    if n < 2:
        raise DataError(f"alignment needs a static start or GNSS: {n} IMU samples")
    h = float(np.median(np.diff(imu.t)))
    t_start = float(imu.t[0]) - h
    known = None if position is None else np.asarray(position, dtype=float).reshape(3)
    known_sigma = np.broadcast_to(np.asarray(position_sigma_m, dtype=float), (3,)).copy()

    n1 = max(1, round(SUBWINDOW_S / h))
    n_w = math.floor(static_s / SUBWINDOW_S + 1e-9) * n1
    fix = None
    ref = known
    if n_w > n:
        reason: str | None = (
            f"the IMU log holds {n * h:.1f} s, less than the {static_s:.1f} s static window"
        )
    else:
        fix = _static_fix(gnss, t_start, float(imu.t[n_w - 1]))
        if gnss is not None and fix is not None:
            ref = gnss.position[fix]
        reason = _not_static(imu, n_w, n1, h, gnss, frame, earth, model, ref)
    if reason is not None:
        if gnss is None:
            raise DataError(
                f"alignment needs a static start, GNSS or a stated attitude: {reason}, and there "
                f"is no GNSS ({_STATE_IT})"
            )
        return _moving(imu, h, t_start, gnss, frame, earth, model, min_speed_m_per_s, reason)

    if ref is None and frame == "wgs84":
        raise DataError(
            "static alignment needs the start position: no GNSS fix in the static window "
            "and no position=..."
        )
    lat, _ = earth.lat_h(np.zeros(3) if ref is None else ref)
    if _norm(earth.earth_rate_n(lat)[:2]) == 0.0:
        # no Earth rate (flat frame), or a pole: levelling alone leaves the heading open
        why = "at rest, but without horizontal Earth rate there is no heading to gyrocompass"
        if gnss is None:
            raise DataError(
                f"alignment needs GNSS or a stated attitude: {why} (flat frame), and there is no "
                f"GNSS ({_STATE_IT})"
            )
        return _moving(imu, h, t_start, gnss, frame, earth, model, min_speed_m_per_s, why)
    static = _static(
        imu,
        n_w,
        per=_nav_samples(n1),
        h=h,
        t_start=t_start,
        gnss=gnss,
        fix=fix,
        known=known,
        known_sigma=known_sigma,
        earth=earth,
        model=model,
    )
    if gnss is not None and static.attitude_sigma[2] > STATIC_HEADING_SIGMA_MAX:
        why = (
            f"the static heading sigma is {math.degrees(static.attitude_sigma[2]):.1f} deg, "
            "gyros too poor to gyrocompass"
        )
        try:
            return _moving(imu, h, t_start, gnss, frame, earth, model, min_speed_m_per_s, why)
        except DataError:
            return static
    return static


def _nav_samples(n1: int) -> int:
    """Samples per navigation interval: about 10 ms, dividing the samples of a sub-window."""
    return max(d for d in range(1, max(1, n1 // 100) + 1) if n1 % d == 0)


def _static_fix(gnss: GnssStream | None, t_start: float, t_end: float) -> int | None:
    """The GNSS fix nearest the end of the static window, if one lies within it (+- 1 s)."""
    if gnss is None or gnss.t.size == 0:
        return None
    k = int(np.argmin(np.abs(gnss.t - t_end)))
    return k if t_start - 1.0 <= gnss.t[k] <= t_end + 1.0 else None


def _not_static(
    imu: ImuChunk,
    n_w: int,
    n1: int,
    h: float,
    gnss: GnssStream | None,
    frame: str,
    earth: EarthModel,
    model: SensorModel,
    ref: FloatArray | None,
) -> str | None:
    """Why the first ``n_w`` samples are not at rest, or None if they are."""
    T1 = n1 * h
    # Summed increments over 1 s: broadband vibration integrates out, motion does not.
    f_k = imu.dv[:n_w].reshape(-1, n1, 3).sum(axis=1) / T1
    w_k = imu.dtheta[:n_w].reshape(-1, n1, 3).sum(axis=1) / T1
    f_mean, w_mean = f_k.mean(axis=0), w_k.mean(axis=0)
    tol_f = max(STEADY_SPECIFIC_FORCE, 6.0 * _force_noise(model, T1))
    tol_w = max(STEADY_RATE, 6.0 * _rate_noise(model, T1))
    dev_f = float(np.linalg.norm(f_k - f_mean, axis=1).max())
    dev_w = float(np.linalg.norm(w_k - w_mean, axis=1).max())
    t0 = float(imu.t[0]) - h
    span = f"from t={_seconds(t0)} s over {n_w * h:.1f} s"
    if dev_f > tol_f:
        return (
            f"not at rest {span}: the 1-s mean specific force departs from its mean "
            f"by up to {dev_f:.3g} m/s^2"
        )
    if dev_w > tol_w:
        return (
            f"not at rest {span}: the 1-s mean body rate departs from its mean "
            f"by up to {dev_w:.3g} rad/s"
        )
    lat, hgt = earth.lat_h(np.zeros(3) if ref is None else ref)
    g = _norm(earth.gravity_n(lat, hgt))
    if ref is not None or frame == "flat":
        if abs(_norm(f_mean) - g) > GRAVITY_TOLERANCE:
            return (
                f"not at rest {span}: the mean specific force is {_norm(f_mean):.3f} m/s^2, "
                f"gravity {g:.3f} m/s^2"
            )
        rate = _norm(earth.earth_rate_n(lat))
        tol = max(EARTH_RATE_TOLERANCE, 5.0 * _gyro_error(model, g, rate))
        if abs(_norm(w_mean) - rate) > tol:
            return (
                f"not at rest {span}: the mean body rate is {_norm(w_mean):.3g} rad/s, "
                f"the Earth rate {rate:.3g} rad/s"
            )
    if gnss is not None:
        inside = (gnss.t >= t0) & (gnss.t <= float(imu.t[n_w - 1]))
        if gnss.velocity is not None:
            speed = float(np.linalg.norm(gnss.velocity[inside], axis=1).max(initial=0.0))
            if speed > STATIC_GNSS_SPEED:
                return f"not at rest {span}: the GNSS speed reaches {speed:.2f} m/s"
        elif np.count_nonzero(inside) >= 3:
            p = gnss.position[inside]
            p_n = _local_ned(p, p[0], frame)
            _, v = _line(gnss.t[inside], p_n)
            if _norm(v) > STATIC_GNSS_SPEED:
                return f"not at rest {span}: the GNSS positions move at {_norm(v):.2f} m/s"
    return None


def _segment_spread(tau: FloatArray, y: FloatArray, segments: int) -> float:
    """Empirical sigma of the slope of ``y`` over the whole window from the spread of the
    slopes over ``segments`` equal parts (pooled over the three axes)."""
    size = (tau.size - 1) // segments
    parts = [slice(j * size, (j + 1) * size + 1) for j in range(segments)]
    slopes = np.array([_line(tau[s], y[s])[1] for s in parts])
    # the mean of the segment slopes and the slope over the whole window have (nearly)
    # the same white-noise variance, (6/5) q / T
    return float(np.sqrt(slopes.var(axis=0, ddof=1).mean() / segments))


def _static(
    imu: ImuChunk,
    n_w: int,
    *,
    per: int,
    h: float,
    t_start: float,
    gnss: GnssStream | None,
    fix: int | None,
    known: FloatArray | None,
    known_sigma: FloatArray,
    earth: EarthModel,
    model: SensorModel,
) -> InitialState:
    """Levelling and gyrocompassing over the first ``n_w`` samples (at rest)."""
    nav = navigation_increments(imu.dtheta[:n_w], imu.dv[:n_w], per)
    tau = np.concatenate([[t_start], imu.t[per - 1 : n_w : per]]) - t_start
    T = float(tau[-1])
    ident = np.array([[0.0, 0.0, 0.0, 1.0]])
    q_b0b = np.concatenate([ident, quat_cumprod(rotvec_to_quat(nav.phi))])
    phi = quat_to_rotvec(q_b0b)
    # At rest the body turns at the constant w_ib_b = C_bn w_ie_n, so phi(t) = w t
    # exactly; the fitted line is the mean (non-rocking) body frame m.
    a, w_fit = _line(tau, phi)
    # m turns at a constant w_b in its own axes from exp(a) on, exp(a) exp(w_b tau);
    # that is the line a + w_fit tau to first order if w_fit = w_b + a x w_b / 2 (BCH)
    w_b = w_fit - 0.5 * np.cross(a, w_fit)
    q_b0m = quat_multiply(rotvec_to_quat(a), rotvec_to_quat(tau[:, None] * w_b))
    q_mb = quat_multiply(quat_conjugate(q_b0m), q_b0b)
    # velocity increments resolved in m at the start of each interval (navigation_increments
    # gives them in the body axes there): the rocking neither tilts nor rectifies
    v_m = np.concatenate([np.zeros((1, 3)), np.cumsum(quat_rotate(q_mb[:-1], nav.dv_b), axis=0)])
    _, f_raw = _line(tau, v_m)
    # m itself turns by w_b dtau within an interval, so the increment of the constant f_m,
    # resolved at the interval's start, is (I + [w_b x] dtau / 2) f_m dtau: 0.4 micro-rad
    # of tilt at the Earth rate and 10 ms
    f_m = f_raw - 0.5 * per * h * np.cross(w_b, f_raw)

    roll, pitch = level(f_m)
    if fix is not None:
        assert gnss is not None
        p_ant = gnss.position[fix]
        p_sigma = gnss.position_sigma[fix]
        lever = gnss.lever_arm_b
    else:
        assert known is not None
        p_ant, p_sigma, lever = known, known_sigma, np.zeros(3)
    lat, hgt = earth.lat_h(p_ant)
    w_ie_n = earth.earth_rate_n(lat)
    yaw = gyrocompass(w_b, roll, pitch, w_ie_n)
    C_nm = euler_to_dcm(roll, pitch, yaw)
    # the attitude of the actual body at the end of the window: C_nb = C_nm C_mb
    C_nb = C_nm @ quat_to_dcm(q_mb[-1])

    g = _norm(earth.gravity_n(lat, hgt))
    rate = _norm(w_ie_n)
    rate_h = _norm(w_ie_n[:2])
    tan_lat = abs(float(w_ie_n[2])) / rate_h
    segments = min(12, max(3, round(T / SEGMENT_S)))
    # slope of a random walk: variance (6/5) q / T
    white_f = max(math.sqrt(1.2) * _force_noise(model, T), _segment_spread(tau, v_m, segments))
    white_w = max(math.sqrt(1.2) * _rate_noise(model, T), _segment_spread(tau, phi, segments))
    # the gyro random walk's departure from the fitted line at the end, which the rocking
    # correction takes for rocking: variance 2 q T / 15 (per axis, body or n frame)
    walk = math.sqrt(2.0 * T / 15.0) * model.gyro.arw
    tilt = math.hypot(_accel_error(model, g) / g, white_f / g)
    heading = float(
        np.linalg.norm(
            [math.hypot(_gyro_error(model, g, rate), white_w) / rate_h, tilt * tan_lat, walk]
        )
    )
    tilt = math.hypot(tilt, walk)
    tilt = max(SIGMA_INFLATION * tilt, TILT_SIGMA_FLOOR)
    heading = min(max(SIGMA_INFLATION * heading, HEADING_SIGMA_FLOOR), math.pi)

    lever_n = C_nb @ lever
    pos = earth.displace(p_ant, -lever_n)
    pos_sigma = np.maximum(np.hypot(p_sigma, _norm(lever) * heading), POSITION_SIGMA_FLOOR)
    return InitialState(
        index=n_w,
        t=float(imu.t[n_w - 1]),
        position=np.asarray(pos, dtype=float),
        v_n=np.zeros(3),
        q_nb=dcm_to_quat(C_nb),
        attitude_sigma=np.array([tilt, tilt, heading]),
        velocity_sigma=np.full(3, STATIC_VELOCITY_SIGMA),
        position_sigma=pos_sigma,
        method="static",
        description=(
            f"coarse alignment: static {T:.1f} s from t={_seconds(t_start)}: levelling and "
            "gyrocompassing"
        ),
    )


def _moving(
    imu: ImuChunk,
    h: float,
    t_start: float,
    gnss: GnssStream,
    frame: str,
    earth: EarthModel,
    model: SensorModel,
    min_speed: float,
    why: str,
) -> InitialState:
    """A moving alignment: from the GNSS velocity when it is logged, else from the track."""
    if gnss.velocity is None:
        return _track(imu, h, t_start, gnss, frame, earth, model, min_speed, why)
    if gnss.velocity_sigma is None:
        raise DataError("GNSS velocity without its sigma", field="gnss.velocity_sigma")
    half = VELOCITY_FIT_HALF_S
    eps = 1e-6 * h
    t_imu_end = float(imu.t[-1])
    found: tuple[int, float, NDArray[np.bool_]] | None = None
    for k in range(gnss.t.size):
        t_g = float(gnss.t[k])
        if t_g - half < t_start - eps or t_g + half > t_imu_end + eps:
            continue
        near = np.abs(gnss.t - t_g) <= half + eps
        if math.hypot(*gnss.velocity[k, :2]) > min_speed and np.count_nonzero(near) >= 2:
            found = (k, t_g, near)
            break
    if found is None:
        raise DataError(
            f"alignment needs a static start, GNSS velocity or a stated attitude: {why}, and "
            f"the GNSS horizontal speed never exceeds {min_speed:.1f} m/s with {2 * half:.0f} s "
            "of IMU data around it"
        )
    k, t_g, near = found

    # IMU samples whose intervals lie in the window; the state is at the sample nearest t_g
    j0 = int(np.searchsorted(imu.t, t_g - half + h - eps, side="left"))
    j1 = int(np.searchsorted(imu.t, t_g + half + eps, side="right"))
    index = int(np.argmin(np.abs(imu.t - t_g)))
    index = min(max(index, j0), j1 - 1)
    previous = None if j0 == 0 else (imu.dtheta[j0 - 1], imu.dv[j0 - 1])
    nav = navigation_increments(imu.dtheta[j0:j1], imu.dv[j0:j1], 1, previous)
    q = np.concatenate([[[0.0, 0.0, 0.0, 1.0]], quat_cumprod(rotvec_to_quat(nav.phi))])
    # Specific force resolved in the body axes at imu.t[index] (c): the body may turn in
    # the window, so each increment is rotated from the body axes at its start. As at rest,
    # the slope of the running sum, not sum / T, keeps the vibration velocity at the ends
    # out; for a force linear in time it is the force at the centre, as the GNSS slope is.
    v_0 = np.cumsum(quat_rotate(q[:-1], nav.dv_b), axis=0)
    T_w = float(imu.t[j1 - 1] - imu.t[j0]) + h
    _, f_0 = _line(
        np.concatenate([[0.0], imu.t[j0:j1] - imu.t[j0] + h]), np.vstack([[0, 0, 0], v_0])
    )
    f_c = quat_rotate(quat_conjugate(q[index - j0 + 1]), f_0)
    # The antenna moves by w_nb x l about the IMU: with vibration that is noise on every
    # velocity fix (0.1 m/s for 0.05 rad/s rms and 2 m), bounded by the rms body rate at
    # the sample level (a receiver's tracking loops smooth some of it)
    rate_rms = float(np.sqrt(np.mean(np.sum(imu.dtheta[j0:j1] ** 2, axis=1)))) / h
    lever = gnss.lever_arm_b
    lever_velocity = rate_rms * _norm(lever)
    sigma_fix = np.hypot(gnss.velocity_sigma[near], lever_velocity)
    coef, var = _poly_fit(gnss.t[near] - t_g, gnss.velocity[near], sigma_fix, 1)
    v0, acc, var_v, var_a = coef[0], coef[1], var[0], var[1]

    p_ant = gnss.position[k]
    lat, hgt = earth.lat_h(p_ant)
    g_n = earth.gravity_n(lat, hgt)
    g = _norm(g_n)
    w_ie_n = earth.earth_rate_n(lat)
    w_en_n = earth.transport_rate_n(lat, hgt, v0)
    # f_n = dv_n/dt - g_n + (2 w_ie + w_en) x v_n (Groves sec. 5.4.3): the non-gravitational
    # part k_n is what the GNSS shows
    k_n = acc + np.cross(2.0 * w_ie_n + w_en_n, v0)
    yaw = math.atan2(v0[1], v0[0])
    roll, pitch = level(f_c)
    for _ in range(50):
        # f_b - C_bn k_n = -C_bn g_n: re-level on it; converges like (|k_n| / g)^i
        C_nb = euler_to_dcm(roll, pitch, yaw)
        roll_new, pitch_new = level(f_c - C_nb.T @ k_n)
        done = abs(roll_new - roll) + abs(pitch_new - pitch) < 1e-13
        roll, pitch = roll_new, pitch_new
        if done:
            break
    C_nb = euler_to_dcm(roll, pitch, yaw)

    speed = math.hypot(v0[0], v0[1])
    track = math.sqrt(v0[1] ** 2 * var_v[0] + v0[0] ** 2 * var_v[1]) / speed**2
    heading = math.hypot(SIGMA_INFLATION * track, CRAB_SIGMA)
    common = _accel_error(model, g) ** 2 + 1.2 * _force_noise(model, T_w) ** 2  # slope: (6/5) q/T
    # tilt about N from east errors, about E from north errors; a heading error turns k_n
    tilt_n = math.sqrt(common + var_a[1] + (k_n[0] * heading) ** 2) / g
    tilt_e = math.sqrt(common + var_a[0] + (k_n[1] * heading) ** 2) / g
    tilt = np.maximum(SIGMA_INFLATION * np.array([tilt_n, tilt_e]), TILT_SIGMA_FLOOR)

    dt = float(imu.t[index]) - t_g
    pos = earth.displace(earth.displace(p_ant, -(C_nb @ lever)), v0 * dt)
    v_n = v0 + acc * dt
    v_sigma = np.sqrt(gnss.velocity_sigma[k] ** 2 + lever_velocity**2 + VELOCITY_MARGIN**2)
    method = "gnss-velocity"
    p_sigma = np.maximum(
        np.hypot(gnss.position_sigma[k], _norm(lever) * heading), POSITION_SIGMA_FLOOR
    )
    detail = (
        f"{method} at t={_seconds(float(imu.t[index]))} s, {speed:.1f} m/s: heading from the GNSS "
        f"velocity with the body x axis assumed along the horizontal velocity, levelled "
        f"against f - a over {T_w:.1f} s ({why})"
    )
    return InitialState(
        index=index + 1,
        t=float(imu.t[index]),
        position=np.asarray(pos, dtype=float),
        v_n=np.asarray(v_n, dtype=float),
        q_nb=dcm_to_quat(C_nb),
        attitude_sigma=np.array([tilt[0], tilt[1], heading]),
        velocity_sigma=v_sigma,
        position_sigma=p_sigma,
        method=method,
        description=f"coarse alignment: {detail}",
    )


def _track(
    imu: ImuChunk,
    h: float,
    t_start: float,
    gnss: GnssStream,
    frame: str,
    earth: EarthModel,
    model: SensorModel,
    min_speed: float,
    why: str,
) -> InitialState:
    """The state at the start of a window from the track of its first GNSS position fixes.

    The window starts at the start of the log or, while the track there is slower
    than ``min_speed``, at a later fix; it spans at least :data:`TRACK_MIN_FIXES`
    fixes and :data:`TRACK_SPAN_S` s of them when they are denser
    (:func:`_fit_track` does the fit).
    """
    eps = 1e-6 * h
    t_end = float(imu.t[-1])
    usable = np.flatnonzero((gnss.t >= t_start - eps) & (gnss.t <= t_end + eps))
    fastest = 0.0
    vague: InitialState | None = None
    for c in range(usable.size - TRACK_MIN_FIXES + 1):
        if c == 0:
            j0, t_a = 0, t_start
        else:
            # the IMU sample boundary at or just before the fix
            j0 = int(np.searchsorted(imu.t, gnss.t[usable[c]] + eps, side="right"))
            t_a = float(imu.t[j0 - 1]) if j0 > 0 else t_start
        rest = usable[c:]
        within = int(np.count_nonzero(gnss.t[rest] <= t_a + TRACK_SPAN_S + eps))
        fixes = rest[: max(TRACK_MIN_FIXES, within)]
        # the path along chords of TRACK_CHORD_S or more: the noise of 1-s fixes would
        # lengthen a path through all of them by metres per fix
        chords = [int(fixes[0])]
        for k in fixes[1:]:
            if gnss.t[k] - gnss.t[chords[-1]] >= TRACK_CHORD_S - eps or k == fixes[-1]:
                chords.append(int(k))
        p_n = _local_ned(gnss.position[chords], gnss.position[chords[0]], frame)
        path = float(np.sum(np.linalg.norm(np.diff(p_n[:, :2], axis=0), axis=1)))
        speed = path / float(gnss.t[fixes[-1]] - gnss.t[fixes[0]])
        fastest = max(fastest, speed)
        if speed > min_speed:
            a = _fit_track(imu, h, j0, t_a, gnss, fixes, frame, earth, model, why)
            if a.attitude_sigma[2] <= TRACK_HEADING_SIGMA_MAX:
                return a
            vague = vague or a
    if vague is not None:
        raise DataError(
            f"alignment from the GNSS track: {why}, and the track leaves the heading open "
            f"(1-sigma {math.degrees(vague.attitude_sigma[2]):.0f} deg or more, above "
            f"{math.degrees(TRACK_HEADING_SIGMA_MAX):.0f} deg)"
        )
    raise DataError(
        f"alignment needs a static start, GNSS velocity or a stated attitude: {why}, and the "
        f"GNSS track (positions only, {usable.size} fixes in the IMU span) never averages more "
        f"than {min_speed:.1f} m/s over {TRACK_MIN_FIXES} fixes or {TRACK_SPAN_S:.0f} s "
        f"(fastest {fastest:.2f} m/s)"
    )


def _fit_track(
    imu: ImuChunk,
    h: float,
    j0: int,
    t_a: float,
    gnss: GnssStream,
    fixes: NDArray[np.intp],
    frame: str,
    earth: EarthModel,
    model: SensorModel,
    why: str,
) -> InitialState:
    r"""Fit the attitude, velocity and position at ``t_a`` to the fixes ``fixes``.

    The IMU, integrated from ``t_a`` in the body axes ``b0`` of that instant, gives the
    body's rotation ``B(t) = C_{b0 b}(t)`` and the double integral ``P(t)`` of the
    specific force in ``b0``. In a local-level frame fixed to the Earth at the first
    fix (gravity ``g`` and Earth rate ``Omega`` constant over the window, transport
    rate neglected: 4e-5 rad over 300 m) the antenna is at

    .. math::
        p(t) = p_0 + C (u t + P(t) + B(t) l) - [\Omega\times] C P_1(t)
               + g t^2 / 2 - 2 [\Omega\times] \textstyle\iint v

    with ``C = C_{n b0}``, the velocity ``v_0 = C u`` (``u`` in body axes), the lever
    arm ``l``, and ``P_1`` the double integral of ``t f``: the local frame turns
    against the gyros' inertial frame by ``-Omega t``. Unknowns: ``p_0``, the three
    angles of ``C`` and ``u``, nine in all; the fixes give three equations each, and
    the assumption that **the body x axis points along the velocity** at ``t_a`` (no
    sideslip or crab) two more, ``u_y = u_z = 0`` with the 1-sigma
    :data:`CRAB_SIGMA` ``|u|``. Gravity in ``P`` sets roll and pitch (the
    accelerometers less the vehicle's acceleration, which the fit carries); the
    displacement along the body x axis, turned by the gyros' heading changes between
    the fixes, sets the heading, and the lateral acceleration of turns sets it
    independently of the crab assumption. Gauss-Newton on the rotation, starting
    from levelling and the heading of the first chord carried back by the gyros'
    heading change, converges in a few iterations.

    The 1-sigma is the fit's covariance with the GNSS position sigmas (and the
    accelerometers' white noise over the window added to each fix) multiplied by
    :data:`SIGMA_INFLATION`, so it carries the fix interval, the span and the curvature
    of the path; a fit whose chi-square exceeds its :data:`MISFIT_PROBABILITY`
    quantile has its GNSS sigmas scaled by the reduced chi-square. The modelled
    accelerometer error (tilt, ``b / g``) and gyro error over half the window
    (attitude), also inflated, are added in quadrature.
    """
    eps = 1e-6 * h
    t_fix = gnss.t[fixes] - t_a
    t_last = float(t_fix[-1])
    j1 = min(len(imu), int(np.searchsorted(imu.t, t_a + t_last - eps, side="left")) + 1)
    previous = None if j0 == 0 else (imu.dtheta[j0 - 1], imu.dv[j0 - 1])
    nav = navigation_increments(imu.dtheta[j0:j1], imu.dv[j0:j1], 1, previous)
    m = j1 - j0
    ident = np.array([[0.0, 0.0, 0.0, 1.0]])
    q = np.concatenate([ident, quat_cumprod(rotvec_to_quat(nav.phi))])  # B at the nodes
    tau = np.concatenate([[0.0], imu.t[j0:j1] - t_a])  # nodes (m + 1,)
    dv_0 = quat_rotate(q[:-1], nav.dv_b)  # increments in b0 axes
    mid = 0.5 * (tau[1:] + tau[:-1])

    def double(dv: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Running single and double integrals at the nodes (trapezoid between them)."""
        V = np.vstack([np.zeros(3), np.cumsum(dv, axis=0)])
        dt = np.diff(tau)[:, None]
        P = np.vstack([np.zeros(3), np.cumsum(0.5 * (V[1:] + V[:-1]) * dt, axis=0)])
        return V, P

    V, P = double(dv_0)
    _, P1 = double(mid[:, None] * dv_0)
    dt_n = np.diff(tau)[:, None]
    PP = np.vstack([np.zeros(3), np.cumsum(0.5 * (P[1:] + P[:-1]) * dt_n, axis=0)])

    def at_fixes(y: FloatArray) -> FloatArray:
        return np.stack([np.interp(t_fix, tau, y[:, a]) for a in range(3)], axis=1)

    P_k, P1_k, PP_k = at_fixes(P), at_fixes(P1), at_fixes(PP)
    node = np.clip(np.searchsorted(tau, t_fix - eps), 0, m)
    B_k = quat_to_dcm(q[node])  # (K, 3, 3)
    lever = np.asarray(gnss.lever_arm_b, dtype=float)
    L_k = B_k @ lever

    p_ref = gnss.position[fixes[0]]
    y = _local_ned(gnss.position[fixes], p_ref, frame)
    lat, hgt = earth.lat_h(p_ref)
    g_n = earth.gravity_n(lat, hgt)
    g = _norm(g_n)
    W = earth.earth_rate_n(lat)
    Wx = skew(W)
    # accelerometer white noise, double-integrated over t: variance q t^3 / 3 per axis
    sig_fix = np.sqrt(
        gnss.position_sigma[fixes] ** 2 + (model.accel.vrw**2 * t_fix**3 / 3.0)[:, None]
    )
    w_fix = 1.0 / sig_fix**2

    # start: levelling on the first second (or the window), the heading of the first
    # chord of TRACK_CHORD_S or more (or of the whole track), turned back by the gyros
    n1 = max(1, min(m, round(SUBWINDOW_S / h)))
    roll, pitch = level(V[n1] / tau[n1])
    k1 = min(int(np.searchsorted(t_fix, t_fix[0] + TRACK_CHORD_S - eps)), t_fix.size - 1)
    chord = y[k1] - y[0]
    t_mid = 0.5 * (t_fix[0] + t_fix[k1])
    x_mid = euler_to_dcm(roll, pitch, 0.0) @ quat_to_dcm(q[int(np.searchsorted(tau, t_mid))])[:, 0]
    yaw = math.atan2(chord[1], chord[0]) - math.atan2(x_mid[1], x_mid[0])
    C = euler_to_dcm(roll, pitch, yaw)
    u = np.array([_norm(chord[:2]) / float(t_fix[k1] - t_fix[0]), 0.0, 0.0])
    p0 = y[0] - C @ (u * t_fix[0] + P_k[0]) - 0.5 * g_n * t_fix[0] ** 2

    K = t_fix.size
    for _ in range(MAX_ITERATIONS):
        v0 = C @ u
        cor = -2.0 * (
            np.outer(0.5 * t_fix**2, Wx @ v0)
            + PP_k @ (Wx @ C).T
            + np.outer(t_fix**3 / 6.0, Wx @ g_n)
        )
        w = u[None, :] * t_fix[:, None] + P_k + L_k
        Cw = w @ C.T
        pred = p0 + Cw - P1_k @ (Wx @ C).T + np.outer(0.5 * t_fix**2, g_n) + cor
        r = (y - pred).reshape(-1)
        J = np.zeros((3 * K + 2, 9))
        for k in range(K):
            rows = slice(3 * k, 3 * k + 3)
            J[rows, 0:3] = np.eye(3)
            J[rows, 3:6] = -skew(Cw[k])
            J[rows, 6:9] = C * t_fix[k]
        crab = CRAB_SIGMA * max(abs(float(u[0])), CRAB_SPEED_FLOOR)
        J[3 * K, 7] = J[3 * K + 1, 8] = 1.0
        r = np.concatenate([r, [-u[1], -u[2]]])
        wt = np.concatenate([w_fix.reshape(-1), [crab**-2, crab**-2]])
        N = J.T @ (wt[:, None] * J)
        dx = np.linalg.solve(N, J.T @ (wt * r))
        p0 = p0 + dx[0:3]
        C = rotvec_to_dcm(dx[3:6]) @ C
        u = u + dx[6:9]
        if _norm(dx[3:6]) < 1e-12 and _norm(dx[6:9]) < 1e-9:
            break
    # a fit clearly worse than its sigmas say (chi-square beyond its 99 % quantile: fixes
    # noisier than stated, multipath, a sliding vehicle) scales the GNSS sigmas by the
    # reduced chi-square
    dof = r.size - 9
    chi_square = float(r @ (wt * r))
    misfit = chi_square / dof if chi_square > chi2.ppf(MISFIT_PROBABILITY, dof) else 1.0
    # the covariance with the GNSS sigmas inflated (the crab allowance is a sigma already)
    wt[: 3 * K] /= misfit * SIGMA_INFLATION**2
    cov = np.linalg.inv(J.T @ (wt[:, None] * J))
    v0 = C @ u
    Jv = np.hstack([-skew(v0), C])
    cov_v = Jv @ cov[3:9, 3:9] @ Jv.T
    # attitude, velocity and position errors from (p0, rotation, u)
    A = np.zeros((9, 9))
    A[0:3, 3:6] = np.eye(3)
    A[3:6, 3:9] = Jv
    A[6:9, 0:3] = np.eye(3)
    nav_cov = A @ cov @ A.T
    d = np.sqrt(np.diag(nav_cov))
    correlation = nav_cov / np.outer(d, d)

    T = t_last
    att = np.sqrt(np.diag(cov[3:6, 3:6]))
    tilt_imu = SIGMA_INFLATION * _accel_error(model, g) / g
    drift = SIGMA_INFLATION * _gyro_error(model, g, _norm(W)) * 0.5 * T
    attitude_sigma = np.array(
        [
            math.hypot(att[0], math.hypot(tilt_imu, drift)),
            math.hypot(att[1], math.hypot(tilt_imu, drift)),
            math.hypot(att[2], drift),
        ]
    )
    attitude_sigma[:2] = np.maximum(attitude_sigma[:2], TILT_SIGMA_FLOOR)
    attitude_sigma[2] = min(max(attitude_sigma[2], HEADING_SIGMA_FLOOR), math.pi)
    velocity_sigma = np.sqrt(np.diag(cov_v) + VELOCITY_MARGIN**2)
    position_sigma = np.maximum(np.sqrt(np.diag(cov[0:3, 0:3])), POSITION_SIGMA_FLOOR)
    speed = math.hypot(v0[0], v0[1])
    interval = float(np.mean(np.diff(t_fix)))
    description = (
        f"coarse alignment: gnss-track at t={_seconds(t_a)} s, {speed:.1f} m/s: {K} GNSS "
        f"fixes over {T:.0f} s (about {interval:.1f} s apart) fitted with the IMU's motion "
        f"between them, the body x axis assumed along the velocity ({why})"
    )
    return InitialState(
        index=j0,
        t=t_a,
        position=np.asarray(earth.displace(p_ref, p0), dtype=float),
        v_n=np.asarray(v0, dtype=float),
        q_nb=dcm_to_quat(C),
        attitude_sigma=attitude_sigma,
        velocity_sigma=velocity_sigma,
        position_sigma=position_sigma,
        method="gnss-track",
        description=description,
        correlation=correlation,
    )


# --- where a filter starts ------------------------------------------------------------------

ALIGNMENT_MARGIN_S: Final = 240.0
"""IMU data read for an alignment beyond the static window, s: room for a moving one."""


STATED_POSITION_SIGMA_M: Final = 10.0
"""1-sigma of a stated start position that states no sigma, for a static alignment, m."""


class AlignmentSource(Protocol):
    """What :func:`initial_state` reads of a data set."""

    @property
    def info(self) -> DatasetInfo: ...
    @property
    def imu_count(self) -> int: ...
    def read_imu(self, start: int = 0, stop: int | None = None) -> ImuChunk: ...
    @property
    def gnss(self) -> GnssStream | None: ...


def _earth_of(info: DatasetInfo) -> EarthModel:
    return FlatEarth(info.gravity) if info.frame == "flat" else Wgs84()


def initial_state(src: AlignmentSource, config: EskfConfig, h: float) -> InitialState:
    """Where the filter starts: a stated initial state, or a coarse alignment.

    ``config.initial`` decides (``docs/estimation.md``, Initialization). A stated
    state takes each part from the first of: the configuration
    (``attitude_deg``, ``velocity_m_per_s``, ``position``), the data set's stated
    initial state, and the defaults (velocity zero; position the first GNSS fix, moved
    to the IMU by the lever arm and back to the start with the velocity, else the
    origin of a flat frame); each sigma likewise from the configuration, the data
    set, and the defaults of :mod:`flexobs.estimators.config`. With
    ``source = "auto"`` a state is stated when an attitude is (by the configuration
    or the data set); otherwise the log is aligned (:func:`coarse_alignment`), a
    stated position helping a static alignment without GNSS.

    Parameters
    ----------
    src : AlignmentSource
        The data set.
    config : EskfConfig
    h : float
        Nominal IMU sample interval, s.

    Returns
    -------
    InitialState

    Raises
    ------
    DataError
        For a stated state that cannot be completed (no attitude for ``source =
        "file"``, a WGS-84 position with neither GNSS nor a stated one, a time off
        the IMU's sample boundaries, a position out of range), or a log that allows
        no alignment.
    """
    ini = config.initial
    info = src.info
    stated = info.initial
    t_first = float(src.read_imu(0, 1).t[0])
    given_position = (
        None
        if ini.position is None
        else user_position(ini.position, info.frame, "initial.position")
    )
    q = None
    attitude_from = ""
    if ini.attitude_deg is not None:
        roll, pitch, yaw = np.radians(ini.attitude_deg)
        q, attitude_from = dcm_to_quat(euler_to_dcm(roll, pitch, yaw)), "the configuration"
    elif stated is not None and stated.q_nb is not None:
        q, attitude_from = stated.q_nb / np.linalg.norm(stated.q_nb), "the data set"
    source = ini.source
    if source == "file" and (stated is None or q is None):
        raise DataError(
            "the data set states no initial "
            + ("state" if stated is None else "attitude")
            + ": set initial.attitude_deg, or initial.source = 'auto' or 'align'",
            field="initial.source",
        )
    if source == "align" or q is None:
        if ini.velocity_m_per_s is not None:
            raise DataError(
                "a stated velocity needs a stated attitude: set initial.attitude_deg too "
                "(or import with --initial-attitude-deg)",
                field="initial.velocity_m_per_s",
            )
        known, known_sigma = given_position, ini.position_sigma_m
        if known is None and stated is not None:
            known = stated.position
            if known_sigma is None and stated.position_sigma is not None:
                known_sigma = tuple(stated.position_sigma)
        imu = src.read_imu(
            0, min(src.imu_count, round((ini.align_static_s + ALIGNMENT_MARGIN_S) / h))
        )
        return coarse_alignment(
            imu,
            src.gnss,
            info.frame,
            _earth_of(info),
            info.sensor_model,
            static_s=ini.align_static_s,
            position=known,
            position_sigma_m=STATED_POSITION_SIGMA_M if known_sigma is None else known_sigma,
        )
    return _stated(src, config, h, t_first, q, attitude_from, given_position)


def _stated(
    src: AlignmentSource,
    config: EskfConfig,
    h: float,
    t_first: float,
    q: FloatArray,
    attitude_from: str,
    given_position: FloatArray | None,
) -> InitialState:
    """The stated initial state, completed part by part (see :func:`initial_state`)."""
    ini = config.initial
    info = src.info
    stated = info.initial
    earth = _earth_of(info)
    t = t_first - h if stated is None else float(stated.t)
    index = round((t - (t_first - h)) / h)
    if index < 0 or abs(t - (t_first - h + index * h)) > 0.5 * h:
        raise DataError(
            f"initial time {t} s is not at an IMU sample boundary", field="/initial_state/t"
        )
    if ini.velocity_m_per_s is not None:
        v_n, velocity_from = np.asarray(ini.velocity_m_per_s, dtype=float), "the configuration"
    elif stated is not None:
        v_n, velocity_from = np.asarray(stated.velocity_n, dtype=float), "the data set"
    else:
        v_n, velocity_from = np.zeros(3), "zero"

    def sigma(
        configured: tuple[float, float, float] | None,
        in_data: FloatArray | None,
        default: tuple[float, float, float],
        scale: float,
    ) -> FloatArray:
        if configured is not None:
            return np.asarray(configured, dtype=float) * scale
        if in_data is not None:
            return np.asarray(in_data, dtype=float)
        return np.asarray(default, dtype=float) * scale

    attitude_sigma = sigma(
        ini.attitude_sigma_deg,
        None if stated is None else stated.attitude_sigma,
        ATTITUDE_SIGMA_DEG,
        units.DEG,
    )
    velocity_sigma = sigma(
        ini.velocity_sigma_m_per_s,
        None if stated is None else stated.velocity_sigma,
        VELOCITY_SIGMA_M_PER_S,
        1.0,
    )
    position_sigma = sigma(
        ini.position_sigma_m,
        None if stated is None else stated.position_sigma,
        POSITION_SIGMA_M,
        1.0,
    )
    gnss = src.gnss
    if given_position is not None:
        position, position_from = given_position, "the configuration"
    elif stated is not None:
        position, position_from = np.asarray(stated.position, dtype=float), "the data set"
    elif gnss is not None and gnss.t.size:
        # the first fix, moved from the antenna to the IMU and back to t with the velocity
        C_nb = quat_to_dcm(q)
        dt = float(gnss.t[0]) - t
        position = earth.displace(gnss.position[0], -(C_nb @ gnss.lever_arm_b) - v_n * dt)
        position_from = f"the first GNSS fix (t={_seconds(float(gnss.t[0]))} s)"
        if ini.position_sigma_m is None:
            position_sigma = np.hypot(gnss.position_sigma[0], velocity_sigma * abs(dt))
    elif info.frame == "flat":
        position, position_from = np.zeros(3), "the origin"
    else:
        raise DataError(
            "a stated initial state on WGS-84 needs its position: set initial.position "
            "(lat deg, lon deg, height m) or import with --initial-position; there is no GNSS",
            field="initial.position",
        )
    return InitialState(
        index=index,
        t=t,
        position=np.asarray(position, dtype=float),
        v_n=v_n,
        q_nb=np.asarray(q, dtype=float),
        attitude_sigma=attitude_sigma,
        velocity_sigma=velocity_sigma,
        position_sigma=position_sigma,
        method="stated",
        description=(
            f"stated initial state at t={_seconds(t)} s: attitude from {attitude_from}, "
            f"velocity from {velocity_from}, position from {position_from}"
        ),
    )
