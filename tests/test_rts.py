"""The RTS smoother against the batch least-squares solution and filterpy's smoother.

On a linear Gaussian system the fixed-interval smoother is the minimum of the
batch least-squares cost over every epoch at once (prior, dynamics and
measurements), and its covariance the inverse of that cost's information
matrix. ``rts_smooth`` works on a closed-loop error-state run (the filter
resets its error after every epoch), so the run is built here the way the
filter makes it: per epoch the prior covariance, the correction applied, the
posterior covariance and the transition from the epoch before. The states
have the 21-state layout and navigation-grade magnitudes (attitude 20 arcsec,
gyro bias 0.005 deg/hr, accelerometer bias 25 micro-g, beta 1 arcsec/g), so
the covariances span some twelve orders of magnitude, as in the filter.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import NamedTuple

import numpy as np
import pytest
from filterpy.kalman import rts_smoother

from flexobs.estimators.rts import rts_smooth
from flexobs.estimators.state import StateLayout
from flexobs.models import units
from flexobs.models.rotations import quat_to_rotvec

SEED = 20261215
EPOCHS = 30

# 1-sigma magnitude of each block, SI: the scaling between the normalized system below
# and the filter's units
_SCALE = {
    "attitude": 20 * units.ARCSEC,
    "velocity": 0.05,
    "position": 2.0,
    "gyro_bias": 0.005 * units.DEG_PER_HR,
    "accel_bias": 25 * units.MICRO_G,
    "beta": 1.0 * units.ARCSEC_PER_G,
}


def _system() -> dict[str, np.ndarray]:
    """A random linear system in normalized units, its run, and the scaling to SI."""
    layout = StateLayout(["beta"])
    n = layout.size
    s = np.empty(n)
    for block, sigma in _SCALE.items():
        s[layout.slice(block)] = sigma
    rng = np.random.default_rng(np.random.SeedSequence(SEED))
    Phi = np.eye(n) + 0.15 * rng.standard_normal((n, n)) / np.sqrt(n)
    B = 0.1 * rng.standard_normal((n, n))
    Q = B @ B.T / n + 1e-3 * np.eye(n)
    H = np.zeros((6, n))
    H[:, 3:9] = np.eye(6)  # velocity and position, as GNSS gives them
    H[:, 9:] = 0.1 * rng.standard_normal((6, n - 9))  # and some of every sensor state
    R = 0.05 * np.eye(6)
    P0 = np.eye(n)
    x = rng.multivariate_normal(np.zeros(n), P0)
    z = []
    for k in range(EPOCHS):
        if k:
            x = Phi @ x + rng.multivariate_normal(np.zeros(n), Q)
        z.append(H @ x + rng.multivariate_normal(np.zeros(6), R))
    return {"Phi": Phi, "Q": Q, "H": H, "R": R, "P0": P0, "z": np.array(z), "scale": s}


def _filter(sys_: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The Kalman filter in normalized units: per epoch prior, correction and posterior."""
    Phi, Q, H, R, P = sys_["Phi"], sys_["Q"], sys_["H"], sys_["R"], sys_["P0"]
    n = Phi.shape[0]
    x = np.zeros(n)
    out: dict[str, list[np.ndarray]] = {"x": [], "dx": [], "P_prior": [], "P_post": []}
    for k in range(EPOCHS):
        if k:
            x = Phi @ x
            P = Phi @ P @ Phi.T + Q
        out["P_prior"].append(P.copy())
        S = H @ P @ H.T + R
        K = np.linalg.solve(S, H @ P).T
        dx = K @ (sys_["z"][k] - H @ x)
        IKH = np.eye(n) - K @ H
        P = IKH @ P @ IKH.T + K @ R @ K.T  # Joseph form, as the filter
        x = x + dx
        out["x"].append(x.copy())
        out["dx"].append(dx)
        out["P_post"].append(P.copy())
    return {k: np.array(v) for k, v in out.items()}


def _batch(sys_: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Minimum and covariance of the batch least-squares cost over all epochs."""
    Phi, Q, H, R, P0 = sys_["Phi"], sys_["Q"], sys_["H"], sys_["R"], sys_["P0"]
    n = Phi.shape[0]
    N = EPOCHS * n
    info = np.zeros((N, N))
    rhs = np.zeros(N)
    Qi, Ri = np.linalg.inv(Q), np.linalg.inv(R)
    info[:n, :n] += np.linalg.inv(P0)
    for k in range(EPOCHS):
        a = slice(k * n, (k + 1) * n)
        info[a, a] += H.T @ Ri @ H
        rhs[a] += H.T @ Ri @ sys_["z"][k]
        if k:
            b = slice((k - 1) * n, k * n)
            # residual x_k - Phi x_{k-1}, weight Q^-1
            info[a, a] += Qi
            info[b, b] += Phi.T @ Qi @ Phi
            info[a, b] -= Qi @ Phi
            info[b, a] -= Phi.T @ Qi
    cov = np.linalg.inv(info)
    mean = cov @ rhs
    sigma = np.sqrt(np.diagonal(cov)).reshape(EPOCHS, n)
    return mean.reshape(EPOCHS, n), sigma


def _closed_loop_run(sys_: dict[str, np.ndarray], kf: dict[str, np.ndarray]) -> SimpleNamespace:
    """What the error-state filter hands the smoother, in SI, for the run ``kf``.

    The sensor estimates are the filtered sensor states, the velocity and the
    flat-frame position those of the filtered state; the attitude is held at the
    identity (the smoother composes its error as a rotation, checked apart).
    """
    s = sys_["scale"]
    S = np.diag(s)
    Si = np.diag(1.0 / s)
    layout = StateLayout(["beta"])
    n = layout.size
    return SimpleNamespace(
        layout=layout,
        frame="flat",
        epoch_t=np.arange(EPOCHS, dtype=float),
        epoch_index=np.arange(1, EPOCHS + 1),
        epoch_dx=kf["dx"] * s,
        epoch_params=kf["x"][:, 9:] * s[9:],
        P_prior=S @ kf["P_prior"] @ S,
        P_post=S @ kf["P_post"] @ S,
        Phi=np.broadcast_to(S @ sys_["Phi"] @ Si, (EPOCHS, n, n)).copy(),
        nav_position=kf["x"][:, 6:9] * s[6:9],
        nav_v=kf["x"][:, 3:6] * s[3:6],
        nav_q=np.tile([0.0, 0.0, 0.0, 1.0], (EPOCHS, 1)),
        smoothed=None,
        attitude_output_variance=0.0,
    )


class Case(NamedTuple):
    sys: dict[str, np.ndarray]
    kf: dict[str, np.ndarray]
    run: SimpleNamespace
    smoothed: dict[str, np.ndarray]
    mean: np.ndarray
    sigma: np.ndarray


@pytest.fixture(scope="module")
def case() -> Case:
    sys_ = _system()
    kf = _filter(sys_)
    run = _closed_loop_run(sys_, kf)
    smoothed = rts_smooth(run)  # type: ignore[arg-type]  # an EskfResult in all it reads
    mean, sigma = _batch(sys_)
    return Case(sys_, kf, run, smoothed, mean, sigma)


def test_smoothed_states_are_the_batch_least_squares_solution(case: Case) -> None:
    s = case.sys["scale"]
    sm = case.smoothed
    # the smoothed state = the filter's corrected solution plus the smoothed error
    state = case.kf["x"] + sm["dx"] / s
    assert np.abs(state - case.mean).max() < 1e-6 * case.sigma.min()
    # sigmas, in SI, against the inverse of the information matrix
    np.testing.assert_allclose(sm["sigma"], case.sigma * s, rtol=1e-6)
    # the smoothed solution is built from the same errors
    tol = 1e-6 * case.sigma.min() * s
    assert np.all(np.abs(sm["params"] - case.mean[:, 9:] * s[9:]) < tol[9:])
    assert np.all(np.abs(sm["v_n"] - case.mean[:, 3:6] * s[3:6]) < tol[3:6])
    assert np.all(np.abs(sm["position"] - case.mean[:, 6:9] * s[6:9]) < tol[6:9])
    # the attitude: the smoothed attitude error turns the run's (identity) attitude
    rotvec = quat_to_rotvec(sm["q_nb"])
    np.testing.assert_allclose(rotvec, sm["dx"][:, 0:3], rtol=1e-12, atol=1e-18)


def test_smoothing_helps_most_at_the_start_and_not_at_the_end(case: Case) -> None:
    """At the last epoch the smoother returns the filter; before it, sigma never grows."""
    sm = case.smoothed
    post_sigma = np.sqrt(np.diagonal(case.run.P_post, axis1=1, axis2=2))
    np.testing.assert_allclose(sm["sigma"][-1], post_sigma[-1], rtol=1e-12)
    assert np.all(sm["dx"][-1] == 0.0)
    assert np.all(sm["sigma"] <= post_sigma * (1 + 1e-9))
    # and at the first epoch it is well below what the filter had there
    assert np.median(sm["sigma"][0] / post_sigma[0]) < 0.8


def test_agrees_with_filterpy_rts_smoother(case: Case) -> None:
    n = case.sys["Phi"].shape[0]
    Fs = np.broadcast_to(case.sys["Phi"], (EPOCHS, n, n))
    Qs = np.broadcast_to(case.sys["Q"], (EPOCHS, n, n))
    x, P, _, _ = rts_smoother(case.kf["x"], case.kf["P_post"], Fs, Qs)
    s = case.sys["scale"]
    np.testing.assert_allclose(case.kf["x"] + case.smoothed["dx"] / s, x, rtol=0, atol=1e-8)
    np.testing.assert_allclose(
        case.smoothed["sigma"] / s, np.sqrt(np.diagonal(P, axis1=1, axis2=2)), rtol=1e-8
    )
