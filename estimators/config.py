"""Configuration of the error-state filter: validated TOML with defaults from the sensor grade.

Every key carries its unit. A noise key left out takes its value from the
sensor model stated by the data set (``DatasetInfo.sensor_model``), so a
filter starts from the model the data were made with or that the importer
was told. ``docs/estimation.md`` lists every key.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Annotated, Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from flexobs.datasets.data import SensorModel
from flexobs.datasets.initial_state import ATTITUDE_LIMITS_DEG, MAX_SPEED
from flexobs.errors import DataError
from flexobs.estimators.state import OPTIONAL, StateLayout
from flexobs.models import units
from flexobs.models.attitude import CONING_ALGORITHMS
from flexobs.models.sensors import AccelSpec, GyroSpec
from flexobs.tomlconfig import read_text_file, read_toml, validate

FloatArray = NDArray[np.float64]

NonNeg = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Pos = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
Prob = Annotated[float, Field(gt=0.0, lt=1.0)]
PosVec3 = tuple[Pos, Pos, Pos]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class FilterSection(_Model):
    nav_rate_hz: Annotated[float, Field(gt=0.0, le=2000.0)] = 100.0
    coning: str = "one-plus-previous"
    epoch_interval_s: Annotated[float, Field(gt=0.0, le=60.0)] = 1.0
    states: tuple[str, ...] | None = None
    """Optional state blocks; ``None``: :func:`default_states` for the data set's grade."""
    size_effect: bool = True
    """Compensate the accelerometers' size effect with the lever arms the data set's
    sensor model states (none stated: nothing to compensate)."""

    @field_validator("coning")
    @classmethod
    def _coning(cls, v: str) -> str:
        if v not in CONING_ALGORITHMS:
            raise ValueError(
                f"unknown algorithm {v!r}; expected one of {', '.join(CONING_ALGORITHMS)}"
            )
        return v

    @field_validator("states")
    @classmethod
    def _states(cls, v: tuple[str, ...] | None) -> tuple[str, ...] | None:
        if v is None:
            return v
        for s in v:
            if s not in OPTIONAL:
                raise ValueError(
                    f"unknown state block {s!r}; expected some of {', '.join(OPTIONAL)}"
                )
        if len(set(v)) != len(v):
            raise ValueError("a state block is listed twice")
        return v


class NoiseSection(_Model):
    """Sensor noise and priors; ``None`` takes the data set's sensor grade."""

    gyro_arw_deg_per_sqrt_hr: NonNeg | None = None
    accel_vrw_micro_g_per_sqrt_hz: NonNeg | None = None
    gyro_bias_deg_per_hr: NonNeg | None = None
    gyro_bias_instability_deg_per_hr: NonNeg | None = None
    gyro_bias_correlation_time_s: Pos | None = None
    accel_bias_micro_g: NonNeg | None = None
    accel_bias_instability_micro_g: NonNeg | None = None
    accel_bias_correlation_time_s: Pos | None = None
    beta_arcsec_per_g: NonNeg = 1.0
    gyro_scale_factor_ppm: NonNeg | None = None
    gyro_misalignment_arcsec: NonNeg | None = None
    accel_scale_factor_ppm: NonNeg | None = None
    accel_misalignment_arcsec: NonNeg | None = None
    accel_g2_sensitivity_micro_g_per_g2: NonNeg | None = None
    accel_cross_coupling_micro_g_per_g2: NonNeg | None = None
    gyro_g_sensitivity_deg_per_hr_per_g: NonNeg | None = None
    gyro_quantization_arcsec: NonNeg | None = None
    """Angle of one gyro output pulse (the truth rounds the running sum to pulses)."""
    static_estimate: Literal["inflate", "replace", "off"] = "inflate"
    """Noise measured on a static stretch of the log: where the grade is optimistic
    (``inflate``), in place of the grade (``replace``), or not at all (``off``)."""
    static_min_s: Annotated[float, Field(ge=5.0, le=3600.0)] = 20.0
    static_search_s: Annotated[float, Field(gt=0.0, le=86400.0)] = 600.0


Finite = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = tuple[Finite, Finite, Finite]

ATTITUDE_SIGMA_DEG: tuple[float, float, float] = (0.005, 0.005, 0.02)
"""Default 1-sigma of a stated initial attitude about north, east and down, deg."""
VELOCITY_SIGMA_M_PER_S: tuple[float, float, float] = (0.02, 0.02, 0.02)
"""Default 1-sigma of a stated initial velocity, NED, m/s."""
POSITION_SIGMA_M: tuple[float, float, float] = (1.0, 1.0, 1.0)
"""Default 1-sigma of a stated initial position, NED, m."""


class InitialSection(_Model):
    """Where the filter starts (``docs/estimation.md``, Initialization).

    ``attitude_deg``, ``velocity_m_per_s`` and ``position`` state the initial state
    (or parts of it) and override the data set's; the sigmas, where given, override
    the data set's stated ones, which override the defaults above.
    """

    source: Literal["auto", "file", "align"] = "auto"
    attitude_deg: Vec3 | None = None
    """Roll, pitch, yaw (z-y-x Euler angles of the body in the navigation frame), deg."""
    velocity_m_per_s: Vec3 | None = None
    """North, east, down velocity, m/s."""
    position: Vec3 | None = None
    """Latitude deg, longitude deg, height m (wgs84) or north, east, down m (flat)."""
    attitude_sigma_deg: PosVec3 | None = None
    velocity_sigma_m_per_s: PosVec3 | None = None
    position_sigma_m: PosVec3 | None = None
    align_static_s: Annotated[float, Field(ge=5.0, le=3600.0)] = 60.0

    @field_validator("attitude_deg")
    @classmethod
    def _attitude(cls, v: Vec3 | None) -> Vec3 | None:
        if v is not None:
            for name, x, (lo, hi) in zip(
                ("roll", "pitch", "yaw"), v, ATTITUDE_LIMITS_DEG, strict=True
            ):
                if not lo <= x <= hi:
                    raise ValueError(f"{name} {x} deg outside [{lo:g}, {hi:g}]")
        return v

    @field_validator("velocity_m_per_s")
    @classmethod
    def _velocity(cls, v: Vec3 | None) -> Vec3 | None:
        if v is not None and max(abs(x) for x in v) > MAX_SPEED:
            raise ValueError(f"a component beyond {MAX_SPEED:g} m/s")
        return v

    @model_validator(mode="after")
    def _stated_or_aligned(self) -> InitialSection:
        if self.source == "align" and self.attitude_deg is not None:
            raise ValueError("attitude_deg is given but source = 'align' would ignore it")
        return self


class GatingSection(_Model):
    probability: Prob = 0.9999
    reanchor_after: Annotated[int, Field(ge=0)] = 3
    """Rejections in a row of a position or velocity stream after which the filter
    re-anchors to it with inflated covariance (0: never)."""


class WatchdogSection(_Model):
    max_attitude_sigma_deg: Pos = 10.0
    max_consecutive_rejections: Annotated[int, Field(ge=1)] = 30
    max_consecutive_reanchors: Annotated[int, Field(ge=1)] = 5


class GapsSection(_Model):
    rate_sigma_deg_per_s: Pos = 1.0
    accel_sigma_m_per_s2: Pos = 1.0


class AidingSection(_Model):
    gnss_position: bool = True
    gnss_velocity: bool = True
    attitude: bool = True
    zero_velocity: bool = True
    fixed_position: bool = True
    outages_s: tuple[tuple[NonNeg, NonNeg], ...] = ()
    """Windows ``[start, end]`` in which every aiding stream is ignored (free inertial)."""

    @field_validator("outages_s")
    @classmethod
    def _windows(cls, v: tuple[tuple[float, float], ...]) -> tuple[tuple[float, float], ...]:
        for a, b in v:
            if b <= a:
                raise ValueError(f"outage [{a}, {b}] must end after it starts")
        return v


class SmootherSection(_Model):
    """The GTSAM smoother (``--method gtsam``)."""

    mode: Literal["batch", "incremental", "fixed-lag"] = "batch"
    lag_s: Pos = 30.0
    """Lag of the fixed-lag smoother, s."""
    robust: bool = False
    """Huber kernel on every aiding factor, at the chi-square quantile of ``gating.probability``."""
    max_iterations: Annotated[int, Field(ge=1, le=10000)] = 100
    """Levenberg-Marquardt iterations before a batch run is reported as not converged."""
    frame_couplings: bool = True
    """The WGS-84 departure terms of the IMU factors (Schuler, Coriolis and transport rate,
    gravity gradient: ``docs/estimation.md``), in every mode. Off, the factors hold the frame
    rate and gravity of the nominal path."""


class EskfConfig(_Model):
    filter: FilterSection = FilterSection()
    noise: NoiseSection = NoiseSection()
    initial: InitialSection = InitialSection()
    gating: GatingSection = GatingSection()
    watchdog: WatchdogSection = WatchdogSection()
    gaps: GapsSection = GapsSection()
    aiding: AidingSection = AidingSection()
    smoother: SmootherSection = SmootherSection()

    @model_validator(mode="after")
    def _consistent(self) -> EskfConfig:
        alg = CONING_ALGORITHMS[self.filter.coning]
        if alg.samples > 1 and self.filter.epoch_interval_s * self.filter.nav_rate_hz < 1.0:
            raise ValueError("filter.epoch_interval_s is shorter than one navigation interval")
        return self


def load_config(path: str | None, overrides: Mapping[str, Any] | None = None) -> EskfConfig:
    """The configuration from a TOML file (or the defaults) with ``--set`` overrides."""
    if path is None:
        return validate(EskfConfig, {}, "configuration", dict(overrides or {}))
    text = read_text_file(path)
    return validate(EskfConfig, read_toml(text, str(path)), str(path), dict(overrides or {}))


@dataclass(frozen=True)
class FilterModel:
    """The numbers a filter runs with, SI: resolved from a configuration and a sensor grade.

    Attributes
    ----------
    layout : StateLayout
    arw, vrw : float
        rad/sqrt(s), (m/s)/sqrt(s).
    prior_sigma : ndarray, shape (layout.sensor_size,)
        Prior 1-sigma of the sensor states.
    random_walk : ndarray, shape (layout.sensor_size,)
        Driving-noise PSD of the sensor states, unit^2/s (zero for constants).
    correlation_time : ndarray, shape (layout.sensor_size,)
        Correlation time of each sensor state, s: finite for the Gauss-Markov
        blocks, infinite for constants and random walks.
    attitude_output_variance : float
        Variance of the bounded attitude error of the gyros' pulse quantization,
        rad^2 per axis: ``q^2 / 12`` for a pulse of ``q`` rad (``docs/estimation.md``,
        "Every error of the grade"). Not a state: the attitude output's error on top
        of the state's.
    """

    layout: StateLayout
    arw: float
    vrw: float
    prior_sigma: Any
    random_walk: Any
    correlation_time: Any
    attitude_output_variance: float = 0.0

    def decay(self, dt: float) -> FloatArray:
        """Transition of each sensor state over ``dt`` s, shape (layout.sensor_size,)."""
        out: FloatArray = np.exp(-dt / np.asarray(self.correlation_time, dtype=float))
        return out

    def markov_times(self) -> tuple[float, float]:
        """Correlation times of the gyro and accel Gauss-Markov blocks (inf when not carried)."""
        L, tau = self.layout, np.asarray(self.correlation_time, dtype=float)
        return tuple(  # type: ignore[return-value]
            float(tau[L.start(b) - L.sensors.start]) if L.has(b) else math.inf
            for b in ("gyro_bias_gm", "accel_bias_gm")
        )


def _pick(value: float | None, stated: float, scale: float) -> float:
    """A configured value in user units, else the stated model's SI value."""
    return stated if value is None else float(value) * scale


def default_states(sigmas: Mapping[str, float]) -> tuple[str, ...]:
    """The state blocks a filter carries by default: ``beta`` and every error the grade states.

    ``sigmas`` holds the resolved 1-sigma of each optional block (the
    configured value, else the data set's stated sensor model). A sensor
    error that the filter neither estimates nor budgets biases the states it
    resembles (``docs/estimation.md``, "Every error of the grade"), so each
    block whose 1-sigma is non-zero is carried.
    """
    return ("beta", *(b for b in OPTIONAL if b != "beta" and sigmas.get(b, 0.0) > 0.0))


def resolve_model(config: EskfConfig, stated: SensorModel) -> FilterModel:
    """Resolve the noise of ``config`` against a data set's stated sensor model."""
    n = config.noise
    gyro, accel = stated.gyro, stated.accel
    arw = _pick(n.gyro_arw_deg_per_sqrt_hr, gyro.arw, units.DEG_PER_SQRT_HR)
    vrw = _pick(n.accel_vrw_micro_g_per_sqrt_hz, accel.vrw, units.MICRO_G_PER_SQRT_HZ)

    def bias(
        spec: GyroSpec | AccelSpec,
        scale: float,
        sigma: float | None,
        inst: float | None,
        tau: float | None,
    ) -> tuple[float, float, float]:
        s = _pick(sigma, spec.bias_sigma, scale)
        i = _pick(inst, spec.bias_instability, scale)
        t = _pick(tau, spec.bias_correlation_time, 1.0)
        return s, (i if t > 0.0 else 0.0), t

    g_s, g_i, g_t = bias(
        gyro,
        units.DEG_PER_HR,
        n.gyro_bias_deg_per_hr,
        n.gyro_bias_instability_deg_per_hr,
        n.gyro_bias_correlation_time_s,
    )
    a_s, a_i, a_t = bias(
        accel,
        units.MICRO_G,
        n.accel_bias_micro_g,
        n.accel_bias_instability_micro_g,
        n.accel_bias_correlation_time_s,
    )
    sigmas = {
        "gyro_bias_gm": g_i,
        "accel_bias_gm": a_i,
        "beta": n.beta_arcsec_per_g * units.ARCSEC_PER_G,
        "gyro_scale_factor": _pick(n.gyro_scale_factor_ppm, gyro.scale_factor_sigma, units.PPM),
        "gyro_misalignment": _pick(
            n.gyro_misalignment_arcsec, gyro.misalignment_sigma, units.ARCSEC
        ),
        "accel_scale_factor": _pick(n.accel_scale_factor_ppm, accel.scale_factor_sigma, units.PPM),
        "accel_misalignment": _pick(
            n.accel_misalignment_arcsec, accel.misalignment_sigma, units.ARCSEC
        ),
        "accel_g2_sensitivity": _pick(
            n.accel_g2_sensitivity_micro_g_per_g2,
            accel.g2_sensitivity_sigma,
            units.MICRO_G / units.G0**2,
        ),
        "accel_cross_coupling": _pick(
            n.accel_cross_coupling_micro_g_per_g2,
            accel.cross_coupling_sigma,
            units.MICRO_G / units.G0**2,
        ),
        "gyro_g_sensitivity": _pick(
            n.gyro_g_sensitivity_deg_per_hr_per_g,
            gyro.g_sensitivity_sigma,
            units.DEG_PER_HR / units.G0,
        ),
    }
    states = config.filter.states
    layout = StateLayout(default_states(sigmas) if states is None else states)
    inf = math.inf
    # (1-sigma, driving PSD, correlation time) per block
    per_block: dict[str, tuple[float, float, float]] = {b: (v, 0.0, inf) for b, v in sigmas.items()}
    for name, (s, i, t) in (("gyro", (g_s, g_i, g_t)), ("accel", (a_s, a_i, a_t))):
        if layout.has(f"{name}_bias_gm"):
            # the turn-on constant and the exact first-order Gauss-Markov process apart
            per_block[f"{name}_bias"] = (s, 0.0, inf)
            per_block[f"{name}_bias_gm"] = (i, 2.0 * i * i / t, t)
        else:
            # both carried as one random walk: the Gauss-Markov growth for t << tau,
            # more than it over longer runs
            per_block[f"{name}_bias"] = (math.hypot(s, i), 2.0 * i * i / t if i > 0.0 else 0.0, inf)
    sigma, rw, tau = [], [], []
    for b in layout.sensor_blocks:
        s_, q_, t_ = per_block[b.name]
        sigma += [s_] * b.size
        rw += [q_] * b.size
        tau += [t_] * b.size
    prior = np.array(sigma)
    if np.any(prior <= 0.0):
        name = layout.names[layout.sensors][int(np.argmax(prior <= 0.0))]
        raise DataError(
            "prior sigma is zero (the sensor grade states no such error); set it in "
            "[noise] or drop the state block",
            field=name,
        )
    pulse = _pick(n.gyro_quantization_arcsec, gyro.quantization, units.ARCSEC)
    return FilterModel(layout, arw, vrw, prior, np.array(rw), np.array(tau), pulse * pulse / 12.0)
