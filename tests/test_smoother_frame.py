r"""The WGS-84 couplings of the smoother's IMU factors, against derivatives and the mechanization.

An IMU factor holds GTSAM's navigation-frame rate and gravity at the nominal
state of its interval (``estimators/smoother/graph.py``); how they change
with the state's departure from the nominal enters the effective bias as
``H [dr; dv]`` (:func:`~flexobs.estimators.smoother.graph.frame_bias_gain`):
the transport-rate coupling of velocity into attitude (Schuler's), the
Coriolis and transport terms of the velocity, the latitude dependence of
the Earth and transport rates and the change of gravity with position.

- The partial derivatives (:func:`frame_jacobians`) against central
  differences of the Earth model's own rates and gravity
  (``models/earth.py``): within 1e-6 relative.
- An interval of ``shaker-sine-dwell`` (37.5 deg, 0.1-s keyframes) started
  from a departed state (300 m north, 200 m west, 40 m down, 0.4/-0.3/0.1
  m/s): GTSAM's prediction with the effective bias ``H [dr; dv]`` follows
  the filter's mechanization from that state. Without ``H`` the attitude is
  off by 7.4e-9 rad and the vertical velocity by 1.25e-5 m/s (gravity's
  gradient), measured; with it by 3.3e-13 rad and 9.3e-8 m/s. Asserted: the
  attitude mismatch falls a thousand times, the vertical velocity's thirty.
- The linear factor over more than three keys (the bias factors that carry
  ``H``) is the sum it stands for.
"""

from __future__ import annotations

from pathlib import Path

import gtsam
import numpy as np
import pytest

from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.datasets.h5io import open_dataset
from flexobs.estimators.config import load_config
from flexobs.estimators.smoother.graph import (
    Preintegrator,
    frame_jacobians,
    linear_factor,
    make_chart,
    mechanize,
)
from flexobs.estimators.smoother.inputs import prepare
from flexobs.models import earth as E
from flexobs.models.rotations import quat_to_dcm


def _numerical(lat: float, h: float, v: np.ndarray) -> list[np.ndarray]:
    """Central differences of the frame rate and the force GTSAM's form leaves out."""
    R_N = float(E.radii(lat)[0])
    w0 = E.earth_rate_n(lat) + E.transport_rate_n(lat, h, v)

    def at(dr: np.ndarray, dv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        la, hh, vv = lat + dr[0] / (R_N + h), h - dr[2], v + dv
        w_ie, w_en = E.earth_rate_n(la), E.transport_rate_n(la, hh, vv)
        a = -np.cross(2.0 * w_ie + w_en, vv) + E.gravity_n(la, hh)
        return w_ie + w_en, a + 2.0 * np.cross(w0, vv)

    out = []
    for step, by_r in ((1.0, True), (1e-3, False)):
        Jw, Ja = np.zeros((3, 3)), np.zeros((3, 3))
        for c in range(3):
            d, z = np.zeros(3), np.zeros(3)
            d[c] = step
            plus = at(d, z) if by_r else at(z, d)
            minus = at(-d, z) if by_r else at(z, -d)
            Jw[:, c] = (plus[0] - minus[0]) / (2.0 * step)
            Ja[:, c] = (plus[1] - minus[1]) / (2.0 * step)
        out += [Jw, Ja]
    W_r, A_r, W_v, A_v = out
    return [W_r, W_v, A_r, A_v]


@pytest.mark.parametrize(
    ("lat_deg", "h", "v"),
    [(40.0, 3000.0, (180.0, -90.0, 3.0)), (-20.0, 11000.0, (-60.0, 230.0, -8.0))],
)
def test_frame_jacobians_match_numerical_derivatives(
    lat_deg: float, h: float, v: tuple[float, float, float]
) -> None:
    lat, vel = np.radians(lat_deg), np.asarray(v)
    for analytic, numeric in zip(
        frame_jacobians(lat, h, vel), _numerical(lat, h, vel), strict=True
    ):
        scale = np.abs(numeric).max()
        assert np.abs(analytic - numeric).max() <= 1e-6 * scale


def test_linear_factor_over_many_keys_is_the_sum() -> None:
    rng = np.random.default_rng(np.random.SeedSequence(5))
    for n in (4, 7):
        keys = [int(gtsam.symbol("a", i)) for i in range(n)]
        A = [rng.standard_normal((6, 3 + 3 * (i % 2))) for i in range(n)]
        sigma = 0.1 + np.abs(rng.standard_normal(6))
        jf = linear_factor(list(zip(keys, A, strict=True)), sigma)
        for _ in range(3):
            x = gtsam.VectorValues()
            xs = [rng.standard_normal(a.shape[1]) for a in A]
            for k, xi in zip(keys, xs, strict=True):
                x.insert(k, xi)
            r = sum(a @ xi for a, xi in zip(A, xs, strict=True)) / sigma
            assert jf.error(x) == pytest.approx(0.5 * float(r @ r), rel=1e-9)


def test_departed_start_follows_the_mechanization(tmp_path: Path) -> None:
    scn, text = sc.load("shaker-sine-dwell", {"imu.rate_hz": 1000.0})
    path = tmp_path / "shaker.h5"
    sm.run(sm.prepare(scn, text, duration=20.0), path)
    config = load_config(None, {"filter.states": []})
    with open_dataset(path) as src:
        inp = prepare(src, config)
    assert inp.frame == "wgs84"
    chart = make_chart(inp)
    pre = Preintegrator(inp, chart, inp.model.arw, inp.model.vrw, 0.0, 0.0)
    dr, dv = np.array([300.0, -200.0, 40.0]), np.array([0.4, -0.3, 0.1])
    for e in (3, inp.keyframes.size - 3):
        iv = pre.interval(e)
        k0, k1 = int(inp.keyframes[e]), int(inp.keyframes[e + 1])
        start = np.concatenate([pre.earth.displace(chart.position[e], dr), chart.v[e] + dv])
        start = np.concatenate([start, inp.nominal[k0, 6:10]])
        previous = inp.nominal[k0 - 1, 3:6] + dv
        sl = slice(k0, k1)
        end = mechanize(inp, start, previous, inp.phi[sl], inp.dv_b[sl], inp.dp_b[sl])[-1]
        state = gtsam.NavState(gtsam.Rot3(chart.C[e]), chart.p[e] + dr, chart.v[e] + dv)
        mismatch = []
        for bias in (np.zeros(6), iv.frame @ np.concatenate([dr, dv])):
            pred = iv.pim.predict(state, gtsam.imuBias.ConstantBias(bias[0:3], bias[3:6]))
            rot = gtsam.Rot3.Logmap(pred.attitude().between(gtsam.Rot3(quat_to_dcm(end[6:10]))))
            mismatch.append((np.abs(rot).max(), abs(end[5] - pred.velocity()[2])))
        (rot0, vd0), (rot1, vd1) = mismatch
        assert rot0 > 1e-9 and vd0 > 1e-5  # the couplings are there to be matched
        assert rot1 < 1e-3 * rot0
        assert vd1 < vd0 / 30.0
