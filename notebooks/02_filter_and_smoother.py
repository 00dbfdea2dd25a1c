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
# # The filter and the smoother on one data set
#
# flexobs has two estimators of the flexure coefficients `beta_ij`: the
# error-state Kalman filter (ESKF) with Rauch-Tung-Striebel smoothing, and a
# GTSAM factor-graph smoother. Both read the same increments, regressors,
# noise, priors and measurements (`docs/estimation.md`), so on data the
# filter handles they solve the same estimation problem and must agree. This
# notebook runs both on the laboratory shaker scenario `shaker-sine-dwell`
# (rests, then dwells with linear and angular vibration along one axis at a
# time, in phase and in quadrature; a surveyed position, an attitude
# reference, zero-velocity updates at rest) and compares beta, its sigma and
# its covariance with the gyro biases.
#
# Run it with `jupytext --to notebook --execute` or open it in Jupyter with
# the jupytext extension. `FLEXOBS_NOTEBOOK_QUICK=1` keeps the x-axis dwells
# only, at 1 kHz.

# %%
# %matplotlib inline
import os

import numpy as np
from matplotlib.figure import Figure

import flexobs

QUICK = os.environ.get("FLEXOBS_NOTEBOOK_QUICK", "") not in ("", "0")
data = flexobs.simulate(
    "shaker-sine-dwell",
    duration_s=200.0 if QUICK else None,
    overrides={"imu.rate_hz": 1000.0} if QUICK else None,
)
# the state both carry: navigation, biases and beta, to keep the walk-through short (with
# filter.states left out both carry the grade's default, 51 states on this grade)
config = flexobs.configuration(overrides={"filter.states": ["beta"]})
eskf = flexobs.estimate(data, "eskf", smooth=True, config=config)
gtsam = flexobs.estimate(data, "gtsam", config=config)
print(eskf, gtsam)

# %% [markdown]
# ## beta: estimate and sigma from both
#
# The RTS solution of the filter and the batch smoother, in arcsec/g, with
# the data set's true values. A dwell makes the coefficients of its
# acceleration axis observable (`beta_x*` for an x dwell); the others stay
# at their prior sigma of 1 arcsec/g.

# %%
pe, pg = eskf.parameters, gtsam.parameters
names = [n for n in pe.index if n.startswith("beta_")]
print(f"{'':8s} {'true':>8s} {'ESKF+RTS':>10s} {'sigma':>7s} {'GTSAM':>10s} {'sigma':>7s}")
for n in names:
    e, g = pe.loc[n], pg.loc[n]
    print(f"{n:8s} {e.truth:8.4f} {e.value:10.4f} {e.sigma:7.4f} {g.value:10.4f} {g.sigma:7.4f}")


# %%
def beta_figure() -> Figure:
    # a figure outside pyplot: shown once, as the cell's value
    fig = Figure(figsize=(7, 3.5))
    ax = fig.subplots()
    x = np.arange(len(names))
    for off, est, label in ((-0.15, eskf, "ESKF + RTS"), (0.15, gtsam, "GTSAM batch")):
        p = est.parameters.loc[names]
        ax.errorbar(
            x + off,
            p.value,
            yerr=3 * p.sigma,
            fmt="o",
            capsize=3,
            label=label,
        )
    ax.plot(x, pe.loc[names, "truth"], "k_", ms=14, label="true")
    ax.set_xticks(x, names)
    ax.set_ylabel("beta (arcsec/g), 3 sigma bars")
    ax.set_title("beta from the filter and the smoother")
    ax.legend()
    return fig


beta_figure()

# %% [markdown]
# ## Attitude error against truth
#
# The smoothed attitude of both estimators at their epochs, against the
# truth of the simulation.


# %%
def attitude_figure() -> Figure:
    # a figure outside pyplot: shown once, as the cell's value
    fig = Figure(figsize=(7, 3.5))
    ax = fig.subplots()
    for est, label in ((eskf, "ESKF + RTS"), (gtsam, "GTSAM batch")):
        err = est.errors(smoothed=True)
        assert err is not None  # simulated: the data set has truth
        ax.plot(err.t, np.degrees(np.linalg.norm(err.attitude, axis=1)) * 3600.0, label=label)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("attitude error (arcsec)")
    ax.set_title("smoothed attitude error")
    ax.legend()
    return fig


attitude_figure()

# %% [markdown]
# ## Covariance of beta with the gyro biases
#
# Where the rectified products stay constant only `b_j + sum_i beta_ij Phi_i`
# is observable, so beta and the gyro biases are correlated; the dwells
# switched on and off separate them. The correlation of each estimated beta
# with the three gyro biases at the last epoch, from the full covariance in
# each result (`Result.covariance` of a block, or of two blocks for their
# cross-covariance).


# %%
def correlation(result: flexobs.Result) -> np.ndarray:
    sb = np.sqrt(np.diag(result.covariance("beta")))
    sg = np.sqrt(np.diag(result.covariance("gyro_bias")))
    return result.covariance("beta", "gyro_bias") / np.outer(sb, sg)


C_e, C_g = correlation(eskf), correlation(gtsam)
print("largest difference of the correlations:", float(np.abs(C_e - C_g).max()))


def correlation_figure() -> Figure:
    fig = Figure(figsize=(7, 3.5))
    axes = fig.subplots(1, 2)
    for ax, C, label in ((axes[0], C_e, "ESKF"), (axes[1], C_g, "GTSAM")):
        ax.imshow(C, vmin=-1, vmax=1, cmap="RdBu")
        ax.set_xticks(range(3), ["b_gx", "b_gy", "b_gz"])
        ax.set_yticks(range(len(names)), names)
        ax.set_title(f"corr(beta, gyro bias), {label}")
    return fig


correlation_figure()
