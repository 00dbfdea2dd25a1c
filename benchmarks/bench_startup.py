"""Start-up: what a command costs before and besides its work.

``flexobs --version`` and ``--help`` import only the command line's parser
(``experiments/cli.py``), and ``import flexobs`` only its lazy table of the
Python API; the baseline is the interpreter alone
(``python -c pass``) and, for comparison, the parser with every command module
imported, which is what each start-up cost before the commands were loaded
lazily. Each figure is the median of repeated runs in fresh processes.

The compiled kernels (numba) are cached on disk: a 10-second ``flexobs
simulate`` and a ``flexobs estimate --smooth`` of it are run twice against an
empty cache folder (``NUMBA_CACHE_DIR``), the first run compiling and saving
the kernels, the second loading them.
"""

from __future__ import annotations

import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.common import Figure

_FLEXOBS = [sys.executable, "-m", "flexobs"]
_SCRIPT = Path(sys.executable).parent / "flexobs"


def _command(*args: str) -> list[str]:
    return [str(_SCRIPT), *args] if _SCRIPT.exists() else [*_FLEXOBS, *args]


def _wall(argv: list[str], env: dict[str, str] | None = None, cwd: str | None = None) -> float:
    t = time.perf_counter()
    subprocess.run(argv, check=True, capture_output=True, env=env, cwd=cwd)
    return time.perf_counter() - t


def _median_wall(argv: list[str], repeats: int = 15) -> float:
    _wall(argv)  # warm the file cache
    return statistics.median(_wall(argv) for _ in range(repeats))


def _import_breakdown(args: list[str], top: int = 3) -> str:
    """The ``top`` largest cumulative imports of ``python -X importtime -m flexobs ARGS``."""
    proc = subprocess.run(
        [sys.executable, "-X", "importtime", *_FLEXOBS[1:], *args],
        capture_output=True,
        text=True,
        check=False,
    )
    rows = []
    for line in proc.stderr.splitlines():
        m = re.match(r"import time:\s+\d+ \|\s+(\d+) \|(\s*)(\S+)", line)
        if m and len(m.group(2)) <= 1:  # modules imported at the top level only
            rows.append((int(m.group(1)), m.group(3)))
    rows.sort(reverse=True)
    return ", ".join(f"{name} {us / 1000:.0f} ms" for us, name in rows[:top])


def run() -> list[Figure]:
    bare = _median_wall([sys.executable, "-c", "pass"])
    full = _median_wall(
        [sys.executable, "-c", "from flexobs.experiments.cli import build_parser; build_parser()"]
    )
    version = _median_wall(_command("--version"))
    helptext = _median_wall(_command("--help"))
    scenarios = _median_wall(_command("scenarios"), repeats=5)
    api = _median_wall([sys.executable, "-c", "import flexobs"])
    first = _median_wall([sys.executable, "-c", "import flexobs; flexobs.simulate"])
    figures = [
        Figure(
            "flexobs --version",
            version,
            "s",
            "python -c pass",
            version / bare,
            f"target <= 0.3 s; imports: {_import_breakdown(['--version'])}",
        ),
        Figure("flexobs --help", helptext, "s", "python -c pass", helptext / bare),
        Figure(
            "parser with every command module imported",
            full,
            "s",
            "flexobs --version",
            full / version,
            "the start-up of every command before they were loaded lazily",
        ),
        Figure(
            "flexobs scenarios",
            scenarios,
            "s",
            note=f"imports: {_import_breakdown(['scenarios'])}",
        ),
        Figure(
            "import flexobs (the Python API)",
            api,
            "s",
            "python -c pass",
            api / bare,
            "its names are imported on first use",
        ),
        Figure(
            "  and the first use of a name (flexobs.simulate)",
            first,
            "s",
            "import flexobs",
            first / api,
            "the API module: numpy and the units; the rest where each function uses it",
        ),
    ]
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "NUMBA_CACHE_DIR": str(Path(tmp) / "numba")}
        data, result = str(Path(tmp) / "ten.h5"), str(Path(tmp) / "result.h5")
        simulate = _command("simulate", "flight-vibration", "--duration", "10", "-o", data)
        estimate = _command("estimate", data, "--smooth", "-o", result)
        sim_cold = _wall(simulate, env, tmp)
        sim_warm = statistics.median(_wall(simulate, env, tmp) for _ in range(3))
        est_cold = _wall(estimate, env, tmp)
        est_warm = statistics.median(_wall(estimate, env, tmp) for _ in range(3))
    figures += [
        Figure(
            "flexobs simulate flight-vibration --duration 10, first run",
            sim_cold,
            "s",
            "second run",
            sim_cold / sim_warm,
            "empty kernel cache: compiles the simulator's kernels",
        ),
        Figure(
            "  second run",
            sim_warm,
            "s",
            note=f"kernels from the cache; median of 3; imports: "
            f"{_import_breakdown(['simulate', '--help'])}",
        ),
        Figure(
            "flexobs estimate --smooth of those 10 s, first run",
            est_cold,
            "s",
            "second run",
            est_cold / est_warm,
            "empty kernel cache: compiles the filter's kernels",
        ),
        Figure("  second run", est_warm, "s", note="kernels from the cache; median of 3"),
    ]
    return figures
