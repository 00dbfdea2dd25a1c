r"""Coarse alignment: static levelling and gyrocompassing, GNSS velocity and track, errors.

The IMU data are built by hand from exact increments: a body at rest on the
rotating Earth turns at the constant ``w_ib_b = C_bn w_ie_n`` and feels the
constant ``f_b = -C_bn g_n``, so over a sample of length ``h``
``dtheta = C_bn w_ie_n h`` and ``dv = -C_bn g_n h`` exactly. On top come
navigation-grade errors (bias, ARW 0.002 deg/sqrt(hr), VRW 10 micro-g/sqrt(Hz))
and strong zero-mean vibration at 53.7, 121.3 and 287.9 Hz, which fit no whole
number of periods into the windows: three tones per axis of 4 m/s^2 (4.9 m/s^2
rms per axis) and a rocking of 1e-3 rad/s per tone about one fixed body axis,
integrated over every sample (exactly for the angles; see :class:`StaticRun`
for the specific force). In the flat-frame runs, the linear tones are exact
integrals and there is no rocking.

Expected static errors (first order, n frame; Titterton & Weston 2nd ed.
sec. 10.3): with the accelerometer and gyro errors ``b_a``, ``b_g`` resolved
in the n frame, ``C_nb b``, levelling makes the measured specific force
vertical, ``b_a,h - g (psi x e_D)_h = 0``, so

    psi_N = -b_a,E / g,   psi_E = b_a,N / g;

gyrocompassing makes the measured rate's east component vanish,
``b_g,E + psi_D Omega cos L + psi_N Omega sin L = 0``, so

    psi_D = -b_g,E / (Omega cos L) - psi_N tan L,

where ``psi`` is the rotation vector of ``C_est C_true^T``. For the white
noise, the effective ``b`` is the least-squares slope of its running sum over
the window. At 37.46 deg and 60 s: 30 micro-g gives 6 arcsec of tilt;
0.005 deg/hr gives 0.024 deg of heading; ARW 0.002 deg/sqrt(hr) gives a heading
noise of ``sqrt(6/5) ARW / sqrt(T) / (Omega cos L)`` = 0.08 deg.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from flexobs.datasets.data import GnssStream, ImuChunk, SensorModel
from flexobs.errors import DataError
from flexobs.estimators.alignment import (
    InitialState,
    coarse_alignment,
    gyrocompass,
    level,
)
from flexobs.models import earth as em
from flexobs.models import units
from flexobs.models.earth import FlatEarth, Wgs84
from flexobs.models.rotations import dcm_to_rotvec, euler_to_dcm, quat_to_dcm, rotvec_to_dcm
from flexobs.models.sensors import AccelSpec, GyroSpec

RATE = 2000.0
H = 1.0 / RATE
LAT, LON, ALT = 37.4602 * units.DEG, 126.4407 * units.DEG, 7.0
TONES_HZ = np.array([53.7, 121.3, 287.9])
ARW = 0.002 * units.DEG_PER_SQRT_HR
VRW = 10.0 * units.MICRO_G_PER_SQRT_HZ
NAV_MODEL = SensorModel(
    "navigation",
    GyroSpec(bias_sigma=0.005 * units.DEG_PER_HR, arw=ARW),
    AccelSpec(bias_sigma=30.0 * units.MICRO_G, vrw=VRW),
)


def _tones(t_end: np.ndarray, amplitude: np.ndarray, phase: np.ndarray) -> np.ndarray:
    """Exact integrals over ``(t - H, t]`` of ``sum_j A_j sin(2 pi f_j t + phase_j)``.

    ``amplitude`` and ``phase`` have shape (tones, axes); returns (n, axes).
    """
    w = 2.0 * np.pi * TONES_HZ[:, None]
    a = np.cos(w[None] * (t_end[:, None, None] - H) + phase[None])
    b = np.cos(w[None] * t_end[:, None, None] + phase[None])
    out: np.ndarray = ((amplitude / w)[None] * (a - b)).sum(axis=1)
    return out


def _rocking_angle(t: np.ndarray, amplitude: float, phase: np.ndarray) -> np.ndarray:
    """Zero-mean rocking angle whose rate is ``sum_j amplitude sin(2 pi f_j t + phase_j)``."""
    w = 2.0 * np.pi * TONES_HZ
    out: np.ndarray = (-amplitude / w * np.cos(w * t[..., None] + phase)).sum(axis=-1)
    return out


class StaticRun:
    """A hand-built static IMU at (LAT, LON, ALT): data, truth and the errors put in.

    The block rocks about the body axis ``u`` by the zero-mean angle ``theta(t)``
    (rate 1e-3 rad/s per tone) and vibrates linearly at the same frequencies, as
    on isolators: ``C_nb(t) = C_nm exp(theta(t) [u x])``, where ``m`` is the mean,
    Earth-fixed body frame in which the linear vibration ``a_m(t)`` (4 m/s^2 per
    tone and axis) is defined. So the specific force in body axes is
    ``exp(-theta [u x]) (-C_mn g_n + a_m)``, integrated over each sample with
    four-point Gauss-Legendre quadrature (error below 1e-6 of the vibration, zero
    mean). Its body-axis mean carries the rectified ``-mean(theta u x a_m)``
    (about 1e-5 m/s^2, 0.2 arcsec of tilt), which the alignment must not take for
    gravity. The gyros get the rocking rate exactly and the Earth rate in the mean
    axes (the rocking's 3e-6 rad turns it by 2e-10 rad/s, zero mean).
    """

    def __init__(
        self,
        rng: np.random.Generator,
        euler_deg: tuple[float, float, float],
        duration: float,
        *,
        gyro_bias: np.ndarray,
        accel_bias: np.ndarray,
        arw: float = ARW,
        vrw: float = VRW,
        vibration: bool = True,
    ) -> None:
        roll, pitch, yaw = np.radians(euler_deg)
        # truth from scipy: intrinsic z-y-x (yaw, pitch, roll) is C_nb
        self.C_nb = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
        n = round(duration * RATE)
        self.t = H * np.arange(1, n + 1)
        w_ie_b = self.C_nb.T @ em.earth_rate_n(LAT)
        self.g = float(em.normal_gravity(LAT, ALT))
        f_m = self.C_nb.T @ np.array([0.0, 0.0, -self.g])
        self.gyro_error = gyro_bias * H + arw * math.sqrt(H) * rng.standard_normal((n, 3))
        self.accel_error = accel_bias * H + vrw * math.sqrt(H) * rng.standard_normal((n, 3))
        self.axis = np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81])
        self.rock_phase = rng.uniform(0, 2 * np.pi, 3)
        self.rock = 1e-3 if vibration else 0.0
        amp = 4.0 if vibration else 0.0
        lin_phase = rng.uniform(0, 2 * np.pi, (3, 3))
        x, wq = np.polynomial.legendre.leggauss(4)
        tq = self.t[:, None] - 0.5 * H * (1.0 - x)  # (n, 4) nodes in (t - H, t]
        wt = 2.0 * np.pi * TONES_HZ
        a_m = amp * np.sin(wt[:, None] * tq[..., None, None] + lin_phase).sum(axis=-2)
        theta = _rocking_angle(tq, self.rock, self.rock_phase)[..., None]
        v = f_m + a_m
        uxv = np.cross(self.axis, v)
        f_b = v - np.sin(theta) * uxv + (1.0 - np.cos(theta)) * np.cross(self.axis, uxv)
        dv = 0.5 * H * np.einsum("q,nqa->na", wq, f_b) + self.accel_error
        angle = _rocking_angle(np.concatenate([[0.0], self.t]), self.rock, self.rock_phase)
        dtheta = w_ie_b * H + np.diff(angle)[:, None] * self.axis + self.gyro_error
        self.imu = ImuChunk(*(np.asarray(x, dtype=np.float64) for x in (self.t, dtheta, dv)))

    def truth_C_nb(self, t: float) -> np.ndarray:
        """Attitude at ``t``: the mean attitude turned by the rocking angle at ``t``."""
        angle = _rocking_angle(np.array([t]), self.rock, self.rock_phase)[0]
        out: np.ndarray = self.C_nb @ rotvec_to_dcm(angle * self.axis)
        return out

    def gnss(self, t_end: float, rng: np.random.Generator) -> GnssStream:
        """1 Hz fixes of an antenna 1 m ahead of and 0.5 m above the IMU, at rest."""
        t = np.arange(1.0, t_end + 0.5)
        lever = np.array([1.0, 0.0, -0.5])
        p = em.Wgs84().displace(np.array([LAT, LON, ALT]), self.C_nb @ lever)
        sp = np.array([1.5, 1.5, 3.0])
        pos = em.Wgs84().displace(np.tile(p, (t.size, 1)), rng.standard_normal((t.size, 3)) * sp)
        sv = np.array([0.05, 0.05, 0.1])
        vel = rng.standard_normal((t.size, 3)) * sv
        return GnssStream(
            t, pos, np.tile(sp, (t.size, 1)), vel, np.tile(sv, (t.size, 1)), lever_arm_b=lever
        )

    def effective_bias(self, n: int, per: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Least-squares slopes of the running sums of the errors over samples ``:n``."""
        t = np.concatenate([[0.0], self.t[:n]])[::per]
        out = []
        for err in (self.gyro_error, self.accel_error):
            s = np.concatenate([np.zeros((1, 3)), np.cumsum(err[:n], axis=0)])[::per]
            out.append(np.polyfit(t, s, 1)[0])
        return out[0], out[1]

    def expected_error(self, b_g: np.ndarray, b_a: np.ndarray) -> np.ndarray:
        """First-order attitude error (module docstring) of body-axis errors ``b_g``, ``b_a``."""
        bg_n, ba_n = self.C_nb @ b_g, self.C_nb @ b_a
        e_n = -ba_n[1] / self.g
        e_e = ba_n[0] / self.g
        e_d = -bg_n[1] / (em.OMEGA_IE * math.cos(LAT)) - e_n * math.tan(LAT)
        return np.array([e_n, e_e, e_d])


def _attitude_error(a: InitialState, C_true: np.ndarray) -> np.ndarray:
    """Rotation vector of ``C_est C_true^T`` (n frame), rad."""
    out: np.ndarray = dcm_to_rotvec(quat_to_dcm(a.q_nb) @ C_true.T)
    return out


GYRO_BIAS = np.array([0.004, -0.006, 0.003]) * units.DEG_PER_HR
ACCEL_BIAS = np.array([30.0, -40.0, 25.0]) * units.MICRO_G


# --- pieces ----------------------------------------------------------------------------------


def test_level_and_gyrocompass_invert_the_static_measurements() -> None:
    rng = np.random.default_rng(1)
    w_ie_n = em.earth_rate_n(LAT)
    g_n = em.gravity_n(LAT, ALT)
    for _ in range(20):
        roll, pitch = rng.uniform(-1.2, 1.2, 2)
        yaw = rng.uniform(-np.pi, np.pi)
        C = euler_to_dcm(roll, pitch, yaw)
        assert np.allclose(C, Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix())
        r, p = level(-C.T @ g_n)
        assert r == pytest.approx(roll, abs=1e-12) and p == pytest.approx(pitch, abs=1e-12)
        assert gyrocompass(C.T @ w_ie_n, r, p, w_ie_n) == pytest.approx(yaw, abs=1e-10)


# --- static ----------------------------------------------------------------------------------


@pytest.mark.parametrize("euler_deg", [(1.5, -2.0, 330.0), (-12.0, 6.0, 95.0)])
def test_static_matches_the_closed_form_under_vibration(
    euler_deg: tuple[float, float, float],
) -> None:
    """Bias and vibration, no noise: the error is the first-order closed form.

    The slope fits keep the 4.9 m/s^2 rms vibration (whose velocity at the window
    ends would put tens of micro-g into ``sum dv / T``) and the rocking out. Agreement
    to 0.05 arcsec (tilt) and 0.1 % + 0.05 arcsec (heading); the 3 arcsec rocking is
    the attitude at the end of the window, not its mean.
    """
    rng = np.random.default_rng(11)
    run = StaticRun(
        rng, euler_deg, 61.0, gyro_bias=GYRO_BIAS, accel_bias=ACCEL_BIAS, arw=0.0, vrw=0.0
    )
    a = coarse_alignment(run.imu, None, "wgs84", Wgs84(), NAV_MODEL, position=[LAT, LON, ALT])
    assert a.method == "static" and a.index == 120000 and a.t == pytest.approx(60.0)
    assert a.description == (
        "coarse alignment: static 60.0 s from t=0.0: levelling and gyrocompassing"
    )
    err = _attitude_error(a, run.truth_C_nb(a.t))
    expected = run.expected_error(GYRO_BIAS, ACCEL_BIAS)
    arcsec = units.ARCSEC
    assert np.abs(err[:2] - expected[:2]).max() < 0.05 * arcsec
    assert abs(err[2] - expected[2]) < 1e-3 * abs(expected[2]) + 0.05 * arcsec
    assert np.all(np.abs(err) < 3.0 * a.attitude_sigma)
    # the rocking at the end of the window is larger than the agreement: it is corrected
    rock = dcm_to_rotvec(run.truth_C_nb(a.t) @ run.C_nb.T)
    assert np.abs(rock).max() > 0.15 * arcsec
    assert np.array_equal(a.v_n, np.zeros(3))


@pytest.mark.parametrize("seed", [2, 3, 4])
def test_static_navigation_grade_errors_and_sigmas(seed: int) -> None:
    """Bias, ARW, VRW and vibration: the errors are the closed form of the effective errors,
    and within 3 stated sigmas.

    The effective error of each sensor is its bias plus the slope of its noise's running
    sum over the window; in addition, the gyro random walk's departure ``r_end`` from its
    fitted line at the end of the window passes for rocking and turns the attitude by
    ``C_nb r_end`` (1-sigma ``sqrt(2 T / 15) ARW`` = 0.34 arcsec per axis). Agreement
    to 0.3 arcsec (tilt), 0.5 % + 1 arcsec (heading). Measured (seeds 2, 3, 4):
    tilt 10 arcsec (stated sigma 12 arcsec), heading 0.05-0.12 deg (stated 0.17-0.22 deg).
    """
    rng = np.random.default_rng(seed)
    run = StaticRun(rng, (1.5, -2.0, 330.0), 60.0, gyro_bias=GYRO_BIAS, accel_bias=ACCEL_BIAS)
    gnss = run.gnss(60.0, rng)
    a = coarse_alignment(run.imu, gnss, "wgs84", Wgs84(), NAV_MODEL)
    assert a.method == "static" and a.index == len(run.imu)
    err = _attitude_error(a, run.truth_C_nb(a.t))
    # on the alignment's own 10-ms grid (the fits are the same on the 0.5-ms one to 1 %)
    per = 20
    b_g, b_a = run.effective_bias(len(run.imu), per)
    t = np.concatenate([[0.0], run.t])[::per]
    walk = np.concatenate([np.zeros((1, 3)), np.cumsum(run.gyro_error, axis=0)])[::per]
    slope, intercept = np.polyfit(t, walk, 1)
    r_end = walk[-1] - (slope * t[-1] + intercept)
    expected = run.expected_error(b_g, b_a) + run.C_nb @ r_end
    arcsec = units.ARCSEC
    assert np.abs(err[:2] - expected[:2]).max() < 0.3 * arcsec
    assert abs(err[2] - expected[2]) < 5e-3 * abs(expected[2]) + 1.0 * arcsec
    assert np.all(np.abs(err) < 3.0 * a.attitude_sigma)
    assert np.abs(err[:2]).max() < 30.0 * arcsec and abs(err[2]) < 0.3 * units.DEG
    # the sigmas are the model's (2 x RSS of bias and noise), not the floors
    assert 8.0 * arcsec < a.attitude_sigma[0] < 20.0 * arcsec
    assert 0.1 * units.DEG < a.attitude_sigma[2] < 0.3 * units.DEG
    # position: the fix at t = 60 s moved back along the lever arm
    r_n = em.ned_from_lla(a.position[0], a.position[1], a.position[2], (LAT, LON, ALT))
    assert np.all(np.abs(r_n) < 3.0 * a.position_sigma)
    assert np.allclose(a.position_sigma, [1.5, 1.5, 3.0], rtol=1e-3)


def test_static_sigma_follows_noisier_data_than_the_model_says() -> None:
    """ARW ten times the model's: the empirical spread of the sub-window slopes raises the
    heading sigma (to cover the error), where the model alone would state 0.18 deg."""
    rng = np.random.default_rng(5)
    run = StaticRun(
        rng, (0.5, 0.5, 200.0), 60.0, gyro_bias=GYRO_BIAS, accel_bias=ACCEL_BIAS, arw=10 * ARW
    )
    a = coarse_alignment(run.imu, None, "wgs84", Wgs84(), NAV_MODEL, position=[LAT, LON, ALT])
    err = _attitude_error(a, run.truth_C_nb(a.t))
    assert a.attitude_sigma[2] > 0.8 * units.DEG
    assert np.all(np.abs(err) < 3.0 * a.attitude_sigma)


def test_static_with_gyros_too_poor_to_gyrocompass() -> None:
    """A consumer-grade gyro model (10 deg/hr): the static heading sigma is
    10 deg/hr / (Omega cos L) = 48 deg, twice that stated. A GNSS that never moves
    cannot do better, so the static solution stands, with its honest sigma."""
    rng = np.random.default_rng(14)
    run = StaticRun(rng, (0.0, 1.0, 45.0), 60.0, gyro_bias=GYRO_BIAS, accel_bias=ACCEL_BIAS)
    poor = dataclasses.replace(
        NAV_MODEL, gyro=dataclasses.replace(NAV_MODEL.gyro, bias_sigma=10.0 * units.DEG_PER_HR)
    )
    a = coarse_alignment(run.imu, run.gnss(60.0, rng), "wgs84", Wgs84(), poor)
    assert a.method == "static"
    assert a.attitude_sigma[2] > 45.0 * units.DEG


# --- moving, flat frame ----------------------------------------------------------------------


def _moving_flat(
    rng: np.random.Generator,
    euler_deg: tuple[float, float, float],
    *,
    rest_s: float,
    accel: float,
    speed0: float,
    duration: float,
    velocity: bool,
    position_sigma: float = 1.5,
) -> tuple[ImuChunk, GnssStream, np.ndarray, FlatEarth]:
    """Straight motion along the yaw of a body with constant attitude in a flat frame.

    At rest until ``rest_s``, then speed ``speed0 + accel (t - rest_s)``; 1 Hz GNSS.
    """
    earth = FlatEarth()
    roll, pitch, yaw = np.radians(euler_deg)
    C_nb = euler_to_dcm(roll, pitch, yaw)
    u_n = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    n = round(duration * RATE)
    t = H * np.arange(1, n + 1)
    g_n = earth.gravity_n(0.0, 0.0)
    # mean acceleration over each sample (it jumps at rest_s: exact per-sample integral)
    moving = np.clip((t - rest_s) / H, 0.0, 1.0)
    f_n = accel * moving[:, None] * u_n - g_n
    dv = f_n @ C_nb * H  # rows of C_bn f_n
    dv += _tones(t, np.full((3, 3), 4.0), rng.uniform(0, 2 * np.pi, (3, 3)))
    dv += NAV_MODEL.accel.bias_sigma * H + VRW * math.sqrt(H) * rng.standard_normal((n, 3))
    dtheta = ARW * math.sqrt(H) * rng.standard_normal((n, 3))
    imu = ImuChunk(*(np.asarray(x, dtype=np.float64) for x in (t, dtheta, dv)))

    tg = np.arange(1.0, duration + 0.5)
    tau = np.maximum(tg - rest_s, 0.0)
    moved = (tg > rest_s) * (speed0 * tau + 0.5 * accel * tau**2)
    speed = (tg > rest_s) * (speed0 + accel * tau)
    sp = np.full((tg.size, 3), position_sigma)
    sv = np.tile([0.05, 0.05, 0.1], (tg.size, 1))
    pos = moved[:, None] * u_n + rng.standard_normal((tg.size, 3)) * sp
    vel = speed[:, None] * u_n + rng.standard_normal((tg.size, 3)) * sv
    gnss = GnssStream(tg, pos, sp, vel if velocity else None, sv if velocity else None)
    return imu, gnss, C_nb, earth


def test_flat_accelerating_gnss_velocity() -> None:
    """10 s at rest (flat frame: no heading from the gyros), then 1 m/s^2 straight.

    The first fix faster than 3 m/s is at t = 14 s. Levelling against f alone would
    tilt by atan(1 / g) = 5.8 deg; against f - a it is left with the GNSS acceleration
    noise, 0.05 m/s / sqrt(10 s^2) = 0.016 m/s^2, 1.6 mrad. Measured: heading 0.02 deg
    (stated 3.1 deg, mostly the allowance for crab), tilt 0.05 and 0.1 deg (stated 0.4
    and 0.56 deg).
    """
    rng = np.random.default_rng(7)
    imu, gnss, C_nb, earth = _moving_flat(
        rng, (-2.0, 3.0, 57.0), rest_s=10.0, accel=1.0, speed0=0.0, duration=30.0, velocity=True
    )
    a = coarse_alignment(imu, gnss, "flat", earth, NAV_MODEL)
    assert a.method == "gnss-velocity"
    assert a.t == pytest.approx(14.0) and imu.t[a.index - 1] == a.t
    assert "body x axis assumed along the horizontal velocity" in a.description
    assert "static window" in a.description
    err = _attitude_error(a, C_nb)
    assert abs(err[2]) < 1.0 * units.DEG
    assert np.abs(err[:2]).max() < 0.3 * units.DEG
    assert np.all(np.abs(err) < 3.0 * a.attitude_sigma)
    assert a.attitude_sigma[2] == pytest.approx(3.0 * units.DEG, rel=0.05)
    v_true = 4.0 * np.array([math.cos(math.radians(57.0)), math.sin(math.radians(57.0)), 0.0])
    assert np.all(np.abs(a.v_n - v_true) < 3.0 * a.velocity_sigma)
    assert np.all(np.abs(a.position - v_true * 2.0) < 3.0 * a.position_sigma)


def test_flat_static_start_takes_the_heading_from_gnss() -> None:
    """At rest for the whole 60-s window, then moving: the flat frame cannot gyrocompass."""
    rng = np.random.default_rng(8)
    imu, gnss, C_nb, earth = _moving_flat(
        rng, (1.0, -1.0, -120.0), rest_s=61.0, accel=2.0, speed0=0.0, duration=70.0, velocity=True
    )
    a = coarse_alignment(imu, gnss, "flat", earth, NAV_MODEL)
    assert a.method == "gnss-velocity" and a.t == pytest.approx(63.0)
    assert "gyrocompass" in a.description
    err = _attitude_error(a, C_nb)
    assert abs(err[2]) < 1.0 * units.DEG and np.all(np.abs(err) < 3.0 * a.attitude_sigma)


def test_flat_track_only() -> None:
    """Positions only (1 m, 1 Hz), 15 m/s from the start: a parabola over +-5 s gives the
    velocity to 1 m / sqrt(110 s^2) = 0.095 m/s, heading 0.36 deg, and the acceleration
    to 0.068 m/s^2, tilt 0.4 deg. Measured: heading 0.37 deg, tilt 0.1 and 0.42 deg
    (stated 3.1 and 1.0 deg)."""
    rng = np.random.default_rng(9)
    imu, gnss, C_nb, earth = _moving_flat(
        rng,
        (0.5, 2.0, 200.0),
        rest_s=0.0,
        accel=0.0,
        speed0=15.0,
        duration=20.0,
        velocity=False,
        position_sigma=1.0,
    )
    a = coarse_alignment(imu, gnss, "flat", earth, NAV_MODEL)
    assert a.method == "gnss-track" and a.t == pytest.approx(0.0) and a.index == 0
    err = _attitude_error(a, C_nb)
    assert abs(err[2]) < 1.0 * units.DEG
    assert np.all(np.abs(err) < 3.0 * a.attitude_sigma)
    v_true = 15.0 * np.array([math.cos(math.radians(200.0)), math.sin(math.radians(200.0)), 0])
    assert np.all(np.abs(a.v_n - v_true) < 3.0 * a.velocity_sigma)


def test_flat_track_after_a_rest() -> None:
    """At rest for 45 s (flat frame: no heading from the gyros), then 1 m/s^2 straight,
    positions only (1.5 m, 1 Hz): the track window moves to the first fix from which
    the 30 s of fixes average more than 3 m/s along 10-s chords (t = 29 s: 98 m in 30 s),
    and the state is found there, at rest still: the heading comes from the acceleration
    along the body x axis. Measured: heading 1.4 deg (stated 2.7 deg), tilt 0.05 deg."""
    rng = np.random.default_rng(14)
    imu, gnss, C_nb, earth = _moving_flat(
        rng, (1.0, -2.0, 123.0), rest_s=45.0, accel=1.0, speed0=0.0, duration=90.0, velocity=False
    )
    a = coarse_alignment(imu, gnss, "flat", earth, NAV_MODEL)
    assert a.method == "gnss-track" and 20.0 <= a.t <= 45.0
    assert imu.t[a.index - 1] == pytest.approx(a.t)
    err = _attitude_error(a, C_nb)
    assert np.all(np.abs(err) < 3.0 * a.attitude_sigma)
    assert a.attitude_sigma[2] < 3.5 * units.DEG
    assert np.all(np.abs(a.v_n) < 3.0 * a.velocity_sigma)  # still at rest there


def test_track_misfit_widens_the_sigma() -> None:
    """Fixes ten times noisier than their stated sigma: the fit's chi-square (about 100
    times its degrees of freedom) scales the GNSS sigmas back, and the attitude sigmas come
    out within a factor of two of those honest sigmas give, instead of ten times too
    small (the crab allowance, a prior, is not scaled)."""
    rng = np.random.default_rng(15)
    imu, gnss, C_nb, earth = _moving_flat(
        rng,
        (0.0, 1.0, 70.0),
        rest_s=0.0,
        accel=0.2,
        speed0=8.0,
        duration=40.0,
        velocity=False,
        position_sigma=3.0,
    )
    honest = coarse_alignment(imu, gnss, "flat", earth, NAV_MODEL)
    claimed = dataclasses.replace(gnss, position_sigma=gnss.position_sigma / 10.0)
    widened = coarse_alignment(imu, claimed, "flat", earth, NAV_MODEL)
    ratio = widened.attitude_sigma / honest.attitude_sigma
    assert np.all((ratio > 0.5) & (ratio < 2.0)), ratio
    assert np.all(np.abs(_attitude_error(widened, C_nb)) < 3.0 * widened.attitude_sigma)


# --- errors ----------------------------------------------------------------------------------


def test_no_gnss_and_not_static_is_a_data_error() -> None:
    rng = np.random.default_rng(10)
    imu, _, _, earth = _moving_flat(
        rng, (0.0, 0.0, 10.0), rest_s=5.0, accel=1.0, speed0=0.0, duration=70.0, velocity=True
    )
    with pytest.raises(
        DataError,
        match=r"static start, GNSS or a stated attitude.*specific force.*--initial-attitude-deg",
    ):
        coarse_alignment(imu, None, "flat", earth, NAV_MODEL)
    short = ImuChunk(imu.t[:20000], imu.dtheta[:20000], imu.dv[:20000])
    with pytest.raises(DataError, match=r"holds 10\.0 s, less than the 60\.0 s static window"):
        coarse_alignment(short, None, "flat", earth, NAV_MODEL)
    with pytest.raises(DataError, match="1 IMU samples"):
        coarse_alignment(
            ImuChunk(imu.t[:1], imu.dtheta[:1], imu.dv[:1]), None, "flat", earth, NAV_MODEL
        )


def test_static_without_the_means_to_finish_is_a_data_error() -> None:
    rng = np.random.default_rng(12)
    run = StaticRun(rng, (0.0, 0.0, 0.0), 60.0, gyro_bias=GYRO_BIAS, accel_bias=ACCEL_BIAS)
    with pytest.raises(DataError, match="needs the start position"):
        coarse_alignment(run.imu, None, "wgs84", Wgs84(), NAV_MODEL)
    # flat frame at rest throughout: no Earth rate for the heading, and a GNSS (if any)
    # that never moves
    imu, gnss, _, earth = _moving_flat(
        rng, (0.0, 0.0, 0.0), rest_s=100.0, accel=0.0, speed0=0.0, duration=60.0, velocity=True
    )
    with pytest.raises(DataError, match=r"needs GNSS or a stated attitude.*Earth rate"):
        coarse_alignment(imu, None, "flat", earth, NAV_MODEL)
    with pytest.raises(DataError, match=r"speed never exceeds 3\.0 m/s"):
        coarse_alignment(imu, gnss, "flat", earth, NAV_MODEL)


def test_bad_arguments() -> None:
    rng = np.random.default_rng(13)
    run = StaticRun(rng, (0.0, 0.0, 0.0), 5.0, gyro_bias=GYRO_BIAS, accel_bias=ACCEL_BIAS)
    with pytest.raises(ValueError, match="frame"):
        coarse_alignment(run.imu, None, "ecef", Wgs84(), NAV_MODEL)
    with pytest.raises(ValueError, match="static_s"):
        coarse_alignment(run.imu, None, "wgs84", Wgs84(), NAV_MODEL, static_s=1.0)


# --- the simulator ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The first 137 s of flight-vibration: 120 s ground idle, then taxi (4 s to make)."""
    from flexobs.datasets import scenario as sc
    from flexobs.datasets import simulate as sm

    scn, text = sc.load("flight-vibration")
    out = tmp_path_factory.mktemp("alignment") / "flight.h5"
    sm.run(sm.prepare(scn, text, duration=137.0), out)
    return out


def _truth_attitude(path: Path, t: float) -> np.ndarray:
    from flexobs.datasets.h5io import open_dataset

    with open_dataset(path) as r:
        truth = r.truth
    assert truth is not None
    k = int(np.argmin(np.abs(truth.t - t)))
    assert abs(truth.t[k] - t) < 1e-9
    out: np.ndarray = quat_to_dcm(truth.q_nb[k])
    return out


def test_flight_vibration_ground_idle_static(flight: Path) -> None:
    """Navigation grade, random vibration through the isolators, GNSS: static.

    Measured: tilt 2.6 arcsec, heading 0.05 deg (stated 15 arcsec, 0.2 deg).
    """
    from flexobs.datasets.h5io import open_dataset

    with open_dataset(flight) as r:
        imu, gnss, info = r.read_imu(0, 130000), r.gnss, r.info
    a = coarse_alignment(imu, gnss, "wgs84", Wgs84(), info.sensor_model)
    assert a.method == "static" and a.t == pytest.approx(60.0)
    err = _attitude_error(a, _truth_attitude(flight, a.t))
    assert np.all(np.abs(err) < 3.0 * a.attitude_sigma)
    assert abs(err[2]) < 0.3 * units.DEG and np.abs(err[:2]).max() < 30.0 * units.ARCSEC


def test_flight_vibration_taxi_gnss_velocity(flight: Path) -> None:
    """From t = 100 s the 60-s window does not fit in the log: the taxi start gives the
    heading at 134 s, 3.5 m/s. The antenna is 2 m ahead: the rocking, 0.1 rad/s rms at
    the sample level in taxi, moves it by up to 0.2 m/s, which the alignment counts as
    velocity noise. Measured: heading 1.4 deg (stated 4.1 deg), tilt 0.11 deg (stated
    0.8 deg)."""
    from flexobs.datasets.h5io import open_dataset

    with open_dataset(flight) as r:
        imu, gnss, info = r.read_imu(200000), r.gnss, r.info
    assert gnss is not None
    a = coarse_alignment(imu, gnss, "wgs84", Wgs84(), info.sensor_model)
    assert a.method == "gnss-velocity" and 120.0 < a.t < 135.0
    err = _attitude_error(a, _truth_attitude(flight, a.t))
    assert np.all(np.abs(err) < 3.0 * a.attitude_sigma)
    assert abs(err[2]) < 1.0 * units.DEG
