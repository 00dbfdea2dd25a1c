"""Excitation design: known answers of the noise-free analysis and its agreement with the filter."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import flexobs
from flexobs.datasets import scenario as sc
from flexobs.datasets.vibration import AccelerationPsd, Sinusoids
from flexobs.estimators import observability as ob
from flexobs.experiments.studies import design as de
from flexobs.models import units
from flexobs.models.isolator import Isolator, rectified_products

F = np.geomspace(10.0, 2000.0, 4000)
PSD = AccelerationPsd((10.0, 40.0, 500.0, 2000.0), (0.001, 0.004, 0.004, 0.001))


def _products(mount_deg: tuple[float, float, float], axis_scale=(1.0, 1.0, 1.0)) -> np.ndarray:
    iso = Isolator(mounting=np.radians(mount_deg))
    return rectified_products(iso, F, PSD(F) * np.asarray(axis_scale))


def test_tone_moments_are_the_closed_form() -> None:
    # f = a sin(nu t + phase) on x and (a/2) sin(nu t) on y, phi_x = A sin(nu t):
    # mean(f_x w_x) = (1/2) a nu A sin(phase), mean(f_x f_y) = (1/4) a^2 cos(phase),
    # mean(f_x^2) = a^2 / 2, mean(v_x^2) = a^2 / (2 nu^2) with v the velocity
    a, A, f = 9.80665, 100.0 * units.ARCSEC, 60.0
    nu = 2 * np.pi * f
    for deg in (0.0, 30.0, 90.0, 150.0, 180.0):
        tone = Sinusoids(
            (f,),
            (np.array([a, 0.5 * a, 0.0]),),
            (np.radians([deg, 0, 0]),),
            (np.array([A, 0.0, 0.0]),),
            (np.zeros(3),),
        )
        prod, acc, vel = de._tone_moments(tone)
        want = 0.5 * a * nu * A * math.sin(math.radians(deg))
        assert prod[0] == pytest.approx(want, abs=1e-12 * a * nu * A)
        want_acc = np.zeros((3, 3))
        want_acc[:2, :2] = [[a**2 / 2, a**2 / 4 * math.cos(math.radians(deg))], [0, a**2 / 8]]
        want_acc[1, 0] = want_acc[0, 1]
        np.testing.assert_allclose(acc, want_acc, rtol=0, atol=1e-12 * a**2)
        np.testing.assert_allclose(
            vel, [a**2 / (2 * nu**2), a**2 / (8 * nu**2), 0.0], rtol=0, atol=1e-12 * a**2 / nu**2
        )


def test_turning_the_isolator_about_its_normal_keeps_phi_x_minus_phi_y() -> None:
    # no CG offset across the normal: the rocking products are exactly -1 in ratio and
    # scale as sin 2 theta
    cg = np.array([0.0, 0.0, -0.015])
    amp = []
    for deg in (15.0, 30.0, 45.0, 60.0):
        p = rectified_products(Isolator(mounting=np.radians([0, 0, deg]), cg_offset=cg), F, PSD(F))
        assert p[0] / p[1] == pytest.approx(-1.0, abs=1e-9)
        assert abs(p[2]) < 1e-9 * abs(p[0])
        amp.append(p[0] / math.sin(2 * math.radians(deg)))
    assert np.ptp(amp) < 1e-9 * abs(amp[0])
    # at 0 deg nothing is left but what the CG offsets give
    p0 = rectified_products(Isolator(mounting=np.zeros(3), cg_offset=cg), F, PSD(F))
    assert np.max(np.abs(p0)) < 1e-9 * abs(amp[0])


def test_a_dominant_axis_breaks_the_ratio_and_a_side_mount_reaches_z() -> None:
    even = _products(de.STANDARD_MOUNT_DEG)
    x_dom = _products(de.STANDARD_MOUNT_DEG, (4.0, 1.0, 1.0))
    assert even[0] / even[1] == pytest.approx(-1.0, abs=0.03)
    assert abs(x_dom[0] / x_dom[1] + 1.0) > 0.5
    # the usual mount puts (almost) nothing on sensor z; on its side it does
    assert abs(x_dom[2]) < 0.01 * np.linalg.norm(x_dom)
    side = _products(de.SIDE_MOUNT_DEG, (4.0, 1.0, 1.0))
    assert abs(side[2]) > 0.3 * np.linalg.norm(side)


def _switching_profile(isolator: dict | None = None, minutes: float = 2.0) -> sc.Scenario:
    return de._scenario(
        "test",
        de._switching(minutes, 2),
        random=[de._random(["on"], de.CLIMB_PSD, 2.0)],
        isolator=isolator,
    )


def test_level_flight_turns_leave_beta_zx_looking_like_an_accelerometer_bias() -> None:
    segs = [de._seg("cruise", 120.0)]
    for sign in (1.0, -1.0):
        segs += [de._seg("turn", 120.0, heading_change_deg=sign * 360.0), de._seg("cruise", 60.0)]
    scn = de._scenario("orbits", segs, random=[de._random(["cruise", "turn"], de.CRUISE_PSD)])
    ps = de.analyse_profile(scn, keep_matrices=True)
    o = de.outcome(ps)
    assert o.ratios[de.BETA_NAMES.index("beta_zx")] > 0.95
    lookalikes = ["accel_bias_x", "accel_bias_y", "attitude_n", "attitude_e"]
    assert de.lookalike_residual(ps, "beta_zx", lookalikes) < 0.1
    # a gyro bias is not such a lookalike of it: the fit leaves most of the signature
    assert de.lookalike_residual(ps, "beta_zx", ["gyro_bias_z"]) > 0.5


def test_switching_on_the_usual_mount_teaches_one_combination_per_gyro() -> None:
    ps = de.analyse_profile(_switching_profile({"mounting_deg": [0.0, 0.0, 45.0]}))
    o = de.outcome(ps)
    r = dict(zip(de.BETA_NAMES, o.ratios, strict=True))
    # the products lie along (1, -1, 0): x and y gyros learn beta_yx and beta_xy, and
    # nothing reaches beta_zx, beta_zy (no z product, no turns)
    assert r["beta_xy"] < 0.8 and r["beta_yx"] < 0.8
    assert r["beta_zx"] > 0.99 and r["beta_zy"] > 0.99
    # the z gyro sees only beta_xz - beta_yz: the sum stays at its prior
    s = np.array([0, 1, 0, 1, 0, 0]) / math.sqrt(2)
    S = ob.normalised(ps.P_beta[-1], ps.P0[np.ix_(ps.beta, ps.beta)])
    assert math.sqrt(s @ S @ s) > 0.99


def test_no_rectification_at_zero_and_180_degrees() -> None:
    for deg, learned in ((0.0, False), (180.0, False), (90.0, True)):
        tones = [
            {
                "frequency_hz": 60.0,
                "accel_g": [1.0, 1.0, 1.0],
                "accel_phase_deg": [deg] * 3,
                "rotation_arcsec": [20.0] * 3,
                "window_s": [60.0, 300.0],
                "ramp_s": 4.0,
            }
        ]
        scn = de._scenario("tones", [de._seg("cruise", 480.0)], sine=tones)
        o = de.outcome(de.analyse_profile(scn))
        assert (float(np.min(o.ratios)) < 0.9) == learned, (deg, o.ratios)


@pytest.mark.slow
def test_noise_free_recursion_agrees_with_the_filter_covariance() -> None:
    # A 10-minute profile on the side-mounted isolator with vibration switched on and
    # off, simulated at 2 kHz and run through the filter's default states: the
    # recursion on navigation-rate regressors (10 Hz) must give every coefficient's
    # sigma ratio within 0.05 of the filter's (the fluctuation of the regressors about
    # their mean, left out by the analysis, is the largest difference). Seed 3.
    scn = _switching_profile({"mounting_deg": list(de.SIDE_MOUNT_DEG)}, minutes=2.5)
    ps = de.analyse_profile(scn)
    want = de.outcome(ps).ratios
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "profile.toml"
        path.write_text(de.scenario_toml(scn), encoding="utf-8")
        data = flexobs.simulate(path, seed=3)
        result = flexobs.estimate(data)
    P = result.covariance("beta")
    got = np.sqrt(np.diag(P)) / 1.0  # the prior is 1 arcsec/g
    assert np.max(np.abs(got - want)) < 0.05, (got, want)


def _outage_profile(psd: tuple[list[float], list[float]]) -> sc.Scenario:
    """Cruise, a half orbit and cruise under random vibration, GNSS out over 150-230 s."""
    segs = [de._seg("cruise", 120.0), de._seg("turn", 60.0, heading_change_deg=180.0)]
    segs += [de._seg("cruise", 60.0)]
    scn = de._scenario("outage", segs, random=[de._random(["cruise", "turn"], psd)])
    assert scn.gnss is not None
    return scn.model_copy(
        update={"gnss": scn.gnss.model_copy(update={"outages_s": [(150.0, 230.0)]})}
    )


def test_outage_drift_is_the_attitude_change_of_the_kept_recursion() -> None:
    # The covariance of the mean attitude-error rate over an outage, accumulated inside
    # the recursion, against the same from the kept per-epoch matrices: the covariance at
    # the outage's start by re-running P+ = (I + P- Y)^-1 P-, then x_end = M x_start + w
    # with M the product of the transitions and cov(w) their propagated noise.
    scn = _outage_profile(de.CRUISE_PSD)
    ps = de.analyse_profile(scn, keep_matrices=True)
    ((a, b, S),) = ps.outage_drift
    assert (a, b) == (150.0, 230.0)
    assert ps.Phi is not None and ps.Q is not None and ps.information is not None
    n = ps.layout.size
    eye, P = np.eye(n), ps.P0.copy()
    start = int(np.searchsorted(ps.t, a, side="right"))  # the first epoch of the outage
    for k in range(start):
        P = ps.Phi[k] @ P @ ps.Phi[k].T + ps.Q[k]
        P = np.linalg.solve(eye + P @ ps.information[k], P)
        P = 0.5 * (P + P.T)
    M, W = eye, np.zeros((n, n))
    stop = int(np.searchsorted(ps.t, b, side="right"))
    for k in range(start, stop):
        assert not ps.information[k].any()  # unaided
        M, W = ps.Phi[k] @ M, ps.Phi[k] @ W @ ps.Phi[k].T + ps.Q[k]
    att = np.arange(n)[ps.layout.slice("attitude")]
    D = M[att] - eye[att]
    want = (D @ P @ D.T + W[np.ix_(att, att)]) / (ps.t[stop - 1] - ps.t[start - 1]) ** 2
    np.testing.assert_allclose(S, want, rtol=1e-9)


def test_outage_beta_drift_is_the_mean_error_of_the_kept_recursion() -> None:
    # The mean attitude-error rate over an outage per unit beta error, against the same
    # from the kept matrices with the update in gain form, m+ = m- - K H m- with
    # K H = P+ Y, rather than the recursion's (I + P- Y)^-1 m-; with beta known (the
    # oracle's recursion) its beta columns are what flexure alone does on the leg.
    scn = _outage_profile(de.CLIMB_PSD)
    for config in (None, de.oracle_config()):
        ps = de.analyse_profile(scn, config=config, keep_matrices=True)
        (J,) = ps.outage_beta_drift
        assert ps.Phi is not None and ps.Q is not None and ps.information is not None
        n = ps.layout.size
        P, G = ps.P0.copy(), np.eye(n)[:, ps.beta]
        start = int(np.searchsorted(ps.t, 150.0, side="right"))
        stop = int(np.searchsorted(ps.t, 230.0, side="right"))
        for k in range(start):
            P = ps.Phi[k] @ P @ ps.Phi[k].T + ps.Q[k]
            G = ps.Phi[k] @ G
            P = np.linalg.solve(np.eye(n) + P @ ps.information[k], P)
            G = G - P @ ps.information[k] @ G
            P = 0.5 * (P + P.T)
        M = np.eye(n)
        for k in range(start, stop):
            M = ps.Phi[k] @ M
        att = ps.layout.slice("attitude")
        want = (M[att] - np.eye(n)[att]) @ G / (ps.t[stop - 1] - ps.t[start - 1])
        np.testing.assert_allclose(J, want, rtol=1e-7, atol=1e-9 * np.abs(want).max())
    assert np.abs(J).max() > 0.0


LEG_SEED = 3


@pytest.mark.slow
def test_side_mount_calibration_flight_corrects_the_leg_drift(tmp_path: Path) -> None:
    r"""The built-in flight that reaches all six ``observable``, on the 30-minute leg after it.

    The goal is over seeds: the flexure filter's RMS leg drift at most 1.2 times the
    oracle's (``docs/drift.md``; the oracle compensates the true beta). One seed cannot
    show it: the oracle's own drift (heading-gyro bias, random walk) spreads with a 1-sigma
    of 0.0080 deg/hr (norm), the flexure filter's excess over it with 0.0032, so the
    ratio of one seed's two norms ranges from below 1 to 1.4 (seeds 3 to 7: 1.43, 1.31,
    1.14, 0.94, 1.29). The expectation comes from the filters' own covariance recursions
    (no noise realisation): ``sqrt(tr S_flexure / tr S_oracle)``, 1.07 on this flight.
    The same recursions carry the mean error that beta leaves
    (``design.predicted_leg_drift``): with beta drawn from the prior the flexure filter's
    RMS drift is 1.07 of the oracle's and 0.107 of the uncorrected run's, both goals
    (50 seeds measure them, ``docs/scenarios.md``); with the scenario's beta 1.07 and
    0.32. Seed 3 then checks that recursion's prediction against a realisation: each
    filter's leg drift ``d`` has ``d^T S^-1 d``
    below the 99.9% point of ``chi2(3)`` (16.3). The flexure the filter leaves on the
    leg, ``J (beta_true - beta_hat)``, is at most 0.3 of the flexure drift with no
    correction, ``J beta_true``, both as its own predicted sigma and on the seed.
    """
    from scipy.stats import chi2

    from flexobs.estimators.config import load_config
    from flexobs.experiments import drift as dr

    name = "flight-calibration-side-mount"
    scn, _ = sc.load(name)
    # both goals on the whole drift by prediction, beta drawn from the prior (what
    # `flexobs drift --seeds` draws; the first is sqrt(tr S_flexure / tr S_oracle)); with
    # the scenario's own beta the first one (the second does not hold there: its
    # uncorrected drift is 3.3 times the oracle's)
    (leg,) = de.predicted_leg_drift(scn)
    a, b, S_flex, S_oracle = leg.start, leg.end, leg.S_flexure, leg.S_oracle
    assert leg.flexure_prior <= 1.2 * leg.oracle, leg
    assert leg.flexure_prior <= 0.3 * leg.uncorrected_prior, leg
    assert leg.to_oracle <= 1.2, leg
    data = flexobs.simulate(name, seed=LEG_SEED, path=tmp_path / "data.h5")
    study = dr.analyse_drift(data, load_config(None), runs=("flexure", "oracle"))
    (w,) = study.windows
    assert (w.start, w.end) == (a, b)
    P = dr.run_beta(study.runs["flexure"], w.start)
    assert P is not None
    ratios = np.sqrt(np.diag(P[1])) / units.ARCSEC_PER_G  # prior 1 arcsec/g
    assert np.all(ratios <= 0.3), ratios
    bound = chi2.ppf(0.999, 3)
    for run, S in (("flexure", S_flex), ("oracle", S_oracle)):
        d = w.rate[run]
        assert d @ np.linalg.solve(S, d) <= bound, (run, d / units.DEG_PER_HR)
    assert w.uncorrected is not None
    uncorrected = np.linalg.norm(w.uncorrected)
    assert math.sqrt(np.trace(w.predicted["flexure"])) <= 0.3 * uncorrected
    assert np.linalg.norm(w.flexure["flexure"]) <= 0.3 * uncorrected


def test_design_api_returns_the_table_and_findings() -> None:
    frame = flexobs.design(["dwell"])
    assert set(frame.columns) >= {"profile", "axis", "kind", "name", "ratio", "class"}
    coef = frame[frame["kind"] == "coefficient"]
    assert sorted(coef["name"]) == sorted(de.BETA_NAMES)
    assert len(frame[frame["kind"] == "direction"]) == 6
    # each class is the ratio's
    for r, c in zip(frame["ratio"], frame["class"], strict=True):
        assert c == ob.classify(float(r))
    assert any("Single-axis dwells" in f for f in frame.attrs["findings"])
    from flexobs.experiments.reports.design import ratio_figure

    assert len(ratio_figure(frame).axes) == 1


def test_design_command_refuses_an_unknown_axis() -> None:
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-m", "flexobs", "design", "--axes", "loops"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert "loops" in lines[-1] and "Traceback" not in proc.stderr


def test_z_gyro_information_grows_about_as_the_square_of_the_phase_length() -> None:
    # x-, y-, z-dominant phases on the usual mount: the information on beta_xz and
    # beta_yz (1 / ratio^2 - 1) from phases of 2.5 and 5 minutes grows faster than the
    # phase length, about as its square: 2.8 here, 2.5 over 2.5-10 minutes (what the
    # design tool reports) and 2.25 from 5 to 10. The short phases lose most to the
    # block's vibration velocity in the GNSS velocity noise and to the accelerometers'
    # rectification states, whose regressors change from phase to phase as well (without
    # those states 2.3 over 2.5-10 minutes)
    info = []
    for minutes in (2.5, 5.0):
        segs, rnd, iso = de._dominant(minutes, de.STANDARD_MOUNT_DEG)
        o = de.outcome(de.analyse_profile(de._scenario("dom", segs, random=rnd, isolator=iso)))
        r = o.ratios[[de.BETA_NAMES.index("beta_xz"), de.BETA_NAMES.index("beta_yz")]]
        info.append(float(np.mean(1.0 / r**2 - 1.0)))
    slope = math.log(info[1] / info[0]) / math.log(2.0)
    assert 1.5 < slope < 3.2, slope
