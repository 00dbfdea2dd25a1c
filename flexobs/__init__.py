"""flexobs: flexure analysis and in-flight flexure-coefficient estimation for RLG strapdown INS.

The import package gathers four subpackages, each kept in its own folder at the repository
root: :mod:`flexobs.models`, :mod:`flexobs.datasets`, :mod:`flexobs.estimators` and
:mod:`flexobs.experiments` (see ``[tool.setuptools.package-dir]`` in ``pyproject.toml``).
Below all of them, in this folder, the utilities every layer may use:
:mod:`flexobs.errors` (the one-line input error), :mod:`flexobs.atomic` (atomic writes) and
:mod:`flexobs.tomlconfig` (TOML loading and validation).
"""

from pkgutil import extend_path

__version__ = "0.1.0"

__all__ = ["__version__"]

# Run from the repository root (``python -m ...``, ``python -c ...``), the folder ``flexobs/``
# there, which holds only this module and the utilities, comes first on ``sys.path`` and
# shadows the installed package. Extending ``__path__`` over every ``flexobs`` folder on
# ``sys.path`` lets the subpackages still be found in the installed (or editable) copy.
__path__ = extend_path(__path__, __name__)
