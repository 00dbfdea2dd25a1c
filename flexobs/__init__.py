"""flexobs: flexure analysis and in-flight flexure-coefficient estimation for RLG strapdown INS.

The import package gathers four subpackages, each kept in its own folder at the repository
root: :mod:`flexobs.models`, :mod:`flexobs.datasets`, :mod:`flexobs.estimators` and
:mod:`flexobs.experiments` (see ``[tool.setuptools.package-dir]`` in ``pyproject.toml``).
Below all of them, in this folder, the utilities every layer may use:
:mod:`flexobs.errors` (the one-line input error), :mod:`flexobs.atomic` (atomic writes) and
:mod:`flexobs.tomlconfig` (TOML loading and validation).

The names a script uses, ``flexobs.simulate``, ``flexobs.estimate``, ``flexobs.load`` and the
others of ``__all__``, are the Python API of ``docs/api.md``; each is imported on first use.
"""

from __future__ import annotations

from pkgutil import extend_path
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

# The Python API (docs/api.md), imported on first use so that ``import flexobs`` stays fast.
_API = {
    "FlexobsError": "flexobs.errors",
    "Dataset": "flexobs.experiments.api",
    "Result": "flexobs.experiments.api",
    "Navigation": "flexobs.experiments.api",
    "NavErrors": "flexobs.experiments.api",
    "scenarios": "flexobs.experiments.api",
    "simulate": "flexobs.experiments.api",
    "load": "flexobs.experiments.api",
    "configuration": "flexobs.experiments.api",
    "estimate": "flexobs.experiments.api",
    "methods": "flexobs.experiments.api",
    "montecarlo": "flexobs.experiments.api",
    "batch": "flexobs.experiments.api",
    "Observability": "flexobs.experiments.api",
    "ScenarioInfo": "flexobs.experiments.api",
    "Paper": "flexobs.experiments.api",
    "Campaign": "flexobs.experiments.api",
    "observability": "flexobs.experiments.api",
    "scenario": "flexobs.experiments.api",
    "import_log": "flexobs.experiments.api",
    "import_options": "flexobs.experiments.api",
    "paper": "flexobs.experiments.api",
    "paper_inputs": "flexobs.experiments.api",
    "demo": "flexobs.experiments.api",
    "campaign": "flexobs.experiments.api",
    "drift": "flexobs.experiments.api",
    "drift_campaign": "flexobs.experiments.api",
    "design": "flexobs.experiments.api",
}

__all__ = ["__version__", *_API]

if TYPE_CHECKING:
    from flexobs.errors import FlexobsError as FlexobsError
    from flexobs.experiments.api import Campaign as Campaign
    from flexobs.experiments.api import Dataset as Dataset
    from flexobs.experiments.api import NavErrors as NavErrors
    from flexobs.experiments.api import Navigation as Navigation
    from flexobs.experiments.api import Observability as Observability
    from flexobs.experiments.api import Paper as Paper
    from flexobs.experiments.api import Result as Result
    from flexobs.experiments.api import ScenarioInfo as ScenarioInfo
    from flexobs.experiments.api import batch as batch
    from flexobs.experiments.api import campaign as campaign
    from flexobs.experiments.api import configuration as configuration
    from flexobs.experiments.api import demo as demo
    from flexobs.experiments.api import design as design
    from flexobs.experiments.api import drift as drift
    from flexobs.experiments.api import drift_campaign as drift_campaign
    from flexobs.experiments.api import estimate as estimate
    from flexobs.experiments.api import import_log as import_log
    from flexobs.experiments.api import import_options as import_options
    from flexobs.experiments.api import load as load
    from flexobs.experiments.api import methods as methods
    from flexobs.experiments.api import montecarlo as montecarlo
    from flexobs.experiments.api import observability as observability
    from flexobs.experiments.api import paper as paper
    from flexobs.experiments.api import paper_inputs as paper_inputs
    from flexobs.experiments.api import scenario as scenario
    from flexobs.experiments.api import scenarios as scenarios
    from flexobs.experiments.api import simulate as simulate


def __getattr__(name: str) -> Any:
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'flexobs' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_API})


# Run from the repository root (``python -m ...``, ``python -c ...``), the folder ``flexobs/``
# there, which holds only this module and the utilities, comes first on ``sys.path`` and
# shadows the installed package. Extending ``__path__`` over every ``flexobs`` folder on
# ``sys.path`` lets the subpackages still be found in the installed (or editable) copy.
__path__ = extend_path(__path__, __name__)
