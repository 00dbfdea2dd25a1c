"""Scenarios: what to simulate, as validated TOML.

A scenario names its unit in every key (``duration_s``, ``accel_g``,
``psd_g2_per_hz``) and is checked on load: an unknown key, a missing key, a
wrong type or a value out of range ends in one :class:`~flexobs.errors.DataError`
line naming the file and the key. Built-in scenarios ship in
``datasets/scenarios/`` and are used by name wherever a file is accepted.
``docs/scenarios.md`` describes every key.

Validation is :mod:`flexobs.tomlconfig`'s (pydantic).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from flexobs.errors import DataError
from flexobs.tomlconfig import parse_override as parse_override
from flexobs.tomlconfig import read_text_file, read_toml, validate

NonNeg = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Pos = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = tuple[Finite, Finite, Finite]
NonNegVec3 = tuple[NonNeg, NonNeg, NonNeg]
Window = tuple[NonNeg, NonNeg]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Earth(_Model):
    model: Literal["wgs84", "flat"] = "wgs84"
    gravity_m_per_s2: Annotated[float, Field(gt=0.0, le=30.0)] = 9.80665
    start_lat_deg: Annotated[float, Field(ge=-89.0, le=89.0)] = 37.46
    start_lon_deg: Annotated[float, Field(ge=-180.0, le=360.0)] = 126.44
    start_alt_m: Annotated[float, Field(ge=-500.0, le=20000.0)] = 10.0


class MissionSegment(_Model):
    phase: str
    duration_s: Annotated[float, Field(gt=0.0, le=1e6)]
    speed_m_per_s: Annotated[float, Field(ge=0.0, le=1000.0)] = 0.0
    heading_change_deg: Annotated[float, Field(ge=-3600.0, le=3600.0)] = 0.0
    flight_path_deg: Annotated[float, Field(ge=-30.0, le=30.0)] = 0.0
    angle_of_attack_deg: Annotated[float, Field(ge=-15.0, le=20.0)] = 0.0
    airborne: bool = False


class Mission(_Model):
    initial_heading_deg: Finite = 0.0
    initial_speed_m_per_s: Annotated[float, Field(ge=0.0, le=1000.0)] = 0.0
    segment: Annotated[list[MissionSegment], Field(min_length=1)]


class Imu(_Model):
    rate_hz: Annotated[float, Field(ge=50.0, le=100000.0)] = 2000.0
    grade: Literal[
        "navigation",
        "tactical",
        "industrial",
        "consumer",
        "automotive-fog",
        "automotive-mems",
        "perfect",
    ] = "navigation"
    flexure_arcsec_per_g: dict[
        Literal["beta_xy", "beta_xz", "beta_yx", "beta_yz", "beta_zx", "beta_zy"],
        Annotated[float, Field(ge=-100.0, le=100.0)],
    ] = Field(default_factory=dict)
    gyro_bias_deg_per_hr: NonNeg | None = None
    gyro_bias_instability_deg_per_hr: NonNeg | None = None
    gyro_arw_deg_per_sqrt_hr: NonNeg | None = None
    gyro_scale_factor_ppm: NonNeg | None = None
    gyro_misalignment_arcsec: NonNeg | None = None
    accel_bias_micro_g: NonNeg | None = None
    accel_bias_instability_micro_g: NonNeg | None = None
    accel_vrw_micro_g_per_sqrt_hz: NonNeg | None = None
    accel_scale_factor_ppm: NonNeg | None = None
    accel_misalignment_arcsec: NonNeg | None = None
    accel_g2_sensitivity_micro_g_per_g2: NonNeg | None = None
    accel_cross_coupling_micro_g_per_g2: NonNeg | None = None
    quantization: bool = True

    def datasheet_overrides(self) -> dict[str, float | None]:
        """The data-sheet figures this scenario sets, by ``ImuErrorSpec`` keyword."""
        return {
            k: getattr(self, k)
            for k in type(self).model_fields
            if k.startswith(("gyro_", "accel_"))
        }


class Isolator(_Model):
    mass_kg: Annotated[float, Field(gt=0.0, le=1000.0)] = 10.0
    inertia_kg_m2: tuple[Pos, Pos, Pos] = (0.05, 0.06, 0.07)
    translation_hz: tuple[Pos, Pos, Pos] = (55.0, 60.0, 70.0)
    rotation_hz: tuple[Pos, Pos, Pos] = (85.0, 90.0, 100.0)
    damping_ratio: Annotated[float, Field(ge=0.0, lt=1.0)] = 0.08
    cg_offset_m: Vec3 = (0.002, -0.0015, -0.015)
    mounting_deg: Vec3 = (1.1, -0.9, 45.0)


class RandomVibration(_Model):
    phases: Annotated[list[str], Field(min_length=1)]
    psd_hz: Annotated[list[Pos], Field(min_length=2)]
    psd_g2_per_hz: Annotated[list[Pos], Field(min_length=2)]
    axis_scale: NonNegVec3 = (1.0, 1.0, 1.0)

    @model_validator(mode="after")
    def _breakpoints(self) -> RandomVibration:
        if len(self.psd_hz) != len(self.psd_g2_per_hz):
            raise ValueError("psd_hz and psd_g2_per_hz need the same number of breakpoints")
        if any(b <= a for a, b in zip(self.psd_hz, self.psd_hz[1:], strict=False)):
            raise ValueError("psd_hz must increase")
        return self


class SineVibration(_Model):
    frequency_hz: Annotated[float, Field(gt=0.0, le=5000.0)]
    accel_g: Vec3 = (0.0, 0.0, 0.0)
    accel_phase_deg: Vec3 = (0.0, 0.0, 0.0)
    rotation_arcsec: Vec3 = (0.0, 0.0, 0.0)
    rotation_phase_deg: Vec3 = (0.0, 0.0, 0.0)
    window_s: Window | None = None
    ramp_s: Pos = 1.0


class SweptSineVibration(_Model):
    start_hz: Pos
    end_hz: Pos
    window_s: Window
    accel_g: Vec3 = (0.0, 0.0, 0.0)
    rotation_arcsec: Vec3 = (0.0, 0.0, 0.0)
    log: bool = True


class Vibration(_Model):
    isolator: Isolator = Isolator()
    knot_rate_hz: Annotated[float, Field(ge=100.0, le=200000.0)] = 8000.0
    ramp_s: Pos = 3.0
    random: list[RandomVibration] = Field(default_factory=list)
    sine: list[SineVibration] = Field(default_factory=list)
    sweep: list[SweptSineVibration] = Field(default_factory=list)


class Gnss(_Model):
    rate_hz: Annotated[float, Field(gt=0.0, le=100.0)] = 1.0
    position_sigma_m: tuple[Pos, Pos, Pos] = (1.5, 1.5, 3.0)
    velocity: bool = True
    velocity_sigma_m_per_s: tuple[Pos, Pos, Pos] = (0.05, 0.05, 0.1)
    lever_arm_m: Vec3 = (0.0, 0.0, 0.0)
    outages_s: list[Window] = Field(default_factory=list)


class AttitudeReference(_Model):
    rate_hz: Annotated[float, Field(gt=0.0, le=1000.0)] = 1.0
    sigma_arcsec: tuple[Pos, Pos, Pos] = (5.0, 5.0, 10.0)


class ZeroVelocity(_Model):
    rate_hz: Annotated[float, Field(gt=0.0, le=1000.0)] = 1.0
    sigma_m_per_s: Pos = 0.01
    phases: list[str] = Field(default_factory=list)


class FixedPosition(_Model):
    rate_hz: Annotated[float, Field(gt=0.0, le=1000.0)] = 1.0
    sigma_m: Pos = 0.01
    phases: list[str] = Field(default_factory=list)


class Truth(_Model):
    rate_hz: Annotated[float, Field(gt=0.0, le=10000.0)] = 100.0


class Scenario(_Model):
    name: str
    description: str = ""
    seed: Annotated[int, Field(ge=0)] = 0
    earth: Earth = Earth()
    mission: Mission
    imu: Imu = Imu()
    vibration: Vibration = Vibration()
    gnss: Gnss | None = None
    attitude_reference: AttitudeReference | None = None
    zero_velocity: ZeroVelocity | None = None
    fixed_position: FixedPosition | None = None
    truth: Truth = Truth()

    @model_validator(mode="after")
    def _phases_exist(self) -> Scenario:
        known = {s.phase for s in self.mission.segment}
        for k, r in enumerate(self.vibration.random):
            for p in r.phases:
                if p not in known:
                    raise ValueError(
                        f"vibration.random[{k}].phases: unknown phase {p!r}; the mission has "
                        f"{', '.join(sorted(known))}"
                    )
        return self

    @property
    def duration_s(self) -> float:
        return float(sum(s.duration_s for s in self.mission.segment))


BUILTIN_DIR = "scenarios"


def builtin_names() -> list[str]:
    """Names of the scenarios that ship with flexobs."""
    folder = resources.files("flexobs.datasets") / BUILTIN_DIR
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def builtin_text(name: str) -> str:
    """TOML text of a built-in scenario."""
    if name not in builtin_names():
        raise DataError(f"no built-in scenario {name!r}; built-in: {', '.join(builtin_names())}")
    return (resources.files("flexobs.datasets") / BUILTIN_DIR / f"{name}.toml").read_text(
        encoding="utf-8"
    )


def _merge(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    """``top`` over ``base``: tables merge key by key, everything else is replaced."""
    out = dict(base)
    for key, value in top.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _resolve(data: dict[str, Any], source: str, seen: tuple[str, ...] = ()) -> dict[str, Any]:
    """Apply ``extends = "NAME or FILE"``: the named scenario with this one's keys on top."""
    parent = data.pop("extends", None)
    if parent is None:
        return data
    if not isinstance(parent, str):
        raise DataError("must be a scenario name or file", file=source, field="extends")
    if parent in seen:
        raise DataError(f"circular extends through {parent!r}", file=source, field="extends")
    path = Path(parent)
    if path.suffix == ".toml" or path.exists():
        base_source = str(path)
        base_text = read_text_file(path)
    else:
        base_source, base_text = f"{parent} (built-in)", builtin_text(parent)
    base = _resolve(read_toml(base_text, base_source), base_source, (*seen, parent))
    return _merge(base, data)


def parse(text: str, source: str, overrides: dict[str, Any] | None = None) -> Scenario:
    """Parse and validate scenario TOML; errors name ``source`` and the key.

    A scenario may start from another with ``extends = "NAME or FILE"``: its
    tables are merged key by key over the other's, and arrays (such as the
    mission's segments) replace the other's whole.
    """
    return validate(Scenario, _resolve(read_toml(text, source), source), source, overrides)


def load(name_or_path: str, overrides: dict[str, Any] | None = None) -> tuple[Scenario, str]:
    """A scenario by built-in name or TOML file path, with its text."""
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        text = read_text_file(path)
        return parse(text, str(path), overrides), text
    text = builtin_text(name_or_path)
    return parse(text, f"{name_or_path} (built-in)", overrides), text
