"""Checks of what the paper-reproduction figures say, on their descriptions.

Used on the figures of :mod:`flexobs.experiments.reports.paper` (``test_report``)
and on those the notebook draws (``test_notebooks``). Reference values: the
table of ``docs/paper.md`` and the closed forms of ``docs/physics.md``: the
sinusoidal case follows ``-cos(tau)`` (its value at 0 is negative), the
sensor-level case ``cos(tau0)`` (bend toward x); both grow linearly with
frequency at fixed amplitudes.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from flexobs.models import units

DOCUMENTED = {
    "sensor-level": ("z", 0.002, 0.0038279),
    "system-level-constant": ("x", 0.0012, 0.0012120),
    "system-level-sinusoidal": ("x", 0.055, -0.054831),
}
"""docs/paper.md: axis, the paper's printed drift and the closed form, deg/hr."""

SUPTITLES = (
    "Attitude error that flexure adds (flexure on minus off, same algorithm)",
    "Drift against the phase between linear and angular vibration",
    "Drift against vibration frequency (amplitudes held)",
    "Where the small-angle closed forms stop holding",
)


def check_drift_time(fig: dict[str, Any]) -> None:
    """Three panels; the closed-form line has the documented slope, the simulation fits it."""
    assert fig["suptitle"] == SUPTITLES[0]
    assert len(fig["axes"]) == 3
    for ax, (axis, _, formula) in zip(fig["axes"], DOCUMENTED.values(), strict=True):
        assert ax["xlabel"] == "time [s]"
        assert ax["ylabel"] == f"added {axis} attitude error [milliarcsec]"
        t, line = map(np.asarray, ax["lines"]["closed form"])
        slope = formula * units.DEG_PER_HR / units.ARCSEC * 1e3  # milliarcsec/s
        np.testing.assert_allclose(line, slope * t, rtol=1e-4, atol=1e-12)
        # the exact simulation rises along the line (a bounded oscillation rides on it)
        ts, sim = map(np.asarray, ax["lines"]["exact simulation"])
        assert np.polyfit(ts, sim, 1)[0] == pytest.approx(slope, rel=0.02)


def check_phase(fig: dict[str, Any]) -> None:
    assert fig["suptitle"] == SUPTITLES[1]
    sinus, sensor = fig["axes"]
    assert sinus["xlabel"] == "phase tau of linear vibration [deg]"
    assert sensor["xlabel"] == "phase tau0 of coning against dither [deg]"
    for ax, at_zero in (
        (sinus, DOCUMENTED["system-level-sinusoidal"][2]),
        (sensor, DOCUMENTED["sensor-level"][2]),
    ):
        assert ax["ylabel"] == "drift [deg/hr]"
        x, y = map(np.asarray, ax["lines"]["closed form"])
        np.testing.assert_allclose(y, at_zero * np.cos(np.radians(x)), rtol=1e-4, atol=1e-9)
        _, ys = map(np.asarray, ax["lines"]["exact simulation"])
        np.testing.assert_allclose(ys, y, rtol=0, atol=0.01 * abs(at_zero))


def check_frequency(fig: dict[str, Any]) -> None:
    assert fig["suptitle"] == SUPTITLES[2]
    for ax in fig["axes"]:
        x, y = map(np.asarray, ax["lines"]["closed form"])
        np.testing.assert_allclose(y / x, y[0] / x[0], rtol=1e-9)
        _, ys = map(np.asarray, ax["lines"]["exact simulation"])
        np.testing.assert_allclose(ys, y, rtol=0.01)


def check_validity(fig: dict[str, Any]) -> None:
    assert fig["suptitle"] == SUPTITLES[3]
    sinus, sensor = fig["axes"]
    assert sinus["xlabel"] == "cone angle [arcsec]" and sensor["xlabel"] == "dither amplitude [deg]"
    assert all(ax["ylabel"] == "difference [%]" for ax in fig["axes"])
    # eq. (30) holds to 1% at small cones, eq. (20) at small dither amplitudes
    first = next(iter(sinus["lines"].values()))
    assert abs(first[1][0]) < 1.0
    small_angle = sensor["lines"]["against eq. (20)"][1]
    bessel = sensor["lines"]["against the Bessel form"][1]
    assert abs(small_angle[0]) < 1.0 and abs(small_angle[-1]) > 1.0  # 45 deg of dither
    assert max(abs(v) for v in bessel) < 1.0  # the Bessel form holds at any amplitude
