r"""Rauch-Tung-Striebel smoothing of a closed-loop error-state filter run.

The filter resets its error state to zero after every epoch, so the smoother
works on errors relative to the filter's own solution. At epoch ``k`` the
filtered error about the corrected (posterior) solution has mean zero and
covariance ``P+_k``; the prediction to ``k+1`` has mean zero about the
predicted solution, which the update then moved by ``dx_{k+1}``. With the
smoothed error ``s_{k+1}`` about the corrected solution at ``k+1``, the one
about the predicted solution is ``s_{k+1} + dx_{k+1}`` (to first order), and

.. math::
    G_k &= P^+_k \Phi_{k+1}^T (P^-_{k+1})^{-1} \\
    s_k &= G_k\,(s_{k+1} + dx_{k+1}) \\
    P^s_k &= P^+_k + G_k (P^s_{k+1} - P^-_{k+1}) G_k^T,

the RTS recursion with the filter's own transitions and noise
(``Phi_{k+1}``, and ``Q`` inside ``P^-_{k+1}``). The smoothed solution is the
filter's corrected solution at each epoch with ``s_k`` applied.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from flexobs.estimators.eskf import EskfResult
from flexobs.models.earth import FlatEarth, Wgs84
from flexobs.models.rotations import quat_multiply, rotvec_to_quat

FloatArray = NDArray[np.float64]


def rts_smooth(result: EskfResult) -> dict[str, FloatArray]:
    """Smooth a filter run at its epochs; also stored as ``result.smoothed``.

    Returns
    -------
    dict
        ``t`` (K,), ``position`` (K, 3), ``v_n`` (K, 3), ``q_nb`` (K, 4),
        ``params`` (K, layout.sensor_size) smoothed sensor estimates, ``dx`` (K, n) the
        smoothed errors about the filter's solution, ``sigma`` (K, n) and ``P``
        (K, n, n) the smoothed covariance.
    """
    r = result
    K, n = r.epoch_dx.shape
    # the recursion runs on the state's covariance: the recorded ones hold the bounded
    # attitude error of pulse quantization as well, which no transition carries
    att = r.layout.slice("attitude")
    quant = np.zeros((n, n))
    quant[att, att] = r.attitude_output_variance * np.eye(3)
    s = np.zeros((K, n))
    Ps = np.empty((K, n, n))
    Ps[K - 1] = r.P_post[K - 1] - quant
    for k in range(K - 2, -1, -1):
        Pp = r.P_prior[k + 1] - quant
        P_post = r.P_post[k] - quant
        # G = P+ Phi^T Pp^-1, as the solve of Pp G^T = Phi P+ (LAPACK's gesv: its
        # triangular solves with many right-hand sides (potrs) stall on a busy machine
        # by a factor of 30 at these sizes, threads waiting for cores)
        G = np.linalg.solve(Pp, r.Phi[k + 1] @ P_post).T
        s[k] = G @ (s[k + 1] + r.epoch_dx[k + 1])
        Ps[k] = P_post + G @ (Ps[k + 1] - Pp) @ G.T
        Ps[k] = 0.5 * (Ps[k] + Ps[k].T)
    Ps += quant
    L = r.layout
    idx = r.epoch_index - 1
    earth = FlatEarth() if r.frame == "flat" else Wgs84()
    q = quat_multiply(rotvec_to_quat(s[:, L.slice("attitude")]), r.nav_q[idx])
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    out = {
        "t": r.epoch_t.copy(),
        "position": earth.displace(r.nav_position[idx], s[:, L.slice("position")]),
        "v_n": r.nav_v[idx] + s[:, L.slice("velocity")],
        "q_nb": q,
        "params": r.epoch_params + s[:, L.sensors],
        "dx": s,
        "sigma": np.sqrt(np.maximum(np.diagonal(Ps, axis1=1, axis2=2), 0.0)),
        "P": Ps,
    }
    r.smoothed = out
    return out
