"""Timing and reporting shared by the benchmarks."""

from __future__ import annotations

import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Figure:
    """One measured figure, and its ratio to a baseline measured in the same run."""

    name: str
    value: float
    unit: str
    baseline: str = ""
    ratio: float | None = None
    note: str = ""


def median_seconds(fn: Callable[[], object], repeats: int = 5) -> float:
    """Median wall time of ``repeats`` calls of ``fn`` after one warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def peak_rss_mib() -> float:
    """Peak resident memory of this process so far, MiB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def machine() -> dict[str, str]:
    """What the figures were measured on."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": str(os.cpu_count()),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "threads": os.environ.get("OMP_NUM_THREADS", "unset"),
        "date": time.strftime("%Y-%m-%d"),
    }


def print_figure(fig: Figure) -> None:
    ratio = "" if fig.ratio is None else f"  ({fig.ratio:.2f}x {fig.baseline})"
    value = f"{fig.value:>14,.0f}" if abs(fig.value) >= 100 else f"{fig.value:>14.3g}"
    print(f"{fig.name:<52} {value} {fig.unit}{ratio}")


def extended_flight(hours: float) -> tuple[Any, str]:
    """``flight-vibration`` lengthened to ``hours`` by a longer cruise; (scenario, its text)."""
    from flexobs.datasets import scenario as sc

    base, text = sc.load("flight-vibration")
    data = base.model_dump()
    cruise = dict(data["mission"]["segment"][11])
    extra = hours * 3600.0 - base.duration_s
    if extra > 0:
        cruise["duration_s"] = extra
        data["mission"]["segment"].insert(12, cruise)
    return sc.Scenario.model_validate(data), text


def run_python(code: str, *args: str, path: str | None = None) -> str:
    """Run ``code`` in a fresh interpreter (its own peak memory); its last line of stdout.

    ``path``, when given, goes first on ``PYTHONPATH``: a tree from
    :func:`package_tree` then stands in for the installed package.
    """
    env = None
    if path is not None:
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([path, os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, check=True, env=env
    )
    lines = proc.stdout.strip().splitlines()
    return lines[-1] if lines else ""


_PACKAGE_DIRS = {
    "flexobs": "flexobs",
    "models": "flexobs/models",
    "datasets": "flexobs/datasets",
    "estimators": "flexobs/estimators",
    "experiments": "flexobs/experiments",
}
"""Source directory -> package directory, as ``[tool.setuptools.package-dir]`` maps them."""


def package_tree(ref: str, into: Path) -> str:
    """The ``flexobs`` package as it was at git revision ``ref``, laid out under ``into``.

    For timing the current code against an earlier revision in the same run;
    returns the directory to put on ``PYTHONPATH``.
    """
    repo = Path(__file__).resolve().parent.parent
    src = into / "src"
    src.mkdir(parents=True)
    archive = subprocess.run(
        ["git", "-C", str(repo), "archive", ref, *_PACKAGE_DIRS],
        capture_output=True,
        check=True,
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(src)], input=archive, check=True)
    root = into / "tree"
    for source, target in _PACKAGE_DIRS.items():
        shutil.copytree(src / source, root / target)
    return str(root)
