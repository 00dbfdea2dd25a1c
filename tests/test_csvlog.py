"""A data set written as CSV logs and imported again gives back its samples and fixes.

The reference is the data set itself: the logs are text at 15 significant
digits, so every increment and position must come back to about 1e-12.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.datasets.csvlog import LogShape, kept_gnss, write_logs
from flexobs.datasets.h5io import open_dataset
from flexobs.datasets.importer import ImportOptions, import_logs


def test_kept_gnss_thins_to_the_interval_outside_the_dense_windows() -> None:
    t = np.arange(1.0, 61.0)
    keep = kept_gnss(t, LogShape(gnss_interval_s=10.0, dense_windows_s=((30.0, 34.0),)))
    np.testing.assert_array_equal(t[keep], [10, 20, 30, 31, 32, 33, 34, 40, 50, 60])
    assert kept_gnss(t, LogShape()).all()


@pytest.mark.parametrize("form", ["rates", "increments"])
def test_logs_import_back_to_the_data_set(tmp_path: Path, form: str) -> None:
    scn, text = sc.load("vehicle")
    data = tmp_path / "vehicle.h5"
    sm.run(sm.prepare(scn, text, duration=30.0), data)
    imu, gnss = tmp_path / "imu.csv", tmp_path / "gnss.csv"
    shape = LogShape(form=form, gnss_interval_s=10.0)  # type: ignore[arg-type]
    with open_dataset(data) as src:
        write_logs(src, imu, gnss, shape)
        c, g = src.read_imu(), src.gnss
    assert g is not None
    unit = "deg/s" if form == "rates" else "rad"
    out = tmp_path / "imported.h5"
    import_logs(imu, out, gnss, ImportOptions(gyro_unit=unit, imu_grade="automotive-mems"))
    with open_dataset(out) as back:
        b, gb = back.read_imu(), back.gnss
        assert back.info.imu_rate_hz == 100.0
    np.testing.assert_allclose(b.t, c.t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.dtheta, c.dtheta, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(b.dv, c.dv, rtol=1e-9, atol=1e-13)
    assert gb is not None
    keep = kept_gnss(g.t, shape)
    np.testing.assert_array_equal(gb.t, [10.0, 20.0, 30.0])
    np.testing.assert_allclose(gb.position, g.position[keep], rtol=1e-13)
    np.testing.assert_allclose(gb.position_sigma, g.position_sigma[keep])
