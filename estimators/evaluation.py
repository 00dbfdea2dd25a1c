"""Errors of a solution against truth, consistency statistics and the reported parameters.

Errors use the filter's convention (:mod:`flexobs.estimators.state`): truth
minus estimate, the attitude error ``dth`` with ``C_true = exp([dth x]) C_est``
in navigation axes, positions in north-east-down metres from the estimate to
the truth.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flexobs.datasets.data import Truth
from flexobs.estimators.state import OFF_DIAGONAL, StateLayout
from flexobs.models import units
from flexobs.models.earth import FlatEarth, Wgs84
from flexobs.models.flexure import BETA_NAMES
from flexobs.models.rotations import dcm_to_rotvec, quat_to_dcm

FloatArray = NDArray[np.float64]


def truth_at(truth: Truth, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Truth interpolated to ``t`` (linear; normalized linear for quaternions).

    Returns ``ok`` (bool mask of the times inside the truth span), position,
    velocity and quaternion at ``t[ok]``.
    """
    t = np.asarray(t, dtype=float)
    ok = (t >= truth.t[0]) & (t <= truth.t[-1])
    tt = t[ok]
    j = np.clip(np.searchsorted(truth.t, tt, side="right") - 1, 0, truth.t.size - 2)
    w = ((tt - truth.t[j]) / (truth.t[j + 1] - truth.t[j]))[:, None]
    pos = truth.position[j] * (1 - w) + truth.position[j + 1] * w
    vel = truth.velocity_n[j] * (1 - w) + truth.velocity_n[j + 1] * w
    q0, q1 = truth.q_nb[j], truth.q_nb[j + 1]
    q1 = np.where(np.sum(q0 * q1, axis=1, keepdims=True) < 0, -q1, q1)
    q = q0 * (1 - w) + q1 * w
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return ok, pos, vel, q


def _common(
    truth_t: FloatArray, t: FloatArray, tol: float = 1e-6
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Indices into ``t`` and ``truth_t`` of the times both hold (within ``tol``)."""
    j = np.clip(np.searchsorted(truth_t, t), 1, truth_t.size - 1)
    j = np.where(np.abs(truth_t[j - 1] - t) < np.abs(truth_t[j] - t), j - 1, j)
    hit = np.abs(truth_t[j] - t) <= tol
    return np.flatnonzero(hit), j[hit]


def errors(
    frame: str, truth: Truth, t: FloatArray, position: FloatArray, v_n: FloatArray, q_nb: FloatArray
) -> dict[str, NDArray[Any]]:
    """Attitude (rad), velocity (m/s) and position (m) errors at the times truth covers.

    At the solution times that are also truth times, where there are any (the
    usual case: truth at the navigation rate or a divisor of it); otherwise
    truth is interpolated, which is only as good as the truth rate against the
    vibration.

    Returns ``t``, ``index`` (into the inputs), ``attitude``, ``velocity``, ``position``.
    """
    t = np.asarray(t, dtype=float)
    idx, j = _common(truth.t, t)
    if idx.size:
        p_t, v_t, q_t = truth.position[j], truth.velocity_n[j], truth.q_nb[j]
    else:
        ok, p_t, v_t, q_t = truth_at(truth, t)
        idx = np.flatnonzero(ok)
    C_t, C_e = quat_to_dcm(q_t), quat_to_dcm(q_nb[idx])
    att = dcm_to_rotvec(C_t @ np.transpose(C_e, (0, 2, 1)))
    earth = FlatEarth() if frame == "flat" else Wgs84()
    return {
        "t": np.asarray(t)[idx],
        "index": idx,
        "attitude": att,
        "velocity": v_t - v_n[idx],
        "position": earth.offset(position[idx], p_t).reshape(-1, 3),
    }


def nees(err: FloatArray, P: FloatArray) -> FloatArray:
    """Normalized estimation error squared per epoch: ``e^T P^-1 e``; shapes (K, d), (K, d, d)."""
    sol = np.linalg.solve(P, err[..., None])[..., 0]
    return np.einsum("ki,ki->k", err, sol)


def rms(x: FloatArray, axis: int = 0) -> FloatArray:
    return np.sqrt(np.mean(np.square(x), axis=axis))


def true_parameters(layout: StateLayout, truth_parameters: Mapping[str, Any]) -> FloatArray | None:
    """The true value of each sensor state where the data set states it (SI), else None.

    Biases are the constant turn-on parts; a Gauss-Markov part adds to them.
    """
    tp = truth_parameters
    out = []
    try:
        for b in layout.sensor_blocks:
            if b.name == "beta":
                out += [float(tp[f"flexure_{n}"]) for n in BETA_NAMES]
            elif b.name in ("gyro_bias_gm", "accel_bias_gm"):
                out += [0.0, 0.0, 0.0]  # known only as a trajectory: true_parameters_at
            elif b.name in ("gyro_misalignment", "accel_misalignment"):
                m = np.asarray(tp[b.name], dtype=float)
                out += [float(m[j, i]) for j, i in OFF_DIAGONAL]
            elif b.name == "gyro_g_sensitivity":
                out += list(np.asarray(tp["gyro_g_sensitivity"], dtype=float).reshape(-1))
            else:
                out += list(np.asarray(tp[b.name], dtype=float).reshape(-1))
    except KeyError:
        return None
    return np.array(out)


def true_parameters_at(
    layout: StateLayout, truth_parameters: Mapping[str, Any], truth: Truth | None, t: FloatArray
) -> FloatArray | None:
    """The true sensor states at times ``t`` (SI, shape (K, layout.sensor_size)), else None.

    Where the truth records the total biases (turn-on plus the Gauss-Markov
    part), they are interpolated linearly to ``t``: the bias blocks take the
    total, or, when the filter carries the Gauss-Markov blocks, those take the
    total less the turn-on constant. Elsewhere, and for every other block, the
    constant values of :func:`true_parameters`.
    """
    const = true_parameters(layout, truth_parameters)
    if const is None:
        return None
    t = np.asarray(t, dtype=float)
    out = np.tile(const, (t.size, 1))
    if truth is None:
        return out
    for name in ("gyro_bias", "accel_bias"):
        values = getattr(truth, name)
        if values is None or not layout.has(name):
            continue
        total = np.stack([np.interp(t, truth.t, values[:, a]) for a in range(3)], axis=1)
        markov = f"{name}_gm"
        k = layout.slice(markov if layout.has(markov) else name)
        s0 = layout.sensors.start
        cols = slice(k.start - s0, k.stop - s0)
        if layout.has(markov):
            turn_on = np.asarray(truth_parameters[name], dtype=float)
            out[:, cols] = total - turn_on
        else:
            out[:, cols] = total
    return out


def parameter_table(
    layout: StateLayout, values: FloatArray, sigmas: FloatArray
) -> dict[str, dict[str, float | str]]:
    """``{name: {"value", "sigma", "unit"}}`` of the sensor states in user units."""
    sensors = layout.sensors
    scale = layout.user_scale()[sensors]
    names = layout.names[sensors]
    unit = layout.units()[sensors]
    return {
        n: {"value": float(v / s), "sigma": float(g / s), "unit": u}
        for n, v, g, s, u in zip(names, values, sigmas, scale, unit, strict=True)
    }


def navigation_metrics(err: Mapping[str, FloatArray]) -> dict[str, float]:
    """RMS errors: position (3-D, m), horizontal position (m), velocity (3-D, m/s),
    tilt and heading (arcsec)."""
    if err["t"].size == 0:
        return {}
    a = err["attitude"] / units.ARCSEC
    return {
        "rms_position_error_m": float(np.sqrt(np.mean(np.sum(err["position"] ** 2, axis=1)))),
        "rms_horizontal_position_error_m": float(
            np.sqrt(np.mean(np.sum(err["position"][:, :2] ** 2, axis=1)))
        ),
        "rms_velocity_error_m_per_s": float(np.sqrt(np.mean(np.sum(err["velocity"] ** 2, axis=1)))),
        "rms_tilt_error_arcsec": float(np.sqrt(np.mean(np.sum(a[:, :2] ** 2, axis=1)))),
        "rms_heading_error_arcsec": float(rms(a[:, 2])),
    }
