"""numba's compiled kernels are cached on disk: a second process does not compile them again."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from numba.core.registry import CPUDispatcher

from flexobs.datasets import _kernels
from flexobs.estimators import _kernel, compensation, static_noise
from flexobs.models import strapdown


def test_every_compiled_kernel_is_cached_on_disk() -> None:
    kernels = [
        (module.__name__, name)
        for module in (_kernels, _kernel, compensation, static_noise, strapdown)
        for name, obj in vars(module).items()
        if isinstance(obj, CPUDispatcher)
    ]
    assert len(kernels) >= 10
    uncached = [
        f"{mod}.{name}"
        for mod, name in kernels
        if type(getattr(sys.modules[mod], name)._cache).__name__ == "NullCache"
    ]
    assert not uncached, f"compiled without cache=True: {uncached}"


_CALL = """
import json
import numpy as np
from flexobs.estimators import _kernel
out = np.empty((3, 3))
_kernel._skew(np.array([1.0, 2.0, 3.0]), out)
assert out[0, 1] == -3.0 and out[2, 1] == 1.0
stats = _kernel._skew.stats
print(json.dumps({"hits": sum(stats.cache_hits.values()),
                  "misses": sum(stats.cache_misses.values())}))
"""


def test_a_second_process_loads_the_kernel_from_the_cache(tmp_path: Path) -> None:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}

    def run() -> dict[str, int]:
        proc = subprocess.run(
            [sys.executable, "-c", _CALL], capture_output=True, text=True, env=env, timeout=300
        )
        assert proc.returncode == 0, proc.stderr
        counts: dict[str, int] = json.loads(proc.stdout.strip().splitlines()[-1])
        return counts

    first, second = run(), run()
    assert first == {"hits": 0, "misses": 1}  # an empty cache: compiled, then saved
    assert second == {"hits": 1, "misses": 0}  # loaded, not compiled
    assert any(tmp_path.rglob("*.nbi"))
