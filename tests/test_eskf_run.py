"""The ESKF's run loop: per-axis aiding sigmas, final parameters, the watchdog's reasons.

A short lab data set (shaker-sine-dwell, 30 s at 1 kHz, seed of the scenario):
at rest with zero-velocity updates at 1 Hz and fixed positions at 10 Hz.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.datasets.h5io import open_dataset
from flexobs.estimators.config import load_config
from flexobs.estimators.eskf import run_eskf
from flexobs.estimators.rts import rts_smooth
from flexobs.experiments.cli import main


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("eskf_run") / "lab.h5"
    scn, text = sc.load("shaker-sine-dwell", {"imu.rate_hz": 1000})
    sm.run(sm.prepare(scn, text, duration=30.0), path)
    return path


def _restate(src: Path, out: Path, axes: np.ndarray) -> Path:
    """A copy whose zero-velocity and fixed-position sigmas are (m, 3): ``sigma * axes``."""
    shutil.copyfile(src, out)
    with h5py.File(out, "r+") as f:
        for group in ("zero_velocity", "fixed_position"):
            old = f[group]["sigma"]
            sigma, attrs = old[...], dict(old.attrs)
            del f[group]["sigma"]
            new = f[group].create_dataset("sigma", data=sigma[:, None] * axes)
            new.attrs.update(attrs)
    return out


def test_per_axis_sigmas_equal_to_per_row_ones_change_nothing(lab: Path, tmp_path: Path) -> None:
    """(m, 3) sigmas with three equal columns are the (m,) ones: the same run, bit for bit."""
    config = load_config(None, {})
    with open_dataset(lab) as src:
        assert src.zero_velocity is not None and src.zero_velocity.sigma.ndim == 1
        per_row = run_eskf(src, config)
    with open_dataset(_restate(lab, tmp_path / "axes.h5", np.ones(3))) as src:
        assert src.zero_velocity is not None and src.zero_velocity.sigma.shape[1] == 3
        per_axis = run_eskf(src, config)
    assert per_row.ok and per_axis.ok
    assert per_row.innovations["zero_velocity"]["t"].size >= 20
    assert per_row.innovations["fixed_position"]["t"].size >= 200
    np.testing.assert_array_equal(per_axis.nav_position, per_row.nav_position)
    np.testing.assert_array_equal(per_axis.epoch_sigma, per_row.epoch_sigma)


def test_per_axis_sigmas_are_used_per_axis(
    lab: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A down axis stated 1000 times looser: its innovation 1-sigma is at least that
    (``S = H P H^T + R``), the other axes' stay at the stated millimetres; end to end
    through ``flexobs estimate``, which exits 0."""
    axes = np.array([1.0, 1.0, 1000.0])
    data = _restate(lab, tmp_path / "loose.h5", axes)
    code = main(["estimate", str(data), "-o", str(tmp_path / "r.h5"), "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert json.loads(out)["status"] == "ok"
    with open_dataset(data) as src:
        fp = src.fixed_position
        assert fp is not None
        r = run_eskf(src, load_config(None, {}))
    inn = r.innovations["fixed_position"]
    stated = float(np.median(fp.sigma[:, 0]))  # 1 mm in the scenario
    assert np.all(inn["sigma"][:, 2] >= 1000.0 * stated * (1 - 1e-12))
    # the horizontal axes: the stated millimetre plus the filter's own position sigma
    assert np.median(inn["sigma"][:, :2]) < 3.0 * stated


def test_final_parameters_are_those_of_the_last_epoch(lab: Path) -> None:
    """Smoothed or not: RTS ends where the filter ends (``P^s_K = P^+_K``, ``s_K = 0``).
    The biases random-walk, so the first smoothed epoch is a different estimate."""
    with open_dataset(lab) as src:
        r = run_eskf(src, load_config(None, {}))
    filtered = r.final_parameters()
    s = rts_smooth(r)
    smoothed = r.final_parameters(smoothed=True)
    np.testing.assert_array_equal(smoothed[0], s["params"][-1])
    np.testing.assert_array_equal(smoothed[1], s["sigma"][-1, r.layout.sensors])
    np.testing.assert_allclose(smoothed[0], filtered[0], rtol=1e-12, atol=0)
    np.testing.assert_allclose(smoothed[1], filtered[1], rtol=1e-12)
    gyro = r.layout.slice("gyro_bias")
    bias = slice(gyro.start - r.layout.sensors.start, gyro.stop - r.layout.sensors.start)
    assert np.any(s["params"][0, bias] != s["params"][-1, bias])


def test_watchdog_lists_every_reason_of_the_failing_epoch(lab: Path) -> None:
    """A gate that accepts nothing and a one-rejection limit, with an attitude sigma bound
    below the prior: both failures at the first epoch, in the order found, neither lost."""
    config = load_config(
        None,
        {
            "gating.probability": 1e-12,
            "watchdog.max_consecutive_rejections": 1,
            "watchdog.max_attitude_sigma_deg": 1e-4,
            "filter.epoch_interval_s": 0.1,
        },
    )
    with open_dataset(lab) as src:
        r = run_eskf(src, config)
    assert r.status == "failed"
    reasons = r.reason.split("; ")
    assert len(reasons) >= 2, r.reason
    assert "consecutive" in reasons[0] and "innovations rejected" in reasons[0]
    assert "attitude 1-sigma" in reasons[-1]
    assert r.counts["epochs"] == 1
