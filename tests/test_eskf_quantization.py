"""Gyro pulse quantization in the filter's covariance: a bounded attitude error, not a state.

The truth rounds the running sum of each gyro's angle to whole pulses of ``q``
(``models/sensors.py``), so the navigation solution's attitude is never more
than half a pulse from what the unquantized increments give: an error uniform
in ``[-q/2, q/2]`` per body axis, of variance ``q^2 / 12``, that does not
accumulate. The filter reports it on top of its state's attitude covariance
(``docs/estimation.md``). Checked here: the variance for the navigation grade,
that the reported attitude variances of the filter and of its RTS smoother exceed
those of the same run without quantization by exactly it
(on GNSS-only data, where no measurement sees the attitude directly, the state's
covariance is the same in both runs), that nothing else moves, and that the
simulated quantization error has that variance.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.datasets.h5io import open_dataset
from flexobs.datasets.importer import stated_sensor_model
from flexobs.estimators.config import load_config, resolve_model
from flexobs.estimators.eskf import run_eskf
from flexobs.estimators.rts import rts_smooth
from flexobs.models import units
from flexobs.models.sensors import ImuCorruptor, ImuErrorTruth

PULSE = 1.5 * units.ARCSEC  # the navigation grade's (ImuErrorSpec.navigation)
H = 1.0 / 2000.0


def test_navigation_grade_attitude_output_variance_is_a_twelfth_of_the_pulse_squared() -> None:
    model = resolve_model(load_config(None), stated_sensor_model("navigation"))
    assert model.attitude_output_variance == pytest.approx(PULSE**2 / 12.0, rel=1e-12)
    off = resolve_model(
        load_config(None, {"noise.gyro_quantization_arcsec": 0.0}),
        stated_sensor_model("navigation"),
    )
    assert off.attitude_output_variance == 0.0
    assert (
        resolve_model(load_config(None), stated_sensor_model("tactical")).attitude_output_variance
        == 0.0
    )


@pytest.fixture(scope="module")
def gnss_only(tmp_path_factory: pytest.TempPathFactory) -> Path:
    scn, text = sc.load("flight-vibration", {"imu.rate_hz": 1000.0})
    path = tmp_path_factory.mktemp("quantization") / "flight.h5"
    sm.run(sm.prepare(scn, text, duration=30.0), path)
    return path


def test_reported_attitude_variance_adds_the_quantization_and_nothing_else(
    gnss_only: Path,
) -> None:
    runs = {}
    for key, q in (("on", None), ("off", 0.0)):
        over = {} if q is None else {"noise.gyro_quantization_arcsec": q}
        with open_dataset(gnss_only) as src:
            assert src.attitude_reference is None and src.gnss is not None
            r = run_eskf(src, load_config(None, over))
        assert r.ok, r.reason
        rts_smooth(r)
        runs[key] = r
    on, off = runs["on"], runs["off"]
    v = PULSE**2 / 12.0
    assert on.attitude_output_variance == pytest.approx(v) and off.attitude_output_variance == 0.0
    att = on.layout.slice("attitude")
    np.testing.assert_allclose(on.nav_sigma[:, 0:3] ** 2 - off.nav_sigma[:, 0:3] ** 2, v, rtol=1e-6)
    np.testing.assert_array_equal(on.nav_sigma[:, 3:], off.nav_sigma[:, 3:])
    np.testing.assert_allclose(
        on.epoch_sigma[:, att] ** 2 - off.epoch_sigma[:, att] ** 2, v, rtol=1e-6
    )
    np.testing.assert_array_equal(on.epoch_sigma[:, 3:], off.epoch_sigma[:, 3:])
    d = on.P_post - off.P_post
    expect = np.zeros_like(d[0])
    expect[att, att] = v * np.eye(3)
    np.testing.assert_allclose(d, np.broadcast_to(expect, d.shape), rtol=0, atol=1e-6 * v)
    assert on.smoothed is not None and off.smoothed is not None
    s_on, s_off = on.smoothed["sigma"], off.smoothed["sigma"]
    np.testing.assert_allclose(s_on[:, att] ** 2 - s_off[:, att] ** 2, v, rtol=1e-6)
    np.testing.assert_allclose(s_on[:, 3:], s_off[:, 3:], rtol=1e-9)
    # the estimates themselves are those of the run without it
    np.testing.assert_array_equal(on.nav_q, off.nav_q)


def test_simulated_quantization_error_is_uniform_over_a_pulse() -> None:
    """The truth's output angle less the unquantized one, over a minute of a rate that
    sweeps many pulses: its variance is ``q^2 / 12`` (to 2%, the sampling error of 10^5
    samples of a uniform variable being 0.3%), and it stays within half a pulse."""
    corrupt = ImuCorruptor(ImuErrorTruth(gyro_quantization=PULSE), np.random.SeedSequence(5), H)
    n = 120_000
    t = H * np.arange(1, n + 1)
    rate = np.array([0.01, -0.02, 0.005]) + 1e-3 * np.sin(2 * np.pi * 3.0 * t)[:, None]
    dtheta = rate * H
    quantized, _ = corrupt.apply(dtheta, np.zeros((n, 3)), np.zeros((n, 3)))
    err = np.cumsum(quantized, axis=0) - np.cumsum(dtheta, axis=0)
    assert np.max(np.abs(err)) <= 0.5 * PULSE * (1 + 1e-9)
    np.testing.assert_allclose(np.var(err, axis=0), PULSE**2 / 12.0, rtol=0.02)
