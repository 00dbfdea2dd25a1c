"""The main job's estimation study: simulate a flight, estimate beta, measure the drift left.

Simulate ``flight-vibration-outage`` (the ``flight-vibration`` mission with
GNSS outages) and answer the project's question on it:

- *what the flight makes observable*: the observability analysis of the flexure
  filter's result (:mod:`flexobs.experiments.reports.observability`): each
  coefficient's and each combination's sigma ratio and class, and the flight
  phase that removed most of its variance;
- *how much drift remains*: the drift analysis of :mod:`flexobs.experiments.drift`
  over the GNSS outages: the plain filter (the grade's default states without
  beta), the flexure filter (the default, with the six beta) and the oracle (the
  plain filter's states, the true beta fixed), each
  with RTS smoothing, with the flexure part of each drift from the sensed
  regressors and the residual the flexure filter predicts;
- *the second opinion*: the GTSAM batch smoother on the same data set with the
  flexure filter's states, side by side with the filter: beta with sigma, attitude error,
  the residual flexure drift its calibration would leave over the outages.

The report is :mod:`flexobs.experiments.reports.flight`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.estimators.config import load_config
from flexobs.experiments.drift import (
    DriftStudy,
    analyse_drift,
    predicted_covariance,
    run_beta,
    run_states,
    with_states,
)
from flexobs.experiments.estimate import Estimate, estimate
from flexobs.experiments.results import read_result, write_result
from flexobs.models import units
from flexobs.models.flexure import BETA_NAMES

SCENARIO = "flight-vibration-outage"

FILTERS = ("plain", "flexure", "oracle")
"""The filters compared: the grade's default states without beta; the default with the six
beta; the plain filter's states with the true beta compensated (the oracle)."""

SMOOTHER = "gtsam"
"""The second estimator: the GTSAM batch smoother with the flexure filter's states."""


@dataclass
class Outage:
    """A GNSS outage and what each estimator's attitude error did over it."""

    start: float
    end: float
    drift_arcsec: dict[str, list[float]]
    """Per estimator: attitude error change (N, E, D) over the outage, arcsec."""


@dataclass
class FlightStudy:
    data: Path
    runs: dict[str, Estimate]
    """The filters (:data:`FILTERS`), each with RTS smoothing."""
    outages: list[Outage]
    seconds: float
    phase_drift: dict[str, list[float]]
    """Per flight phase: the true flexure's drift of the x, y, z gyros, deg/hr."""
    drift: DriftStudy | None = None
    """The drift analysis over the outages (:func:`flexobs.experiments.drift.analyse_drift`)."""
    smoother: Estimate | None = None
    """The GTSAM batch smoother, where this installation has GTSAM."""
    observability: dict[str, Any] = field(default_factory=dict)
    """The observability report of the flexure filter's result."""
    seconds_by_step: dict[str, float] = field(default_factory=dict)
    phase_products: dict[str, list[float]] = field(default_factory=dict)
    """Per flight phase: the mean rectified products ``<f_i w_i>``, m/s^2 rad/s."""


def phase_flexure_drift(
    path: Path, products: dict[str, list[float]] | None = None
) -> dict[str, list[float]]:
    """The drift the true flexure causes in each flight phase, from the data set's samples.

    Per phase, the mean rectified products ``<f_i w_i>`` (:func:`phase_products`) times the
    true ``B``: ``drift_j = sum_i beta_ij <f_i w_i>`` (eqs. 25-26), deg/hr. ``products``
    saves the pass over the samples where they are known.
    """
    from flexobs.datasets.h5io import open_dataset
    from flexobs.models.flexure import FlexureCoefficients

    with open_dataset(path) as src:
        tp = src.info.truth_parameters
    B = FlexureCoefficients(**{n: float(tp.get(f"flexure_{n}", 0.0)) for n in BETA_NAMES})
    M = B.matrix()
    return {
        name: list(np.asarray(p) @ M / units.DEG_PER_HR)
        for name, p in (products if products is not None else phase_products(path)).items()
    }


def phase_products(path: Path) -> dict[str, list[float]]:
    """Per flight phase, the mean rectified products ``<f_i w_i>`` (m/s^2 rad/s, x, y, z).

    Each sample's ``dv_i dtheta_i / h^2``, the measured form of ``Phi`` per unit time.
    """
    from flexobs.datasets.h5io import open_dataset

    with open_dataset(path) as src:
        info = src.info
        h = 1.0 / info.imu_rate_hz
        windows = [(name, float(a), float(b)) for name, w in info.phases.items() for a, b in w]
        sums = {name: np.zeros(3) for name in info.phases}
        spans = {name: 0.0 for name in info.phases}
        for chunk in src.iter_imu():
            prod = chunk.dv * chunk.dtheta / h
            for name, a, b in windows:
                sel = (chunk.t > a) & (chunk.t <= b)
                if sel.any():
                    sums[name] += prod[sel].sum(axis=0)
                    spans[name] += h * np.count_nonzero(sel)
    return {name: list(sums[name] / spans[name]) for name in info.phases if spans[name] > 0}


def _outages(text: str) -> list[tuple[float, float]]:
    scn = sc.parse(text, SCENARIO)
    return [] if scn.gnss is None else [(float(a), float(b)) for a, b in scn.gnss.outages_s]


def _attitude_change(est: Estimate, a: float, b: float) -> list[float]:
    e = est.file.errors["nav"]
    i, j = np.searchsorted(e["t"], [a, b])
    j = min(j, e["t"].size - 1)
    return list((e["attitude"][j] - e["attitude"][i]) / units.ARCSEC)


def _has_gtsam() -> bool:
    from flexobs.experiments.api import methods

    return SMOOTHER in methods()


def run_flight_study(
    folder: Path,
    *,
    duration: float | None = None,
    seed: int | None = None,
    smoother: bool = True,
    log: Callable[[str], None] = print,
) -> FlightStudy:
    """Simulate and estimate; the data set and the result files go into ``folder``.

    ``smoother=False`` (or an installation without GTSAM) leaves the smoother out.
    """
    import time

    start = time.perf_counter()
    steps: dict[str, float] = {}
    folder.mkdir(parents=True, exist_ok=True)
    scn, text = sc.load(SCENARIO)
    sim = sm.prepare(scn, text, seed=seed, duration=duration)
    data = folder / "flight.h5"
    log(f"simulating {SCENARIO} ({sim.duration:.0f} s at {scn.imu.rate_hz:g} Hz) into {data}")
    sm.run(sim, data)
    steps["simulation"] = time.perf_counter() - start
    windows = [(a, b) for a, b in _outages(text) if b <= sim.duration]
    config = load_config(None)
    log("estimating with the plain, flexure and oracle filters (ESKF + RTS)")
    t = time.perf_counter()
    drift: DriftStudy | None = None
    if windows:
        drift = analyse_drift(data, config, outages=windows, smooth=True)
        runs = drift.runs
    else:  # a flight cut before its first outage: no drift to measure, no oracle needed
        from flexobs.datasets.h5io import open_dataset

        with open_dataset(data) as src:
            flexure_states, plain_states = run_states(config, src.info.sensor_model)
        runs = {
            name: estimate(data, with_states(config, states, []), smooth=True)
            for name, states in (("plain", plain_states), ("flexure", flexure_states))
        }
    steps["filters"] = time.perf_counter() - t
    for name, est in runs.items():
        write_result(folder / f"result-{name}.h5", est.file)
    gtsam_run = None
    if smoother and _has_gtsam():
        log("estimating with the GTSAM batch smoother (the flexure filter's states)")
        t = time.perf_counter()
        gtsam_run = estimate(data, config, method=SMOOTHER)
        steps["smoother"] = time.perf_counter() - t
        write_result(folder / f"result-{SMOOTHER}.h5", gtsam_run.file)
    estimators = {**runs, **({SMOOTHER: gtsam_run} if gtsam_run is not None else {})}
    outages = [
        Outage(a, b, {name: _attitude_change(est, a, b) for name, est in estimators.items()})
        for a, b in windows
    ]
    t = time.perf_counter()
    from flexobs.experiments.reports import observability as rep

    path = folder / "result-flexure.h5"
    observability = rep.analyse(read_result(path), path)
    steps["observability"] = time.perf_counter() - t
    products = phase_products(data)
    phase = phase_flexure_drift(data, products)
    return FlightStudy(
        data,
        runs,
        outages,
        time.perf_counter() - start,
        phase,
        drift,
        gtsam_run,
        observability,
        steps,
        products,
    )


def beta_table(study: FlightStudy) -> list[dict[str, Any]]:
    """True beta, smoothed estimate and sigma of the flexure filter (and the smoother), arcsec/g."""
    params = study.runs["flexure"].summary["parameters"]
    smoother = None if study.smoother is None else study.smoother.summary["parameters"]
    rows = []
    for n in BETA_NAMES:
        row: dict[str, Any] = {
            "name": n,
            "true": params[n].get("true"),
            "estimate": params[n]["value"],
            "sigma": params[n]["sigma"],
        }
        if smoother is not None:
            row["smoother_estimate"] = smoother[n]["value"]
            row["smoother_sigma"] = smoother[n]["sigma"]
        rows.append(row)
    return rows


def _rms(x: list[np.ndarray]) -> float:
    return float(np.sqrt(np.mean(np.square(np.concatenate(x))))) if x else math.nan


def drift_summary(study: FlightStudy) -> dict[str, Any]:
    """The flexure drift over the outages, per estimator, deg/hr.

    Per outage and axis (N, E, D): ``uncorrected`` (``J beta_true``), each filter's
    ``flexure`` part left (``J (beta_true - beta_hat)``) and measured ``drift`` rate, the
    flexure filter's and the smoother's ``predicted_sigma`` (``sqrt diag J P_beta J^T``), and
    the smoother's flexure part left with its calibration. ``rms`` gathers each over every
    outage and axis.
    """
    d = study.drift
    if d is None or not d.windows:
        return {"outages": [], "rms": {}}
    per = []
    acc: dict[str, list[np.ndarray]] = {}

    def put(key: str, v: np.ndarray) -> list[float]:
        acc.setdefault(key, []).append(np.asarray(v) / units.DEG_PER_HR)
        return [float(x) / units.DEG_PER_HR for x in v]

    for w in d.windows:
        item: dict[str, Any] = {"start_s": w.start, "end_s": w.end}
        if w.uncorrected is not None:
            item["uncorrected"] = put("uncorrected", w.uncorrected)
        for name in d.runs:
            if name in w.rate:
                item[f"{name}_drift"] = put(f"{name}_drift", w.rate[name])
            if name in w.flexure:
                item[f"{name}_flexure"] = put(f"{name}_flexure", w.flexure[name])
            if name in w.predicted:
                sig = np.sqrt(np.maximum(np.diag(w.predicted[name]), 0.0))
                item[f"{name}_predicted_sigma"] = put(f"{name}_predicted_sigma", sig)
        if study.smoother is not None and d.beta_true is not None:
            got = run_beta(study.smoother, w.start)
            if got is not None:
                beta_hat, P = got
                item[f"{SMOOTHER}_flexure"] = put(
                    f"{SMOOTHER}_flexure", w.regressor @ (d.beta_true - beta_hat)
                )
                sig = np.sqrt(np.maximum(np.diag(predicted_covariance(w.regressor, P)), 0.0))
                item[f"{SMOOTHER}_predicted_sigma"] = put(f"{SMOOTHER}_predicted_sigma", sig)
        per.append(item)
    return {"outages": per, "rms": {k: _rms(v) for k, v in acc.items()}}


def where_learned(report: dict[str, Any]) -> dict[str, tuple[str, float]]:
    """Per coefficient: the segment (flight phase) that removed most of its variance, and that
    fraction of the prior variance."""
    out: dict[str, tuple[str, float]] = {}
    for name in report["coefficients"]:
        best = max(report["segments"], key=lambda s: s["coefficients"][name])
        out[name] = (str(best["name"]), float(best["coefficients"][name]))
    return out


def findings(study: FlightStudy) -> list[str]:
    """The study's answer in plain words, with its numbers (what the report says first)."""
    obs = study.observability
    lines = []
    classes: dict[str, list[str]] = {}
    for name, c in obs["coefficients"].items():
        classes.setdefault(c["class"], []).append(f"{name} ({c['ratio']:.2f})")
    for cls in ("observable", "weak", "unobservable"):
        if cls in classes:
            lines.append(f"{cls.capitalize()} (posterior/prior sigma): {', '.join(classes[cls])}.")
    best = obs["directions"][0]
    worst = obs["directions"][-1]
    lines.append(
        f"Best-known combination: {best['combination']} at {best['ratio']:.2f} of its prior "
        f"({best['class']}); worst: {worst['combination']} at {worst['ratio']:.2f} "
        f"({worst['class']})."
    )
    learned = where_learned(obs)
    useful = {n: v for n, v in learned.items() if v[1] >= 0.05}
    if useful:
        lines.append(
            "Where the information came from: "
            + "; ".join(
                f"{n} from {p} ({f:.2f} of its prior variance)" for n, (p, f) in useful.items()
            )
            + "."
        )
    quiet = [n for n, v in learned.items() if v[1] < 0.05]
    if quiet:
        lines.append(
            f"No flight phase removed as much as 0.05 of the prior variance of {', '.join(quiet)}."
        )
    ratios = [p[0] / p[1] for p in study.phase_products.values() if abs(p[1]) > 1e-12]
    if ratios:
        lines.append(
            "Why: the rectified products <f_x w_x> / <f_y w_y> stay between "
            f"{min(ratios):+.2f} and {max(ratios):+.2f} in every flight phase (the isolator's "
            "mount), so the z gyro's error beta_xz <f_x w_x> + beta_yz <f_y w_y> shows only "
            "beta_xz - beta_yz and never their sum; beta_zx and beta_zy enter the x and y "
            "gyros through <f_z w_z>, which stays small but in turns (gravity times the yaw "
            "rate)."
        )
    summary = drift_summary(study)
    s = summary["rms"]
    if "uncorrected" in s and "flexure_flexure" in s:
        frac = s["flexure_flexure"] / s["uncorrected"] if s["uncorrected"] > 0 else math.nan
        text = (
            f"Flexure drift over the outages (RMS over outages and axes): {s['uncorrected']:.5f} "
            f"deg/hr uncorrected; {s['flexure_flexure']:.5f} deg/hr left after the filter's "
            f"correction ({frac:.2f} of uncorrected; predicted {s['flexure_predicted_sigma']:.5f})"
        )
        if f"{SMOOTHER}_flexure" in s:
            text += f"; {s[f'{SMOOTHER}_flexure']:.5f} deg/hr with the smoother's calibration"
        lines.append(text + "; none with the true beta (the oracle).")
    worse, z = [], []
    for o in summary["outages"]:
        if "flexure_flexure" not in o or "flexure_predicted_sigma" not in o:
            continue
        for k, axis in enumerate("NED"):
            left, u = o["flexure_flexure"][k], o["uncorrected"][k]
            if abs(left) > abs(u):
                worse.append(f"{o['start_s']:.0f}-{o['end_s']:.0f} s {axis}")
                z.append(abs(left) / o["flexure_predicted_sigma"][k])
    if worse:
        lines.append(
            "Where a weakly known beta meets a regressor along its weak direction, the "
            f"correction leaves more flexure drift than none: {', '.join(worse)} (at most "
            f"{max(z):.2f} of the predicted sigma there)."
        )
    if all(f"{n}_drift" in s for n in FILTERS):
        lines.append(
            "Measured attitude drift rate over the outages (RMS): "
            + ", ".join(f"{n} filter {s[f'{n}_drift']:.5f}" for n in FILTERS)
            + " deg/hr: the flexure part is "
            + (
                "smaller than the rest of the drift (gyro noise and bias), so the three differ "
                "little"
                if s.get("uncorrected", 0.0) < 0.5 * s["plain_drift"]
                else "a large part of the drift"
            )
            + "."
        )
    return lines
