"""Units: each constant is the SI size of one named unit."""

from __future__ import annotations

import math

import pytest

from flexobs.models import units


def test_constants() -> None:
    assert units.G0 == 9.80665  # CGPM 1901 standard gravity
    assert units.ARCSEC == pytest.approx(math.pi / 648000, rel=1e-15)
    assert units.DEG_PER_HR == pytest.approx(math.pi / 180 / 3600, rel=1e-15)
    assert units.ARCSEC_PER_G == pytest.approx(math.pi / 648000 / 9.80665, rel=1e-15)
    assert units.MICRO_G == pytest.approx(9.80665e-6, rel=1e-15)
    assert units.DEG_PER_SQRT_HR == pytest.approx(math.pi / 180 / 60, rel=1e-15)


def test_one_deg_per_hr_is_one_arcsec_per_second() -> None:
    assert units.DEG_PER_HR == pytest.approx(units.ARCSEC, rel=1e-15)
