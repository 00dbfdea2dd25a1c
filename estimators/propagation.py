"""One stretch of navigation intervals through the compiled loop: states, transition, noise.

The Python face of :func:`flexobs.estimators._kernel.advance_stretch`, shared
by the filter and by the tests that hold it to finite differences and Monte
Carlo runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flexobs.estimators import _kernel
from flexobs.estimators.problem import Intervals
from flexobs.estimators.state import NAV, NAV_ERROR, NAV_ERROR_SIZE, NAV_SOLUTION_SIZE, StateLayout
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
    "accel_g2_sensitivity",
    "accel_cross_coupling",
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
    """Add the navigation part of an error state to ``nav`` (in place, shape (NAV_SIZE,)).

    The error convention of :mod:`flexobs.estimators.state`:
    ``C = exp([dth x]) C_hat``, ``v = v_hat + dv``, ``p = p_hat (+) dr``. The
    previous epoch's velocity moves with the velocity, so the mid-interval
    extrapolation sees no jump.
    """
    dth, dv, dr = _nav_error(dx)
    q = quat_multiply(rotvec_to_quat(dth), nav[NAV.quaternion])
    nav[NAV.quaternion] = q / np.linalg.norm(q)
    nav[NAV.velocity] += dv
    nav[NAV.previous_velocity] += dv
    nav[NAV.position] = earth.displace(nav[NAV.position], dr)


def _nav_error(dx: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Attitude, velocity and position errors of a state vector (every layout starts so)."""
    return dx[NAV_ERROR["attitude"]], dx[NAV_ERROR["velocity"]], dx[NAV_ERROR["position"]]


@dataclass(frozen=True)
class Stretch:
    """What a stretch of ``m`` navigation intervals produced."""

    nav: FloatArray
    """Position, velocity, quaternion after each interval, shape (m, NAV_SOLUTION_SIZE),
    columns as :data:`~flexobs.estimators.state.NAV`."""
    sigma: FloatArray
    """1-sigma of attitude, velocity and position errors after each interval, shape
    (m, NAV_ERROR_SIZE)."""
    Phi: FloatArray
    """Error transition over the stretch, (n, n)."""
    Q: FloatArray
    """Process noise accumulated over the stretch, (n, n)."""


def propagate_stretch(
    *,
    flat: bool,
    gravity: float,
    T: float,
    nav: FloatArray,
    intervals: Intervals,
    noise: FloatArray,
    q_sensor: FloatArray,
    layout: StateLayout,
    P0: FloatArray,
    decay: FloatArray | None = None,
) -> Stretch:
    """Advance ``nav`` (in place, shape (NAV_SIZE,), see the kernel) over ``intervals``.

    ``decay`` (layout.sensor_size,) is the per-step transition of each sensor
    state (``exp(-T/tau)`` for Gauss-Markov states; default 1: constants and
    random walks).
    """
    m = intervals.count
    n, ne, ns = layout.size, NAV_ERROR_SIZE, layout.sensor_size
    nv, sv = layout.navigation, layout.sensors
    d = np.ones(ns) if decay is None else np.ascontiguousarray(decay, dtype=float)
    X, Y, dacc = np.eye(ne), np.zeros((ne, ns)), np.ones(ns)
    Qnn, Qns, qss = np.zeros((ne, ne)), np.zeros((ne, ns)), np.zeros(ns)
    out_nav, out_sig = np.empty((m, NAV_SOLUTION_SIZE)), np.empty((m, ne))
    inc = intervals.increments
    _kernel.advance_stretch(
        flat, gravity, T, nav, inc.phi, inc.dv_b, inc.dp_b, intervals.regressors(),
        intervals.bridged, noise, q_sensor, d, layout_vector(layout), X, Y, dacc, Qnn, Qns,
        qss, P0, out_nav, out_sig,
    )  # fmt: skip
    Phi = np.eye(n)
    Phi[nv, nv], Phi[nv, sv], Phi[sv, sv] = X, Y, np.diag(dacc)
    Q = np.zeros((n, n))
    Q[nv, nv], Q[nv, sv], Q[sv, nv] = Qnn, Qns, Qns.T
    Q[sv, sv] = np.diag(qss)
    return Stretch(out_nav, out_sig, Phi, Q)
