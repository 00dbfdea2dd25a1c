"""The GTSAM factor-graph smoother: flexure coefficients as one linear variable on native factors.

:func:`run_smoother` returns the filter's result type with ``method = "gtsam"``.
"""

from flexobs.estimators.smoother.batch import run_smoother

__all__ = ["run_smoother"]
