r"""The GTSAM batch smoother against ESKF + RTS on the same data, and through the CLI.

On the first 140 s of ``shaker-sine-dwell`` (WGS-84, a lab at 37.5 deg, rest
then an x-axis dwell with linear and angular vibration in phase, then in
quadrature; 1 kHz IMU, seed 2 of the scenario) both estimators solve the same
linear-Gaussian problem to first order: the same increments, the same noise,
the same priors and measurements. The RTS smoother of the closed-loop filter
and the batch smoother must therefore give the same beta: within 0.2 of the
smaller sigma, and sigmas within 10% (measured: beta within 3e-5 sigma and
its sigmas within 3e-5; gyro biases within 1e-4 sigma; accelerometer biases
within 2e-3 sigma, their sigmas within 0.5%; attitude within 0.005 sigma).
What separates them is second order: the filter relinearizes at each epoch
about its own corrected solution and predicts the covariance with the
transition of the whole stretch, the smoother relinearizes the whole path at
its solution; the frame corrections of the smoother are evaluated on the
filter's path (``docs/estimation.md``). The smoother runs with its WGS-84 frame
couplings (the default): while its linear factors had GTSAM's constrained noise model
(a sigma below 1e-8), Levenberg-Marquardt stopped short of the optimum of the graph
with them and ``beta_xy`` ended 0.25 sigma from ESKF + RTS; now within 2e-4 sigma.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _smoother_checks import assert_agrees_with_rts

from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.datasets.h5io import open_dataset
from flexobs.estimators.config import load_config, resolve_model
from flexobs.estimators.eskf import EskfResult, run_eskf
from flexobs.estimators.rts import rts_smooth
from flexobs.estimators.smoother import run_smoother
from flexobs.estimators.smoother.batch import smoother_states
from flexobs.experiments.cli import main
from flexobs.experiments.results import read_result

LAG_S = 10.0
# the grade's default (51 states: Gauss-Markov bias parts, beta, scale factors,
# misalignments, g-sensitivity and rectification of both triads), which both estimators carry
STATES: dict[str, Any] = {}


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    scn, text = sc.load("shaker-sine-dwell", {"imu.rate_hz": 1000.0})
    path = tmp_path_factory.mktemp("smoother") / "shaker.h5"
    sm.run(sm.prepare(scn, text, duration=140.0), path)
    return path


@pytest.fixture(scope="module")
def runs(data: Path) -> dict[str, Any]:
    config = load_config(None, STATES)
    with open_dataset(data) as src:
        eskf = run_eskf(src, config)
        gtsam = run_smoother(src, config)
        out = {"eskf": eskf, "gtsam": gtsam}
        # the smoother's initial guess is a filter run: the same one (before RTS) serves
        for mode in ("incremental", "fixed-lag"):
            c = load_config(None, {**STATES, "smoother.mode": mode, "smoother.lag_s": LAG_S})
            out[mode] = run_smoother(src, c, filter_run=eskf)
        rts_smooth(eskf)
    return out


def test_batch_smoother_converges(runs: dict[str, Any]) -> None:
    g: EskfResult = runs["gtsam"]
    assert g.ok, g.reason
    assert g.method == "gtsam"
    c = g.counts
    assert 1 <= c["lm_iterations"] < 20
    assert c["lm_final_error"] < c["lm_initial_error"]
    # at the nominal path the factors predict what the mechanization does
    assert c["max_frame_residual"] < 1e-9
    # with the WGS-84 frame couplings (the default)
    assert c["frame_couplings"] is True


def test_beta_agrees_with_eskf_rts(runs: dict[str, Any]) -> None:
    e: EskfResult = runs["eskf"]
    g: EskfResult = runs["gtsam"]
    assert e.smoothed is not None and g.smoothed is not None
    sl = e.layout.slice("beta")
    b_e, s_e = e.smoothed["params"][0, sl.start - 9 : sl.stop - 9], e.smoothed["sigma"][0, sl]
    b_g, s_g = g.epoch_params[0, sl.start - 9 : sl.stop - 9], g.epoch_sigma[0, sl]
    assert np.all(np.abs(b_g - b_e) <= 0.2 * np.minimum(s_e, s_g))
    np.testing.assert_allclose(s_g, s_e, rtol=0.10)
    # the dwell makes beta_xy and beta_xz observable: posterior well below the prior
    prior = s_e[2]
    assert s_e[0] < 0.3 * prior and s_e[1] < 0.3 * prior
    # beta is one variable: its marginal is the same at every keyframe
    sig = g.epoch_sigma[:, sl]
    np.testing.assert_allclose(sig, np.broadcast_to(sig[0], sig.shape), rtol=1e-6)


def test_every_sensor_state_and_attitude_agree_with_eskf_rts(runs: dict[str, Any]) -> None:
    """Every sensor block of the 51 states, at every epoch (measured on this run: within 0.01
    sigma, sigmas within 2e-4)."""
    e: EskfResult = runs["eskf"]
    blocks = tuple(b.name for b in e.layout.sensor_blocks)
    assert len(blocks) == 11 and e.layout.size == 51
    assert runs["gtsam"].layout.names == e.layout.names
    assert_agrees_with_rts(e, runs["gtsam"], blocks, 0.1)


def test_causal_covariance_is_the_filters(runs: dict[str, Any]) -> None:
    """Each keyframe's covariance given the data up to it is the filter's at that epoch: the
    same linear-Gaussian problem, filtered. Every state within 10% at every epoch (measured
    on the first 90 s of this case: within 0.9%, the vertical velocity and position
    included); the prior at the first keyframe."""
    e: EskfResult = runs["eskf"]
    g: EskfResult = runs["gtsam"]
    assert g.P_causal is not None and g.P0 is not None
    np.testing.assert_allclose(g.P0, e.P0)
    np.testing.assert_allclose(g.P_causal[0], e.P0)
    sig = np.sqrt(np.diagonal(g.P_causal[1:], axis1=1, axis2=2))
    L = e.layout
    np.testing.assert_allclose(sig, e.epoch_sigma, rtol=0.10)
    # the data after a keyframe only add information
    beta = L.slice("beta")
    assert np.all(sig[:, beta] >= g.epoch_sigma[1:, beta] * (1 - 1e-6))


@pytest.mark.parametrize("mode", ["incremental", "fixed-lag"])
def test_incremental_modes_end_at_the_batch_beta(runs: dict[str, Any], mode: str) -> None:
    """iSAM2 and the fixed-lag smoother end within 0.1 sigma of batch for beta."""
    g: EskfResult = runs["gtsam"]
    r: EskfResult = runs[mode]
    assert r.ok, r.reason
    assert r.counts["mode"] == mode
    assert r.layout.size == 51  # the grade's default
    assert r.counts["update_ms_max"] >= r.counts["update_ms_median"] > 0.0
    sl = g.layout.slice("beta")
    p = slice(sl.start - 9, sl.stop - 9)
    s = g.epoch_sigma[-1, sl]
    assert np.all(np.abs(r.epoch_params[-1, p] - g.epoch_params[-1, p]) <= 0.1 * s)
    np.testing.assert_allclose(r.epoch_sigma[-1, sl], s, rtol=0.02)
    if mode == "fixed-lag":
        # each keyframe as it left the window: less data than batch had, never more
        att = slice(0, 3)
        assert np.all(r.epoch_sigma[:, att] >= g.epoch_sigma[:, att] * (1 - 1e-6))
        assert np.any(r.epoch_sigma[:-200, att] > 1.2 * g.epoch_sigma[:-200, att])


def test_incremental_reaches_the_batch_optimum(runs: dict[str, Any]) -> None:
    """iSAM2's final error is batch's (to 1e-4): attitudes relinearized past 1e-3 rad."""
    g: EskfResult = runs["gtsam"]
    r: EskfResult = runs["incremental"]
    assert r.counts["lm_final_error"] <= g.counts["lm_final_error"] * (1 + 1e-4)


def test_incremental_covariances_are_batchs(runs: dict[str, Any]) -> None:
    """iSAM2's result has the batch marginals and causal covariances: every state of the 51 at
    every keyframe within 1e-5 (measured on 90 s of this case: 1.6e-7, the Gauss-Markov gyro
    bias; the others within 3e-10). Both are computed from the whole graph at the solution;
    iSAM2's copies of beta change the graph by a millionth of beta's prior sigma."""
    g: EskfResult = runs["gtsam"]
    r: EskfResult = runs["incremental"]
    assert r.layout.size == 51
    np.testing.assert_allclose(r.epoch_sigma, g.epoch_sigma, rtol=1e-5)
    assert r.P_causal is not None and g.P_causal is not None
    s_r = np.sqrt(np.diagonal(r.P_causal, axis1=1, axis2=2))
    s_g = np.sqrt(np.diagonal(g.P_causal, axis1=1, axis2=2))
    np.testing.assert_allclose(s_r, s_g, rtol=1e-5)


class _Outliers:
    """A data source whose fixed-position fixes in a time window are moved by ``offset`` m north."""

    def __init__(self, src: Any, window: tuple[float, float], offset: float) -> None:
        self._src, self._window, self._offset = src, window, offset

    def __getattr__(self, name: str) -> Any:
        return getattr(self._src, name)

    @property
    def fixed_position(self) -> Any:
        fp = self._src.fixed_position
        pos = np.array(fp.position, dtype=float)
        sel = (fp.t >= self._window[0]) & (fp.t <= self._window[1])
        pos[sel, 0] += self._offset / 6.37e6  # latitude, rad
        return dataclasses.replace(fp, position=pos)


def test_huber_kernel_downweights_outliers(data: Path, runs: dict[str, Any]) -> None:
    """Two seconds of fixed-position fixes 5 cm off (their sigma is 1 mm): with the Huber kernel
    at the gate's quantile they are flagged and beta stays where the clean data put it."""
    clean: EskfResult = runs["gtsam"]
    config = load_config(None, {**STATES, "smoother.robust": True})
    window = (100.0, 102.0)
    with open_dataset(data) as src:
        bad = _Outliers(src, window, 0.05)
        robust = run_smoother(bad, config, filter_run=runs["eskf"])
        plain = run_smoother(bad, load_config(None, STATES), filter_run=runs["eskf"])
    assert robust.ok and plain.ok
    inn = robust.innovations["fixed_position"]
    inside = (inn["t"] >= window[0]) & (inn["t"] <= window[1])
    assert not np.any(inn["accepted"][inside])
    assert np.mean(inn["accepted"][~inside]) > 0.99
    assert robust.counts["rejected"]["fixed_position"] >= int(inside.sum())
    assert plain.counts["rejected"] == {}
    k = np.searchsorted(clean.epoch_t, 101.0)
    d_robust = abs(robust.epoch_dx[k, 6] - clean.epoch_dx[k, 6])
    d_plain = abs(plain.epoch_dx[k, 6] - clean.epoch_dx[k, 6])
    assert d_robust < 0.2 * d_plain


def test_unconverged_run_is_failed_with_its_reason(
    data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """One Levenberg-Marquardt iteration is not enough here (batch needs 2 or more): the run
    is marked failed with the reason, the result is still written, the exit status is 1."""
    out = tmp_path / "failed.h5"
    argv = ["estimate", str(data), "--method", "gtsam", "--set", "smoother.max_iterations=1"]
    argv += ["--set", 'filter.states=["beta"]']
    assert main([*argv, "-o", str(out), "--json"]) == 1
    s = json.loads(capsys.readouterr().out)
    assert s["status"] == "failed"
    assert "did not converge in 1 iterations" in s["reason"]
    r = read_result(out)
    assert r.attrs["status"] == "failed" and r.attrs["reason"] == s["reason"]


def test_default_states_are_the_grades_blocks_the_smoother_carries(
    data: Path, runs: dict[str, Any]
) -> None:
    """With ``filter.states`` left out, the navigation grade selects 51 filter states
    (``default_states``); the smoother carries all of them and names none as left out."""
    config = load_config(None, {})
    with open_dataset(data) as src:
        chosen, left_out = smoother_states(config, src.info.sensor_model)
        full = resolve_model(config, src.info.sensor_model).layout
    assert left_out == ()
    assert chosen.filter.states == full.optional
    assert "grade_blocks_not_carried" not in runs["gtsam"].counts


def test_cli_gtsam_writes_the_filters_result(
    data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The WGS-84 shaker through ``flexobs estimate --method gtsam`` with the frame couplings
    on (the default, set here all the same) to the result file: the filter's ``--json`` keys,
    export, plot and ``flexobs observability`` read it."""
    out_g, out_e = tmp_path / "g.h5", tmp_path / "e.h5"
    states = ["--set", 'filter.states=["beta"]']
    argv = ["estimate", str(data), *states, "--method", "gtsam", "-o", str(out_g), "--json"]
    assert main([*argv, "--set", "smoother.frame_couplings=true"]) == 0
    s_g = json.loads(capsys.readouterr().out)
    assert s_g["counts"]["frame_couplings"] is True
    assert s_g["counts"]["max_frame_residual"] < 1e-9
    assert main(["estimate", str(data), *states, "--smooth", "-o", str(out_e), "--json"]) == 0
    s_e = json.loads(capsys.readouterr().out)
    assert s_g.keys() == s_e.keys()
    assert s_g["parameters"].keys() == s_e["parameters"].keys()
    assert s_g["method"] == "gtsam" and s_e["method"] == "eskf"
    assert s_g["metrics"]["smoothed"].keys() == s_e["metrics"]["smoothed"].keys()
    r = read_result(out_g)
    assert r.attrs["method"] == "gtsam" and r.attrs["status"] == "ok"
    n = len(r.state_names)
    assert r.epochs["covariance_last"].shape == (n, n)
    assert r.epochs["sigma"].shape == (r.epochs["t"].size, n)
    assert r.nav["t"].size == s_g["counts"]["nav_steps"]
    csv_path = tmp_path / "g.csv"
    assert main(["export", str(out_g), "--csv", str(csv_path)]) == 0
    assert main(["plot", str(out_g), "-o", str(tmp_path / "g.png")]) == 0
    capsys.readouterr()
    assert main(["observability", str(out_g), "--json"]) == 0
    obs = json.loads(capsys.readouterr().out)
    assert obs["source"] == "filtered"
    assert len(obs["coefficients"]) == 6
    # the dwell makes beta_xy and beta_xz observable (test_beta_agrees_with_eskf_rts)
    assert sorted(c["class"] for c in obs["coefficients"].values()).count("observable") == 2
    assert all(0.0 < c["ratio"] <= 1.0 + 1e-9 for c in obs["coefficients"].values())
    # --mode and --lag-s belong to the smoother
    assert main(["estimate", str(data), "--mode", "batch", "-o", str(tmp_path / "x.h5")]) == 2
    assert "apply to --method gtsam" in capsys.readouterr().err


def test_observability_reads_the_smoother_as_the_filter(
    data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``flexobs observability`` on the smoother's result and on the filter's (with RTS), same
    data and states: the same classes for every coefficient and direction, sigma ratios within
    0.01 and the variance removed per segment within 0.01 of the prior (measured: 2e-4 and
    3e-4). The smoother's per-keyframe covariance read here is its causal one."""
    out_g, out_e = tmp_path / "g.h5", tmp_path / "e.h5"
    assert main(["estimate", str(data), "--method", "gtsam", "-o", str(out_g)]) == 0
    assert main(["estimate", str(data), "--smooth", "-o", str(out_e)]) == 0
    capsys.readouterr()
    reports = []
    for out in (out_g, out_e):
        assert main(["observability", str(out), "--json"]) == 0
        reports.append(json.loads(capsys.readouterr().out))
    g, e = reports
    assert g["source"] == e["source"] == "filtered"
    for name, c in e["coefficients"].items():
        assert g["coefficients"][name]["class"] == c["class"], name
        assert abs(g["coefficients"][name]["ratio"] - c["ratio"]) <= 0.01, name
        assert g["coefficients"][name]["prior_sigma"] == pytest.approx(c["prior_sigma"])
    assert [d["class"] for d in g["directions"]] == [d["class"] for d in e["directions"]]
    for dg, de in zip(g["directions"], e["directions"], strict=True):
        assert abs(dg["ratio"] - de["ratio"]) <= 0.01
    # the dwell makes two coefficients observable, the rest stay at their prior
    assert sorted(c["class"] for c in e["coefficients"].values()).count("observable") == 2
    for sg, se in zip(g["segments"], e["segments"], strict=True):
        assert sg["name"] == se["name"]
        for name, v in se["coefficients"].items():
            assert abs(sg["coefficients"][name] - v) <= 0.01, (se["name"], name)
    for name, row in e["bias_correlation"].items():
        for axis, v in row.items():
            assert abs(g["bias_correlation"][name][axis] - v) <= 0.02, (name, axis)
    r = read_result(out_g)
    assert set(r.covariance) == {"filtered", "smoothed", "prior"}
    n = len(r.state_names)
    assert r.covariance["prior"]["full"].shape == r.covariance["smoothed"]["final"].shape == (n, n)
