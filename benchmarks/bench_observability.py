"""Observability analysis: `flexobs observability` of a one-hour `flight-vibration` result.

One hour at 2 kHz is simulated and estimated (ESKF with RTS smoothing, 21
states) once; the analysis (reading the result file, the covariance view and
the linear-system view: covariance recursion, per-phase and whole-run
Gramians) is then timed, and the figures as well. The baseline is reading the
result file alone. The target is a few seconds for the analysis.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from benchmarks.common import Figure, median_seconds, run_python

_RESULT = r"""
import sys
from benchmarks.common import extended_flight
from flexobs.datasets import simulate as sm
from flexobs.estimators.config import load_config
from flexobs.experiments.estimate import estimate
from flexobs.experiments.results import write_result
hours, data, out = float(sys.argv[1]), sys.argv[2], sys.argv[3]
scn, text = extended_flight(hours)
sm.run(sm.prepare(scn, text, duration=hours * 3600.0), data)
e = estimate(data, load_config(None, {}), smooth=True)
write_result(out, e.file)
print(e.result.status, e.result.epoch_t.size)
"""


def run() -> list[Figure]:
    from flexobs.experiments.reports import observability as rep
    from flexobs.experiments.results import read_result

    with tempfile.TemporaryDirectory(dir=Path(__file__).parent) as tmp:
        data, path = Path(tmp) / "hour.h5", Path(tmp) / "hour-result.h5"
        status, epochs = run_python(_RESULT, "1.0", str(data), str(path)).split()
        size_mib = path.stat().st_size / 2**20
        read = median_seconds(lambda: read_result(path), repeats=3)
        analyse = median_seconds(lambda: rep.analyse(read_result(path), path), repeats=3)
        r = read_result(path)
        report = rep.analyse(r, path)
        figures = median_seconds(
            lambda: rep.write_figures(r, report, Path(tmp) / "figs"), repeats=3
        )
        lin_mib = 0.0
        import h5py

        with h5py.File(path, "r") as f:
            for k in ("Phi", "Q", "information"):
                lin_mib += f["linearisation"][k].id.get_storage_size() / 2**20
            cov_kib = (
                sum(
                    f["covariance/filtered"][k].id.get_storage_size()
                    for k in ("beta", "beta_gyro_bias", "gyro_bias")
                )
                / 2**10
            )
    segs = len(report["segments"])
    return [
        Figure(
            "one-hour result (2 kHz flight-vibration), read and analysed",
            analyse,
            "s",
            "reading the file",
            analyse / read,
            f"{status}, {epochs} epochs, {segs} flight phases, median of 3; target a few s",
        ),
        Figure("  reading the result file", read, "s", note="median of 3"),
        Figure("  three figures written", figures, "s", note="median of 3"),
        Figure(
            "  result file",
            size_mib,
            "MiB",
            note=f"of which /linearisation {lin_mib:.1f} MiB, per-epoch beta covariance "
            f"{cov_kib:.0f} KiB (gzip)",
        ),
    ]
