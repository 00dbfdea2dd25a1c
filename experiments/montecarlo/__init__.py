"""Monte Carlo campaigns: seeded runs on local workers or a Dask cluster, resumable.

:func:`load_campaign` reads and checks a specification, :func:`run_campaign`
runs it; the engine (:mod:`.engine`) is shared with batch estimation.
``docs/montecarlo.md`` describes the specification and the outputs. The names
load their modules when first used, so importing the package stays cheap.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from flexobs.experiments.montecarlo.campaign import run_campaign
    from flexobs.experiments.montecarlo.engine import Cluster, EngineError
    from flexobs.experiments.montecarlo.spec import Campaign, load_campaign

__all__ = ["Campaign", "Cluster", "EngineError", "load_campaign", "run_campaign"]

_WHERE = {
    "Campaign": "spec",
    "load_campaign": "spec",
    "Cluster": "engine",
    "EngineError": "engine",
    "run_campaign": "campaign",
}


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
