r"""Statistical consistency of the filter over seeded runs (NEES and beta errors).

Each run simulates a scenario with its own seed, draws the true flexure
coefficients from the filter's prior and the filter's initial errors from its
initial covariance, runs the ESKF, and records per filter epoch the
normalized estimation error squared ``e^T P^-1 e`` over every state
(navigation errors against truth and sensor parameters against their true
values). Over ``N`` runs the average NEES of ``n`` states must lie in the
two-sided 95% chi-square interval ``[chi2(0.025, N n) / N, chi2(0.975, N n) / N]``
at most epochs, and the beta errors within 3 sigma for nearly all pairs
(``../shared/design/reliability.md``).

The scenario is the caller's; for a fair test it should hold only errors the
filter models (the variants here switch misalignment, scale factor, pulse
quantization and the Gauss-Markov bias parts off). Failed runs are counted
and reported, never dropped.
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
from flexobs.estimators.config import EskfConfig, load_config
from flexobs.estimators.eskf import run_eskf
from flexobs.estimators.problem import InitialState, initial_from_file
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
"""Scenario overrides that leave the IMU with only the errors the filter models."""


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
    overrides = {**MODELLED_ONLY, **case.overrides, "imu.flexure_arcsec_per_g": beta}
    scn, text = sc.load(case.scenario, overrides)
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        path = Path(tmp) / "run.h5"
        sm.run(sm.prepare(scn, text, seed=sim_seed, duration=case.duration), path)
        with open_dataset(path) as src:
            info, truth = src.info, src.truth
            h = 1.0 / info.imu_rate_hz
            t_first = float(src.read_imu(0, 1).t[0])
            exact = initial_from_file(info, config, h, t_first)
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
    k = L.slice("beta")
    out["beta_z"] = (err[-1, k] / np.sqrt(np.diag(P[-1])[k])).tolist()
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


def gate(runs: list[dict[str, Any]], n_states: int) -> dict[str, Any]:
    """The consistency figures of a set of runs (failed ones counted, not dropped)."""
    ok = [r for r in runs if r["status"] == "ok"]
    failed = [r for r in runs if r["status"] != "ok"]
    if not ok:
        return {"runs": len(runs), "failed": len(failed), "passed": False}
    m = min(len(r["nees"]) for r in ok)
    nees = np.array([r["nees"][:m] for r in ok])
    N = len(ok)
    lo = chi2.ppf(0.025, N * n_states) / N
    hi = chi2.ppf(0.975, N * n_states) / N
    mean = nees.mean(axis=0)
    inside = float(np.mean((mean >= lo) & (mean <= hi)))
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
        "beta_within_3_sigma": within,
        "passed": bool(not failed and inside >= 0.9 and within >= 0.99),
    }
