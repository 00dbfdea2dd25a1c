"""Estimation: one hour of `flight-vibration` at 2 kHz through the ESKF with RTS smoothing.

The data set is made once; each filter then runs in a fresh process, so its
peak resident memory is its own. The baseline is the plain 15-state filter
on the same data in the same run; the target for the flexure-augmented
21-state filter is at most 1.3 times its cost. The filter a navigation-grade
data set selects by default (every error of the grade: 45 states) is timed
in the same run against the 21-state one; the target stays 20 s. The three
take turns, so that they share the machine's load.

With ``FLEXOBS_BENCH_BASELINE=<git revision>`` in the environment the
21-state run is also timed with the package as it was at that revision, on
the same data, taking turns with the current code, and so is the grade's
default: the ratios say whether a change made the filters slower or faster.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from benchmarks.common import Figure, package_tree, run_python
from flexobs.estimators.state import OPTIONAL

_DATA = r"""
import sys
from benchmarks.common import extended_flight
from flexobs.datasets import simulate as sm
hours, out = float(sys.argv[1]), sys.argv[2]
scn, text = extended_flight(hours)
sm.run(sm.prepare(scn, text, duration=hours * 3600.0), out)
"""

_FILTER = r"""
import json, resource, sys, time
from flexobs.datasets.h5io import open_dataset
from flexobs.estimators.config import load_config
from flexobs.estimators.eskf import run_eskf
from flexobs.estimators.rts import rts_smooth
path, states = sys.argv[1], json.loads(sys.argv[2])
config = load_config(None, {"filter.states": states})
t = time.perf_counter()
with open_dataset(path) as src:
    r = run_eskf(src, config)
filtered = time.perf_counter() - t
rts_smooth(r)
total = time.perf_counter() - t
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
print(json.dumps({"filter": filtered, "total": total, "peak_mib": peak, "status": r.status,
                  "epochs": int(r.epoch_t.size), "steps": int(r.nav_t.size),
                  "states": r.layout.size}))
"""


PREVIOUS_DEFAULT = tuple(
    b
    for b in OPTIONAL
    if b not in ("accel_g2_sensitivity", "accel_cross_coupling", "gyro_g_sensitivity")
)
"""The grade's default before the accelerometers' rectification blocks (45 states)."""


def _median(runs: list[dict[str, float]]) -> dict[str, float]:
    runs = sorted(runs, key=lambda r: r["total"])
    return runs[len(runs) // 2]


def _round_robin(
    path: str, jobs: dict[str, tuple[list[str] | None, str | None]], repeats: int
) -> dict[str, dict[str, float]]:
    """Each job (its states, and a package tree or None for the current code) once per
    round, ``repeats`` rounds; the median of each. Taking turns, the jobs see the same
    load: on a shared machine the load changes by more than the ratios measured."""
    runs: dict[str, list[dict[str, float]]] = {k: [] for k in jobs}
    for _ in range(repeats):
        for key, (states, tree) in jobs.items():
            runs[key].append(json.loads(run_python(_FILTER, path, json.dumps(states), path=tree)))
    return {k: _median(v) for k, v in runs.items()}


def _against(path: str, ref: str, tmp: str, repeats: int = 3) -> list[Figure]:
    """The 21-state filter and the grade's default, current code and revision ``ref``
    taking turns."""
    tree = str(package_tree(ref, Path(tmp) / "baseline"))
    m = _round_robin(
        path,
        {
            "now21": (["beta"], None),
            "then21": (["beta"], tree),
            "now": (None, None),
            "then": (None, tree),
        },
        repeats,
    )
    load = f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores at the end"
    out = []
    for key, label in (
        ("21", "21 states"),
        ("", f"the grade's default ({m['now']['states']} states)"),
    ):
        a, b = m[f"now{key}"], m[f"then{key}"]
        out += [
            Figure(
                f"one hour at 2 kHz, ESKF + RTS, {label}, this revision",
                a["total"],
                "s",
                f"revision {ref}",
                a["total"] / b["total"],
                f"runs taking turns; filter alone {a['filter']:.1f} s against "
                f"{b['filter']:.1f} s (ratio {a['filter'] / b['filter']:.2f}); {load}",
            ),
            Figure(f"one hour at 2 kHz, ESKF + RTS, {label}, revision {ref}", b["total"], "s"),
        ]
    return out


def run() -> list[Figure]:
    ref = os.environ.get("FLEXOBS_BENCH_BASELINE")
    with tempfile.TemporaryDirectory(dir=Path(__file__).parent) as tmp:
        path = str(Path(tmp) / "hour.h5")
        run_python(_DATA, "1.0", path)
        start_load = os.getloadavg()[0]
        m = _round_robin(
            path,
            {
                "plain": ([], None),
                "beta": (["beta"], None),
                "grade": (None, None),
                "previous": (list(PREVIOUS_DEFAULT), None),
            },
            3,
        )
        plain, flexure, grade, previous = m["plain"], m["beta"], m["grade"], m["previous"]
        load = (
            f"load average {start_load:.1f} at the start, {os.getloadavg()[0]:.1f} at the end "
            f"on {os.cpu_count()} cores"
        )
        against = _against(path, ref, tmp) if ref else []
    ratio = flexure["total"] / plain["total"]
    return [
        Figure(
            f"one hour at 2 kHz, ESKF + RTS, the grade's default ({grade['states']} states)",
            grade["total"],
            "s",
            "21 states",
            grade["total"] / flexure["total"],
            f"target < 20 s; filter alone {grade['filter']:.1f} s; runs taking turns, {load}",
        ),
        Figure("  peak resident memory", grade["peak_mib"], "MiB", note="target < 2048 MiB"),
        Figure(
            f"  the same, {grade['states']} states against {previous['states']}",
            grade["total"],
            "s",
            f"{previous['states']} states",
            grade["total"] / previous["total"],
            "the cost of the accelerometers' rectification blocks (accel_g2_sensitivity, "
            f"accel_cross_coupling); {previous['states']} states took {previous['total']:.1f} s, "
            f"filter alone {previous['filter']:.1f} s",
        ),
        Figure(
            "one hour at 2 kHz, ESKF + RTS, 21 states (with beta)",
            flexure["total"],
            "s",
            "plain 15-state",
            ratio,
            f"target < 20 s, ratio <= 1.3; filter alone {flexure['filter']:.1f} s, "
            f"{flexure['steps']:,} navigation steps, {flexure['epochs']:,} epochs",
        ),
        Figure("  peak resident memory", flexure["peak_mib"], "MiB", note="target < 2048 MiB"),
        Figure(
            "one hour at 2 kHz, ESKF + RTS, plain 15 states",
            plain["total"],
            "s",
            note=f"filter alone {plain['filter']:.1f} s",
        ),
        Figure("  peak resident memory", plain["peak_mib"], "MiB"),
        *against,
    ]
