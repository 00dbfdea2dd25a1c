"""The simulator's exact flexure model (``[imu] flexure_model = "exact"``, eqs. 22-24).

Closed form: in the in-phase x dwell of ``shaker-sine-dwell`` (level, z down,
so ``f_z = -g``), the y gyro's exact sensing axis of eq. (24) is
``cos(g_zy) r1 + sin(g_zy) r2`` with ``r1 = (sin g_xy, cos g_xy, 0)`` and the
z axis ``r2`` tilted toward x by ``g_xz``: to second order its x component is
``g_xy + g_zy g_xz``, with ``g_ij = beta_ij f_i``. The rectified y rate over
the dwell is therefore ``(beta_xy + beta_zy f_z beta_xz) <f_x w_x>`` against
the first-order ``beta_xy <f_x w_x>`` of eq. (26): the exact model differs by
the relative amount ``beta_zy f_z beta_xz / beta_xy`` (-2.4e-4 at 50 arcsec/g),
up to terms of the order of ``g^2`` (below 1e-6 here). With the flexure off
both models give the same increments to rounding.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.models import units
from flexobs.models.earth import gravity_n
from flexobs.models.flexure import BETA_NAMES

RATE_HZ = 1000.0
DWELL = (65.0, 79.0)  # inside the x in-phase dwell, s
BETA = 50.0  # arcsec/g, every coefficient: the second-order term well above rounding


def _gyro(tmp: Path, beta: float, model: str) -> np.ndarray:
    text = sc.builtin_text("shaker-sine-dwell")
    overrides = {
        "imu.grade": "perfect",
        "imu.quantization": False,
        "imu.rate_hz": RATE_HZ,
        "imu.flexure_model": model,
        **{f"imu.flexure_arcsec_per_g.{b}": beta for b in BETA_NAMES},
    }
    sim = sm.prepare(sc.parse(text, "test", overrides), text, seed=1, duration=DWELL[1])
    path = tmp / f"{beta}-{model}.h5"
    sm.run(sim, path)
    with h5py.File(path, "r") as f:
        return np.asarray(f["imu/dtheta"][:])


@pytest.fixture(scope="module")
def gyros(tmp_path_factory: pytest.TempPathFactory) -> dict[str, np.ndarray]:
    tmp = tmp_path_factory.mktemp("exact")
    return {
        "none": _gyro(tmp, 0.0, "first-order"),
        "none-exact": _gyro(tmp, 0.0, "exact"),
        "first-order": _gyro(tmp, BETA, "first-order"),
        "exact": _gyro(tmp, BETA, "exact"),
    }


@pytest.mark.slow
def test_without_flexure_both_models_give_the_same_increments(
    gyros: dict[str, np.ndarray],
) -> None:
    assert np.abs(gyros["none-exact"] - gyros["none"]).max() < 1e-14


@pytest.mark.slow
def test_exact_axes_add_the_gravity_tilt_of_eq_24_to_the_rectified_rate(
    gyros: dict[str, np.ndarray],
) -> None:
    a, b = (round(x * RATE_HZ) for x in DWELL)
    first = (gyros["first-order"] - gyros["none"])[a:b].sum(axis=0)
    exact = (gyros["exact"] - gyros["none"])[a:b].sum(axis=0)
    f_z = -float(gravity_n(np.radians(37.4563), 40.0)[2])  # at rest, z down (the scenario's site)
    beta = BETA * units.ARCSEC_PER_G
    expected = beta * f_z  # beta_zy f_z beta_xz / beta_xy with equal coefficients
    assert first[1] > 1e-3 * units.ARCSEC  # the in-phase dwell rectifies on y
    assert (exact[1] - first[1]) / first[1] == pytest.approx(expected, rel=1e-2)
