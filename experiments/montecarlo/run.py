"""One Monte Carlo run, as a worker executes it: draw, simulate, estimate, summarize.

Every random number of a run comes from ``SeedSequence(campaign_seed,
spawn_key=(point, run, purpose))``: the data set's seed (the simulator derives
all its streams from it), the drawn scenario values, and the initial error
of the estimators (the same standard normals for every estimator of the run,
scaled by each one's initial 1-sigma). So a run's numbers depend only on the
campaign seed, the sweep point and the run index, never on the worker, the
order or the number of workers. The data set lives in a temporary folder of
the worker unless the campaign asks to keep it; the worker returns a small
JSON-able record.
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np

from flexobs.atomic import atomic_path
from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.experiments.montecarlo.methods import METHODS, Outcome
from flexobs.experiments.montecarlo.spec import Draw, EstimatorPlan
from flexobs.models import units

# spawn keys of a run's random streams
SIMULATION: Final = 0
DRAWS: Final = 1
INITIAL_ERROR: Final = 2


def run_sequence(seed: int, point: int, run: int, purpose: int) -> np.random.SeedSequence:
    """The seed sequence of one purpose of one run."""
    return np.random.SeedSequence(seed, spawn_key=(point, run, purpose))


def simulation_seed(seed: int, point: int, run: int) -> int:
    """The data set's seed of a run (what ``flexobs simulate --seed`` takes)."""
    return int(run_sequence(seed, point, run, SIMULATION).generate_state(1)[0])


def draw_values(seed: int, point: int, run: int, draws: tuple[Draw, ...]) -> dict[str, float]:
    """The drawn scenario values of a run, by scenario key, in the spec's order."""
    rng = np.random.default_rng(run_sequence(seed, point, run, DRAWS))
    out: dict[str, float] = {}
    for d in draws:
        keys = d.expanded_keys()
        out.update(zip(keys, d.sample(rng, len(keys)), strict=True))
    return out


@dataclass(frozen=True)
class RunJob:
    """Everything a worker needs for one run (small: no data crosses the network)."""

    key: str
    point: int
    run: int
    seed: int
    scenario_text: str
    scenario_source: str
    overrides: dict[str, Any]
    duration_s: float | None
    draws: tuple[Draw, ...]
    estimators: tuple[EstimatorPlan, ...]
    data_dir: str | None
    results_dir: str | None


def free_inertial_windows(
    scn: sc.Scenario, outages: tuple[tuple[float, float], ...], span: float
) -> list[tuple[float, float]]:
    """GNSS outages of the scenario and aiding outages of the estimator inside ``span``."""
    gnss = [] if scn.gnss is None else [(float(a), float(b)) for a, b in scn.gnss.outages_s]
    return sorted({w for w in [*gnss, *outages] if w[1] <= span})


def _drift(o: Outcome, windows: list[tuple[float, float]]) -> dict[str, float]:
    """Attitude error change over each window: tilt (N, E) and heading (D), arcsec."""
    out: dict[str, float] = {}
    t, att = o.errors_t, o.attitude_errors
    for k, (a, b) in enumerate(windows):
        if t.size < 2 or a < t[0] or b > t[-1]:
            continue
        i, j = np.searchsorted(t, [a, b])
        j = min(int(j), t.size - 1)
        d = (att[j] - att[int(i)]) / units.ARCSEC
        out[f"drift{k}_tilt_arcsec"] = float(math.hypot(d[0], d[1]))
        out[f"drift{k}_heading_arcsec"] = float(d[2])
    return out


def summarize(
    o: Outcome, windows: list[tuple[float, float]]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """An estimator's row of ``runs.csv`` and its series (NEES per epoch, NIS sums)."""
    row: dict[str, Any] = {"status": o.status, "reason": o.reason}
    for name, p in o.parameters.items():
        row[name] = p["value"]
        row[f"{name}_sigma"] = p["sigma"]
        if "true" in p:
            row[f"{name}_true"] = p["true"]
    series: dict[str, Any] = {"nis": {}, "windows": [list(w) for w in windows]}
    if o.nees.size:
        row["nees_mean"] = float(np.mean(o.nees))
        row["nees_states"] = o.nees_states
        series["nees_t"] = o.nees_t.tolist()
        series["nees"] = o.nees.tolist()
        series["nees_states"] = o.nees_states
        series["state_nmse"] = o.state_nmse.tolist()
        series["state_names"] = list(o.state_names)
        series["state_mean_z"] = o.state_mean_z.tolist()
        series["final_z"] = o.final_z.tolist()
        series["beta_z"] = o.beta_z.tolist()
        series["block_nees"] = {k: v.tolist() for k, v in o.block_nees.items()}
        series["block_dof"] = {k: len(o.block_states[k]) for k in o.block_nees}
    for stream in sorted(o.nis):
        values, dim = o.nis[stream]
        if values.size:
            row[f"nis_{stream}_mean"] = float(np.mean(values))
            row[f"nis_{stream}_dof"] = dim
            row[f"nis_{stream}_count"] = int(values.size)
            series["nis"][stream] = {
                "sum": float(np.sum(values)),
                "count": int(values.size),
                "dof": dim,
            }
    row.update({k: float(v) for k, v in sorted(o.metrics.items())})
    row.update({f"rms_residual_{k}": v for k, v in sorted(o.residual_rms.items())})
    row.update(_drift(o, windows))
    return row, series


def one_line(exc: BaseException) -> str:
    """An exception as one line: its message, else its type."""
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def execute_run(job: RunJob) -> dict[str, Any]:
    """Run one job; a failure anywhere is recorded with its reason, never raised.

    The record's ``seconds`` (the run's time in its worker) goes into the committed run
    file and the manifest, never into ``runs.csv`` or ``summary.json``.
    """
    start = time.perf_counter()
    record = _execute(job)
    record["seconds"] = time.perf_counter() - start
    return record


def _execute(job: RunJob) -> dict[str, Any]:
    sim_seed = simulation_seed(job.seed, job.point, job.run)
    record: dict[str, Any] = {"seed": sim_seed, "status": "ok", "reason": "", "rows": {}}
    try:
        drawn = draw_values(job.seed, job.point, job.run, job.draws)
        record["drawn"] = drawn
        scn = sc.parse(job.scenario_text, job.scenario_source, {**job.overrides, **drawn})
        sim = sm.prepare(scn, job.scenario_text, seed=sim_seed, duration=job.duration_s)
    except Exception as exc:  # a run that cannot start is recorded, not raised
        record.update(status="failed", reason=f"simulation: {one_line(exc)}")
        return record
    z = np.random.default_rng(run_sequence(job.seed, job.point, job.run, INITIAL_ERROR))
    initial_error = z.standard_normal(9)
    with tempfile.TemporaryDirectory(prefix="flexobs-run-") as tmp:
        data = Path(tmp) / f"{job.key}.h5"

        def clean(reason: str) -> str:
            # a reason names the run's data set, not the worker's temporary folder
            return reason.replace(f"{tmp}{os.sep}", "")

        try:
            sm.run(sim, data)
        except Exception as exc:
            record.update(status="failed", reason=clean(f"simulation: {one_line(exc)}"))
            return record
        for plan in job.estimators:
            result_path = None
            if job.results_dir is not None:
                result_path = Path(job.results_dir) / f"{job.key}-{plan.name}.h5"
            started = time.perf_counter()
            try:
                o = METHODS[plan.method].run(plan.options, data, initial_error, result_path)
            except Exception as exc:
                o = Outcome("failed", one_line(exc))
            seconds = time.perf_counter() - started
            o.reason = clean(o.reason)
            windows = free_inertial_windows(scn, o.outages_s, sim.duration)
            row, series = summarize(o, windows)
            record["rows"][plan.name] = {"row": row, "series": series, "seconds": seconds}
            if o.status != "ok":
                record["status"] = "failed"
                record["reason"] = record["reason"] or f"{plan.name}: {o.reason}"
        if job.data_dir is not None:
            with atomic_path(Path(job.data_dir) / f"{job.key}.h5") as keep:
                keep.write_bytes(data.read_bytes())
    return record
