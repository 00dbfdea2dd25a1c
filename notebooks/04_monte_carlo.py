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
# # A Monte Carlo campaign: how well is beta estimated, and is the filter honest about it?
#
# A campaign (``flexobs montecarlo SPEC.toml -o DIR``, or ``flexobs.montecarlo``)
# runs many seeded simulate-and-estimate runs and writes ``runs.csv`` (one row
# per run and estimator) and ``summary.json`` (the statistics per estimator).
# This notebook reads that folder back (``flexobs.campaign``) and shows the
# beta errors against their sigma, the NEES and NIS against their chi-square
# bands, the beta RMSE against the Cramér-Rao
# bound, and the attitude drift left over a free-inertial window by each
# estimator.
#
# Set ``FLEXOBS_CAMPAIGN`` to a campaign folder to read it; otherwise the
# notebook runs a small campaign of its own (``FLEXOBS_NOTEBOOK_QUICK=1``: a
# tiny one, seconds long).

# %%
# %matplotlib inline
import os
import tempfile
from pathlib import Path

import numpy as np

import flexobs

QUICK = os.environ.get("FLEXOBS_NOTEBOOK_QUICK", "") not in ("", "0")

# %% [markdown]
# ## The campaign
# The lab shaker, the six beta drawn per run from a normal distribution of
# 1 arcsec/g, and two filters on the same data: with and without the flexure
# states. Both withhold every aiding over a window of the run, so their
# navigation is free inertial there and the drift left by an unestimated beta
# shows.

# %%
SPEC = """
scenario = "shaker-sine-dwell"
duration_s = {duration}
runs = {runs}
seed = 4

[set]
"imu.rate_hz" = {rate}

[[draw]]
keys = ["imu.flexure_arcsec_per_g"]
distribution = "normal"
sigma = 1.0

[[estimator]]
name = "flexure"
method = "eskf"
smooth = true
set = {{ "aiding.outages_s" = [[{a}, {b}]] }}

[[estimator]]
name = "plain"
method = "eskf"
smooth = true
set = {{ "filter.states" = [], "aiding.outages_s" = [[{a}, {b}]] }}
"""
given = os.environ.get("FLEXOBS_CAMPAIGN")
if given:
    folder = Path(given)
else:
    settings = (
        dict(duration=20, runs=4, rate=500.0, a=12.0, b=18.0)
        if QUICK
        else dict(duration=140, runs=20, rate=1000.0, a=110.0, b=130.0)
    )
    work = Path(tempfile.mkdtemp(prefix="flexobs-mc-"))
    (work / "campaign.toml").write_text(SPEC.format(**settings), encoding="utf-8")
    folder = work / "campaign"
    flexobs.montecarlo(work / "campaign.toml", folder, workers=1 if QUICK else None, report=False)
campaign = flexobs.campaign(folder)
figures = campaign.figures()
print(campaign)
campaign.runs.head()

# %% [markdown]
# ## Beta errors against their sigma
# For a consistent estimator, (estimate - truth) / sigma is standard normal:
# within the dashed 3-sigma lines in all but about 0.3% of the runs.

# %%
figures["beta_errors"]

# %% [markdown]
# ## NEES and NIS against their bands
# The NEES averaged over N runs of n states must lie in the 95% band of
# chi2(N n) / N at most epochs; each aiding stream's mean NIS in the band of
# its mean.

# %%
for e in campaign.estimators.itertuples():
    print(
        f"{e.estimator:>8}: mean NEES {e.nees_mean:.1f} for {e.states} states, "
        f"{100 * e.fraction_in_band:.0f}% of epochs in band; gate "
        f"{'passed' if e.consistent else 'not passed'}"
    )
figures["nees"]

# %%
figures["nis"]

# %% [markdown]
# ## RMSE against the Cramér-Rao bound
# The bound is the filter's covariance (the posterior Cramér-Rao bound of the
# linearized model); an efficient, consistent estimator's RMSE sits on it.

# %%
flex = campaign.parameters("flexure")
beta = flex[flex.index.str.startswith("beta_")]
for name, p in beta.iterrows():
    ratio = p.rmse / p.crlb if p.crlb else np.nan
    print(f"{name}: RMSE {p.rmse:.3f}, CRLB {p.crlb:.3f} arcsec/g, ratio {ratio:.2f}")
figures["rmse_crlb"]

# %% [markdown]
# ## Residual drift by estimator
# The attitude error gathered over the free-inertial window: the filter that
# estimated beta corrects the flexure drift; the plain one carries it.

# %%
figures["drift"]
