"""A car's recorded logs through ``flexobs import`` and ``flexobs estimate`` on default settings.

The truth is the built-in ``vehicle`` scenario (645 s: a minute idling, then
accelerations, braking, turns, a roundabout, three stops, road vibration and
three bumps) with an automotive MEMS unit three to five times worse than the
``automotive-mems`` data sheet (ARW 1.4 against 0.35 deg/sqrt(hr), VRW 260
against 65 micro-g/sqrt(Hz), biases three times the sheet's). It is written as
the logs a vehicle's recorder gives (``flexobs.datasets.csvlog``): rates in
deg/s and m/s^2 at 100 Hz with a start-up gap of 1.92 s after the first
sample, and GNSS positions (1.5 m, 3 m vertical) kept every 10 s except in two
stretches at 1 Hz. Every other fix of that log is withheld from the import.

The user states the preset (``--imu-grade automotive-mems``), the gyro unit
and the parked car's attitude as its driver would know it (to 0.1 deg, stated
with 0.2 deg of tilt and 1 deg of heading), so the filter starts at the first
sample and bridges the start-up gap. ``flexobs estimate`` with no
configuration must run to the end, measure the unit's noise at rest, and
predict each withheld fix: its horizontal residual within 4 of the combined
sigmas ``sqrt(sigma_gnss^2 + sigma_filter^2)`` per axis (a normal exceeds 4
sigma with probability 6e-5, 1 % over the 154 values here), and their RMS
within 1.5 (a consistent filter gives 1; the default state carries no
scale-factor or misalignment states, whose 1000 ppm and 0.1 deg of the grade
show in turns). Measured: max 2.9, RMS 1.10 and 1.07 (north, east), no fix
rejected; within the 1-Hz stretches every residual under 6 m, 4 GNSS sigmas
(measured 5.7 m). The unit's noise at rest, four times the sheet's, also raises
the bias instability the filter assumes by that ratio (``docs/estimation.md``,
"Noise measured at rest").
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.datasets.csvlog import LogShape, write_logs
from flexobs.datasets.h5io import open_dataset
from flexobs.experiments.cli import main
from flexobs.experiments.results import read_result
from flexobs.models import units
from flexobs.models.earth import Wgs84
from flexobs.models.rotations import dcm_to_euler, quat_to_dcm

GAP_S = 1.92
DENSE = ((200.0, 260.0), (480.0, 520.0))
TRUE_ARW = 1.4  # deg/sqrt(hr), the scenario's
TRUE_VRW = 260.0  # micro-g/sqrt(Hz)


def _logs(folder: Path) -> tuple[Path, Path, np.ndarray, np.ndarray]:
    """The IMU log, the GNSS log given to the import, the withheld fixes (k, 7), and the
    car's roll, pitch and yaw at the start (deg), from the truth."""
    scn, text = sc.load("vehicle")
    data = folder / "truth.h5"
    sm.run(sm.prepare(scn, text), data)
    imu, gnss_all = folder / "imu.csv", folder / "gnss_all.csv"
    shape = LogShape(startup_gap_s=GAP_S, gnss_interval_s=10.0, dense_windows_s=DENSE)
    with open_dataset(data) as src:
        write_logs(src, imu, gnss_all, shape)
        assert src.info.initial is not None and src.info.initial.q_nb is not None
        euler = dcm_to_euler(quat_to_dcm(src.info.initial.q_nb)) / units.DEG
    header, *rows = gnss_all.read_text().splitlines()
    used = folder / "gnss.csv"
    used.write_text("\n".join([header, *rows[0::2]]) + "\n")
    withheld = np.array([[float(x) for x in r.split(",")] for r in rows[1::2]])
    return imu, used, withheld, euler


@pytest.mark.slow
def test_vehicle_log_on_default_settings_predicts_withheld_fixes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    imu, gnss, withheld, euler = _logs(tmp_path)
    lines = imu.read_text().splitlines()
    assert float(lines[2].split(",")[0]) - float(lines[1].split(",")[0]) == pytest.approx(GAP_S)
    data = tmp_path / "drive.h5"
    args = ["import", str(imu), "--gnss", str(gnss), "-o", str(data)]
    args += ["--gyro-unit", "deg/s", "--imu-grade", "automotive-mems"]
    # the parked car's attitude as its driver knows it: to a tenth of a degree, stated
    # with 0.2 deg of tilt and 1 deg of heading; at rest; at the first fix
    args += ["--initial-attitude-deg", *(f"{x:.1f}" for x in euler)]
    args += ["--initial-attitude-sigma-deg", "0.2", "0.2", "1.0"]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "starts with a gap" in err
    result = tmp_path / "result.h5"
    assert main(["estimate", str(data), "-o", str(result), "--json"]) == 0
    out, err = capsys.readouterr()
    summary = json.loads(out)
    assert summary["status"] == "ok", summary["reason"]
    counts = summary["counts"]
    assert summary["initialization"].startswith("stated")
    # the filter starts at the first sample and bridges the start-up gap over its own
    # length: 1.92 s is 191 missing steps of 0.01 s
    assert counts["gaps"] == 1 and counts["bridged_samples"] == 191
    # the noise at rest, measured after the gap and used in place of the optimistic sheet
    static = counts["static_noise"]
    assert "static stretch" in err
    assert static["t_start_s"] == pytest.approx(GAP_S, abs=0.02) and static["t_end_s"] > 50.0
    for key, truth, sheet in (("arw", TRUE_ARW, 0.35), ("vrw", TRUE_VRW, 65.0)):
        v = static[key]
        assert v["grade"] == pytest.approx(sheet)
        assert abs(v["measured"] - truth) < 3.0 * v["sigma"], key
        assert v["used"] == v["measured"]
    # the unit is that much worse than its sheet in white noise: its bias instability,
    # which a minute at rest cannot measure, is raised by the same ratio
    ratio = static["bias_instability_ratio"]
    assert ratio["gyro"] == pytest.approx(static["arw"]["used"] / static["arw"]["grade"])
    assert ratio["accel"] == pytest.approx(static["vrw"]["used"] / static["vrw"]["grade"])
    r = read_result(result)
    nav = r.nav
    assert nav["t"][-1] == pytest.approx(645.0, abs=0.02)  # to the end, no watchdog stop

    z_all, dense_res = _withheld_scores(nav, withheld)
    assert z_all.shape[0] == 77
    assert np.abs(z_all).max() < 4.0
    assert np.all(np.sqrt(np.mean(z_all**2, axis=0)) < 1.5)
    # one second from the last fix: within 4 GNSS sigmas (6 m)
    assert np.abs(dense_res).max() < 4.0 * 1.5


def _withheld_scores(
    nav: dict[str, np.ndarray], withheld: np.ndarray, after: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Per withheld fix after ``after`` s: the horizontal residual over the combined sigma,
    (k, 2); and the residuals (m) of those inside the 1-Hz stretches."""
    earth = Wgs84()
    z, dense = [], []
    for row in withheld:
        t = row[0]
        if t < max(after, nav["t"][0]):
            continue
        k = int(np.argmin(np.abs(nav["t"] - t)))
        assert abs(nav["t"][k] - t) < 1e-6
        fix = np.array([row[1] * units.DEG, row[2] * units.DEG, row[3]])
        res = earth.offset(nav["position"][k], fix)[:2]
        z.append(res / np.hypot(row[4:6], nav["sigma"][k, 6:8]))
        if any(a < t < b for a, b in DENSE):
            dense.append(res)
    return np.array(z), np.array(dense).reshape(-1, 2)


@pytest.mark.slow
def test_vehicle_log_without_a_stated_attitude_recovers_and_runs_to_the_end(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """No attitude stated: the filter aligns from the track of the first fixes (20 s apart
    here, so its heading 1-sigma is 13 deg), drifts by a kilometre through the first turns,
    re-anchors to the fixes and runs to the end; from 300 s on (after the re-anchors,
    measured at 190 and 207 s) the withheld fixes meet the bounds of the stated start
    (measured: 36 fixes, max 3.17, RMS 1.14 and 1.21). The unit's bias instability is
    about four times the preset's, as its white noise is: the filter raises it by the
    ratio the stretch at rest measures for the white noise (3.9 and 4.1); with the
    preset's instability the last fixes, during the final stop, end 4.4 sigma off."""
    imu, gnss, withheld, _ = _logs(tmp_path)
    data = tmp_path / "drive.h5"
    args = ["import", str(imu), "--gnss", str(gnss), "-o", str(data)]
    assert main([*args, "--gyro-unit", "deg/s", "--imu-grade", "automotive-mems"]) == 0
    capsys.readouterr()
    result = tmp_path / "result.h5"
    assert main(["estimate", str(data), "-o", str(result), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["status"] == "ok", summary["reason"]
    assert summary["initialization"].startswith("coarse alignment: gnss-track")
    log = summary["counts"]["reanchor_log"]
    assert 1 <= len(log) < 5 and all(e["t"] < 300.0 for e in log)
    nav = read_result(result).nav
    assert nav["t"][-1] == pytest.approx(645.0, abs=0.02)
    z, _ = _withheld_scores(nav, withheld, after=300.0)
    assert z.shape[0] >= 30
    assert np.abs(z).max() < 4.0
    assert np.all(np.sqrt(np.mean(z**2, axis=0)) < 1.5)
