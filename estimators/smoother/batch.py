r"""The GTSAM smoother run: graph, Levenberg-Marquardt with QR, marginals, the shared result.

:func:`run_smoother` builds the graph of :mod:`flexobs.estimators.smoother.graph`
over a prepared :class:`~flexobs.estimators.smoother.inputs.SmootherInput`,
with every sensor state of the filter's layout
(:mod:`flexobs.estimators.smoother.sensors`: biases and their Gauss-Markov
parts, beta, scale factors, misalignments, g-sensitivity), solves it in batch
(Levenberg-Marquardt, multifrontal QR) or incrementally, checks the
convergence (iterations, final error against the initial one), and returns
the same :class:`~flexobs.estimators.eskf.EskfResult` as the filter with
``method = "gtsam"``:

- ``epoch_*`` at the keyframes: the sensor estimates of the reported solution
  (the moving bias parts ``B - G S``) and the 1-sigma of every state in the
  filter's error convention, from :mod:`flexobs.estimators.smoother.marginals`;
  ``P_post`` holds the full covariance of each keyframe's state: the
  smoothed marginals (all data) in batch and incremental mode, in fixed-lag
  mode each keyframe's as it left the window;
- ``P_causal``: each keyframe's covariance given the data up to it, what an
  online user had then (a filter's epochs), from a square-root information
  pass over the graph linearized at the solution; ``P0`` the prior
  covariance of the whole state (the filter's);
- ``nav_*`` at the navigation rate: each keyframe's smoothed state carried
  over its interval by the mechanization with the smoothed sensor estimates
  (an interval's last step is the next keyframe's own solution only to within
  the process noise between them); the navigation 1-sigma (of the reported
  solution) is interpolated linearly between keyframes;
- the residuals of every aiding factor at the solution as ``innovations``
  (``sigma`` the measurement's own, ``nis`` its whitened squared norm).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, V, X
from numpy.typing import NDArray
from scipy.stats import chi2

from flexobs.datasets.data import SensorModel
from flexobs.errors import DataError
from flexobs.estimators import eskf
from flexobs.estimators.alignment import InitialState
from flexobs.estimators.config import EskfConfig, resolve_model
from flexobs.estimators.measurements import vibration_variance
from flexobs.estimators.problem import Aiding, DataSource
from flexobs.estimators.smoother.graph import (
    CHAIN_SIGMA,
    FLEXURE_SEGMENT,
    Chart,
    F,
    Interval,
    Preintegrator,
    earth_model,
    flexure_copy_ends,
    flexure_copy_starts,
    flexure_key,
    linear_factor,
    make_chart,
    mechanize,
)
from flexobs.estimators.smoother.incremental import LaggedEstimates, run_fixed_lag, run_isam2
from flexobs.estimators.smoother.inputs import SmootherInput, prepare
from flexobs.estimators.smoother.marginals import backward_covariances, causal_covariances
from flexobs.estimators.smoother.sensors import SensorMap
from flexobs.estimators.state import OPTIONAL, StateLayout
from flexobs.models import units
from flexobs.models.rotations import dcm_to_quat, dcm_to_rotvec, quat_to_dcm, rotvec_to_dcm

FloatArray = NDArray[np.float64]

SUPPORTED_BLOCKS = OPTIONAL
"""Optional state blocks the smoother carries (every block of the filter); others are refused."""

POSE_FREE_SIGMA = 1e5
"""1-sigma (m) of the position part of an attitude-only pose prior: no information."""


@dataclass
class _Factor:
    """An aiding factor and what its residual is reported with."""

    stream: str
    t: float
    factor: Any
    sigma: FloatArray
    keyframe: int


def _check_layout(layout: StateLayout) -> None:
    for b in layout.optional:
        if b not in SUPPORTED_BLOCKS:
            raise DataError(
                f"the gtsam smoother does not carry the state block {b!r}; "
                f"it supports {', '.join(SUPPORTED_BLOCKS)}",
                field="filter.states",
            )


def smoother_states(config: EskfConfig, stated: SensorModel) -> tuple[EskfConfig, tuple[str, ...]]:
    """The configuration with the grade's default blocks that the smoother carries.

    With ``filter.states`` left out, the filter carries every block the grade
    makes matter (:func:`~flexobs.estimators.config.default_states`); the
    smoother carries those of :data:`SUPPORTED_BLOCKS` (today all of them) and
    reports any other (returned second) in the result's counts,
    ``grade_blocks_not_carried``.
    """
    blocks = resolve_model(config, stated).layout.optional
    kept = tuple(b for b in blocks if b in SUPPORTED_BLOCKS)
    filt = config.filter.model_copy(update={"states": kept})
    return config.model_copy(update={"filter": filt}), tuple(
        b for b in blocks if b not in SUPPORTED_BLOCKS
    )


def _noise(sigma: FloatArray, robust: float | None) -> Any:
    base = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(sigma, dtype=float))
    if robust is None:
        return base
    return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(robust), base)


class _Builder:
    """The graph and initial values over a prepared input."""

    def __init__(self, inp: SmootherInput, config: EskfConfig) -> None:
        self.inp, self.config = inp, config
        self.layout = L = inp.model.layout
        _check_layout(L)
        self.sensors = SensorMap(inp.model, inp.sensors.vector(L))
        self.has_static = self.sensors.p > 0
        self.chart: Chart = make_chart(inp)
        self.earth = earth_model(inp.frame, inp.gravity)
        m = inp.model
        self.pre = Preintegrator(
            inp,
            self.chart,
            m.arw,
            m.vrw,
            config.gaps.rate_sigma_deg_per_s * units.DEG,
            config.gaps.accel_sigma_m_per_s2,
        )
        self.K = inp.keyframes.size
        # keyframes per copy of the static vector (graph.flexure_key): copies for iSAM2 only
        self.segment = FLEXURE_SEGMENT if config.smoother.mode == "incremental" else self.K
        # the frame terms of the bias factors (_frame_terms), with smoother.frame_couplings
        self.frame_coupled = config.smoother.frame_couplings and inp.frame != "flat"
        self.intervals: list[Interval] = []
        self.graph = gtsam.NonlinearFactorGraph()
        self.values = gtsam.Values()
        # what becomes known at each keyframe, for the incremental modes
        self.stage_graphs = [gtsam.NonlinearFactorGraph() for _ in range(self.K)]
        self.stage_values = [gtsam.Values() for _ in range(self.K)]
        self.aiding: list[_Factor] = []
        self.gains: list[FloatArray] = []
        prob = config.gating.probability
        self.huber = (
            {d: math.sqrt(float(chi2.ppf(prob, d))) for d in (3,)}
            if config.smoother.robust
            else None
        )

    def _add(self, stage: int, factor: Any) -> None:
        self.graph.add(factor)
        self.stage_graphs[stage].add(factor)

    def _insert(self, stage: int, key: int, value: Any) -> None:
        self.values.insert(key, value)
        self.stage_values[stage].insert(key, value)

    def G(self, e: int) -> FloatArray:
        """Effective bias (GTSAM order) of interval ``e`` per unit of ``S``, (6, p)."""
        return self.gains[e]

    def build(self, progress: Callable[[int], None] | None = None) -> None:
        inp = self.inp
        K = self.K
        for e in range(K - 1):
            iv = self.pre.interval(e)
            self.intervals.append(iv)
            k0, k1 = int(inp.keyframes[e]), int(inp.keyframes[e + 1])
            start = gtsam.NavState(gtsam.Rot3(self.chart.C[e]), self.chart.p[e], self.chart.v[e])
            self.gains.append(
                self.sensors.gain(
                    inp.phi[k0:k1],
                    inp.dv_b[k0:k1],
                    inp.regressor[k0:k1],
                    iv.pim,
                    start,
                    iv.g,
                    None if inp.rectification is None else inp.rectification[k0:k1],
                )
            )
            if progress is not None:
                progress(int(inp.keyframes[e + 1] - inp.keyframes[e]) * round(inp.T / inp.h))
        self._initial_values()
        self._prior()
        for e, iv in enumerate(self.intervals):
            self._add(e + 1, gtsam.ImuFactor(X(e), V(e), X(e + 1), V(e + 1), B(e), iv.pim))
        self._bias_factors()
        for e in range(1, K):
            for a in inp.aiding.get(int(inp.keyframes[e]), []):
                self._aiding(e, a)

    # --- values and priors ---------------------------------------------------------------
    def _residual_params(self, k: int) -> FloatArray:
        """The filter's sensor estimates at step ``k`` minus the fixed ones, (n - 9,)."""
        return self.inp.nominal_params[k] - self.inp.sensors.vector(self.layout)

    def _initial_values(self) -> None:
        inp, ch = self.inp, self.chart
        zero = gtsam.Values()
        S0 = self.sensors.split(self._residual_params(inp.steps))[1]
        if self.has_static:
            self._insert(0, F, S0)
            zero.insert(F, np.zeros(self.sensors.p))
        for e in range(self.K):
            self._insert(e, X(e), gtsam.Pose3(gtsam.Rot3(ch.C[e]), ch.p[e]))
            self._insert(e, V(e), ch.v[e])
            # the frame terms of the bias factors are linear about the nominal (_frame_terms)
            zero.insert(X(e), gtsam.Pose3(gtsam.Rot3(ch.C[e]), ch.p[e]))
            zero.insert(V(e), ch.v[e])
            if self.has_static and flexure_copy_starts(e, self.segment):
                self._insert(e, flexure_key(e, self.segment), S0)
                zero.insert(flexure_key(e, self.segment), np.zeros(self.sensors.p))
            if e < self.K - 1:
                x = self.sensors.split(self._residual_params(int(inp.keyframes[e])))[0]
                # at the nominal the departure from the interval's path is its jump
                eff = x + self.G(e) @ S0 + self._frame_terms(e)[1]
                self._insert(e + 1, B(e), gtsam.imuBias.ConstantBias(eff[0:3], eff[3:6]))
                zero.insert(B(e), gtsam.imuBias.ConstantBias())
        self.zero = zero

    def _prior(self) -> None:
        """The initial state's prior: its full covariance (attitude, velocity, position)."""
        ch = self.chart
        P0 = self.inp.initial.covariance()
        C = ch.C[0]
        # error state (dth_n, dv, dr_n) from the tangents of X(0) (rotation, translation in
        # body axes) and V(0), whitened by the prior: a linear factor about the initial values
        J_X, J_V = np.zeros((9, 6)), np.zeros((9, 3))
        J_X[0:3, 0:3], J_X[6:9, 3:6], J_V[3:6] = C, C, np.eye(3)
        W = np.linalg.inv(np.linalg.cholesky(P0))
        start = gtsam.Values()
        start.insert(X(0), gtsam.Pose3(gtsam.Rot3(C), ch.p[0]))
        start.insert(V(0), ch.v[0])
        jf = gtsam.JacobianFactor(
            X(0), W @ J_X, V(0), W @ J_V, np.zeros(9), gtsam.noiseModel.Unit.Create(9)
        )
        self._add(0, gtsam.LinearContainerFactor(jf, start))
        if self.has_static:
            sig = self.sensors.sigma_static
            self._add(
                0,
                gtsam.PriorFactorVector(
                    F, np.zeros(sig.size), gtsam.noiseModel.Diagonal.Sigmas(sig)
                ),
            )

    def _linear(
        self,
        stage: int,
        keys: list[tuple[int, FloatArray]],
        sigma: FloatArray,
        b: FloatArray | None = None,
        frame: tuple[list[tuple[int, FloatArray]], FloatArray] | None = None,
    ) -> None:
        """A linear factor ``sum A_k x_k - b ~ N(0, diag sigma^2)`` about the nominal point.

        ``frame``: frame terms and their constant (``_frame_terms``) added to the
        sum.
        """
        if frame is not None and frame[0]:
            terms, const = frame
            keys = keys + terms
            b = (np.zeros(sigma.size) if b is None else b) - const
        self._add(stage, gtsam.LinearContainerFactor(linear_factor(keys, sigma, b), self.zero))

    def _frame_terms(
        self, e: int, left: FloatArray | float = 1.0
    ) -> tuple[list[tuple[int, FloatArray]], FloatArray]:
        """``left`` times the frame part ``H_e d_e`` of interval ``e``'s effective bias.

        ``d_e = [dr; dv]`` is the state's departure from the interval's nominal
        path, the filter's mechanization from the nominal at keyframe ``e``
        (what the interval's IMU factor is linearized about), taken at the
        interval's end, keyframe ``e + 1`` (over one interval it changes by far
        less than itself; the end keeps every factor of a stage on the keyframes
        its causal covariances still hold). The nominal of keyframe ``e + 1`` is
        the filter's state after its correction there, away from where the
        interval's mechanization ends by that correction (``Interval.jump``), so
        ``d_e = [C t; v] - nominal_(e + 1) + jump_e`` with ``t`` and ``v`` the
        tangents of ``X(e + 1)`` (translation in body axes: ``dr = C t``) and
        ``V(e + 1)``. Returns the terms over those keys and the constant
        ``left H_e jump_e``; none on a flat frame.
        """
        if not self.frame_coupled:
            return [], np.zeros(6)
        iv = self.intervals[e]
        H = left * iv.frame if isinstance(left, float) else left @ iv.frame
        AX = np.zeros((6, 6))
        AX[:, 3:6] = H[:, 0:3] @ self.chart.C[e + 1]
        const: FloatArray = H @ iv.jump
        return [(X(e + 1), AX), (V(e + 1), H[:, 3:6])], const

    def frame_departure(self, e: int, sol: gtsam.Values) -> FloatArray:
        """``H_e d_e`` at a solution (``_frame_terms``), (6,)."""
        if not self.frame_coupled:
            return np.zeros(6)
        ch, iv = self.chart, self.intervals[e]
        dr = np.asarray(sol.atPose3(X(e + 1)).translation()) - ch.p[e + 1]
        dv = sol.atVector(V(e + 1)) - ch.v[e + 1]
        out: FloatArray = iv.frame @ (np.concatenate([dr, dv]) + iv.jump)
        return out

    def _bias_factors(self) -> None:
        """The prior of the biases' moving part and its transitions (``sensors`` module)."""
        I6 = np.eye(6)
        sm = self.sensors
        E = len(self.intervals)
        # the moving part is B - G S - H d (graph.frame_bias_gain, _frame_terms)
        static0 = [(F, -self.G(0))] if self.has_static else []
        self._linear(1, [(B(0), I6), *static0], sm.sigma_moving, frame=self._frame_terms(0, -1.0))
        if self.has_static:
            step = CHAIN_SIGMA * sm.sigma_static
            eye = np.eye(sm.p)
            for e in range(1, self.K):
                if flexure_copy_starts(e, self.segment):
                    now, before = flexure_key(e, self.segment), flexure_key(e - 1, self.segment)
                    self._linear(e, [(now, eye), (before, -eye)], step)
        for e in range(E - 1):
            dt = 0.5 * (self.intervals[e].dt + self.intervals[e + 1].dt)
            a, sig, c = sm.transition(dt)
            A = np.diag(a)
            walk = [(B(e + 1), I6), (B(e), -A)]
            if self.has_static:
                dG = self.G(e + 1) - A @ self.G(e)
                walk.append((flexure_key(e + 1, self.segment), -dG))
            t_next, c_next = self._frame_terms(e + 1, -1.0)
            t_this, c_this = self._frame_terms(e, A)
            self._linear(e + 2, walk, sig, c, frame=(t_next + t_this, c_next + c_this))

    # --- aiding ----------------------------------------------------------------------------
    def _nav_point(self, e: int) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Nominal ``C``, velocity, acceleration and body rate at keyframe ``e``."""
        inp, ch = self.inp, self.chart
        k = int(inp.keyframes[e])
        k_prev = int(inp.keyframes[e - 1])
        a = (inp.nominal[k, 3:6] - inp.nominal[k - 1, 3:6]) / inp.T
        n = inp.nominal[k]
        lat, h = self.earth.lat_h(n[0:3])
        w_in = self.earth.earth_rate_n(lat) + self.earth.transport_rate_n(lat, h, n[3:6])
        mean_rate = inp.phi[k_prev:k].sum(axis=0) / ((k - k_prev) * inp.T)
        w_nb_b = mean_rate - ch.C[e].T @ w_in
        return ch.C[e], ch.v[e], a, w_nb_b

    def _aiding(self, e: int, a: Aiding) -> None:
        inp, ch = self.inp, self.chart
        ob = inp.problem.observation(a)
        k = int(inp.keyframes[e])
        dt = a.t - (inp.t0 + k * inp.T)
        C, v, acc, w = self._nav_point(e)
        hub = None if self.huber is None else self.huber[3]
        sig = np.asarray(ob.sigma, dtype=np.float64)
        fac: Any
        if a.stream == "gnss_position":
            assert ob.lever_arm_b is not None
            z = ch.p[e] + self.earth.offset(ch.position[e], ob.value)
            z = z - v * dt - 0.5 * acc * dt * dt
            fac = gtsam.GPSFactorArm(X(e), z, ob.lever_arm_b, _noise(sig, hub))
        elif a.stream == "gnss_velocity":
            assert ob.lever_arm_b is not None
            k_prev = int(inp.keyframes[e - 1])
            # the antenna is on the airframe: the block's vibration velocity adds to its noise
            sig = np.sqrt(np.square(sig) + vibration_variance(inp.nominal[k_prev + 1 : k + 1, 3:6]))
            z = ob.value - acc * dt - C @ np.cross(w, ob.lever_arm_b)
            fac = gtsam.PriorFactorVector(V(e), z, _noise(sig, hub))
        elif a.stream == "attitude":
            C_ref = quat_to_dcm(ob.value) @ rotvec_to_dcm(-w * dt)
            fac = gtsam.PoseRotationPrior3D(X(e), gtsam.Rot3(C_ref), _noise(sig, hub))
        elif a.stream == "zero_velocity":
            fac = gtsam.PriorFactorVector(V(e), ob.value - acc * dt, _noise(sig, hub))
        else:
            z = ch.p[e] + self.earth.offset(ch.position[e], ob.value) - v * dt
            fac = gtsam.GPSFactor(X(e), z, _noise(sig, hub))
        self._add(e, fac)
        self.aiding.append(_Factor(a.stream, a.t, fac, sig, e))


def _optimize(
    graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, max_iterations: int
) -> tuple[gtsam.Values, dict[str, Any], str]:
    """Levenberg-Marquardt (QR) from ``values``, and a reason if it failed."""
    params = gtsam.LevenbergMarquardtParams()
    params.setLinearSolverType("MULTIFRONTAL_QR")
    params.setMaxIterations(max_iterations)
    params.setRelativeErrorTol(1e-10)
    params.setAbsoluteErrorTol(1e-12)
    e0 = graph.error(values)
    opt = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    result = opt.optimize()
    it, e1 = int(opt.iterations()), float(graph.error(result))
    info = {"iterations": it, "initial_error": float(e0), "final_error": e1}
    reason = ""
    if not math.isfinite(e1):
        reason = f"Levenberg-Marquardt ended with a non-finite error after {it} iterations"
    elif it >= max_iterations:
        reason = (
            f"Levenberg-Marquardt did not converge in {it} iterations (error {e1:.6g}); "
            "raise smoother.max_iterations"
        )
    elif e1 > e0 * (1.0 + 1e-9):
        reason = f"Levenberg-Marquardt raised the error from {e0:.6g} to {e1:.6g}"
    elif it == 0 and e0 > 1e-6 * max(1.0, float(graph.size())):
        reason = f"Levenberg-Marquardt made no step from an initial error of {e0:.6g}"
    return result, info, reason


def _error_jacobian(b: _Builder, interval: int, C: FloatArray) -> FloatArray:
    """Tangent of ``(X, V, B(interval), F)`` at a keyframe to the error state, (n, 15 + p).

    ``C`` is the keyframe's attitude, ``interval`` the keyframe interval whose
    effective bias the keyframe's sensor states are read from.
    """
    L = b.layout
    n = L.size
    J = np.zeros((n, 15 + b.sensors.p))
    J[L.slice("attitude"), 0:3] = C
    J[L.slice("position"), 3:6] = C
    J[L.slice("velocity"), 6:9] = np.eye(3)
    J[L.sensors, 9:] = b.sensors.sensor_jacobian(b.G(interval))
    if b.frame_coupled:
        # the moving part is B - G S - H [dr; dv] of the interval's end (_Builder._frame_terms),
        # taken here with the keyframe's own departure (they differ by far less than it)
        H = b.intervals[interval].frame
        rows = L.sensors.start + b.sensors.moving
        J[rows, 3:6] = -H[:, 0:3] @ C
        J[rows, 6:9] = -H[:, 3:6]
    return J


def run_smoother(
    src: DataSource,
    config: EskfConfig,
    *,
    initial: InitialState | None = None,
    progress: Callable[[int], None] | None = None,
    filter_run: eskf.EskfResult | None = None,
) -> eskf.EskfResult:
    """Smooth a data set with GTSAM (see the module docstring).

    Parameters
    ----------
    src : DataSource
    config : EskfConfig
        ``config.smoother`` selects the mode: ``"batch"`` (Levenberg-Marquardt),
        ``"incremental"`` (iSAM2) or ``"fixed-lag"`` (each keyframe as the
        incremental fixed-lag smoother had it when it left the window).
    initial : InitialState, optional
        Start here instead of where ``config.initial`` says.
    progress : callable, optional
        Called with the number of IMU samples read since the last call (each
        sample is read twice: by the filter pass of the initial guess, then by
        the preintegration).
    filter_run : EskfResult, optional
        A filter run of the same data, configuration and initial state: the
        initial values and nominal path (otherwise one is run).

    Returns
    -------
    EskfResult
        ``method = "gtsam"``; ``status = "failed"`` with the reason when the
        optimizer did not converge.
    """
    left_out: tuple[str, ...] = ()
    if config.filter.states is not None:  # refused before the filter pass
        _check_layout(StateLayout(config.filter.states))
    else:
        config, left_out = smoother_states(config, src.info.sensor_model)
    mode = config.smoother.mode
    inp = prepare(src, config, initial, progress, filter_run)
    b = _Builder(inp, config)
    b.build(progress)
    stages = list(zip(b.stage_graphs, b.stage_values, strict=True))
    lagged: LaggedEstimates | None = None
    try:
        if mode == "batch":
            sol, info, reason = _optimize(b.graph, b.values, config.smoother.max_iterations)
        elif mode == "incremental":
            sol, info = run_isam2(stages)
            reason = _check_error(b.graph, b.values, sol, info)
        else:
            t = inp.t0 + inp.T * inp.keyframes.astype(np.float64)
            longest = float(np.diff(t).max()) if t.size > 1 else 0.0
            if config.smoother.lag_s < 2.0 * longest:
                raise DataError(
                    f"smoother.lag_s = {config.smoother.lag_s:g} s is shorter than two keyframe "
                    f"intervals ({longest:g} s each at most); raise it",
                    field="smoother.lag_s",
                )
            lagged, info = run_fixed_lag(stages, t, config.smoother.lag_s, b.has_static)
            sol = lagged.values
            # keyframes reported at different updates do not form one solution of the whole
            # graph, so only the last window's own error is checked
            w = info["window_error"]
            info.update(initial_error=float(b.graph.error(b.values)), final_error=w, iterations=0)
            reason = (
                "" if math.isfinite(w) else "the fixed-lag window ended with a non-finite error"
            )
    except RuntimeError as exc:
        # GTSAM's own failures (an indeterminate system, a missing key): the run is failed,
        # the filter's solution stands in as the smoother's values
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        sol, lagged = b.values, None
        info = {"iterations": 0, "initial_error": float(b.graph.error(b.values))}
        info["final_error"] = info["initial_error"]
        reason = f"GTSAM {mode} failed: {first}"
    info["mode"] = mode
    status = "failed" if reason else "ok"
    result = _result(b, sol, info, status, reason, lagged)
    if left_out:
        result.counts["grade_blocks_not_carried"] = list(left_out)
    return result


def _check_error(
    graph: gtsam.NonlinearFactorGraph,
    initial: gtsam.Values,
    sol: gtsam.Values,
    info: dict[str, Any],
) -> str:
    """The error of the whole graph at an incremental solution, and a reason if it is bad."""
    e0, e1 = float(graph.error(initial)), float(graph.error(sol))
    info.update(initial_error=e0, final_error=e1, iterations=0)
    if not math.isfinite(e1):
        return "the incremental solution has a non-finite error"
    if e1 > e0 * (1.0 + 1e-9):
        return f"the incremental solution raised the error from {e0:.6g} to {e1:.6g}"
    return ""


def _result(
    b: _Builder,
    sol: gtsam.Values,
    info: dict[str, Any],
    status: str,
    reason: str,
    lagged: LaggedEstimates | None = None,
) -> eskf.EskfResult:
    inp, ch, L = b.inp, b.chart, b.layout
    K, n = b.K, L.size
    # --- keyframe states ---------------------------------------------------------------------
    C = np.empty((K, 3, 3))
    pos, vel = np.empty((K, 3)), np.empty((K, 3))
    for e in range(K):
        pose = sol.atPose3(X(e))
        C[e] = pose.rotation().matrix()
        pos[e] = ch.geodetic(e, np.asarray(pose.translation()), b.earth)
        vel[e] = sol.atVector(V(e))
    sm = b.sensors
    S_end = sol.atVector(F) if b.has_static else np.zeros(0)
    fixed = inp.sensors.vector(L)
    params = np.empty((K, n - 9))
    for e in range(K):
        # a fixed-lag run reports each keyframe with the static vector it had then
        S = lagged.beta[e] if lagged is not None and b.has_static else S_end
        bias = sol.atConstantBias(B(min(e, K - 2)))
        eff = np.concatenate([bias.accelerometer(), bias.gyroscope()])
        moving = eff - b.G(min(e, K - 2)) @ S - b.frame_departure(min(e, K - 2), sol)
        params[e] = fixed + sm.join(moving, S)
    # --- marginals ---------------------------------------------------------------------------
    # the prior: the filter's initial covariance (the graph's priors are the same)
    P0 = np.zeros((n, n))
    P0[L.navigation, L.navigation] = inp.initial.covariance()
    P0[L.sensors, L.sensors] = np.diag(np.square(np.asarray(inp.model.prior_sigma, dtype=float)))
    P = np.full((K, n, n), np.nan)
    P_causal = np.full((K, n, n), np.nan)
    sigma = np.full((K, n), np.nan)
    if status == "ok":
        try:
            if lagged is None:
                _marginals(b, sol, C, P)
            else:
                for e in range(K):
                    J = _error_jacobian(b, min(e, K - 2), C[e])
                    P[e] = J @ lagged.covariance[e] @ J.T
            P_causal[0] = P0  # keyframe 0 has no aiding: its prior
            _causal_marginals(b, sol, C, P_causal)
            # after the start the solution's attitude also carries the bounded error of
            # gyro pulse quantization, which no factor carries (as the filter reports it)
            att = L.slice("attitude")
            P[1:, att, att] += inp.model.attitude_output_variance * np.eye(3)
            P_causal[1:, att, att] += inp.model.attitude_output_variance * np.eye(3)
            sigma = np.sqrt(np.maximum(np.diagonal(P, axis1=1, axis2=2), 0.0))
            if not np.all(np.isfinite(sigma)) or not np.all(np.isfinite(P_causal)):
                raise np.linalg.LinAlgError("non-finite marginal covariance")
        except (RuntimeError, np.linalg.LinAlgError, KeyError) as exc:
            status, reason = "failed", f"marginal covariances failed: {exc}"
    # --- navigation rate ---------------------------------------------------------------------
    nav_pos, nav_v, nav_q = _carry(b, C, pos, vel, sol)
    steps = inp.steps
    nav_t = inp.t0 + inp.T * np.arange(1, steps + 1, dtype=np.float64)
    kt: FloatArray = inp.t0 + inp.T * inp.keyframes.astype(np.float64)
    nav_sigma = np.empty((steps, 9))
    for c in range(9):
        nav_sigma[:, c] = np.interp(nav_t, kt, sigma[:, c])
    # --- what the smoother changed from its initial values, in the error convention -----------
    dx = np.zeros((K, n))
    dx[:, L.slice("attitude")] = dcm_to_rotvec(C @ np.transpose(ch.C, (0, 2, 1)))
    dx[:, L.slice("velocity")] = vel - ch.v
    dx[:, L.slice("position")] = b.earth.offset(ch.position, pos)
    dx[:, 9:] = params - inp.nominal_params[inp.keyframes]
    innovations = _residuals(b, sol)
    gate = b.config.gating.probability
    rejected: dict[str, int] = {}
    if b.huber is not None:
        for stream, log in innovations.items():
            n_out = int(np.count_nonzero(~log["accepted"].astype(bool)))
            if n_out:
                rejected[stream] = n_out
    counts: dict[str, Any] = {
        "rejected": rejected,
        **inp.counts,
        "covariance_repairs": 0,
        "epochs": K,
        "nav_steps": steps,
        "mode": info["mode"],
        "keyframes": K,
        "lm_iterations": info["iterations"],
        "lm_initial_error": info["initial_error"],
        "lm_final_error": info["final_error"],
        **{k: v for k, v in info.items() if k.startswith("update_ms")},
        "max_frame_correction": float(
            max((np.abs(i.correction).max() for i in b.intervals), default=0.0)
        ),
        "max_frame_residual": float(max((i.residual for i in b.intervals), default=0.0)),
        "frame_couplings": b.frame_coupled,
        "gate_probability": gate,
    }
    return eskf.EskfResult(
        layout=L,
        frame=inp.frame,
        nav_t=nav_t,
        nav_position=nav_pos,
        nav_v=nav_v,
        nav_q=nav_q,
        nav_sigma=nav_sigma,
        epoch_t=kt,
        epoch_index=inp.keyframes.copy(),
        epoch_dx=dx,
        epoch_params=params,
        epoch_sigma=sigma,
        P_post=P,
        P_prior=np.zeros((0, n, n)),
        Phi=np.zeros((0, n, n)),
        innovations=innovations,
        status=status,
        reason=reason,
        initialization=inp.initial.summary,
        counts=counts,
        smoothed={
            "t": kt,
            "position": pos,
            "v_n": vel,
            "q_nb": dcm_to_quat(C),
            "params": params,
            "dx": dx,
            "sigma": sigma,
        },
        method="gtsam",
        P0=P0,
        P_causal=P_causal,
    )


def _keyframe_keys(b: _Builder, e: int, interval: int) -> list[int]:
    """Keys whose joint covariance gives keyframe ``e``'s state (``_error_jacobian``)."""
    return [X(e), V(e), B(interval)] + ([F] if b.has_static else [])


def _marginals(b: _Builder, sol: gtsam.Values, C: FloatArray, P: FloatArray) -> None:
    K = b.K
    lin = b.graph.linearize(sol)
    p = b.sensors.p
    order: list[int] = []
    dims: dict[int, int] = {}
    groups: list[list[int]] = []
    for e in range(K):
        keys = [X(e), V(e)]
        dims[X(e)], dims[V(e)] = 6, 3
        if e < K - 1:
            keys.append(B(e))
            dims[B(e)] = 6
        f = flexure_key(e, b.segment)
        if b.has_static and flexure_copy_ends(e, K, b.segment) and f != F:
            keys.append(f)
            dims[f] = p
        order += keys
        groups.append(_keyframe_keys(b, e, min(e, K - 2)))
    if b.has_static:
        order.append(F)
        dims[F] = p

    def joint(e: int, cov: FloatArray) -> None:
        # GTSAM's Pose3 tangent is (rotation, translation) in body axes
        J = _error_jacobian(b, min(e, K - 2), C[e])
        P[e] = J @ cov @ J.T
        P[e] = 0.5 * (P[e] + P[e].T)

    backward_covariances(lin, order, dims, groups, joint)


def _causal_marginals(b: _Builder, sol: gtsam.Values, C: FloatArray, P: FloatArray) -> None:
    """Each keyframe's covariance given the data up to it, at the solution ``sol``."""

    def frontier(e: int) -> list[int]:
        keys = (
            _keyframe_keys(b, e, e - 1) if e > 0 else [X(0), V(0)] + ([F] if b.has_static else [])
        )
        # the static vector through the copy that later stages use (graph.flexure_key): the
        # copies are one vector to a millionth of its prior, and two of them in one frontier
        # would take its QR factor beyond double precision
        return [flexure_key(e, b.segment) if k == F else k for k in keys]

    def joint(e: int, cov: FloatArray) -> None:
        J = _error_jacobian(b, e - 1, C[e])
        P[e] = J @ cov @ J.T
        P[e] = 0.5 * (P[e] + P[e].T)

    causal_covariances(b.stage_graphs, sol, frontier, joint)


def _carry(
    b: _Builder,
    C: FloatArray,
    pos: FloatArray,
    vel: FloatArray,
    sol: gtsam.Values,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The navigation-rate solution: each keyframe carried over its interval."""
    inp = b.inp
    steps = inp.steps
    out = np.empty((steps, 10))
    q = dcm_to_quat(C)
    for e in range(b.K - 1):
        k0, k1 = int(inp.keyframes[e]), int(inp.keyframes[e + 1])
        # the mechanization has the frame rates of the state itself: the frame part of the
        # effective bias stays out
        bias = sol.atConstantBias(B(e))
        frame = b.frame_departure(e, sol)
        b_a, b_g = bias.accelerometer() - frame[0:3], bias.gyroscope() - frame[3:6]
        sl = slice(k0, k1)
        phi = inp.phi[sl] - b_g * inp.T
        dv = inp.dv_b[sl] - b_a * inp.T
        dp = inp.dp_b[sl] - 0.5 * inp.T * inp.T * b_a
        start = np.concatenate([pos[e], vel[e], q[e]])
        previous = vel[e] - (inp.nominal[k0, 3:6] - inp.nominal[k0 - 1, 3:6]) if k0 > 0 else None
        out[k0:k1] = mechanize(inp, start, previous, phi, dv, dp)
        # the keyframe itself is the smoother's solution
        out[k1 - 1, 0:3], out[k1 - 1, 3:6] = pos[e + 1], vel[e + 1]
        out[k1 - 1, 6:10] = q[e + 1]
    return out[:, 0:3].copy(), out[:, 3:6].copy(), out[:, 6:10].copy()


def _residuals(b: _Builder, sol: gtsam.Values) -> dict[str, dict[str, FloatArray]]:
    logs: dict[str, eskf.InnovationLog] = {}
    gate = {3: float(chi2.ppf(b.config.gating.probability, 3))}
    for f in b.aiding:
        err = np.asarray(f.factor.unwhitenedError(sol), dtype=float)
        y = -err
        if f.stream == "attitude":
            y = sol.atPose3(X(f.keyframe)).rotation().matrix() @ y
        w = err / f.sigma
        nis = float(w @ w)
        log = logs.setdefault(f.stream, eskf.InnovationLog())
        log.t.append(f.t)
        log.y.append(y)
        log.sigma.append(f.sigma)
        log.nis.append(nis)
        log.accepted.append(b.huber is None or nis <= gate[3])
    return {k: v.arrays() for k, v in logs.items()}
