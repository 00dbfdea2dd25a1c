"""The filter's noise of each aiding stream against what the simulator puts in it.

GNSS velocity: the antenna is on the airframe, the IMU on the isolated block, so
the block's vibration velocity about the airframe's smooth motion is in every
velocity innovation, and the filter adds its estimate, the mean square of the
stretch's navigation-rate velocities about a quadratic
(:func:`~flexobs.estimators.measurements.vibration_variance`), to ``R``. On
``flight-vibration`` it is about a third of the horizontal innovation variance,
so a bias of 3 % in it (the ``m / (m - 3)`` of white residuals) moved the NIS of
50 whole flights to 2.986, 0.5 % below 3. Checked here: the estimator's
expectation in closed form for a band process, and on the flight's own truth the
estimate against the vibration's mean square and the NIS that a filter whose
state were known exactly would have.

Zero velocity on the shaker: the stream's own noise (1 mm/s) is 94.8 % of the
innovation variance at rest, so the mean NIS of a few runs follows the noise
drawn. Checked here: the filter's NIS against its expectation given those draws.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.datasets.h5io import open_dataset
from flexobs.estimators.config import load_config
from flexobs.estimators.eskf import run_eskf
from flexobs.estimators.measurements import vibration_variance

NAV_T = 0.01  # the filter's default navigation interval, s (100 Hz)
STRETCH = 100  # navigation steps between the flight's 1-Hz GNSS epochs


def _expected_estimate(cov: np.ndarray) -> float:
    """``E[vibration_variance]`` of a zero-mean Gaussian stretch of covariance ``cov`` (m, m).

    The estimate is a quadratic form ``q(v)`` of the samples, so its expectation
    is ``tr(A cov) = sum_k q(L e_k)`` with ``cov = L L^T``: exact, no sampling.
    """
    L = np.linalg.cholesky(cov)
    return float(
        sum(
            vibration_variance(np.repeat(L[:, k : k + 1], 3, axis=1))[0]
            for k in range(cov.shape[0])
        )
    )


def _resonance_covariance(f_hz: float, zeta: float, m: int, dt: float) -> np.ndarray:
    """Correlation of the velocity of a damped oscillator driven by white noise, (m, m)."""
    w = 2.0 * np.pi * f_hz
    r = np.sqrt(1.0 - zeta * zeta)
    tau = dt * np.abs(np.subtract.outer(np.arange(m), np.arange(m)))
    out: np.ndarray = np.exp(-zeta * w * tau) * (
        np.cos(w * r * tau) - zeta / r * np.sin(w * r * tau)
    )
    return out


@pytest.mark.parametrize("f_hz", [40.0, 55.0, 60.0, 70.0])
def test_vibration_estimate_of_an_isolator_mode_is_its_variance(f_hz: float) -> None:
    """The isolator's translation modes (55-70 Hz, damping 0.08, the scenario default)
    and the base input below them, sampled at 100 Hz over a 1-s stretch: the quadratic
    takes 0.3-1.0 % of the variance (closed form: 0.30, 0.50, 0.62, 1.00 %), so the mean
    square of the residuals is the variance within 1 %; ``m / (m - 3)`` would put it
    2-3 % above."""
    e = _expected_estimate(_resonance_covariance(f_hz, 0.08, STRETCH, NAV_T))
    assert 0.9895 < e <= 1.0


def test_vibration_estimate_of_white_samples_is_low_by_the_fit_s_three_parameters() -> None:
    """The other limit, samples uncorrelated from step to step: ``(m - 3) / m``."""
    e = _expected_estimate(np.eye(STRETCH))
    assert e == pytest.approx((STRETCH - 3) / STRETCH, rel=1e-12)


@pytest.fixture(scope="module")
def flight_vibration() -> tuple[np.ndarray, np.ndarray]:
    """On the first 600 s of ``flight-vibration`` (scenario seed 3: ground idle, taxi,
    take-off, climb), at each 1-Hz GNSS epoch: the filter's estimate from the block's
    true velocities over the stretch before it, and the mean square of the block's
    true vibration velocity about the airframe over the same stretch (the
    expectation of its square at the epoch, which the velocity innovation holds);
    both (epochs, 3), (m/s)^2."""
    scn, text = sc.load("flight-vibration")
    truth = sm.prepare(scn, text, duration=600.0).truth
    epochs = np.arange(1.0, 601.0)
    t = (epochs[:, None] - 1.0 + NAV_T * np.arange(1, STRETCH + 1)).ravel()
    _, v_block, _ = truth.pose(t)
    _, _, v_airframe, _, _, _ = truth.vehicle_terms(t)
    v_block = v_block.reshape(epochs.size, STRETCH, 3)
    vib = (v_block.reshape(-1, 3) - v_airframe).reshape(epochs.size, STRETCH, 3)
    estimate = np.array([vibration_variance(v) for v in v_block])
    return estimate, np.mean(vib**2, axis=1)


def test_flight_vibration_estimate_is_the_block_s_vibration(
    flight_vibration: tuple[np.ndarray, np.ndarray],
) -> None:
    """Measured 0.9989, 0.9989, 0.9974 (north, east, down): the fit takes 0.1-0.26 %;
    the ``m / (m - 3)`` estimate was 1.030."""
    estimate, mean_square = flight_vibration
    ratio = estimate.mean(axis=0) / mean_square.mean(axis=0)
    assert np.all((ratio > 0.995) & (ratio <= 1.0)), ratio


def test_gnss_velocity_nis_with_the_state_known_is_three(
    flight_vibration: tuple[np.ndarray, np.ndarray],
) -> None:
    """The velocity innovation of a filter that knew its state exactly is the GNSS
    noise plus the vibration: its expected NIS ``sum_i (s_i^2 + <v_i^2>) / (s_i^2 + V_i)``
    over the scenario's 1-sigma ``s`` (0.05, 0.05, 0.1 m/s). With no variance of the
    filter's own the vibration weighs most; that variance, in the innovation and in ``S``
    alike, only dilutes it. Measured 3.0009; the ``m / (m - 3)`` estimate gives 2.979
    (the 50-flight campaign measured 2.986, the filter's variance added)."""
    estimate, mean_square = flight_vibration
    gnss = sc.load("flight-vibration")[0].gnss
    assert gnss is not None
    s2 = np.square(gnss.velocity_sigma_m_per_s)
    nis = float(np.mean(np.sum((s2 + mean_square) / (s2 + estimate), axis=1)))
    assert nis == pytest.approx(3.0, abs=0.005)


@pytest.mark.slow
def test_zero_velocity_nis_at_rest_is_that_of_the_noise_drawn(tmp_path: Path) -> None:
    """Sixteen seeded runs (seeds 0-15) of the first 60 s of ``shaker-sine-dwell`` (at
    rest, 1 kHz, every error of the grade on), 60 updates each. The innovation is the
    simulated noise ``n`` minus the prior velocity error ``e``, independent of ``n``, so
    a filter whose ``S = P + R`` is right has ``E[NIS | n] = sum_i (n_i^2 + P_ii) / S_ii``
    (``S`` nearly diagonal at rest; ``P`` is 5.2 % of ``S``). The mean NIS of a run
    follows its draws (2.66 to 3.53 here); its difference from that expectation is the
    filter's own: measured +0.005 over the 960 updates (+0.034 over seeds 0-5), its
    standard deviation 0.096 per run of 60 (0.75 per update, as ``4 n^T S^-1 P S^-1 n``
    gives), 0.024 over the sixteen. Bound 0.075, three of those; a prior variance short
    by the 4.3 % of ``S`` that would explain the whole shaker's 3.129 gives +0.13."""
    scn, text = sc.load("shaker-sine-dwell", {"imu.rate_hz": 1000.0})
    nis, expected, drawn = [], [], []
    for seed in range(16):
        path = tmp_path / f"rest-{seed}.h5"
        sm.run(sm.prepare(scn, text, seed=seed, duration=60.0), path)
        with open_dataset(path) as src:
            z, truth = src.zero_velocity, src.truth
            assert z is not None and z.velocity is not None and truth is not None
            r = run_eskf(src, load_config(None))
            k = np.searchsorted(truth.t, z.t)
            assert np.array_equal(truth.t[k], z.t)
            n = z.velocity - truth.velocity_n[k]
            R = np.square(z.sigma)[:, None]
        assert r.ok, r.reason
        log = r.innovations["zero_velocity"]
        assert log["t"].size == z.t.size == 60 and np.all(log["accepted"])
        S = np.square(log["sigma"])
        nis.append(log["nis"])
        expected.append(np.sum((n**2 + S - R) / S, axis=1))
        drawn.append(np.sum(n**2 / R, axis=1))
    d = np.concatenate(nis) - np.concatenate(expected)
    assert abs(float(d.mean())) < 0.075, (d.mean(), np.mean(nis), np.mean(drawn))
