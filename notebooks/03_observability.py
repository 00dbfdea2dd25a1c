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
# # Which flexure coefficients can a run learn, and from where?
#
# A navigation filter that carries the six flexure coefficients `beta_ij`
# learns each only as far as the data excite it: the gyro error of flexure is
# `sum_i beta_ij f_i w_i`, so a coefficient is observable where the rectified
# product of its acceleration axis `f_i` and the angular rate `w_i` changes
# while the gyro biases, which look the same when it stays constant, are held
# by something else. This notebook runs the filter on the laboratory shaker
# scenario `shaker-sine-dwell` (rests, then linear and angular vibration along
# one axis at a time, in phase and in quadrature) and reads the answer out of
# the result with `flexobs.observability` (`flexobs observability` on the
# command line, `docs/estimation.md`, "Observability"):
#
# - per coefficient, the posterior sigma against the prior sigma and its class:
#   `observable` (ratio <= 0.3), `weak` (0.3-0.9), `unobservable` (> 0.9);
# - the combinations of coefficients the run learned (the eigen-directions of
#   the prior-normalised covariance), and the correlation with the gyro biases;
# - where the information came from, phase by phase;
# - the same classification from the filter's linear system alone, without the
#   noise of the run (the covariance recursion and the observability Gramian).
#
# Run it with `jupytext --to notebook --execute` or open it in Jupyter with the
# jupytext extension. `FLEXOBS_NOTEBOOK_QUICK=1` keeps the first rest and the
# x-axis dwells only (200 s at 1 kHz).
#
# Then two questions that follow: what to fly so that the others become
# observable (`flexobs.design`, the excitation design, without simulating),
# and what drift is left after the correction (`flexobs.drift`).

# %%
# %matplotlib inline
import os

import numpy as np
from matplotlib.figure import Figure

import flexobs

QUICK = os.environ.get("FLEXOBS_NOTEBOOK_QUICK", "") not in ("", "0")
data = flexobs.simulate(
    "shaker-sine-dwell",
    seed=3,
    duration_s=200.0 if QUICK else None,
    overrides={"imu.rate_hz": 1000.0} if QUICK else None,
)
print(data)
for name, windows in data.summary()["phases"].items():
    print(f"  {name:<14} {', '.join(f'{a:g}-{b:g} s' for a, b in windows['windows'])}")

# the navigation states, the biases and beta: the smallest filter that answers the question
result = flexobs.estimate(data, config={"filter": {"states": ["beta"]}})
print(result)

# %% [markdown]
# ## Per coefficient
#
# The sigma ratio is the posterior 1-sigma over the prior 1-sigma (1 arcsec/g
# here). The x dwells rectify `f_x w_x`, which drives `beta_xy` and `beta_xz`
# (the flexure of the y and z gyros under an x acceleration); the other
# four stay near their prior where the run has no y or z dwell.

# %%
obs = flexobs.observability(result)
print(obs)
table = obs.coefficients
table.round(3)

# %%
observable = table[table["class"] == "observable"].index.tolist()
unobservable = table[table["class"] == "unobservable"].index.tolist()
print("observable:  ", ", ".join(observable) or "none")
print("unobservable:", ", ".join(unobservable) or "none")

# %% [markdown]
# ## Estimates against the truth
#
# The flexure coefficients the run learned sit within their sigma of the
# simulated truth; those it did not learn stay at the prior mean (zero) with
# the prior sigma, which the truth is inside too.


# %%
def estimate_figure() -> Figure:
    # a figure outside pyplot: shown once, as the cell's value
    p = result.parameters.loc[table.index]
    fig = Figure(figsize=(7, 3.5), layout="constrained")
    ax = fig.subplots()
    x = np.arange(len(p))
    ax.errorbar(x, p.value, yerr=3 * p.sigma, fmt="o", capsize=3, label="estimate, 3 sigma")
    ax.plot(x, p.truth, "k_", ms=14, label="true")
    ax.set_xticks(x, p.index)
    ax.set_ylabel("beta (arcsec/g)")
    ax.set_title("flexure coefficients: estimate and truth")
    ax.legend()
    return fig


estimate_figure()

# %% [markdown]
# ## Combinations
#
# A run can learn a combination of coefficients without learning each one:
# the directions of the prior-normalised covariance say which. Each row is a
# combination of `beta_ij / sigma0_ij` with its ratio and class, best learned
# first.

# %%
obs.directions[["combination", "ratio", "class"]]

# %% [markdown]
# ## Correlation with the gyro biases
#
# Where the rectified product stays constant only `b_j + sum_i beta_ij Phi_i`
# is seen; the rest between the dwells (no vibration) separates the bias from
# the flexure. What is left of the correlation at the end of the run:

# %%
obs.bias_correlation.round(2)

# %% [markdown]
# ## Where the information came from
#
# The fraction of each coefficient's prior variance removed in each flight
# phase: the rests teach nothing about beta, the x dwells teach the x
# coefficients, and the in-phase dwell (largest rectified product) most.

# %%
obs.segments.round(3)

# %%
figures = obs.figures()
figures["ratio_vs_time"]

# %%
figures["information_per_segment"]

# %%
figures["directions"]

# %% [markdown]
# ## Without the noise of the run
#
# The filter's covariance depends on the trajectory and the noise models, not
# on the noise realisation. The result keeps the filter's linear system
# (transitions, process noise, measurement information per epoch); the
# covariance recursion on it alone reproduces the filter's ratios, and the
# observability Gramian of beta (no process noise) gives the rank of what the
# whole run could teach, and with the priors of the other states a lower bound
# on the filter's ratio of each direction.

# %%
lin = obs.linear_system
assert lin is not None  # the ESKF keeps its linearisation
rec = lin["recursion"]
print(
    "covariance recursion vs the filter: largest ratio difference "
    f"{rec['max_ratio_difference_from_filter']:.1e}"
)
agree = all(rec["coefficients"][n]["class"] == table.loc[n, "class"] for n in table.index)
print("classes agree with the filter's:", agree)
w = lin["whole_run"]
print(f"Gramian of beta, whole run: rank {w['rank']} of {len(table)}; directions it sees:")
for d in lin["whole_run_with_priors"]["directions"]:
    print(f"  {d['ratio']:5.2f} {d['class']:<12} {d['combination']}")

# %% [markdown]
# ## Designing the excitation before flying
#
# The y and z coefficients need excitation of their own axes, which this
# short run does not have. `flexobs.design` asks the same question of
# profiles that have not been flown: the filter's covariance recursion along
# each profile, with the vibration entering through its mean rectified
# products, no kHz data and no noise realisation (`docs/design.md`). Here
# the flight with single-axis dwells (and, without `FLEXOBS_NOTEBOOK_QUICK`,
# the phase between linear and angular vibration and the dominant vibration
# axis): each profile's sigma ratio per coefficient, and the findings the
# tool draws from them.

# %%
sweep = flexobs.design(["dwell"] if QUICK else ["dwell", "phase", "dominant-axis"])
coefficients = sweep[sweep["kind"] == "coefficient"]
ratios = coefficients.pivot_table(index="profile", columns="name", values="ratio", sort=False)
print(ratios.round(2).to_string())
for finding in sweep.attrs["findings"]:
    print("-", finding)


# %%
def design_figure() -> Figure:
    # a figure outside pyplot: shown once, as the cell's value
    fig = Figure(figsize=(8, 0.4 * len(ratios) + 1.5), layout="constrained")
    ax = fig.subplots()
    im = ax.imshow(ratios.to_numpy(), vmin=0, vmax=1, cmap="viridis_r", aspect="auto")
    ax.set_xticks(range(ratios.shape[1]), ratios.columns)
    ax.set_yticks(range(ratios.shape[0]), ratios.index)
    fig.colorbar(im, ax=ax, label="posterior / prior sigma")
    ax.set_title("excitation design: sigma ratio per profile")
    return fig


design_figure()

# %% [markdown]
# ## The drift left after correction
#
# What the coefficients are for: the attitude drift that flexure causes in a
# free-inertial stretch. `flexobs.drift` runs, on the same data set, the plain
# filter (no flexure states), the flexure filter and an oracle with the true
# beta fixed, withholds every aiding over the windows given, and reports each
# one's attitude drift rate per axis, the flexure part of it from the sensed
# regressors, and the residual the flexure filter predicts from its beta
# covariance (`docs/drift.md`). The window lies in the x dwell in phase, where
# `f_x w_x` rectifies.

# %%
window = (95.0, 115.0)
drift = flexobs.drift(data, outages=[window], config={"filter": {"states": ["beta"]}})
drift.pivot_table(index="run", columns="axis", values="drift_deg_per_hr", sort=False).round(5)


# %%
def drift_figure() -> Figure:
    fig = Figure(figsize=(7, 3.5), layout="constrained")
    ax = fig.subplots()
    axes = list(dict.fromkeys(drift["axis"]))
    x = np.arange(len(axes))
    runs = list(dict.fromkeys(drift["run"]))
    for k, run in enumerate(runs):
        rows = drift[drift["run"] == run].set_index("axis").loc[axes]
        sigma = rows["predicted_sigma_deg_per_hr"].to_numpy()
        ax.bar(
            x + (k - 1) * 0.25,
            rows["flexure_deg_per_hr"],
            0.25,
            yerr=None if np.isnan(sigma).all() else sigma,
            label=run,
        )
    ax.set_xticks(x, axes)
    ax.set_ylabel("flexure drift (deg/hr)")
    ax.set_title(f"flexure part of the drift over {window[0]:g}-{window[1]:g} s")
    ax.legend()
    return fig


drift_figure()

# %% [markdown]
# The oracle's flexure part is zero by construction (the true beta is fixed);
# the plain filter carries all of `beta_true Phi`; the flexure filter carries
# what is left of `(beta_true - beta_hat) Phi` with the beta it had learned by
# the start of the window, which its beta covariance predicts (the error bars,
# `sqrt diag Phi P_beta Phi^T`). In this short run the window starts after
# half a minute of the x dwell, so the correction removes part of the drift
# only; a longer excitation, or the profile the design picks, removes more.
