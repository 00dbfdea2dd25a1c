"""Mission profiles: smooth segments, consistent rates, coordinated turns."""

from __future__ import annotations

import numpy as np
import pytest

from flexobs.datasets.mission import Mission, Segment
from flexobs.models import units
from flexobs.models.rotations import skew

DEG = np.pi / 180


def _mission() -> Mission:
    return Mission(
        (
            Segment(20.0, 30.0, 0.2, phase="taxi"),
            Segment(40.0, 120.0, 0.8, 0.08, 0.05, True, "climb"),
            Segment(30.0, 150.0, -1.2, 0.0, 0.03, True, "cruise"),
        ),
        heading=0.3,
    )


def _cd(f, t: np.ndarray, h: float = 1e-4) -> np.ndarray:  # type: ignore[no-untyped-def]
    return (f(t - 2 * h) - 8 * f(t - h) + 8 * f(t + h) - f(t + 2 * h)) / (12 * h)


def test_rates_are_the_derivatives_of_the_state() -> None:
    m = _mission()
    t = np.linspace(0.5, 89.5, 97)
    s = m.state(t)
    assert np.abs(_cd(lambda x: m.state(x).v_n, t) - s.a_n).max() < 1e-8
    C_dot = _cd(lambda x: m.state(x).C_nv, t)
    assert np.abs(C_dot - s.C_nv @ skew(s.w_nv_v)).max() < 1e-9
    assert np.abs(_cd(lambda x: m.state(x).w_nv_v, t) - s.w_nv_v_dot).max() < 1e-8


def test_smooth_across_segment_boundaries() -> None:
    """Acceleration, body rate and its derivative are continuous where segments meet."""
    m = _mission()
    for tb in (20.0, 60.0):
        a, b = m.state(np.array([tb - 1e-9])), m.state(np.array([tb + 1e-9]))
        for name in ("v_n", "a_n", "w_nv_v", "w_nv_v_dot"):
            assert np.abs(getattr(a, name) - getattr(b, name)).max() < 1e-6, (tb, name)


def test_end_values_and_coordinated_turn() -> None:
    m = _mission()
    end = m.state(np.array([20.0, 60.0, 90.0, 200.0]))
    speed = np.linalg.norm(end.v_n, axis=1)
    assert speed == pytest.approx([30.0, 120.0, 150.0, 150.0], rel=1e-12)
    assert end.euler[1, 2] == pytest.approx(0.3 + 0.2 + 0.8, rel=1e-12)
    assert end.euler[1, 1] == pytest.approx(0.08 + 0.05, rel=1e-12)  # pitch = gamma + alpha
    mid = m.state(np.array([75.0]))
    V = np.linalg.norm(mid.v_n[0])
    psi_dot = (
        m.state(np.array([75.0 + 1e-5])).euler[0, 2] - m.state(np.array([75.0 - 1e-5])).euler[0, 2]
    ) / 2e-5
    assert np.tan(mid.euler[0, 0]) == pytest.approx(V * psi_dot / units.G0, rel=1e-6)
    taxi = m.state(np.array([10.0]))
    assert taxi.euler[0, 0] == 0.0  # no bank on the ground


def test_bad_missions() -> None:
    with pytest.raises(ValueError, match="at least one"):
        Mission(())
    with pytest.raises(ValueError, match="positive"):
        Mission((Segment(0.0, 10.0),))
