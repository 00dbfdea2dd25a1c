"""The accelerometers' size effect and vibration rectification, truth and filter.

Truth: accelerometer ``j`` at lever arm ``r_j`` senses ``e_j . (f + w_dot x r_j +
w x (w x r_j))`` plus ``K2_j f_j^2`` (``models/sensors.py``). Checked against
closed forms: a pure rotation at constant angular acceleration (the lever-arm
specific force integrated by an independent quadrature), and a single-axis
shaker tone through the whole simulator (the moments ``dw``, ``dww``, ``dff``
and the corrupted output in closed form). Filter: the kHz stage's size-effect
compensation leaves exactly the in-sample loss of the centripetal term, and
on the shaker's x dwells the filter estimates ``K2_x`` to within 3 sigma, while
the same data without the ``K2`` states bias ``beta``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.estimators.compensation import size_effect
from flexobs.experiments.cli import main
from flexobs.models import units
from flexobs.models.sensors import NAVIGATION_LEVER_ARMS, ImuCorruptor, ImuErrorSpec, ImuErrorTruth

H = 1.0 / 2000.0
R = np.array(NAVIGATION_LEVER_ARMS)
K2 = np.array([20.0, -12.0, 7.0]) * units.MICRO_G / units.G0**2
KC = np.array([-9.0, 0.0, 0.0]) * units.MICRO_G / units.G0**2


def _constant_acceleration(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``w(t) = w0 + alpha t`` from t = 0: sample edges, rate at the edges, w0, alpha."""
    w0 = np.array([0.3, -0.2, 0.5])
    alpha = np.array([40.0, -25.0, 60.0])  # rad/s^2
    edges = H * np.arange(n + 1)
    return edges, w0 + alpha * edges[:, None], w0, alpha


def _lever_arm_force(w: np.ndarray, w_dot: np.ndarray) -> np.ndarray:
    """What each accelerometer senses beyond the reference point's force, (n, 3)."""
    out = np.empty((w.shape[0], 3))
    for j in range(3):
        a = np.cross(w_dot, R[j]) + np.cross(w, np.cross(w, R[j]))
        out[:, j] = a[:, j]
    return out


def _quadrature(edges: np.ndarray, fn: object) -> np.ndarray:
    """Integral of ``fn(t)`` (n, 3) over each sample, 5-point Gauss-Legendre (exact to degree 9)."""
    x, wt = np.polynomial.legendre.leggauss(5)
    a, b = edges[:-1], edges[1:]
    out = np.zeros((a.size, 3))
    for xi, wi in zip(x, wt, strict=True):
        t = 0.5 * (a + b) + 0.5 * (b - a) * xi
        out += 0.5 * (b - a)[:, None] * wi * fn(t)  # type: ignore[operator]
    return out


def test_pure_rotation_at_constant_angular_acceleration_gives_the_lever_arm_force() -> None:
    """``w_dot x r + w x (w x r)`` integrated over each sample, by the truth model.

    The reference point does not move (zero specific force there); the moments
    are exact for a rate linear in time: ``dw = alpha h``, the integral of
    ``w w^T`` is ``h w_m w_m^T + alpha alpha^T h^3 / 12`` (``w_m`` the mid-sample
    rate). The output is held to an independent quadrature of the lever-arm
    force to rounding (1e-15 m/s against increments of 1e-5 m/s).
    """
    n = 400
    edges, _, w0, alpha = _constant_acceleration(n)
    w_mid = w0 + alpha * (edges[:-1] + 0.5 * H)[:, None]
    ww = np.einsum("ni,nj->nij", w_mid, w_mid) * H + np.outer(alpha, alpha) * H**3 / 12
    moments = {
        "dw": np.tile(alpha * H, (n, 1)),
        "dww": ww[:, [0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]],
        "dff": np.zeros((n, 6)),
    }
    truth = ImuErrorTruth(accel_lever_arms=R)
    c = ImuCorruptor(truth, np.random.SeedSequence(1), H)
    dtheta = w_mid * H
    _, dv = c.apply(dtheta, np.zeros((n, 3)), np.zeros((n, 3)), moments)

    def force(t: np.ndarray) -> np.ndarray:
        return _lever_arm_force(w0 + alpha * t[:, None], np.tile(alpha, (t.size, 1)))

    expected = _quadrature(edges, force)
    assert np.abs(expected).max() > 1e-5  # the effect is there: 2 cm at 0.5 rad/s, 60 rad/s^2
    np.testing.assert_allclose(dv, expected, rtol=0, atol=1e-15)


def _tone_scenario(rotation_arcsec: float, accel_g: float) -> sm.Simulation:
    """A level block at rest on flat ground, a shaker tone about and along x at 80 Hz."""
    text = f"""
name = "x-tone"
description = "single-axis tone"
seed = 5
[earth]
model = "flat"
[mission]
initial_heading_deg = 0.0
[[mission.segment]]
phase = "dwell"
duration_s = 2.0
[imu]
rate_hz = 2000.0
grade = "perfect"
[[vibration.sine]]
frequency_hz = 80.0
accel_g = [{accel_g}, 0.0, 0.0]
accel_phase_deg = [30.0, 0.0, 0.0]
rotation_arcsec = [{rotation_arcsec}, 0.0, 0.0]
rotation_phase_deg = [-50.0, 0.0, 0.0]
"""
    scn = sc.parse(text, "x-tone.toml")
    return sm.prepare(scn, text)


def test_simulator_moments_and_output_of_a_shaker_tone_are_the_closed_forms() -> None:
    """Rotation ``eps sin(nu t + b)`` about x and force ``A sin(nu t + a)`` along x.

    The body rate of a single-axis rotation is ``eps nu cos(nu t + b)`` exactly
    and a rotation about x leaves ``f_x`` as it is, so per sample ``[t0, t1]``:
    ``dw_x = eps nu (cos(nu t1 + b) - cos(nu t0 + b))``, the integral of
    ``w_x^2`` is ``(eps nu)^2 / 2 (h + (sin 2(nu t1 + b) - sin 2(nu t0 + b)) /
    (2 nu))``, that of ``f_x^2`` likewise with ``A``, ``a`` and a minus sign.
    With gravity on z, ``f_x f_z`` integrates to ``-g A (cos(nu t0 + a) - cos(nu t1
    + a)) / nu``, the x accelerometer's cross-coupling product (pendulum axis z).
    The accelerometers then see, beyond a perfect IMU: ``K2_x dff_x + Kc_x dff_xz`` on x,
    ``-r_yz dw_x - r_yy W_xx`` on y and ``r_zy dw_x - r_zz W_xx + K2_z g^2 h`` on
    z (the
    tangential ``w_dot x r`` and centripetal ``w x (w x r)`` terms of a rotation
    about x). Tolerances: 1e-12 of the largest value for the rate change (the
    rate at the sample edges), 1e-10 for the integrals (the quadrature's nodes
    are chosen to hold products of the band to 1e-10, ``quadrature_nodes``).
    """
    eps_as, a_g = 60.0, 3.0
    sim = _tone_scenario(eps_as, a_g)
    eps, A = eps_as * units.ARCSEC, a_g * units.G0
    nu = 2 * math.pi * 80.0
    b, a = -50.0 * units.DEG, 30.0 * units.DEG
    n = 1000
    t1 = H * np.arange(1, n + 1)
    t0 = t1 - H
    inc = sim.truth.increments(t1, H, sim.nodes, sim.pieces)
    dw = eps * nu * (np.cos(nu * t1 + b) - np.cos(nu * t0 + b))
    Wxx = (
        (eps * nu) ** 2
        / 2
        * (H + (np.sin(2 * (nu * t1 + b)) - np.sin(2 * (nu * t0 + b))) / (2 * nu))
    )
    Fxx = A**2 / 2 * (H - (np.sin(2 * (nu * t1 + a)) - np.sin(2 * (nu * t0 + a))) / (2 * nu))
    np.testing.assert_allclose(inc.dw[:, 0], dw, rtol=0, atol=1e-12 * np.abs(dw).max())
    assert np.abs(inc.dw[:, 1:]).max() < 1e-12 * np.abs(dw).max()
    np.testing.assert_allclose(inc.dww[:, 0], Wxx, rtol=0, atol=1e-10 * Wxx.max())
    assert np.abs(inc.dww[:, 1:]).max() < 1e-10 * Wxx.max()
    np.testing.assert_allclose(inc.dff[:, 0], Fxx, rtol=0, atol=1e-10 * Fxx.max())
    # the compiled node loop and the array form agree
    arr = sim.truth.increments(t1, H, sim.nodes, sim.pieces, compiled=False)
    for name in ("dww", "dff", "dw"):
        np.testing.assert_allclose(getattr(inc, name), getattr(arr, name), rtol=1e-10, atol=1e-20)

    def out(truth: ImuErrorTruth) -> np.ndarray:
        c = ImuCorruptor(truth, np.random.SeedSequence(2), H)
        return c.apply(inc.dtheta, inc.dv, inc.dphi, inc.moments())[1]

    errors = ImuErrorTruth(accel_lever_arms=R, accel_g2_sensitivity=K2, accel_cross_coupling=KC)
    extra = out(errors) - out(ImuErrorTruth())
    # the x accelerometer's pendulum axis is z, where gravity is: f_x f_z = -g A sin(...),
    # to the 1 - cos(eps) = 4.2e-8 by which the rotation takes gravity off z
    Fxz = -units.G0 * A * (np.cos(nu * t0 + a) - np.cos(nu * t1 + a)) / nu
    np.testing.assert_allclose(inc.dff[:, 4], Fxz, rtol=0, atol=1e-7 * np.abs(Fxz).max())
    # gravity stays on z (to 1 - cos(60 arcsec) = 4e-8): K2_z g^2 there
    g2h = units.G0**2 * H
    expected = np.column_stack(
        [
            K2[0] * Fxx + KC[0] * Fxz,
            -R[1, 2] * dw - R[1, 1] * Wxx,
            R[2, 1] * dw - R[2, 2] * Wxx + K2[2] * g2h,
        ]
    )
    np.testing.assert_allclose(extra, expected, rtol=0, atol=1e-10 * np.abs(expected).max())
    # rectified over whole periods (40 samples a period at 80 Hz): K2 A^2 / 2 on x and the
    # centripetal -r (eps nu)^2 / 2 on y and z, while the tangential term averages out
    # (left out: K2 of the gravity the rotation tips onto y, g^2 eps^2 / 2 K2_y = 5e-12 m/s^2)
    mean = extra[:1000].sum(0) / (1000 * H)
    rect = (eps * nu) ** 2 / 2
    np.testing.assert_allclose(
        mean, [K2[0] * A**2 / 2, -R[1, 1] * rect, -R[2, 2] * rect + K2[2] * units.G0**2], rtol=1e-7
    )


def test_khz_compensation_leaves_only_the_in_sample_centripetal_loss() -> None:
    """The kHz stage's ``size_effect`` on the samples of a constant-acceleration rotation.

    For a rate linear in time the sample means are the mid-sample rates, so the
    rate change extrapolated from them is exact (``alpha h``) and ``d d^T / h``
    misses only
    ``alpha alpha^T h^3 / 12`` of the integral of ``w w^T``: the residual is
    ``h^3 / 12 (alpha (alpha . r_j) - |alpha|^2 r_j)_j`` (1e-9 m/s), held to
    1e-15 m/s (the rounding of rate differences of rates near 1 rad/s).
    """
    n = 300
    edges, _, w0, alpha = _constant_acceleration(n)
    w_mid = w0 + alpha * (edges[:-1] + 0.5 * H)[:, None]
    d = w_mid * H
    previous = ((w0 - 0.5 * alpha * H) * H, np.zeros(3))  # the sample before t = 0
    before = (w0 - 1.5 * alpha * H) * H  # and the one before that

    def force(t: np.ndarray) -> np.ndarray:
        return _lever_arm_force(w0 + alpha * t[:, None], np.tile(alpha, (t.size, 1)))

    exact = _quadrature(edges, force)
    got = size_effect(d, H, R, previous, before)
    loss = np.array(
        [H**3 / 12 * (alpha[j] * (alpha @ R[j]) - (alpha @ alpha) * R[j, j]) for j in range(3)]
    )
    np.testing.assert_allclose(exact - got, np.tile(loss, (n, 1)), rtol=0, atol=1e-15)
    assert np.abs(loss).max() < 1e-6 * np.abs(exact).max()


@pytest.fixture(scope="module")
def shaker_x(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The first 180 s of ``shaker-sine-dwell`` (rest, the x dwells) at 1 kHz, seed 2."""
    scn, text = sc.load("shaker-sine-dwell", {"imu.rate_hz": 1000.0})
    out = tmp_path_factory.mktemp("shaker") / "shaker-x.h5"
    sm.run(sm.prepare(scn, text, duration=180.0), out)
    return out


def _estimate(data: Path, out: Path, capsys: pytest.CaptureFixture[str], *sets: str) -> dict:
    argv = ["estimate", str(data), "-o", str(out), "--json", "--no-progress"]
    for s in sets:
        argv += ["--set", s]
    assert main(argv) == 0
    result: dict = json.loads(capsys.readouterr().out)
    return result


@pytest.mark.slow
def test_filter_estimates_k2_on_the_x_dwells_and_without_it_beta_is_biased(
    shaker_x: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Default states (the grade's ``K2`` on) against the same without the ``K2`` block.

    The 3 g dwells along x rectify ``K2_x <f_x^2>`` = 4.5 g^2 ``K2_x``, about
    80 micro-g for this seed's draw. With the states, ``K2_x`` ends within 3 sigma
    of the truth with a sigma under a tenth of its 20 micro-g/g^2 prior, and
    every estimated parameter within 3 sigma. Without them that bias is
    unmodelled and ``beta_xy`` ends more than 3 sigma off (5.8 sigma in the run
    this test was written with).
    """
    spec = ImuErrorSpec.navigation()
    with_k2 = _estimate(shaker_x, tmp_path / "a.h5", capsys)
    k2 = with_k2["parameters"]["accel_g2_sensitivity_x"]
    assert abs(k2["value"] - k2["true"]) < 3 * k2["sigma"]
    prior = spec.accel.g2_sensitivity_sigma * units.G0**2 / units.MICRO_G
    assert k2["sigma"] < 0.1 * prior
    m = with_k2["metrics"]
    assert m["parameter_errors_within_3_sigma"] == m["parameters"]
    blocks = [
        "beta",
        "gyro_bias_gm",
        "accel_bias_gm",
        "gyro_scale_factor",
        "gyro_misalignment",
        "accel_scale_factor",
        "accel_misalignment",
    ]
    without = _estimate(shaker_x, tmp_path / "b.h5", capsys, f"filter.states={json.dumps(blocks)}")
    beta = without["parameters"]["beta_xy"]
    assert abs(beta["value"] - beta["true"]) > 3 * beta["sigma"]
