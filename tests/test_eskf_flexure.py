r"""The flexure-augmented filter against the plain 15-state filter, with and without flexure.

A static IMU on a shaker (attitude reference, surveyed position): three
x-axis dwells with the aiding on (the augmented filter learns ``beta_xy`` and
``beta_xz`` there), then a fourth dwell with every aiding stream withheld
(free inertial). In phase, the rectified product of the dwells is
``c = a w / 2`` (eq. 29-30, ``docs/physics.md``), so the flexed gyros drift by
``beta_xy c`` about body y and ``beta_xz c`` about body z. Over the
free-inertial dwell the plain filter's attitude error must grow at that
closed-form rate plus what its own bias error adds; the augmented filter's
error must stay inside its 3 sigma. On the same data without flexure the two
filters must agree. The IMU has the navigation grade's biases and noise and
none of the errors these filters do not model (misalignment, scale factor,
pulse quantization), so that what is compared is the flexure alone.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.datasets.h5io import open_dataset
from flexobs.estimators import evaluation as ev
from flexobs.estimators.config import load_config
from flexobs.estimators.eskf import EskfResult, run_eskf
from flexobs.models import units
from flexobs.models.rotations import quat_to_dcm

pytestmark = pytest.mark.slow  # the fixture simulates two shaker runs and filters each twice

ACCEL_G, ROT_ARCSEC, FREQ = 3.0, 120.0, 40.0
FREE = (250.0, 330.0)
DWELL = (260.0, 320.0)
BETA = {"beta_xy": 0.8, "beta_xz": -0.5}


def _scenario(flexure: dict[str, float]) -> str:
    sines = "".join(
        f"""
[[vibration.sine]]
frequency_hz = {FREQ}
accel_g = [{ACCEL_G}, 0.0, 0.0]
rotation_arcsec = [{ROT_ARCSEC}, 0.0, 0.0]
rotation_phase_deg = [-90.0, 0.0, 0.0]
window_s = [{a}, {b}]
"""
        for a, b in [(20.0, 60.0), (100.0, 140.0), (180.0, 220.0), DWELL]
    )
    beta = "".join(f"{k} = {v}\n" for k, v in flexure.items())
    return f"""
name = "lab-free-inertial-dwell"
description = "static IMU: x dwells with aiding, then one free inertial"
seed = 11

[earth]
model = "wgs84"
start_lat_deg = 37.45
start_lon_deg = 126.95
start_alt_m = 40.0

[mission]
initial_heading_deg = 30.0

[[mission.segment]]
phase = "rest"
duration_s = 340.0

[imu]
rate_hz = 1000.0
grade = "navigation"
gyro_bias_instability_deg_per_hr = 0.0
accel_bias_instability_micro_g = 0.0
gyro_scale_factor_ppm = 0.0
gyro_misalignment_arcsec = 0.0
accel_scale_factor_ppm = 0.0
accel_misalignment_arcsec = 0.0
accel_g2_sensitivity_micro_g_per_g2 = 0.0
accel_cross_coupling_micro_g_per_g2 = 0.0
quantization = false

[imu.flexure_arcsec_per_g]
{beta}
[attitude_reference]
rate_hz = 10.0
sigma_arcsec = [0.5, 0.5, 0.5]

[fixed_position]
rate_hz = 1.0
sigma_m = 0.001

[truth]
rate_hz = 100.0
{sines}"""


@dataclass(frozen=True)
class Run:
    """A filter run with its errors against truth and the data set's true parameters."""

    result: EskfResult
    errors: dict[str, np.ndarray]
    truth: dict[str, Any]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Run]]:
    folder = tmp_path_factory.mktemp("flexure")
    out: dict[str, dict[str, Run]] = {}
    for case, flexure in (("flexure", BETA), ("no-flexure", {})):
        text = _scenario(flexure)
        path = folder / f"{case}.h5"
        sm.run(sm.prepare(sc.parse(text, case), text), path)
        out[case] = {}
        for name, states in (("plain", []), ("augmented", ["beta"])):
            config = load_config(None, {"filter.states": states, "aiding.outages_s": [FREE]})
            with open_dataset(path) as src:
                r = run_eskf(src, config)
                truth, tp = src.truth, src.info.truth_parameters
            assert r.ok, r.reason
            assert truth is not None
            e = ev.errors(r.frame, truth, r.nav_t, r.nav_position, r.nav_v, r.nav_q)
            out[case][name] = Run(r, e, tp)
    return out


def _window(run: Run) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    e = run.errors
    sel = (e["t"] > DWELL[0] + 1.0) & (e["t"] < DWELL[1] - 1.0)
    return e["t"][sel], e["attitude"][sel], run.result.nav_sigma[e["index"][sel], 0:3]


def _slope(run: Run) -> np.ndarray:
    t, err, _ = _window(run)
    return np.polyfit(t, err, 1)[0]


def _bias_error(run: Run) -> np.ndarray:
    r = run.result
    k = np.searchsorted(r.epoch_t, DWELL[0])
    return np.asarray(run.truth["gyro_bias"]) - r.epoch_params[k, 0:3]


def _closed_form_rate() -> np.ndarray:
    """Body-axis rate errors of the flexed gyros over a dwell (eq. 29-30, in phase), rad/s."""
    c = 0.5 * ACCEL_G * units.G0 * ROT_ARCSEC * units.ARCSEC * 2 * np.pi * FREQ
    return c * units.ARCSEC_PER_G * np.array([0.0, BETA["beta_xy"], BETA["beta_xz"]])


def test_plain_filter_drifts_at_the_closed_form_rate(
    runs: dict[str, dict[str, Run]],
) -> None:
    """The drift the flexure adds to the plain filter: flexed data minus the same data unflexed.

    Both data sets share every random stream, so the difference of their free-inertial
    drifts is the flexure's, plus the difference of what each plain filter made of its
    bias (known here from the truth). With the angle random walk cancelled this way the
    closed form must hold to 2%.
    """
    flexed, plain = runs["flexure"]["plain"], runs["no-flexure"]["plain"]
    eps_b = _closed_form_rate()
    C_nb = quat_to_dcm(flexed.result.nav_q[flexed.errors["index"][0]])
    # truth minus estimate: the computed body turns by eps too much, dth_dot = -C eps
    predicted = -C_nb @ (eps_b + _bias_error(flexed) - _bias_error(plain))
    measured = _slope(flexed) - _slope(plain)
    assert np.linalg.norm(measured - predicted) < 0.02 * np.linalg.norm(eps_b)
    # and it is the flexure that drifts, not a bias the plain filter could have learned
    assert np.linalg.norm(_slope(flexed)) > 0.8 * np.linalg.norm(eps_b)


def test_augmented_filter_stays_inside_its_three_sigma(
    runs: dict[str, dict[str, Run]],
) -> None:
    r = runs["flexure"]["augmented"]
    _, err, sig = _window(r)
    assert np.all(np.abs(err) <= 3.0 * sig)
    assert np.linalg.norm(_slope(r)) < 0.2 * np.linalg.norm(_closed_form_rate())


def test_without_flexure_the_two_filters_agree(runs: dict[str, dict[str, Run]]) -> None:
    plain, aug = runs["no-flexure"]["plain"], runs["no-flexure"]["augmented"]
    _, e_plain, s_plain = _window(plain)
    _, e_aug, s_aug = _window(aug)
    assert np.all(np.abs(e_plain) <= 3.0 * s_plain)
    assert np.all(np.abs(e_aug) <= 3.0 * s_aug)
    # the extra states find nothing: the solutions differ by a small part of the sigma
    assert np.all(np.abs(e_plain - e_aug) < 0.5 * s_aug)
    r = aug.result
    k = r.layout.slice("beta")
    assert np.all(np.abs(r.epoch_params[-1, k.start - 9 : k.stop - 9]) < 3 * r.epoch_sigma[-1, k])
