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

import flexobs

QUICK = os.environ.get("FLEXOBS_NOTEBOOK_QUICK", "") not in ("", "0")
settings = dict(samples_per_period=48, periods=60) if QUICK else {}
points = 5 if QUICK else 13

# %% [markdown]
# ## The three cases
# Drifts in deg/hr, in body axes. A row is flagged where the paper's printed
# figure differs from its own formula by more than 5%.

# %%
reproduction = flexobs.paper(**settings)
print(reproduction.text())
reproduction.table[["axis", "paper_deg_per_hr", "formula_deg_per_hr", "simulated_deg_per_hr"]]

# %% [markdown]
# ## Drift over time
# The attitude error that flexure adds grows linearly; the exact simulation
# lies on the closed-form line, with the bounded oscillation too small to see.

# %%
figures = reproduction.figures(points=points)
figures["drift_vs_time"]

# %% [markdown]
# ## Phase between linear and angular vibration
# Eq. (30): the x drift follows ``-cos(tau)``; at 90 deg the rectified product
# vanishes. The sensor-level drift follows ``cos(tau0)`` for a bend toward x.

# %%
figures["drift_vs_phase"]

# %% [markdown]
# ## Vibration frequency
# At fixed amplitudes both drifts grow linearly with frequency: the rectified
# product ``f_i w_i`` carries the angular rate ``nu * eps``.

# %%
figures["drift_vs_frequency"]

# %% [markdown]
# ## Where the small-angle closed forms stop holding
# Eq. (30) keeps to 1e-4 up to thousands of arcsec of coning and loses about
# 2% at 10 deg. Eq. (20) replaces the rectified part of ``sin(alpha sin nu t)``
# by ``alpha / 2``; the Bessel form ``J1(alpha)`` holds at any dither amplitude.

# %%
figures["small_angle_validity"]

# %% [markdown]
# ## A term eq. (28) misses
# With the acceleration across the cone axis, eq. (28) predicts no drift on x,
# but the oscillating attitude error of the tilted triad rectifies against
# the body rate: only the symmetric part of the flexure matrix drifts. The
# closed form flexobs uses keeps that non-commutativity term, and the note
# says how much of it eq. (28) leaves out.

# %%
across = flexobs.paper(
    "system-level-constant", inputs={"system-level-constant": {"accel_axis": "x"}}, **settings
)
row = across.table.loc["system-level-constant"]
print("note:", row.note)
print("closed form      [deg/hr]:", [round(float(row[f"formula_{a}"]), 6) for a in "xyz"])
print("exact simulation [deg/hr]:", [round(float(row[f"simulated_{a}"]), 6) for a in "xyz"])
