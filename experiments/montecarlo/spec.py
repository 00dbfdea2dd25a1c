"""Campaign specifications: what a Monte Carlo campaign simulates, draws, sweeps and estimates.

A specification is a TOML file (``docs/montecarlo.md`` describes every key),
checked on load like the scenarios: an unknown key, a wrong type, an empty
sweep, zero runs, an unknown estimator method end in one
:class:`~flexobs.errors.DataError` line naming the file and the key.
Everything is checked before anything is written, including that every
override, drawn key and swept key makes a valid scenario or estimator
configuration.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from flexobs.datasets import scenario as sc
from flexobs.errors import DataError
from flexobs.experiments.montecarlo.methods import METHODS, Method, method_named
from flexobs.models.flexure import BETA_NAMES
from flexobs.tomlconfig import read_toml, validate

Finite = Annotated[float, Field(allow_inf_nan=False)]
NonNeg = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]

FLEXURE_TABLE = "imu.flexure_arcsec_per_g"
"""A drawn key that stands for the six flexure coefficients, each drawn on its own."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Draw(_Model):
    """Scenario values drawn per run from a stated distribution.

    ``normal``: ``mean + sigma * N(0, 1)``; ``uniform``: in ``[low, high)``.
    Each key is drawn on its own, in the order given;
    ``imu.flexure_arcsec_per_g`` draws the six coefficients.
    """

    keys: Annotated[list[str], Field(min_length=1)]
    distribution: Literal["normal", "uniform"]
    mean: Finite = 0.0
    sigma: NonNeg | None = None
    low: Finite | None = None
    high: Finite | None = None

    @model_validator(mode="after")
    def _parameters(self) -> Draw:
        if self.distribution == "normal":
            if self.sigma is None:
                raise ValueError("a normal draw needs sigma")
            if self.low is not None or self.high is not None:
                raise ValueError("a normal draw takes mean and sigma, not low and high")
        else:
            if self.low is None or self.high is None:
                raise ValueError("a uniform draw needs low and high")
            if self.high <= self.low:
                raise ValueError("high must be above low")
            if self.sigma is not None:
                raise ValueError("a uniform draw takes low and high, not sigma")
        return self

    def expanded_keys(self) -> list[str]:
        out: list[str] = []
        for k in self.keys:
            out += [f"{FLEXURE_TABLE}.{b}" for b in BETA_NAMES] if k == FLEXURE_TABLE else [k]
        return out

    def sample(self, rng: np.random.Generator, n: int) -> list[float]:
        """``n`` values, drawn in order."""
        if self.distribution == "normal":
            assert self.sigma is not None
            return [float(x) for x in self.mean + self.sigma * rng.standard_normal(n)]
        assert self.low is not None and self.high is not None
        return [float(x) for x in rng.uniform(self.low, self.high, n)]


class Output(_Model):
    """What each run writes besides its summary (off by default: a campaign stays small)."""

    data: bool = False
    """Keep each run's simulated data set in ``DIR/data/``."""
    results: bool = False
    """Write each estimator's full result file in ``DIR/results/``."""


class _Spec(_Model):
    scenario: str
    set: dict[str, Any] = Field(default_factory=dict)
    duration_s: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] | None = None
    runs: Annotated[int, Field(ge=1)] | None = None
    seed: Annotated[int, Field(ge=0)] | None = None
    draw: list[Draw] = Field(default_factory=list)
    sweep: dict[str, Any] | None = None
    estimator: Annotated[list[dict[str, Any]], Field(min_length=1)]
    output: Output = Output()


@dataclass(frozen=True)
class EstimatorPlan:
    """One estimator of the campaign: its name, method and validated options."""

    name: str
    method: str
    options: Any

    @property
    def impl(self) -> Method:
        return METHODS[self.method]


@dataclass(frozen=True)
class SweepPoint:
    """One point of the sweep grid: its index and the values of the swept keys."""

    index: int
    values: dict[str, Any]

    def label(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.values.items()) or "all"


@dataclass(frozen=True)
class Campaign:
    """A validated campaign: everything the runner needs, nothing read again later."""

    source: str
    scenario: str
    scenario_text: str
    scenario_source: str
    overrides: dict[str, Any]
    duration_s: float | None
    runs: int
    seed: int
    draws: tuple[Draw, ...]
    sweep_keys: tuple[str, ...]
    points: tuple[SweepPoint, ...]
    estimators: tuple[EstimatorPlan, ...]
    output: Output

    def digest(self) -> str:
        """Identity of the campaign's content, without the number of runs (which may grow)."""
        blob = json.dumps(
            {
                "scenario": self.scenario_text,
                "overrides": self.overrides,
                "duration_s": self.duration_s,
                "seed": self.seed,
                "draws": [d.model_dump() for d in self.draws],
                "points": [p.values for p in self.points],
                "estimators": [
                    [e.name, e.method, e.options.model_dump(mode="json")] for e in self.estimators
                ],
                "output": self.output.model_dump(),
            },
            sort_keys=True,
            default=str,
        )
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def point_scenario(self, point: SweepPoint) -> dict[str, Any]:
        """Scenario overrides of a sweep point (the spec's ``set`` with the swept keys on top)."""
        out = dict(self.overrides)
        for k, v in point.values.items():
            if k.startswith("scenario."):
                out[k[len("scenario.") :]] = v
        return out

    def point_duration(self, point: SweepPoint) -> float | None:
        return point.values.get("duration_s", self.duration_s)

    def point_estimators(self, point: SweepPoint) -> tuple[EstimatorPlan, ...]:
        """The estimators with the swept estimator keys of a point applied."""
        out = []
        for e in self.estimators:
            prefix = f"estimator.{e.name}."
            mine = {k[len(prefix) :]: v for k, v in point.values.items() if k.startswith(prefix)}
            out.append(
                e if not mine else EstimatorPlan(e.name, e.method, e.impl.vary(e.options, mine))
            )
        return tuple(out)


def flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested TOML tables as dotted keys (``a.b = 1`` and ``"a.b" = 1`` read the same)."""
    out: dict[str, Any] = {}
    for k, v in data.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _prefixed(exc: DataError, source: str, prefix: str) -> DataError:
    field = prefix if not exc.field else f"{prefix}.{exc.field}"
    return DataError(exc.problem, file=source, field=field, row=exc.row)


def _check_scenario(
    text: str, scn_source: str, overrides: dict[str, Any], source: str, where: str
) -> sc.Scenario:
    """The scenario with ``overrides``; a problem names the spec key ``where``."""
    try:
        return sc.parse(text, scn_source, dict(overrides))
    except DataError as exc:
        key = exc.field or ""
        raise DataError(
            f"{exc.problem}" + (f" (scenario key {key})" if key else ""),
            file=source,
            field=where,
        ) from None


@dataclass(frozen=True)
class _Scenario:
    """The campaign's scenario: its text, where it came from, the spec's overrides."""

    name: str
    text: str
    source: str
    overrides: dict[str, Any]
    base: sc.Scenario

    def check(self, extra: dict[str, Any], spec_source: str, where: str) -> sc.Scenario:
        return _check_scenario(
            self.text, self.source, {**self.overrides, **extra}, spec_source, where
        )


def _scenario(spec: _Spec, folder: Path, source: str) -> _Scenario:
    """A built-in name, or a file relative to the spec; with the spec's ``set``."""
    name = spec.scenario
    path = Path(name)
    if not path.is_absolute() and (path.suffix == ".toml" or (folder / name).exists()):
        path = folder / path
    try:
        if path.suffix == ".toml" or path.exists():
            scn_source, text = str(path), path.read_text(encoding="utf-8")
        else:
            scn_source, text = f"{name} (built-in)", sc.builtin_text(name)
    except OSError as exc:
        raise DataError(
            f"{path}: {exc.strerror or 'cannot read'}", file=source, field="scenario"
        ) from None
    except DataError as exc:
        raise DataError(exc.problem, file=source, field="scenario") from None
    overrides = flatten(spec.set)
    base = _check_scenario(text, scn_source, overrides, source, "set")
    if spec.duration_s is not None and spec.duration_s > base.duration_s:
        raise DataError(
            f"{spec.duration_s:g} s is longer than the scenario's {base.duration_s:g} s",
            file=source,
            field="duration_s",
        )
    return _Scenario(name, text, scn_source, overrides, base)


def _estimators(spec: _Spec, folder: Path, source: str) -> tuple[EstimatorPlan, ...]:
    """The method of each ``[[estimator]]`` from the registry, its options by its own model."""
    plans: list[EstimatorPlan] = []
    for i, raw in enumerate(spec.estimator):
        where = f"estimator[{i}]"
        est_name = raw.get("name")
        if not isinstance(est_name, str) or not est_name:
            raise DataError(
                "missing key" if est_name is None else "must be a non-empty string",
                file=source,
                field=f"{where}.name",
            )
        if any(c in est_name for c in "/\\,\n") or est_name.startswith("."):
            raise DataError(
                "must not hold '/', '\\', ',' or start with '.'", file=source, field=f"{where}.name"
            )
        if est_name in {e.name for e in plans}:
            raise DataError(
                f"estimator {est_name!r} is named twice", file=source, field=f"{where}.name"
            )
        if "method" not in raw:
            raise DataError("missing key", file=source, field=f"{where}.method")
        try:
            impl = method_named(raw["method"])
        except DataError as exc:
            raise DataError(exc.problem, file=source, field=f"{where}.method") from None
        body = {k: v for k, v in raw.items() if k not in ("name", "method")}
        try:
            options = impl.options(body, folder)
        except DataError as exc:
            raise _prefixed(exc, source, where) from None
        plans.append(EstimatorPlan(est_name, impl.name, options))
    return tuple(plans)


def _check_draws(spec: _Spec, scn: _Scenario, source: str) -> None:
    """Every drawn key must make a valid scenario with a drawn value in it."""
    for i, d in enumerate(spec.draw):
        value = d.mean if d.distribution == "normal" else d.low
        scn.check({k: value for k in d.expanded_keys()}, source, f"draw[{i}].keys")


def _check_swept(
    key: str, values: list[Any], scn: _Scenario, plans: tuple[EstimatorPlan, ...], source: str
) -> None:
    """Every value of a swept key must make a valid scenario or estimator."""
    where = f"sweep.{key}"
    if key == "duration_s":
        top = scn.base.duration_s
        for v in values:
            if not isinstance(v, int | float) or not 0 < v <= top:
                raise DataError(f"value {v!r} is outside (0, {top:g}] s", file=source, field=where)
    elif key.startswith("scenario."):
        for v in values:
            scn.check({key[len("scenario.") :]: v}, source, where)
    elif key.startswith("estimator."):
        est_name, _, rest = key[len("estimator.") :].partition(".")
        plan = next((e for e in plans if e.name == est_name), None)
        if plan is None or not rest:
            names = ", ".join(sorted(e.name for e in plans))
            raise DataError(
                f"expected estimator.NAME.KEY with NAME one of {names}", file=source, field=where
            )
        for v in values:
            try:
                plan.impl.vary(plan.options, {rest: v})
            except DataError as exc:
                raise DataError(f"value {v!r}: {exc.problem}", file=source, field=where) from None
    else:
        raise DataError(
            "expected scenario.KEY, estimator.NAME.KEY or duration_s", file=source, field=where
        )


def _sweep(
    spec: _Spec, scn: _Scenario, plans: tuple[EstimatorPlan, ...], source: str
) -> tuple[tuple[str, ...], tuple[SweepPoint, ...]]:
    """The swept keys and the points of their grid (the product, in the order written)."""
    keys: list[str] = []
    grids: list[list[Any]] = []
    if spec.sweep is not None:
        flat = flatten(spec.sweep)
        if not flat:
            raise DataError(
                "empty sweep (give a key and its values, or drop [sweep])",
                file=source,
                field="sweep",
            )
        for k, values in flat.items():
            if not isinstance(values, list) or not values:
                raise DataError(
                    "must be a non-empty list of values", file=source, field=f"sweep.{k}"
                )
            _check_swept(k, values, scn, plans, source)
            keys.append(k)
            grids.append(values)
    points = tuple(
        SweepPoint(i, dict(zip(keys, combo, strict=True)))
        for i, combo in enumerate(itertools.product(*grids))
    )
    return tuple(keys), points


def load_campaign(
    path: str | Path,
    *,
    runs: int | None = None,
    seed: int | None = None,
) -> Campaign:
    """Read and check a campaign specification; ``runs`` and ``seed`` override the spec's.

    Raises
    ------
    DataError
        One line naming the file and the key of the first problem.
    """
    p = Path(path)
    source = str(p)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise DataError(exc.strerror or "cannot read", file=p) from None
    try:
        spec = validate(_Spec, read_toml(text, source), source)
    except DataError as exc:
        # pydantic's own prefix of a model check's message says nothing to a user
        raise DataError(
            exc.problem.removeprefix("Value error, "), file=source, field=exc.field
        ) from None
    if runs is not None and runs < 1:
        raise DataError("must be at least 1", field="--runs")
    if seed is not None and seed < 0:
        raise DataError("must not be negative", field="--seed")
    n_runs = runs if runs is not None else spec.runs
    if n_runs is None:
        raise DataError(
            "missing key (give it in the spec or with --runs)", file=source, field="runs"
        )
    root_seed = seed if seed is not None else spec.seed
    if root_seed is None:
        raise DataError(
            "missing key (give it in the spec or with --seed)", file=source, field="seed"
        )
    scn = _scenario(spec, p.parent, source)
    plans = _estimators(spec, p.parent, source)
    _check_draws(spec, scn, source)
    sweep_keys, points = _sweep(spec, scn, plans, source)
    return Campaign(
        source=source,
        scenario=scn.name,
        scenario_text=scn.text,
        scenario_source=scn.source,
        overrides=scn.overrides,
        duration_s=spec.duration_s,
        runs=n_runs,
        seed=root_seed,
        draws=tuple(spec.draw),
        sweep_keys=sweep_keys,
        points=points,
        estimators=plans,
        output=spec.output,
    )
