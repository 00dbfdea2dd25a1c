"""Vibration sources: exact derivatives, the PSD they promise, chunk-free determinism."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import welch

from flexobs.datasets.vibration import (
    AccelerationPsd,
    PhaseLevel,
    RandomVibration,
    Sinusoids,
    SweptSine,
)
from flexobs.models import units
from flexobs.models.isolator import Isolator, motion_covariance

PSD = AccelerationPsd((10.0, 40.0, 500.0, 1500.0), (0.001, 0.004, 0.004, 0.001))


def _cd(f, t: np.ndarray, h: float) -> np.ndarray:  # type: ignore[no-untyped-def]
    return (f(t - 2 * h) - 8 * f(t - h) + 8 * f(t + h) - f(t + 2 * h)) / (12 * h)


def _check_derivatives(source: object, t: np.ndarray, h: float, rel: float) -> None:
    m = source.motion(t)  # type: ignore[attr-defined]

    def part(name: str):  # type: ignore[no-untyped-def]
        return lambda x: getattr(source.motion(x), name)  # type: ignore[attr-defined]

    for value, deriv in (("dp", "dp_dot"), ("dp_dot", "dp_ddot"), ("dphi", "dphi_dot")):
        scale = np.abs(getattr(m, deriv)).max()
        assert np.abs(_cd(part(value), t, h) - getattr(m, deriv)).max() < rel * scale, value


def test_sinusoid_and_sweep_derivatives() -> None:
    t = np.linspace(0.01, 1.99, 301)
    tones = Sinusoids(
        (60.0,),
        (np.array([2.0, 0.0, 1.0]) * units.G0,),
        (np.array([0, 1, 2.0]),),
        (np.array([1e-4, 2e-4, 0]),),
        (np.zeros(3),),
    )
    _check_derivatives(tones, t, 1e-5, 1e-6)
    m = tones.motion(np.array([0.0125 / 3]))  # quarter period of 60 Hz at zero phase
    assert m.dp_ddot[0, 0] == pytest.approx(2 * units.G0 * np.sin(np.pi / 2), rel=1e-12)
    for log in (False, True):
        sweep = SweptSine(
            20.0, 200.0, 0.2, 1.8, np.array([1.0, 2.0, 3.0]), np.array([1e-4, 0, 0]), log=log
        )
        _check_derivatives(sweep, t, 1e-5, 1e-5)


def test_random_vibration_has_the_requested_psd() -> None:
    """Without isolation (rigid, no rocking) the block acceleration PSD is the base PSD.

    Bound: Welch averages of 4096-point segments over 60 s (about 230 segments),
    averaged again over 20 bins: the relative standard error is about
    1/sqrt(230 * 20) = 1.5%, so 1 dB (26%) is a 17-sigma bound; seed 7.
    """
    stiff = Isolator(
        translation_hz=[5e4] * 3, rotation_hz=[6e4] * 3, cg_offset=np.zeros(3), mounting=np.zeros(3)
    )
    rv = RandomVibration((PSD,), (PhaseLevel(((-1e9, 1e9),)),), stiff, np.random.SeedSequence(7))
    fs = 8000.0
    t = np.arange(0.0, 60.0, 1 / fs)
    a = rv.motion(t).dp_ddot
    f, P = welch(a, fs=fs, nperseg=4096, axis=0)
    idx = np.flatnonzero((f >= 15) & (f <= 1400))
    idx = idx[: idx.size // 20 * 20]
    measured = P[idx].reshape(-1, 20, 3).mean(axis=1)
    wanted = PSD(f[idx]).reshape(-1, 20, 3).mean(axis=1)
    assert np.abs(10 * np.log10(measured / wanted)).max() < 1.0
    # rms from the breakpoints
    assert a.std(axis=0) / units.G0 == pytest.approx(PSD.rms_g(), rel=0.05)


def test_velocity_and_acceleration_covariance_match_the_isolator_prediction() -> None:
    """Second moments of the block's velocity and acceleration against ``motion_covariance``.

    60 s of one random process at 8 kHz (seed 3): each variance within 3 standard errors
    (from 12 independent blocks) plus 3% of itself, each correlation within 0.05 of the
    prediction's; the prediction's correlations are below 0.1, so the check of the
    off-diagonal terms is that the axes stay nearly independent, as the model says.
    """
    iso = Isolator()
    rv = RandomVibration((PSD,), (PhaseLevel(((-1e9, 1e9),)),), iso, np.random.SeedSequence(3))
    t = np.arange(0.0, 60.0, 1 / 8000.0)
    m = rv.motion(t)
    f = np.geomspace(1.0, 5000.0, 6000)
    for derivative, x in ((1, m.dp_dot), (2, m.dp_ddot)):
        C = motion_covariance(iso, f, PSD(f), derivative)
        blocks = np.array([b.T @ b / len(b) for b in x.reshape(12, -1, 3)])
        E = blocks.mean(axis=0)
        sem = blocks.std(axis=0, ddof=1) / np.sqrt(12)
        d = np.diag(C)
        assert np.all(np.abs(np.diag(E) - d) < 0.03 * d + 3 * np.diag(sem)), (np.diag(E), d)
        corr = C / np.sqrt(np.outer(d, d))
        got = E / np.sqrt(np.outer(np.diag(E), np.diag(E)))
        assert np.abs(got - corr).max() < 0.05, (got, corr)
    with pytest.raises(ValueError, match="derivative"):
        motion_covariance(iso, f, PSD(f), 0)


def test_rectified_products_match_the_isolator_prediction() -> None:
    """Mean of f_i w_i against the cross-spectrum the isolator model predicts.

    Prediction: sum over base axes of the integral of S_b Re(H_a conj(H_w)) df,
    H_a = -w^2 H_disp and H_w = i w H_rot (one-sided PSD). Bound: 10% of the
    largest product plus 3 standard errors estimated from 12 independent blocks.
    """
    iso = Isolator()
    rv = RandomVibration((PSD,), (PhaseLevel(((-1e9, 1e9),)),), iso, np.random.SeedSequence(3))
    fs = 8000.0
    t = np.arange(0.0, 120.0, 1 / fs)
    m = rv.motion(t)
    prod = m.dp_ddot * m.dphi_dot  # small-angle rate of the block
    f = np.linspace(1.0, 2000.0, 40000)
    H = iso.response(f)
    w = 2 * np.pi * f
    Ha = -(w**2)[:, None, None] * H[:, :3]
    Hw = 1j * w[:, None, None] * H[:, 3:]
    # output axis i, base axis j: S_j Re(H_a,ij conj(H_w,ij)), summed over j
    cross_spec = ((Ha * np.conj(Hw)).real * PSD(f)[:, None, :]).sum(axis=2)
    predicted = np.trapezoid(cross_spec, f, axis=0)
    blocks = prod.reshape(12, -1, 3).mean(axis=1)
    sem = blocks.std(axis=0, ddof=1) / np.sqrt(12)
    scale = np.abs(predicted).max()
    assert np.all(np.abs(prod.mean(axis=0) - predicted) < 0.1 * scale + 3 * sem)
    # and the products are not negligible: rocking correlates f_i and w_i
    k = np.argmax(np.abs(predicted))
    assert abs(predicted[k]) > 5 * sem[k]


def test_random_vibration_is_the_same_however_it_is_cut() -> None:
    rv = RandomVibration(
        (PSD,), (PhaseLevel(((-1e9, 1e9),)),), Isolator(), np.random.SeedSequence(11)
    )
    t = np.linspace(0.0, 12.0, 50001)
    whole = rv.motion(t)
    parts = [rv.motion(t[:20000]), rv.motion(t[20000:])]
    for k in range(5):
        joined = np.concatenate([parts[0][k], parts[1][k]])
        assert np.abs(joined - whole[k]).max() <= 1e-12 * np.abs(whole[k]).max()
    _check_derivatives(rv, np.linspace(1.0, 1.01, 41), 2e-6, 1e-4)


def test_phase_levels_crossfade_and_switch_off() -> None:
    a = PhaseLevel(((0.0, 10.0),), ramp=2.0)
    b = PhaseLevel(((10.0, 20.0),), ramp=2.0)
    t = np.linspace(-5, 25, 3001)
    assert np.abs(a.gain(t) ** 2 + b.gain(t) ** 2 - 1)[(t > 1) & (t < 19)].max() < 1e-12
    assert a.gain(np.array([-1.5]))[0] == 0.0 and a.gain(np.array([5.0]))[0] == 1.0


def test_bad_psd() -> None:
    with pytest.raises(ValueError, match="increasing"):
        AccelerationPsd((100.0, 10.0), (0.01, 0.01))
    with pytest.raises(ValueError, match="positive"):
        AccelerationPsd((10.0, 100.0), (0.01, -0.01))
    with pytest.raises(ValueError, match="knot rate"):
        RandomVibration(
            (PSD,),
            (PhaseLevel(((0, 1),)),),
            Isolator(),
            np.random.SeedSequence(0),
            knot_rate_hz=2000.0,
        )


def test_spans_starting_on_a_knot_evaluate() -> None:
    """A span whose first time rounds onto a knot still lies inside its spline."""
    rv = RandomVibration(
        (PSD,), (PhaseLevel(((-1e9, 1e9),)),), Isolator(), np.random.SeedSequence(2)
    )
    # 2408.45 * 8000 rounds up to a whole knot in float64
    for t0 in (2408.45, 0.1, 1.0 / 8000.0):
        m = rv.motion(np.array([t0, t0 + 0.01]))
        assert np.all(np.isfinite(np.concatenate(m, axis=1)))


def test_compiled_noise_and_shaping_are_numpys_numbers() -> None:
    """The compiled draws are the generator's ``standard_normal`` stream, the shaping einsum's.

    Both hold bit for bit, so the vibration is the one the array code defines:
    the draws over many seeds and lengths (the ziggurat's rare branches
    included), with the generator left where numpy would leave it.
    """
    from flexobs.datasets import _kernels

    for seed in range(40):
        n = 1 + 997 * seed
        a = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(3, seed)))
        b = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(3, seed)))
        out = np.empty((3, n))
        _kernels.standard_normal_by_axis(b, out)
        assert np.array_equal(out, a.standard_normal((n, 3)).T)
        assert np.array_equal(a.standard_normal(4), b.standard_normal(4))
    rng = np.random.default_rng(1)
    F = 1000
    H = rng.standard_normal((6, 3, F)) + 1j * rng.standard_normal((6, 3, F))
    X = rng.standard_normal((6, F)) + 1j * rng.standard_normal((6, F))
    Y = np.empty((12, F), dtype=complex)
    _kernels.shape_kernel(
        np.ascontiguousarray(H.real),
        np.ascontiguousarray(H.imag),
        X.view(np.float64),
        Y.view(np.float64),
    )
    for b in range(2):
        expected = np.einsum("fij,fj->fi", H.transpose(2, 0, 1), X[3 * b : 3 * b + 3].T)
        assert np.array_equal(Y[6 * b : 6 * b + 6], expected.T)


def test_spline_coefficients_do_not_depend_on_the_order_they_are_made_in() -> None:
    """Blocks are made in pairs and kept a while; any order of requests gives the same numbers."""
    from flexobs.datasets.vibration import NOISE_BLOCK

    def make() -> RandomVibration:
        return RandomVibration(
            (PSD, PSD),
            (PhaseLevel(((-1e9, 20.0),)), PhaseLevel(((20.0, 1e9),))),
            Isolator(),
            np.random.SeedSequence(13),
        )

    dt = 1.0 / 8000.0
    span = (-0.3, 3.2 * NOISE_BLOCK * dt)
    j0, reference = make().spline_coefficients(*span)
    rv = make()
    for a, b in [(2.5 * NOISE_BLOCK * dt, span[1]), (0.0, 1.0), (19.0, 21.0), (-0.3, 0.2)]:
        j, part = rv.spline_coefficients(a, b)
        assert np.array_equal(part, reference[:, j - j0 : j - j0 + part.shape[1]])
    assert np.array_equal(rv.spline_coefficients(*span)[1], reference)
