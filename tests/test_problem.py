"""The estimators' front end: the kHz stage, gap bridging and the aiding schedule.

A short lab data set (shaker-sine-dwell, 30 s at 1 kHz, seed of the scenario)
and a static log with a 0.5 s gap, both built here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.datasets.data import DatasetInfo, ImuChunk
from flexobs.datasets.h5io import open_dataset
from flexobs.estimators.alignment import InitialState
from flexobs.estimators.compensation import SensorEstimates
from flexobs.estimators.config import load_config
from flexobs.estimators.problem import Aiding, observation, prepare
from flexobs.models import units
from flexobs.models.strapdown import navigation_increments


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("problem") / "lab.h5"
    scn, text = sc.load("shaker-sine-dwell", {"imu.rate_hz": 1000})
    sm.run(sm.prepare(scn, text, duration=30.0), path)
    return path


def _estimates() -> SensorEstimates:
    est = SensorEstimates(
        gyro_bias=np.array([0.01, -0.02, 0.015]) * units.DEG_PER_HR,
        accel_bias=np.array([50.0, -30.0, 80.0]) * units.MICRO_G,
        gyro_scale_factor=np.array([3.0, -2.0, 1.0]) * units.PPM,
    )
    est.beta[0, 1] = 0.4 * units.ARCSEC_PER_G
    est.beta[2, 0] = -0.7 * units.ARCSEC_PER_G
    return est


def test_stage_in_runs_of_any_length_equals_one_pass(lab: Path) -> None:
    """The previous-sample terms carry over between calls: runs of 1, 7, 30, ... intervals
    give the same increments as one call over all of them, to the last bit."""
    config = load_config(None, {"filter.coning": "one-plus-previous"})
    est = _estimates()
    with open_dataset(lab) as src:
        p = prepare(src, config)
        m = 200
        whole = p.stage().next(m, est)
        stage = p.stage()
        parts = [stage.next(k, est) for k in (1, 7, 30, 62, 100)]
    assert [q.first for q in parts] == [1, 2, 9, 39, 101]
    for name in ("phi", "dv_b", "dp_b"):
        joined = np.concatenate([getattr(q.increments, name) for q in parts])
        assert np.array_equal(joined, getattr(whole.increments, name)), name
    assert np.array_equal(np.concatenate([q.regressor for q in parts]), whole.regressor)


def test_stage_applies_the_estimates_before_the_coning_correction(lab: Path) -> None:
    """Independently: invert the sensor model by hand over the first 50 intervals (the
    accelerometers' size effect with the grade's lever arms included), then the
    strapdown module's increments; and the regressor as the sum of ``dv * dtheta / h``
    of the sensed samples (eq. 26), the rectification regressor as that of ``dv^2 / h``."""
    config = load_config(None, {})
    est = _estimates()
    with open_dataset(lab) as src:
        p = prepare(src, config)
        iv = p.stage().next(50, est)
        N, h = p.timing.samples, p.timing.h
        raw = src.read_imu(p.initial.index, p.initial.index + 50 * N)
    B = est.beta
    d = (raw.dtheta - est.gyro_bias * h) / (1.0 + est.gyro_scale_factor)
    d -= (raw.dv * raw.dtheta / h) @ B
    u = raw.dv - est.accel_bias * h
    psi = np.add.reduceat(u * u / h, np.arange(0, 50 * N, N), axis=0)
    # the size effect of the grade's lever arms, sample by sample from the rates
    R = src.info.sensor_model.accel.lever_arms()
    w = d / h
    for k in range(u.shape[0]):
        # the rates at the sample's ends extrapolated from the means of it and the two before
        dw = 1.5 * w[k] - 2.0 * w[max(k - 1, 0)] + 0.5 * w[max(k - 2, 0)]
        for j in range(3):
            centripetal = (w[k, j] * (w[k] @ R[j]) - (w[k] @ w[k]) * R[j, j]) * h
            u[k, j] -= np.cross(dw, R[j])[j] + centripetal
    ref = navigation_increments(d, u, N, None, algorithm=config.filter.coning)
    np.testing.assert_allclose(iv.increments.phi, ref.phi, rtol=0, atol=1e-16)
    np.testing.assert_allclose(iv.increments.dv_b, ref.dv_b, rtol=0, atol=1e-14)
    np.testing.assert_allclose(iv.increments.dp_b, ref.dp_b * h, rtol=0, atol=1e-16)
    reg = np.add.reduceat(raw.dv * raw.dtheta / h, np.arange(0, 50 * N, N), axis=0)
    np.testing.assert_allclose(iv.regressor, reg, rtol=1e-13)
    assert iv.rectification is not None
    np.testing.assert_allclose(iv.rectification[:, :3], psi, rtol=1e-13)
    assert np.all(iv.bridged == 0)


def test_fixed_estimates_pass_covers_every_step_once(lab: Path) -> None:
    with open_dataset(lab) as src:
        p = prepare(src, load_config(None, {}))
        runs = list(p.intervals(SensorEstimates(), chunk=700))
    assert sum(r.count for r in runs) == p.steps
    assert [r.first for r in runs] == list(range(1, p.steps + 1, 700))
    assert p.nav_times()[-1] == pytest.approx(p.t0 + p.steps * p.timing.T)


def test_schedule_applies_each_measurement_at_the_step_before_it(lab: Path) -> None:
    """Step ``k`` ends at ``t0 + k T``; a measurement at ``t`` waits for the last step
    ending at or before ``t``; outages withhold what falls inside them."""
    config = load_config(None, {"aiding.outages_s": [[10.0, 12.0]]})
    with open_dataset(lab) as src:
        p = prepare(src, config)
        T, t0 = p.timing.T, p.t0
        seen = 0
        for k, a in p.schedule.all():
            assert t0 + k * T <= a.t + 1e-9 < t0 + (k + 1) * T
            assert not 10.0 <= a.t <= 12.0
            seen += 1
        fp = src.fixed_position
        assert fp is not None
        inside = int(np.count_nonzero((fp.t >= 10.0) & (fp.t <= 12.0)))
        assert inside >= 20  # 10 Hz
        assert p.schedule.withheld_by_outages["fixed_position"] == inside
        assert set(p.schedule.due) <= set(p.epochs)
        assert p.epochs[-1] == p.steps
    assert seen == sum(len(v) for v in p.schedule.due.values())


class _Static:
    """An in-memory static flat-frame log at 200 Hz with samples 30.0 ... 30.5 s missing."""

    def __init__(self) -> None:
        h = 1.0 / 200.0
        t = h * np.arange(1, 12001)
        keep = (t < 30.0) | (t >= 30.5)
        rng = np.random.default_rng(3)
        self.t = t[keep]
        self.dtheta = rng.normal(0.0, 1e-7, (t.size, 3))[keep]
        self.dv = (np.array([0.0, 0.0, -9.80665]) * h + rng.normal(0.0, 1e-6, (t.size, 3)))[keep]
        i = int(np.argmax(np.diff(self.t) > 1.5 * h)) + 1
        self.gaps = [(i, float(self.t[i - 1]), float(self.t[i]))]
        self.info = DatasetInfo("flat", 200.0, gravity=9.80665)
        self.imu_count = int(self.t.size)
        self.gnss = self.attitude_reference = self.zero_velocity = None
        self.fixed_position = self.truth = None

    def read_imu(self, start: int = 0, stop: int | None = None) -> ImuChunk:
        s = slice(start, stop)
        return ImuChunk(self.t[s], self.dtheta[s], self.dv[s])


def test_a_gap_is_bridged_by_the_mean_of_its_neighbours_and_counted() -> None:
    src = _Static()
    init = InitialState(
        0, 0.0, np.zeros(3), np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]),
        np.full(3, 1e-4), np.full(3, 0.01), np.full(3, 0.5), "known",
    )  # fmt: skip
    sets = {"noise.gyro_bias_deg_per_hr": 0.01, "noise.accel_bias_micro_g": 50.0}
    p = prepare(src, load_config(None, sets), initial=init)
    # 12000 sample slots, 100 of them bridged
    assert p.steps == 6000
    stage = p.stage()
    iv = stage.next(p.steps, SensorEstimates())
    assert stage.gaps == 1 and stage.bridged_samples == 100
    # intervals of 2 samples; the gap fills slots 5999 ... 6098, i.e. intervals 2999 ... 3049
    assert np.flatnonzero(iv.bridged).tolist() == list(range(2999, 3050))
    assert iv.bridged[2999] == 1 and iv.bridged[3049] == 1
    assert iv.bridged.sum() == 100
    i = src.gaps[0][0]
    mean_dv = 0.5 * (src.dv[i - 1] + src.dv[i])
    # two equal samples, rotating by 1e-7 rad: the sculling terms are below 1e-8 m/s
    np.testing.assert_allclose(iv.increments.dv_b[3000], 2 * mean_dv, rtol=0, atol=1e-8)


@pytest.mark.parametrize("shape", ["(m,)", "(m, 3)"])
def test_observations_give_three_sigmas_whatever_the_stored_shape(lab: Path, shape: str) -> None:
    """Zero-velocity and fixed-position sigmas may be stored per row or per row and axis."""
    from flexobs.datasets.data import FixedPositionStream, ZeroVelocityStream

    with open_dataset(lab) as src:
        zv, fp = src.zero_velocity, src.fixed_position
        assert zv is not None and fp is not None
        axes = np.array([1.0, 2.0, 4.0])
        if shape == "(m, 3)":
            zs, fs = zv.sigma[:, None] * axes, fp.sigma[:, None] * axes
        else:
            zs, fs = zv.sigma, fp.sigma
        stub = type("S", (), {})()
        stub.zero_velocity = ZeroVelocityStream(zv.t, zs)
        stub.fixed_position = FixedPositionStream(fp.t, fp.position, fs)
        z = observation(stub, Aiding(float(zv.t[3]), "zero_velocity", 3))
        f = observation(stub, Aiding(float(fp.t[5]), "fixed_position", 5))
    want = axes if shape == "(m, 3)" else np.ones(3)
    np.testing.assert_array_equal(z.sigma, zv.sigma[3] * want)
    np.testing.assert_array_equal(f.sigma, fp.sigma[5] * want)
    np.testing.assert_array_equal(z.value, np.zeros(3))
    np.testing.assert_array_equal(f.value, fp.position[5])
