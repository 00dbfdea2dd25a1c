"""Batch estimation: one estimator over many data sets, on the Monte Carlo engine.

Each data set is one task of :mod:`flexobs.experiments.montecarlo.engine` (local
workers or an existing Dask cluster), committed as it finishes, so ``resume``
does only what is missing. A data set that cannot be read, or whose estimate
fails, is recorded with its one-line reason; the others go on. ``batch.csv``
holds one row per data set in the order of the sorted paths, with no run
times (they go in ``summary.json``), so the table of the same inputs is the
same from run to run and on any number of workers.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np

from flexobs import __version__
from flexobs.atomic import write_text_atomic
from flexobs.errors import DataError
from flexobs.experiments.montecarlo.engine import Cluster, EngineError, Store, Task, execute
from flexobs.experiments.montecarlo.methods import METHODS, method_named
from flexobs.experiments.montecarlo.run import one_line

KIND: Final = "flexobs-batch"
BATCH_CSV: Final = "batch.csv"
SUMMARY_JSON: Final = "summary.json"


def data_files(inputs: list[Path]) -> list[Path]:
    """The data sets named: files as given, folders by their ``*.h5``; sorted, no repeats."""
    out: set[Path] = set()
    for p in inputs:
        if p.is_dir():
            found = sorted(p.glob("*.h5"))
            if not found:
                raise DataError("holds no .h5 data sets", file=p)
            out.update(f.resolve() for f in found)
        elif p.exists():
            out.add(p.resolve())
        else:
            raise DataError("no such file or folder", file=p)
    return sorted(out)


def _key(path: Path) -> str:
    digest = hashlib.sha1(os.fsencode(path)).hexdigest()[:8]
    return f"{path.stem}-{digest}"


@dataclass(frozen=True)
class BatchJob:
    """One data set to estimate."""

    path: str
    method: str
    options: Any
    result_path: str


def estimate_one(job: BatchJob) -> dict[str, Any]:
    """Estimate one data set; every failure is recorded with its reason, never raised."""
    start = time.perf_counter()
    record: dict[str, Any] = {"status": "failed", "reason": "", "row": {}}
    try:
        o = METHODS[job.method].run(job.options, Path(job.path), np.zeros(9), Path(job.result_path))
    except Exception as exc:  # an unreadable file or a failed estimate is a row, not a crash
        record["reason"] = one_line(exc)
    else:
        row: dict[str, Any] = {}
        for name, p in o.parameters.items():
            row[name] = p["value"]
            row[f"{name}_sigma"] = p["sigma"]
        row.update({f"rms_residual_{k}": v for k, v in sorted(o.residual_rms.items())})
        record.update(status=o.status, reason=o.reason, row=row)
    record["seconds"] = time.perf_counter() - start
    return record


def _cell(v: Any) -> str:
    if v is None:
        return ""
    return repr(v) if isinstance(v, float) else str(v)


def batch_csv(files: list[Path], records: dict[str, dict[str, Any]]) -> str:
    """``batch.csv``: ``file``, ``status``, ``reason``, then every parameter and residual."""
    head = ["file", "status", "reason"]
    seen = set(head)
    for f in files:
        for k in records[_key(f)]["row"]:
            if k not in seen:
                seen.add(k)
                head.append(k)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(head)
    for f in files:
        r = records[_key(f)]
        cells = {"file": str(f), "status": r["status"], "reason": r["reason"], **r["row"]}
        w.writerow([_cell(cells.get(k)) for k in head])
    return buf.getvalue()


def run_batch(
    inputs: list[Path],
    folder: str | Path,
    cluster: Cluster,
    *,
    method: str = "eskf",
    table: dict[str, Any] | None = None,
    resume: bool = False,
    progress: bool = False,
) -> dict[str, Any]:
    """Estimate every data set of ``inputs`` (files or folders) into ``folder``.

    ``table`` holds the method's options as in a campaign's ``[[estimator]]`` table (for
    the ESKF: ``smooth``, ``config``, ``set``); the initial state is what the
    configuration says (no drawn error: these are real logs). Returns the summary.
    """
    try:
        impl = method_named(method)
    except DataError as exc:
        raise DataError(exc.problem, field="method") from None
    opts = {"initial_error": "none", **(table or {})} if method == "eskf" else dict(table or {})
    options = impl.options(opts, Path.cwd())
    files = data_files(inputs)
    folder = Path(folder)
    digest = hashlib.sha256(
        json.dumps([method, options.model_dump(mode="json")], sort_keys=True).encode()
    ).hexdigest()[:16]
    store = Store(folder, KIND, digest)
    store.check(resume)
    stems = Counter(f.stem for f in files)
    results = (folder / "results").resolve()
    tasks = []
    for f in files:
        name = f.stem if stems[f.stem] == 1 else _key(f)
        job = BatchJob(str(f), method, options, str(results / f"{name}.h5"))
        tasks.append(Task(_key(f), job, {"file": str(f)}))
    start = time.perf_counter()
    ex = execute(
        tasks,
        estimate_one,
        store,
        cluster,
        manifest_extra={"method": method},
        progress=progress,
        desc="batch",
    )
    if ex.lost:
        raise EngineError(
            f"{len(ex.lost)} data sets lost with workers that died running them; run again "
            "with --resume"
        )
    records = ex.records
    write_text_atomic(folder / BATCH_CSV, batch_csv(files, records))
    failed = [f for f in files if records[_key(f)]["status"] != "ok"]
    summary = {
        "kind": KIND,
        "flexobs_version": __version__,
        "method": method,
        "files": len(files),
        "ok": len(files) - len(failed),
        "failed": len(failed),
        "failures": [{"file": str(f), "reason": records[_key(f)]["reason"]} for f in failed],
        "seconds": {str(f): records[_key(f)]["seconds"] for f in files},
        "wall_seconds": time.perf_counter() - start,
    }
    write_text_atomic(folder / SUMMARY_JSON, json.dumps(summary, indent=1) + "\n")
    return summary
