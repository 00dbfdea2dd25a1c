"""Gating that does not lock itself out, and the re-anchor to the aiding before giving up.

The unit tests check the gate's decisions and the re-anchor covariance against
their definitions. The run test gives the filter GNSS fixes that jump 60 m
east after 80 s and stay there (a receiver that changed its datum): to the
filter the prediction has drifted by 60 m, far outside its covariance. A gate
alone then rejects every later fix until the watchdog stops the run; with the
re-anchor the filter follows the fixes after ``gating.reanchor_after`` of
them, counts and logs it, and runs to the end.
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.datasets.h5io import DatasetReader, open_dataset
from flexobs.estimators.config import load_config
from flexobs.estimators.eskf import (
    REANCHOR_MAX_TILT,
    Gate,
    Innovation,
    Watchdog,
    reanchor_covariance,
    run_eskf,
)
from flexobs.estimators.state import StateLayout
from flexobs.experiments.cli import main
from flexobs.models import units
from flexobs.models.earth import Wgs84

JUMP_T = 80.0
JUMP_EAST_M = 60.0


def _inn(nis: float) -> Innovation:
    return Innovation(nis, np.ones(3))


def test_gate_rejects_outliers_then_reanchors_after_a_run_of_them() -> None:
    gate = Gate(0.9999, reanchor_after=3)
    bound = gate.threshold(3)
    assert bound == pytest.approx(21.108, abs=1e-3)  # chi-square, 3 dof, 0.9999
    seq = [1.0, 50.0, 2.0, 50.0, 50.0, 50.0, 50.0, 1.0]
    got = [gate.decide("gnss_position", float(t), _inn(v), 3) for t, v in enumerate(seq)]
    # one outlier is rejected; the third in a row re-anchors and starts a new run
    assert got == ["accept", "reject", "accept", "reject", "reject", "reanchor", "reject", "accept"]
    assert gate.last_used["gnss_position"] == 7.0
    # a stream that observes neither position nor velocity never re-anchors
    att = [gate.decide("attitude", 0.0, _inn(50.0), 3) for _ in range(5)]
    assert att == ["reject"] * 5
    off = Gate(0.9999, reanchor_after=0)
    assert {off.decide("gnss_position", 0.0, _inn(50.0), 3) for _ in range(10)} == {"reject"}


def test_reanchor_covariance_fits_the_innovation_and_stays_positive_definite() -> None:
    L = StateLayout(("beta",))
    rng = np.random.default_rng(3)
    A = rng.standard_normal((L.size, L.size)) * 1e-2
    P = A @ A.T + 1e-6 * np.eye(L.size)
    y = np.array([30.0, -40.0, 2.0])
    R = np.diag([1.5, 1.5, 3.0]) ** 2
    dt = 20.0
    out = reanchor_covariance(P, L, "position", y, R, dt, units.G0)
    pos, vel, att = L.slice("position"), L.slice("velocity"), L.slice("attitude")
    np.testing.assert_allclose(
        np.diag(out[pos, pos]), np.maximum(np.diag(P[pos, pos]), y**2 + np.diag(R))
    )
    np.testing.assert_allclose(
        np.diag(out[vel, vel]), np.maximum(np.diag(P[vel, vel]), (2 * y / dt) ** 2)
    )
    # the tilt whose gravity error is the acceleration error 2 y / dt^2
    a = 2.0 * np.abs(y) / dt**2
    assert out[att.start, att.start] == pytest.approx(max(P[0, 0], (a[1] / units.G0) ** 2))
    assert out[att.start + 1, att.start + 1] == pytest.approx(max(P[1, 1], (a[0] / units.G0) ** 2))
    # a jump within a second is not a tilt of tens of degrees
    jump = reanchor_covariance(P, L, "position", y, R, 1.0, units.G0)
    assert jump[att.start, att.start] == pytest.approx(max(P[0, 0], REANCHOR_MAX_TILT**2))
    assert jump[att.start + 1, att.start + 1] == pytest.approx(max(P[1, 1], REANCHOR_MAX_TILT**2))
    # position and velocity decorrelated from everything; the rest of P kept
    for block in (pos, vel):
        off = out[block, :].copy()
        off[:, block] = 0.0
        assert not off.any()
    rest = np.r_[att.start + 2, L.sensors.start : L.size]  # the down tilt and the sensors
    np.testing.assert_array_equal(out[np.ix_(rest, rest)], P[np.ix_(rest, rest)])
    np.linalg.cholesky(out)
    # never less than it had: a small innovation leaves the covariance as it was there
    small = reanchor_covariance(out, L, "velocity", np.zeros(3), np.zeros((3, 3)), dt)
    np.testing.assert_array_equal(np.diag(small), np.diag(out))


def test_watchdog_gives_up_after_reanchors_in_a_row_only() -> None:
    cfg = load_config(None, {"watchdog.max_consecutive_reanchors": 3}).watchdog
    w = Watchdog(cfg, StateLayout())
    for t in (1.0, 2.0):
        w.reanchored("gnss_position", t, 100.0, np.ones(6))
    w.innovation("gnss_position", 3.0, 1.0, True)  # an accepted fix between: a new run
    for t in (4.0, 5.0):
        w.reanchored("gnss_position", t, 100.0, np.ones(6))
    assert not w.failed and w.reanchors == {"gnss_position": 4}
    w.reanchored("gnss_position", 6.0, 100.0, np.ones(6))
    assert w.failed and "3 re-anchors to gnss_position in a row" in w.reason
    assert [e["t"] for e in w.reanchor_log] == [1.0, 2.0, 4.0, 5.0, 6.0]


class _Jumped:
    """A data set whose GNSS fixes after ``JUMP_T`` sit ``JUMP_EAST_M`` further east."""

    def __init__(self, src: DatasetReader) -> None:
        self._src = src
        g = src.gnss
        assert g is not None
        after = g.t > JUMP_T
        shift = np.zeros_like(g.position)
        shift[after, 1] = JUMP_EAST_M
        self.gnss = dataclasses.replace(g, position=Wgs84().displace(g.position, shift))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._src, name)


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("gating") / "drive.h5"
    scn, text = sc.load("vehicle")
    sm.run(sm.prepare(scn, text, duration=160.0), path)
    return path


def test_a_gate_alone_locks_out_and_the_watchdog_stops_it(drive: Path) -> None:
    with open_dataset(drive) as src:
        r = run_eskf(_Jumped(src), load_config(None, {"gating.reanchor_after": 0}))  # type: ignore[arg-type]
    assert r.status == "failed" and "30 consecutive gnss_position" in r.reason
    inn = r.innovations["gnss_position"]
    # the process noise lets one fix in after 25 s, which does not bring it back
    after = inn["t"] > JUMP_T
    assert np.count_nonzero(~inn["accepted"][after]) >= 50
    assert r.counts["reanchors"] == {}


def test_reanchor_follows_the_aiding_and_runs_to_the_end(drive: Path) -> None:
    config = load_config(None)
    with open_dataset(drive) as src:
        r = run_eskf(_Jumped(src), config)  # type: ignore[arg-type]
        g = _Jumped(src).gnss
    assert r.ok, r.reason
    assert r.nav_t[-1] == pytest.approx(160.0, abs=0.02)
    # the first two fixes after the jump rejected, the third re-anchors: counted and logged
    assert r.counts["reanchors"] == {"gnss_position": 1}
    (entry,) = r.counts["reanchor_log"]
    first = g.t[g.t > JUMP_T][0]
    assert entry["t"] == first + 2.0 and entry["nis"] > 100.0
    assert entry["position_sigma_m"][1] > JUMP_EAST_M * 0.9
    assert r.counts["rejected"]["gnss_position"] == 2
    # afterwards every fix is accepted and the solution sits on the shifted fixes:
    # within 3 sigma of the fix (1.5 m) and the filter's own position sigma
    inn = r.innovations["gnss_position"]
    later = inn["t"] > entry["t"] + 5.0
    assert inn["accepted"][later].all()
    z = inn["residual"][later] / inn["sigma"][later]
    assert np.abs(z).max() < 4.0 and np.sqrt(np.mean(z**2)) < 1.5


def test_estimate_command_says_how_often_it_reanchored(
    drive: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = tmp_path / "jumped.h5"
    shutil.copyfile(drive, data)
    with h5py.File(data, "r+") as f:
        t = f["gnss"]["t"][...]
        pos = f["gnss"]["position"]
        shift = np.zeros(pos.shape)
        shift[t > JUMP_T, 1] = JUMP_EAST_M
        pos[...] = Wgs84().displace(pos[...], shift)
    assert main(["estimate", str(data), "-o", str(tmp_path / "r.h5")]) == 0
    out = capsys.readouterr().out
    assert "1 re-anchor to the aiding (first at t = 83.0 s to gnss_position" in out
    assert "2 measurements rejected by the gate" in out


def test_watchdog_lets_a_run_start_with_a_coarse_heading_but_not_a_coarse_tilt() -> None:
    cfg = load_config(None).watchdog  # 10 deg
    L = StateLayout()
    w = Watchdog(cfg, L, start_heading_sigma=13.3 * units.DEG)

    def P(tilt_deg: float, heading_deg: float) -> np.ndarray:
        out = np.eye(L.size) * 1e-6
        out[0, 0] = out[1, 1] = (tilt_deg * units.DEG) ** 2
        out[2, 2] = (heading_deg * units.DEG) ** 2
        return out

    w.covariance(1.0, P(1.8, 13.3))
    w.covariance(2.0, P(1.8, 19.9))  # under 1.5 times its start
    assert not w.failed
    w.covariance(3.0, P(1.8, 20.1))
    assert w.failed and "(heading)" in w.reason
    tilt = Watchdog(cfg, L, start_heading_sigma=13.3 * units.DEG)
    tilt.covariance(1.0, P(10.5, 5.0))
    assert tilt.failed and "(tilt)" in tilt.reason
