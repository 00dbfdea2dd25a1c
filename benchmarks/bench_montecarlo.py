"""The Monte Carlo engine: parallel efficiency, overhead per run, memory per worker.

Runs of 60 s of ``shaker-sine-dwell`` at 2 kHz (simulate, then the ESKF with
RTS smoothing), one thread per worker process.

- Parallel efficiency: the wall time of a campaign on one local worker over
  twice that on two, both clusters warmed by one run first (worker start-up,
  the compiled kernels loaded from their cache) and timed to the committed
  runs; start-up is reported on its own.
- Overhead per run: the campaign on one warmed worker (scheduling, transfer,
  committing the record of each run) against the same runs executed one after
  the other in this process, as a fraction of a run's time.
- Memory: the peak resident memory of a worker process after a campaign of 2
  runs and after one of 8 (each on a fresh cluster): bounded by one run's
  need, it does not grow with the campaign.
"""

from __future__ import annotations

import logging
import resource
import statistics
import tempfile
import time
from pathlib import Path

from benchmarks.common import Figure
from flexobs.experiments.montecarlo import Campaign, Cluster, load_campaign, run_campaign
from flexobs.experiments.montecarlo.campaign import plan
from flexobs.experiments.montecarlo.run import execute_run

SPEC = """
scenario = "shaker-sine-dwell"
duration_s = 60
runs = {runs}
seed = {seed}

[[estimator]]
name = "eskf-rts"
method = "eskf"
smooth = true
"""
RUNS = 8


def _worker_peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _campaign(folder: Path, runs: int, seed: int) -> Campaign:
    spec = folder / f"spec-{runs}-{seed}.toml"
    spec.write_text(SPEC.format(runs=runs, seed=seed), encoding="utf-8")
    return load_campaign(spec)


def _timed_on(n_workers: int, folder: Path) -> tuple[float, float, list[float]]:
    """Start-up + warm-up time, campaign time of RUNS runs, and the workers' peak memory."""
    from distributed import Client, LocalCluster

    t0 = time.perf_counter()
    with (
        LocalCluster(
            n_workers=n_workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        ) as local,
        Client(local) as client,
    ):
        cluster = Cluster(scheduler=local.scheduler_address)
        # one run per worker: imports and the compiled kernels' cache
        run_campaign(
            _campaign(folder, n_workers, 99), folder / f"warm{n_workers}", cluster, report=False
        )
        startup = time.perf_counter() - t0
        t = time.perf_counter()
        run_campaign(_campaign(folder, RUNS, 1), folder / f"w{n_workers}", cluster, report=False)
        wall = time.perf_counter() - t
        peaks = list(client.run(_worker_peak_mib).values())
    return startup, wall, peaks


def _peak_after(runs: int, folder: Path) -> float:
    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=1,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        ) as local,
        Client(local) as client,
    ):
        run_campaign(
            _campaign(folder, runs, 5),
            folder / f"mem{runs}",
            Cluster(scheduler=local.scheduler_address),
            report=False,
        )
        return max(client.run(_worker_peak_mib).values())


def run() -> list[Figure]:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        c = _campaign(folder, RUNS, 1)
        tasks = plan(c, folder / "serial")
        execute_run(tasks[0].payload)  # warm this process
        serial = []
        for task in tasks:
            t = time.perf_counter()
            execute_run(task.payload)
            serial.append(time.perf_counter() - t)
        per_run = statistics.median(serial)
        start1, wall1, _ = _timed_on(1, folder)
        start2, wall2, peaks2 = _timed_on(2, folder)
        mem2 = _peak_after(2, folder)
        mem8 = _peak_after(8, folder)
    efficiency = wall1 / (2.0 * wall2)
    overhead = (wall1 - sum(serial)) / sum(serial)
    return [
        Figure(
            "one run (60 s at 2 kHz, ESKF + RTS), in process",
            per_run,
            "s",
            note=f"median of {RUNS}",
        ),
        Figure(
            f"campaign of {RUNS} runs, 1 local worker",
            wall1,
            "s",
            note=f"after {start1:.1f} s of start-up and warm-up",
        ),
        Figure(
            f"campaign of {RUNS} runs, 2 local workers",
            wall2,
            "s",
            note=f"after {start2:.1f} s of start-up and warm-up",
        ),
        Figure(
            "parallel efficiency, 2 workers against 1",
            100.0 * efficiency,
            "%",
            note="target >= 90%; the machine's other load counts against it",
        ),
        Figure(
            "overhead per run (scheduling, transfer, commit)",
            100.0 * overhead,
            "%",
            note="1 worker against the same runs in process; target <= 5%",
        ),
        Figure("worker peak memory, campaign of 2 runs", mem2, "MiB"),
        Figure(
            "worker peak memory, campaign of 8 runs",
            mem8,
            "MiB",
            baseline="2 runs",
            ratio=mem8 / mem2,
            note=f"2-worker cluster: {max(peaks2):.0f} MiB",
        ),
    ]
