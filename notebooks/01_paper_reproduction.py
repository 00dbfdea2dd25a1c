# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # The source paper's flexure results, recomputed
#
# Kim, Park & Park, *Flexure Analysis of Inertial Navigation Systems*, derive
# three headline drifts: sensor-level flexure (a dither axis bent by
# acceleration, eq. 20), system-level flexure under a constant acceleration
# (eq. 28) and under a sinusoidal one at the coning frequency (eq. 30).
# flexobs computes each one twice, from its closed form and from an
# exact-kinematics simulation (rotation vectors, no small-angle approximation,
# flexure on minus flexure off through the same four-sample attitude
# algorithm), and sets the paper's printed figures beside them.
#
# Run it with `jupytext --to notebook --execute` or open it in Jupyter with
# the jupytext extension. `FLEXOBS_NOTEBOOK_QUICK=1` shortens the sweeps.

# %%
# %matplotlib inline
import os

import numpy as np

from flexobs.experiments.reports import paper as report
from flexobs.experiments.studies import paper
from flexobs.models import closed_forms, units

QUICK = os.environ.get("FLEXOBS_NOTEBOOK_QUICK", "") not in ("", "0")
sim = paper.Simulation(samples_per_period=48, periods=60) if QUICK else paper.Simulation()
points = 5 if QUICK else 13

# %% [markdown]
# ## The three cases
# Drifts in deg/hr, in body axes. A row is flagged where the paper's printed
# figure differs from its own formula by more than 5%.

# %%
cases = [cls() for cls in paper.CASES]
rows = [paper.evaluate(c, sim) for c in cases]
print(paper.format_table(rows))

# %% [markdown]
# ## Drift over time
# The attitude error that flexure adds grows linearly; the exact simulation
# lies on the closed-form line, with the bounded oscillation too small to see.

# %%
runs = {c.name: paper.simulate(c, sim) for c in cases}
report.drift_time_figure(rows, runs)

# %% [markdown]
# ## Phase between linear and angular vibration
# Eq. (30): the x drift follows ``-cos(tau)``; at 90 deg the rectified product
# vanishes. The sensor-level drift follows ``cos(tau0)`` for a bend toward x.

# %%
study = paper.run_paper_study(sim, points=points)
report.phase_figure(study.phase)

# %% [markdown]
# ## Vibration frequency
# At fixed amplitudes both drifts grow linearly with frequency: the rectified
# product ``f_i w_i`` carries the angular rate ``nu * eps``.

# %%
report.frequency_figure(study.frequency)

# %% [markdown]
# ## Where the small-angle closed forms stop holding
# Eq. (30) keeps to 1e-4 up to thousands of arcsec of coning and loses about
# 2% at 10 deg. Eq. (20) replaces the rectified part of ``sin(alpha sin nu t)``
# by ``alpha / 2``; the Bessel form ``J1(alpha)`` holds at any dither amplitude.

# %%
report.validity_figure(study.validity)

# %% [markdown]
# ## A term eq. (28) misses
# With the acceleration across the cone axis, eq. (28) predicts no drift on x,
# but the oscillating attitude error of the tilted triad rectifies against
# the body rate: only the symmetric part of the flexure matrix drifts.

# %%
across = paper.with_inputs(paper.ConstantAccelerationCase(), accel_axis="x")
terms = closed_forms.harmonic_flexure_drift(across.beta(), across.motion())
simulated = paper.simulate(across, sim).drift
print("eq. (28) gyro-output term [deg/hr]:", np.round(terms.gyro_output / units.DEG_PER_HR, 6))
print("with non-commutativity    [deg/hr]:", np.round(terms.total / units.DEG_PER_HR, 6))
print("exact simulation          [deg/hr]:", np.round(simulated / units.DEG_PER_HR, 6))
