"""One estimation run: data set in, result file and summary out.

What ``flexobs estimate`` and the main job share: open and validate the data
set, run the filter (and the smoother), compare with truth where the data set
has it, and assemble the result file and the ``--json`` summary.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexobs.datasets.h5io import open_dataset
from flexobs.errors import DataError
from flexobs.estimators import evaluation as ev
from flexobs.estimators.alignment import InitialState
from flexobs.estimators.config import EskfConfig, resolve_model
from flexobs.estimators.eskf import EskfResult, run_eskf
from flexobs.estimators.rts import rts_smooth
from flexobs.estimators.smoother import run_smoother
from flexobs.estimators.state import StateLayout
from flexobs.experiments.results import ResultFile, covariance_blocks


@dataclass
class Estimate:
    """A finished run: the filter's output, the file contents and the summary."""

    result: EskfResult
    file: ResultFile
    summary: dict[str, Any]


def _gnss_residual_rms(result: EskfResult) -> float | None:
    inn = result.innovations.get("gnss_position")
    if inn is None or inn["t"].size == 0:
        return None
    return float(np.sqrt(np.mean(np.sum(inn["residual"] ** 2, axis=1))))


def _resolved_config(config: EskfConfig, layout: StateLayout) -> dict[str, Any]:
    """The configuration as run: the state blocks the grade chose written out."""
    out: dict[str, Any] = config.model_dump(mode="json")
    out["filter"]["states"] = list(layout.optional)
    return out


def estimate(
    data: str | os.PathLike[str],
    config: EskfConfig,
    *,
    smooth: bool = False,
    method: str = "eskf",
    initial: InitialState | None = None,
    progress: Callable[[int], None] | None = None,
    on_start: Callable[[int], None] | None = None,
) -> Estimate:
    """Run the ESKF (and RTS smoother) or the GTSAM smoother on a data-set file.

    Parameters
    ----------
    data : path
        A flexobs data set (simulated or imported).
    config : EskfConfig
    smooth : bool
        Also run the RTS smoother (``method = "eskf"``).
    method : str
        ``"eskf"`` (the filter) or ``"gtsam"`` (the factor-graph smoother,
        mode from ``config.smoother``).
    initial : InitialState, optional
        Override the initial state (Monte Carlo).
    progress : callable, optional
        Called with the number of IMU samples done since the last call.
    on_start : callable, optional
        Called with the total number of IMU samples before the run starts.
    """
    with open_dataset(data) as src:
        try:
            resolve_model(config, src.info.sensor_model)  # configuration against the grade
            if method == "gtsam":
                # the smoother reads the samples twice: its initial guess, then the graph
                if on_start is not None:
                    on_start(2 * src.imu_count)
                result = run_smoother(src, config, initial=initial, progress=progress)
            else:
                if on_start is not None:
                    on_start(src.imu_count)
                result = run_eskf(src, config, initial=initial, progress=progress)
        except DataError as exc:
            if exc.file is not None:
                raise
            raise DataError(exc.problem, file=data, field=exc.field, row=exc.row) from None
        truth = src.truth
        info = src.info
        n_imu = src.imu_count
    if smooth and method == "eskf" and result.epoch_t.size > 1:
        rts_smooth(result)
    L = result.layout
    errors: dict[str, dict[str, Any]] = {}
    metrics: dict[str, Any] = {}
    if truth is not None:
        e = ev.errors(
            result.frame, truth, result.nav_t, result.nav_position, result.nav_v, result.nav_q
        )
        errors["nav"] = {k: v for k, v in e.items() if k != "index"}
        if result.method == "eskf":
            metrics["filter"] = ev.navigation_metrics(e)
        if result.smoothed is not None:
            s = result.smoothed
            es = ev.errors(result.frame, truth, s["t"], s["position"], s["v_n"], s["q_nb"])
            errors["smoothed"] = {k: v for k, v in es.items() if k != "index"}
            metrics["smoothed"] = ev.navigation_metrics(es)
    gnss_rms = _gnss_residual_rms(result)
    if gnss_rms is not None:
        metrics["rms_gnss_position_residual_m"] = gnss_rms
    params, sigmas = result.final_parameters(smoothed=result.smoothed is not None)
    table = ev.parameter_table(L, params, sigmas)
    # the parameters are reported at the end of the filter run (the start of the smoothed one)
    t_par = result.smoothed["t"][0] if result.smoothed is not None else result.epoch_t[-1]
    at = ev.true_parameters_at(L, info.truth_parameters, truth, np.array([t_par]))
    true = None if at is None else at[0]
    if true is not None:
        scale = L.user_scale()[L.sensors]
        for row, value, s in zip(table.values(), true, scale, strict=True):
            row["true"] = float(value / s)
        z = (params - true) / sigmas
        metrics["parameter_errors_within_3_sigma"] = int(np.count_nonzero(np.abs(z) <= 3.0))
        metrics["parameters"] = int(z.size)
    summary: dict[str, Any] = {
        "status": result.status,
        "reason": result.reason,
        "method": result.method,
        "smoothed": result.smoothed is not None,
        "states": list(L.names),
        "initialization": result.initialization,
        "parameters": table,
        "metrics": metrics,
        "counts": result.counts,
    }
    names = list(L.names)
    covariance: dict[str, dict[str, Any]] = {}
    marginals = covariance_blocks(names, result.P_post) if result.P_post.shape[0] else {}
    if marginals:
        # a filter's epochs are causal ("filtered"); a smoother's keyframe marginals are not,
        # and its causal covariances (what an online user had) are filtered
        if result.method == "eskf":
            covariance["filtered"] = {"t": result.epoch_t, **marginals, "final": result.P_post[-1]}
        else:
            covariance["smoothed"] = {"t": result.epoch_t, **marginals, "final": result.P_post[-1]}
            if result.P_causal is not None:
                covariance["filtered"] = {
                    "t": result.epoch_t,
                    **covariance_blocks(names, result.P_causal),
                    "final": result.P_causal[-1],
                }
        if result.P0 is not None:
            covariance["prior"] = {"full": result.P0, **covariance_blocks(names, result.P0)}
        if result.method == "eskf" and result.smoothed is not None and "P" in result.smoothed:
            covariance["smoothed"] = {
                "t": result.smoothed["t"],
                **covariance_blocks(names, result.smoothed["P"]),
            }
    linearisation = None
    if result.Q is not None and result.information is not None and result.P0 is not None:
        linearisation = {
            "t": result.epoch_t,
            "Phi": result.Phi,
            "Q": result.Q,
            "information": result.information,
            "P0": result.P0,
        }
    file = ResultFile(
        attrs={
            "method": result.method,
            "status": result.status,
            "reason": result.reason,
            "frame": result.frame,
            "initialization": result.initialization,
            "state_names": list(L.names),
            "state_units": list(L.units()),
            "state_scale": [float(x) for x in L.user_scale()],
            "counts": result.counts,
            "config": _resolved_config(config, L),
            "dataset": {
                "path": os.fspath(data),
                "scenario": info.scenario_name,
                "seed": info.seed,
                "flexobs_version": info.flexobs_version,
                "imu_samples": n_imu,
                "imu_rate_hz": info.imu_rate_hz,
                "phases": info.phases,
            },
            "truth_parameters": {
                k: (np.asarray(v).tolist() if isinstance(v, np.ndarray | list) else v)
                for k, v in info.truth_parameters.items()
            },
            "metrics": metrics,
            # the true sensor parameters where the parameters are reported (SI, state order):
            # a Gauss-Markov bias moves, so the stated constants alone are not its truth
            "parameters_true": None if true is None else [float(v) for v in true],
        },
        nav={
            "t": result.nav_t,
            "position": result.nav_position,
            "velocity_n": result.nav_v,
            "q_nb": result.nav_q,
            "sigma": result.nav_sigma,
        },
        epochs={
            "t": result.epoch_t,
            "dx": result.epoch_dx,
            "params": result.epoch_params,
            "sigma": result.epoch_sigma,
            "covariance_last": result.P_post[-1] if result.P_post.shape[0] else np.zeros((0, 0)),
        },
        smoothed=None
        if result.smoothed is None
        else {
            "t": result.smoothed["t"],
            "position": result.smoothed["position"],
            "velocity_n": result.smoothed["v_n"],
            "q_nb": result.smoothed["q_nb"],
            "params": result.smoothed["params"],
            "sigma": result.smoothed["sigma"],
        },
        innovations=result.innovations,
        errors=errors,
        covariance=covariance,
        linearisation=linearisation,
    )
    return Estimate(result, file, summary)
