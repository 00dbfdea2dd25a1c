r"""Observability of beta shows in the filter's numbers.

A static IMU on a shaker in a laboratory (attitude reference, zero velocity
and the surveyed position as aiding), linear and angular vibration along x
in phase, so the rectified product ``f_x w_x`` drives ``beta_xy`` and
``beta_xz`` (``docs/physics.md``). With the vibration on for the whole run,
``Phi_x`` grows at a constant rate and ``beta_xy`` only ever appears as
``b_y + beta_xy Phi_x / t``: the filter learns that sum, and the sigma of
``beta_xy`` stays near its prior. With the same vibration switched on and off
the drift changes with the excitation and ``beta_xy`` separates from the bias.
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
from flexobs.models import units

BASE = """
name = "lab-x-dwell"
description = "static IMU, x-axis sine dwell"
seed = 5

[earth]
model = "wgs84"
start_lat_deg = 37.45
start_lon_deg = 126.95
start_alt_m = 40.0

[mission]
initial_heading_deg = 30.0

[[mission.segment]]
phase = "rest"
duration_s = 240.0

[imu]
rate_hz = 1000.0
grade = "navigation"
gyro_bias_instability_deg_per_hr = 0.0
accel_bias_instability_micro_g = 0.0
gyro_scale_factor_ppm = 0.0
gyro_misalignment_arcsec = 0.0
accel_scale_factor_ppm = 0.0
accel_misalignment_arcsec = 0.0
quantization = false

[imu.flexure_arcsec_per_g]
beta_xy = 0.8
beta_xz = -0.5

[attitude_reference]
rate_hz = 10.0
sigma_arcsec = [0.5, 0.5, 0.5]

[fixed_position]
rate_hz = 1.0
sigma_m = 0.001

[truth]
rate_hz = 100.0
"""

SINE = """
[[vibration.sine]]
frequency_hz = 40.0
accel_g = [3.0, 0.0, 0.0]
rotation_arcsec = [120.0, 0.0, 0.0]
rotation_phase_deg = [-90.0, 0.0, 0.0]
window_s = [{a}, {b}]
"""


def _data(folder: Path, windows: list[tuple[float, float]]) -> Path:
    text = BASE + "".join(SINE.format(a=a, b=b) for a, b in windows)
    scn = sc.parse(text, "test")
    path = folder / "lab.h5"
    sm.run(sm.prepare(scn, text), path)
    return path


def _beta_xy_and_sum(path: Path) -> tuple[float, float, float]:
    """Posterior/prior sigma of beta_xy, and sigma of b_y + beta_xy * mean rate of Phi_x."""
    # a gyro-bias prior comparable with the flexure drift (2.15 (m/s^2) rad/s times
    # 1 arcsec/g = 0.22 deg/hr), so that neither alone explains the drift
    config = load_config(None, {"noise.gyro_bias_deg_per_hr": 0.2})
    with open_dataset(path) as src:
        r = run_eskf(src, config)
    assert r.ok, r.reason
    L = r.layout
    ib, ik = L.index("gyro_bias_y"), L.index("beta_xy")
    P = r.P_post[-1]
    prior = 1.0 * units.ARCSEC_PER_G
    # mean rectified product over the vibrating time: 0.5 a w (in phase)
    a = 3.0 * units.G0
    w = 120.0 * units.ARCSEC * 2 * np.pi * 40.0
    c = 0.5 * a * w
    var_sum = P[ib, ib] + 2 * c * P[ib, ik] + c * c * P[ik, ik]
    var_sum_prior = r.epoch_sigma[0, ib] ** 2 + (c * prior) ** 2
    return (
        float(np.sqrt(P[ik, ik]) / prior),
        float(np.sqrt(var_sum / var_sum_prior)),
        float(np.sqrt(P[ib, ib]) / r.epoch_sigma[0, ib]),
    )


@pytest.mark.parametrize("case", ["constant", "switched"])
def test_beta_separates_from_the_bias_only_when_the_excitation_changes(
    tmp_path: Path, case: str
) -> None:
    if case == "constant":
        windows = [(0.0, 240.0)]
    else:
        windows = [(20.0, 60.0), (100.0, 140.0), (180.0, 220.0)]
    ratio_beta, ratio_sum, ratio_bias = _beta_xy_and_sum(_data(tmp_path, windows))
    if case == "constant":
        # knowing the sum exactly leaves 1 / sqrt(1 + (0.22 / 0.2)^2) = 0.67 of the prior
        assert ratio_beta > 0.6  # beta alone: hardly learned
        assert ratio_sum < 0.1  # what is observable: the bias-plus-flexure sum
    else:
        # each 40-s window pins the drift to about ARW / sqrt(40 s) = 0.02 deg/hr
        assert ratio_beta < 0.2
        assert ratio_bias < 0.2
