"""Excitation design: the noise-free sweep of `flexobs design` against a filter run.

The whole sweep (every axis, every profile) is analysed once and timed; one
profile of the sweep (vibration switched on and off, 20 minutes) is then
analysed alone (median of 3) and, as the baseline, simulated at 2 kHz and run
through the filter, whose covariance the analysis stands in for. The target
is dozens of profiles in minutes.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from benchmarks.common import Figure, median_seconds


def run() -> list[Figure]:
    import flexobs
    from flexobs.experiments.studies import design as de

    start = time.perf_counter()
    sweep = de.run_sweep()
    total = time.perf_counter() - start
    count = len(sweep.profiles)
    minutes = sum(float(s.t[-1]) for s in sweep.systems) / 60.0
    profile = next(p for p in sweep.profiles if p.axis == "switching" and p.value == 2.0)
    one = median_seconds(lambda: de.analyse_profile(profile.scenario), repeats=3)
    states = de.analyse_profile(profile.scenario).layout.size
    with tempfile.TemporaryDirectory(dir=Path(__file__).parent) as tmp:
        scn_path = Path(tmp) / "profile.toml"
        scn_path.write_text(de.scenario_toml(profile.scenario), encoding="utf-8")
        t0 = time.perf_counter()
        data = flexobs.simulate(scn_path)
        flexobs.estimate(data)
        filt = time.perf_counter() - t0
    length = float(profile.scenario.duration_s) / 60.0
    return [
        Figure(
            "noise-free sweep, every axis",
            total,
            "s",
            note=f"{count} profiles, {minutes:.0f} min of flight in all; target minutes",
        ),
        Figure(
            f"  one profile ({length:.0f} min, {states} states)",
            one,
            "s",
            "simulate + filter",
            one / filt,
            f"median of 3; the baseline (2 kHz simulation and the ESKF) took {filt:.1f} s",
        ),
    ]
