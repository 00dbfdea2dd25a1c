r"""Error-state Kalman filter of a strapdown INS augmented with the flexure coefficients.

Two rates. The kHz stage (:func:`~flexobs.estimators.imu_model.compensate`,
array code) applies the current sensor estimates to the raw samples and forms
the navigation-rate increments and the flexure regressors ``Phi_i``. The
navigation rate (:mod:`flexobs.estimators._kernel`, compiled) advances the
strapdown solution and accumulates the error transition ``Phi`` and process
noise ``Q`` of every step. At each *filter epoch* (every measurement, and at
least every ``filter.epoch_interval_s``) filterpy predicts the covariance over
the stretch with the accumulated ``Phi`` and ``Q`` (the product of the
per-step transitions, so the same discrete system as predicting at every
step) and applies the measurement updates in Joseph form; the estimate is
fed back into the navigation solution and the sensor estimates (closed
loop) and the error state reset to zero.

The data come through :class:`DataSource`, which a data set file
(:class:`flexobs.datasets.h5io.DatasetReader`) satisfies; the filter does not
know whether they were simulated or imported.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from filterpy.kalman import predict as kf_predict
from filterpy.kalman import update as kf_update
from numpy.typing import NDArray
from scipy.stats import chi2

from flexobs.datasets.data import (
    AttitudeStream,
    DatasetInfo,
    FixedPositionStream,
    GnssStream,
    ImuChunk,
    Truth,
    ZeroVelocityStream,
)
from flexobs.errors import DataError
from flexobs.estimators import measurements as meas
from flexobs.estimators.alignment import coarse_alignment
from flexobs.estimators.config import EskfConfig, FilterModel, resolve_model
from flexobs.estimators.imu_model import SensorEstimates, compensate
from flexobs.estimators.propagation import correct_nav, noise_vector, propagate
from flexobs.estimators.state import StateLayout
from flexobs.models import units
from flexobs.models.attitude import CONING_ALGORITHMS
from flexobs.models.earth import EarthModel, FlatEarth, Wgs84
from flexobs.models.rotations import quat_to_dcm, skew

FloatArray = NDArray[np.float64]

READ_ROWS = 1 << 17
"""IMU samples read from the source at a time."""


class DataSource(Protocol):
    """What a filter reads: a data set, simulated or imported."""

    @property
    def info(self) -> DatasetInfo: ...
    @property
    def imu_count(self) -> int: ...
    @property
    def gaps(self) -> list[tuple[int, float, float]]: ...
    def read_imu(self, start: int = 0, stop: int | None = None) -> ImuChunk: ...
    @property
    def gnss(self) -> GnssStream | None: ...
    @property
    def attitude_reference(self) -> AttitudeStream | None: ...
    @property
    def zero_velocity(self) -> ZeroVelocityStream | None: ...
    @property
    def fixed_position(self) -> FixedPositionStream | None: ...
    @property
    def truth(self) -> Truth | None: ...


@dataclass(frozen=True)
class InitialState:
    """Where the filter starts: the state after IMU sample ``index - 1`` and its 1-sigma.

    ``index`` is the first IMU sample the filter uses (0: the whole log).
    Sensor estimates start at zero unless ``sensors`` gives them.
    """

    index: int
    t: float
    position: FloatArray
    v_n: FloatArray
    q_nb: FloatArray
    attitude_sigma: FloatArray
    velocity_sigma: FloatArray
    position_sigma: FloatArray
    method: str
    sensors: SensorEstimates | None = None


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
        """Sensor estimates and 1-sigma at the end (or smoothed at the start), SI, (n - 9,)."""
        if smoothed and self.smoothed is not None:
            return self.smoothed["params"][0], self.smoothed["sigma"][0, 9:]
        return self.epoch_params[-1], self.epoch_sigma[-1, 9:]


class _Feed:
    """IMU samples in order with gaps bridged, taken in runs of any length.

    A gap of ``g`` missing samples is bridged by ``g`` samples equal to the
    mean of its two neighbours, each flagged so the filter inflates its noise.
    """

    def __init__(self, src: DataSource, start: int, h: float) -> None:
        self.src, self.h = src, h
        self.pos = start
        self.n = src.imu_count
        self.gaps = {k: round((b - a) / h) - 1 for k, a, b in src.gaps if k > start}
        self.filled = 0
        self._buf: list[tuple[FloatArray, FloatArray, FloatArray]] = []
        self._have = 0
        self._last: tuple[FloatArray, FloatArray] | None = None

    def _read(self) -> bool:
        if self.pos >= self.n:
            return False
        stop = min(self.n, self.pos + READ_ROWS)
        c = self.src.read_imu(self.pos, stop)
        parts_d, parts_u, parts_f = [], [], []
        lo = 0
        for k in sorted(g for g in self.gaps if self.pos <= g < stop):
            i = k - self.pos
            missing = self.gaps[k]
            prev_d = c.dtheta[i - 1] if i > 0 else self._last[0]  # type: ignore[index]
            prev_u = c.dv[i - 1] if i > 0 else self._last[1]  # type: ignore[index]
            parts_d += [c.dtheta[lo:i], np.tile(0.5 * (prev_d + c.dtheta[i]), (missing, 1))]
            parts_u += [c.dv[lo:i], np.tile(0.5 * (prev_u + c.dv[i]), (missing, 1))]
            parts_f += [np.zeros(i - lo), np.ones(missing)]
            self.filled += missing
            lo = i
        parts_d.append(c.dtheta[lo:])
        parts_u.append(c.dv[lo:])
        parts_f.append(np.zeros(len(c) - lo))
        d, u, f = np.concatenate(parts_d), np.concatenate(parts_u), np.concatenate(parts_f)
        self._last = (c.dtheta[-1], c.dv[-1])
        self._buf.append((d, u, f))
        self._have += d.shape[0]
        self.pos = stop
        return True

    def available(self) -> int:
        """Samples left, counting the bridged ones."""
        ahead = sum(g for k, g in self.gaps.items() if k >= self.pos)
        return self._have + (self.n - self.pos) + ahead

    def take(self, count: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        while self._have < count and self._read():
            pass
        if self._have < count:
            raise ValueError("not enough IMU samples")
        out_d, out_u, out_f, need = [], [], [], count
        while need:
            d, u, f = self._buf[0]
            k = min(need, d.shape[0])
            out_d.append(d[:k])
            out_u.append(u[:k])
            out_f.append(f[:k])
            if k == d.shape[0]:
                self._buf.pop(0)
            else:
                self._buf[0] = (d[k:], u[k:], f[k:])
            need -= k
        self._have -= count
        if len(out_d) == 1:
            return out_d[0], out_u[0], out_f[0]
        return np.concatenate(out_d), np.concatenate(out_u), np.concatenate(out_f)


@dataclass
class _Aiding:
    """One measurement due at a filter epoch."""

    t: float
    stream: str
    row: int


def _schedule(
    src: DataSource, config: EskfConfig, t0: float, T: float, steps: int
) -> tuple[dict[int, list[_Aiding]], dict[str, int], dict[str, int]]:
    """Measurements by the navigation step at whose end they are applied.

    Also returns, per stream, how many fall outside the navigated span and how
    many the configured outages withhold.
    """
    out: dict[int, list[_Aiding]] = {}
    skipped: dict[str, int] = {}
    withheld: dict[str, int] = {}
    a = config.aiding
    streams: list[tuple[str, FloatArray | None]] = []
    g = src.gnss
    if g is not None:
        if a.gnss_position:
            streams.append(("gnss_position", g.t))
        if a.gnss_velocity and g.velocity is not None:
            streams.append(("gnss_velocity", g.t))
    for name, enabled, stream in (
        ("attitude", a.attitude, src.attitude_reference),
        ("zero_velocity", a.zero_velocity, src.zero_velocity),
        ("fixed_position", a.fixed_position, src.fixed_position),
    ):
        if enabled and stream is not None:
            streams.append((name, stream.t))
    for name, times in streams:
        assert times is not None
        # the last navigation epoch at or before each measurement; 1 ns for rounding
        k = np.floor((times - t0) / T + 1e-9).astype(np.int64)
        ok = (k >= 1) & (k <= steps)
        skipped[name] = int(np.count_nonzero(~ok))
        for lo, hi in a.outages_s:
            inside = (times >= lo) & (times <= hi)
            withheld[name] = withheld.get(name, 0) + int(np.count_nonzero(inside & ok))
            ok &= ~inside
        for row in np.flatnonzero(ok):
            out.setdefault(int(k[row]), []).append(_Aiding(float(times[row]), name, int(row)))
    return out, skipped, withheld


def initial_from_file(
    info: DatasetInfo, config: EskfConfig, h: float, t_first: float
) -> InitialState:
    """The data set's stated initial state, with the configured 1-sigma."""
    ini = info.initial
    try:
        t = float(ini["t"])
        pos = np.asarray(ini["position"], dtype=float)
        vel = np.asarray(ini["velocity_n"], dtype=float)
        q = np.asarray(ini["q_nb"], dtype=float)
    except (KeyError, TypeError, ValueError):
        raise DataError(
            "initial state needs t, position, velocity_n and q_nb", field="initial"
        ) from None
    if (
        pos.shape != (3,)
        or vel.shape != (3,)
        or q.shape != (4,)
        or not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel)) and np.all(np.isfinite(q)))
    ):
        raise DataError("initial state has wrong shapes or non-finite values", field="initial")
    index = round((t - (t_first - h)) / h)
    if index < 0 or abs(t - (t_first - h + index * h)) > 0.5 * h:
        raise DataError(f"initial time {t} s is not at an IMU sample boundary", field="initial.t")
    i = config.initial
    return InitialState(
        index,
        t,
        pos,
        vel,
        q / np.linalg.norm(q),
        np.asarray(i.attitude_sigma_deg) * units.DEG,
        np.asarray(i.velocity_sigma_m_per_s, dtype=float),
        np.asarray(i.position_sigma_m, dtype=float),
        "initial state of the data set",
    )


def _initial(src: DataSource, config: EskfConfig, h: float) -> InitialState:
    t_first = float(src.read_imu(0, 1).t[0])
    source = config.initial.source
    if source == "auto":
        source = "file" if src.info.initial else "align"
    if source == "file":
        if not src.info.initial:
            raise DataError("the data set states no initial state; use initial.source = 'align'")
        return initial_from_file(src.info, config, h, t_first)
    earth = _earth(src.info)
    n = min(src.imu_count, round((config.initial.align_static_s + 240.0) / h))
    # a stated start position helps a static alignment without GNSS
    stated = src.info.initial.get("position") if src.info.initial else None
    al = coarse_alignment(
        src.read_imu(0, n),
        src.gnss,
        src.info.frame,
        earth,
        src.info.imu_model,
        static_s=config.initial.align_static_s,
        position=None if stated is None else np.asarray(stated, dtype=float),
    )
    return InitialState(
        al.index + 1,
        al.t,
        al.position,
        al.v_n,
        al.q_nb,
        al.attitude_sigma,
        al.velocity_sigma,
        al.position_sigma,
        f"coarse alignment: {al.detail}",
    )


def _earth(info: DatasetInfo) -> Wgs84 | FlatEarth:
    return FlatEarth(info.gravity) if info.frame == "flat" else Wgs84()


class Eskf:
    """The filter's state between epochs; :func:`run_eskf` drives it."""

    def __init__(
        self, model: FilterModel, info: DatasetInfo, init: InitialState, T: float, h: float
    ) -> None:
        self.model = model
        self.layout = L = model.layout
        self.flat = info.frame == "flat"
        self.earth = _earth(info)
        self.gravity = float(info.gravity)
        self.T, self.h = T, h
        n = L.size
        self.nav = np.zeros(14)
        self.nav[0:3] = init.position
        self.nav[3:6] = init.v_n
        self.nav[6:10] = init.q_nb
        self.sensors = init.sensors or SensorEstimates()
        P = np.zeros((n, n))
        P[L.slice("attitude"), L.slice("attitude")] = np.diag(np.square(init.attitude_sigma))
        P[L.slice("velocity"), L.slice("velocity")] = np.diag(np.square(init.velocity_sigma))
        P[L.slice("position"), L.slice("position")] = np.diag(np.square(init.position_sigma))
        P[9:, 9:] = np.diag(np.square(model.prior_sigma))
        self.P = P
        self.x = np.zeros(n)
        self.noise = noise_vector(model.arw, model.vrw, h)
        self.q_sensor = np.asarray(model.random_walk, dtype=float)
        self.decay = model.decay(T)
        self.markov_times = model.markov_times()
        self.previous: tuple[FloatArray, FloatArray] | None = None
        self.mean_rate = np.zeros(3)
        self.vibration_var = np.zeros(3)
        self.last_a = np.zeros(3)
        self.repairs = 0

    def set_gap_noise(self, rate_sigma: float, accel_sigma: float) -> None:
        self.noise = noise_vector(self.model.arw, self.model.vrw, self.h, rate_sigma, accel_sigma)

    def propagate(
        self, dtheta: FloatArray, dv: FloatArray, filled: FloatArray, samples: int, algorithm: str
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Run whole navigation intervals; returns their states, 1-sigma and the stretch's Phi."""
        c = compensate(dtheta, dv, self.h, self.sensors, samples, self.previous, algorithm)
        self.previous = c.last
        m = c.regressor.shape[0]
        gap = filled.reshape(m, samples).sum(axis=1)
        v_before = self.nav[3:6].copy() if m == 1 else None
        st = propagate(
            flat=self.flat,
            gravity=self.gravity,
            T=self.T,
            nav=self.nav,
            c=c,
            gap=gap,
            noise=self.noise,
            q_sensor=self.q_sensor,
            layout=self.layout,
            P0=self.P,
            decay=self.decay,
        )
        # the expectation of a Gauss-Markov bias decays between updates
        self.sensors.decay(m * self.T, *self.markov_times)
        out_nav, out_sig, Phi, Q = st.nav, st.sigma, st.Phi, st.Q
        inc = c.increments
        self.x, self.P = kf_predict(self.x, self.P, Phi, Q)
        # body rate for lever-arm velocities: the stretch's mean, which filters out the
        # angular vibration the antenna (on the airframe, not the isolated block) never sees
        self.mean_rate = inc.phi.sum(axis=0) / (m * self.T)
        # velocity of the isolated block about the airframe's smooth motion: what the
        # stretch's velocities scatter about a quadratic in time
        if m >= 8:
            s = np.linspace(-1.0, 1.0, m)
            V = np.vander(s, 3)
            coef, *_ = np.linalg.lstsq(V, out_nav[:, 3:6], rcond=None)
            self.vibration_var = np.mean((out_nav[:, 3:6] - V @ coef) ** 2, axis=0) * m / (m - 3)
        prev_v = self.nav[10:13] if v_before is None else v_before
        self.last_a = (self.nav[3:6] - prev_v) / self.T
        return out_nav, out_sig, Phi

    def point(self, t: float) -> meas.NavPoint:
        C = quat_to_dcm(self.nav[6:10])
        earth = self.earth
        lat, h = earth.lat_h(self.nav[0:3])
        w_in = earth.earth_rate_n(lat) + earth.transport_rate_n(lat, h, self.nav[3:6])
        w_nb_b = self.mean_rate - C.T @ w_in
        return meas.NavPoint(
            t,
            self.nav[0:3].copy(),
            self.nav[3:6].copy(),
            self.nav[6:10].copy(),
            self.last_a.copy(),
            w_nb_b,
        )

    def update(self, m: meas.Measurement, gate: float) -> tuple[float, FloatArray, bool]:
        """Gate and apply one measurement; returns NIS, innovation 1-sigma, accepted."""
        y = m.y - m.H @ self.x
        S = m.H @ self.P @ m.H.T + m.R
        try:
            L = np.linalg.cholesky(S)
        except np.linalg.LinAlgError:
            return math.inf, np.sqrt(np.abs(np.diag(S))), False
        w = np.linalg.solve(L, y)
        nis = float(w @ w)
        sig = np.sqrt(np.diag(S))
        if nis > gate:
            return nis, sig, False
        self.x, self.P = kf_update(self.x, self.P, m.y, m.R, m.H)
        return nis, sig, True

    def feedback(self) -> FloatArray:
        """Apply the error estimate to the navigation state and sensors; reset it to zero."""
        L, x = self.layout, self.x
        dth = x[L.slice("attitude")]
        correct_nav(self.nav, x, self.earth)
        self.sensors.correct(L, x)
        # reset Jacobian of the left attitude error: exp(dth') = exp(dth) exp(-dth_hat)
        A = np.eye(3) + 0.5 * skew(dth)
        P = self.P
        P[0:3, :] = A @ P[0:3, :]
        P[:, 0:3] = P[:, 0:3] @ A.T
        asym = np.max(np.abs(self.P - self.P.T))
        if asym > 1e-9 * np.max(np.abs(self.P)):
            self.repairs += 1
        self.P = 0.5 * (self.P + self.P.T)
        applied = x.copy()
        self.x = np.zeros(L.size)
        return applied


def _measurement(
    name: str,
    row: int,
    t: float,
    src: DataSource,
    L: StateLayout,
    earth: EarthModel,
    nav: meas.NavPoint,
    vibration_var: FloatArray,
) -> meas.Measurement:
    if name in ("gnss_position", "gnss_velocity"):
        g = src.gnss
        assert g is not None
        if name == "gnss_position":
            return meas.gnss_position(
                L, earth, nav, t, g.position[row], g.position_sigma[row], g.lever_arm_b
            )
        assert g.velocity is not None and g.velocity_sigma is not None
        # the antenna is on the airframe: the block's vibration velocity adds to its noise
        sigma = np.sqrt(np.square(g.velocity_sigma[row]) + vibration_var)
        return meas.gnss_velocity(L, nav, t, g.velocity[row], sigma, g.lever_arm_b)
    if name == "attitude":
        a = src.attitude_reference
        assert a is not None
        return meas.attitude(L, nav, t, a.q_nb[row], a.sigma[row])
    if name == "zero_velocity":
        z = src.zero_velocity
        assert z is not None
        v = None if z.velocity is None else z.velocity[row]
        return meas.zero_velocity(L, nav, t, float(z.sigma[row]), v)
    f = src.fixed_position
    assert f is not None
    return meas.fixed_position(L, earth, nav, t, f.position[row], float(f.sigma[row]))


def run_eskf(
    src: DataSource,
    config: EskfConfig,
    *,
    initial: InitialState | None = None,
    progress: Callable[[int], None] | None = None,
) -> EskfResult:
    """Run the filter over a data set.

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
        ``status`` is ``"failed"`` with the reason when the watchdog stopped
        the run; the solution up to that point is kept.
    """
    info = src.info
    h = 1.0 / info.imu_rate_hz
    f = config.filter
    samples = info.imu_rate_hz / f.nav_rate_hz
    N = round(samples)
    alg = CONING_ALGORITHMS[f.coning]
    if abs(samples - N) > 1e-9 or N < 1 or N % alg.samples:
        raise DataError(
            f"IMU rate {info.imu_rate_hz:g} Hz over navigation rate {f.nav_rate_hz:g} Hz must "
            f"be a whole number of samples and a multiple of {alg.samples} ({f.coning})",
            field="filter.nav_rate_hz",
        )
    T = N * h
    model = resolve_model(config, info.imu_model)
    L = model.layout
    init = initial if initial is not None else _initial(src, config, h)
    feed = _Feed(src, init.index, h)
    steps = feed.available() // N
    if steps < 1:
        raise DataError("fewer IMU samples than one navigation interval after the start")
    t0 = init.t
    due, skipped, withheld = _schedule(src, config, t0, T, steps)
    every = max(1, round(f.epoch_interval_s / T))
    epochs = sorted(set(due) | set(range(every, steps + 1, every)) | {steps})
    gate_cache: dict[int, float] = {}

    kf = Eskf(model, info, init, T, h)
    kf.set_gap_noise(config.gaps.rate_sigma_deg_per_s * units.DEG, config.gaps.accel_sigma_m_per_s2)
    n, K = L.size, len(epochs)
    nav_all = np.empty((steps, 10))
    sig_all = np.empty((steps, 9))
    e_t, e_i = np.empty(K), np.empty(K, dtype=np.int64)
    e_dx, e_par, e_sig = np.zeros((K, n)), np.zeros((K, n - 9)), np.zeros((K, n))
    P_post, P_prior, Phis = np.empty((K, n, n)), np.empty((K, n, n)), np.empty((K, n, n))
    logs: dict[str, InnovationLog] = {}
    rejected: dict[str, int] = {}
    consecutive: dict[str, int] = {}
    status, reason = "ok", ""
    max_att_sigma = config.watchdog.max_attitude_sigma_deg * units.DEG
    done_steps, done_epochs = 0, 0
    for e, k in enumerate(epochs):
        m = k - done_steps
        d, u, fl = feed.take(m * N)
        out_nav, out_sig, Phi = kf.propagate(d, u, fl, N, f.coning)
        nav_all[done_steps:k] = out_nav
        sig_all[done_steps:k] = out_sig
        done_steps = k
        Phis[e], P_prior[e] = Phi, kf.P
        t_k = t0 + k * T
        for a in due.get(k, []):
            mz = _measurement(
                a.stream, a.row, a.t, src, L, kf.earth, kf.point(t_k), kf.vibration_var
            )
            dim = mz.y.shape[0]
            if dim not in gate_cache:
                gate_cache[dim] = float(chi2.ppf(config.gating.probability, dim))
            nis, sig, ok = kf.update(mz, gate_cache[dim])
            log = logs.setdefault(a.stream, InnovationLog())
            log.t.append(a.t)
            log.y.append(mz.y)
            log.sigma.append(sig)
            log.nis.append(nis)
            log.accepted.append(ok)
            if ok:
                consecutive[a.stream] = 0
            else:
                rejected[a.stream] = rejected.get(a.stream, 0) + 1
                consecutive[a.stream] = consecutive.get(a.stream, 0) + 1
                if consecutive[a.stream] >= config.watchdog.max_consecutive_rejections:
                    status = "failed"
                    reason = (
                        f"diverged: {consecutive[a.stream]} consecutive {a.stream} innovations "
                        f"rejected at t = {a.t:.3f} s (NIS {nis:.3g})"
                    )
        e_dx[e] = kf.feedback()
        nav_all[k - 1] = kf.nav[0:10]
        e_t[e], e_i[e] = t_k, k
        e_par[e] = kf.sensors.vector(L)
        diag = np.diag(kf.P)
        P_post[e] = kf.P
        done_epochs = e + 1
        if not np.all(np.isfinite(diag)) or np.any(diag <= 0.0):
            status, reason = "failed", f"covariance lost positive definiteness at t = {t_k:.3f} s"
        else:
            e_sig[e] = np.sqrt(diag)
            sig_all[k - 1] = e_sig[e, :9]
            try:
                np.linalg.cholesky(kf.P)
            except np.linalg.LinAlgError:
                status, reason = "failed", f"covariance not positive definite at t = {t_k:.3f} s"
            if np.max(e_sig[e, 0:3]) > max_att_sigma:
                status = "failed"
                reason = (
                    f"diverged: attitude 1-sigma {np.max(e_sig[e, 0:3]) / units.DEG:.3g} deg "
                    f"at t = {t_k:.3f} s exceeds watchdog.max_attitude_sigma_deg"
                )
        if progress is not None:
            progress(m * N)
        if status != "ok":
            break
    K = done_epochs
    steps_done = done_steps
    nav_t = t0 + T * np.arange(1, steps_done + 1, dtype=np.float64)
    return EskfResult(
        layout=L,
        frame=info.frame,
        nav_t=nav_t,
        nav_position=nav_all[:steps_done, 0:3].copy(),
        nav_v=nav_all[:steps_done, 3:6].copy(),
        nav_q=nav_all[:steps_done, 6:10].copy(),
        nav_sigma=sig_all[:steps_done].copy(),
        epoch_t=e_t[:K].copy(),
        epoch_index=e_i[:K].copy(),
        epoch_dx=e_dx[:K].copy(),
        epoch_params=e_par[:K].copy(),
        epoch_sigma=e_sig[:K].copy(),
        P_post=P_post[:K].copy(),
        P_prior=P_prior[:K].copy(),
        Phi=Phis[:K].copy(),
        innovations={name: log.arrays() for name, log in logs.items()},
        status=status,
        reason=reason,
        initialization=init.method,
        counts={
            "rejected": rejected,
            "outside_navigated_span": {k: v for k, v in skipped.items() if v},
            "withheld_by_outages": {k: v for k, v in withheld.items() if v},
            "gaps": len(feed.gaps),
            "bridged_samples": feed.filled,
            "covariance_repairs": kf.repairs,
            "epochs": K,
            "nav_steps": steps_done,
        },
    )
