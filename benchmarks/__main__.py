"""``make bench``: run every benchmark, print the figures, rewrite RESULTS.md.

Runs on one core (BLAS and OpenMP threads set to 1 before numpy loads). Each
figure is a median over repeats; ratios compare with a baseline timed in the
same run, which is what to compare across machines.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

from pathlib import Path  # noqa: E402

from benchmarks import bench_datasets, bench_rotations, bench_simulation  # noqa: E402
from benchmarks.common import Figure, machine, print_figure  # noqa: E402
from flexobs import __version__  # noqa: E402
from flexobs.datasets.atomic import write_text_atomic  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "RESULTS.md"
SUITES = {
    "rotation kernels": bench_rotations,
    "exact-kinematics simulation": bench_simulation,
    "data-set generation": bench_datasets,
}


def _markdown(results: dict[str, list[Figure]]) -> str:
    m = machine()
    lines = [
        "# Benchmark results",
        "",
        f"flexobs {__version__}, `make bench`, {m['date']}.",
        f"Machine: {m['cpu']}, {m['cores']} cores (run on one: OMP_NUM_THREADS={m['threads']}),",
        f"Python {m['python']}, numpy {m['numpy']}. Figures are medians over repeats; the",
        "machines are shared and noisy, so compare the ratios, which are measured in the",
        "same run as their baseline.",
        "",
    ]
    for suite, figures in results.items():
        lines += [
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
    return "\n".join(lines)


def main() -> None:
    results = {}
    for suite, module in SUITES.items():
        print(f"== {suite}")
        figures = module.run()
        for f in figures:
            print_figure(f)
        results[suite] = figures
    write_text_atomic(RESULTS, _markdown(results))
    print(f"written {RESULTS}")


if __name__ == "__main__":
    main()
