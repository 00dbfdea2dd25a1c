"""``make bench``: run every benchmark, print the figures, rewrite RESULTS.md.

Runs on one core (BLAS and OpenMP threads set to 1 before numpy loads). Each
figure is a median over repeats; ratios compare with a baseline timed in the
same run, which is what to compare across machines.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import sys  # noqa: E402
from pathlib import Path  # noqa: E402

from benchmarks import (  # noqa: E402
    bench_consistency,
    bench_datasets,
    bench_design,
    bench_estimation,
    bench_montecarlo,
    bench_observability,
    bench_rotations,
    bench_simulation,
    bench_smoother,
    bench_startup,
)
from benchmarks.common import Figure, machine, print_figure  # noqa: E402
from flexobs import __version__  # noqa: E402
from flexobs.atomic import write_text_atomic  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "RESULTS.md"
SUITES = {
    "start-up": bench_startup,
    "rotation kernels": bench_rotations,
    "exact-kinematics simulation": bench_simulation,
    "data-set generation": bench_datasets,
    "estimation": bench_estimation,
    "smoother": bench_smoother,
    "consistency": bench_consistency,
    "observability": bench_observability,
    "excitation design": bench_design,
    "Monte Carlo engine": bench_montecarlo,
}


def _header() -> list[str]:
    m = machine()
    return [
        "# Benchmark results",
        "",
        f"flexobs {__version__}, `make bench`, {m['date']}.",
        f"Machine: {m['cpu']}, {m['cores']} cores (run on one: OMP_NUM_THREADS={m['threads']}),",
        f"Python {m['python']}, numpy {m['numpy']}. Figures are medians over repeats; the",
        "machines are shared and noisy, so compare the ratios, which are measured in the",
        "same run as their baseline.",
        "",
    ]


def _section(suite: str, figures: list[Figure]) -> list[str]:
    lines = [
        f"## {suite}",
        "",
        "| figure | value | unit | ratio to baseline | note |",
        "| --- | ---: | --- | --- | --- |",
    ]
    for f in figures:
        ratio = "" if f.ratio is None else f"{f.ratio:.2f}x {f.baseline}"
        value = f"{f.value:,.0f}" if abs(f.value) >= 100 else f"{f.value:.3g}"
        lines.append(f"| {f.name} | {value} | {f.unit} | {ratio} | {f.note} |")
    lines.append("")
    return lines


def _kept_sections() -> dict[str, list[str]]:
    """The sections of the current RESULTS.md, by suite name."""
    out: dict[str, list[str]] = {}
    if not RESULTS.exists():
        return out
    current: list[str] | None = None
    for line in RESULTS.read_text(encoding="utf-8").splitlines():
        if line.startswith("## "):
            current = out.setdefault(line[3:].strip(), [])
        if current is not None:
            current.append(line)
    return out


def main(argv: list[str]) -> None:
    """Run the suites named in ``argv`` (all when none); the others keep their last figures."""
    unknown = [a for a in argv if a not in SUITES]
    if unknown:
        raise SystemExit(f"unknown suite {unknown[0]!r}; expected some of {', '.join(SUITES)}")
    chosen = argv or list(SUITES)
    kept = _kept_sections()
    lines = _header()
    for suite, module in SUITES.items():
        if suite in chosen:
            print(f"== {suite}")
            figures = module.run()
            for f in figures:
                print_figure(f)
            section = _section(suite, figures)
        else:
            section = kept.get(suite, [])
        lines += section
        if section and section[-1] != "":
            lines.append("")
    write_text_atomic(RESULTS, "\n".join(lines))
    print(f"written {RESULTS}")


if __name__ == "__main__":
    main(sys.argv[1:])
