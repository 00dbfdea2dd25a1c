"""A rate log with a start-up gap and a mid-log gap, imported and integrated against its truth.

The vehicle turns at a constant yaw rate ``OMEGA`` on level ground in a flat frame
while its speed grows linearly, ``u(t) = U0 + ACCEL t`` (from ``t = 0``, the start
of the first sample's interval). In body axes its gyros read ``(0, 0, OMEGA)`` and
its accelerometers ``(ACCEL, OMEGA u, -g)``; the CSV rows hold the means over each
100 Hz interval, ``OMEGA u(t - h/2)`` for the lateral one, written to 17 digits.
Truth in closed form: yaw ``OMEGA t``, velocity ``u (cos, sin, 0)``, position the
integral of ``(U0 + ACCEL s) exp(i OMEGA s)``.

The log loses 1.9235 s after its first sample and 0.7467 s at 12 s. It is imported
(``flexobs import``), then navigated free inertial by the filter from the true
initial state, and compared with the truth at the end, 30 s later.

The bound. Both gyro and accelerometer rates are linear in time, so the mean of a
gap's two neighbouring rates is the true mean rate over the missing time, and a
bridge of ``g = round(gap / h) - 1`` whole steps adds no increment error beyond
the rotation of the lateral specific force inside the gap, ``OMEGA^2 ACCEL M^3 /
12`` m/s for a missing time ``M``. Rounding to whole steps makes the bridge span
``g h = M + delta``, ``|delta| <= h / 2`` (here 3.5 ms and 3.3 ms): the navigated
trajectory is the true one shifted by ``delta`` in time from the gap on, so the
heading is off by ``OMEGA |delta|``, the velocity by ``|dv/dt| |delta|`` and the
position by ``|v| |delta|`` plus the velocity error times the time left. The
gapless log of the same motion, navigated the same way, measures what the
mechanization itself adds, and the gap run must stay within that plus the bridging
bound. (Counting each gap's increments twice, as multiplying a rate by its whole
step does, puts 1.9 s of rotation and 19 m/s of velocity change into each of the
two samples around the first gap.)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexobs.datasets.h5io import open_dataset
from flexobs.datasets.importer import ImportOptions, import_logs
from flexobs.estimators.alignment import InitialState
from flexobs.estimators.config import load_config
from flexobs.estimators.eskf import run_eskf
from flexobs.models import units
from flexobs.models.rotations import quat_to_dcm

G = units.G0
H = 0.01
OMEGA = 0.05  # rad/s
U0, ACCEL = 8.0, 0.3  # m/s, m/s^2
T_END = 30.0
START_GAP, MID_GAP, MID_AT = 1.9235, 0.7467, 12.0


def truth(t: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Position (m, ned), velocity (m/s, ned) and yaw (rad) at ``t``."""
    u = U0 + ACCEL * t
    v = u * np.array([np.cos(OMEGA * t), np.sin(OMEGA * t), 0.0])
    io = 1j * OMEGA

    def antiderivative(s: float) -> complex:
        return complex(np.exp(io * s) * ((U0 + ACCEL * s) / io + ACCEL / OMEGA**2))

    z = antiderivative(t) - antiderivative(0.0)
    return np.array([z.real, z.imag, 0.0]), v, OMEGA * t


def log_times(gaps: bool) -> np.ndarray:
    t = H * np.arange(1, round(T_END / H) + 1)
    if not gaps:
        return t
    t = np.concatenate([t[:1], t[t > t[0] + START_GAP - 0.5 * H]])
    t[1:] += START_GAP - H * round(START_GAP / H)  # a gap of 192.35 steps
    cut = (t > MID_AT) & (t < MID_AT + MID_GAP - 0.5 * H)
    t = t[~cut]
    t[t > MID_AT] += MID_GAP - H * round(MID_GAP / H)  # 74.67 steps
    return t[t <= T_END]


def write_log(path: Path, t: np.ndarray) -> Path:
    n = t.shape[0]
    w = np.tile([0.0, 0.0, OMEGA], (n, 1))
    f = np.column_stack([np.full(n, ACCEL), OMEGA * (U0 + ACCEL * (t - 0.5 * H)), np.full(n, -G)])
    data = np.column_stack([t, w, f])
    header = "t,wx,wy,wz,ax,ay,az"
    np.savetxt(path, data, delimiter=",", header=header, comments="", fmt="%.17g")
    return path


def navigate(path: Path, out: Path) -> tuple[float, np.ndarray, np.ndarray, float, int]:
    """Import and navigate free inertial: last true time, position, velocity, yaw, bridged."""
    summary = import_logs(path, out, options=ImportOptions(gravity=G))
    assert summary.rate_hz == 100.0
    init = InitialState(
        0,
        0.0,
        np.zeros(3),
        np.array([U0, 0.0, 0.0]),
        np.array([0.0, 0.0, 0.0, 1.0]),
        np.full(3, 1e-5),
        np.full(3, 1e-3),
        np.full(3, 1e-2),
        "true",
    )
    with open_dataset(out) as src:
        t_last = float(src.read_imu(src.imu_count - 1).t[0])
        r = run_eskf(src, load_config(None, {}), initial=init)
    assert r.ok, r.reason
    C = quat_to_dcm(r.nav_q[-1])
    yaw = float(np.arctan2(C[1, 0], C[0, 0]))
    return t_last, r.nav_position[-1], r.nav_v[-1], yaw, int(r.counts["bridged_samples"])


def test_rate_log_with_gaps_integrates_to_its_truth(tmp_path: Path) -> None:
    errors = {}
    for gaps in (False, True):
        t = log_times(gaps)
        t_last, p, v, yaw, bridged = navigate(
            write_log(tmp_path / f"imu{gaps}.csv", t), tmp_path / f"run{gaps}.h5"
        )
        assert t_last == t[-1]
        p_true, v_true, yaw_true = truth(t_last)
        errors[gaps] = (
            float(np.linalg.norm(p - p_true)),
            float(np.linalg.norm(v - v_true)),
            abs(yaw - yaw_true),
        )
        if gaps:
            steps = np.diff(t)
            big = steps[steps > 1.5 * H]
            missing = big - H
            counts = np.rint(big / H) - 1
            assert bridged == int(counts.sum()) == 191 + 74
            delta = counts * H - missing  # the bridge's span minus the missing time
            ends = t[1:][steps > 1.5 * H]
    ep0, ev0, eyaw0 = errors[False]
    ep, ev, eyaw = errors[True]
    assert ep0 < 1e-4 and ev0 < 1e-5 and eyaw0 < 1e-12  # the mechanization alone
    u_max = U0 + ACCEL * T_END
    vdot = np.hypot(ACCEL, OMEGA * u_max)
    rotation = OMEGA**2 * ACCEL * missing**3 / 12
    # the constant yaw rate is bridged exactly: the heading lags by OMEGA times the net shift
    assert eyaw == pytest.approx(OMEGA * abs(delta.sum()), abs=eyaw0 + 1e-9)
    v_bound = vdot * np.abs(delta).sum() + rotation.sum()
    p_bound = (
        u_max * np.abs(delta).sum() + ((vdot * np.abs(delta) + rotation) * (T_END - ends)).sum()
    )
    assert ev <= ev0 + v_bound
    assert ep <= ep0 + p_bound
    # what the bound allows: 7 mm/s and 27 cm after 300 m, of which the run shows 0.7 mm/s
    # and 2 cm (the two shifts nearly cancel)
    assert v_bound < 0.01 and p_bound < 0.3
