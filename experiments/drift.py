r"""Residual attitude drift: what flexure leaves of the free-inertial drift after correction.

``flexobs drift`` and :func:`flexobs.drift` (``docs/drift.md``). On one data set three
filters run: the *plain* filter (no flexure states, no flexure compensation), the
*flexure* filter (the six ``beta_ij`` estimated) and, where the data set has truth, the
*oracle* (no flexure states, the gyro samples compensated with the true ``beta``). In each
free-inertial window (every aiding stream withheld) the report gives, per navigation axis:

- the attitude drift rate of each filter: the change of its attitude error (truth minus
  estimate, north, east, down) over the window divided by the window's length;
- the flexure part of it, from the sensed regressors. Over a navigation interval the
  flexure error of gyro ``j`` is ``sum_i beta_ij Phi_i`` with ``Phi_i = integral of
  f_i w_i dt`` (``docs/physics.md``, eqs. 25-26); a filter that compensates with
  ``beta_hat`` leaves ``(beta_true - beta_hat) Phi``, which turns its attitude error at
  ``-C_nb (beta_true - beta_hat) Phi`` per interval. Averaged over the window this is
  linear in the coefficients, ``J (beta_true - beta_hat)`` with ``J`` (3, 6) the window's
  *drift regressor* (:func:`drift_regressor`); ``J beta_true`` is what flexure does with
  no correction at all;
- the residual the estimator predicts from its own beta covariance at the start of the
  window, ``J P_beta J^T`` (3, 3): the spread of ``J (beta_true - beta_hat)`` over
  realisations, when the filter is consistent.

All functions work in SI units (drift rates in rad/s); the report converts to deg/hr.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from flexobs.datasets import scenario as sc
from flexobs.datasets.data import SensorModel
from flexobs.datasets.h5io import open_dataset
from flexobs.errors import DataError
from flexobs.estimators.alignment import initial_state
from flexobs.estimators.compensation import SensorEstimates
from flexobs.estimators.config import EskfConfig, load_config, resolve_model
from flexobs.estimators.problem import DataSource, nav_timing, prepare
from flexobs.experiments.estimate import Estimate, estimate
from flexobs.models import units
from flexobs.models.flexure import BETA_NAMES
from flexobs.models.rotations import quat_to_dcm

FloatArray = NDArray[np.float64]

RUNS: Final = ("plain", "flexure", "oracle")
"""The filters compared: no flexure states, the six beta estimated, the true beta fixed."""

_ROWS: Final = np.array([int("xyz".index(n[5])) for n in BETA_NAMES])
_COLS: Final = np.array([int("xyz".index(n[6])) for n in BETA_NAMES])
"""``beta_ij``: acceleration axis ``i`` (row of ``B``), sensing axis ``j`` (column)."""

GAP_FACTOR: Final = 3.0
"""A GNSS gap longer than this many nominal intervals is taken as an outage."""


# --- the physics, no I/O ------------------------------------------------------------------


def gyro_regressor(phi: FloatArray) -> FloatArray:
    """The gyro error of each interval per unit of each coefficient, body axes.

    Parameters
    ----------
    phi : ndarray, shape (K, 3)
        Flexure regressors ``Phi_i = integral of f_i w_i dt`` of ``K`` intervals,
        (m/s^2) rad.

    Returns
    -------
    ndarray, shape (K, 3, 6)
        ``R[k, j, c] = Phi_k[i]`` for coefficient ``c = beta_ij`` (``BETA_NAMES`` order),
        zero elsewhere: the angle error of gyro ``j`` over interval ``k`` is
        ``R[k] @ beta`` (rad, ``beta`` in rad/(m/s^2)).
    """
    phi = np.asarray(phi, dtype=float).reshape(-1, 3)
    R = np.zeros((phi.shape[0], 3, len(BETA_NAMES)))
    R[:, _COLS, np.arange(len(BETA_NAMES))] = phi[:, _ROWS]
    return R


def drift_regressor(phi: FloatArray, C_nb: FloatArray, duration: float) -> FloatArray:
    """The attitude-error rate of a window per unit of each coefficient error, (3, 6).

    Parameters
    ----------
    phi : ndarray, shape (K, 3)
        The flexure regressors of the window's navigation intervals, (m/s^2) rad.
    C_nb : ndarray, shape (K, 3, 3)
        Body-to-navigation rotation at the start of each interval.
    duration : float
        The window's length, s.

    Returns
    -------
    ndarray, shape (3, 6)
        ``J`` with the window's mean attitude-error rate (truth minus estimate, north,
        east, down, rad/s) from a coefficient error ``d = beta_true - beta_hat``
        (rad/(m/s^2)) equal to ``J @ d``: ``J = -(1/T) sum_k C_nb,k R_k``.
    """
    if duration <= 0.0:
        raise ValueError("a window needs a positive duration")
    R = gyro_regressor(phi)
    return np.asarray(-np.einsum("kij,kjc->ic", C_nb, R) / duration, dtype=np.float64)


def predicted_covariance(J: FloatArray, P_beta: FloatArray) -> FloatArray:
    """Covariance of the residual flexure drift rate, ``J P_beta J^T`` (3, 3), rad^2/s^2."""
    S = J @ np.asarray(P_beta, dtype=float) @ J.T
    return np.asarray(0.5 * (S + S.T), dtype=np.float64)


# --- one data set --------------------------------------------------------------------------


@dataclass(frozen=True)
class WindowDrift:
    """What each filter's attitude did over one free-inertial window (SI).

    Attributes
    ----------
    start, end : float
        The window, s.
    rate : dict of ndarray (3,)
        Per filter: attitude-error drift rate, north, east, down, rad/s.
    beta_hat : dict of ndarray (6,)
        Per filter: the beta it compensated with in the window, rad/(m/s^2) (zero for
        the plain filter, the truth for the oracle).
    flexure : dict of ndarray (3,)
        Per filter: the flexure part of its drift rate, ``J (beta_true - beta_hat)``,
        rad/s (only where the data set has the true beta).
    uncorrected : ndarray (3,) or None
        ``J beta_true``: the flexure drift rate with no correction, rad/s.
    bias : dict of ndarray (3,)
        Per filter: the part of its drift rate from its gyro-bias error, ``-mean(C_nb)
        (b_true - b_hat)``, rad/s (where the data set states the true turn-on bias).
    predicted : dict of ndarray (3, 3)
        Per filter that estimates beta: ``J P_beta J^T`` at the window's start, rad^2/s^2.
    regressor : ndarray (3, 6)
        ``J`` (:func:`drift_regressor`).
    """

    start: float
    end: float
    rate: dict[str, FloatArray]
    beta_hat: dict[str, FloatArray]
    flexure: dict[str, FloatArray]
    uncorrected: FloatArray | None
    predicted: dict[str, FloatArray]
    regressor: FloatArray
    bias: dict[str, FloatArray] = field(default_factory=dict)

    @property
    def duration(self) -> float:
        return self.end - self.start


@dataclass
class DriftStudy:
    """The drift analysis of one data set (:func:`analyse_drift`)."""

    data: Path
    windows: list[WindowDrift]
    runs: dict[str, Estimate]
    beta_true: FloatArray | None
    """True beta (6,) in rad/(m/s^2), ``BETA_NAMES`` order, or None."""
    window_source: str
    """Where the windows came from: ``given``, ``scenario`` or ``gnss gaps``."""
    extra: dict[str, Any] = field(default_factory=dict)


def true_beta(truth_parameters: Mapping[str, Any]) -> FloatArray | None:
    """The data set's true beta (6,) in rad/(m/s^2), or None when it does not state it."""
    keys = [f"flexure_{n}" for n in BETA_NAMES]
    if not any(k in truth_parameters for k in keys):
        return None
    return np.array([float(truth_parameters.get(k, 0.0)) for k in keys])


def true_gyro_bias(truth_parameters: Mapping[str, Any]) -> FloatArray | None:
    """The data set's true turn-on gyro bias (3,) in rad/s, or None."""
    b = truth_parameters.get("gyro_bias")
    if b is None:
        return None
    a = np.asarray(b, dtype=float).reshape(-1)
    return a if a.shape == (3,) else None


def dataset_windows(src: DataSource) -> tuple[list[tuple[float, float]], str]:
    """The data set's free-inertial windows: its scenario's GNSS outages, else GNSS gaps.

    A simulated data set keeps its scenario, whose ``gnss.outages_s`` are the windows;
    otherwise every gap of the GNSS stream longer than :data:`GAP_FACTOR` times its median
    interval is one, from the last fix before to the first after.
    """
    info = src.info
    if info.scenario_text:
        try:
            scn = sc.parse(info.scenario_text, info.scenario_name or "scenario")
        except (DataError, ValueError):
            scn = None
        if scn is not None and scn.gnss is not None and scn.gnss.outages_s:
            return [(float(a), float(b)) for a, b in scn.gnss.outages_s], "scenario"
    g = src.gnss
    if g is None or g.t.size < 3:
        return [], "gnss gaps"
    dt = np.diff(g.t)
    step = float(np.median(dt))
    idx = np.flatnonzero(dt > GAP_FACTOR * step)
    return [(float(g.t[i]), float(g.t[i + 1])) for i in idx], "gnss gaps"


def parse_windows(text: str) -> list[tuple[float, float]]:
    """``START:END,START:END`` (s) as windows; ValueError naming the bad one."""
    out = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            a_text, b_text = part.split(":")
            a, b = float(a_text), float(b_text)
        except ValueError:
            raise ValueError(f"window {part!r} is not START:END in seconds") from None
        if not (math.isfinite(a) and math.isfinite(b)) or a < 0.0 or b <= a:
            raise ValueError(f"window {part!r} must have 0 <= START < END")
        out.append((a, b))
    if not out:
        raise ValueError("no window given")
    return out


def with_states(
    config: EskfConfig, states: list[str], outages: list[tuple[float, float]]
) -> EskfConfig:
    data = config.model_dump(mode="python")
    data["filter"]["states"] = list(states)
    known = [tuple(w) for w in data["aiding"]["outages_s"]]
    data["aiding"]["outages_s"] = sorted({*known, *outages})
    return EskfConfig.model_validate(data)


def run_states(config: EskfConfig, stated: SensorModel) -> tuple[list[str], list[str]]:
    """The state blocks of the flexure filter and of the plain filter (and oracle).

    The configured ``filter.states`` (or the grade's default,
    :func:`flexobs.estimators.config.default_states`) with ``beta`` for the flexure filter
    and without it for the other two, so that the three differ only in how they treat
    flexure.
    """
    states = config.filter.states
    if states is None:
        states = resolve_model(config, stated).layout.optional
    plain = [s for s in states if s != "beta"]
    return ["beta", *plain], plain


def _regressors(
    src: DataSource, config: EskfConfig, until: float
) -> tuple[FloatArray, FloatArray, float]:
    """End times (K,) and flexure regressors (K, 3) of the navigation intervals to ``until``.

    From the front end's kHz stage (:class:`~flexobs.estimators.problem.KhzStage`) with
    the samples uncompensated: the regressors are products of the sensed increments, and
    the sensor errors change them only at second order. The pass stops at the first
    interval ending after ``until`` (s); also returns the end of the navigated span.
    """
    problem = prepare(src, config)
    t = problem.nav_times()
    parts = []
    for iv in problem.intervals(SensorEstimates()):
        parts.append(iv.regressor)
        if t[iv.first - 1 + iv.count - 1] > until:
            break
    phi = np.concatenate(parts) if parts else np.zeros((0, 3))
    end = float(t[-1]) if t.size else 0.0
    return t[: phi.shape[0]], phi, end


def _at(t: FloatArray, x: FloatArray, time: float) -> FloatArray:
    """``x`` at the last ``t <= time`` (the first if none)."""
    k = max(int(np.searchsorted(t, time, side="right")) - 1, 0)
    return np.asarray(x[k], dtype=np.float64)


def _beta_columns(est: Estimate) -> list[int] | None:
    names = list(est.file.state_names)
    if not all(n in names for n in BETA_NAMES):
        return None
    first = est.result.layout.sensors.start
    return [names.index(n) - first for n in BETA_NAMES]


def run_gyro_bias(est: Estimate, time: float) -> FloatArray | None:
    """A filter's turn-on gyro-bias estimate (3,) in force at ``time``, rad/s, or None."""
    names = list(est.file.state_names)
    keys = [f"gyro_bias_{a}" for a in "xyz"]
    if est.result.method != "eskf" or not all(k in names for k in keys):
        return None
    first = est.result.layout.sensors.start
    cols = [names.index(k) - first for k in keys]
    return _at(est.file.epochs["t"], est.file.epochs["params"][:, cols], time)


def run_beta(est: Estimate, time: float) -> tuple[FloatArray, FloatArray] | None:
    """A run's beta estimate (6,) and covariance (6, 6) in force at ``time``, SI, or None.

    A filter's estimate at its last epoch at or before ``time`` (in a free-inertial window
    it does not change); a smoother's (one estimate for the whole run) at its last keyframe.
    """
    cols = _beta_columns(est)
    if cols is None:
        return None
    f = est.file
    cov = f.covariance.get("filtered") or f.covariance.get("smoothed") or {}
    if "beta" not in cov:
        return None
    if est.result.method == "eskf":
        beta = _at(f.epochs["t"], f.epochs["params"][:, cols], time)
        P = _at(cov["t"], cov["beta"], time)
    else:
        beta = np.asarray(f.epochs["params"][-1, cols], dtype=np.float64)
        P = np.asarray(cov["beta"][-1], dtype=np.float64)
    return beta, P


def attitude_rate(est: Estimate, start: float, end: float) -> FloatArray | None:
    """Change of a run's attitude error (N, E, D) over a window per second, rad/s."""
    e = est.file.errors.get("nav")
    if e is None or e["t"].size < 2 or start < e["t"][0] or end > e["t"][-1]:
        return None
    i, j = np.searchsorted(e["t"], [start, end])
    j = min(int(j), e["t"].size - 1)
    dt = float(e["t"][j] - e["t"][int(i)])
    if dt <= 0.0:
        return None
    return np.asarray((e["attitude"][j] - e["attitude"][int(i)]) / dt, dtype=np.float64)


def window_drift(
    start: float,
    end: float,
    runs: Mapping[str, Estimate],
    t_nav: FloatArray,
    phi: FloatArray,
    beta: FloatArray | None,
    gyro_bias: FloatArray | None = None,
) -> WindowDrift:
    """The drift of every run over one window (:class:`WindowDrift`).

    ``t_nav`` (K,) are the end times of the navigation intervals, ``phi`` (K, 3) their
    regressors; the rotation of each interval is the first run's navigation solution
    (its error, arcsec, is far below what matters here).
    """
    T = t_nav[1] - t_nav[0] if t_nav.size > 1 else 0.0
    sel = (t_nav > start) & (t_nav <= end)
    ref = next(iter(runs.values()))
    nav_t, q = ref.result.nav_t, ref.result.nav_q
    k = np.clip(np.searchsorted(nav_t, t_nav[sel] - T, side="left"), 0, nav_t.size - 1)
    C = quat_to_dcm(q[k])
    J = drift_regressor(phi[sel], C, float(np.count_nonzero(sel) * T) or 1.0)
    C_mean = C.mean(axis=0) if C.shape[0] else np.eye(3)
    rate, beta_hat, flexure, predicted, bias = {}, {}, {}, {}, {}
    for name, est in runs.items():
        r = attitude_rate(est, start, end)
        if r is not None:
            rate[name] = r
        got = run_beta(est, start)
        if got is not None:
            beta_hat[name] = got[0]
            predicted[name] = predicted_covariance(J, got[1])
        elif name == "oracle" and beta is not None:
            beta_hat[name] = beta
        else:
            beta_hat[name] = np.zeros(len(BETA_NAMES))
        if beta is not None:
            flexure[name] = J @ (beta - beta_hat[name])
        b_hat = run_gyro_bias(est, start)
        if gyro_bias is not None and b_hat is not None:
            bias[name] = -C_mean @ (gyro_bias - b_hat)
    return WindowDrift(
        start,
        end,
        rate,
        beta_hat,
        flexure,
        None if beta is None else J @ beta,
        predicted,
        J,
        bias,
    )


def analyse_drift(
    data: str | os.PathLike[str],
    config: EskfConfig | None = None,
    *,
    outages: Sequence[tuple[float, float]] | None = None,
    runs: Sequence[str] = RUNS,
    smooth: bool = False,
    log: Callable[[str], None] | None = None,
) -> DriftStudy:
    """Run the filters on a data set and measure their drift in its free-inertial windows.

    Parameters
    ----------
    data : path
        A flexobs data set.
    config : EskfConfig, optional
        The configuration every run starts from (the defaults when None); each run sets
        its own ``filter.states`` and withholds every aiding stream in the windows.
    outages : sequence of (start, end), optional
        The windows, s; default: the data set's (:func:`dataset_windows`).
    runs : sequence of str
        Which of :data:`RUNS` to run (the oracle needs the data set's true beta).
    smooth : bool
        Also RTS-smooth each filter (the drift is the filter's, which is causal).
    log : callable, optional
        Called with one line before each run.

    Returns
    -------
    DriftStudy

    Raises
    ------
    DataError
        A data set that cannot be read, no window in the data set's span, an unknown
        run, or an oracle on a data set without truth.
    """
    path = Path(os.fspath(data))
    base = config if config is not None else load_config(None)
    unknown = [r for r in runs if r not in RUNS]
    if unknown:
        raise DataError(f"unknown run {unknown[0]!r}; expected some of {', '.join(RUNS)}")
    with open_dataset(path) as src:
        info = src.info
        beta = true_beta(info.truth_parameters)
        b_true = true_gyro_bias(info.truth_parameters)
        if outages is None:
            windows, source = dataset_windows(src)
        else:
            windows, source = [(float(a), float(b)) for a, b in outages], "given"
        windows = sorted(set(windows))
        if not windows:
            raise DataError(
                "no free-inertial window: the data set has no GNSS outage; give --outages "
                "(outages= in Python)",
                file=path,
            )
        if "oracle" in runs and beta is None:
            raise DataError(
                "states no true beta, so there is no oracle; leave 'oracle' out of runs",
                file=path,
                field="/truth_parameters",
            )
        t_nav, phi, t_end = _regressors(
            src, with_states(base, [], windows), max(b for _, b in windows)
        )
        h = 1.0 / info.imu_rate_hz
        oracle_initial = None
        if "oracle" in runs:
            assert beta is not None
            cfg = with_states(base, [], windows)
            nav_timing(info, cfg)  # the rates fit
            init = initial_state(src, cfg, h)
            B = np.zeros((3, 3))
            B[_ROWS, _COLS] = beta
            oracle_initial = dataclasses.replace(init, sensors=SensorEstimates(beta=B))
    span = (float(t_nav[0]) - (t_nav[1] - t_nav[0]) if t_nav.size > 1 else 0.0, t_end)
    inside = [(a, b) for a, b in windows if a >= span[0] - 1e-9 and b <= span[1] + 1e-9]
    if not inside:
        raise DataError(
            f"no window inside the navigated span {span[0]:.1f}-{span[1]:.1f} s", file=path
        )
    flexure_states, plain_states = run_states(base, info.sensor_model)
    estimates: dict[str, Estimate] = {}
    for name in runs:
        if log is not None:
            log(f"drift: running the {name} filter")
        states = flexure_states if name == "flexure" else plain_states
        cfg = with_states(base, states, inside)
        estimates[name] = estimate(
            path, cfg, smooth=smooth, initial=oracle_initial if name == "oracle" else None
        )
    out = [window_drift(a, b, estimates, t_nav, phi, beta, b_true) for a, b in inside]
    return DriftStudy(path, out, estimates, beta, source)


# --- tables ----------------------------------------------------------------------------------

AXES: Final = ("N", "E", "D")


def drift_rows(study: DriftStudy) -> list[dict[str, Any]]:
    """One row per window, run and navigation axis; drift rates in deg/hr.

    Columns: ``window`` (index), ``start_s``, ``end_s``, ``run``, ``axis`` (N, E, D),
    ``drift_deg_per_hr`` (the run's attitude-error rate), ``flexure_deg_per_hr``
    (``J (beta_true - beta_hat)``), ``uncorrected_deg_per_hr`` (``J beta_true``),
    ``predicted_sigma_deg_per_hr`` (``sqrt diag J P_beta J^T``; NaN for a run without
    beta states).
    """
    rows = []
    nan = float("nan")
    for w_index, w in enumerate(study.windows):
        for run in study.runs:
            for k, axis in enumerate(AXES):
                rate = w.rate.get(run)
                flex = w.flexure.get(run)
                P = w.predicted.get(run)
                rows.append(
                    {
                        "window": w_index,
                        "start_s": w.start,
                        "end_s": w.end,
                        "run": run,
                        "axis": axis,
                        "drift_deg_per_hr": nan if rate is None else rate[k] / units.DEG_PER_HR,
                        "flexure_deg_per_hr": nan if flex is None else flex[k] / units.DEG_PER_HR,
                        "uncorrected_deg_per_hr": nan
                        if w.uncorrected is None
                        else w.uncorrected[k] / units.DEG_PER_HR,
                        "predicted_sigma_deg_per_hr": nan
                        if P is None
                        else math.sqrt(max(P[k, k], 0.0)) / units.DEG_PER_HR,
                    }
                )
    return rows


def _vec(x: FloatArray | None) -> list[float] | None:
    return None if x is None else [float(v) / units.DEG_PER_HR for v in x]


def drift_json(study: DriftStudy) -> dict[str, Any]:
    """The study as one JSON-ready object (``flexobs drift --json``), rates in deg/hr."""
    return {
        "data": str(study.data),
        "windows_from": study.window_source,
        "runs": list(study.runs),
        "status": {n: e.result.status for n, e in study.runs.items()},
        "reason": {n: e.result.reason for n, e in study.runs.items()},
        "beta_true_arcsec_per_g": None
        if study.beta_true is None
        else dict(zip(BETA_NAMES, (study.beta_true / units.ARCSEC_PER_G).tolist(), strict=True)),
        "windows": [
            {
                "start_s": w.start,
                "end_s": w.end,
                "unit": "deg/hr",
                "axes": list(AXES),
                "drift": {n: _vec(v) for n, v in w.rate.items()},
                "flexure": {n: _vec(v) for n, v in w.flexure.items()},
                "uncorrected": _vec(w.uncorrected),
                "gyro_bias": {n: _vec(v) for n, v in w.bias.items()},
                "predicted_sigma": {
                    n: _vec(np.sqrt(np.maximum(np.diag(P), 0.0))) for n, P in w.predicted.items()
                },
                "beta_hat_arcsec_per_g": {
                    n: dict(zip(BETA_NAMES, (b / units.ARCSEC_PER_G).tolist(), strict=True))
                    for n, b in w.beta_hat.items()
                },
            }
            for w in study.windows
        ],
    }


def drift_text(study: DriftStudy) -> str:
    """The study as plain text for the terminal."""
    lines = [
        f"{study.data}: attitude drift in {len(study.windows)} free-inertial window(s) "
        f"(from {study.window_source}), deg/hr, north/east/down"
    ]

    def fmt(v: FloatArray | None) -> str:
        if v is None:
            return "-"
        return " ".join(f"{x / units.DEG_PER_HR:+9.5f}" for x in v)

    for w in study.windows:
        lines.append(f"window {w.start:.1f}-{w.end:.1f} s ({w.duration:.0f} s)")
        lines.append(f"  {'':24s} {'N':>9s} {'E':>9s} {'D':>9s}")
        if w.uncorrected is not None:
            lines.append(f"  {'flexure, uncorrected':24s} {fmt(w.uncorrected)}")
        for n in study.runs:
            lines.append(f"  {n + ' drift':24s} {fmt(w.rate.get(n))}")
            if n in w.flexure and n != "oracle":
                lines.append(f"  {n + ' flexure left':24s} {fmt(w.flexure[n])}")
            if n in w.bias:
                lines.append(f"  {n + ' gyro-bias part':24s} {fmt(w.bias[n])}")
            if n in w.predicted:
                sig = np.sqrt(np.maximum(np.diag(w.predicted[n]), 0.0))
                lines.append(f"  {n + ' predicted sigma':24s} {fmt(sig)}")
    return "\n".join(lines)


# --- many seeds: does the predicted residual match the observed spread? ---------------------

CONSISTENCY_LEVEL: Final = 0.99
"""Two-sided probability of each band of :func:`residual_consistency`."""


@dataclass(frozen=True)
class DriftJob:
    """One seed of :func:`drift_montecarlo` (small and picklable: what a worker needs)."""

    key: str
    run: int
    seed: int
    scenario_text: str
    scenario_source: str
    outages: tuple[tuple[float, float], ...] | None
    duration_s: float | None
    beta_sigma_arcsec_per_g: float
    overrides: dict[str, Any]
    runs: tuple[str, ...] = ("flexure",)


def drift_run(job: DriftJob) -> dict[str, Any]:
    """Simulate one seed with beta drawn from the prior, run the filters, measure.

    The true beta of the run is drawn from ``N(0, sigma^2)`` per coefficient (the
    filter's prior, so that its covariance states the spread of its error over runs);
    its seed and the data set's seed come from the campaign seed (``SeedSequence``,
    :func:`flexobs.experiments.montecarlo.run.run_sequence`). The filters are
    ``job.runs`` (:data:`RUNS`; the flexure filter always among them). Returns the
    engine's record: per window the residual flexure drift rate ``J (beta_true -
    beta_hat)`` (rad/s) of the flexure filter and its predicted covariance ``J P_beta
    J^T`` (rad^2/s^2), the measured drift rate of every filter (``drift``, by run) and
    the flexure drift with no correction (``uncorrected``), rad/s. Failures are
    recorded, not raised.
    """
    import tempfile

    from flexobs.datasets import simulate as sm
    from flexobs.experiments.montecarlo.run import draw_values, one_line, simulation_seed
    from flexobs.experiments.montecarlo.spec import Draw

    record: dict[str, Any] = {"status": "ok", "reason": "", "windows": []}
    try:
        record["seed"] = sim_seed = simulation_seed(job.seed, 0, job.run)
        draw = Draw(
            keys=["imu.flexure_arcsec_per_g"],
            distribution="normal",
            sigma=job.beta_sigma_arcsec_per_g,
        )
        drawn = draw_values(job.seed, 0, job.run, (draw,))
        record["drawn"] = drawn
        scn = sc.parse(job.scenario_text, job.scenario_source, drawn)
        sim = sm.prepare(scn, job.scenario_text, seed=sim_seed, duration=job.duration_s)
        config = load_config(None, job.overrides)
        with tempfile.TemporaryDirectory(prefix="flexobs-drift-") as tmp:
            data = Path(tmp) / f"{job.key}.h5"
            sm.run(sim, data)
            study = analyse_drift(data, config, outages=job.outages, runs=job.runs)
    except Exception as exc:  # a seed that fails is recorded with its reason
        record.update(status="failed", reason=one_line(exc))
        return record
    for name, est in study.runs.items():
        if est.result.status != "ok":
            record.update(status="failed", reason=f"{name} filter: {est.result.reason}")
            break
    for w in study.windows:
        record["windows"].append(
            {
                "start_s": w.start,
                "end_s": w.end,
                "residual": w.flexure["flexure"].tolist(),
                "predicted": w.predicted["flexure"].tolist(),
                "drift": {n: r.tolist() for n, r in w.rate.items()},
                "uncorrected": None if w.uncorrected is None else w.uncorrected.tolist(),
            }
        )
    return record


@dataclass
class DriftCampaign:
    """The seeds of :func:`drift_montecarlo` and their consistency summary."""

    folder: Path
    records: dict[str, dict[str, Any]]
    consistency: list[dict[str, Any]]
    scenario: str = ""
    seed: int = 0
    runs: tuple[str, ...] = ("flexure",)

    @property
    def failed(self) -> dict[str, str]:
        """The seeds that failed: ``{key: reason}``."""
        return {k: r.get("reason", "") for k, r in self.records.items() if r["status"] != "ok"}


def drift_montecarlo(
    scenario: str,
    folder: str | os.PathLike[str],
    *,
    runs: int,
    seed: int,
    outages: Sequence[tuple[float, float]] | None = None,
    duration: float | None = None,
    overrides: Mapping[str, Any] | None = None,
    workers: int | None = None,
    progress: bool = False,
    filters: Sequence[str] = ("flexure",),
) -> DriftCampaign:
    """Residual drift over many seeds on the Monte Carlo engine, and its consistency.

    Parameters
    ----------
    scenario : str
        Built-in scenario name or TOML file.
    folder : path
        Where the engine commits each seed (``runs/KEY.json``, ``manifest.json``).
    runs : int
        Number of seeds.
    seed : int
        Campaign seed; every run's streams derive from it.
    outages : sequence of (start, end), optional
        The free-inertial windows, s (default: the scenario's GNSS outages).
    duration : float, optional
        Simulate only the first ``duration`` s.
    overrides : mapping, optional
        Filter configuration keys (``--set``); ``noise.beta_arcsec_per_g`` is also the
        sigma the true beta is drawn with.
    workers : int, optional
        Local worker processes (default: one per core).
    filters : sequence of str
        The filters each seed runs (of :data:`RUNS`): the flexure filter, whose residual
        is checked, and optionally the plain filter and the oracle, whose measured drift
        is recorded beside it.

    Returns
    -------
    DriftCampaign
        With :func:`residual_consistency` of the finished seeds.
    """
    import hashlib
    import json

    from flexobs.experiments.montecarlo.engine import Cluster, Store, Task, execute

    if runs < 2:
        raise DataError("a drift campaign needs at least 2 runs", field="runs")
    chosen = tuple(n for n in RUNS if n in filters)
    unknown = [n for n in filters if n not in RUNS]
    if unknown or "flexure" not in chosen:
        raise DataError(
            f"the filters of a drift campaign are the flexure filter and some of "
            f"{', '.join(n for n in RUNS if n != 'flexure')}, not {', '.join(filters)}"
        )
    scn, text = sc.load(scenario)
    config = load_config(None, dict(overrides or {}))
    sigma = config.noise.beta_arcsec_per_g
    windows = None if outages is None else tuple((float(a), float(b)) for a, b in outages)
    over = dict(overrides or {})
    spec = {
        "scenario": text,
        "seed": seed,
        "outages": windows,
        "duration_s": duration,
        "overrides": over,
        "filters": list(chosen),
    }
    digest = hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()
    store = Store(Path(folder), "flexobs-drift-campaign", digest)
    store.check(resume=True)
    tasks = [
        Task(
            f"run{k:04d}",
            DriftJob(
                f"run{k:04d}", k, seed, text, scenario, windows, duration, sigma, over, chosen
            ),
            {"run": k},
        )
        for k in range(runs)
    ]
    done = execute(tasks, drift_run, store, Cluster(workers=workers), progress=progress)
    predicted = predicted_drift(scn, config) if outages is None and duration is None else {}
    return DriftCampaign(
        Path(folder),
        done.records,
        residual_consistency(done.records, predicted=predicted),
        scenario,
        seed,
        chosen,
    )


def predicted_drift(
    scn: sc.Scenario, config: EskfConfig
) -> dict[tuple[float, float], dict[str, FloatArray]]:
    """Each filter's drift covariance over units and noise, per GNSS outage of a scenario.

    From the noise-free covariance recursion of the flight
    (:func:`flexobs.experiments.studies.design.predicted_leg_drift`, ``docs/drift.md``,
    "The predicted drift of a flight"), beta drawn from the filter's prior as a campaign
    draws it: ``{(start, end): {"plain": S_u, "flexure": S_f, "oracle": S_o}}``,
    north, east, down, (rad/s)^2. Empty for a scenario the recursion does not model
    (swept sines) or without GNSS outages.
    """
    from flexobs.experiments.studies import design as de

    if scn.vibration.sweep:
        return {}
    legs = de.predicted_leg_drift(scn, config)
    return {
        (leg.start, leg.end): {
            "plain": leg.S_uncorrected,
            "flexure": leg.S_flexure,
            "oracle": leg.S_oracle,
        }
        for leg in legs
    }


def _mahalanobis(x: FloatArray, P: FloatArray) -> tuple[float, int]:
    """``x^T P^+ x`` on the range of ``P`` and that range's dimension."""
    w_, V = np.linalg.eigh(P)
    keep = w_ > 1e-9 * max(float(w_[-1]), 1e-300)
    y = V[:, keep].T @ x
    return float(np.sum(y**2 / w_[keep])), int(np.count_nonzero(keep))


RATIOS: Final = (("flexure", "oracle"), ("flexure", "plain"))
"""The drift ratios a campaign reports: what correcting costs against a perfect
calibration, and what it leaves of no correction."""


def rms_ratio(
    num: FloatArray, den: FloatArray, level: float = CONSISTENCY_LEVEL
) -> tuple[float, float | None, float | None]:
    r"""The ratio of two filters' RMS drift over paired runs, with its two-sided interval.

    ``R = sqrt(mean |num_k|^2 / mean |den_k|^2)`` over the runs ``k`` (rows, each the
    drift vector of one run). The interval is the delta method's on ``log R``: with
    ``a_k = |num_k|^2 / mean a`` and ``b_k = |den_k|^2 / mean b``, ``var(log R) =
    (var a + var b - 2 cov(a, b)) / (4 N)``, which keeps the pairing (both filters see
    the same noise and the same beta in a run), and Student's ``t`` with ``N - 1``
    degrees of freedom. For normal drifts the 99% interval holds the true ratio in about
    98% of campaigns of 5 to 50 runs (``tests/test_drift.py``): the squared norms are
    skewed, so it is a little short. ``None`` for fewer than two runs.
    """
    from scipy.stats import t as student

    a = np.sum(np.square(num), axis=1)
    b = np.sum(np.square(den), axis=1)
    A, B = float(np.mean(a)), float(np.mean(b))
    r = math.sqrt(A / B)
    if a.size < 2:
        return r, None, None
    C = np.cov(np.vstack([a / A, b / B]))
    se = math.sqrt(max(float(C[0, 0] + C[1, 1] - 2.0 * C[0, 1]), 0.0) / (4.0 * a.size))
    z = float(student.ppf(0.5 + 0.5 * level, a.size - 1))
    return r, r * math.exp(-z * se), r * math.exp(z * se)


def residual_consistency(
    records: Mapping[str, Mapping[str, Any]],
    level: float = CONSISTENCY_LEVEL,
    predicted: Mapping[tuple[float, float], Mapping[str, FloatArray]] | None = None,
) -> list[dict[str, Any]]:
    """Observed spread of the residual flexure drift against the predicted, per window.

    For ``N`` runs of a consistent filter with beta drawn from its prior, the residual
    ``r = J (beta_true - beta_hat)`` of a window is normal with covariance ``S = J P_beta
    J^T``. Per axis, the mean of ``r_k^2 / S_kk`` over the runs (the observed variance
    over the predicted) is ``chi2(N) / N``; the mean of ``r^T S^+ r`` is ``chi2(N d) / N``
    with ``d`` the rank of ``S``. Each lies in its two-sided ``level`` band
    (:func:`flexobs.experiments.montecarlo.stats.band`) unless the prediction is wrong.

    Returns
    -------
    list of dict
        Per window: ``start_s``, ``end_s``, ``runs``, ``ratio`` (3,) per axis with
        ``ratio_band``, ``mahalanobis`` with ``dof`` and ``mahalanobis_band``, and
        ``observed_sigma`` / ``predicted_sigma`` (3,) in deg/hr (RMS over the runs),
        ``rms_drift`` (by filter, (3,)): the RMS over the runs of each filter's measured
        drift rate per axis, and ``rms_uncorrected`` (3,): that of ``J beta_true``,
        deg/hr. ``ratios``: for each pair of :data:`RATIOS` run (``"flexure/oracle"``,
        ``"flexure/plain"``), the ratio of their RMS drift (norm of north, east, down)
        over the runs, ``observed`` with its ``interval`` (:func:`rms_ratio`) and
        ``predicted``. With ``predicted`` (:func:`predicted_drift`) for the window, per
        filter: ``predicted_drift`` (3,), the predicted sigma of its drift, deg/hr, and
        ``drift_mahalanobis``, the mean over the runs of ``d^T S^-1 d`` of its drift
        ``d``, which is ``chi2(3 N) / N`` for consistent filters and a right
        prediction, with ``drift_mahalanobis_band``; otherwise these are empty and the
        ratios' ``predicted`` is None.
    """
    from flexobs.experiments.montecarlo.stats import band

    by_window: dict[tuple[float, float], list[Mapping[str, Any]]] = {}
    for _, rec in sorted(records.items()):  # in key order: the same sums from any worker order
        if rec.get("status") != "ok":
            continue
        for w in rec.get("windows", []):
            by_window.setdefault((float(w["start_s"]), float(w["end_s"])), []).append(w)
    out = []
    for (a, b), items in sorted(by_window.items()):
        n = len(items)
        r = np.array([w["residual"] for w in items], dtype=float)
        S = np.array([w["predicted"] for w in items], dtype=float)
        var = np.diagonal(S, axis1=1, axis2=2)
        ratio = np.mean(r**2 / var, axis=0)
        ranks, maha = [], []
        for x, P in zip(r, S, strict=True):
            value, rank = _mahalanobis(x, P)
            maha.append(value)
            ranks.append(rank)
        dof = round(float(np.mean(ranks)))
        drifts: dict[str, list[FloatArray]] = {}
        for w in items:
            for run, rate in (w.get("drift") or {}).items():
                drifts.setdefault(run, []).append(np.asarray(rate, dtype=float))
        uncorrected = [np.asarray(w["uncorrected"], float) for w in items if w.get("uncorrected")]
        full = {run: np.array(v) for run, v in drifts.items() if len(v) == n}
        pred = (predicted or {}).get((a, b), {})
        pred = {run: np.asarray(P, dtype=float) for run, P in pred.items() if run in full}
        ratios = {}
        for num, den in RATIOS:
            if num in full and den in full:
                value, low, high = rms_ratio(full[num], full[den], level)
                expect = None
                if num in pred and den in pred:
                    expect = math.sqrt(float(np.trace(pred[num]) / np.trace(pred[den])))
                ratios[f"{num}/{den}"] = {
                    "observed": value,
                    "interval": [low, high],
                    "predicted": expect,
                }
        out.append(
            {
                "start_s": a,
                "end_s": b,
                "runs": n,
                "ratio": ratio.tolist(),
                "ratio_band": list(band(n, 1, level)),
                "mahalanobis": float(np.mean(maha)),
                "dof": dof,
                "mahalanobis_band": list(band(n, dof, level)),
                "observed_sigma": (np.sqrt(np.mean(r**2, axis=0)) / units.DEG_PER_HR).tolist(),
                "predicted_sigma": (np.sqrt(np.mean(var, axis=0)) / units.DEG_PER_HR).tolist(),
                "rms_drift": {
                    run: (_rms(np.array(v)) / units.DEG_PER_HR).tolist()
                    for run, v in drifts.items()
                    if len(v) == n
                },
                "rms_uncorrected": (_rms(np.array(uncorrected)) / units.DEG_PER_HR).tolist()
                if len(uncorrected) == n
                else None,
                "ratios": ratios,
                "predicted_drift": {
                    run: (np.sqrt(np.diag(P)) / units.DEG_PER_HR).tolist()
                    for run, P in pred.items()
                },
                "drift_mahalanobis": {
                    run: float(np.mean([_mahalanobis(d, P)[0] for d in full[run]]))
                    for run, P in pred.items()
                },
                "drift_mahalanobis_band": list(band(n, 3, level)) if pred else None,
            }
        )
    return out


def _rms(x: FloatArray) -> FloatArray:
    """RMS over the first axis, (3,)."""
    return np.asarray(np.sqrt(np.mean(x**2, axis=0)), dtype=np.float64)


# --- many seeds: tables ---------------------------------------------------------------------


def campaign_json(campaign: DriftCampaign) -> dict[str, Any]:
    """The campaign as one JSON-ready object (``flexobs drift --seeds N --json``), deg/hr.

    ``scenario``, ``seed`` (the campaign's), ``seeds`` (run), ``completed``, ``failed``
    (each with its key, data-set seed and reason), ``filters``, ``level`` (of every band),
    ``unit``, ``axes`` and ``windows``: :func:`residual_consistency` of each window.
    """
    recs = campaign.records
    return {
        "scenario": campaign.scenario,
        "seed": campaign.seed,
        "seeds": len(recs),
        "completed": sum(1 for r in recs.values() if r["status"] == "ok"),
        "failed": [
            {"key": k, "seed": r.get("seed"), "reason": r.get("reason", "")}
            for k, r in sorted(recs.items())
            if r["status"] != "ok"
        ],
        "filters": list(campaign.runs),
        "level": CONSISTENCY_LEVEL,
        "unit": "deg/hr",
        "axes": list(AXES),
        "windows": campaign.consistency,
    }


def campaign_rows(campaign: DriftCampaign) -> list[dict[str, Any]]:
    """One row per window and navigation axis of :func:`residual_consistency`.

    Columns: ``window``, ``start_s``, ``end_s``, ``axis``, ``runs`` (completed seeds),
    ``observed_sigma_deg_per_hr`` and ``predicted_sigma_deg_per_hr`` (RMS over the seeds
    of the flexure filter's residual and of its predicted sigma), ``variance_ratio``
    (``mean r^2 / (J P J^T)``) with its band ``ratio_low``, ``ratio_high`` and
    ``in_band``, ``rms_drift_{filter}_deg_per_hr`` (each filter's measured drift,
    RMS over the seeds), ``predicted_drift_{filter}_deg_per_hr`` (its predicted sigma
    over units and noise, NaN where the campaign has no prediction) and
    ``rms_uncorrected_deg_per_hr``.
    """
    rows = []
    nan = float("nan")
    for i, w in enumerate(campaign.consistency):
        lo, hi = w["ratio_band"]
        for k, axis in enumerate(AXES):
            row = {
                "window": i,
                "start_s": w["start_s"],
                "end_s": w["end_s"],
                "axis": axis,
                "runs": w["runs"],
                "observed_sigma_deg_per_hr": w["observed_sigma"][k],
                "predicted_sigma_deg_per_hr": w["predicted_sigma"][k],
                "variance_ratio": w["ratio"][k],
                "ratio_low": lo,
                "ratio_high": hi,
                "in_band": bool(lo <= w["ratio"][k] <= hi),
            }
            for run in campaign.runs:
                v = w["rms_drift"].get(run)
                row[f"rms_drift_{run}_deg_per_hr"] = nan if v is None else v[k]
            for run in campaign.runs:
                p = w["predicted_drift"].get(run)
                row[f"predicted_drift_{run}_deg_per_hr"] = nan if p is None else p[k]
            u = w["rms_uncorrected"]
            row["rms_uncorrected_deg_per_hr"] = nan if u is None else u[k]
            rows.append(row)
    return rows


def campaign_text(campaign: DriftCampaign) -> str:
    """The campaign as plain text for the terminal."""
    doc = campaign_json(campaign)
    lines = [
        f"{doc['scenario']}: residual flexure drift over {doc['completed']} of {doc['seeds']} "
        f"seeds (campaign seed {doc['seed']}), deg/hr, north/east/down; "
        f"bands {100 * CONSISTENCY_LEVEL:g}% two-sided"
    ]

    def fmt(v: Sequence[float] | None, spec: str = "+9.5f") -> str:
        return "-" if v is None else " ".join(f"{x:{spec}}" for x in v)

    for w in campaign.consistency:
        lo, hi = w["ratio_band"]
        mlo, mhi = w["mahalanobis_band"]
        lines.append(f"window {w['start_s']:.1f}-{w['end_s']:.1f} s ({w['runs']} seeds)")
        lines.append(f"  {'':28s} {'N':>9s} {'E':>9s} {'D':>9s}")
        lines.append(f"  {'residual, observed sigma':28s} {fmt(w['observed_sigma'], '9.5f')}")
        lines.append(f"  {'residual, predicted sigma':28s} {fmt(w['predicted_sigma'], '9.5f')}")
        lines.append(
            f"  {'observed / predicted var.':28s} {fmt(w['ratio'], '9.2f')}"
            f"   band {lo:.2f}-{hi:.2f}"
        )
        lines.append(
            f"  Mahalanobis mean {w['mahalanobis']:.2f} for {w['dof']} degrees of freedom, "
            f"band {mlo:.2f}-{mhi:.2f}"
        )
        if w["rms_uncorrected"] is not None:
            lines.append(f"  {'RMS flexure, uncorrected':28s} {fmt(w['rms_uncorrected'], '9.5f')}")
        for run in campaign.runs:
            v = w["rms_drift"].get(run)
            lines.append(f"  {'RMS drift, ' + run:28s} {fmt(v, '9.5f')}")
            if run in w["predicted_drift"]:
                sigma = fmt(w["predicted_drift"][run], "9.5f")
                lines.append(f"  {'  predicted sigma':28s} {sigma}")
        if w["drift_mahalanobis"]:
            lo, hi = w["drift_mahalanobis_band"]
            each = ", ".join(f"{run} {m:.2f}" for run, m in w["drift_mahalanobis"].items())
            lines.append(
                f"  drift against its prediction, Mahalanobis mean: {each} (band {lo:.2f}-{hi:.2f})"
            )
        for pair, r in w["ratios"].items():
            low, high = r["interval"]
            text = f"  RMS drift {pair:15s} {r['observed']:.3f}"
            if low is not None:
                text += f", {100 * CONSISTENCY_LEVEL:g}% interval {low:.3f}-{high:.3f}"
            if r["predicted"] is not None:
                text += f"; predicted {r['predicted']:.3f}"
            lines.append(text)
    for f in doc["failed"]:
        lines.append(f"failed: {f['key']} (seed {f['seed']}): {f['reason']}")
    return "\n".join(lines)
