"""Exact-kinematics simulation: gyro samples per second over 1e7 samples, and memory."""

from __future__ import annotations

import statistics
import time

from benchmarks.common import Figure, peak_rss_mib
from flexobs.datasets.harmonic import RateFunction, flexed_triad_rate, integrate_against_truth
from flexobs.experiments.studies import paper
from flexobs.models.attitude import CONING_ALGORITHMS

SAMPLES = 10_000_000
REPEATS = 3


def run() -> list[Figure]:
    case = paper.SinusoidalAccelerationCase()
    motion = case.motion()
    fs = case.frequency_hz() * 80
    flexed = flexed_triad_rate(motion, case.beta(), exact=True)
    first = flexed_triad_rate(motion, case.beta(), exact=False)
    alg = CONING_ALGORITHMS["four-sample"]

    def rate_of(fn: RateFunction) -> float:
        times = []
        for _ in range(REPEATS):
            t = time.perf_counter()
            integrate_against_truth(motion, fn, alg, fs, SAMPLES / fs)
            times.append(time.perf_counter() - t)
        return SAMPLES / statistics.median(times)

    exact = rate_of(flexed)
    linear = rate_of(first)
    rigid = rate_of(motion.body_rate)
    return [
        Figure(
            "simulation, exact flexed axes (eqs. 22-24)",
            exact,
            "samples/s",
            "no flexure",
            exact / rigid,
            f"{SAMPLES:,} samples, 4-sample coning",
        ),
        Figure(
            "simulation, first-order flexure (eq. 26)",
            linear,
            "samples/s",
            "no flexure",
            linear / rigid,
        ),
        Figure("simulation, no flexure", rigid, "samples/s"),
        Figure("peak resident memory of the benchmark process", peak_rss_mib(), "MiB"),
    ]
