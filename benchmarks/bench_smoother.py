"""The GTSAM smoother: one hour of `flight-vibration` at 2 kHz, end to end.

The data set is made once; each run is a fresh process (its peak resident
memory is its own). End to end means from the data set file to the result:
the filter pass that gives the initial values, the kHz stage, the
preintegration and frame corrections, the optimization and the marginals.
The baseline is the same smoother without the flexure variable (15 states)
on the same data in the same run, its runs alternating with the flexure
runs so that both see the same load; targets: 30 s on one core, at most 1.3
times the plain graph in batch, and iSAM2 update times at most twice the
plain graph's.

Each run is timed by the wall clock and by its process CPU time (what one
core spends on it; on a shared machine the wall time also holds the time the
process waited for a core). The load average at the start of each run is
kept with the figures.
"""

from __future__ import annotations

import json
import os
import statistics
import tempfile
from pathlib import Path
from typing import Any

from benchmarks.common import Figure, run_python

_DATA = r"""
import sys
from benchmarks.common import extended_flight
from flexobs.datasets import simulate as sm
hours, out = float(sys.argv[1]), sys.argv[2]
scn, text = extended_flight(hours)
sm.run(sm.prepare(scn, text, duration=hours * 3600.0), out)
"""

_SMOOTHER = r"""
import json, os, resource, sys, time
from flexobs.datasets.h5io import open_dataset
from flexobs.estimators.config import load_config
from flexobs.estimators.smoother import run_smoother
path, states, mode = sys.argv[1], json.loads(sys.argv[2]), sys.argv[3]
config = load_config(None, {"filter.states": states, "smoother.mode": mode})
load = os.getloadavg()[0]
t, c = time.perf_counter(), time.process_time()
with open_dataset(path) as src:
    r = run_smoother(src, config)
total, cpu = time.perf_counter() - t, time.process_time() - c
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
k = r.counts
print(json.dumps({"total": total, "cpu": cpu, "load": load, "peak_mib": peak,
                  "status": r.status, "keyframes": k["keyframes"],
                  "iterations": k["lm_iterations"],
                  **{n: v for n, v in k.items() if n.startswith("update_ms")}}))
"""

_KEYS = (
    "total",
    "cpu",
    "load",
    "peak_mib",
    "update_ms_median",
    "update_ms_max",
    "update_ms_cpu_median",
    "update_ms_cpu_max",
)


def _pair(path: str, mode: str, repeats: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """Medians of plain and flexure runs, alternating (plain first in each pair)."""
    runs: dict[str, list[dict[str, Any]]] = {"plain": [], "beta": []}
    for _ in range(repeats):
        for name, states in (("plain", []), ("beta", ["beta"])):
            r = json.loads(run_python(_SMOOTHER, path, json.dumps(states), mode))
            if r["status"] != "ok":
                raise RuntimeError(f"the {name} {mode} smoother run failed")
            runs[name].append(r)
    out = []
    for name in ("plain", "beta"):
        rs = runs[name]
        med: dict[str, Any] = {k: statistics.median(r.get(k, 0.0) for r in rs) for k in _KEYS}
        med["keyframes"], med["iterations"] = rs[0]["keyframes"], rs[0]["iterations"]
        out.append(med)
    return out[0], out[1]


def _ratio(a: float, b: float) -> float:
    return a / max(b, 1e-12)


def run() -> list[Figure]:
    with tempfile.TemporaryDirectory(dir=Path(__file__).parent) as tmp:
        path = str(Path(tmp) / "hour.h5")
        run_python(_DATA, "1.0", path)
        plain, flex = _pair(path, "batch", 3)
        inc_plain, inc = _pair(path, "incremental", 1)
        lag_plain, lag = _pair(path, "fixed-lag", 1)
    loads = [r["load"] for r in (plain, flex, inc_plain, inc, lag_plain, lag)]
    load = f"load average {min(loads):.1f} to {max(loads):.1f} on {os.cpu_count()} cores"
    return [
        Figure(
            "one hour at 2 kHz, GTSAM batch smoother, 21 states (with beta), CPU",
            flex["cpu"],
            "s",
            "plain 15-state graph",
            _ratio(flex["cpu"], plain["cpu"]),
            f"target <= 30 s on one core, ratio <= 1.3; {flex['keyframes']:,} keyframes, "
            f"{flex['iterations']} LM iterations; {load}",
        ),
        Figure(
            "  the same, wall clock",
            flex["total"],
            "s",
            "plain 15-state graph",
            _ratio(flex["total"], plain["total"]),
            "stretched by the machine's load",
        ),
        Figure("  peak resident memory", flex["peak_mib"], "MiB", note="target < 2048 MiB"),
        Figure("one hour, GTSAM batch smoother, plain 15 states, CPU", plain["cpu"], "s"),
        Figure(
            "  iSAM2 update per keyframe, median CPU (with beta)",
            inc["update_ms_cpu_median"],
            "ms",
            "plain 15-state graph",
            _ratio(inc["update_ms_cpu_median"], inc_plain["update_ms_cpu_median"]),
            "target ratio <= 2",
        ),
        Figure(
            "  iSAM2 update per keyframe, maximum CPU (with beta)",
            inc["update_ms_cpu_max"],
            "ms",
            "plain 15-state graph",
            _ratio(inc["update_ms_cpu_max"], inc_plain["update_ms_cpu_max"]),
            "target ratio <= 2",
        ),
        Figure(
            "  iSAM2 update per keyframe, median wall clock (with beta)",
            inc["update_ms_median"],
            "ms",
            "plain 15-state graph",
            _ratio(inc["update_ms_median"], inc_plain["update_ms_median"]),
        ),
        Figure(
            "  iSAM2 update per keyframe, maximum wall clock (with beta)",
            inc["update_ms_max"],
            "ms",
            "plain 15-state graph",
            _ratio(inc["update_ms_max"], inc_plain["update_ms_max"]),
            "one update waiting for a core shows here",
        ),
        Figure(
            "  iSAM2 whole run, end to end, CPU (with beta)",
            inc["cpu"],
            "s",
            "plain 15-state graph",
            _ratio(inc["cpu"], inc_plain["cpu"]),
        ),
        Figure(
            "  fixed-lag update per keyframe, median CPU (with beta)",
            lag["update_ms_cpu_median"],
            "ms",
            "plain 15-state graph",
            _ratio(lag["update_ms_cpu_median"], lag_plain["update_ms_cpu_median"]),
            "the smoother's default lag (smoother.lag_s)",
        ),
        Figure(
            "  fixed-lag update per keyframe, maximum CPU (with beta)",
            lag["update_ms_cpu_max"],
            "ms",
            "plain 15-state graph",
            _ratio(lag["update_ms_cpu_max"], lag_plain["update_ms_cpu_max"]),
        ),
        Figure(
            "  fixed-lag whole run, end to end, CPU (with beta)",
            lag["cpu"],
            "s",
            "plain 15-state graph",
            _ratio(lag["cpu"], lag_plain["cpu"]),
            "the covariance of every keyframe as it leaves the window included",
        ),
    ]
