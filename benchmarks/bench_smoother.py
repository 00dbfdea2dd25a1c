"""The GTSAM smoother: one hour of `flight-vibration` at 2 kHz, end to end.

The data set is made once; each run is a fresh process (its peak resident
memory is its own). End to end means from the data set file to the result:
the filter pass that gives the initial values, the kHz stage, the
preintegration and frame corrections, the optimization and the marginals.
The baseline is the same smoother without the flexure variable (15 states)
on the same data in the same run; targets: 30 s, at most 1.3 times the
plain graph in batch, and iSAM2 update times at most twice the plain graph's.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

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
import json, resource, sys, time
from flexobs.datasets.h5io import open_dataset
from flexobs.estimators.config import load_config
from flexobs.estimators.smoother import run_smoother
path, states, mode = sys.argv[1], json.loads(sys.argv[2]), sys.argv[3]
config = load_config(None, {"filter.states": states, "smoother.mode": mode})
t = time.perf_counter()
with open_dataset(path) as src:
    r = run_smoother(src, config)
total = time.perf_counter() - t
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
c = r.counts
print(json.dumps({"total": total, "peak_mib": peak, "status": r.status,
                  "keyframes": c["keyframes"], "iterations": c["lm_iterations"],
                  "update_ms_median": c.get("update_ms_median", 0.0),
                  "update_ms_max": c.get("update_ms_max", 0.0)}))
"""


def _smoother(path: str, states: list[str], mode: str, repeats: int = 3) -> dict[str, float]:
    runs = [
        json.loads(run_python(_SMOOTHER, path, json.dumps(states), mode)) for _ in range(repeats)
    ]
    runs.sort(key=lambda r: r["total"])
    return runs[len(runs) // 2]


def run() -> list[Figure]:
    with tempfile.TemporaryDirectory(dir=Path(__file__).parent) as tmp:
        path = str(Path(tmp) / "hour.h5")
        run_python(_DATA, "1.0", path)
        plain = _smoother(path, [], "batch")
        flexure = _smoother(path, ["beta"], "batch")
        inc_plain = _smoother(path, [], "incremental", repeats=1)
        inc = _smoother(path, ["beta"], "incremental", repeats=1)
    return [
        Figure(
            "one hour at 2 kHz, GTSAM batch smoother, 21 states (with beta)",
            flexure["total"],
            "s",
            "plain 15-state graph",
            flexure["total"] / plain["total"],
            f"target <= 30 s, ratio <= 1.3; {flexure['keyframes']:,} keyframes, "
            f"{flexure['iterations']} LM iterations",
        ),
        Figure("  peak resident memory", flexure["peak_mib"], "MiB", note="target < 2048 MiB"),
        Figure("one hour, GTSAM batch smoother, plain 15 states", plain["total"], "s"),
        Figure(
            "  iSAM2 update per keyframe, median (with beta)",
            inc["update_ms_median"],
            "ms",
            "plain 15-state graph",
            inc["update_ms_median"] / max(inc_plain["update_ms_median"], 1e-9),
            "target ratio <= 2",
        ),
        Figure(
            "  iSAM2 update per keyframe, maximum (with beta)",
            inc["update_ms_max"],
            "ms",
            "plain 15-state graph",
            inc["update_ms_max"] / max(inc_plain["update_ms_max"], 1e-9),
        ),
    ]
