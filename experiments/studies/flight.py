"""The main job's estimation study: simulate a flight, estimate beta, measure the drift left.

Simulate ``flight-vibration-outage`` (the ``flight-vibration`` mission with
GNSS outages), run the ESKF with RTS smoothing twice, without and with the
flexure states, and gather what the report shows
(:mod:`flexobs.experiments.reports.flight`): true beta against estimate and
sigma, the attitude error of both filters over time, and the attitude drift of
both during the free-inertial stretches of the outages.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.estimators.config import load_config
from flexobs.experiments.estimate import Estimate, estimate
from flexobs.experiments.results import write_result
from flexobs.models import units
from flexobs.models.flexure import BETA_NAMES

SCENARIO = "flight-vibration-outage"

FILTERS = {"plain": [], "flexure": ["beta"]}
"""The two filters compared: the classical 15 states, and 21 with the six beta."""


@dataclass
class Outage:
    """A GNSS outage and what each filter's attitude error did over it."""

    start: float
    end: float
    drift_arcsec: dict[str, list[float]]
    """Per filter: attitude error change (N, E, D) over the outage, arcsec."""


@dataclass
class FlightStudy:
    data: Path
    runs: dict[str, Estimate]
    outages: list[Outage]
    seconds: float
    phase_drift: dict[str, list[float]]
    """Per flight phase: the true flexure's drift of the x, y, z gyros, deg/hr."""


def phase_flexure_drift(path: Path) -> dict[str, list[float]]:
    """The drift the true flexure causes in each flight phase, from the data set's samples.

    Per phase, the mean rectified products ``<f_i w_i>`` (each sample's ``dv_i dtheta_i / h``,
    the measured form of ``Phi``) times the true ``B``: ``drift_j = sum_i beta_ij <f_i w_i>``
    (eqs. 25-26), deg/hr.
    """
    from flexobs.datasets.h5io import open_dataset
    from flexobs.models.flexure import FlexureCoefficients

    with open_dataset(path) as src:
        info = src.info
        h = 1.0 / info.imu_rate_hz
        tp = info.truth_parameters
        B = FlexureCoefficients(**{n: float(tp.get(f"flexure_{n}", 0.0)) for n in BETA_NAMES})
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
    M = B.matrix()
    return {
        name: list((sums[name] / spans[name]) @ M / units.DEG_PER_HR)
        for name in info.phases
        if spans[name] > 0
    }


def _outages(text: str) -> list[tuple[float, float]]:
    scn = sc.parse(text, SCENARIO)
    return [] if scn.gnss is None else [(float(a), float(b)) for a, b in scn.gnss.outages_s]


def run_flight_study(
    folder: Path,
    *,
    duration: float | None = None,
    seed: int | None = None,
    log: Callable[[str], None] = print,
) -> FlightStudy:
    """Simulate and estimate; the data set and both result files go into ``folder``."""
    import time

    start = time.perf_counter()
    folder.mkdir(parents=True, exist_ok=True)
    scn, text = sc.load(SCENARIO)
    sim = sm.prepare(scn, text, seed=seed, duration=duration)
    data = folder / "flight.h5"
    log(f"simulating {SCENARIO} ({sim.duration:.0f} s at {scn.imu.rate_hz:g} Hz) into {data}")
    sm.run(sim, data)
    runs: dict[str, Estimate] = {}
    for name, states in FILTERS.items():
        log(f"estimating with the {name} filter ({15 + 6 * bool(states)} states, RTS)")
        config = load_config(None, {"filter.states": states})
        runs[name] = estimate(data, config, smooth=True)
        write_result(folder / f"result-{name}.h5", runs[name].file)
    outages = []
    for a, b in _outages(text):
        if b > sim.duration:
            continue
        drift = {}
        for name, est in runs.items():
            e = est.file.errors["nav"]
            i, j = np.searchsorted(e["t"], [a, b])
            j = min(j, e["t"].size - 1)
            drift[name] = list((e["attitude"][j] - e["attitude"][i]) / units.ARCSEC)
        outages.append(Outage(a, b, drift))
    drift = phase_flexure_drift(data)
    return FlightStudy(data, runs, outages, time.perf_counter() - start, drift)


def beta_table(study: FlightStudy) -> list[dict[str, Any]]:
    """True beta, smoothed estimate and sigma of the flexure filter, arcsec/g."""
    params = study.runs["flexure"].summary["parameters"]
    return [
        {
            "name": n,
            "true": params[n].get("true"),
            "estimate": params[n]["value"],
            "sigma": params[n]["sigma"],
        }
        for n in BETA_NAMES
    ]
