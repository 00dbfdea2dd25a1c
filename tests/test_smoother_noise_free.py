"""Noise-free data through the smoother on WGS-84: the whole 40-minute flight stays at the floor.

A perfect IMU (no errors, no flexure) over the whole ``flight-vibration``
mission (40 min: taxi with turns, climb, cruise with turns, descent; up to
several hundred km from the start, so the navigation frame turns through the
transport rate and gravity changes along the way), GNSS with 1 mm and
0.1 mm/s noise. The smoother runs with navigation-grade noise and priors.

What has to hold:

- the frame corrections close: at the nominal path every IMU factor predicts
  what the filter's mechanization does to 1e-9 (rad, m/s, m), so the
  smoother's dynamics are the mechanization's, whose own floor is 2e-8 rad
  over 10 min (``tests/test_truth_and_strapdown.py``);
- the smoothed solution stays at the floor of the problem: the GNSS's
  millimetre and the motion of the isolated instrument block against the
  airframe that carries the antenna. Measured on this run with the WGS-84
  frame couplings (the default): 0.345 arcsec of attitude, 2.1e-4 m/s,
  1.1 mm, the navigation-rate solution 1.1 mm (the same figures as without
  them); bounded below at 1 arcsec, 1 mm/s, 3 mm;
- nothing invented: every sensor estimate within 1.5 of its sigma of zero.

With millimetre GNSS the state never departs far from the nominal path, so
this flight does not exercise how the frame rate and gravity change with
that departure (the Schuler and gravity-gradient couplings); those are held
to the mechanization in ``tests/test_smoother_frame.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.datasets.h5io import open_dataset
from flexobs.estimators import evaluation as ev
from flexobs.estimators.config import load_config
from flexobs.estimators.smoother import run_smoother
from flexobs.models import units


@pytest.mark.slow
def test_noise_free_flight_stays_at_the_floor(tmp_path: Path) -> None:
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
    sm.run(sm.prepare(scn, text), path)
    config = load_config(
        None,
        {
            "noise.gyro_arw_deg_per_sqrt_hr": 0.002,
            "noise.accel_vrw_micro_g_per_sqrt_hz": 10.0,
            "noise.gyro_bias_deg_per_hr": 0.005,
            "noise.accel_bias_micro_g": 25.0,
            "noise.gyro_bias_instability_deg_per_hr": 0.0,
            "noise.accel_bias_instability_micro_g": 0.0,
            "filter.states": ["beta"],  # the noise-free floor: the base states and beta
        },
    )
    with open_dataset(path) as src:
        r = run_smoother(src, config)
        truth = src.truth
    assert truth is not None
    assert r.ok, r.reason
    assert r.frame == "wgs84"
    assert r.epoch_t[-1] - r.epoch_t[0] > 39 * 60.0
    assert r.counts["max_frame_residual"] < 1e-9
    assert r.counts["frame_couplings"] is True
    assert r.smoothed is not None
    s = r.smoothed
    e = ev.errors(r.frame, truth, s["t"], s["position"], s["v_n"], s["q_nb"])
    assert e["t"].size > 0.9 * s["t"].size
    assert np.abs(e["attitude"]).max() < 1.0 * units.ARCSEC
    assert np.abs(e["velocity"]).max() < 1e-3
    assert np.abs(e["position"]).max() < 3e-3
    z = r.epoch_params / r.epoch_sigma[:, 9:]
    assert np.abs(z).max() < 1.5
    # the navigation-rate solution between keyframes stays there too
    en = ev.errors(r.frame, truth, r.nav_t, r.nav_position, r.nav_v, r.nav_q)
    assert np.abs(en["attitude"]).max() < 1.0 * units.ARCSEC
    assert np.abs(en["position"]).max() < 3e-3
