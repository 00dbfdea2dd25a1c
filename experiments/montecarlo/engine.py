"""The execution engine of campaigns and batches: Dask tasks, committed one by one.

A job is a list of :class:`Task` (a key, a small picklable payload and what
the manifest records about it) and one top-level function that a worker
applies to a payload and that returns a small JSON-able record with
``status`` (``"ok"`` or ``"failed"``) and ``reason``; the function records
its own failures instead of raising.

The tasks run on Dask distributed: an embedded local cluster of worker
processes (one thread each), or an existing cluster given by its scheduler
address, with the same code. Each finished task is committed at once in its
own file, ``DIR/runs/KEY.json``, written atomically, and a manifest
``DIR/manifest.json`` lists every task with its status (rewritten at most
every few seconds and at the end). Durability is on disk: after a kill of the
command, a worker or the scheduler, :func:`execute` with ``resume`` runs only
the tasks whose committed files are missing or do not validate (other job,
other code version). A worker that dies costs the task it held, which Dask
runs again elsewhere; a task that kills its workers repeatedly is left
uncommitted and reported, so a later resume tries it again.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import sys
import time
import uuid
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from flexobs import __version__
from flexobs.atomic import write_text_atomic
from flexobs.errors import DataError

CONNECT_TIMEOUT_S: Final = 10.0
"""How long to wait for a scheduler given by address before reporting it unreachable."""

MANIFEST: Final = "manifest.json"
RUNS: Final = "runs"
MANIFEST_INTERVAL_S: Final = 5.0

_WORKER_ENV: Final = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
"""One thread per worker process: the workers are the parallelism."""


class EngineError(Exception):
    """The job could not go on (scheduler lost, workers unusable): one line, exit status 2."""


@dataclass(frozen=True)
class Task:
    """One unit of work: ``key`` names its committed file; ``meta`` goes into the manifest."""

    key: str
    payload: Any
    meta: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Cluster:
    """Where the tasks run: ``scheduler`` address, else a local cluster of ``workers``."""

    workers: int | None = None
    scheduler: str | None = None
    timeout_s: float = CONNECT_TIMEOUT_S

    def describe(self) -> str:
        if self.scheduler:
            return f"scheduler {self.scheduler}"
        return f"{self.local_workers()} local worker{'s' * (self.local_workers() != 1)}"

    def local_workers(self) -> int:
        return self.workers if self.workers is not None else max(1, os.cpu_count() or 1)


class Store:
    """The committed records of a job in ``folder`` (``runs/KEY.json`` and the manifest)."""

    def __init__(self, folder: Path, kind: str, digest: str) -> None:
        self.folder = Path(folder)
        self.kind, self.digest = kind, digest
        self._manifest_written = 0.0

    @property
    def manifest_path(self) -> Path:
        return self.folder / MANIFEST

    def check(self, resume: bool) -> None:
        """Refuse a folder that holds another job (or this one, without ``resume``)."""
        m = self.manifest_path
        if not m.exists():
            if self.folder.exists() and not self.folder.is_dir():
                raise DataError("is not a folder", file=self.folder)
            return
        try:
            old = json.loads(m.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            raise DataError("unreadable manifest; choose another folder", file=m) from None
        if old.get("kind") != self.kind:
            raise DataError(f"holds a {old.get('kind')!r}, not a {self.kind!r}", file=self.folder)
        if not resume:
            raise DataError(
                "already holds a campaign; add --resume to finish it, or choose another folder",
                file=self.folder,
            )
        if old.get("digest") != self.digest:
            raise DataError(
                "was started from a different specification; choose another folder",
                file=self.folder,
            )

    def load(self, keys: Sequence[str]) -> dict[str, dict[str, Any]]:
        """Committed records of ``keys`` that validate (this job, this code version)."""
        out: dict[str, dict[str, Any]] = {}
        folder = self.folder / RUNS
        if not folder.is_dir():
            return out
        for key in keys:
            p = folder / f"{key}.json"
            try:
                doc = json.loads(p.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue
            if (
                isinstance(doc, dict)
                and doc.get("key") == key
                and doc.get("digest") == self.digest
                and doc.get("code_version") == __version__
                and isinstance(doc.get("record"), dict)
                and doc["record"].get("status") in ("ok", "failed")
            ):
                out[key] = doc["record"]
        return out

    def commit(self, task: Task, record: dict[str, Any]) -> None:
        doc = {
            "key": task.key,
            "digest": self.digest,
            "code_version": __version__,
            **task.meta,
            "record": record,
        }
        write_text_atomic(self.folder / RUNS / f"{task.key}.json", json.dumps(doc) + "\n")

    def write_manifest(
        self,
        tasks: Sequence[Task],
        done: dict[str, dict[str, Any]],
        extra: dict[str, Any],
        *,
        force: bool = True,
    ) -> None:
        now = time.monotonic()
        if not force and now - self._manifest_written < MANIFEST_INTERVAL_S:
            return
        self._manifest_written = now
        rows = []
        for t in tasks:
            rec = done.get(t.key)
            row: dict[str, Any] = {"key": t.key, **t.meta}
            row["status"] = "pending" if rec is None else rec["status"]
            if rec is not None and rec.get("reason"):
                row["reason"] = rec["reason"]
            if rec is not None and "seconds" in rec:
                row["seconds"] = rec["seconds"]
            rows.append(row)
        doc = {
            "kind": self.kind,
            "digest": self.digest,
            "code_version": __version__,
            **extra,
            "tasks": rows,
        }
        write_text_atomic(self.manifest_path, json.dumps(doc, indent=1) + "\n")


@contextlib.contextmanager
def _quiet(prefix: str = "distributed") -> Iterator[None]:
    """Dask's own client-side log (tracebacks of lost connections) off: the engine reports."""
    import distributed  # noqa: F401  (configures its loggers, which we then quiet)

    names = [
        n for n in logging.root.manager.loggerDict if n == prefix or n.startswith(prefix + ".")
    ]
    loggers = [logging.getLogger(n) for n in [prefix, *names]]
    levels = [log.level for log in loggers]
    for log in loggers:
        log.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for log, level in zip(loggers, levels, strict=True):
            log.setLevel(level)


@contextlib.contextmanager
def connect(cluster: Cluster) -> Iterator[Any]:
    """A Dask client of the cluster; an unreachable scheduler is one :class:`EngineError`."""
    with _quiet():
        yield from _connect(cluster)


def _connect(cluster: Cluster) -> Iterator[Any]:
    from distributed import Client, LocalCluster

    if cluster.scheduler:
        try:
            client = Client(cluster.scheduler, timeout=cluster.timeout_s, set_as_default=False)
        except Exception as exc:
            raise EngineError(
                f"--scheduler {cluster.scheduler}: no scheduler answered within "
                f"{cluster.timeout_s:g} s ({type(exc).__name__})"
            ) from None
        try:
            yield client
        finally:
            client.close()
        return
    n = cluster.local_workers()
    with warnings.catch_warnings():
        # its HTTP server moves to a free port when the usual one is taken: nothing to report
        warnings.filterwarnings("ignore", message="Port .* is already in use", category=UserWarning)
        local = LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
            env=_WORKER_ENV,
        )
    client = Client(local, set_as_default=False)
    try:
        yield client
    finally:
        client.close()
        local.close()


@dataclass
class Execution:
    """What :func:`execute` did: the records by key, and the tasks it could not finish."""

    records: dict[str, dict[str, Any]]
    lost: list[str]
    ran: int
    seconds: float


def execute(
    tasks: Sequence[Task],
    fn: Callable[[Any], dict[str, Any]],
    store: Store,
    cluster: Cluster,
    *,
    manifest_extra: dict[str, Any] | None = None,
    progress: bool = False,
    desc: str = "runs",
) -> Execution:
    """Run the tasks not yet committed in ``store``; commit each as it finishes.

    Returns every committed record (earlier ones included). Raises
    :class:`EngineError` when the cluster goes away; what finished is kept.
    """
    start = time.perf_counter()
    extra = manifest_extra or {}
    keys = [t.key for t in tasks]
    if len(set(keys)) != len(keys):
        raise ValueError("task keys must be unique")
    done = store.load(keys)
    todo = [t for t in tasks if t.key not in done]
    lost: list[str] = []
    if not todo:
        store.write_manifest(tasks, done, extra)
        return Execution(done, lost, 0, time.perf_counter() - start)
    failed = sum(1 for r in done.values() if r["status"] != "ok")
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), initial=len(done), unit="run", desc=desc, file=sys.stderr)
        bar.set_postfix(failed=failed, refresh=False)
    try:
        with connect(cluster) as client:
            # nothing is written before the cluster answers
            store.write_manifest(tasks, done, extra)
            from distributed import as_completed
            from distributed.client import FutureCancelledError
            from distributed.scheduler import KilledWorker

            tag = uuid.uuid4().hex[:8]
            futures = {
                client.submit(fn, t.payload, key=f"flexobs-{t.key}-{tag}", pure=False): t
                for t in todo
            }
            for fut in as_completed(list(futures), loop=client.loop):
                t = futures.pop(fut)
                try:
                    record = fut.result()
                except KilledWorker:
                    lost.append(t.key)
                    continue
                except FutureCancelledError:
                    raise EngineError(
                        f"lost the cluster ({cluster.describe()}) with {len(futures) + 1} runs "
                        "left; what finished is kept: run again with --resume"
                    ) from None
                except Exception as exc:
                    raise EngineError(
                        f"a worker could not run {t.key}: {type(exc).__name__}: "
                        f"{' '.join(str(exc).split())}"
                    ) from None
                finally:
                    fut.release()
                store.commit(t, record)
                done[t.key] = record
                if record["status"] != "ok":
                    failed += 1
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(failed=failed, refresh=False)
                store.write_manifest(tasks, done, extra, force=False)
    finally:
        if bar is not None:
            bar.close()
        if store.manifest_path.exists():
            with contextlib.suppress(OSError):
                store.write_manifest(tasks, done, extra)
    return Execution(done, lost, len(todo) - len(lost), time.perf_counter() - start)
