"""The compiled kHz stage against its array form, on a stretch of the flight.

:func:`~flexobs.estimators.compensation.compensate`, its size effect,
:func:`~flexobs.models.strapdown.navigation_increments` and the static
detector's window statistics run sample by sample in numba. Each is checked
here against the array form it replaced, kept in this file as it stood (numpy
over whole arrays, ``numpy.cross``, :func:`~flexobs.models.rotations.rotvec_to_quat`),
on 4 s of ``flight-vibration`` at 2 kHz (the scenario's seed; its IMU errors,
vibration and flexure in the samples) with every sensor estimate non-zero and
the unit's lever arms. Rounding aside the two are the same arithmetic: they
agree to 1e-12 of each output's largest magnitude.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.datasets.h5io import open_dataset
from flexobs.estimators import static_noise
from flexobs.estimators.compensation import (
    PENDULUM,
    SensorEstimates,
    compensate,
    size_effect,
)
from flexobs.models import units
from flexobs.models.attitude import get_algorithm
from flexobs.models.rotations import cross, quat_to_rotvec, rotvec_to_quat
from flexobs.models.sensors import NAVIGATION_LEVER_ARMS
from flexobs.models.strapdown import _compose, _rotated, navigation_increments

H = 1.0 / 2000.0
RTOL = 1e-12


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> tuple[np.ndarray, np.ndarray]:
    """4 s of the flight's samples (the scenario's seed), rad and m/s, (8000, 3)."""
    path = tmp_path_factory.mktemp("khz") / "flight.h5"
    scn, text = sc.load("flight-vibration")
    sm.run(sm.prepare(scn, text, duration=4.0), path)
    with open_dataset(path) as src:
        c = src.read_imu(0, 8000)
    return np.array(c.dtheta), np.array(c.dv)


def _estimates() -> SensorEstimates:
    """Every estimate non-zero, at a few times a navigation grade's figures."""
    rng = np.random.default_rng(20261222)

    def off(scale: float) -> np.ndarray:
        m = rng.normal(0.0, scale, (3, 3))
        np.fill_diagonal(m, 0.0)
        return m

    return SensorEstimates(
        gyro_bias=rng.normal(0.0, 0.05, 3) * units.DEG_PER_HR,
        accel_bias=rng.normal(0.0, 100.0, 3) * units.MICRO_G,
        gyro_bias_gm=rng.normal(0.0, 0.01, 3) * units.DEG_PER_HR,
        accel_bias_gm=rng.normal(0.0, 20.0, 3) * units.MICRO_G,
        beta=off(1.0) * units.ARCSEC_PER_G,
        gyro_scale_factor=rng.normal(0.0, 5.0, 3) * units.PPM,
        gyro_misalignment=off(5.0) * units.ARCSEC,
        accel_scale_factor=rng.normal(0.0, 100.0, 3) * units.PPM,
        accel_misalignment=off(10.0) * units.ARCSEC,
        accel_g2_sensitivity=rng.normal(0.0, 20.0, 3) * units.MICRO_G / units.G0**2,
        accel_cross_coupling=rng.normal(0.0, 10.0, 3) * units.MICRO_G / units.G0**2,
        gyro_g_sensitivity=rng.normal(0.0, 0.01, (3, 3)) * units.DEG_PER_HR / units.G0,
    )


def _close(new: np.ndarray, old: np.ndarray) -> None:
    assert new.shape == old.shape
    scale = float(np.max(np.abs(old)))
    assert scale > 0.0
    assert np.max(np.abs(new - old)) <= RTOL * scale


# --- the array forms, as they stood before the compiled kernels -----------------------------


def _size_effect_array(d, h, lever_arms, previous, before):  # type: ignore[no-untyped-def]
    w = d / h
    w1 = w[:1] if previous is None else previous[0][None, :] / h
    w2 = w1 if before is None else before[None, :] / h
    x = np.vstack([w2, w1, w])
    dw = 0.5 * (3.0 * x[2:] - 4.0 * x[1:-1] + x[:-2])
    axes = np.arange(3)
    tangential = np.cross(dw[:, None, :], lever_arms[None])[:, axes, axes]
    wr = np.einsum("ni,ji->nj", w, lever_arms)
    centripetal = (w * wr - np.einsum("ni,ni->n", w, w)[:, None] * np.diag(lever_arms)) * h
    return tangential + centripetal


def _sample(blocks, i, before):  # type: ignore[no-untyped-def]
    if i >= 0:
        return blocks[:, i]
    return np.concatenate([before[None], blocks[:-1, -1]])


def _increments_array(d, u, samples, previous, algorithm):  # type: ignore[no-untyped-def]
    alg = get_algorithm(algorithm)
    per_sub = alg.samples
    prev_d = np.zeros(3) if previous is None else previous[0]
    prev_u = np.zeros(3) if previous is None else previous[1]
    d_blk, u_blk = d.reshape(-1, per_sub, 3), u.reshape(-1, per_sub, 3)
    d_sum, u_sum = d_blk.sum(axis=1), u_blk.sum(axis=1)
    phi_s = d_sum
    u_s = u_sum + 0.5 * cross(d_sum, u_sum) if per_sub == 1 else _rotated(d_sum, u_sum)
    for i, j, k in alg.terms:
        d_i, u_i = _sample(d_blk, i, prev_d), _sample(u_blk, i, prev_u)
        d_j, u_j = d_blk[:, j], u_blk[:, j]
        phi_s = phi_s + cross(d_i, d_j) / (1.0 / k)
        u_s = u_s + (cross(d_i, u_j) + cross(u_i, d_j)) / (1.0 / k)
    m, subs = d.shape[0] // samples, samples // per_sub
    q_s = rotvec_to_quat(phi_s).reshape(m, subs, 4)
    u_s = u_s.reshape(m, subs, 3)
    inner = np.zeros((1, 1, 3))
    if per_sub > 1:
        running = _rotated(np.cumsum(d_blk[:, :-1], axis=1), np.cumsum(u_blk[:, :-1], axis=1))
        inner = running.sum(axis=1).reshape(m, subs, 3)
    q, dv_b, dp_b = _compose(
        np.ascontiguousarray(q_s), np.ascontiguousarray(u_s), inner, float(per_sub), per_sub > 1
    )
    return quat_to_rotvec(q), dv_b, dp_b


def _compensate_array(dtheta, dv, h, est, samples, previous, algorithm, lever_arms, before):  # type: ignore[no-untyped-def]
    dphi = dv * dtheta / h
    d = dtheta - (est.gyro_bias + est.gyro_bias_gm) * h - dv @ est.gyro_g_sensitivity.T
    d = d @ est.gyro_gain_inverse().T - dphi @ est.beta
    u = (dv - (est.accel_bias + est.accel_bias_gm) * h) @ est.accel_gain_inverse().T
    dpsi = np.hstack([u * u, u * u[:, list(PENDULUM)]]) / h
    u = u - (dpsi[:, :3] * est.accel_g2_sensitivity + dpsi[:, 3:] * est.accel_cross_coupling)
    u = u - _size_effect_array(d, h, lever_arms, previous, before)
    phi, dv_b, dp_b = _increments_array(d, u, samples, previous, algorithm)
    m = d.shape[0] // samples
    reg = dphi.reshape(m, samples, 3).sum(axis=1)
    psi = dpsi.reshape(m, samples, 6).sum(axis=1)
    return phi, dv_b, dp_b * h, reg, psi, d, u


def _window_statistics_array(dtheta, dv, h, n1):  # type: ignore[no-untyped-def]
    m = dtheta.shape[0] // n1
    d3 = dtheta[: m * n1].reshape(m, n1, 3) / h
    v3 = dv[: m * n1].reshape(m, n1, 3) / h
    w, f = d3.mean(axis=1), v3.mean(axis=1)
    rough = np.column_stack(
        [
            np.sqrt(np.mean(np.square(d3 - w[:, None, :]), axis=(1, 2))),
            np.sqrt(np.mean(np.square(v3 - f[:, None, :]), axis=(1, 2))),
        ]
    )
    return w, f, rough


# --- the checks -----------------------------------------------------------------------------


def _previous(d: np.ndarray, u: np.ndarray) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray]:
    """A sample pair and a gyro sample before the stretch (the flight's own, shifted)."""
    return (d[-1] * 1.01, u[-1] * 0.99), d[-2] * 1.02


def test_size_effect_is_the_array_form(flight: tuple[np.ndarray, np.ndarray]) -> None:
    d, u = flight
    r = np.array(NAVIGATION_LEVER_ARMS)
    previous, before = _previous(d, u)
    for prev, bef in ((previous, before), (previous, None), (None, None)):
        _close(size_effect(d, H, r, prev, bef), _size_effect_array(d, H, r, prev, bef))


@pytest.mark.parametrize(
    "algorithm", ["one-plus-previous", "one-sample", "two-sample", "three-sample", "four-sample"]
)
def test_navigation_increments_are_the_array_form(
    flight: tuple[np.ndarray, np.ndarray], algorithm: str
) -> None:
    d, u = flight[0][:7992], flight[1][:7992]  # 333 intervals of 24 samples
    previous, _ = _previous(d, u)
    for prev in (previous, None):
        new = navigation_increments(d, u, 24, prev, algorithm=algorithm)
        old = _increments_array(d, u, 24, prev, algorithm)
        for a, b in zip(new, old, strict=True):
            _close(a, b)


@pytest.mark.parametrize("algorithm", ["one-plus-previous", "four-sample"])
def test_compensate_is_the_array_form(
    flight: tuple[np.ndarray, np.ndarray], algorithm: str
) -> None:
    d, u = flight
    est = _estimates()
    r = np.array(NAVIGATION_LEVER_ARMS)
    previous, before = _previous(d, u)
    c = compensate(d, u, H, est, 20, previous, algorithm, r, before)
    phi, dv_b, dp_b, reg, psi, d_c, u_c = _compensate_array(
        d, u, H, est, 20, previous, algorithm, r, before
    )
    _close(c.increments.phi, phi)
    _close(c.increments.dv_b, dv_b)
    _close(c.increments.dp_b, dp_b)
    _close(c.regressor, reg)
    _close(c.rectification, psi)
    _close(c.last[0], d_c[-1])
    _close(c.last[1], u_c[-1])
    assert c.before_last is not None
    _close(c.before_last, d_c[-2])


def test_compensate_refuses_what_its_loop_would_read_out_of_bounds(
    flight: tuple[np.ndarray, np.ndarray],
) -> None:
    # the compiled loop does not check its indices: a stretch that is not whole
    # navigation intervals, or dv shorter than dtheta, is refused before it runs
    d, u = flight
    est = _estimates()
    with pytest.raises(ValueError, match="7990 samples are not a multiple of 20"):
        compensate(d[:7990], u[:7990], H, est, 20, None, "one-plus-previous")
    with pytest.raises(ValueError, match="shape"):
        compensate(d, u[:7980], H, est, 20, None, "one-plus-previous")


def test_window_statistics_are_the_array_form(flight: tuple[np.ndarray, np.ndarray]) -> None:
    d, u = flight
    n1 = 500  # 0.25-s windows: 16 of them in the stretch
    new = static_noise._window_statistics(d, u, H, n1)
    for a, b in zip(new, _window_statistics_array(d, u, H, n1), strict=True):
        _close(a, b)
