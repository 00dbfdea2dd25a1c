"""The batch smoother against ESKF + RTS on a flight segment with every error of the grade.

The first 300 s of ``flight-vibration`` (seed of the scenario; ground idle
with vibration, taxi with turns; WGS-84, GNSS with lever arm, the IMU with
every error of the navigation grade on, including those neither estimator
models). As on the shaker (``tests/test_smoother.py``), both solve the same
problem to first order with the grade's default states, so their beta, every
sensor state and attitude agree within 0.2 of the smaller sigma and their
sigmas within 10%. Measured on the first 600 s of the same mission with the
base states and beta: beta within 0.014 sigma, its sigmas within 0.06%; gyro
biases within 0.004 sigma, accelerometer biases within 0.03 sigma (sigmas
within 0.8%); attitude within 0.005 sigma. What the estimators do not model
moves both alike.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from _smoother_checks import assert_agrees_with_rts

from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.datasets.h5io import open_dataset
from flexobs.estimators.config import load_config
from flexobs.estimators.eskf import run_eskf
from flexobs.estimators.rts import rts_smooth
from flexobs.estimators.smoother import run_smoother


@pytest.mark.slow
def test_flight_segment_agrees_with_eskf_rts(tmp_path: Path) -> None:
    scn, text = sc.load("flight-vibration", {})
    path = tmp_path / "flight.h5"
    sm.run(sm.prepare(scn, text, duration=300.0), path)
    # the grade's default states, which both estimators carry
    config = load_config(None, {})
    with open_dataset(path) as src:
        e = run_eskf(src, config)
        g = run_smoother(src, config, filter_run=e)
    rts_smooth(e)
    assert e.ok and g.ok, (e.reason, g.reason)
    assert e.smoothed is not None and g.smoothed is not None
    assert g.counts["max_frame_residual"] < 1e-9
    assert_agrees_with_rts(e, g, tuple(b.name for b in e.layout.sensor_blocks), 0.2)
