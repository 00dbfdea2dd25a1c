"""Monte Carlo campaigns: seeded runs on local workers or a Dask cluster, resumable.

:func:`load_campaign` reads and checks a specification, :func:`run_campaign`
runs it; the engine (:mod:`.engine`) is shared with batch estimation.
``docs/montecarlo.md`` describes the specification and the outputs.
"""

from flexobs.experiments.montecarlo.campaign import run_campaign
from flexobs.experiments.montecarlo.engine import Cluster, EngineError
from flexobs.experiments.montecarlo.spec import Campaign, load_campaign

__all__ = ["Campaign", "Cluster", "EngineError", "load_campaign", "run_campaign"]
