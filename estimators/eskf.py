r"""Error-state Kalman filter of a strapdown INS augmented with the flexure coefficients.

A back end over the prepared problem of :mod:`flexobs.estimators.problem`.
Two rates. The front end's kHz stage (:meth:`~flexobs.estimators.problem.KhzStage.next`)
applies the filter's *current* sensor estimates to the raw samples and forms
the navigation-rate increments and the flexure regressors ``Phi_i``: the
filter is closed loop. The navigation rate
(:mod:`flexobs.estimators._kernel`, compiled) advances the strapdown solution
and accumulates the error transition ``Phi`` and process noise ``Q`` of every
step. At each *filter epoch* (every measurement, and at least every
``filter.epoch_interval_s``) filterpy predicts the covariance over the stretch
with the accumulated ``Phi`` and ``Q`` (the product of the per-step
transitions, so the same discrete system as predicting at every step) and
applies the measurement updates in Joseph form; the estimate is fed back into
the navigation solution and the sensor estimates and the error state reset to
zero.

The run loop (:func:`run`) is split along its seams: :class:`Eskf` holds the
filter state (predict, innovation, update, feedback); :class:`Gate` decides
which innovations are used; :class:`InnovationLogs` records them;
:class:`Watchdog` decides whether the run has failed, and why;
:class:`_Recorder` assembles the :class:`EskfResult`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np
from filterpy.kalman import predict as kf_predict
from filterpy.kalman import update as kf_update
from numpy.typing import NDArray
from scipy.stats import chi2

from flexobs.estimators import measurements as meas
from flexobs.estimators.alignment import InitialState
from flexobs.estimators.compensation import SensorEstimates
from flexobs.estimators.config import EskfConfig, WatchdogSection
from flexobs.estimators.problem import (
    DataSource,
    Intervals,
    Observation,
    Problem,
    prepare,
)
from flexobs.estimators.propagation import correct_nav, noise_vector, propagate_stretch
from flexobs.estimators.state import NAV, NAV_ERROR_SIZE, NAV_SIZE, NAV_SOLUTION_SIZE, StateLayout
from flexobs.models import units
from flexobs.models.earth import EarthModel
from flexobs.models.rotations import quat_to_dcm, skew

FloatArray = NDArray[np.float64]


@dataclass
class InnovationLog:
    """Innovations of one aiding stream at its own times."""

    t: list[float] = field(default_factory=list)
    y: list[FloatArray] = field(default_factory=list)
    sigma: list[FloatArray] = field(default_factory=list)
    nis: list[float] = field(default_factory=list)
    accepted: list[bool] = field(default_factory=list)

    def arrays(self) -> dict[str, FloatArray]:
        d = len(self.y[0]) if self.y else 3
        return {
            "t": np.array(self.t, dtype=float),
            "residual": np.array(self.y, dtype=float).reshape(-1, d),
            "sigma": np.array(self.sigma, dtype=float).reshape(-1, d),
            "nis": np.array(self.nis, dtype=float),
            "accepted": np.array(self.accepted, dtype=bool),
        }


class InnovationLogs:
    """The innovation log of every aiding stream, in the order streams first appear."""

    def __init__(self) -> None:
        self.streams: dict[str, InnovationLog] = {}

    def record(
        self, stream: str, t: float, y: FloatArray, sigma: FloatArray, nis: float, accepted: bool
    ) -> None:
        log = self.streams.setdefault(stream, InnovationLog())
        log.t.append(t)
        log.y.append(y)
        log.sigma.append(sigma)
        log.nis.append(nis)
        log.accepted.append(accepted)

    def arrays(self) -> dict[str, dict[str, FloatArray]]:
        return {name: log.arrays() for name, log in self.streams.items()}


@dataclass
class EskfResult:
    """The output of one filter run (``docs/estimation.md`` has the file layout).

    Navigation rate: ``nav_*`` (m,). Filter epochs: ``epoch_*`` (K,), with the
    correction applied at each epoch (``epoch_dx``, the error-state estimate
    before the reset), the posterior sensor estimates and the posterior 1-sigma
    of every state; ``P_post``, ``P_prior`` and ``Phi`` for the smoother.
    The filter's linearisation along the run, for the observability analysis
    (:mod:`flexobs.estimators.observability`): ``P0`` (n, n) the initial
    covariance, ``Q`` (K, n, n) the process noise accumulated into each
    epoch's prediction (``P_prior[k] = Phi[k] P_post[k-1] Phi[k]^T + Q[k]``, less the
    ``attitude_output_variance`` on the attitude diagonal of both)
    and ``information`` (K, n, n) the sum of ``H^T R^-1 H`` of the
    measurements used at each epoch.
    """

    layout: StateLayout
    frame: str
    nav_t: FloatArray
    nav_position: FloatArray
    nav_v: FloatArray
    nav_q: FloatArray
    nav_sigma: FloatArray
    epoch_t: FloatArray
    epoch_index: NDArray[np.int64]
    epoch_dx: FloatArray
    epoch_params: FloatArray
    epoch_sigma: FloatArray
    P_post: FloatArray
    P_prior: FloatArray
    Phi: FloatArray
    innovations: dict[str, dict[str, FloatArray]]
    status: str
    reason: str
    initialization: str
    counts: dict[str, Any]
    smoothed: dict[str, FloatArray] | None = None
    method: str = "eskf"
    """Which estimator made it: ``"eskf"`` or ``"gtsam"``."""
    P0: FloatArray | None = None
    Q: FloatArray | None = None
    information: FloatArray | None = None
    P_causal: FloatArray | None = None
    """A smoother's covariance at each epoch given the data up to it (K, n, n), when its
    ``P_post`` holds its smoothed marginals; None for the filter, whose ``P_post`` is causal."""
    attitude_output_variance: float = 0.0
    """The bounded attitude error of gyro pulse quantization, rad^2 per axis
    (:attr:`~flexobs.estimators.config.FilterModel.attitude_output_variance`): inside
    ``P_post``, ``P_prior``, ``epoch_sigma`` and ``nav_sigma`` (the solution's error),
    not in the state the transitions ``Phi`` and ``Q`` carry."""

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def final_parameters(self, smoothed: bool = False) -> tuple[FloatArray, FloatArray]:
        """Sensor estimates and their 1-sigma at the last epoch, SI, shape (layout.sensor_size,).

        ``smoothed=True`` takes them from the RTS solution when there is one.
        """
        sensors = self.layout.sensors
        if smoothed and self.smoothed is not None:
            return self.smoothed["params"][-1], self.smoothed["sigma"][-1, sensors]
        return self.epoch_params[-1], self.epoch_sigma[-1, sensors]


@dataclass(frozen=True)
class Innovation:
    """An innovation before the gate: NIS (inf when ``S`` is not positive definite) and
    the innovation 1-sigma ``sqrt(diag S)``, shape (d,)."""

    nis: float
    sigma: FloatArray


class Eskf:
    """The filter's state between epochs; :func:`run` drives it."""

    def __init__(self, problem: Problem) -> None:
        model, init = problem.model, problem.initial
        self.model = model
        self.layout = L = model.layout
        self.flat = problem.info.frame == "flat"
        self.earth = problem.earth
        self.gravity = float(problem.info.gravity)
        self.T, self.h = problem.timing.T, problem.timing.h
        n = L.size
        self.nav = np.zeros(NAV_SIZE)
        self.nav[NAV.position] = init.position
        self.nav[NAV.velocity] = init.v_n
        self.nav[NAV.quaternion] = init.q_nb
        self.sensors = init.sensors or SensorEstimates()
        P = np.zeros((n, n))
        # attitude, velocity, position: the order of the navigation errors in every layout
        P[L.navigation, L.navigation] = init.covariance()
        P[L.sensors, L.sensors] = np.diag(np.square(model.prior_sigma))
        self.P = P
        self.x = np.zeros(n)
        self.noise = noise_vector(model.arw, model.vrw, self.h, *problem.gap_noise)
        self.q_sensor = np.asarray(model.random_walk, dtype=float)
        self.decay = model.decay(self.T)
        self.attitude_output_variance = float(model.attitude_output_variance)
        self.markov_times = model.markov_times()
        self.mean_rate = np.zeros(3)
        self.vibration_var = np.zeros(3)
        self.last_a = np.zeros(3)
        self.repairs = 0
        self.last_Q = np.zeros((n, n))
        self.information = np.zeros((n, n))
        """``sum H^T R^-1 H`` of the measurements used since the last prediction."""

    def predict(self, intervals: Intervals) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Run whole navigation intervals; returns their states, 1-sigma and the stretch's Phi."""
        m = intervals.count
        v_before = self.nav[NAV.velocity].copy() if m == 1 else None
        st = propagate_stretch(
            flat=self.flat,
            gravity=self.gravity,
            T=self.T,
            nav=self.nav,
            intervals=intervals,
            noise=self.noise,
            q_sensor=self.q_sensor,
            layout=self.layout,
            P0=self.P,
            decay=self.decay,
        )
        # the expectation of a Gauss-Markov bias decays between updates
        self.sensors.decay(m * self.T, *self.markov_times)
        out_nav, out_sig, Phi, Q = st.nav, self.output_sigma(st.sigma), st.Phi, st.Q
        self.x, self.P = kf_predict(self.x, self.P, Phi, Q)
        self.last_Q = Q
        self.information = np.zeros_like(self.P)
        # body rate for lever-arm velocities: the stretch's mean, which filters out the
        # angular vibration the antenna (on the airframe, not the isolated block) never sees
        self.mean_rate = intervals.increments.phi.sum(axis=0) / (m * self.T)
        # velocity of the isolated block about the airframe's smooth motion: what the
        # stretch's velocities scatter about a quadratic in time
        if m >= 8:
            self.vibration_var = meas.vibration_variance(out_nav[:, NAV.velocity])
        prev_v = self.nav[NAV.previous_velocity] if v_before is None else v_before
        self.last_a = (self.nav[NAV.velocity] - prev_v) / self.T
        return out_nav, out_sig, Phi

    def output_covariance(self, P: FloatArray) -> FloatArray:
        """The covariance of the solution's errors: ``P`` (n, n) with the bounded attitude
        error of pulse quantization added (a copy)."""
        out = P.copy()
        att = self.layout.slice("attitude")
        out[att, att] += self.attitude_output_variance * np.eye(3)
        return out

    def output_sigma(self, sigma: FloatArray) -> FloatArray:
        """1-sigma of the solution's errors from the state's, shape (..., >= 3) with the
        attitude first (in place; a negative entry, a failed variance, is kept)."""
        v = self.attitude_output_variance
        if v > 0.0:
            a = sigma[..., 0:3]
            sigma[..., 0:3] = np.where(a >= 0.0, np.sqrt(a * a + v), a)
        return sigma

    def point(self, t: float) -> meas.NavPoint:
        """The navigation state at ``t`` (the end of the last step) for measurement models."""
        p, v, q = self.nav[NAV.position], self.nav[NAV.velocity], self.nav[NAV.quaternion]
        C = quat_to_dcm(q)
        earth = self.earth
        lat, h = earth.lat_h(p)
        w_in = earth.earth_rate_n(lat) + earth.transport_rate_n(lat, h, v)
        w_nb_b = self.mean_rate - C.T @ w_in
        return meas.NavPoint(t, p.copy(), v.copy(), q.copy(), self.last_a.copy(), w_nb_b)

    def innovation(self, m: meas.Measurement) -> Innovation:
        """The innovation of ``m`` against the current estimate, and its NIS."""
        y = m.y - m.H @ self.x
        S = m.H @ self.P @ m.H.T + m.R
        try:
            L = np.linalg.cholesky(S)
        except np.linalg.LinAlgError:
            return Innovation(math.inf, np.sqrt(np.abs(np.diag(S))))
        w = np.linalg.solve(L, y)
        return Innovation(float(w @ w), np.sqrt(np.diag(S)))

    def update(self, m: meas.Measurement) -> None:
        """Apply one measurement (Joseph form)."""
        self.x, self.P = kf_update(self.x, self.P, m.y, m.R, m.H)
        self.information += m.H.T @ np.linalg.solve(m.R, m.H)

    def feedback(self) -> FloatArray:
        """Apply the error estimate to the navigation state and sensors; reset it to zero."""
        L, x = self.layout, self.x
        att = L.slice("attitude")
        dth = x[att]
        correct_nav(self.nav, x, self.earth)
        self.sensors.correct(L, x)
        # reset Jacobian of the left attitude error: exp(dth') = exp(dth) exp(-dth_hat)
        A = np.eye(3) + 0.5 * skew(dth)
        P = self.P
        P[att, :] = A @ P[att, :]
        P[:, att] = P[:, att] @ A.T
        asym = np.max(np.abs(self.P - self.P.T))
        if asym > 1e-9 * np.max(np.abs(self.P)):
            self.repairs += 1
        self.P = 0.5 * (self.P + self.P.T)
        applied = x.copy()
        self.x = np.zeros(L.size)
        return applied


REANCHOR_STREAMS: Final = {
    "gnss_position": "position",
    "fixed_position": "position",
    "gnss_velocity": "velocity",
    "zero_velocity": "velocity",
}
"""The aiding streams a filter can re-anchor to, and what each observes."""

START_SIGMA_MARGIN: Final = 1.5
"""The watchdog's heading-sigma bound is at least this times the initial heading 1-sigma."""

REANCHOR_MAX_TILT: Final = 2.0 * units.DEG
"""Largest tilt 1-sigma a re-anchor states, rad: a position that jumps within a few
seconds (an aiding that changed, not a drift) would otherwise read as a tilt of tens
of degrees."""


class Gate:
    """The innovation gate: accept a measurement whose NIS is inside the chi-square bound.

    The bound is the ``gating.probability`` quantile of chi-square with the
    measurement's dimension as degrees of freedom. A gate alone locks itself
    out once the prediction has drifted further than its covariance says
    (every later innovation is larger still), so after
    ``gating.reanchor_after`` rejections in a row of a stream that observes
    position or velocity (:data:`REANCHOR_STREAMS`) it asks for a re-anchor
    instead (:func:`reanchor_covariance`): one outlier is rejected, a run of
    them means the filter, not the aiding, is wrong.
    """

    def __init__(self, probability: float, reanchor_after: int = 0) -> None:
        self.probability = probability
        self.reanchor_after = reanchor_after
        self._threshold: dict[int, float] = {}
        self.consecutive: dict[str, int] = {}
        self.last_used: dict[str, float] = {}

    def threshold(self, dim: int) -> float:
        if dim not in self._threshold:
            self._threshold[dim] = float(chi2.ppf(self.probability, dim))
        return self._threshold[dim]

    def accepts(self, stream: str, t: float, innovation: Innovation, dim: int) -> bool:
        """Whether the NIS of a measurement of ``stream`` at ``t`` is inside the bound."""
        return innovation.nis <= self.threshold(dim)

    def decide(self, stream: str, t: float, innovation: Innovation, dim: int) -> str:
        """``"accept"``, ``"reject"`` or ``"reanchor"`` a measurement of ``stream`` at ``t``."""
        if self.accepts(stream, t, innovation, dim):
            self.consecutive[stream] = 0
            self.last_used[stream] = t
            return "accept"
        run = self.consecutive[stream] = self.consecutive.get(stream, 0) + 1
        if (
            self.reanchor_after
            and stream in REANCHOR_STREAMS
            and run >= self.reanchor_after
            and math.isfinite(innovation.nis)
        ):
            self.consecutive[stream] = 0
            self.last_used[stream] = t
            return "reanchor"
        return "reject"


def reanchor_covariance(
    P: FloatArray,
    layout: StateLayout,
    observes: str,
    y: FloatArray,
    R: FloatArray,
    dt: float,
    gravity: float = 0.0,
) -> FloatArray:
    """The covariance to re-anchor from: position and velocity inflated to fit the innovation.

    The filter has drifted by about the innovation ``y`` (NED m for a position,
    m/s for a velocity) over the ``dt`` seconds since the stream was last used.
    Each axis of the observed block gets the variance ``y_i^2 + R_ii`` (so the
    update that follows moves it most of the way to the aiding), the other
    block that of the velocity error that drifts the position by ``y_i`` over
    ``dt`` from a constant acceleration error, ``(2 y_i / dt)^2``, or the
    position error a velocity error ``y_i`` builds over ``dt``, ``(y_i dt)^2``;
    neither ever less than it had. Both are decorrelated from every other
    state, whose covariance is kept. A position drift that large also means a
    tilt: with ``gravity`` given, the north and east tilt variances are raised
    to that of the tilt whose gravity error ``g psi`` is that acceleration
    error (at most :data:`REANCHOR_MAX_TILT`), so the fixes that follow can
    correct the tilt as well.

    Parameters
    ----------
    P : ndarray, shape (n, n)
    layout : StateLayout
    observes : {"position", "velocity"}
    y : ndarray, shape (3,)
    R : ndarray, shape (3, 3)
    dt : float
        s, > 0.
    gravity : float
        m/s^2; 0 leaves the attitude alone.

    Returns
    -------
    ndarray, shape (n, n)
    """
    out = P.copy()
    pos, vel = layout.slice("position"), layout.slice("velocity")
    y2 = np.square(np.asarray(y, dtype=float))
    fit = y2 + np.diag(R)
    if observes == "position":
        var = [(pos, fit), (vel, 4.0 * y2 / (dt * dt))]
    else:
        var = [(vel, fit), (pos, y2 * dt * dt)]
    for block, v in var:
        old = np.diag(P[block, block]).copy()
        out[block, :] = 0.0
        out[:, block] = 0.0
        out[block, block] = np.diag(np.maximum(old, v))
    if observes == "position" and gravity > 0.0:
        # the acceleration error 2 y / dt^2 that drifted the position, as a tilt (the
        # g x psi term of the velocity-error equation): north from a tilt about east,
        # east from one about north
        tilt2 = np.minimum(4.0 * y2 / dt**4 / gravity**2, REANCHOR_MAX_TILT**2)
        att = layout.slice("attitude")
        i_n, i_e = att.start, att.start + 1
        out[i_n, i_n] = max(out[i_n, i_n], tilt2[1])
        out[i_e, i_e] = max(out[i_e, i_e], tilt2[0])
    return out


class Watchdog:
    """Decides whether a run has failed and says why.

    Every failure found is kept in order (``reasons``); the run stops at the
    end of the epoch in which the first one was found, so all reasons listed
    are from that epoch, the first one first.
    """

    def __init__(
        self, config: WatchdogSection, layout: StateLayout, start_heading_sigma: float = 0.0
    ) -> None:
        self.max_consecutive = config.max_consecutive_rejections
        self.max_reanchors = config.max_consecutive_reanchors
        self.reanchors: dict[str, int] = {}
        self.reanchors_in_a_row: dict[str, int] = {}
        self.reanchor_log: list[dict[str, Any]] = []
        # tilt always, heading against the larger of the bound and half as much again as
        # its start: a heading from a few sparse fixes may start above the bound, which is
        # no divergence
        bound = config.max_attitude_sigma_deg * units.DEG
        self.max_attitude_sigma = np.array(
            [bound, bound, max(bound, START_SIGMA_MARGIN * start_heading_sigma)]
        )
        self.attitude = layout.slice("attitude")
        self.rejected: dict[str, int] = {}
        self.consecutive: dict[str, int] = {}
        self.reasons: list[str] = []

    @property
    def failed(self) -> bool:
        return bool(self.reasons)

    @property
    def status(self) -> str:
        return "failed" if self.reasons else "ok"

    @property
    def reason(self) -> str:
        return "; ".join(self.reasons)

    def innovation(self, stream: str, t: float, nis: float, accepted: bool) -> None:
        """Count a gated innovation; too many rejections in a row of one stream is divergence."""
        if accepted:
            self.consecutive[stream] = 0
            self.reanchors_in_a_row[stream] = 0
            return
        self.rejected[stream] = self.rejected.get(stream, 0) + 1
        run = self.consecutive[stream] = self.consecutive.get(stream, 0) + 1
        if run == self.max_consecutive:
            self.reasons.append(
                f"diverged: {run} consecutive {stream} innovations "
                f"rejected at t = {t:.3f} s (NIS {nis:.3g})"
            )

    def reanchored(self, stream: str, t: float, nis: float, sigma: FloatArray) -> None:
        """Count and log a re-anchor; re-anchors in a row with no fix accepted between fail.

        ``sigma`` is the 1-sigma of the re-anchored velocity and position, shape (6,).
        The rejections that led to it are forgiven (the re-anchor is the answer to
        them); re-anchoring over and over with nothing accepted between is not.
        """
        self.consecutive[stream] = 0
        self.reanchors[stream] = self.reanchors.get(stream, 0) + 1
        run = self.reanchors_in_a_row[stream] = self.reanchors_in_a_row.get(stream, 0) + 1
        self.reanchor_log.append(
            {
                "t": t,
                "stream": stream,
                "nis": nis,
                "velocity_sigma_m_per_s": [float(x) for x in sigma[0:3]],
                "position_sigma_m": [float(x) for x in sigma[3:6]],
            }
        )
        if run == self.max_reanchors:
            self.reasons.append(
                f"diverged: {run} re-anchors to {stream} in a row at t = {t:.3f} s, "
                f"no fix accepted between them (NIS {nis:.3g})"
            )

    def covariance(self, t: float, P: FloatArray) -> FloatArray | None:
        """Check the posterior covariance; its 1-sigma, or None when its diagonal is unusable."""
        diag = np.diag(P)
        if not np.all(np.isfinite(diag)) or np.any(diag <= 0.0):
            self.reasons.append(f"covariance lost positive definiteness at t = {t:.3f} s")
            return None
        sigma = np.sqrt(diag)
        try:
            np.linalg.cholesky(P)
        except np.linalg.LinAlgError:
            self.reasons.append(f"covariance not positive definite at t = {t:.3f} s")
        over = sigma[self.attitude] / self.max_attitude_sigma
        if np.max(over) > 1.0:
            i = int(np.argmax(over))
            which = "heading" if i == 2 else "tilt"
            self.reasons.append(
                f"diverged: attitude 1-sigma {sigma[self.attitude][i] / units.DEG:.3g} deg "
                f"({which}) at t = {t:.3f} s exceeds watchdog.max_attitude_sigma_deg"
                + (" (or 1.5 times the initial heading 1-sigma)" if i == 2 else "")
            )
        return sigma


def _measurement(
    ob: Observation,
    L: StateLayout,
    earth: EarthModel,
    nav: meas.NavPoint,
    vibration_var: FloatArray,
) -> meas.Measurement:
    """The filter's linearised model of one observation."""
    name, t = ob.stream, ob.t
    if name == "gnss_position":
        assert ob.lever_arm_b is not None
        return meas.gnss_position(L, earth, nav, t, ob.value, ob.sigma, ob.lever_arm_b)
    if name == "gnss_velocity":
        assert ob.lever_arm_b is not None
        # the antenna is on the airframe: the block's vibration velocity adds to its noise
        sigma = np.sqrt(np.square(ob.sigma) + vibration_var)
        return meas.gnss_velocity(L, nav, t, ob.value, sigma, ob.lever_arm_b)
    if name == "attitude":
        return meas.attitude(L, nav, t, ob.value, ob.sigma)
    if name == "zero_velocity":
        return meas.zero_velocity(L, nav, t, ob.sigma, ob.value)
    return meas.fixed_position(L, earth, nav, t, ob.value, ob.sigma)


class _Recorder:
    """The solution at every navigation step and the filter's state at every epoch."""

    def __init__(self, problem: Problem) -> None:
        self.problem = problem
        L = self.layout = problem.model.layout
        steps, K, n = problem.steps, len(problem.epochs), L.size
        self.nav = np.empty((steps, NAV_SOLUTION_SIZE))
        self.sigma = np.empty((steps, NAV_ERROR_SIZE))
        self.t, self.index = np.empty(K), np.empty(K, dtype=np.int64)
        self.dx, self.params = np.zeros((K, n)), np.zeros((K, L.sensor_size))
        self.epoch_sigma = np.zeros((K, n))
        self.P_post, self.P_prior, self.Phi = (np.empty((K, n, n)) for _ in range(3))
        self.Q, self.information = np.empty((K, n, n)), np.empty((K, n, n))
        self.P0: FloatArray | None = None
        self.steps = 0
        self.epochs = 0

    def stretch(
        self,
        nav: FloatArray,
        sigma: FloatArray,
        Phi: FloatArray,
        P_prior: FloatArray,
        Q: FloatArray,
    ) -> None:
        """The steps up to the next epoch, and the prediction to it."""
        lo, hi = self.steps, self.steps + nav.shape[0]
        self.nav[lo:hi] = nav
        self.sigma[lo:hi] = sigma
        self.Phi[self.epochs], self.P_prior[self.epochs] = Phi, P_prior
        self.Q[self.epochs] = Q
        self.steps = hi

    def epoch(self, kf: Eskf, dx: FloatArray, sigma: FloatArray | None) -> None:
        """The epoch's posterior, after feedback: the last step's state replaced by it."""
        e, k = self.epochs, self.steps
        self.dx[e] = dx
        self.nav[k - 1] = kf.nav[NAV.solution]
        self.t[e], self.index[e] = self.problem.t0 + k * self.problem.timing.T, k
        self.params[e] = kf.sensors.vector(self.layout)
        self.P_post[e] = kf.output_covariance(kf.P)
        self.information[e] = kf.information
        if sigma is not None:
            sigma = kf.output_sigma(sigma.copy())
            self.epoch_sigma[e] = sigma
            self.sigma[k - 1] = sigma[self.layout.navigation]
        self.epochs = e + 1

    def result(
        self, kf: Eskf, logs: InnovationLogs, watchdog: Watchdog, gaps: int, bridged: int
    ) -> EskfResult:
        K, m, p = self.epochs, self.steps, self.problem
        nav = self.nav[:m]
        sched = p.schedule
        return EskfResult(
            layout=self.layout,
            frame=p.info.frame,
            nav_t=p.nav_times(m),
            nav_position=nav[:, NAV.position].copy(),
            nav_v=nav[:, NAV.velocity].copy(),
            nav_q=nav[:, NAV.quaternion].copy(),
            nav_sigma=self.sigma[:m].copy(),
            epoch_t=self.t[:K].copy(),
            epoch_index=self.index[:K].copy(),
            epoch_dx=self.dx[:K].copy(),
            epoch_params=self.params[:K].copy(),
            epoch_sigma=self.epoch_sigma[:K].copy(),
            P_post=self.P_post[:K].copy(),
            P_prior=self.P_prior[:K].copy(),
            Phi=self.Phi[:K].copy(),
            P0=self.P0,
            Q=self.Q[:K].copy(),
            information=self.information[:K].copy(),
            innovations=logs.arrays(),
            attitude_output_variance=kf.attitude_output_variance,
            status=watchdog.status,
            reason=watchdog.reason,
            initialization=p.initial.summary,
            counts={
                "rejected": watchdog.rejected,
                "reanchors": watchdog.reanchors,
                "reanchor_log": watchdog.reanchor_log,
                "outside_navigated_span": {
                    k: v for k, v in sched.outside_navigated_span.items() if v
                },
                "withheld_by_outages": {k: v for k, v in sched.withheld_by_outages.items() if v},
                "gaps": gaps,
                "bridged_samples": bridged,
                "covariance_repairs": kf.repairs,
                "epochs": K,
                "nav_steps": m,
                "static_noise": None if p.static_noise is None else p.static_noise.report(),
            },
        )


def _reanchor(
    kf: Eskf, watchdog: Watchdog, mz: meas.Measurement, inn: Innovation, dt: float
) -> None:
    """Inflate the filter's covariance to re-anchor to ``mz`` (:func:`reanchor_covariance`),
    ``dt`` seconds after its stream was last used; count and log it."""
    L = kf.layout
    kf.P = reanchor_covariance(
        kf.P,
        L,
        REANCHOR_STREAMS[mz.stream],
        mz.y - mz.H @ kf.x,
        mz.R,
        dt,
        kf.gravity if kf.flat else units.G0,
    )
    sig = np.sqrt(np.diag(kf.P))
    watchdog.reanchored(
        mz.stream,
        mz.t,
        inn.nis,
        np.concatenate([sig[L.slice("velocity")], sig[L.slice("position")]]),
    )


def _aid(
    problem: Problem,
    kf: Eskf,
    step: int,
    gate: Gate,
    logs: InnovationLogs,
    watchdog: Watchdog,
) -> None:
    """Apply the measurements due at the end of navigation step ``step``, gated and logged."""
    t_k = problem.t0 + step * problem.timing.T
    for a in problem.schedule.at(step):
        ob = problem.observation(a)
        mz = _measurement(ob, kf.layout, kf.earth, kf.point(t_k), kf.vibration_var)
        inn = kf.innovation(mz)
        last = gate.last_used.get(a.stream, problem.t0)
        decision = gate.decide(a.stream, a.t, inn, mz.y.shape[0])
        if decision == "reanchor":
            _reanchor(kf, watchdog, mz, inn, max(a.t - last, problem.timing.T))
        if decision != "reject":
            kf.update(mz)
        logs.record(a.stream, a.t, mz.y, inn.sigma, inn.nis, decision != "reject")
        if decision != "reanchor":
            watchdog.innovation(a.stream, a.t, inn.nis, decision == "accept")


def run(problem: Problem, *, progress: Callable[[int], None] | None = None) -> EskfResult:
    """Run the filter over a prepared problem.

    Parameters
    ----------
    problem : Problem
        From :func:`flexobs.estimators.problem.prepare`.
    progress : callable, optional
        Called with the number of IMU samples consumed since the last call.

    Returns
    -------
    EskfResult
        ``status`` is ``"failed"`` with the reason when the watchdog stopped
        the run; the solution up to that point is kept.
    """
    kf = Eskf(problem)
    stage = problem.stage()
    gating = problem.config.gating
    gate = Gate(gating.probability, gating.reanchor_after)
    watchdog = Watchdog(
        problem.config.watchdog, kf.layout, float(problem.initial.attitude_sigma[2])
    )
    logs = InnovationLogs()
    record = _Recorder(problem)
    record.P0 = kf.P.copy()
    N = problem.timing.samples
    done = 0
    for k in problem.epochs:
        out_nav, out_sig, Phi = kf.predict(stage.next(k - done, kf.sensors))
        record.stretch(out_nav, out_sig, Phi, kf.output_covariance(kf.P), kf.last_Q)
        _aid(problem, kf, k, gate, logs, watchdog)
        dx = kf.feedback()
        t_k = problem.t0 + k * problem.timing.T
        record.epoch(kf, dx, watchdog.covariance(t_k, kf.P))
        if progress is not None:
            progress((k - done) * N)
        done = k
        if watchdog.failed:
            break
    return record.result(kf, logs, watchdog, stage.gaps, stage.bridged_samples)


def run_eskf(
    src: DataSource,
    config: EskfConfig,
    *,
    initial: InitialState | None = None,
    progress: Callable[[int], None] | None = None,
) -> EskfResult:
    """Prepare the problem of a data set and run the filter over it.

    Parameters
    ----------
    src : DataSource
    config : EskfConfig
    initial : InitialState, optional
        Start here instead of where ``config.initial`` says (Monte Carlo runs
        draw their initial errors this way).
    progress : callable, optional
        Called with the number of IMU samples consumed since the last call.

    Returns
    -------
    EskfResult
        As :func:`run`.
    """
    return run(prepare(src, config, initial=initial), progress=progress)
