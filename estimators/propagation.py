"""One stretch of navigation intervals through the compiled loop: states, transition, noise.

The Python face of :func:`flexobs.estimators._kernel.propagate`, shared by
the filter and by the tests that hold it to finite differences and Monte
Carlo runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flexobs.estimators import _kernel
from flexobs.estimators.imu_model import Compensated
from flexobs.estimators.state import StateLayout
from flexobs.models.earth import EarthModel
from flexobs.models.rotations import quat_multiply, rotvec_to_quat

FloatArray = NDArray[np.float64]

_SENSOR_BLOCKS = (
    "gyro_bias",
    "accel_bias",
    "beta",
    "gyro_scale_factor",
    "accel_scale_factor",
    "gyro_g_sensitivity",
    "gyro_misalignment",
    "accel_misalignment",
    "gyro_bias_gm",
    "accel_bias_gm",
)


def layout_vector(layout: StateLayout) -> NDArray[np.int64]:
    """Start index of each sensor block the compiled loop knows, -1 when not carried."""
    return np.array([layout.start(b) for b in _SENSOR_BLOCKS], dtype=np.int64)


def noise_vector(
    arw: float, vrw: float, h: float, gap_rate: float = 0.0, gap_accel: float = 0.0
) -> FloatArray:
    """The compiled loop's noise vector: ARW, VRW, gap rate and acceleration sigmas (SI), h."""
    out = np.zeros(5)
    out[_kernel.N_ARW2] = arw**2
    out[_kernel.N_VRW2] = vrw**2
    out[_kernel.N_GAP_RATE2] = gap_rate**2
    out[_kernel.N_GAP_ACCEL2] = gap_accel**2
    out[_kernel.N_H] = h
    return out


def correct_nav(nav: FloatArray, dx: FloatArray, earth: EarthModel) -> None:
    """Add the navigation part of an error state to ``nav`` (in place, shape (14,)).

    The error convention of :mod:`flexobs.estimators.state`:
    ``C = exp([dth x]) C_hat``, ``v = v_hat + dv``, ``p = p_hat (+) dr``. The
    previous epoch's velocity moves with the velocity, so the mid-interval
    extrapolation sees no jump.
    """
    q = quat_multiply(rotvec_to_quat(dx[0:3]), nav[6:10])
    nav[6:10] = q / np.linalg.norm(q)
    nav[3:6] += dx[3:6]
    nav[10:13] += dx[3:6]
    nav[0:3] = earth.displace(nav[0:3], dx[6:9])


@dataclass(frozen=True)
class Stretch:
    """What a stretch of ``m`` navigation intervals produced."""

    nav: FloatArray
    """Position, velocity, quaternion after each interval, shape (m, 10)."""
    sigma: FloatArray
    """1-sigma of attitude, velocity and position errors after each interval, shape (m, 9)."""
    Phi: FloatArray
    """Error transition over the stretch, (n, n)."""
    Q: FloatArray
    """Process noise accumulated over the stretch, (n, n)."""


def propagate(
    *,
    flat: bool,
    gravity: float,
    T: float,
    nav: FloatArray,
    c: Compensated,
    gap: FloatArray,
    noise: FloatArray,
    q_sensor: FloatArray,
    layout: StateLayout,
    P0: FloatArray,
    decay: FloatArray | None = None,
) -> Stretch:
    """Advance ``nav`` (in place, shape (14,), see the kernel) over the stretch ``c``.

    ``decay`` (n - 9,) is the per-step transition of each sensor state
    (``exp(-T/tau)`` for Gauss-Markov states; default 1, constants and random walks).
    """
    m = c.regressor.shape[0]
    n = layout.size
    ns = n - 9
    d = np.ones(ns) if decay is None else np.ascontiguousarray(decay, dtype=float)
    X, Y, dacc = np.eye(9), np.zeros((9, ns)), np.ones(ns)
    Qnn, Qns, qss = np.zeros((9, 9)), np.zeros((9, ns)), np.zeros(ns)
    out_nav, out_sig = np.empty((m, 10)), np.empty((m, 9))
    inc = c.increments
    _kernel.propagate(
        flat, gravity, T, nav, inc.phi, inc.dv_b, inc.dp_b, c.regressor, gap, noise,
        q_sensor, d, layout_vector(layout), X, Y, dacc, Qnn, Qns, qss, P0, out_nav, out_sig,
    )  # fmt: skip
    Phi = np.eye(n)
    Phi[:9, :9], Phi[:9, 9:] = X, Y
    Phi[9:, 9:] = np.diag(dacc)
    Q = np.zeros((n, n))
    Q[:9, :9], Q[:9, 9:], Q[9:, :9] = Qnn, Qns, Qns.T
    Q[9:, 9:] = np.diag(qss)
    return Stretch(out_nav, out_sig, Phi, Q)
