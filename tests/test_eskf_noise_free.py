"""Noise-free data through the filter: the estimates stay at the floor.

A perfect IMU (no errors, no flexure) on the first 400 s of ``flight-vibration``
(ground idle with vibration, taxi with turns), GNSS with 1 mm and 0.1 mm/s
noise. The filter runs with navigation-grade noise and priors, so it could
invent errors; it must not. What is left is the floor of the problem, not
of the filter: the GNSS's millimetre, the mechanization's own floor (2e-8 rad
over 10 min, ``tests/test_truth_and_strapdown.py``) and the motion of the
isolated instrument block against the airframe that carries the antenna (a
tenth of a millimetre, a centimetre per second), which the filter treats as
noise.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.datasets.h5io import open_dataset
from flexobs.estimators import evaluation as ev
from flexobs.estimators.config import load_config
from flexobs.estimators.eskf import run_eskf
from flexobs.estimators.state import NAV_ERROR
from flexobs.models import units


def test_noise_free_estimates_stay_at_the_floor(tmp_path: Path) -> None:
    scn, text = sc.load(
        "flight-vibration",
        {
            "imu.grade": "perfect",
            "imu.flexure_arcsec_per_g": {},
            "gnss.position_sigma_m": [0.001, 0.001, 0.001],
            "gnss.velocity_sigma_m_per_s": [1e-4, 1e-4, 1e-4],
        },
    )
    path = tmp_path / "perfect.h5"
    sm.run(sm.prepare(scn, text, duration=400.0), path)
    config = load_config(
        None,
        {
            "noise.gyro_arw_deg_per_sqrt_hr": 0.002,
            "noise.accel_vrw_micro_g_per_sqrt_hz": 10.0,
            "noise.gyro_bias_deg_per_hr": 0.005,
            "noise.accel_bias_micro_g": 25.0,
            "noise.gyro_bias_instability_deg_per_hr": 0.0,
            "noise.accel_bias_instability_micro_g": 0.0,
        },
    )
    with open_dataset(path) as src:
        r = run_eskf(src, config)
        truth = src.truth
    assert truth is not None
    assert r.ok, r.reason
    assert r.counts["rejected"] == {}
    # nothing invented: every sensor estimate inside its sigma at every epoch (the GNSS's
    # millimetre moves them a little), and at the end far below what the grade's errors are
    z = r.epoch_params / r.epoch_sigma[:, r.layout.sensors]
    assert np.abs(z).max() < 1.5
    final = dict(zip(r.layout.names[r.layout.sensors], r.epoch_params[-1], strict=True))
    # (a fifth of the grade's turn-on sigma; what the millimetre leaves is well inside)
    for axis in "xyz":
        assert abs(final[f"gyro_bias_{axis}"]) < 1e-3 * units.DEG_PER_HR  # grade: 5e-3
        assert abs(final[f"accel_bias_{axis}"]) < 5.0 * units.MICRO_G  # grade: 25
    for name in r.layout.block("beta").components:
        assert abs(final[name]) < 0.3 * units.ARCSEC_PER_G  # prior: 1
    e = ev.errors(r.frame, truth, r.nav_t, r.nav_position, r.nav_v, r.nav_q)
    # the GNSS velocity is the airframe's: each update pulls the block's velocity toward it
    # by up to a centimetre per second, which the next second carries into the position
    assert np.abs(e["velocity"]).max() < 0.03
    assert np.abs(e["position"]).max() < 0.03
    # measured: 8.5 arcsec of tilt, 33 arcsec of heading (unobservable at rest; its prior
    # sigma is 72 arcsec), 1.2 cm/s, 1.2 cm
    assert np.abs(e["attitude"][:, :2]).max() < 15 * units.ARCSEC
    assert np.abs(e["attitude"][:, 2]).max() < 60 * units.ARCSEC
    # and inside the filter's own 3 sigma (a Gaussian error leaves it 0.27% of the time)
    sig = r.nav_sigma[e["index"]]
    for name, cols in NAV_ERROR.items():
        assert np.mean(np.abs(e[name]) > 3 * sig[:, cols]) < 0.01, name
    # the innovations are as the filter expects: mean NIS of 3-vectors near 3
    for stream in ("gnss_position", "gnss_velocity"):
        assert 2.5 < r.innovations[stream]["nis"].mean() < 3.5, stream
