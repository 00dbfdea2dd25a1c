"""A Monte Carlo campaign from its specification to ``runs.csv``, ``summary.json`` and the report.

:func:`run_campaign` plans one task per (sweep point, run), hands them to the
engine (:mod:`flexobs.experiments.montecarlo.engine`), and, once every run is
committed, writes the tables from the committed records alone, so a resumed
campaign writes the same files as an uninterrupted one. ``docs/montecarlo.md``
describes the columns and keys.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any, Final

import numpy as np

from flexobs import __version__
from flexobs.atomic import write_text_atomic
from flexobs.experiments.montecarlo import stats
from flexobs.experiments.montecarlo.engine import Cluster, EngineError, Store, Task, execute
from flexobs.experiments.montecarlo.run import RunJob, execute_run, simulation_seed
from flexobs.experiments.montecarlo.spec import Campaign

KIND: Final = "flexobs-montecarlo"
RUNS_CSV: Final = "runs.csv"
SUMMARY_JSON: Final = "summary.json"
REPORT_HTML: Final = "report.html"

_LEADING: Final = ("point", "run", "seed", "estimator", "method", "status", "reason")


def run_key(point: int, run: int) -> str:
    return f"p{point:03d}-r{run:05d}"


def plan(campaign: Campaign, folder: Path) -> list[Task]:
    """One task per sweep point and run, in that order."""
    out = campaign.output
    data_dir = str((folder / "data").resolve()) if out.data else None
    results_dir = str((folder / "results").resolve()) if out.results else None
    tasks = []
    for point in campaign.points:
        estimators = campaign.point_estimators(point)
        overrides = campaign.point_scenario(point)
        duration = campaign.point_duration(point)
        for run in range(campaign.runs):
            key = run_key(point.index, run)
            job = RunJob(
                key=key,
                point=point.index,
                run=run,
                seed=campaign.seed,
                scenario_text=campaign.scenario_text,
                scenario_source=campaign.scenario_source,
                overrides=overrides,
                duration_s=duration,
                draws=campaign.draws,
                estimators=estimators,
                data_dir=data_dir,
                results_dir=results_dir,
            )
            seed = simulation_seed(campaign.seed, point.index, run)
            tasks.append(Task(key, job, {"point": point.index, "run": run, "seed": seed}))
    return tasks


def rows_of(campaign: Campaign, records: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows of ``runs.csv``: by sweep point, run and estimator, in that order."""
    rows = []
    for point in campaign.points:
        for run in range(campaign.runs):
            rec = records[run_key(point.index, run)]
            for e in campaign.estimators:
                row: dict[str, Any] = {"point": point.index}
                row.update(point.values)
                row.update(
                    run=run,
                    seed=rec["seed"],
                    estimator=e.name,
                    method=e.method,
                    status="failed",
                    reason=rec["reason"],
                )
                row.update({f"drawn.{k}": v for k, v in rec.get("drawn", {}).items()})
                got = rec["rows"].get(e.name)
                if got is not None:
                    row.update(got["row"])
                rows.append(row)
    return rows


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else repr(v))
    return str(v)


def runs_csv(campaign: Campaign, rows: list[dict[str, Any]]) -> str:
    """``runs.csv`` text: the leading columns, the swept keys, then every other column."""
    head = ["point", *campaign.sweep_keys, *_LEADING[1:]]
    seen = set(head)
    for r in rows:
        for k in r:
            if k not in seen:
                seen.add(k)
                head.append(k)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(head)
    for r in rows:
        w.writerow([_cell(r.get(k)) for k in head])
    return buf.getvalue()


def summary_of(campaign: Campaign, records: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """``summary.json``: counts, and per estimator and sweep point NEES, NIS and parameters."""
    keys = [run_key(p.index, r) for p in campaign.points for r in range(campaign.runs)]
    missing = [k for k in keys if k not in records]
    if missing:
        raise EngineError(f"{len(missing)} runs are not committed (first {missing[0]})")
    failed_runs = [records[k] for k in keys if records[k]["status"] != "ok"]
    entries = []
    for point in campaign.points:
        recs = [records[run_key(point.index, r)] for r in range(campaign.runs)]
        for e in campaign.estimators:
            entries.append(_estimator_summary(campaign, point.index, point.values, e, recs))
    return {
        "kind": KIND,
        "flexobs_version": __version__,
        "scenario": campaign.scenario,
        "seed": campaign.seed,
        "runs": len(keys),
        "completed": len(keys) - len(failed_runs),
        "failed": len(failed_runs),
        "failures": [
            {"key": k, "seed": records[k]["seed"], "reason": records[k]["reason"]}
            for k in keys
            if records[k]["status"] != "ok"
        ],
        "estimators": entries,
    }


def _estimator_summary(
    campaign: Campaign, point: int, values: dict[str, Any], e: Any, recs: list[dict[str, Any]]
) -> dict[str, Any]:
    ok = []
    failures = []
    for r, rec in enumerate(recs):
        got = rec["rows"].get(e.name)
        if got is not None and got["row"]["status"] == "ok":
            ok.append(got)
        else:
            reason = got["row"]["reason"] if got is not None else rec["reason"]
            failures.append({"run": r, "seed": rec["seed"], "reason": reason})
    series = [g["series"] for g in ok if "nees" in g["series"]]
    nees = stats.nees_summary(
        [np.asarray(s["nees"]) for s in series],
        np.asarray(series[0]["nees_t"]) if series else np.zeros(0),
        int(series[0]["nees_states"]) if series else 0,
    )
    states = stats.state_summary(
        [np.asarray(s["state_nmse"]) for s in series],
        series[0]["state_names"] if series else None,
    )
    beta_within = stats.beta_within_3sigma([np.asarray(s["beta_z"]) for s in series])
    blocks: dict[str, Any] = {}
    for b in series[0].get("block_nees", {}) if series else {}:
        got = [np.asarray(s["block_nees"][b]) for s in series if b in s.get("block_nees", {})]
        dof = int(series[0]["block_dof"][b])
        if len(got) == len(series) and dof:
            blocks[b] = stats.block_summary(got, dof)
    nis: dict[str, Any] = {}
    streams = sorted({s for g in ok for s in g["series"]["nis"]})
    for s in streams:
        nis[s] = stats.nis_summary([g["series"]["nis"][s] for g in ok if s in g["series"]["nis"]])
    parameters: dict[str, Any] = {}
    if ok:
        row0 = ok[0]["row"]
        for name in [k[: -len("_true")] for k in row0 if k.endswith("_true")]:
            have = [g["row"] for g in ok if f"{name}_true" in g["row"]]
            parameters[name] = stats.parameter_summary(
                np.array([h[name] for h in have]),
                np.array([h[f"{name}_sigma"] for h in have]),
                np.array([h[f"{name}_true"] for h in have]),
                bound=e.impl.covariance_is_bound,
            )
    rms = {}
    for k in sorted({k for g in ok for k in g["row"] if k.startswith("rms_")}):
        vals = [g["row"][k] for g in ok if k in g["row"]]
        rms[k] = float(np.mean(vals))
    drift = []
    windows = ok[0]["series"]["windows"] if ok else []
    for k, w in enumerate(windows):
        tilt = [
            g["row"][f"drift{k}_tilt_arcsec"] for g in ok if f"drift{k}_tilt_arcsec" in g["row"]
        ]
        head = [
            g["row"][f"drift{k}_heading_arcsec"]
            for g in ok
            if f"drift{k}_heading_arcsec" in g["row"]
        ]
        if tilt:
            drift.append(
                {
                    "window_s": w,
                    "rms_tilt_arcsec": float(np.sqrt(np.mean(np.square(tilt)))),
                    "rms_heading_arcsec": float(np.sqrt(np.mean(np.square(head)))),
                }
            )
    return {
        "estimator": e.name,
        "method": e.method,
        "point": point,
        "sweep": values,
        "runs": len(recs),
        "completed": len(ok),
        "failed": len(failures),
        "failures": failures,
        "consistent": stats.consistent(
            nees, len(failures), states=states, nis=nis, beta_within=beta_within
        ),
        "blocks_consistent": stats.blocks_consistent(blocks, len(failures)),
        "nees": nees,
        "blocks": blocks,
        "states": states,
        "nis": nis,
        "beta_within_3sigma": beta_within,
        "parameters": parameters,
        "rms": rms,
        "residual_drift": drift,
    }


def _finite(x: Any) -> Any:
    """JSON has no NaN or infinity: write them as null."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def summary_text(summary: dict[str, Any]) -> str:
    return json.dumps(_finite(summary), indent=1, allow_nan=False) + "\n"


def run_campaign(
    campaign: Campaign,
    folder: str | Path,
    cluster: Cluster,
    *,
    resume: bool = False,
    progress: bool = False,
    report: bool = True,
) -> dict[str, Any]:
    """Run (or finish) a campaign in ``folder``; returns the summary.

    Raises
    ------
    DataError
        ``folder`` holds another campaign, or this one without ``resume``.
    EngineError
        The cluster is unreachable or went away, or runs were lost with dying
        workers; what finished is committed, and ``resume`` goes on from there.
    """
    folder = Path(folder)
    store = Store(folder, KIND, campaign.digest())
    store.check(resume)
    tasks = plan(campaign, folder)
    extra = {
        "spec": campaign.source,
        "runs": campaign.runs,
        "seed": campaign.seed,
        "points": [p.values for p in campaign.points],
    }
    ex = execute(
        tasks,
        execute_run,
        store,
        cluster,
        manifest_extra=extra,
        progress=progress,
        desc="montecarlo",
    )
    if ex.lost:
        raise EngineError(
            f"{len(ex.lost)} runs lost with workers that died running them (first {ex.lost[0]});"
            " run again with --resume"
        )
    summary = summary_of(campaign, ex.records)
    rows = rows_of(campaign, ex.records)
    write_text_atomic(folder / RUNS_CSV, runs_csv(campaign, rows))
    write_text_atomic(folder / SUMMARY_JSON, summary_text(summary))
    if report:
        from flexobs.experiments.reports.montecarlo import write_report

        write_report(folder / REPORT_HTML, campaign, rows, summary)
    return summary
