r"""Truth model of a ring-laser-gyro IMU: exact increments in, sensor outputs out.

This is the *truth* model a simulator uses to corrupt exact IMU increments into
what a real IMU would put out. It is a self-contained description of the
sensors; estimators carry their own (possibly deliberately wrong) estimation
model and must not import the internals of this one.

Three layers, kept apart:

:class:`ImuErrorSpec`
    The statistical description a scenario or a data sheet gives
    (:class:`GyroSpec`, :class:`AccelSpec`, the system-level
    :class:`~flexobs.models.flexure.FlexureCoefficients` and one
    :class:`SensorLevelFlexure` per gyro), SI throughout. Presets for
    typical grades: :meth:`ImuErrorSpec.preset`.
:class:`ImuErrorTruth`
    The actual values of one IMU, drawn once from a spec with
    ``spec.draw(rng)``: turn-on biases, scale factors, misalignments,
    g-sensitivity, plus the spec's noise densities and flexure.
:class:`ImuCorruptor`
    Applies a truth to a run, chunk by chunk, carrying the Gauss-Markov
    states, the quantization remainders and the random streams, so that any
    chunking gives bit-identical output.

Model per sample ``k`` of length ``h`` (order of operations)
------------------------------------------------------------
Gyro, angle increments in rad::

    dtheta_f = dtheta + dphi @ B                       # 1. system-level flexure
    dtheta_s = dtheta_f + dtheta_f @ (diag(sf) + M).T  # 2. scale factor, misalignment
    dtheta_b = dtheta_s + (b + b_gm[k] + G f_mean) h   # 3. biases over the sample
    dtheta_n = dtheta_b + arw sqrt(h) w[k]             # 4. angle random walk
    dtheta_meas = quantize(dtheta_n)                   # 5. RLG pulses

Accelerometer, velocity increments in m/s::

    dv_r[j] = dv[j] + e_j . (dw x r_j + W r_j - tr(W) r_j)   # 1. size effect
                    + K2[j] dff[jj] + Kc[j] dff[jp]           # 2. vibration rectification
    dv_s = dv_r + dv_r @ (diag(sf_a) + M_a).T
    dv_b = dv_s + (b_a + b_gm_a[k]) h
    dv_n = dv_b + vrw sqrt(h) w_a[k]
    dv_meas = quantize(dv_n)

* ``dphi[k, i]`` is the integral over sample ``k`` of ``f_i w_i`` (body axis
  ``i``) formed by the simulator from the continuous truth; ``B[i, j] =
  beta_ij`` (:meth:`FlexureCoefficients.matrix`). The product must come from
  the high-rate truth: the product of sample means is not the mean of the
  product, and the rectified part lives at the vibration frequency
  (``docs/physics.md``).
* The size effect: accelerometer ``j`` sits at ``r_j`` from the navigation
  reference point, so it senses the specific force of its own place,
  ``f + w_dot x r_j + w x (w x r_j)``, along its input axis ``e_j``. Over a
  sample the tangential term integrates exactly to ``dw x r_j``, ``dw`` the
  change of the body rate across the sample, and the centripetal one to
  ``W r_j - tr(W) r_j`` with ``W`` the integral of ``w w^T``
  (``w x (w x r) = w (w . r) - |w|^2 r``). ``K2[j]`` multiplies the integral
  ``dff[jj]`` of ``f_j^2`` over the sample and ``Kc[j]`` that of ``f_j f_p``
  with ``p`` its pendulum axis (:data:`PENDULUM_AXES`): the rectification of a pendulous
  accelerometer's second-order nonlinearity (``docs/estimation.md``). Both
  integrals come from the high-rate truth, like ``dphi``: the square of the
  sample mean loses the band above the sample rate.
* ``M[j, i]`` (zero diagonal) is how much of body axis ``i`` sensor ``j``
  senses; ``G[j, i]`` is the bias of gyro ``j`` per m/s^2 along ``i``.
* The bias terms are rates; each is integrated over its sample, which is why
  they enter multiplied by ``h``. ``f_mean = dv / h`` is the mean exact
  specific force of the sample. The Gauss-Markov bias is the exact discrete
  first-order process at the sample instants, held over each sample:
  ``x[k+1] = exp(-h/tau) x[k] + sigma sqrt(1 - exp(-2h/tau)) w[k]`` with a
  stationary start ``x[0] ~ N(0, sigma^2)``.
* ``G`` is the drawn g-sensitivity plus the equivalent of sensor-level
  flexure (:func:`sensor_level_g_matrix`).
* Quantization rounds the running sum of the pre-quantization increments to
  whole pulses and outputs the change in pulse count, so the sum of the
  outputs never differs from the sum of what went in by more than half a
  pulse, however long the run and however it is chunked.

Every error term is off when its value is zero; a spec or truth made with no
arguments is a perfect IMU whose output equals its input exactly.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any, ClassVar, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flexobs.models import units
from flexobs.models.closed_forms import sensor_level_drift
from flexobs.models.flexure import BETA_NAMES, FlexureCoefficients

FloatArray = NDArray[np.float64]

AXES: Final = "xyz"

DITHER_FRAME_AXES: Final = ((1, 2, 0), (2, 0, 1), (0, 1, 2))
"""Body axes of each gyro's own ``(x', y', z')`` frame, ``z'`` its sensing and dither axis.

Gyro ``j``'s frame is the cyclic permutation of the body axes that puts ``z'``
on body axis ``j`` (``x`` gyro: ``x' = y, y' = z``; ``y`` gyro: ``x' = z,
y' = x``; ``z`` gyro: the body axes), so each stays right-handed and the
``z`` gyro is the paper's case, eqs. (10)-(20).
"""

NAVIGATION_LEVER_ARMS: Final = (
    (0.020, 0.005, -0.004),
    (-0.004, 0.020, 0.005),
    (0.005, -0.004, 0.020),
)
"""Lever arms of the navigation grade's accelerometers, m: row ``j`` is ``r_j``.

The layout of an instrument block about 10 cm across with its three
accelerometers on the faces of a central cube: each proof mass 2 cm from the
navigation reference point along its own input axis, a few millimetres off it
across. Typical of the geometry, not of any one product.
"""

PENDULUM_AXES: Final = (2, 0, 1)
"""Pendulum axis of each accelerometer x, y, z: the body axis along which its proof
mass hangs from its hinge (z, x, y), across its input axis. The cross-axis coupling
``K_ip`` multiplies ``f_i f_p`` with ``p`` this axis."""

PENDULUM_PRODUCTS: Final = (4, 3, 5)
"""Where ``f_i f_p`` of accelerometer ``i`` sits among the six products xx, yy, zz, xy,
xz, yz of :data:`MOMENTS`' ``dff`` (x with z: xz; y with x: xy; z with y: yz)."""

NOISE_STREAMS: Final = ("gyro_arw", "accel_vrw", "gyro_gm", "accel_gm", "gm_initial")
"""The independent random streams of :class:`ImuCorruptor`, in spawn order."""


def _check_finite(owner: str, name: str, value: float) -> None:
    if not math.isfinite(value):
        raise ValueError(f"{owner}.{name} must be finite, got {value!r}")


def _check_nonnegative(owner: str, name: str, value: float) -> None:
    _check_finite(owner, name, value)
    if value < 0.0:
        raise ValueError(f"{owner}.{name} must be >= 0, got {value!r}")


def _check_correlation_time(owner: str, sigma_name: str, sigma: float, tau: float) -> None:
    _check_finite(owner, "bias_correlation_time", tau)
    if sigma > 0.0 and tau <= 0.0:
        raise ValueError(
            f"{owner}.bias_correlation_time must be > 0 when {owner}.{sigma_name} > 0, got {tau!r}"
        )
    if tau < 0.0:
        raise ValueError(f"{owner}.bias_correlation_time must be >= 0, got {tau!r}")


# --- statistical description ------------------------------------------------------------------


LEVER_ARM_FIELDS: Final = tuple(f"lever_arm_{j}{i}" for j in AXES for i in AXES)
"""The :class:`AccelSpec` fields of the accelerometers' lever arms, ``r_j`` component ``i``."""


def _validate_triad_spec(spec: GyroSpec | AccelSpec) -> None:
    """Coerce a sensor spec's fields to float and check them, naming the bad one."""
    name = type(spec).__name__
    for f in fields(spec):
        object.__setattr__(spec, f.name, float(getattr(spec, f.name)))
        if f.name in LEVER_ARM_FIELDS:
            _check_finite(name, f.name, getattr(spec, f.name))
        elif f.name != "bias_correlation_time":
            _check_nonnegative(name, f.name, getattr(spec, f.name))
    _check_correlation_time(
        name, "bias_instability", spec.bias_instability, spec.bias_correlation_time
    )


_DATASHEET: Final[dict[str, dict[str, tuple[str, float]]]] = {
    "gyro": {
        "bias_deg_per_hr": ("bias_sigma", units.DEG_PER_HR),
        "bias_instability_deg_per_hr": ("bias_instability", units.DEG_PER_HR),
        "bias_correlation_time_s": ("bias_correlation_time", 1.0),
        "arw_deg_per_sqrt_hr": ("arw", units.DEG_PER_SQRT_HR),
        "scale_factor_ppm": ("scale_factor_sigma", units.PPM),
        "misalignment_arcsec": ("misalignment_sigma", units.ARCSEC),
        "g_sensitivity_deg_per_hr_per_g": ("g_sensitivity_sigma", units.DEG_PER_HR / units.G0),
        "quantization_arcsec": ("quantization", units.ARCSEC),
    },
    "accel": {
        "bias_micro_g": ("bias_sigma", units.MICRO_G),
        "bias_instability_micro_g": ("bias_instability", units.MICRO_G),
        "bias_correlation_time_s": ("bias_correlation_time", 1.0),
        "vrw_micro_g_per_sqrt_hz": ("vrw", units.MICRO_G_PER_SQRT_HZ),
        "scale_factor_ppm": ("scale_factor_sigma", units.PPM),
        "misalignment_arcsec": ("misalignment_sigma", units.ARCSEC),
        "quantization_m_per_s": ("quantization", 1.0),
        "g2_sensitivity_micro_g_per_g2": ("g2_sensitivity_sigma", units.MICRO_G / units.G0**2),
        "cross_coupling_micro_g_per_g2": ("cross_coupling_sigma", units.MICRO_G / units.G0**2),
    },
}
"""Data-sheet figures by keyword: the spec field each sets and its SI value per unit."""


def _si(sensor: str, **values: float | None) -> dict[str, float]:
    """Spec fields (SI) from data-sheet figures of ``sensor``; None leaves a field out."""
    table = _DATASHEET[sensor]
    out: dict[str, float] = {}
    for name, value in values.items():
        if name not in table:
            raise ValueError(f"unknown data-sheet figure {sensor}_{name!r}")
        if value is not None:
            field_name, scale = table[name]
            out[field_name] = float(value) * scale
    return out


@dataclass(frozen=True)
class GyroSpec:
    """Statistical description of a gyro triad, SI; the same for all three axes.

    Zero switches a term off. Build it from data-sheet units with
    :meth:`from_datasheet`.

    Parameters
    ----------
    bias_sigma : float
        Turn-on bias repeatability, rad/s: each axis's constant bias is drawn
        from ``N(0, bias_sigma^2)``.
    bias_instability : float
        Stationary standard deviation of the first-order Gauss-Markov bias,
        rad/s. (This is the Gauss-Markov sigma itself, not an Allan-plot
        minimum: the Allan deviation of such a process peaks at about 0.62
        sigma, near 1.9 correlation times.)
    bias_correlation_time : float
        Correlation time of that process, s; must be > 0 when
        ``bias_instability > 0``.
    arw : float
        Angle random walk, rad/sqrt(s) (root-PSD of the white rate noise).
    scale_factor_sigma : float
        Scale-factor error, dimensionless, drawn per axis.
    misalignment_sigma : float
        Misalignment, rad, drawn per off-diagonal entry.
    g_sensitivity_sigma : float
        g-sensitive bias, (rad/s)/(m/s^2), drawn per entry of ``G``.
    quantization : float
        Angle per output pulse, rad (an RLG's pulse weight).
    """

    bias_sigma: float = 0.0
    bias_instability: float = 0.0
    bias_correlation_time: float = 0.0
    arw: float = 0.0
    scale_factor_sigma: float = 0.0
    misalignment_sigma: float = 0.0
    g_sensitivity_sigma: float = 0.0
    quantization: float = 0.0

    def __post_init__(self) -> None:
        _validate_triad_spec(self)

    @classmethod
    def from_datasheet(
        cls,
        *,
        bias_deg_per_hr: float = 0.0,
        bias_instability_deg_per_hr: float = 0.0,
        bias_correlation_time_s: float = 0.0,
        arw_deg_per_sqrt_hr: float = 0.0,
        scale_factor_ppm: float = 0.0,
        misalignment_arcsec: float = 0.0,
        g_sensitivity_deg_per_hr_per_g: float = 0.0,
        quantization_arcsec: float = 0.0,
    ) -> GyroSpec:
        """Build from data-sheet units (1-sigma values)."""
        return cls(
            **_si(
                "gyro",
                bias_deg_per_hr=bias_deg_per_hr,
                bias_instability_deg_per_hr=bias_instability_deg_per_hr,
                bias_correlation_time_s=bias_correlation_time_s,
                arw_deg_per_sqrt_hr=arw_deg_per_sqrt_hr,
                scale_factor_ppm=scale_factor_ppm,
                misalignment_arcsec=misalignment_arcsec,
                g_sensitivity_deg_per_hr_per_g=g_sensitivity_deg_per_hr_per_g,
                quantization_arcsec=quantization_arcsec,
            )
        )


@dataclass(frozen=True)
class AccelSpec:
    """Statistical description of an accelerometer triad, SI; the same for all axes.

    Parameters
    ----------
    bias_sigma : float
        Turn-on bias repeatability, m/s^2.
    bias_instability : float
        Gauss-Markov bias sigma, m/s^2.
    bias_correlation_time : float
        Its correlation time, s (> 0 when ``bias_instability > 0``).
    vrw : float
        Velocity random walk, m/s/sqrt(s), i.e. (m/s^2)/sqrt(Hz).
    scale_factor_sigma : float
        Scale-factor error, dimensionless.
    misalignment_sigma : float
        Misalignment, rad.
    quantization : float
        Velocity per output pulse, m/s.
    g2_sensitivity_sigma : float
        Vibration rectification: the second-order coefficient ``K2`` of each
        accelerometer (its output gains ``K2 f^2`` along its input axis),
        (m/s^2)/(m/s^2)^2, drawn per axis.
    cross_coupling_sigma : float
        Cross-axis coupling ``K_ip`` of each accelerometer with its pendulum
        axis ``p`` (:data:`PENDULUM_AXES`): its output gains ``K_ip f_i f_p``,
        (m/s^2)/(m/s^2)^2, drawn per axis.
    lever_arm_xx ... lever_arm_zz : float
        Lever arms of the accelerometers (the size effect), m: ``lever_arm_ji``
        is component ``i`` of ``r_j``, where accelerometer ``j``'s proof mass
        sits relative to the navigation reference point (the point whose
        motion the IMU reports). A design value, the same for every unit of a
        grade, not drawn; :meth:`lever_arms` gives the matrix.
    """

    bias_sigma: float = 0.0
    bias_instability: float = 0.0
    bias_correlation_time: float = 0.0
    vrw: float = 0.0
    scale_factor_sigma: float = 0.0
    misalignment_sigma: float = 0.0
    quantization: float = 0.0
    g2_sensitivity_sigma: float = 0.0
    cross_coupling_sigma: float = 0.0
    lever_arm_xx: float = 0.0
    lever_arm_xy: float = 0.0
    lever_arm_xz: float = 0.0
    lever_arm_yx: float = 0.0
    lever_arm_yy: float = 0.0
    lever_arm_yz: float = 0.0
    lever_arm_zx: float = 0.0
    lever_arm_zy: float = 0.0
    lever_arm_zz: float = 0.0

    def __post_init__(self) -> None:
        _validate_triad_spec(self)

    @classmethod
    def from_datasheet(
        cls,
        *,
        bias_micro_g: float = 0.0,
        bias_instability_micro_g: float = 0.0,
        bias_correlation_time_s: float = 0.0,
        vrw_micro_g_per_sqrt_hz: float = 0.0,
        scale_factor_ppm: float = 0.0,
        misalignment_arcsec: float = 0.0,
        quantization_m_per_s: float = 0.0,
        g2_sensitivity_micro_g_per_g2: float = 0.0,
        cross_coupling_micro_g_per_g2: float = 0.0,
        lever_arms_m: ArrayLike | None = None,
    ) -> AccelSpec:
        """Build from data-sheet units (1-sigma values); ``lever_arms_m`` (3, 3), rows ``r_j``."""
        arms = np.zeros((3, 3)) if lever_arms_m is None else np.asarray(lever_arms_m, float)
        if arms.shape != (3, 3):
            raise ValueError(f"AccelSpec.lever_arms_m must have shape (3, 3), got {arms.shape}")
        return cls(
            **dict(zip(LEVER_ARM_FIELDS, map(float, arms.ravel()), strict=True)),
            **_si(
                "accel",
                bias_micro_g=bias_micro_g,
                bias_instability_micro_g=bias_instability_micro_g,
                bias_correlation_time_s=bias_correlation_time_s,
                vrw_micro_g_per_sqrt_hz=vrw_micro_g_per_sqrt_hz,
                scale_factor_ppm=scale_factor_ppm,
                misalignment_arcsec=misalignment_arcsec,
                quantization_m_per_s=quantization_m_per_s,
                g2_sensitivity_micro_g_per_g2=g2_sensitivity_micro_g_per_g2,
                cross_coupling_micro_g_per_g2=cross_coupling_micro_g_per_g2,
            ),
        )

    def lever_arms(self) -> FloatArray:
        """Lever arms ``R[j] = r_j`` of accelerometer ``j``, m, shape (3, 3)."""
        return np.array([getattr(self, n) for n in LEVER_ARM_FIELDS]).reshape(3, 3)


@dataclass(frozen=True)
class SensorLevelFlexure:
    r"""Sensor-level flexure of one dithered gyro, through its eq. (20) equivalent.

    The dither axis bends under the acceleration across it,
    ``gamma = beta_f * a`` (eq. 10), and with coning of the block at the
    dither frequency the gyro's output rectifies into
    ``(alpha nu eps / 2)(gamma_x cos tau0 - gamma_y sin tau0)`` (eq. 20, sign
    per ``docs/conventions.md``): a bias linear in the acceleration, i.e. a
    g-sensitive bias. Simulating the dither itself needs sample rates well
    above the dither frequency (tens of kHz for 300-500 Hz dither), so data
    sets at kHz rates use this equivalent (:meth:`g_coefficients`).

    ``x'`` and ``y'`` are the gyro's own axes (:data:`DITHER_FRAME_AXES`).
    ``coning_amplitude`` and ``tau0`` describe the block's coning at the
    dither frequency, held constant here. Zero ``beta_f`` (or amplitude) is off.

    Parameters
    ----------
    amplitude : float
        Dither amplitude ``alpha``, rad.
    frequency_hz : float
        Dither frequency, Hz.
    coning_amplitude : float
        Coning amplitude ``eps`` at the dither frequency, rad.
    tau0 : float
        Phase of the coning against the dither, rad.
    beta_f : float
        Dither-axis flexure constant, rad/(m/s^2).
    """

    amplitude: float = 0.0
    frequency_hz: float = 0.0
    coning_amplitude: float = 0.0
    tau0: float = 0.0
    beta_f: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, float(getattr(self, f.name)))
        for name in ("amplitude", "frequency_hz", "coning_amplitude"):
            _check_nonnegative("SensorLevelFlexure", name, getattr(self, name))
        _check_finite("SensorLevelFlexure", "tau0", self.tau0)
        _check_finite("SensorLevelFlexure", "beta_f", self.beta_f)

    def g_coefficients(self) -> FloatArray:
        """Drift per unit acceleration along the gyro's ``x'`` and ``y'``, (rad/s)/(m/s^2).

        Eq. (20) is linear in ``gamma``, so the two coefficients are
        :func:`~flexobs.models.closed_forms.sensor_level_drift` at a unit bend
        per m/s^2 along each axis.

        Returns
        -------
        ndarray, shape (2,)
        """
        args = (self.amplitude, self.frequency_hz, self.coning_amplitude)
        return np.array(
            [
                sensor_level_drift(*args, self.beta_f, 0.0, self.tau0),
                sensor_level_drift(*args, 0.0, self.beta_f, self.tau0),
            ]
        )


def _no_sensor_level() -> tuple[SensorLevelFlexure, SensorLevelFlexure, SensorLevelFlexure]:
    return (SensorLevelFlexure(), SensorLevelFlexure(), SensorLevelFlexure())


def sensor_level_g_matrix(parts: tuple[SensorLevelFlexure, ...]) -> FloatArray:
    """Equivalent g-sensitivity of sensor-level flexure, (rad/s)/(m/s^2).

    Parameters
    ----------
    parts : tuple of 3 SensorLevelFlexure
        One per gyro x, y, z.

    Returns
    -------
    ndarray, shape (3, 3)
        ``G[j, i]``: drift of gyro ``j`` per m/s^2 of specific force along
        body axis ``i``; non-zero only across each gyro's dither axis.
    """
    G = np.zeros((3, 3))
    for j, part in enumerate(parts):
        ax, ay, _ = DITHER_FRAME_AXES[j]
        G[j, ax], G[j, ay] = part.g_coefficients()
    return G


def _check_flexure(beta: FlexureCoefficients, owner: str) -> None:
    for name in BETA_NAMES:
        _check_finite(owner, f"flexure.{name}", getattr(beta, name))


@dataclass(frozen=True)
class ImuErrorSpec:
    """Statistical description of an RLG IMU's errors, SI.

    ``ImuErrorSpec()`` is a perfect IMU; :meth:`preset` gives typical grades.
    The flexure parts are given, not drawn: the true ``beta`` of a simulation
    is stated by its scenario.

    Parameters
    ----------
    gyro : GyroSpec
    accel : AccelSpec
    flexure : FlexureCoefficients
        System-level flexure, rad/(m/s^2).
    sensor_level : tuple of 3 SensorLevelFlexure
        Sensor-level flexure of the x, y and z gyro.
    """

    gyro: GyroSpec = field(default_factory=GyroSpec)
    accel: AccelSpec = field(default_factory=AccelSpec)
    flexure: FlexureCoefficients = field(default_factory=FlexureCoefficients)
    sensor_level: tuple[SensorLevelFlexure, SensorLevelFlexure, SensorLevelFlexure] = field(
        default_factory=_no_sensor_level
    )

    GRADES: ClassVar[tuple[str, ...]] = ("navigation", "tactical", "industrial", "consumer")
    """The general grades, best first: every error grows from one to the next."""
    PRESETS: ClassVar[tuple[str, ...]] = (*GRADES, "automotive-fog", "automotive-mems")
    """Every preset: the general grades and the vehicle units (:meth:`automotive_fog`,
    :meth:`automotive_mems`)."""

    def __post_init__(self) -> None:
        _check_flexure(self.flexure, "ImuErrorSpec")
        if len(self.sensor_level) != 3:
            raise ValueError(
                f"ImuErrorSpec.sensor_level must hold 3 SensorLevelFlexure, "
                f"got {len(self.sensor_level)}"
            )

    # --- presets: rounded figures typical of each grade's data sheets, not any one product ---

    @classmethod
    def preset(cls, name: str = "navigation", **overrides: Any) -> ImuErrorSpec:
        """A typical grade by name (one of :attr:`PRESETS`); fields can be overridden.

        >>> ImuErrorSpec.preset("tactical", flexure=FlexureCoefficients()).gyro.arw > 0
        True
        """
        makers: dict[str, Callable[..., ImuErrorSpec]] = {
            "navigation": cls.navigation,
            "tactical": cls.tactical,
            "industrial": cls.industrial,
            "consumer": cls.consumer,
            "automotive-fog": cls.automotive_fog,
            "automotive-mems": cls.automotive_mems,
        }
        if name not in makers:
            raise ValueError(f"unknown IMU preset {name!r}; expected one of {', '.join(makers)}")
        return makers[name](**overrides)

    @classmethod
    def navigation(
        cls,
        *,
        flexure: FlexureCoefficients | None = None,
        sensor_level: tuple[SensorLevelFlexure, SensorLevelFlexure, SensorLevelFlexure]
        | None = None,
    ) -> ImuErrorSpec:
        """Navigation-grade dithered RLG IMU (``docs/physics.md``, "Typical magnitudes").

        Gyro: turn-on bias 0.005 deg/hr, Gauss-Markov 0.003 deg/hr over 3600 s,
        ARW 0.002 deg/sqrt(hr), scale factor 3 ppm, misalignment 3 arcsec,
        pulse 1.5 arcsec, no g-sensitivity (an RLG has no proof mass; its
        g-dependent errors are the flexure terms). Accelerometer: bias
        25 micro-g, Gauss-Markov 5 micro-g over 600 s, VRW 10 micro-g/sqrt(Hz),
        scale factor 50 ppm, misalignment 5 arcsec, no quantization; vibration
        rectification ``K2`` 20 micro-g/g^2 (navigation-grade quartz pendulous
        accelerometers state 10-30), cross-axis coupling with the pendulum axis
        10 micro-g/g^2; proof masses at the lever arms
        :data:`NAVIGATION_LEVER_ARMS` (2 cm along each input axis and a few
        millimetres across it: the size effect).
        Flexure: all six ``beta_ij`` 0.3 arcsec/g (the paper's value, inside the
        typical 0.1-2 arcsec/g) unless given; sensor level off unless given.
        """
        return cls(
            gyro=GyroSpec.from_datasheet(
                bias_deg_per_hr=0.005,
                bias_instability_deg_per_hr=0.003,
                bias_correlation_time_s=3600.0,
                arw_deg_per_sqrt_hr=0.002,
                scale_factor_ppm=3.0,
                misalignment_arcsec=3.0,
                quantization_arcsec=1.5,
            ),
            accel=AccelSpec.from_datasheet(
                bias_micro_g=25.0,
                bias_instability_micro_g=5.0,
                bias_correlation_time_s=600.0,
                vrw_micro_g_per_sqrt_hz=10.0,
                scale_factor_ppm=50.0,
                misalignment_arcsec=5.0,
                g2_sensitivity_micro_g_per_g2=20.0,
                cross_coupling_micro_g_per_g2=10.0,
                lever_arms_m=NAVIGATION_LEVER_ARMS,
            ),
            flexure=FlexureCoefficients.uniform_arcsec_per_g(0.3) if flexure is None else flexure,
            sensor_level=_no_sensor_level() if sensor_level is None else sensor_level,
        )

    @classmethod
    def tactical(
        cls,
        *,
        flexure: FlexureCoefficients | None = None,
        sensor_level: tuple[SensorLevelFlexure, SensorLevelFlexure, SensorLevelFlexure]
        | None = None,
    ) -> ImuErrorSpec:
        """Tactical grade (small RLG/FOG): ~1 deg/hr gyro bias, ~1 mg accelerometer bias.

        Gyro: bias 1 deg/hr, Gauss-Markov 0.3 deg/hr over 300 s, ARW
        0.1 deg/sqrt(hr), scale factor 100 ppm, misalignment 100 arcsec,
        g-sensitivity 1 deg/hr/g. Accelerometer: bias 1000 micro-g,
        Gauss-Markov 100 micro-g over 300 s, VRW 50 micro-g/sqrt(Hz), scale
        factor 300 ppm, misalignment 100 arcsec. No quantization (digital
        outputs finer than the noise); flexure off unless given.
        """
        return cls(
            gyro=GyroSpec.from_datasheet(
                bias_deg_per_hr=1.0,
                bias_instability_deg_per_hr=0.3,
                bias_correlation_time_s=300.0,
                arw_deg_per_sqrt_hr=0.1,
                scale_factor_ppm=100.0,
                misalignment_arcsec=100.0,
                g_sensitivity_deg_per_hr_per_g=1.0,
            ),
            accel=AccelSpec.from_datasheet(
                bias_micro_g=1000.0,
                bias_instability_micro_g=100.0,
                bias_correlation_time_s=300.0,
                vrw_micro_g_per_sqrt_hz=50.0,
                scale_factor_ppm=300.0,
                misalignment_arcsec=100.0,
            ),
            flexure=FlexureCoefficients() if flexure is None else flexure,
            sensor_level=_no_sensor_level() if sensor_level is None else sensor_level,
        )

    @classmethod
    def industrial(
        cls,
        *,
        flexure: FlexureCoefficients | None = None,
        sensor_level: tuple[SensorLevelFlexure, SensorLevelFlexure, SensorLevelFlexure]
        | None = None,
    ) -> ImuErrorSpec:
        """Industrial grade (good MEMS): ~10 deg/hr gyro bias, a few mg accelerometer bias.

        Gyro: bias 10 deg/hr, Gauss-Markov 3 deg/hr over 100 s, ARW
        0.3 deg/sqrt(hr), scale factor 500 ppm, misalignment 300 arcsec,
        g-sensitivity 10 deg/hr/g. Accelerometer: bias 3000 micro-g,
        Gauss-Markov 300 micro-g over 100 s, VRW 100 micro-g/sqrt(Hz), scale
        factor 1000 ppm, misalignment 300 arcsec. No quantization; flexure off
        unless given.
        """
        return cls(
            gyro=GyroSpec.from_datasheet(
                bias_deg_per_hr=10.0,
                bias_instability_deg_per_hr=3.0,
                bias_correlation_time_s=100.0,
                arw_deg_per_sqrt_hr=0.3,
                scale_factor_ppm=500.0,
                misalignment_arcsec=300.0,
                g_sensitivity_deg_per_hr_per_g=10.0,
            ),
            accel=AccelSpec.from_datasheet(
                bias_micro_g=3000.0,
                bias_instability_micro_g=300.0,
                bias_correlation_time_s=100.0,
                vrw_micro_g_per_sqrt_hz=100.0,
                scale_factor_ppm=1000.0,
                misalignment_arcsec=300.0,
            ),
            flexure=FlexureCoefficients() if flexure is None else flexure,
            sensor_level=_no_sensor_level() if sensor_level is None else sensor_level,
        )

    @classmethod
    def consumer(
        cls,
        *,
        flexure: FlexureCoefficients | None = None,
        sensor_level: tuple[SensorLevelFlexure, SensorLevelFlexure, SensorLevelFlexure]
        | None = None,
    ) -> ImuErrorSpec:
        """Consumer MEMS: hundreds of deg/hr gyro bias, several mg accelerometer bias.

        Gyro: bias 300 deg/hr, Gauss-Markov 30 deg/hr over 100 s, ARW
        1 deg/sqrt(hr), scale factor 10000 ppm (1 %), misalignment 3600 arcsec
        (1 deg), g-sensitivity 100 deg/hr/g. Accelerometer: bias 5000 micro-g,
        Gauss-Markov 500 micro-g over 100 s, VRW 200 micro-g/sqrt(Hz), scale
        factor 5000 ppm, misalignment 3600 arcsec. No quantization; flexure
        off unless given. Errors of this size hide every flexure effect.
        """
        return cls(
            gyro=GyroSpec.from_datasheet(
                bias_deg_per_hr=300.0,
                bias_instability_deg_per_hr=30.0,
                bias_correlation_time_s=100.0,
                arw_deg_per_sqrt_hr=1.0,
                scale_factor_ppm=10000.0,
                misalignment_arcsec=3600.0,
                g_sensitivity_deg_per_hr_per_g=100.0,
            ),
            accel=AccelSpec.from_datasheet(
                bias_micro_g=5000.0,
                bias_instability_micro_g=500.0,
                bias_correlation_time_s=100.0,
                vrw_micro_g_per_sqrt_hz=200.0,
                scale_factor_ppm=5000.0,
                misalignment_arcsec=3600.0,
            ),
            flexure=FlexureCoefficients() if flexure is None else flexure,
            sensor_level=_no_sensor_level() if sensor_level is None else sensor_level,
        )

    @classmethod
    def automotive_fog(
        cls,
        *,
        flexure: FlexureCoefficients | None = None,
        sensor_level: tuple[SensorLevelFlexure, SensorLevelFlexure, SensorLevelFlexure]
        | None = None,
    ) -> ImuErrorSpec:
        """Vehicle IMU with fibre-optic gyros and MEMS accelerometers (land navigation, survey).

        The class of compact three-axis FOG units with MEMS or quartz
        accelerometers sold for land vehicles and mobile mapping (such as the
        KVH 1750 / 1775 class): data sheets give a gyro bias instability of
        0.05-0.1 deg/hr (Allan minimum), ARW 0.012-0.02 deg/sqrt(hr), bias
        offset of 1-2 deg/hr; accelerometer bias instability about 50 micro-g,
        VRW about 120 micro-g/sqrt(Hz), offset about 1 mg. Rounded, 1-sigma:

        Gyro: bias 2 deg/hr, Gauss-Markov 0.1 deg/hr over 300 s (an Allan
        minimum of about 0.06 deg/hr), ARW 0.015 deg/sqrt(hr), scale factor
        200 ppm, misalignment 200 arcsec (1 mrad), g-sensitivity
        0.1 deg/hr/g. Accelerometer: bias 1000 micro-g, Gauss-Markov
        80 micro-g over 300 s (Allan minimum about 50 micro-g), VRW
        120 micro-g/sqrt(Hz), scale factor 500 ppm, misalignment 200 arcsec.
        No quantization; flexure off unless given.
        """
        return cls(
            gyro=GyroSpec.from_datasheet(
                bias_deg_per_hr=2.0,
                bias_instability_deg_per_hr=0.1,
                bias_correlation_time_s=300.0,
                arw_deg_per_sqrt_hr=0.015,
                scale_factor_ppm=200.0,
                misalignment_arcsec=200.0,
                g_sensitivity_deg_per_hr_per_g=0.1,
            ),
            accel=AccelSpec.from_datasheet(
                bias_micro_g=1000.0,
                bias_instability_micro_g=80.0,
                bias_correlation_time_s=300.0,
                vrw_micro_g_per_sqrt_hz=120.0,
                scale_factor_ppm=500.0,
                misalignment_arcsec=200.0,
            ),
            flexure=FlexureCoefficients() if flexure is None else flexure,
            sensor_level=_no_sensor_level() if sensor_level is None else sensor_level,
        )

    @classmethod
    def automotive_mems(
        cls,
        *,
        flexure: FlexureCoefficients | None = None,
        sensor_level: tuple[SensorLevelFlexure, SensorLevelFlexure, SensorLevelFlexure]
        | None = None,
    ) -> ImuErrorSpec:
        """Automotive six-axis MEMS IMU (dead reckoning, driver assistance, telematics).

        The class of factory-calibrated automotive and industrial MEMS IMUs
        (such as the ADIS16470 or ASM330 class): data sheets give a gyro in-run
        bias stability of about 8 deg/hr, ARW about 0.3 deg/sqrt(hr), a
        linear-g sensitivity of about 0.01 deg/s/g, an offset of a few
        hundredths of a deg/s after calibration; accelerometer bias stability
        about 15 micro-g, VRW about 0.04 m/s/sqrt(hr) (65 micro-g/sqrt(Hz)),
        offset of a few mg. Rounded, 1-sigma:

        Gyro: bias 100 deg/hr (0.03 deg/s), Gauss-Markov 12 deg/hr over 100 s
        (an Allan minimum of about 8 deg/hr), ARW 0.35 deg/sqrt(hr), scale
        factor 1000 ppm, misalignment 360 arcsec (0.1 deg), g-sensitivity
        30 deg/hr/g. Accelerometer: bias 2000 micro-g, Gauss-Markov
        25 micro-g over 100 s, VRW 65 micro-g/sqrt(Hz), scale factor 1000 ppm,
        misalignment 360 arcsec. No quantization; flexure off unless given.
        Its gyro bias is several times the Earth's rate: it cannot gyrocompass.
        """
        return cls(
            gyro=GyroSpec.from_datasheet(
                bias_deg_per_hr=100.0,
                bias_instability_deg_per_hr=12.0,
                bias_correlation_time_s=100.0,
                arw_deg_per_sqrt_hr=0.35,
                scale_factor_ppm=1000.0,
                misalignment_arcsec=360.0,
                g_sensitivity_deg_per_hr_per_g=30.0,
            ),
            accel=AccelSpec.from_datasheet(
                bias_micro_g=2000.0,
                bias_instability_micro_g=25.0,
                bias_correlation_time_s=100.0,
                vrw_micro_g_per_sqrt_hz=65.0,
                scale_factor_ppm=1000.0,
                misalignment_arcsec=360.0,
            ),
            flexure=FlexureCoefficients() if flexure is None else flexure,
            sensor_level=_no_sensor_level() if sensor_level is None else sensor_level,
        )

    def with_datasheet_overrides(self, **values: float | None) -> ImuErrorSpec:
        """This spec with figures replaced, given in data-sheet units, where not None.

        Keys are ``gyro_<name>`` and ``accel_<name>`` with the keyword names of
        :meth:`GyroSpec.from_datasheet` and :meth:`AccelSpec.from_datasheet`
        (``gyro_bias_deg_per_hr``, ``accel_misalignment_arcsec``, ...).
        """
        given: dict[str, dict[str, float | None]] = {"gyro": {}, "accel": {}}
        for key, value in values.items():
            sensor, _, name = key.partition("_")
            if sensor not in given:
                raise ValueError(f"unknown data-sheet figure {key!r}")
            given[sensor][name] = value
        parts = {sensor: _si(sensor, **v) for sensor, v in given.items()}
        return replace(
            self,
            gyro=replace(self.gyro, **parts["gyro"]),
            accel=replace(self.accel, **parts["accel"]),
        )

    def draw(self, rng: np.random.Generator) -> ImuErrorTruth:
        """Draw the constant errors of one IMU.

        Every entry is drawn from a zero-mean normal with the spec's sigma, in
        a fixed order and always the same number of draws, so switching one
        term off (sigma 0) leaves the values of the others unchanged.

        Parameters
        ----------
        rng : numpy.random.Generator

        Returns
        -------
        ImuErrorTruth
        """
        g, a = self.gyro, self.accel
        off_diagonal = 1.0 - np.eye(3)
        return ImuErrorTruth(
            gyro_bias=g.bias_sigma * rng.standard_normal(3),
            gyro_scale_factor=g.scale_factor_sigma * rng.standard_normal(3),
            gyro_misalignment=g.misalignment_sigma * rng.standard_normal((3, 3)) * off_diagonal,
            gyro_g_sensitivity=g.g_sensitivity_sigma * rng.standard_normal((3, 3)),
            gyro_bias_instability=g.bias_instability,
            gyro_bias_correlation_time=g.bias_correlation_time,
            gyro_arw=g.arw,
            gyro_quantization=g.quantization,
            accel_bias=a.bias_sigma * rng.standard_normal(3),
            accel_scale_factor=a.scale_factor_sigma * rng.standard_normal(3),
            accel_misalignment=a.misalignment_sigma * rng.standard_normal((3, 3)) * off_diagonal,
            accel_bias_instability=a.bias_instability,
            accel_bias_correlation_time=a.bias_correlation_time,
            accel_vrw=a.vrw,
            accel_quantization=a.quantization,
            # drawn last, so that the draws before keep their values
            accel_g2_sensitivity=a.g2_sensitivity_sigma * rng.standard_normal(3),
            accel_cross_coupling=a.cross_coupling_sigma * rng.standard_normal(3),
            accel_lever_arms=a.lever_arms(),
            flexure=self.flexure,
            sensor_level=self.sensor_level,
        )


# --- the values of one IMU ----------------------------------------------------------------------

_VECTORS: Final = (
    "gyro_bias",
    "gyro_scale_factor",
    "accel_bias",
    "accel_scale_factor",
    "accel_g2_sensitivity",
    "accel_cross_coupling",
)
_MATRICES: Final = (
    "gyro_misalignment",
    "gyro_g_sensitivity",
    "accel_misalignment",
    "accel_lever_arms",
)
_ADDED_LATER: Final = ("accel_g2_sensitivity", "accel_cross_coupling", "accel_lever_arms")
"""Keys that data files written before the accelerometers' vibration terms lack (zero)."""
_SCALARS: Final = (
    "gyro_bias_instability",
    "gyro_bias_correlation_time",
    "gyro_arw",
    "gyro_quantization",
    "accel_bias_instability",
    "accel_bias_correlation_time",
    "accel_vrw",
    "accel_quantization",
)
_SENSOR_LEVEL_FIELDS: Final = tuple(f.name for f in fields(SensorLevelFlexure))


def _zeros3() -> FloatArray:
    return np.zeros(3)


def _zeros33() -> FloatArray:
    return np.zeros((3, 3))


@dataclass(frozen=True, eq=False)
class ImuErrorTruth:
    """The actual errors of one IMU, SI. Arrays are read-only copies.

    Made by :meth:`ImuErrorSpec.draw`, or directly (every field defaults to
    zero: a perfect IMU). Compare two truths through :meth:`as_dict`.

    Parameters
    ----------
    gyro_bias : array_like, shape (3,)
        Constant gyro bias, rad/s.
    gyro_scale_factor : array_like, shape (3,)
        Gyro scale-factor error, dimensionless.
    gyro_misalignment : array_like, shape (3, 3)
        ``M[j, i]``: part of body axis ``i`` sensed by gyro ``j``, rad; zero diagonal.
    gyro_g_sensitivity : array_like, shape (3, 3)
        ``G[j, i]``: bias of gyro ``j`` per m/s^2 along ``i``, (rad/s)/(m/s^2).
    gyro_bias_instability, gyro_bias_correlation_time : float
        Gauss-Markov sigma (rad/s) and correlation time (s).
    gyro_arw : float
        Angle random walk, rad/sqrt(s).
    gyro_quantization : float
        rad per pulse.
    accel_bias : array_like, shape (3,)
        m/s^2.
    accel_scale_factor : array_like, shape (3,)
    accel_misalignment : array_like, shape (3, 3)
        rad, zero diagonal.
    accel_bias_instability, accel_bias_correlation_time : float
        m/s^2 and s.
    accel_vrw : float
        m/s/sqrt(s).
    accel_quantization : float
        m/s per pulse.
    accel_g2_sensitivity : array_like, shape (3,)
        Vibration rectification ``K2`` per accelerometer, (m/s^2)/(m/s^2)^2.
    accel_cross_coupling : array_like, shape (3,)
        Cross-axis coupling ``K_ip`` per accelerometer (with its pendulum axis,
        :data:`PENDULUM_AXES`), (m/s^2)/(m/s^2)^2.
    accel_lever_arms : array_like, shape (3, 3)
        Row ``j``: lever arm ``r_j`` of accelerometer ``j``, m.
    flexure : FlexureCoefficients
    sensor_level : tuple of 3 SensorLevelFlexure
    """

    gyro_bias: FloatArray = field(default_factory=_zeros3)
    gyro_scale_factor: FloatArray = field(default_factory=_zeros3)
    gyro_misalignment: FloatArray = field(default_factory=_zeros33)
    gyro_g_sensitivity: FloatArray = field(default_factory=_zeros33)
    gyro_bias_instability: float = 0.0
    gyro_bias_correlation_time: float = 0.0
    gyro_arw: float = 0.0
    gyro_quantization: float = 0.0
    accel_bias: FloatArray = field(default_factory=_zeros3)
    accel_scale_factor: FloatArray = field(default_factory=_zeros3)
    accel_misalignment: FloatArray = field(default_factory=_zeros33)
    accel_bias_instability: float = 0.0
    accel_bias_correlation_time: float = 0.0
    accel_vrw: float = 0.0
    accel_quantization: float = 0.0
    accel_g2_sensitivity: FloatArray = field(default_factory=_zeros3)
    accel_cross_coupling: FloatArray = field(default_factory=_zeros3)
    accel_lever_arms: FloatArray = field(default_factory=_zeros33)
    flexure: FlexureCoefficients = field(default_factory=FlexureCoefficients)
    sensor_level: tuple[SensorLevelFlexure, SensorLevelFlexure, SensorLevelFlexure] = field(
        default_factory=_no_sensor_level
    )

    def __post_init__(self) -> None:
        owner = "ImuErrorTruth"
        for name, shape in [(n, (3,)) for n in _VECTORS] + [(n, (3, 3)) for n in _MATRICES]:
            value = np.array(getattr(self, name), dtype=float)
            if value.shape != shape:
                raise ValueError(f"{owner}.{name} must have shape {shape}, got {value.shape}")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"{owner}.{name} must be finite")
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        for name in ("gyro_misalignment", "accel_misalignment"):
            if np.any(np.diag(getattr(self, name)) != 0.0):
                raise ValueError(f"{owner}.{name} must have a zero diagonal")
        for name in _SCALARS:
            object.__setattr__(self, name, float(getattr(self, name)))
            if not name.endswith("correlation_time"):
                _check_nonnegative(owner, name, getattr(self, name))
        for sensor in ("gyro", "accel"):
            sigma, tau = f"{sensor}_bias_instability", f"{sensor}_bias_correlation_time"
            _check_finite(owner, tau, getattr(self, tau))
            if getattr(self, tau) < 0.0 or (getattr(self, sigma) > 0 and getattr(self, tau) <= 0):
                raise ValueError(
                    f"{owner}.{tau} must be > 0 when {owner}.{sigma} > 0 (and never < 0), "
                    f"got {getattr(self, tau)!r}"
                )
        _check_flexure(self.flexure, owner)
        if len(self.sensor_level) != 3:
            raise ValueError(f"{owner}.sensor_level must hold 3 SensorLevelFlexure")
        object.__setattr__(self, "sensor_level", tuple(self.sensor_level))

    def gyro_g_matrix(self) -> FloatArray:
        """Total g-sensitivity: drawn ``G`` plus the sensor-level equivalent, shape (3, 3)."""
        return self.gyro_g_sensitivity + sensor_level_g_matrix(self.sensor_level)

    def as_dict(self) -> dict[str, float | FloatArray]:
        """All values by name, SI, for storing in a data file.

        Keys are the field names; flexure adds ``flexure_beta_<ij>`` (rad/(m/s^2))
        and sensor-level flexure ``sensor_level_<field>`` as shape (3,) arrays
        over the x, y, z gyro (units as in :class:`SensorLevelFlexure`).
        """
        out: dict[str, float | FloatArray] = {}
        for name in (*_VECTORS, *_MATRICES):
            out[name] = np.array(getattr(self, name))
        for name in _SCALARS:
            out[name] = getattr(self, name)
        for name in BETA_NAMES:
            out[f"flexure_{name}"] = float(getattr(self.flexure, name))
        for name in _SENSOR_LEVEL_FIELDS:
            out[f"sensor_level_{name}"] = np.array([getattr(p, name) for p in self.sensor_level])
        return out

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> ImuErrorTruth:
        """Inverse of :meth:`as_dict`; accepts lists (e.g. from JSON) for arrays.

        Raises
        ------
        ValueError
            On a missing or unknown key, naming it, or on an invalid value.
        """
        expected = set(cls().as_dict())
        values = {**{k: cls().as_dict()[k] for k in _ADDED_LATER}, **values}
        missing, unknown = sorted(expected - set(values)), sorted(set(values) - expected)
        if missing:
            raise ValueError(f"ImuErrorTruth: missing key {missing[0]!r}")
        if unknown:
            raise ValueError(f"ImuErrorTruth: unknown key {unknown[0]!r}")
        sl = {n: np.asarray(values[f"sensor_level_{n}"], float) for n in _SENSOR_LEVEL_FIELDS}
        for n, v in sl.items():
            if v.shape != (3,):
                raise ValueError(f"ImuErrorTruth: sensor_level_{n} must have shape (3,)")
        parts = tuple(
            SensorLevelFlexure(**{n: float(sl[n][j]) for n in _SENSOR_LEVEL_FIELDS})
            for j in range(3)
        )
        kwargs: dict[str, Any] = {n: values[n] for n in (*_VECTORS, *_MATRICES)}
        kwargs.update({n: float(values[n]) for n in _SCALARS})
        return cls(
            **kwargs,
            flexure=FlexureCoefficients(**{n: float(values[f"flexure_{n}"]) for n in BETA_NAMES}),
            sensor_level=(parts[0], parts[1], parts[2]),
        )


# --- applying a truth to a run --------------------------------------------------------------------


class _GaussMarkov:
    """Exact discrete first-order Gauss-Markov process, three axes, state carried.

    The recursion runs in :func:`_corrupt_samples`, which updates :attr:`x`.
    """

    def __init__(
        self, sigma: float, tau: float, h: float, x0: FloatArray, rng: np.random.Generator
    ):
        self.on = sigma > 0.0
        self.rng = rng
        self.phi = math.exp(-h / tau) if self.on else 0.0
        self.q = sigma * math.sqrt(-math.expm1(-2.0 * h / tau)) if self.on else 0.0
        self.x = sigma * x0 if self.on else np.zeros(3)
        """Value at the next sample; stationary start."""


MOMENTS: Final = ("dw", "dww", "dff")
"""The per-sample integrals beyond the increments that the accelerometer terms need:
``dw`` (n, 3) the change of the body rate across each sample, rad/s; ``dww`` (n, 6)
the integral of ``w_i w_j`` in the order xx, yy, zz, xy, xz, yz, rad^2/s; ``dff``
(n, 6) the integral of ``f_i f_j`` in the same order, (m/s^2)^2 s."""


def _corrupt_samples(
    dtheta: FloatArray,
    dv: FloatArray,
    dphi: FloatArray,
    moments: FloatArray,
    accel_terms: FloatArray,
    h: float,
    mats: FloatArray,
    bias: FloatArray,
    gm_par: FloatArray,
    gm_x: FloatArray,
    noise: FloatArray,
    pulse: FloatArray,
    q_state: FloatArray,
    rng_gm: np.random.Generator,
    rng_gm_a: np.random.Generator,
    rng_arw: np.random.Generator,
    rng_vrw: np.random.Generator,
    out_dtheta: FloatArray,
    out_dv: FloatArray,
    out_bias: FloatArray,
) -> None:
    """The model of the module docstring over one chunk, sample by sample.

    ``moments`` (n, 15): ``dw`` (3), ``dww`` (6), ``dff`` (6) of :data:`MOMENTS` side by side;
    ``accel_terms`` (5, 3): the lever arms ``r_j`` (rows 0-2), ``K2`` and ``Kc``.
    ``mats`` (4, 3, 3): ``B``, gyro ``E``, ``G``, accelerometer ``E``;
    ``bias`` (2, 3): gyro and accelerometer constant bias. Per sensor (gyro,
    accelerometer): ``gm_par`` (2, 3) the Gauss-Markov ``phi, q`` and 1 when
    on, ``gm_x`` (2, 3) its value at the next sample (updated); ``noise``
    (2,) the white-noise scale per sample (zero: off); ``pulse`` (2,) the
    quantum (zero: none) and ``q_state`` (2, 2, 3) the running input sum and
    pulse count (updated). The generators are drawn from only when their term
    is on, each in sample order, three values a sample: the numbers that
    ``standard_normal((n, 3))`` gives. ``out_bias`` (n, 2, 3) receives the total
    bias of each sample, constant plus Gauss-Markov (gyro rad/s, accelerometer m/s^2).

    The arithmetic is that of the array form it replaces, operation for
    operation (``x @ E.T`` as ``(x0 E[c, 0] + x1 E[c, 1]) + x2 E[c, 2]``, the
    Gauss-Markov step as ``q w + phi x``, the quantizer's running sum in
    sample order), so every sample is computed the same way in any chunk.
    """
    n = dtheta.shape[0]
    B, E, G, Ea = mats[0], mats[1], mats[2], mats[3]
    phi, q, gm_on = gm_par[0, 0], gm_par[0, 1], gm_par[0, 2] != 0.0
    phi_a, q_a, gm_on_a = gm_par[1, 0], gm_par[1, 1], gm_par[1, 2] != 0.0
    arw, vrw = noise[0], noise[1]
    x = np.empty(3)
    y = np.empty(3)
    z = np.empty(3)
    for k in range(n):
        # gyro: flexure (eqs. 25-26 over the sample), then scale factor and misalignment
        for c in range(3):
            x[c] = dtheta[k, c] + (
                dphi[k, 0] * B[0, c] + dphi[k, 1] * B[1, c] + dphi[k, 2] * B[2, c]
            )
        f0, f1, f2 = dv[k, 0] / h, dv[k, 1] / h, dv[k, 2] / h
        for c in range(3):
            xc = x[c] + (x[0] * E[c, 0] + x[1] * E[c, 1] + x[2] * E[c, 2])
            g = 0.0
            if gm_on:
                g = gm_x[0, c]
                gm_x[0, c] = q * rng_gm.standard_normal() + phi * g
            out_bias[k, 0, c] = bias[0, c] + g
            xc = xc + ((bias[0, c] + g) + (f0 * G[c, 0] + f1 * G[c, 1] + f2 * G[c, 2])) * h
            if arw > 0.0:
                xc = xc + arw * rng_arw.standard_normal()
            if pulse[0] != 0.0:
                # whole pulses of the running sum, to nearest: the output sum stays
                # within half a pulse of the input sum
                total = q_state[0, 0, c] + xc
                count = np.rint(total / pulse[0])
                xc = (count - q_state[0, 1, c]) * pulse[0]
                q_state[0, 0, c] = total
                q_state[0, 1, c] = count
            out_dtheta[k, c] = xc
        # accelerometer: size effect and rectification at each proof mass, then scale
        # factor and misalignment
        w0, w1, w2 = moments[k, 0], moments[k, 1], moments[k, 2]
        Wxx, Wyy, Wzz = moments[k, 3], moments[k, 4], moments[k, 5]
        Wxy, Wxz, Wyz = moments[k, 6], moments[k, 7], moments[k, 8]
        trW = Wxx + Wyy + Wzz
        r0, r1, r2 = accel_terms[0, 0], accel_terms[0, 1], accel_terms[0, 2]
        z[0] = dv[k, 0] + (
            ((w1 * r2 - w2 * r1) + (Wxx * r0 + Wxy * r1 + Wxz * r2 - trW * r0))
            + (accel_terms[3, 0] * moments[k, 9] + accel_terms[4, 0] * moments[k, 13])
        )
        r0, r1, r2 = accel_terms[1, 0], accel_terms[1, 1], accel_terms[1, 2]
        z[1] = dv[k, 1] + (
            ((w2 * r0 - w0 * r2) + (Wxy * r0 + Wyy * r1 + Wyz * r2 - trW * r1))
            + (accel_terms[3, 1] * moments[k, 10] + accel_terms[4, 1] * moments[k, 12])
        )
        r0, r1, r2 = accel_terms[2, 0], accel_terms[2, 1], accel_terms[2, 2]
        z[2] = dv[k, 2] + (
            ((w0 * r1 - w1 * r0) + (Wxz * r0 + Wyz * r1 + Wzz * r2 - trW * r2))
            + (accel_terms[3, 2] * moments[k, 11] + accel_terms[4, 2] * moments[k, 14])
        )
        for c in range(3):
            y[c] = z[c] + (z[0] * Ea[c, 0] + z[1] * Ea[c, 1] + z[2] * Ea[c, 2])
        for c in range(3):
            g = 0.0
            if gm_on_a:
                g = gm_x[1, c]
                gm_x[1, c] = q_a * rng_gm_a.standard_normal() + phi_a * g
            out_bias[k, 1, c] = bias[1, c] + g
            yc = y[c] + (bias[1, c] + g) * h
            if vrw > 0.0:
                yc = yc + vrw * rng_vrw.standard_normal()
            if pulse[1] != 0.0:
                total = q_state[1, 0, c] + yc
                count = np.rint(total / pulse[1])
                yc = (count - q_state[1, 1, c]) * pulse[1]
                q_state[1, 0, c] = total
                q_state[1, 1, c] = count
            out_dv[k, c] = yc


_compiled: list[Callable[..., None]] = []


def _corrupt_kernel() -> Callable[..., None]:
    """:func:`_corrupt_samples`, compiled on first use (importing the module skips numba)."""
    if not _compiled:
        import numba

        _compiled.append(numba.njit(cache=True)(_corrupt_samples))
    return _compiled[0]


def _as_samples(name: str, x: ArrayLike) -> FloatArray:
    a = np.asarray(x, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    return a


class ImuCorruptor:
    """Turns exact increments into IMU outputs with the errors of one IMU.

    Feed a run chunk by chunk through :meth:`apply`; the Gauss-Markov states,
    quantization remainders and random streams carry over, so any chunking of
    a run gives bit-identical output and the same seed gives the same numbers.

    Parameters
    ----------
    truth : ImuErrorTruth
    seed : numpy.random.SeedSequence
        Root of the noise. Its first five children (what ``seed.spawn(5)``
        gives on a fresh SeedSequence, one per :data:`NOISE_STREAMS`) feed
        independent generators, so switching one noise source off leaves the
        draws of the others unchanged. They are derived without advancing the
        seed's spawn counter, so passing the same seed object again repeats the
        run; give each run its own seed (``SeedSequence(root).spawn(n_runs)``).
    h : float
        Sample interval, s.
    """

    def __init__(self, truth: ImuErrorTruth, seed: np.random.SeedSequence, h: float):
        h = float(h)
        if not (math.isfinite(h) and h > 0.0):
            raise ValueError(f"ImuCorruptor: sample interval h must be finite and > 0, got {h!r}")
        if not isinstance(seed, np.random.SeedSequence):
            raise TypeError("ImuCorruptor: seed must be a numpy.random.SeedSequence")
        self.truth = truth
        self.h = h
        children = [
            np.random.SeedSequence(
                seed.entropy, spawn_key=(*seed.spawn_key, i), pool_size=seed.pool_size
            )
            for i in range(len(NOISE_STREAMS))
        ]
        rngs = dict(zip(NOISE_STREAMS, map(np.random.default_rng, children), strict=True))
        self._arw_rng, self._vrw_rng = rngs["gyro_arw"], rngs["accel_vrw"]
        # both initial states drawn always, gyro first, so either can be switched off alone
        x0 = rngs["gm_initial"].standard_normal((2, 3))
        t = truth
        self._gyro_gm = _GaussMarkov(
            t.gyro_bias_instability, t.gyro_bias_correlation_time, h, x0[0], rngs["gyro_gm"]
        )
        self._accel_gm = _GaussMarkov(
            t.accel_bias_instability, t.accel_bias_correlation_time, h, x0[1], rngs["accel_gm"]
        )
        self._mats = np.ascontiguousarray(
            np.stack(
                [
                    t.flexure.matrix(),
                    np.diag(t.gyro_scale_factor) + t.gyro_misalignment,
                    t.gyro_g_matrix(),
                    np.diag(t.accel_scale_factor) + t.accel_misalignment,
                ]
            )
        )
        self._bias = np.stack([t.gyro_bias, t.accel_bias])
        self._accel_terms = np.ascontiguousarray(
            np.vstack([t.accel_lever_arms, t.accel_g2_sensitivity, t.accel_cross_coupling])
        )
        self.needs_moments = bool(np.any(self._accel_terms != 0.0))
        """Whether :meth:`apply` needs the :data:`MOMENTS` (the truth has a size effect
        or vibration rectification)."""
        self._noise = np.array([t.gyro_arw * math.sqrt(h), t.accel_vrw * math.sqrt(h)])
        self._pulse = np.array([t.gyro_quantization, t.accel_quantization])
        # per sensor: running sum of the inputs, pulses put out so far (float64:
        # exact below 2**53)
        self._q_state = np.zeros((2, 2, 3))
        self.samples_done = 0
        """Samples processed so far."""
        self.bias = np.zeros((0, 2, 3))
        """Total bias (turn-on plus Gauss-Markov) of each sample of the last chunk,
        shape (n, 2, 3): gyro (rad/s) then accelerometer (m/s^2), body axes."""

    def apply(
        self,
        dtheta: ArrayLike,
        dv: ArrayLike,
        dphi: ArrayLike,
        moments: Mapping[str, ArrayLike] | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """Corrupt one chunk of exact increments (model in the module docstring).

        Parameters
        ----------
        dtheta : array_like, shape (n, 3)
            Exact angle increments, rad (integral of the body rate over each sample).
        dv : array_like, shape (n, 3)
            Exact velocity increments, m/s (integral of the specific force).
        dphi : array_like, shape (n, 3)
            Integral over each sample of ``f_i w_i`` per body axis, (m/s^2) rad,
            formed by the simulator from the high-rate truth.
        moments : mapping, optional
            ``dw``, ``dww`` and ``dff`` of :data:`MOMENTS`, from the high-rate
            truth; needed when the truth has lever arms or ``K2``
            (:attr:`needs_moments`), else zero.

        Returns
        -------
        dtheta_meas : ndarray, shape (n, 3)
            Gyro output, rad.
        dv_meas : ndarray, shape (n, 3)
            Accelerometer output, m/s.
        """
        dtheta = _as_samples("dtheta", dtheta)
        dv = _as_samples("dv", dv)
        dphi = _as_samples("dphi", dphi)
        n = dtheta.shape[0]
        if dv.shape[0] != n or dphi.shape[0] != n:
            raise ValueError(
                f"dtheta, dv and dphi must have the same length, got {n}, "
                f"{dv.shape[0]}, {dphi.shape[0]}"
            )
        h = self.h
        mom = np.zeros((n, 15))
        if moments is not None:
            for name, (a, b) in zip(MOMENTS, ((0, 3), (3, 9), (9, 15)), strict=True):
                x = np.asarray(moments[name], dtype=float)
                if x.shape != (n, b - a) or not np.all(np.isfinite(x)):
                    raise ValueError(f"moments[{name!r}] must be finite with shape {(n, b - a)}")
                mom[:, a:b] = x
        elif self.needs_moments:
            raise ValueError(
                "the truth has accelerometer lever arms or K2: apply needs the moments "
                f"{', '.join(MOMENTS)}"
            )
        if n == 0:
            self.bias = np.zeros((0, 2, 3))
            return dtheta.copy(), dv.copy()
        gyro_gm, accel_gm = self._gyro_gm, self._accel_gm
        gm_x = np.stack([gyro_gm.x, accel_gm.x])
        dtheta_meas = np.empty((n, 3))
        dv_meas = np.empty((n, 3))
        bias = np.empty((n, 2, 3))
        _corrupt_kernel()(
            dtheta,
            dv,
            dphi,
            mom,
            self._accel_terms,
            h,
            self._mats,
            self._bias,
            np.array([[m.phi, m.q, float(m.on)] for m in (gyro_gm, accel_gm)]),
            gm_x,
            self._noise,
            self._pulse,
            self._q_state,
            gyro_gm.rng,
            accel_gm.rng,
            self._arw_rng,
            self._vrw_rng,
            dtheta_meas,
            dv_meas,
            bias,
        )
        self.bias = bias
        gyro_gm.x, accel_gm.x = gm_x[0], gm_x[1]
        self.samples_done += n
        return dtheta_meas, dv_meas
