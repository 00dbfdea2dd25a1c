"""IMU truth model: each error term against its formula, noise statistics, chunking, specs.

Statistical tests are seeded; each states its bound. Unless a test says otherwise the
numbers are navigation grade (``docs/physics.md``, "Typical magnitudes") at h = 1/2000 s.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from scipy.stats import chi2

from flexobs.models import units
from flexobs.models.closed_forms import sensor_level_drift
from flexobs.models.earth import OMEGA_IE
from flexobs.models.flexure import FlexureCoefficients, sensed_rate_first_order
from flexobs.models.sensors import (
    PENDULUM_PRODUCTS,
    AccelSpec,
    GyroSpec,
    ImuCorruptor,
    ImuErrorSpec,
    ImuErrorTruth,
    SensorLevelFlexure,
    sensor_level_g_matrix,
)

H = 1.0 / 2000.0
NAV = ImuErrorSpec.navigation()
# two-sided probability outside every chi-square bound below
ALPHA = 1e-6


def _chi2_bounds(dof: int) -> tuple[float, float]:
    """Bounds on (sample variance / true variance) for ``dof`` independent normals."""
    return chi2.ppf(ALPHA / 2, dof) / dof, chi2.ppf(1 - ALPHA / 2, dof) / dof


def _motion(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact-looking increments: rates ~0.1 rad/s, specific force ~1 g, with dphi = f w h."""
    rng = np.random.default_rng(seed)
    w = 0.1 * rng.standard_normal((n, 3)) + np.array([0.05, -0.02, 0.3])
    f = 3.0 * rng.standard_normal((n, 3)) + np.array([0.0, 0.0, -units.G0])
    return w * H, f * H, f * w * H


def _moments(dtheta: np.ndarray, dv: np.ndarray) -> dict[str, np.ndarray]:
    """The accelerometer terms' moments of samples whose rate and force are constant over each."""
    w, f = dtheta / H, dv / H
    dw = np.diff(np.vstack([w[:1], w]), axis=0)
    ww = np.hstack([w * w, w[:, [0, 0, 1]] * w[:, [1, 2, 2]]])
    ff = np.hstack([f * f, f[:, [0, 0, 1]] * f[:, [1, 2, 2]]])
    return {"dw": dw, "dww": ww * H, "dff": ff * H}


def _run(
    truth: ImuErrorTruth,
    dtheta: np.ndarray,
    dv: np.ndarray,
    dphi: np.ndarray,
    seed: int = 7,
    chunk: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    c = ImuCorruptor(truth, np.random.SeedSequence(seed), H)
    n = len(dtheta)
    step = n if chunk is None else chunk
    mom = _moments(dtheta, dv)
    outs = [
        c.apply(
            dtheta[k : k + step],
            dv[k : k + step],
            dphi[k : k + step],
            {name: x[k : k + step] for name, x in mom.items()},
        )
        for k in range(0, n, step)
    ]
    return np.concatenate([o[0] for o in outs]), np.concatenate([o[1] for o in outs])


# --- all off, and each deterministic term against its formula -----------------------------------


def test_all_errors_off_gives_the_input_exactly() -> None:
    dtheta, dv, dphi = _motion(5000)
    truth = ImuErrorSpec().draw(np.random.default_rng(1))
    got_theta, got_v = _run(truth, dtheta, dv, dphi)
    assert np.array_equal(got_theta, dtheta) and np.array_equal(got_v, dv)


def test_constant_biases_integrate_over_the_sample() -> None:
    """Bias b (rad/s, m/s^2) adds b * h to every increment."""
    b_g = np.array([0.004, -0.007, 0.01]) * units.DEG_PER_HR
    b_a = np.array([20.0, -35.0, 50.0]) * units.MICRO_G
    truth = ImuErrorTruth(gyro_bias=b_g, accel_bias=b_a)
    zeros = np.zeros((100, 3))
    got_theta, got_v = _run(truth, zeros, zeros, zeros)
    np.testing.assert_array_equal(got_theta, np.broadcast_to(b_g * H, (100, 3)))
    np.testing.assert_array_equal(got_v, np.broadcast_to(b_a * H, (100, 3)))


def test_scale_factor_and_misalignment_are_the_matrix_I_plus_diag_sf_plus_M() -> None:
    sf = np.array([3.0, -2.0, 5.0]) * units.PPM
    M = np.array([[0, 2.0, -3.0], [1.0, 0, 4.0], [-2.5, 3.5, 0]]) * units.ARCSEC
    sf_a = np.array([50.0, -80.0, 20.0]) * units.PPM
    M_a = M.T * 1.5
    truth = ImuErrorTruth(
        gyro_scale_factor=sf, gyro_misalignment=M, accel_scale_factor=sf_a, accel_misalignment=M_a
    )
    dtheta, dv, dphi = _motion(2000)
    got_theta, got_v = _run(truth, dtheta, dv, dphi)
    # the error part, against the matrix product: meas_j = sum_i (I + diag(sf) + M)[j, i] in_i;
    # subtracting the input leaves the rounding of its last bit, hence atol of two ulps of it
    for got, x, E in ((got_theta, dtheta, np.diag(sf) + M), (got_v, dv, np.diag(sf_a) + M_a)):
        ulp = np.spacing(np.max(np.abs(x)))
        np.testing.assert_allclose(got - x, x @ E.T, rtol=1e-12, atol=2 * ulp)
    np.testing.assert_allclose(got_theta, dtheta @ (np.eye(3) + np.diag(sf) + M).T, rtol=1e-15)


def test_g_sensitivity_with_a_constant_specific_force() -> None:
    """bias_j = sum_i G[j, i] f_i with f = dv / h."""
    G = (
        np.array([[1.0, -2.0, 0.5], [0.3, 1.2, -0.7], [-1.1, 0.4, 2.0]])
        * units.DEG_PER_HR
        / units.G0
    )
    f = np.array([2.0, -1.0, -units.G0])
    truth = ImuErrorTruth(gyro_g_sensitivity=G)
    zeros = np.zeros((50, 3))
    got_theta, got_v = _run(truth, zeros, np.tile(f * H, (50, 1)), zeros)
    np.testing.assert_allclose(got_theta, np.tile(G @ f * H, (50, 1)), rtol=1e-13, atol=0)
    np.testing.assert_array_equal(got_v, np.tile(f * H, (50, 1)))


def test_system_level_flexure_is_dphi_at_B_and_matches_the_first_order_rate() -> None:
    """Error = dphi @ B; for constant f and w, dphi = f w h and the error rate is eqs. (25)-(26)."""
    beta = FlexureCoefficients.from_arcsec_per_g(
        beta_xy=0.3, beta_xz=-1.2, beta_yx=2.0, beta_yz=0.1, beta_zx=-0.5, beta_zy=0.8
    )
    truth = ImuErrorTruth(flexure=beta)
    _, _, dphi = _motion(1000, seed=3)
    zeros = np.zeros_like(dphi)
    got, _ = _run(truth, zeros, zeros, dphi)
    np.testing.assert_allclose(got, dphi @ beta.matrix(), rtol=1e-13, atol=0)

    f, w = np.array([3.0, -4.0, -units.G0]), np.array([0.2, -0.1, 0.5])
    got, _ = _run(
        truth, np.tile(w * H, (10, 1)), np.tile(f * H, (10, 1)), np.tile(f * w * H, (10, 1))
    )
    expected = sensed_rate_first_order(beta, f, w) * H
    np.testing.assert_allclose(got, np.tile(expected, (10, 1)), rtol=1e-12)


def test_sensor_level_flexure_equals_eq20_for_a_constant_acceleration() -> None:
    """Each gyro drifts by closed_forms.sensor_level_drift of its own bend gamma = beta_f a.

    Gyro j's x', y' are the body axes (j+1, j+2) mod 3 (DITHER_FRAME_AXES).
    """
    parts = (
        SensorLevelFlexure(
            2 * units.ARCMIN, 420.0, 3 * units.ARCSEC, 0.3, 2.0 * units.ARCSEC_PER_G
        ),
        SensorLevelFlexure(
            3 * units.ARCMIN, 390.0, 5 * units.ARCSEC, -1.1, 1.0 * units.ARCSEC_PER_G
        ),
        SensorLevelFlexure(
            1 * units.ARCMIN, 450.0, 8 * units.ARCSEC, 2.0, -0.7 * units.ARCSEC_PER_G
        ),
    )
    truth = ImuErrorTruth(sensor_level=parts)
    f = np.array([1.5 * units.G0, -2.0 * units.G0, -units.G0])
    zeros = np.zeros((20, 3))
    got, _ = _run(truth, zeros, np.tile(f * H, (20, 1)), zeros)
    expected = np.empty(3)
    for j, p in enumerate(parts):
        a_x, a_y = f[(j + 1) % 3], f[(j + 2) % 3]
        expected[j] = sensor_level_drift(
            p.amplitude, p.frequency_hz, p.coning_amplitude, p.beta_f * a_x, p.beta_f * a_y, p.tau0
        )
    np.testing.assert_allclose(got, np.tile(expected * H, (20, 1)), rtol=1e-12)
    assert np.all(np.abs(expected) > 0)
    G = sensor_level_g_matrix(parts)
    assert np.all(np.diag(G) == 0.0)  # acceleration along the dither axis does not bend it


# --- quantization ---------------------------------------------------------------------------


@pytest.mark.parametrize("chunk", [1, 7, 1000, None])
def test_quantized_outputs_are_whole_pulses_and_never_drift(chunk: int | None) -> None:
    """Pulses of 1.5 arcsec and 1e-4 m/s; |sum out - sum in| <= half a pulse (rounding)."""
    q_g, q_a = 1.5 * units.ARCSEC, 1e-4
    truth = ImuErrorTruth(gyro_quantization=q_g, accel_quantization=q_a)
    dtheta, dv, dphi = _motion(3000, seed=5)
    dtheta[1000:1500] *= -0.01  # slow and reversing stretch: many samples without a pulse
    got_theta, got_v = _run(truth, dtheta, dv, dphi, chunk=chunk)
    for got, x, q in ((got_theta, dtheta, q_g), (got_v, dv, q_a)):
        pulses = got / q
        assert np.max(np.abs(pulses - np.rint(pulses))) < 1e-6
        err = np.abs(np.cumsum(got, axis=0) - np.cumsum(x, axis=0))
        assert np.max(err) <= 0.5 * q * (1 + 1e-9)
        assert np.max(err) < q
    assert np.any(got_theta[1000:1500] == 0.0)


# --- angle and velocity random walk ---------------------------------------------------------------


def test_arw_increments_have_std_arw_sqrt_h() -> None:
    """Sample variance of 3 x 400000 ARW/VRW increments vs arw^2 h: chi-square bounds at ALPHA.

    Seed 11. With 1.2e6 degrees of freedom the bounds are about +-0.5 %.
    """
    truth = ImuErrorTruth(gyro_arw=NAV.gyro.arw, accel_vrw=NAV.accel.vrw)
    zeros = np.zeros((400_000, 3))
    got_theta, got_v = _run(truth, zeros, zeros, zeros, seed=11)
    lo, hi = _chi2_bounds(got_theta.size)
    for got, density in ((got_theta, NAV.gyro.arw), (got_v, NAV.accel.vrw)):
        ratio = np.mean(got**2) / (density**2 * H)  # known zero mean: dof = size
        assert lo < ratio < hi


def test_integrated_angle_random_walk_grows_like_arw2_t() -> None:
    """Var of the angle integrated over t = m h is arw^2 t, for m = 10, 100, 1000.

    The segments of one white-noise run are independent, so each estimate is a
    chi-square with 3 * (n / m) degrees of freedom (bounds at ALPHA). Seed 12.
    Then the Allan deviation at tau = 1 s equals arw / sqrt(tau) (white rate noise):
    the non-overlapping estimate from K cluster differences per axis has relative
    standard deviation sqrt(3 / (3 K)) (neighbouring differences share a cluster,
    correlation -1/2); the bound is 5 of those.
    """
    arw = NAV.gyro.arw
    n = 600_000
    zeros = np.zeros((n, 3))
    got, _ = _run(ImuErrorTruth(gyro_arw=arw), zeros, zeros, zeros, seed=12)
    for m in (10, 100, 1000):
        angle = got.reshape(n // m, m, 3).sum(axis=1)
        lo, hi = _chi2_bounds(angle.size)
        assert lo < np.mean(angle**2) / (arw**2 * m * H) < hi

    tau = 1.0
    m = round(tau / H)
    rate = got.reshape(n // m, m, 3).sum(axis=1) / tau
    avar = 0.5 * np.mean(np.diff(rate, axis=0) ** 2)
    k = rate.shape[0] - 1
    assert abs(avar / (arw**2 / tau) - 1) < 5 * math.sqrt(3 / (3 * k))


# --- Gauss-Markov bias instability ----------------------------------------------------------------


def _gm_truth(tau: float) -> ImuErrorTruth:
    return ImuErrorTruth(
        gyro_bias_instability=NAV.gyro.bias_instability,
        gyro_bias_correlation_time=tau,
        accel_bias_instability=NAV.accel.bias_instability,
        accel_bias_correlation_time=2 * tau,
    )


def _ar1_var_sd(n: int, phi: float) -> float:
    """Std of (sample variance / sigma^2) of a long AR(1) run of length n."""
    return math.sqrt(2 * (1 + phi**2) / (n * (1 - phi**2)))


def _bartlett_sd(n: int, phi: float, k: int) -> float:
    """Bartlett's std of the lag-k sample autocorrelation of an AR(1) run of length n."""
    p2k = phi ** (2 * k)
    return math.sqrt(((1 + phi**2) * (1 - p2k) / (1 - phi**2) - 2 * k * p2k) / n)


def test_gauss_markov_variance_and_autocorrelation() -> None:
    """Stationary variance sigma^2 and lag-k autocorrelation exp(-k h / tau), seed 21.

    tau = 0.02 s (40 samples) so that 600000 samples hold 15000 correlation times;
    bounds are 5 of the asymptotic standard deviations (AR(1) sample variance and
    Bartlett's formula for autocorrelations), each pooled over the three axes.
    """
    tau = 0.02
    n = 600_000
    zeros = np.zeros((n, 3))
    got_theta, got_v = _run(_gm_truth(tau), zeros, zeros, zeros, seed=21)
    for got, sigma, tau_i in (
        (got_theta, NAV.gyro.bias_instability, tau),
        (got_v, NAV.accel.bias_instability, 2 * tau),
    ):
        x = got / H
        phi = math.exp(-H / tau_i)
        assert abs(np.mean(x**2) / sigma**2 - 1) < 5 * _ar1_var_sd(3 * n, phi)
        c0 = np.mean(x**2, axis=0)
        for k in (1, 10, 40, 100):
            r = np.mean(np.mean(x[k:] * x[:-k], axis=0) / c0)
            assert abs(r - math.exp(-k * H / tau_i)) < 5 * _bartlett_sd(3 * n, phi, k)


def test_gauss_markov_starts_stationary() -> None:
    """The first sample's bias over 3000 seeds (x 3 axes) has variance sigma^2.

    Chi-square bounds at ALPHA with 9000 degrees of freedom.
    """
    truth = _gm_truth(100.0)
    first = np.array([_run(truth, *([np.zeros((1, 3))] * 3), seed=s)[0][0] for s in range(3000)])
    lo, hi = _chi2_bounds(first.size)
    assert lo < np.mean((first / H) ** 2) / NAV.gyro.bias_instability**2 < hi


# --- chunking, seeds, independence of the streams ----------------------------------------------


def _full_truth() -> ImuErrorTruth:
    spec = dataclasses.replace(
        ImuErrorSpec.navigation(),
        accel=dataclasses.replace(NAV.accel, quantization=1e-5),
        sensor_level=(SensorLevelFlexure(2 * units.ARCMIN, 400.0, 5 * units.ARCSEC, 0.4, 1e-6),)
        * 3,
    )
    # short correlation times so that the Gauss-Markov recursions visibly move in the run
    spec = dataclasses.replace(
        spec,
        gyro=dataclasses.replace(spec.gyro, bias_correlation_time=0.05),
        accel=dataclasses.replace(spec.accel, bias_correlation_time=0.03),
    )
    return spec.draw(np.random.default_rng(2024))


@pytest.mark.parametrize("chunk", [1, 7, 1000])
def test_chunked_runs_are_bit_identical_to_one_call(chunk: int) -> None:
    truth = _full_truth()
    dtheta, dv, dphi = _motion(3001, seed=9)
    whole = _run(truth, dtheta, dv, dphi, seed=5)
    parts = _run(truth, dtheta, dv, dphi, seed=5, chunk=chunk)
    assert np.array_equal(whole[0], parts[0]) and np.array_equal(whole[1], parts[1])


def test_same_seed_same_numbers_other_seed_other_numbers() -> None:
    truth = _full_truth()
    dtheta, dv, dphi = _motion(500)
    a = _run(truth, dtheta, dv, dphi, seed=5)
    b = _run(truth, dtheta, dv, dphi, seed=5)
    c = _run(truth, dtheta, dv, dphi, seed=6)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0]) and not np.array_equal(a[1], c[1])
    # the same SeedSequence object, used twice, repeats the run (its counter is not advanced)
    seed = np.random.SeedSequence(5)
    d = ImuCorruptor(truth, seed, H).apply(dtheta, dv, dphi, _moments(dtheta, dv))
    e = ImuCorruptor(truth, seed, H).apply(dtheta, dv, dphi, _moments(dtheta, dv))
    assert np.array_equal(d[0], a[0]) and np.array_equal(e[0], a[0])


def test_switching_one_noise_source_off_leaves_the_others() -> None:
    """Each noise source has its own stream: with ARW off the GM and VRW draws are unchanged."""
    tau = 0.05
    both = ImuErrorTruth(
        gyro_arw=NAV.gyro.arw,
        gyro_bias_instability=NAV.gyro.bias_instability,
        gyro_bias_correlation_time=tau,
        accel_vrw=NAV.accel.vrw,
    )
    gm_only = dataclasses.replace(both, gyro_arw=0.0)
    arw_only = dataclasses.replace(both, gyro_bias_instability=0.0)
    zeros = np.zeros((2000, 3))
    g_both, a_both = _run(both, zeros, zeros, zeros)
    g_gm, a_gm = _run(gm_only, zeros, zeros, zeros)
    g_arw, _ = _run(arw_only, zeros, zeros, zeros)
    assert np.array_equal(a_both, a_gm)
    np.testing.assert_allclose(g_both, g_gm + g_arw, rtol=1e-12, atol=1e-22)
    # the accelerometer's Gauss-Markov start does not depend on the gyro's being on
    acc = ImuErrorTruth(accel_bias_instability=1e-4, accel_bias_correlation_time=1.0)
    acc_gyro = dataclasses.replace(acc, gyro_bias_instability=1e-7, gyro_bias_correlation_time=1.0)
    assert np.array_equal(_run(acc, zeros, zeros, zeros)[1], _run(acc_gyro, zeros, zeros, zeros)[1])


# --- specs, draws, presets, storage ---------------------------------------------------------------


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: GyroSpec(arw=-1e-6), "GyroSpec.arw"),
        (lambda: GyroSpec(bias_sigma=math.nan), "GyroSpec.bias_sigma"),
        (lambda: GyroSpec(scale_factor_sigma=math.inf), "GyroSpec.scale_factor_sigma"),
        (lambda: GyroSpec(bias_instability=1e-8), "GyroSpec.bias_correlation_time"),
        (lambda: GyroSpec(bias_correlation_time=-1.0), "GyroSpec.bias_correlation_time"),
        (lambda: GyroSpec(quantization=-1e-6), "GyroSpec.quantization"),
        (lambda: GyroSpec(misalignment_sigma=-1e-6), "GyroSpec.misalignment_sigma"),
        (lambda: GyroSpec(g_sensitivity_sigma=-1e-9), "GyroSpec.g_sensitivity_sigma"),
        (lambda: AccelSpec(vrw=-1e-5), "AccelSpec.vrw"),
        (
            lambda: AccelSpec(bias_instability=1e-5, bias_correlation_time=0.0),
            "AccelSpec.bias_correlation_time",
        ),
        (lambda: AccelSpec(quantization=-1e-4), "AccelSpec.quantization"),
        (lambda: SensorLevelFlexure(amplitude=-1e-3), "SensorLevelFlexure.amplitude"),
        (lambda: SensorLevelFlexure(beta_f=math.nan), "SensorLevelFlexure.beta_f"),
        (lambda: ImuErrorSpec(flexure=FlexureCoefficients(beta_zy=math.inf)), "flexure.beta_zy"),
        (lambda: ImuErrorTruth(gyro_bias=[0, 0]), "ImuErrorTruth.gyro_bias"),
        (lambda: ImuErrorTruth(accel_misalignment=np.eye(3)), "ImuErrorTruth.accel_misalignment"),
        (lambda: ImuErrorTruth(gyro_arw=-1.0), "ImuErrorTruth.gyro_arw"),
        (
            lambda: ImuCorruptor(ImuErrorTruth(), np.random.SeedSequence(0), 0.0),
            "sample interval h",
        ),
        (lambda: ImuErrorSpec.preset("military"), "military"),
    ],
)
def test_bad_specs_raise_naming_the_field(make: object, field: str) -> None:
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        make()  # type: ignore[operator]


def test_bad_chunks_raise_naming_the_argument() -> None:
    c = ImuCorruptor(ImuErrorTruth(), np.random.SeedSequence(0), H)
    z = np.zeros((4, 3))
    with pytest.raises(ValueError, match="dv"):
        c.apply(z, np.zeros((4, 2)), z)
    with pytest.raises(ValueError, match="dphi"):
        c.apply(z, z, np.full((4, 3), np.nan))
    with pytest.raises(ValueError, match="same length"):
        c.apply(z, z, np.zeros((5, 3)))


def test_draws_have_the_spec_sigmas() -> None:
    """Over 4000 seeded draws (seed 31) the turn-on biases, scale factors and misalignments
    have the spec's sigma: chi-square bounds at ALPHA; misalignment diagonals are zero."""
    spec = dataclasses.replace(NAV, gyro=dataclasses.replace(NAV.gyro, g_sensitivity_sigma=1e-8))
    rng = np.random.default_rng(31)
    truths = [spec.draw(rng) for _ in range(4000)]
    checks = {
        "gyro_bias": spec.gyro.bias_sigma,
        "gyro_scale_factor": spec.gyro.scale_factor_sigma,
        "gyro_g_sensitivity": spec.gyro.g_sensitivity_sigma,
        "accel_bias": spec.accel.bias_sigma,
        "accel_scale_factor": spec.accel.scale_factor_sigma,
    }
    for name, sigma in checks.items():
        values = np.array([getattr(t, name) for t in truths])
        lo, hi = _chi2_bounds(values.size)
        assert lo < np.mean(values**2) / sigma**2 < hi, name
    for name, sigma in (
        ("gyro_misalignment", spec.gyro.misalignment_sigma),
        ("accel_misalignment", spec.accel.misalignment_sigma),
    ):
        values = np.array([getattr(t, name) for t in truths])
        assert np.all(values[:, [0, 1, 2], [0, 1, 2]] == 0.0)
        off = values[:, ~np.eye(3, dtype=bool)]
        lo, hi = _chi2_bounds(off.size)
        assert lo < np.mean(off**2) / sigma**2 < hi, name
    # given, not drawn
    assert all(t.flexure == spec.flexure and t.gyro_arw == spec.gyro.arw for t in truths[:10])


def test_switching_one_drawn_term_off_leaves_the_others() -> None:
    spec_off = dataclasses.replace(NAV, gyro=dataclasses.replace(NAV.gyro, scale_factor_sigma=0.0))
    a = NAV.draw(np.random.default_rng(4))
    b = spec_off.draw(np.random.default_rng(4))
    assert np.all(b.gyro_scale_factor == 0.0)
    assert np.array_equal(a.gyro_bias, b.gyro_bias) and np.array_equal(a.accel_bias, b.accel_bias)


def test_as_dict_round_trip_through_json() -> None:
    truth = _full_truth()
    stored = {k: np.asarray(v).tolist() for k, v in truth.as_dict().items()}
    back = ImuErrorTruth.from_dict(json.loads(json.dumps(stored)))
    for key, value in truth.as_dict().items():
        assert np.array_equal(back.as_dict()[key], value), key
    assert back.sensor_level == truth.sensor_level and back.flexure == truth.flexure
    with pytest.raises(ValueError, match="gyro_arw"):
        ImuErrorTruth.from_dict({k: v for k, v in stored.items() if k != "gyro_arw"})
    with pytest.raises(ValueError, match="gyro_bogus"):
        ImuErrorTruth.from_dict({**stored, "gyro_bogus": 1.0})


def test_navigation_preset_lies_in_the_typical_ranges() -> None:
    """docs/physics.md, "Typical magnitudes (navigation grade, dithered RLG)"."""
    g, a = NAV.gyro, NAV.accel
    assert 0.003 <= g.bias_sigma / units.DEG_PER_HR <= 0.01
    assert 0.001 <= g.arw / units.DEG_PER_SQRT_HR <= 0.003
    assert 1 <= g.scale_factor_sigma / units.PPM <= 5
    assert 1 <= g.misalignment_sigma / units.ARCSEC <= 10
    assert 1 <= g.quantization / units.ARCSEC <= 2
    assert 10 <= a.bias_sigma / units.MICRO_G <= 50
    assert 5 <= a.vrw / units.MICRO_G_PER_SQRT_HZ <= 20
    assert 20 <= a.scale_factor_sigma / units.PPM <= 100
    beta = NAV.flexure.as_arcsec_per_g()
    assert all(0.1 <= v <= 2 for v in beta.values())
    assert ImuErrorSpec.preset() == NAV


def test_presets_get_worse_grade_by_grade() -> None:
    specs = [ImuErrorSpec.preset(name) for name in ImuErrorSpec.GRADES]
    for attr in ("bias_sigma", "arw", "scale_factor_sigma"):
        values = [getattr(s.gyro, attr) for s in specs]
        assert values == sorted(values) and len(set(values)) == len(values), attr
    values = [s.accel.bias_sigma for s in specs]
    assert values == sorted(values)
    tactical = ImuErrorSpec.tactical()
    assert tactical.gyro.bias_sigma == pytest.approx(units.DEG_PER_HR)  # ~1 deg/hr
    assert tactical.accel.bias_sigma == pytest.approx(1000 * units.MICRO_G)  # ~1 mg
    assert ImuErrorSpec.preset("tactical", flexure=NAV.flexure).flexure == NAV.flexure


def _array_model(
    truth: ImuErrorTruth,
    seed: np.random.SeedSequence,
    dtheta: np.ndarray,
    dv: np.ndarray,
    dphi: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The model of the module docstring written with whole arrays, one call over the run."""
    rngs = [
        np.random.default_rng(np.random.SeedSequence(seed.entropy, spawn_key=(*seed.spawn_key, i)))
        for i in range(5)
    ]  # gyro_arw, accel_vrw, gyro_gm, accel_gm, gm_initial
    x0 = rngs[4].standard_normal((2, 3))
    n = dtheta.shape[0]

    def plus_times(x: np.ndarray, E: np.ndarray) -> np.ndarray:
        return x[:, 0:1] * E[:, 0] + x[:, 1:2] * E[:, 1] + x[:, 2:3] * E[:, 2]

    def gauss_markov(
        sigma: float, tau: float, x: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray:
        if sigma == 0.0:
            return np.zeros((n, 3))
        phi = math.exp(-H / tau)
        u = sigma * math.sqrt(-math.expm1(-2.0 * H / tau)) * rng.standard_normal((n, 3))
        out = np.empty((n, 3))
        out[0] = sigma * x
        for k in range(1, n):
            out[k] = u[k - 1] + phi * out[k - 1]
        return out

    def quantize(x: np.ndarray, pulse: float) -> np.ndarray:
        if pulse == 0.0:
            return x
        count = np.rint(np.cumsum(x, axis=0) / pulse)
        return np.diff(np.concatenate([np.zeros((1, 3)), count]), axis=0) * pulse

    t = truth
    gyro_E = np.diag(t.gyro_scale_factor) + t.gyro_misalignment
    accel_E = np.diag(t.accel_scale_factor) + t.accel_misalignment
    x = dtheta + plus_times(dphi, t.flexure.matrix().T)
    x = x + plus_times(x, gyro_E)
    gm = gauss_markov(t.gyro_bias_instability, t.gyro_bias_correlation_time, x0[0], rngs[2])
    x = x + ((t.gyro_bias + gm) + plus_times(dv / H, t.gyro_g_matrix())) * H
    if t.gyro_arw > 0.0:
        x = x + (t.gyro_arw * math.sqrt(H)) * rngs[0].standard_normal((n, 3))
    # size effect and rectification at each proof mass (the moments of _moments)
    mom = _moments(dtheta, dv)
    dw, W, dff = mom["dw"], mom["dww"], mom["dff"]
    R, K2, Kc = t.accel_lever_arms, t.accel_g2_sensitivity, t.accel_cross_coupling
    trW = W[:, 0] + W[:, 1] + W[:, 2]
    Wfull = W[:, [[0, 3, 4], [3, 1, 5], [4, 5, 2]]]  # (n, 3, 3)
    z = np.empty((n, 3))
    for j in range(3):
        a, b = (j + 1) % 3, (j + 2) % 3
        tangential = dw[:, a] * R[j, b] - dw[:, b] * R[j, a]
        Wr = Wfull[:, j, 0] * R[j, 0] + Wfull[:, j, 1] * R[j, 1] + Wfull[:, j, 2] * R[j, 2]
        rect = K2[j] * dff[:, j] + Kc[j] * dff[:, PENDULUM_PRODUCTS[j]]
        z[:, j] = dv[:, j] + ((tangential + (Wr - trW * R[j, j])) + rect)
    y = z + plus_times(z, accel_E)
    gm_a = gauss_markov(t.accel_bias_instability, t.accel_bias_correlation_time, x0[1], rngs[3])
    y = y + (t.accel_bias + gm_a) * H
    if t.accel_vrw > 0.0:
        y = y + (t.accel_vrw * math.sqrt(H)) * rngs[1].standard_normal((n, 3))
    return quantize(x, t.gyro_quantization), quantize(y, t.accel_quantization)


@pytest.mark.parametrize("grade", ["full", "navigation", "perfect"])
def test_compiled_model_is_the_array_form_bit_for_bit(grade: str) -> None:
    """ImuCorruptor's sample loop against the docstring's model as array operations.

    Same streams, same operations in the same order: the outputs agree exactly
    (chunked, too), every term on (quantization of both sensors included).
    """
    truth = {
        "full": _full_truth(),
        "navigation": NAV.draw(np.random.default_rng(3)),
        "perfect": ImuErrorTruth(),
    }[grade]
    dtheta, dv, dphi = _motion(2500, seed=4)
    expected = _array_model(truth, np.random.SeedSequence(11), dtheta, dv, dphi)
    got = _run(truth, dtheta, dv, dphi, seed=11, chunk=333)
    assert np.array_equal(got[0], expected[0]) and np.array_equal(got[1], expected[1])


def test_vehicle_presets_sit_where_their_data_sheets_put_them() -> None:
    # the figures the docstrings quote from the data sheets of each class (rounded)
    fog, mems = ImuErrorSpec.preset("automotive-fog"), ImuErrorSpec.preset("automotive-mems")
    assert 0.01 <= fog.gyro.arw / units.DEG_PER_SQRT_HR <= 0.02
    assert 1.0 <= fog.gyro.bias_sigma / units.DEG_PER_HR <= 3.0
    assert 0.25 <= mems.gyro.arw / units.DEG_PER_SQRT_HR <= 0.4
    assert 50 <= mems.accel.vrw / units.MICRO_G_PER_SQRT_HZ <= 80
    # a FOG unit gyrocompasses (bias well below the Earth's rate), a MEMS one cannot
    assert fog.gyro.bias_sigma < 0.2 * OMEGA_IE < mems.gyro.bias_sigma
    # both between the tactical and the consumer grade in accelerometer bias
    tactical, consumer = ImuErrorSpec.tactical(), ImuErrorSpec.consumer()
    for spec in (fog, mems):
        assert tactical.accel.bias_sigma <= spec.accel.bias_sigma < consumer.accel.bias_sigma
        assert spec.flexure == FlexureCoefficients()
