"""The source paper's three headline cases, by closed form and by exact simulation.

Each case holds the paper's inputs (or a user's), computes the drift from the
closed forms of :mod:`flexobs.models.closed_forms` and from an exact
simulation (:mod:`flexobs.datasets.harmonic`: flexure on minus flexure off,
same four-sample attitude algorithm), and sets the paper's printed figure
beside them with the reason where they disagree. ``docs/paper.md`` discusses
every inconsistency found in the paper.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, fields, replace
from typing import Any, ClassVar, Final

import numpy as np
from numpy.typing import NDArray

from flexobs.datasets.harmonic import (
    AttitudeErrorSeries,
    DitheredGyro,
    RateFunction,
    drift_rate,
    flexed_triad_rate,
    integrate_against_truth,
)
from flexobs.models import closed_forms, units
from flexobs.models.attitude import CONING_ALGORITHMS
from flexobs.models.flexure import AXES, FlexureCoefficients
from flexobs.models.vibration import HarmonicMotion

FloatArray = NDArray[np.float64]

FLAG_TOLERANCE: Final = 0.05
"""Relative difference between the paper's figure and its formula that is flagged."""

SIMULATION_ALGORITHM: Final = CONING_ALGORITHMS["four-sample"]


@dataclass(frozen=True)
class Bound:
    """Allowed range of one input, inclusive; ``unit`` for messages."""

    low: float
    high: float
    unit: str
    positive: bool = False

    def check(self, name: str, value: float) -> None:
        if not math.isfinite(value):
            raise ValueError(f"{name} must be a finite number, got {value}")
        if self.positive and value <= 0.0:
            raise ValueError(f"{name} must be positive, got {value} {self.unit}")
        if not self.low <= value <= self.high:
            raise ValueError(
                f"{name} = {value} {self.unit} is outside [{self.low}, {self.high}] {self.unit}"
            )


@dataclass(frozen=True)
class Simulation:
    """Exact-simulation settings shared by the cases."""

    samples_per_period: int = 80
    periods: int = 200

    def check(self) -> None:
        if not 16 <= self.samples_per_period <= 4096 or self.samples_per_period % 4:
            raise ValueError("samples per period must be a multiple of 4 in [16, 4096]")
        if not 10 <= self.periods <= 1_000_000:
            raise ValueError("periods must be in [10, 1000000]")


@dataclass(frozen=True)
class CaseResult:
    """One row of the reproduction table; drifts in deg/hr, body axes."""

    case: str
    axis: str
    paper_deg_per_hr: float | None
    formula_deg_per_hr: float
    simulated_deg_per_hr: float
    note: str
    formula_vector: tuple[float, float, float]
    simulated_vector: tuple[float, float, float]
    flagged: bool

    def as_json(self) -> dict[str, Any]:
        """The six keys of ``flexobs paper --json``."""
        return {
            "case": self.case,
            "axis": self.axis,
            "paper_deg_per_hr": self.paper_deg_per_hr,
            "formula_deg_per_hr": self.formula_deg_per_hr,
            "simulated_deg_per_hr": self.simulated_deg_per_hr,
            "note": self.note,
        }


@dataclass(frozen=True)
class PaperCase(ABC):
    """A headline case of the paper: inputs, closed form, exact simulation set-up.

    Subclasses are frozen dataclasses whose fields are the user-facing inputs
    with the paper's values as defaults, range-checked by ``bounds``.
    """

    name: ClassVar[str]
    axis: ClassVar[str]
    paper_deg_per_hr: ClassVar[float]
    bounds: ClassVar[dict[str, Bound]]

    def validate(self) -> None:
        """Raise :class:`ValueError` naming the first input out of range."""
        for f in fields(self):
            bound = self.bounds.get(f.name)
            if bound is not None:
                bound.check(f.name, float(getattr(self, f.name)))

    def is_paper_default(self) -> bool:
        """Whether every input is the paper's."""
        return bool(self == type(self)())

    @abstractmethod
    def frequency_hz(self) -> float:
        """The vibration frequency, Hz."""

    @abstractmethod
    def motion(self) -> HarmonicMotion:
        """The true motion of the instrument block."""

    @abstractmethod
    def rates(self) -> tuple[RateFunction, RateFunction]:
        """Gyro outputs with flexure and without."""

    @abstractmethod
    def closed_form(self) -> FloatArray:
        """Closed-form drift, rad/s, body axes."""

    @abstractmethod
    def paper_notes(self, formula: float) -> list[str]:
        """Where the paper's figure or equations for this case are inconsistent."""

    def model_notes(self) -> list[str]:
        """Remarks on the closed form at the current inputs."""
        return []


@dataclass(frozen=True)
class SensorLevelCase(PaperCase):
    """Sensor level, eqs. (19)-(21): dither about a bent axis in a coning block.

    The paper's inputs: 400 Hz dither of 0.01 deg, coning of 0.01 deg at the
    dither frequency, a 100 arcsec bend and ``tau_0 = 0``. The bend points
    ``bend_direction_deg`` from x toward y.
    """

    name: ClassVar[str] = "sensor-level"
    axis: ClassVar[str] = "z"
    paper_deg_per_hr: ClassVar[float] = 0.002  # eq. (21)
    bounds: ClassVar[dict[str, Bound]] = {
        "dither_hz": Bound(1.0, 2000.0, "Hz", positive=True),
        "dither_amplitude_deg": Bound(0.0, 45.0, "deg", positive=True),
        "coning_deg": Bound(0.0, 10.0, "deg", positive=True),
        "gamma_arcsec": Bound(-3600.0, 3600.0, "arcsec"),
        "bend_direction_deg": Bound(-360.0, 360.0, "deg"),
        "tau0_deg": Bound(-360.0, 360.0, "deg"),
    }

    dither_hz: float = 400.0
    dither_amplitude_deg: float = 0.01
    coning_deg: float = 0.01
    gamma_arcsec: float = 100.0
    bend_direction_deg: float = 0.0
    tau0_deg: float = 0.0

    def frequency_hz(self) -> float:
        return self.dither_hz

    def _gamma(self) -> tuple[float, float]:
        g = self.gamma_arcsec * units.ARCSEC
        d = self.bend_direction_deg * units.DEG
        return g * math.cos(d), g * math.sin(d)

    def motion(self) -> HarmonicMotion:
        eps = self.coning_deg * units.DEG
        return HarmonicMotion.coning(eps, eps, self.dither_hz, phase=self.tau0_deg * units.DEG)

    def rates(self) -> tuple[RateFunction, RateFunction]:
        gx, gy = self._gamma()
        alpha = self.dither_amplitude_deg * units.DEG
        block = self.motion()
        bent = DitheredGyro(alpha, self.dither_hz, gx, gy)
        straight = DitheredGyro(alpha, self.dither_hz)
        return bent.rate(block), straight.rate(block)

    def closed_form(self, *, small_angle: bool = True) -> FloatArray:
        gx, gy = self._gamma()
        z = closed_forms.sensor_level_drift(
            self.dither_amplitude_deg * units.DEG,
            self.dither_hz,
            self.coning_deg * units.DEG,
            gx,
            gy,
            self.tau0_deg * units.DEG,
            small_angle=small_angle,
        )
        return np.array([0.0, 0.0, z])

    def paper_notes(self, formula: float) -> list[str]:
        return [
            f"eq. (20) gives {abs(formula) / self.paper_deg_per_hr:.2f}x the printed figure "
            "(nu = 2 pi 400 rad/s)",
            "eq. (20) sign flipped: eq. (17) is C_f^c, not C_c^f",
            "10 g x 2 arcsec/g is 20 arcsec, not 100",
        ]


@dataclass(frozen=True)
class ConstantAccelerationCase(PaperCase):
    """System level, constant acceleration, eq. (28) second term.

    Coning with a 5 deg/hr coning drift (at ``coning_hz``; the paper gives no
    frequency) and a flexure angle of 50 arcsec from a 10 g specific force
    along ``accel_axis`` (so ``beta = 5 arcsec/g`` on the two coefficients of
    that axis).
    """

    name: ClassVar[str] = "system-level-constant"
    axis: ClassVar[str] = "x"
    paper_deg_per_hr: ClassVar[float] = 0.0012
    bounds: ClassVar[dict[str, Bound]] = {
        "coning_drift_deg_per_hr": Bound(-1e5, 1e5, "deg/hr"),
        "coning_hz": Bound(0.1, 2000.0, "Hz", positive=True),
        "gamma_arcsec": Bound(-3600.0, 3600.0, "arcsec"),
        "accel_g": Bound(0.0, 100.0, "g", positive=True),
    }

    coning_drift_deg_per_hr: float = 5.0
    coning_hz: float = 60.0
    gamma_arcsec: float = 50.0
    accel_g: float = 10.0
    accel_axis: str = "z"

    def validate(self) -> None:
        super().validate()
        if self.accel_axis not in AXES:
            raise ValueError(f"accel_axis must be one of x, y, z, got {self.accel_axis!r}")
        eps = self._eps()
        if eps > 10.0 * units.DEG:
            raise ValueError(
                f"a coning drift of {self.coning_drift_deg_per_hr} deg/hr at {self.coning_hz} Hz "
                f"needs a cone angle of {eps / units.DEG:.1f} deg (more than 10 deg)"
            )

    def frequency_hz(self) -> float:
        return self.coning_hz

    def _eps(self) -> float:
        rate = self.coning_drift_deg_per_hr * units.DEG_PER_HR
        return closed_forms.coning_amplitude_for_rate(rate, self.coning_hz)

    def beta(self) -> FlexureCoefficients:
        value = self.gamma_arcsec / self.accel_g
        names = [f"beta_{self.accel_axis}{j}" for j in AXES if j != self.accel_axis]
        return FlexureCoefficients.from_arcsec_per_g({n: value for n in names})

    def motion(self) -> HarmonicMotion:
        eps = self._eps()
        f = np.zeros(3)
        f[AXES.index(self.accel_axis)] = self.accel_g * units.G0
        sign = 1.0 if self.coning_drift_deg_per_hr >= 0 else -1.0
        return HarmonicMotion.coning(eps, sign * eps, self.coning_hz, accel_mean=f)

    def rates(self) -> tuple[RateFunction, RateFunction]:
        m = self.motion()
        return flexed_triad_rate(m, self.beta()), flexed_triad_rate(m, FlexureCoefficients())

    def closed_form(self) -> FloatArray:
        return closed_forms.harmonic_flexure_drift(self.beta(), self.motion()).total

    def paper_notes(self, formula: float) -> list[str]:
        return ["'2 arcsec/g x 10 g' is 20 arcsec, not 50 (0.00048 deg/hr)"]

    def model_notes(self) -> list[str]:
        terms = closed_forms.harmonic_flexure_drift(self.beta(), self.motion())
        k = AXES.index(self.axis)
        gyro, nc = terms.gyro_output[k], terms.noncommutativity[k]
        if abs(nc) <= 1e-6 * abs(gyro):
            return [
                "eq. (28) is complete here; an acceleration across the cone axis adds "
                "a non-commutativity drift it misses (--constant-accel-axis x)"
            ]
        return [
            f"eq. (28) alone gives {gyro / units.DEG_PER_HR:.3g}, non-commutativity adds "
            f"{nc / units.DEG_PER_HR:.3g}"
        ]


@dataclass(frozen=True)
class SinusoidalAccelerationCase(PaperCase):
    """System level, sinusoidal acceleration at the coning frequency, eq. (30).

    2 g at 60 Hz on all three axes, ``beta_ij = 0.3 arcsec/g``, 100 arcsec
    coning and zero phase between linear and angular vibration.
    """

    name: ClassVar[str] = "system-level-sinusoidal"
    axis: ClassVar[str] = "x"
    paper_deg_per_hr: ClassVar[float] = 0.055
    bounds: ClassVar[dict[str, Bound]] = {
        "accel_g": Bound(0.0, 100.0, "g"),
        "vibration_hz": Bound(0.1, 2000.0, "Hz", positive=True),
        "beta_arcsec_per_g": Bound(-100.0, 100.0, "arcsec/g"),
        "cone_arcsec": Bound(0.0, 36000.0, "arcsec", positive=True),
        "phase_deg": Bound(-360.0, 360.0, "deg"),
    }

    accel_g: float = 2.0
    vibration_hz: float = 60.0
    beta_arcsec_per_g: float = 0.3
    cone_arcsec: float = 100.0
    phase_deg: float = 0.0

    def frequency_hz(self) -> float:
        return self.vibration_hz

    def beta(self) -> FlexureCoefficients:
        return FlexureCoefficients.uniform_arcsec_per_g(self.beta_arcsec_per_g)

    def motion(self) -> HarmonicMotion:
        eps = self.cone_arcsec * units.ARCSEC
        return HarmonicMotion.coning(
            eps,
            eps,
            self.vibration_hz,
            accel_amplitude=self.accel_g * units.G0,
            accel_phase=self.phase_deg * units.DEG,
        )

    def rates(self) -> tuple[RateFunction, RateFunction]:
        m = self.motion()
        return flexed_triad_rate(m, self.beta()), flexed_triad_rate(m, FlexureCoefficients())

    def closed_form(self) -> FloatArray:
        return closed_forms.harmonic_flexure_drift(self.beta(), self.motion()).total

    def paper_notes(self, formula: float) -> list[str]:
        return ["eq. (30) is negative on x at tau = 0; the paper quotes the magnitude"]


CASES: Final[tuple[type[PaperCase], ...]] = (
    SensorLevelCase,
    ConstantAccelerationCase,
    SinusoidalAccelerationCase,
)
CASE_NAMES: Final = tuple(c.name for c in CASES)


@dataclass(frozen=True)
class Simulated:
    """Both exact runs of a case: flexure on and off."""

    flexed: AttitudeErrorSeries
    unflexed: AttitudeErrorSeries
    drift: FloatArray
    """Flexure-on minus flexure-off drift, rad/s, body axes."""
    floor: FloatArray
    """Drift of the flexure-off run: the algorithm's own error, rad/s."""


def simulate(case: PaperCase, sim: Simulation = Simulation()) -> Simulated:
    """Run the exact simulation of ``case`` with flexure on and off."""
    sim.check()
    fs = case.frequency_hz() * sim.samples_per_period
    duration = sim.periods / case.frequency_hz()
    on, off = case.rates()
    motion = case.motion()
    a = integrate_against_truth(motion, on, SIMULATION_ALGORITHM, fs, duration)
    b = integrate_against_truth(motion, off, SIMULATION_ALGORITHM, fs, duration)
    d_on = drift_rate(a, case.frequency_hz())
    d_off = drift_rate(b, case.frequency_hz())
    return Simulated(a, b, d_on - d_off, d_off)


def evaluate(case: PaperCase, sim: Simulation = Simulation()) -> CaseResult:
    """One table row: closed form, exact simulation and the paper's figure."""
    case.validate()
    k = AXES.index(case.axis)
    formula = case.closed_form() / units.DEG_PER_HR
    simulated = simulate(case, sim).drift / units.DEG_PER_HR
    paper = case.paper_deg_per_hr if case.is_paper_default() else None
    notes = []
    flagged = False
    if paper is None:
        notes.append("inputs differ from the paper's")
    else:
        rel = abs(abs(formula[k]) - paper) / paper
        flagged = rel > FLAG_TOLERANCE
        notes.append(
            ("FLAG " if flagged else "") + f"paper {paper:g} vs formula "
            f"{abs(formula[k]):.3g} ({100 * rel:.0f}%)"
        )
        notes.extend(case.paper_notes(float(formula[k])))
    notes.extend(case.model_notes())
    return CaseResult(
        case=case.name,
        axis=case.axis,
        paper_deg_per_hr=paper,
        formula_deg_per_hr=float(formula[k]),
        simulated_deg_per_hr=float(simulated[k]),
        note="; ".join(notes),
        formula_vector=(float(formula[0]), float(formula[1]), float(formula[2])),
        simulated_vector=(float(simulated[0]), float(simulated[1]), float(simulated[2])),
        flagged=flagged,
    )


def with_inputs(case: PaperCase, **changes: Any) -> PaperCase:
    """A copy of ``case`` with some inputs changed and validated."""
    out = replace(case, **changes)
    out.validate()
    return out


def row_cells(r: CaseResult) -> tuple[str, str, str, str, str]:
    """Case, axis, the paper's figure, closed form and simulation, formatted (deg/hr)."""
    return (
        r.case,
        r.axis,
        "-" if r.paper_deg_per_hr is None else f"{r.paper_deg_per_hr:g}",
        f"{r.formula_deg_per_hr:.5g}",
        f"{r.simulated_deg_per_hr:.5g}",
    )


def format_table(rows: list[CaseResult]) -> str:
    """The reproduction table as aligned text."""
    head = ("case", "axis", "paper", "formula", "simulated")
    body = [row_cells(r) for r in rows]
    widths = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]

    def line(cells: tuple[str, ...]) -> str:
        return "  ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True))

    out = [line(head) + "  note", line(tuple("-" * w for w in widths)) + "  ----"]
    out += [line(b) + "  " + r.note for b, r in zip(body, rows, strict=True)]
    out.append("drift in deg/hr, body axes; formula: closed form, simulated: exact kinematics")
    return "\n".join(out)


@dataclass(frozen=True)
class Sweep:
    """Drift on a case's reported axis as one input varies; deg/hr."""

    field: str
    values: FloatArray
    formula: FloatArray
    simulated: FloatArray


def sweep(
    case: PaperCase,
    field_name: str,
    values: Any,
    sim: Simulation = Simulation(),
    *,
    exact_formula: bool = False,
) -> Sweep:
    """Closed form and exact simulation of ``case`` for each value of one input.

    ``exact_formula`` uses the closed form exact in the dither amplitude
    (sensor level only), to show what the small-angle form leaves out.
    """
    values = np.asarray(values, dtype=float)
    k = AXES.index(case.axis)
    formula, simulated = [], []
    for v in values:
        c = with_inputs(case, **{field_name: float(v)})
        if exact_formula and isinstance(c, SensorLevelCase):
            formula.append(c.closed_form(small_angle=False)[k] / units.DEG_PER_HR)
        else:
            formula.append(c.closed_form()[k] / units.DEG_PER_HR)
        simulated.append(simulate(c, sim).drift[k] / units.DEG_PER_HR)
    return Sweep(field_name, values, np.array(formula), np.array(simulated))


@dataclass(frozen=True)
class PaperStudy:
    """Everything the report shows: the table and the sweeps."""

    rows: list[CaseResult]
    runs: dict[str, Simulated]
    phase: dict[str, Sweep]
    frequency: dict[str, Sweep]
    validity: dict[str, Sweep]


def run_paper_study(sim: Simulation = Simulation(), *, points: int = 13) -> PaperStudy:
    """Evaluate the three cases and the phase, frequency and amplitude sweeps."""
    cases = [cls() for cls in CASES]
    rows = [evaluate(c, sim) for c in cases]
    runs = {c.name: simulate(c, sim) for c in cases}
    sensor, sinus = SensorLevelCase(), SinusoidalAccelerationCase()
    phases = np.linspace(0.0, 360.0, points)
    phase = {
        sinus.name: sweep(sinus, "phase_deg", phases, sim),
        sensor.name: sweep(sensor, "tau0_deg", phases, sim),
    }
    n_freq = max(4, points // 2)
    frequency = {
        sinus.name: sweep(sinus, "vibration_hz", np.linspace(10.0, 500.0, n_freq), sim),
        sensor.name: sweep(sensor, "dither_hz", np.linspace(100.0, 1000.0, n_freq), sim),
    }
    n_amp = max(4, points // 2)
    validity = {
        sinus.name: sweep(sinus, "cone_arcsec", np.geomspace(100.0, 36000.0, n_amp), sim),
        sensor.name: sweep(sensor, "dither_amplitude_deg", np.geomspace(0.01, 45.0, n_amp), sim),
        sensor.name + ":exact": sweep(
            sensor,
            "dither_amplitude_deg",
            np.geomspace(0.01, 45.0, n_amp),
            sim,
            exact_formula=True,
        ),
    }
    return PaperStudy(rows, runs, phase, frequency, validity)
