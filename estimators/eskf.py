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
from typing import Any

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
        nav = np.concatenate(
            [np.arange(n)[L.slice(b)] for b in ("attitude", "velocity", "position")]
        )
        P[np.ix_(nav, nav)] = init.covariance()
        P[L.sensors, L.sensors] = np.diag(np.square(model.prior_sigma))
        self.P = P
        self.x = np.zeros(n)
        self.noise = noise_vector(model.arw, model.vrw, self.h, *problem.gap_noise)
        self.q_sensor = np.asarray(model.random_walk, dtype=float)
        self.decay = model.decay(self.T)
        self.markov_times = model.markov_times()
        self.mean_rate = np.zeros(3)
        self.vibration_var = np.zeros(3)
        self.last_a = np.zeros(3)
        self.repairs = 0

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
        out_nav, out_sig, Phi, Q = st.nav, st.sigma, st.Phi, st.Q
        self.x, self.P = kf_predict(self.x, self.P, Phi, Q)
        # body rate for lever-arm velocities: the stretch's mean, which filters out the
        # angular vibration the antenna (on the airframe, not the isolated block) never sees
        self.mean_rate = intervals.increments.phi.sum(axis=0) / (m * self.T)
        # velocity of the isolated block about the airframe's smooth motion: what the
        # stretch's velocities scatter about a quadratic in time
        if m >= 8:
            s = np.linspace(-1.0, 1.0, m)
            V = np.vander(s, 3)
            v = out_nav[:, NAV.velocity]
            coef, *_ = np.linalg.lstsq(V, v, rcond=None)
            self.vibration_var = np.mean((v - V @ coef) ** 2, axis=0) * m / (m - 3)
        prev_v = self.nav[NAV.previous_velocity] if v_before is None else v_before
        self.last_a = (self.nav[NAV.velocity] - prev_v) / self.T
        return out_nav, out_sig, Phi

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


class Gate:
    """The innovation gate: accept a measurement whose NIS is inside the chi-square bound.

    The bound is the ``gating.probability`` quantile of chi-square with the
    measurement's dimension as degrees of freedom.
    """

    def __init__(self, probability: float) -> None:
        self.probability = probability
        self._threshold: dict[int, float] = {}

    def threshold(self, dim: int) -> float:
        if dim not in self._threshold:
            self._threshold[dim] = float(chi2.ppf(self.probability, dim))
        return self._threshold[dim]

    def accepts(self, stream: str, t: float, innovation: Innovation, dim: int) -> bool:
        """Whether to use a measurement of ``stream`` at ``t`` with this innovation."""
        return innovation.nis <= self.threshold(dim)


class Watchdog:
    """Decides whether a run has failed and says why.

    Every failure found is kept in order (``reasons``); the run stops at the
    end of the epoch in which the first one was found, so all reasons listed
    are from that epoch, the first one first.
    """

    def __init__(self, config: WatchdogSection, layout: StateLayout) -> None:
        self.max_consecutive = config.max_consecutive_rejections
        self.max_attitude_sigma = config.max_attitude_sigma_deg * units.DEG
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
            return
        self.rejected[stream] = self.rejected.get(stream, 0) + 1
        run = self.consecutive[stream] = self.consecutive.get(stream, 0) + 1
        if run == self.max_consecutive:
            self.reasons.append(
                f"diverged: {run} consecutive {stream} innovations "
                f"rejected at t = {t:.3f} s (NIS {nis:.3g})"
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
        worst = float(np.max(sigma[self.attitude]))
        if worst > self.max_attitude_sigma:
            self.reasons.append(
                f"diverged: attitude 1-sigma {worst / units.DEG:.3g} deg "
                f"at t = {t:.3f} s exceeds watchdog.max_attitude_sigma_deg"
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
        self.steps = 0
        self.epochs = 0

    def stretch(
        self, nav: FloatArray, sigma: FloatArray, Phi: FloatArray, P_prior: FloatArray
    ) -> None:
        """The steps up to the next epoch, and the prediction to it."""
        lo, hi = self.steps, self.steps + nav.shape[0]
        self.nav[lo:hi] = nav
        self.sigma[lo:hi] = sigma
        self.Phi[self.epochs], self.P_prior[self.epochs] = Phi, P_prior
        self.steps = hi

    def epoch(self, kf: Eskf, dx: FloatArray, sigma: FloatArray | None) -> None:
        """The epoch's posterior, after feedback: the last step's state replaced by it."""
        e, k = self.epochs, self.steps
        self.dx[e] = dx
        self.nav[k - 1] = kf.nav[NAV.solution]
        self.t[e], self.index[e] = self.problem.t0 + k * self.problem.timing.T, k
        self.params[e] = kf.sensors.vector(self.layout)
        self.P_post[e] = kf.P
        if sigma is not None:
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
            innovations=logs.arrays(),
            status=watchdog.status,
            reason=watchdog.reason,
            initialization=p.initial.summary,
            counts={
                "rejected": watchdog.rejected,
                "outside_navigated_span": {
                    k: v for k, v in sched.outside_navigated_span.items() if v
                },
                "withheld_by_outages": {k: v for k, v in sched.withheld_by_outages.items() if v},
                "gaps": gaps,
                "bridged_samples": bridged,
                "covariance_repairs": kf.repairs,
                "epochs": K,
                "nav_steps": m,
            },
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
        ok = gate.accepts(a.stream, a.t, inn, mz.y.shape[0])
        if ok:
            kf.update(mz)
        logs.record(a.stream, a.t, mz.y, inn.sigma, inn.nis, ok)
        watchdog.innovation(a.stream, a.t, inn.nis, ok)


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
    gate = Gate(problem.config.gating.probability)
    watchdog = Watchdog(problem.config.watchdog, kf.layout)
    logs = InnovationLogs()
    record = _Recorder(problem)
    N = problem.timing.samples
    done = 0
    for k in problem.epochs:
        out_nav, out_sig, Phi = kf.predict(stage.next(k - done, kf.sensors))
        record.stretch(out_nav, out_sig, Phi, kf.P)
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
