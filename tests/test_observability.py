r"""Observability of beta: the covariance and the linear-system views, cases with known answers.

The flexure error of gyro ``j`` is ``sum_{i != j} beta_ij Phi_i`` with ``Phi_i`` the
integral of the rectified product ``f_i w_i`` (``docs/physics.md``). Three lab
cases, static IMU, sine dwells (linear and angular vibration about the same
axis, in phase, so ``f_i w_i`` rectifies), navigation-grade errors, seed 11:

(a) flat frame (no Earth rate), surveyed position only, dwells along x then y:
    the level gyros' coefficients ``beta_xy`` (``Phi_x`` into gyro y) and
    ``beta_yx`` are observable through the tilt; the heading gyro's
    ``beta_xz``, ``beta_yz`` are not (without Earth rate or horizontal
    acceleration nothing sees the heading), nor ``beta_zx``, ``beta_zy``
    (``Phi_z`` stays zero);
(b) one dwell along the x-y diagonal for the whole run, attitude reference and
    position: ``Phi_x = Phi_y``, so gyro z sees only ``beta_xz + beta_yz``:
    the sum is observable, the difference ``0.71 beta_xz - 0.71 beta_yz`` not,
    each of the two alone is ``weak`` (about 1/sqrt 2 of its prior);
(c) dwells along x, y, z and all three, switched on and off: all six observable.

Agreement of the two views (the bound, a theorem, not a tolerance): the
Gramian of the linear system with the priors and no process noise is the
information of the same filter with ``Q = 0``, whose covariance is below the
filter's in the positive semidefinite order; so its ratio is at most the
filter's for every coefficient and direction, and the classes agree in these
cases. The covariance recursion on the stored linear system reproduces the
filter's ratios to 1e-6.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.estimators import observability as ob
from flexobs.estimators.config import load_config
from flexobs.experiments.cli import main
from flexobs.experiments.estimate import estimate
from flexobs.experiments.reports import observability as rep
from flexobs.experiments.results import read_result, write_result
from flexobs.models.flexure import BETA_NAMES

SEED = 11

BASE = """
name = "lab-dwell"
description = "static IMU, sine dwells"
seed = {seed}

[earth]
model = "{earth}"

[mission]
initial_heading_deg = 30.0

[[mission.segment]]
phase = "rest"
duration_s = 60.0

[imu]
rate_hz = 400.0
grade = "navigation"
quantization = false

[imu.flexure_arcsec_per_g]
beta_xy = 0.8
beta_xz = -0.5

[fixed_position]
rate_hz = 10.0
sigma_m = 0.001

[truth]
rate_hz = 100.0
"""

ATTITUDE = """
[attitude_reference]
rate_hz = 10.0
sigma_arcsec = [0.5, 0.5, 0.5]
"""


def _sine(axes: tuple[int, ...], a: float, b: float) -> str:
    acc, rot, ph = [0.0] * 3, [0.0] * 3, [0.0] * 3
    for i in axes:
        acc[i], rot[i], ph[i] = 3.0, 240.0, -90.0
    return f"""
[[vibration.sine]]
frequency_hz = 20.0
accel_g = {acc}
rotation_arcsec = {rot}
rotation_phase_deg = {ph}
window_s = [{a}, {b}]
"""


CASES: dict[str, str] = {
    "heading-unobservable": BASE.format(seed=SEED, earth="flat")
    + _sine((0,), 5.0, 25.0)
    + _sine((1,), 30.0, 50.0),
    "sum-only": BASE.format(seed=SEED, earth="wgs84") + ATTITUDE + _sine((0, 1), 0.0, 60.0),
    "all-observable": BASE.format(seed=SEED, earth="wgs84")
    + ATTITUDE
    + _sine((0,), 5.0, 15.0)
    + _sine((1,), 20.0, 30.0)
    + _sine((2,), 35.0, 45.0)
    + _sine((0, 1, 2), 50.0, 55.0),
}

O, W, U = "observable", "weak", "unobservable"
EXPECTED_CLASSES: dict[str, dict[str, str]] = {
    "heading-unobservable": dict(zip(BETA_NAMES, (O, U, O, U, U, U), strict=True)),
    "sum-only": dict(zip(BETA_NAMES, (O, W, O, W, U, U), strict=True)),
    "all-observable": dict.fromkeys(BETA_NAMES, O),
}


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("obs")
    out = {}
    for name, text in CASES.items():
        data = folder / f"{name}.h5"
        sm.run(sm.prepare(sc.parse(text, name), text), data)
        est = estimate(data, load_config(None, {}), smooth=name == "sum-only")
        assert est.result.ok, est.result.reason
        out[name] = folder / f"{name}-result.h5"
        write_result(out[name], est.file)
    return out


def _report(path: Path) -> dict[str, Any]:
    return rep.analyse(read_result(path), path)


# --- numerics with closed forms -----------------------------------------------------------


def test_a_sum_known_exactly_leaves_the_difference_unobservable() -> None:
    sigma0 = 2.0
    prior = np.eye(6) * sigma0**2
    u = np.zeros(6)
    u[1] = u[3] = 1 / np.sqrt(2)  # (beta_xz + beta_yz) / sqrt 2, normalised coordinates
    info = 1e6 * np.outer(u, u) / sigma0**2
    P = np.linalg.inv(np.linalg.inv(prior) + info)
    dirs = ob.directions(ob.normalised(P, prior))
    assert ob.describe(dirs[0].weights, BETA_NAMES) == "0.71 beta_xz + 0.71 beta_yz"
    assert dirs[0].ratio == pytest.approx(1 / np.sqrt(1 + 1e6), rel=1e-6)
    names = {ob.describe(d.weights, BETA_NAMES) for d in dirs[1:]}
    assert "0.71 beta_xz - 0.71 beta_yz" in names
    assert names >= {"beta_xy", "beta_yx", "beta_zx", "beta_zy"}
    assert all(d.cls == "unobservable" for d in dirs[1:])
    ratios = ob.coefficient_ratios(P, prior)
    assert ratios[1] == pytest.approx(np.sqrt(0.5), rel=1e-5)  # half the variance of each stays


def test_classes_and_signs() -> None:
    assert [ob.classify(r) for r in (0.3, 0.31, 0.9, 0.91)] == [O, W, W, U]
    assert ob.describe(np.array([-0.6, 0.8, 0, 0, 0, 0]), BETA_NAMES) == (
        "0.80 beta_xz - 0.60 beta_xy"
    )


def _random_system(rng: np.random.Generator, K: int, n: int) -> ob.LinearSystem:
    Phi = np.eye(n)[None] + 0.1 * rng.standard_normal((K, n, n))
    A = rng.standard_normal((K, n, n))
    Q = 1e-3 * A @ np.swapaxes(A, 1, 2)
    H = rng.standard_normal((K, 2, n))
    Y = np.swapaxes(H, 1, 2) @ H / 0.25
    Y[::3] = 0.0  # epochs without measurements
    return ob.LinearSystem(Phi, Q, Y, np.diag(rng.uniform(0.5, 2.0, n)))


def test_covariance_recursion_is_the_kalman_filter() -> None:
    rng = np.random.default_rng(np.random.SeedSequence(7))
    s = _random_system(rng, 40, 5)
    P = s.P0.copy()
    for k in range(40):  # the textbook form: P- = Phi P Phi' + Q, gain, Joseph update
        P = s.Phi[k] @ P @ s.Phi[k].T + s.Q[k]
        if np.any(s.information[k]):
            w, V = np.linalg.eigh(s.information[k])
            H = (V[:, w > 1e-9] * np.sqrt(w[w > 1e-9])).T  # Y = H' H, R = I
            K = P @ H.T @ np.linalg.inv(H @ P @ H.T + np.eye(H.shape[0]))
            IKH = np.eye(5) - K @ H
            P = IKH @ P @ IKH.T + K @ K.T
    out = ob.covariance_recursion(s, [1, 3])
    np.testing.assert_allclose(out[-1], P[np.ix_([1, 3], [1, 3])], rtol=1e-8)


def test_gramian_is_the_stacked_observability_matrix() -> None:
    rng = np.random.default_rng(np.random.SeedSequence(8))
    s = _random_system(rng, 12, 4)
    (G,) = ob.gramians(s, [4, 12])
    rows, M = [], np.eye(4)
    for k in range(4, 12):  # O = [H_4; H_5 Phi_5; H_6 Phi_6 Phi_5; ...] in normalised units
        if k > 4:
            M = s.Phi[k] @ M
        w, V = np.linalg.eigh(s.information[k])
        rows.append((V * np.sqrt(np.maximum(w, 0))).T @ M)
    O_ = np.vstack(rows) * s.scale[None, :]
    np.testing.assert_allclose(G, O_.T @ O_, rtol=1e-9, atol=1e-9)


def test_beta_information_is_the_inverse_of_the_marginal() -> None:
    rng = np.random.default_rng(np.random.SeedSequence(9))
    A = rng.standard_normal((9, 9))
    G = A @ A.T + np.eye(9)
    bi = ob.beta_information(G, [3, 4, 5])
    np.testing.assert_allclose(bi.matrix, np.linalg.inv(np.linalg.inv(G)[3:6, 3:6]), rtol=1e-8)
    assert bi.rank == 3 and np.isfinite(bi.condition)


# --- cases with known answers -------------------------------------------------------------


@pytest.mark.parametrize("case", list(CASES))
def test_classes_of_the_known_cases(results: dict[str, Path], case: str) -> None:
    report = _report(results[case])
    got = {n: c["class"] for n, c in report["coefficients"].items()}
    assert got == EXPECTED_CLASSES[case]
    for c in report["coefficients"].values():
        assert c["unit"] == "arcsec/g" and c["prior_sigma"] == pytest.approx(1.0)


def test_sum_only_names_the_sum_and_the_difference(results: dict[str, Path]) -> None:
    report = _report(results["sum-only"])
    by_name = {d["combination"]: d for d in report["directions"]}
    assert by_name["0.71 beta_xz + 0.71 beta_yz"]["class"] == O
    assert by_name["0.71 beta_xz - 0.71 beta_yz"]["class"] == U
    assert by_name["0.71 beta_xz - 0.71 beta_yz"]["weights"]["beta_yz"] == -0.71
    assert by_name["beta_zx"]["class"] == U and by_name["beta_zy"]["class"] == U
    # with the vibration on throughout, beta_xy separates from gyro_bias_y only through the
    # bias prior; switching the dwells on and off separates them much better
    switched = _report(results["all-observable"])["bias_correlation"]["beta_xy"]["gyro_bias_y"]
    steady = report["bias_correlation"]["beta_xy"]["gyro_bias_y"]
    assert abs(steady) > 1.5 * abs(switched)
    assert "smoothed" in read_result(results["sum-only"]).covariance


@pytest.mark.parametrize("case", list(CASES))
def test_linear_system_agrees_with_the_filter(results: dict[str, Path], case: str) -> None:
    r = read_result(results[case])
    report = rep.analyse(r, results[case])
    lin = report["linear_system"]
    assert lin["recursion"]["max_ratio_difference_from_filter"] < 1e-6
    assert {n: c["class"] for n, c in lin["recursion"]["coefficients"].items()} == (
        EXPECTED_CLASSES[case]
    )
    assert sorted(d["combination"] for d in lin["recursion"]["directions"]) == sorted(
        d["combination"] for d in report["directions"]
    )
    # Q = 0 with the priors: information at least the filter's, so ratios at most its
    whole = lin["whole_run_with_priors"]
    P0 = r.covariance["prior"]["beta"]
    S = ob.normalised(r.covariance["filtered"]["beta"][-1], P0)
    for d in whole["directions"]:
        u = np.array([d["weights"][n] for n in BETA_NAMES])
        u /= np.linalg.norm(u)
        assert d["ratio"] <= np.sqrt(u @ S @ u) + 0.01  # weights rounded to 0.01
    classes_filter = sorted(d["class"] for d in report["directions"])
    assert sorted(d["class"] for d in whole["directions"]) == classes_filter
    if case == "all-observable":
        assert lin["whole_run"]["rank"] == 6
        assert lin["stripped"]["rank"] == 6
    if case == "heading-unobservable":
        # the heading gyro's and Phi_z's coefficients carry no information at all
        assert lin["whole_run"]["rank"] == 2
        assert lin["whole_run"]["condition"] is None


def test_information_comes_from_the_dwells(results: dict[str, Path]) -> None:
    report = rep.analyse(read_result(results["all-observable"]), results["all-observable"])
    segs = report["segments"]
    assert [s["name"] for s in segs] == ["rest"]  # one phase: the whole run
    removed = segs[0]["coefficients"]
    for n in BETA_NAMES:  # all that was removed, was removed in the one phase
        assert removed[n] == pytest.approx(1 - report["coefficients"][n]["ratio"] ** 2, abs=1e-9)


# --- the command ----------------------------------------------------------------------------


def test_command_json_and_figures(
    results: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "figs"
    assert main(["observability", str(results["all-observable"]), "--json", "-o", str(out)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert {"coefficients", "directions", "bias_correlation", "segments"} <= set(report)
    assert set(report["coefficients"]) == set(BETA_NAMES)
    assert len(report["directions"]) == 6
    for name in ("ratio_vs_time.png", "information_per_segment.png", "directions.png"):
        assert (out / name).stat().st_size > 1000
    assert not list(out.glob("*.tmp*"))
    assert main(["observability", str(results["sum-only"])]) == 0
    assert "0.71 beta_xz - 0.71 beta_yz" in capsys.readouterr().out


def test_command_refuses_bad_input(
    results: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = results["sum-only"].with_name("sum-only.h5")  # a data set, not a result
    failed = tmp_path / "failed.h5"
    failed.write_bytes(results["sum-only"].read_bytes())
    with h5py.File(failed, "r+") as f:
        f.attrs["status"] = "failed"
        f.attrs["reason"] = "diverged"
    nobeta = tmp_path / "nobeta.h5"
    r = read_result(results["sum-only"])
    r.attrs["state_names"] = [s for s in r.state_names if not s.startswith("beta_")]
    r.covariance = {}
    write_result(nobeta, r)
    for path, words in (
        (data, "not a flexobs estimation result"),
        (failed, "run failed"),
        (nobeta, "no beta states"),
        (tmp_path / "missing.h5", "no such file"),
    ):
        assert main(["observability", str(path)]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and words in err and str(path.name) in err


def test_equal_segments_without_phases_and_a_smoother_only_result(
    results: dict[str, Path],
) -> None:
    path = results["sum-only"]
    r = read_result(path)
    r.attrs["dataset"]["phases"] = {}
    r.covariance.pop("filtered")  # what a smoother that keeps only its marginals writes
    r.linearisation = None
    report = rep.analyse(r, path, segment_count=4)
    assert report["source"] == "smoothed"
    assert [s["name"] for s in report["segments"]] == [f"segment {i}" for i in range(1, 5)]
    # the segments tile the run, so what they removed adds up to what the run removed
    # (from the prior before the first epoch to the smoother's last epoch)
    for n in BETA_NAMES:
        total = sum(s["coefficients"][n] for s in report["segments"])
        assert total == pytest.approx(1 - report["coefficients"][n]["ratio"] ** 2, abs=1e-9)
    assert "linear_system" not in report
