"""Units: the one place where non-SI quantities are converted.

Everything inside flexobs is SI (rad, m, s, rad/s, m/s^2; noise as root-PSD).
A quantity in any other unit carries that unit in its name
(``beta_arcsec_per_g``, ``drift_deg_per_hr``) and is converted with the
constants below, each of which is the size of one such unit in SI.

Examples
--------
>>> from flexobs.models import units
>>> round(0.3 * units.ARCSEC_PER_G, 15)  # 0.3 arcsec/g in rad/(m/s^2)
1.48e-07
"""

from __future__ import annotations

import math
from typing import Final

G0: Final = 9.80665
"""Standard gravity in m/s^2 (CGPM 1901), the ``g`` of every ``*_g`` quantity."""

DEG: Final = math.pi / 180.0
"""One degree in rad."""

ARCMIN: Final = DEG / 60.0
"""One arcminute in rad."""

ARCSEC: Final = DEG / 3600.0
"""One arcsecond in rad."""

HOUR: Final = 3600.0
"""One hour in s."""

DEG_PER_HR: Final = DEG / HOUR
"""One deg/hr in rad/s (the unit of gyro drift)."""

DEG_PER_SQRT_HR: Final = DEG / math.sqrt(HOUR)
"""One deg/sqrt(hr) in rad/sqrt(s) (angle random walk)."""

DEG_PER_S: Final = DEG
"""One deg/s in rad/s."""

MICRO_G: Final = 1e-6 * G0
"""One micro-g in m/s^2 (accelerometer bias)."""

MICRO_G_PER_SQRT_HZ: Final = MICRO_G
"""One micro-g/sqrt(Hz) in (m/s^2)/sqrt(Hz) (velocity random walk as root-PSD)."""

PPM: Final = 1e-6
"""One part per million, dimensionless (scale factor)."""

ARCSEC_PER_G: Final = ARCSEC / G0
"""One arcsec/g in rad/(m/s^2) (flexure coefficient)."""

HZ_TO_RAD_PER_S: Final = 2.0 * math.pi
"""Angular frequency in rad/s of one cycle per second."""
