"""The Monte Carlo engine: parallel efficiency, overhead per run, memory per worker.

Runs of 60 s of ``shaker-sine-dwell`` at 2 kHz (simulate, then the ESKF with
RTS smoothing), one thread per worker process, on local clusters warmed by
one run per worker first (worker start-up and the compiled kernels loaded
from their cache; reported on their own).

- Parallel efficiency: the wall time of a campaign on one worker over twice
  that on two.
- Overhead per run: a campaign's wall time against the time its runs spent in
  their workers (each run times itself), as a fraction of a run's time:
  scheduling, transfer and committing each run's record. Both are measured
  over the same minutes, so the machine's other load cancels; the workers'
  busy fraction on two workers is the same figure for the parallel case.
- Memory: the peak resident memory of a worker process after a campaign of 2
  runs and after one of 8 (each on a fresh cluster): bounded by one run's
  need, it does not grow with the campaign.
"""

from __future__ import annotations

import json
import logging
import os
import resource
import tempfile
import time
from pathlib import Path

from benchmarks.common import Figure
from flexobs.experiments.montecarlo import Campaign, Cluster, load_campaign, run_campaign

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


def _in_worker_seconds(folder: Path) -> float:
    manifest = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
    return float(sum(t["seconds"] for t in manifest["tasks"]))


def _timed_on(n_workers: int, folder: Path) -> tuple[float, float, float]:
    """Start-up + warm-up, campaign wall time of RUNS runs, the runs' time in the workers."""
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
        Client(local),
    ):
        cluster = Cluster(scheduler=local.scheduler_address)
        warm = _campaign(folder, n_workers, 99)
        run_campaign(warm, folder / f"warm{n_workers}", cluster, report=False)
        startup = time.perf_counter() - t0
        t = time.perf_counter()
        out = folder / f"w{n_workers}"
        run_campaign(_campaign(folder, RUNS, 1), out, cluster, report=False)
        wall = time.perf_counter() - t
    return startup, wall, _in_worker_seconds(out)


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
        cluster = Cluster(scheduler=local.scheduler_address)
        run_campaign(_campaign(folder, runs, 5), folder / f"mem{runs}", cluster, report=False)
        return max(client.run(_worker_peak_mib).values())


def run() -> list[Figure]:
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        start1, wall1, busy1 = _timed_on(1, folder)
        start2, wall2, busy2 = _timed_on(2, folder)
        mem2 = _peak_after(2, folder)
        mem8 = _peak_after(8, folder)
    load = max(load, os.getloadavg()[0])
    return [
        Figure(
            f"campaign of {RUNS} runs, 1 local worker",
            wall1,
            "s",
            note=f"{busy1 / RUNS:.1f} s per run in the worker; start-up and warm-up {start1:.0f} s",
        ),
        Figure(
            f"campaign of {RUNS} runs, 2 local workers",
            wall2,
            "s",
            note=f"{busy2 / RUNS:.1f} s per run in the workers; start-up, warm-up {start2:.0f} s",
        ),
        Figure(
            "parallel efficiency, 2 workers against 1",
            100.0 * wall1 / (2.0 * wall2),
            "%",
            note=f"target >= 90%; a run took {busy2 / busy1:.2f}x as long on 2 workers as on 1 "
            f"(load average up to {load:.1f} on {os.cpu_count()} cores)",
        ),
        Figure(
            "overhead per run, 1 worker (scheduling, transfer, commit)",
            100.0 * (wall1 - busy1) / busy1,
            "%",
            note="campaign wall time against the runs' time in the worker; target <= 5%",
        ),
        Figure(
            "overhead per run, 2 workers",
            100.0 * (2.0 * wall2 - busy2) / busy2,
            "%",
            note="twice the wall time against the runs' time in the workers",
        ),
        Figure("worker peak memory, campaign of 2 runs", mem2, "MiB"),
        Figure(
            "worker peak memory, campaign of 8 runs",
            mem8,
            "MiB",
            baseline="2 runs",
            ratio=mem8 / mem2,
        ),
    ]
