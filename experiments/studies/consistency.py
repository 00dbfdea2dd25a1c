r"""Statistical consistency of the filter over seeded runs (NEES and beta errors).

Each run simulates a scenario with its own seed, draws the true flexure
coefficients from the filter's prior and the filter's initial errors from its
initial covariance, runs the ESKF, and records per filter epoch the
normalized estimation error squared ``e^T P^-1 e`` over every state
(navigation errors against truth and sensor parameters against their true
values, the biases against the total bias the truth records), each state's
squared error over its variance, and each aiding stream's NIS. Over ``N``
runs the average NEES of ``n`` states must lie in the two-sided 95%
chi-square interval ``[chi2(0.025, N n) / N, chi2(0.975, N n) / N]`` at most
epochs, each state's average in that of ``N`` degrees of freedom (for all
states together: Bonferroni-corrected), each
stream's mean NIS in that of all its innovations, and the beta errors within
3 sigma for nearly all pairs.

By default every error of the grade is on and the filter carries the blocks
the grade selects; ``MODELLED_ONLY`` switches the IMU down to the errors of
the classical 21-state filter. Failed runs are counted and reported, never
dropped.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import chi2

from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.datasets.h5io import open_dataset
from flexobs.estimators import evaluation as ev
from flexobs.estimators.alignment import InitialState, initial_state
from flexobs.estimators.config import EskfConfig, load_config
from flexobs.estimators.eskf import run_eskf
from flexobs.models.earth import FlatEarth, Wgs84
from flexobs.models.flexure import BETA_NAMES
from flexobs.models.rotations import quat_multiply, rotvec_to_quat

MODELLED_ONLY = {
    "imu.gyro_bias_instability_deg_per_hr": 0.0,
    "imu.accel_bias_instability_micro_g": 0.0,
    "imu.gyro_scale_factor_ppm": 0.0,
    "imu.accel_scale_factor_ppm": 0.0,
    "imu.gyro_misalignment_arcsec": 0.0,
    "imu.accel_misalignment_arcsec": 0.0,
    "imu.quantization": False,
}
"""Scenario overrides that leave the IMU with the errors of the classical 21-state filter
(a case's ``overrides`` can take them; by default every error of the grade is on and
the filter carries the blocks the grade selects)."""


@dataclass(frozen=True)
class Case:
    """A consistency case: a scenario, its overrides, and the filter configuration."""

    name: str
    scenario: str
    overrides: dict[str, Any]
    config: dict[str, Any]
    duration: float | None = None


def run_one(case: Case, root_seed: int, run: int, folder: str | None = None) -> dict[str, Any]:
    """One seeded run; returns its NEES per epoch and beta z-scores (or its failure)."""
    seq = np.random.SeedSequence(root_seed, spawn_key=(run,))
    sim_seed = int(seq.generate_state(1)[0])
    rng = np.random.default_rng(seq.spawn(1)[0])
    config: EskfConfig = load_config(None, case.config)
    beta_sigma = config.noise.beta_arcsec_per_g
    beta = dict(zip(BETA_NAMES, rng.normal(0.0, beta_sigma, 6).round(6).tolist(), strict=True))
    overrides = {**case.overrides, "imu.flexure_arcsec_per_g": beta}
    scn, text = sc.load(case.scenario, overrides)
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        path = Path(tmp) / "run.h5"
        sm.run(sm.prepare(scn, text, seed=sim_seed, duration=case.duration), path)
        with open_dataset(path) as src:
            info, truth = src.info, src.truth
            h = 1.0 / info.imu_rate_hz
            exact = initial_state(src, config, h)
            init = _perturbed(exact, info.frame, rng)
            result = run_eskf(src, config, initial=init)
    out: dict[str, Any] = {"run": run, "seed": sim_seed, "status": result.status}
    if not result.ok or truth is None:
        out["reason"] = result.reason or "no truth"
        return out
    L = result.layout
    idx = result.epoch_index - 1
    e = ev.errors(
        result.frame,
        truth,
        result.epoch_t,
        result.nav_position[idx],
        result.nav_v[idx],
        result.nav_q[idx],
    )
    true = ev.true_parameters_at(L, info.truth_parameters, truth, e["t"])
    assert true is not None
    err = np.concatenate(
        [e["attitude"], e["velocity"], e["position"], true - result.epoch_params[e["index"]]],
        axis=1,
    )
    P = result.P_post[e["index"]]
    out["t"] = e["t"]
    out["nees"] = ev.nees(err, P)
    # per state, the squared error over its own variance: where an inconsistency sits
    out["z2_mean"] = np.mean(err**2 / np.diagonal(P, axis1=1, axis2=2), axis=0).tolist()
    out["z2"] = err**2 / np.diagonal(P, axis1=1, axis2=2)
    out["states"] = L.size
    k = L.slice("beta")
    out["beta_z"] = (err[-1, k] / np.sqrt(np.diag(P[-1])[k])).tolist()
    # each aiding stream's NIS (prior innovation covariance), every innovation counted
    out["nis"] = {
        name: (float(np.sum(inn["nis"])), int(inn["nis"].size), int(inn["residual"].shape[1]))
        for name, inn in result.innovations.items()
        if inn["nis"].size
    }
    return out


def _perturbed(exact: InitialState, frame: str, rng: np.random.Generator) -> InitialState:
    """The filter's initial state: the truth moved by an error drawn from its 1-sigma."""
    d_att = rng.standard_normal(3) * exact.attitude_sigma
    d_vel = rng.standard_normal(3) * exact.velocity_sigma
    d_pos = rng.standard_normal(3) * exact.position_sigma
    earth = FlatEarth() if frame == "flat" else Wgs84()
    # estimate = truth minus error: C_hat = exp(-[dth x]) C
    q = quat_multiply(rotvec_to_quat(-d_att), exact.q_nb)
    pos = earth.displace(exact.position, -d_pos)
    return InitialState(
        exact.index,
        exact.t,
        pos,
        exact.v_n - d_vel,
        q,
        exact.attitude_sigma,
        exact.velocity_sigma,
        exact.position_sigma,
        "truth with a drawn initial error",
    )


def gate(runs: list[dict[str, Any]], n_states: int | None = None) -> dict[str, Any]:
    """The consistency figures of a set of runs (failed ones counted, not dropped).

    Pooled NEES against the two-sided 95% chi-square interval of ``N n``
    degrees of freedom over ``N`` at each epoch; each state's normalised
    squared error averaged over the runs and epochs against that of ``N``,
    Bonferroni-corrected over the ``n`` states; each aiding stream's mean NIS
    against that of all its innovations; beta errors within 3 sigma.
    ``n_states`` defaults to the runs' own state count.
    """
    ok = [r for r in runs if r["status"] == "ok"]
    failed = [r for r in runs if r["status"] != "ok"]
    if not ok:
        return {"runs": len(runs), "failed": len(failed), "passed": False}
    n_states = int(ok[0]["states"]) if n_states is None else n_states
    m = min(len(r["nees"]) for r in ok)
    nees = np.array([r["nees"][:m] for r in ok])
    N = len(ok)
    lo = chi2.ppf(0.025, N * n_states) / N
    hi = chi2.ppf(0.975, N * n_states) / N
    mean = nees.mean(axis=0)
    inside = float(np.mean((mean >= lo) & (mean <= hi)))
    # each state's squared error over its variance, averaged over runs and epochs, in the
    # chi-square interval of N runs, Bonferroni-corrected over the states: 95% for all of
    # them together (a weakly observed state keeps its run's draw for the whole run)
    z2 = np.mean([np.mean(r["z2"][:m], axis=0) for r in ok], axis=0)  # (n_states,)
    a = 0.05 / n_states
    lo1, hi1 = chi2.ppf(a / 2, N) / N, chi2.ppf(1 - a / 2, N) / N
    per_state = (z2 >= lo1) & (z2 <= hi1)
    # the state furthest outside, in log ratio to the interval
    excess = np.maximum(np.log(lo1 / z2), np.log(z2 / hi1))
    worst = int(np.argmax(excess))
    nis: dict[str, dict[str, Any]] = {}
    for name in sorted({k for r in ok for k in r["nis"]}):
        total = sum(r["nis"][name][0] for r in ok if name in r["nis"])
        count = sum(r["nis"][name][1] for r in ok if name in r["nis"])
        dim = next(r["nis"][name][2] for r in ok if name in r["nis"])
        band = (chi2.ppf(0.025, count * dim) / count, chi2.ppf(0.975, count * dim) / count)
        nis[name] = {
            "mean": total / count,
            "expected": float(dim),
            "interval": [float(band[0]), float(band[1])],
            "inside": bool(band[0] <= total / count <= band[1]),
        }
    z = np.abs(np.array([r["beta_z"] for r in ok]))
    within = float(np.mean(z <= 3.0))
    return {
        "runs": len(runs),
        "failed": len(failed),
        "failures": [
            {"run": r["run"], "seed": r["seed"], "reason": r.get("reason")} for r in failed
        ],
        "states": n_states,
        "epochs": m,
        "interval": [float(lo), float(hi)],
        "epochs_inside": inside,
        "time_average_nees": float(mean.mean()),
        "state_interval": [float(lo1), float(hi1)],
        "state_mean": z2.tolist(),
        "worst_state": worst,
        "worst_state_mean": float(z2[worst]),
        "states_inside": bool(np.all(per_state)),
        "nis": nis,
        "beta_within_3_sigma": within,
        "passed": bool(
            not failed
            and inside >= 0.9
            and bool(np.all(per_state))
            and all(v["inside"] for v in nis.values())
            and within >= 0.99
        ),
    }
