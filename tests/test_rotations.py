"""Rotations: eq. (7)-(9) against scipy, round trips and finite differences."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from flexobs.models import rotations as rot

SCALES = (1e-12, 1e-6, 1e-3, 0.05, 0.0999999, 0.1000001, 0.5, 2.0, 3.0)


def _rotvecs(seed: int, n: int = 400) -> np.ndarray:
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return u * np.resize(SCALES, n)[:, None]


def test_dcm_and_quaternion_match_scipy() -> None:
    phi = _rotvecs(1)
    ref = Rotation.from_rotvec(phi)
    assert np.abs(rot.rotvec_to_dcm(phi) - ref.as_matrix()).max() < 2e-15
    assert np.abs(rot.rotvec_to_quat(phi) - ref.as_quat()).max() < 1e-15
    assert np.abs(rot.quat_to_dcm(ref.as_quat()) - ref.as_matrix()).max() < 2e-15


def test_round_trips() -> None:
    phi = _rotvecs(2)
    assert np.abs(rot.quat_to_rotvec(rot.rotvec_to_quat(phi)) - phi).max() < 1e-14
    assert np.abs(rot.dcm_to_rotvec(rot.rotvec_to_dcm(phi)) - phi).max() < 1e-13
    q = Rotation.random(500, random_state=3).as_quat()
    back = rot.dcm_to_quat(rot.quat_to_dcm(q))
    # q and -q are one rotation
    assert np.abs(np.abs(np.sum(back * q, axis=1)) - 1.0).max() < 1e-14


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
    st.floats(1e-9, np.pi - 1e-6),
)
def test_rotvec_dcm_round_trip_property(direction: list[float], angle: float) -> None:
    u = np.asarray(direction)
    if np.linalg.norm(u) < 1e-3:
        return
    phi = angle * u / np.linalg.norm(u)
    C = rot.rotvec_to_dcm(phi)
    assert np.abs(C @ C.T - np.eye(3)).max() < 1e-14
    assert np.linalg.det(C) == pytest.approx(1.0, abs=1e-14)
    assert np.abs(rot.dcm_to_rotvec(C) - phi).max() < 1e-12 / max(np.pi - angle, 1e-3)


def test_quaternion_product_composes_like_dcms() -> None:
    a = Rotation.random(300, random_state=4)
    b = Rotation.random(300, random_state=5)
    q = rot.quat_multiply(a.as_quat(), b.as_quat())
    assert np.abs(rot.quat_to_dcm(q) - a.as_matrix() @ b.as_matrix()).max() < 1e-14
    assert np.abs(rot.quat_multiply(q, rot.quat_conjugate(q)) - [0, 0, 0, 1]).max() < 1e-15


def test_series_and_exact_coefficients_meet_at_the_switch() -> None:
    below = rot.SERIES_ANGLE * (1 - 1e-12)
    above = rot.SERIES_ANGLE * (1 + 1e-12)
    for f in (
        rot.sin_over_angle,
        rot.one_minus_cos_over_angle2,
        rot.one_minus_sinc_over_angle2,
        rot.bortz_coefficient,
    ):
        lo, hi = f(np.array([below])), f(np.array([above]))
        assert hi[0] == pytest.approx(lo[0], rel=1e-12)


def test_coefficients_at_zero_are_their_limits() -> None:
    zero = np.zeros(1)
    assert rot.sin_over_angle(zero)[0] == 1.0
    assert rot.one_minus_cos_over_angle2(zero)[0] == 0.5
    assert rot.one_minus_sinc_over_angle2(zero)[0] == pytest.approx(1 / 6)
    assert rot.bortz_coefficient(zero)[0] == pytest.approx(1 / 12)


def test_eq8_and_eq9_are_inverse() -> None:
    phi = _rotvecs(6)
    w = np.random.default_rng(7).normal(size=phi.shape)
    phi_dot = rot.rotvec_rate(phi, w)
    assert np.abs(rot.body_rate(phi, phi_dot) - w).max() < 1e-13


def _phi_path(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A smooth rotation-vector path reaching 1.4 rad, with its derivative."""
    a = np.array([0.9, -0.7, 0.6])
    f = np.array([1.3, 2.1, 0.7])
    p = np.array([0.2, 1.0, -0.4])
    phi = a * np.sin(f * t[:, None] + p) + np.array([0.1, 0.0, -0.05]) * t[:, None]
    phi_dot = a * f * np.cos(f * t[:, None] + p) + np.array([0.1, 0.0, -0.05])
    return phi, phi_dot


def test_eq9_body_rate_satisfies_dcm_kinematics() -> None:
    """dC/dt = C [w x] with w from eq. (9), by a fourth-order central difference."""
    t = np.linspace(0.0, 5.0, 101)
    h = 1e-3
    C = {k: rot.rotvec_to_dcm(_phi_path(t + k * h)[0]) for k in (-2, -1, 1, 2)}
    C_dot = (C[-2] - 8 * C[-1] + 8 * C[1] - C[2]) / (12 * h)
    phi, phi_dot = _phi_path(t)
    w = rot.body_rate(phi, phi_dot)
    expected = rot.rotvec_to_dcm(phi) @ rot.skew(w)
    # difference error ~ h^4 |C^(5)| / 30, about 1e-12 here
    assert np.abs(C_dot - expected).max() < 1e-9


def test_eq8_rate_integrates_to_the_attitude() -> None:
    """Integrating eq. (8) with the body rate of a path reproduces its rotation vector."""
    from scipy.integrate import solve_ivp

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        phi, phi_dot = _phi_path(np.array([t]))
        w = rot.body_rate(phi, phi_dot)
        return rot.rotvec_rate(y[None, :], w)[0]

    sol = solve_ivp(rhs, (0.0, 3.0), _phi_path(np.zeros(1))[0][0], rtol=1e-12, atol=1e-13)
    assert np.abs(sol.y[:, -1] - _phi_path(np.array([3.0]))[0][0]).max() < 1e-9


def test_skew_is_the_cross_product() -> None:
    rng = np.random.default_rng(8)
    a, b = rng.normal(size=(2, 50, 3))
    assert np.abs(np.einsum("nij,nj->ni", rot.skew(a), b) - np.cross(a, b)).max() < 1e-15


@pytest.mark.parametrize("n", [1, 5, 64, 65, 1000, 4099])
def test_quat_cumprod_matches_sequential_product(n: int) -> None:
    inc = Rotation.from_rotvec(np.random.default_rng(n).normal(size=(n, 3)) * 0.05)
    q0 = Rotation.from_rotvec([0.3, -0.2, 0.1])
    got = rot.quat_cumprod(inc.as_quat(), q0.as_quat())
    acc = q0
    for k, r in enumerate(inc):
        acc = acc * r
        assert abs(abs(np.dot(acc.as_quat(), got[k])) - 1.0) < 1e-13
