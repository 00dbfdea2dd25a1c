"""An imported flat-frame log through the filter end to end, with coarse alignment.

The test writes a short real-style log in the documented CSV form: a
navigation-grade IMU (seeded biases and white noise) at 200 Hz on a vehicle
that stands for 60 s, accelerates at 1 m/s^2 for 20 s along a heading of
40 deg and then drives straight on, and GNSS positions and velocities at
1 Hz in local north-east-down coordinates. ``flexobs import`` makes the data
set (flat frame, no initial state), ``flexobs estimate`` aligns it from the
GNSS velocity and filters it (or smooths it with ``--method gtsam``, from the
same alignment), ``flexobs export`` writes the solution, which is compared
with the known motion.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from flexobs.experiments.cli import main
from flexobs.models import units

RATE = 200.0
DURATION = 180.0
HEADING = 40.0 * units.DEG
ACCEL = 1.0


def _motion(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance along the track and speed at ``t``."""
    tau = np.clip(t - 60.0, 0.0, 20.0)
    s = 0.5 * ACCEL * tau**2 + 20.0 * np.clip(t - 80.0, 0.0, None)
    return s, ACCEL * tau


def _write_logs(folder: Path) -> tuple[Path, Path]:
    rng = np.random.default_rng(7)
    h = 1.0 / RATE
    t = h * np.arange(1, round(DURATION * RATE) + 1)
    mid = t - 0.5 * h
    a = np.where((mid > 60.0) & (mid < 80.0), ACCEL, 0.0)
    g = units.G0
    gyro_bias = rng.normal(0, 0.005, 3) * units.DEG_PER_HR
    accel_bias = rng.normal(0, 25.0, 3) * units.MICRO_G
    dth = gyro_bias * h + 0.002 * units.DEG_PER_SQRT_HR * np.sqrt(h) * rng.standard_normal(
        (t.size, 3)
    )
    f_b = np.column_stack([a, np.zeros_like(a), np.full_like(a, -g)])
    dv = (f_b + accel_bias) * h + 10 * units.MICRO_G_PER_SQRT_HZ * np.sqrt(h) * (
        rng.standard_normal((t.size, 3))
    )
    imu = folder / "imu.csv"
    with imu.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "dthx", "dthy", "dthz", "dvx", "dvy", "dvz"])
        for row in np.column_stack([t, dth, dv]):
            w.writerow([f"{x:.12g}" for x in row])
    tg = np.arange(1.0, DURATION + 0.5, 1.0)
    s, v = _motion(tg)
    c, sn = np.cos(HEADING), np.sin(HEADING)
    pos = np.column_stack([s * c, s * sn, np.zeros_like(s)]) + rng.normal(0, 1.0, (tg.size, 3))
    vel = np.column_stack([v * c, v * sn, np.zeros_like(v)]) + rng.normal(0, 0.05, (tg.size, 3))
    gnss = folder / "gnss.csv"
    with gnss.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "px", "py", "pz", "vx", "vy", "vz"])
        for row in np.column_stack([tg, pos, vel]):
            w.writerow([f"{x:.10g}" for x in row])
    return imu, gnss


@pytest.mark.parametrize("method", ["eskf", "gtsam"])
def test_imported_flat_log_runs_end_to_end_with_coarse_alignment(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], method: str
) -> None:
    imu, gnss = _write_logs(tmp_path)
    data = tmp_path / "log.h5"
    assert (
        main(
            [
                "import",
                str(imu),
                "--gnss",
                str(gnss),
                "-o",
                str(data),
                "--gravity",
                str(units.G0),
                "--gnss-sigma-m",
                "1.0",
                "--imu-grade",
                "navigation",
            ]
        )
        == 0
    )
    capsys.readouterr()
    result = tmp_path / "result.h5"
    smooth = ["--smooth"] if method == "eskf" else []
    argv = ["estimate", str(data), "--method", method, "-o", str(result), *smooth, "--json"]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["status"] == "ok"
    assert summary["initialization"].startswith("coarse alignment")
    assert "gnss" in summary["initialization"]
    assert summary["metrics"]["rms_gnss_position_residual_m"] < 3.0
    # the fixes before the alignment (t = 64 s, the first above 3 m/s) are counted, not used
    skipped = summary["counts"]["outside_navigated_span"]
    assert skipped == {"gnss_position": 64, "gnss_velocity": 64}

    out = tmp_path / "nav.csv"
    assert main(["export", str(result), "--csv", str(out)]) == 0
    with out.open() as f:
        rows = list(csv.DictReader(f))
    t = np.array([float(r["t_s"]) for r in rows])
    north = np.array([float(r["north_m"]) for r in rows])
    east = np.array([float(r["east_m"]) for r in rows])
    yaw = np.array([float(r["yaw_deg"]) for r in rows])
    s, _ = _motion(t)
    late = t > 100.0
    # 1 m GNSS noise at 1 Hz: the filtered position is well inside a few metres
    err = np.hypot(north - s * np.cos(HEADING), east - s * np.sin(HEADING))
    assert np.sqrt(np.mean(err[late] ** 2)) < 1.5
    # heading found from the track and refined by the acceleration: a fraction of a degree
    assert np.abs(yaw[late] - 40.0).max() < 0.5
