r"""The prepared estimation problem: one front end for every estimator.

:func:`prepare` builds a :class:`Problem` once from a :class:`DataSource` (a
data set, simulated or imported) and an :class:`~flexobs.estimators.config.EskfConfig`.
An estimator is a *back end* over it (the ESKF of :mod:`flexobs.estimators.eskf`
is one); it never reads the data source itself, so two back ends cannot
disagree about preprocessing. What a :class:`Problem` holds (SI throughout):

``timing`` : :class:`NavTiming`
    ``h`` the IMU sample interval (s), ``samples`` IMU samples per
    navigation interval, ``T = samples * h`` (s), the coning algorithm.
``initial`` : :class:`InitialState`
    The state after IMU sample ``initial.index - 1`` at time ``t0 =
    initial.t``: position (model coordinates), ``v_n`` (m/s), ``q_nb``
    (scalar-last), their 1-sigma (rad, m/s, m) and optional sensor estimates.
``steps`` : int
    Whole navigation intervals after the start. Navigation step ``k`` (1 ...
    ``steps``) ends at ``t0 + k T``; :meth:`Problem.nav_times` gives them all.
``model`` : :class:`~flexobs.estimators.config.FilterModel`
    The state layout, ARW, VRW, sensor priors and random walks: the data
    set's grade, with the noise measured on a static stretch where the grade
    is optimistic (``static_noise``, :mod:`flexobs.estimators.static_noise`).
``gap_noise`` : (float, float)
    1-sigma rate (rad/s) and acceleration (m/s^2) of a bridged sample.
``schedule`` : :class:`AidingSchedule`
    Every measurement to apply, by the navigation step at whose end it is
    applied (the last step ending at or before it), outages removed;
    :meth:`Problem.observation` gives its value, 1-sigma and lever arm as an
    :class:`Observation`.
``epochs`` : list of int
    The navigation steps at which a back end stops to use measurements: every
    step with one, at least every ``filter.epoch_interval_s``, and the last.

The kHz stage is :meth:`Problem.stage`, a :class:`KhzStage`: one pass over
the IMU samples from ``initial.index``, with gaps bridged (:class:`_Feed`).
Each call ``stage.next(m, estimates)`` takes the samples of the next ``m``
navigation intervals, compensates them sample by sample with the given
:class:`~flexobs.estimators.compensation.SensorEstimates`
(:func:`~flexobs.estimators.compensation.compensate`)
and returns :class:`Intervals`: per interval the coning/sculling-compensated
rotation vector ``phi`` (rad), velocity increment ``dv_b`` (m/s) and position
increment ``dp_b`` (m), all in the body axes at the interval's start, the
flexure regressors ``Phi_i = integral of f_i w_i dt`` (m/s^2 rad) from the
sensed samples, and the number of bridged samples. A closed-loop back end
(the ESKF) passes its current estimates at every call; an open-loop one (a
smoother linearised about nominal sensor errors) passes fixed ones, e.g. with
:meth:`Problem.intervals`. Nothing of the kHz stage is anywhere else.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Final, Protocol

import numpy as np
from numpy.typing import NDArray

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
from flexobs.estimators.alignment import InitialState, initial_state
from flexobs.estimators.compensation import SensorEstimates, compensate
from flexobs.estimators.config import EskfConfig, FilterModel, resolve_model
from flexobs.estimators.static_noise import StaticNoise
from flexobs.estimators.static_noise import apply as apply_static
from flexobs.estimators.static_noise import measure as measure_static
from flexobs.models import units
from flexobs.models.attitude import CONING_ALGORITHMS
from flexobs.models.earth import FlatEarth, Wgs84
from flexobs.models.strapdown import NavigationIncrements

FloatArray = NDArray[np.float64]

READ_ROWS = 1 << 17
"""IMU samples read from the source at a time."""

STREAMS: Final = ("gnss_position", "gnss_velocity", "attitude", "zero_velocity", "fixed_position")
"""The aiding streams, as named in schedules, innovation logs and result files."""


class DataSource(Protocol):
    """What an estimator reads: a data set, simulated or imported."""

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


# --- the kHz stage ----------------------------------------------------------------------------


class _Feed:
    """IMU samples in order with gaps bridged, taken in runs of any length.

    A gap ``(k, a, b)`` of the data set is the time ``(a, b - h]`` that no sample
    covers (sample ``k`` covers one nominal step ``h``, ``docs/data-format.md``).
    It is bridged by ``g = round((b - a) / h) - 1`` samples, the missing time in
    whole steps, each at the mean rate of its two neighbours times ``h``,
    ``(d[k-1] + d[k]) / 2``, and flagged so the filter inflates its noise. The
    bridge spans ``g h``, within ``h / 2`` of the missing time, so gravity and the
    filter's clock stay consistent with the increments.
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


@dataclass(frozen=True)
class NavTiming:
    """The two rates: IMU sample interval ``h`` and navigation interval ``T = samples * h``."""

    h: float
    """IMU sample interval, s."""
    samples: int
    """IMU samples per navigation interval."""
    T: float
    """Navigation interval, s."""
    coning: str
    """Coning and sculling algorithm (``filter.coning``)."""


def nav_timing(info: DatasetInfo, config: EskfConfig) -> NavTiming:
    """The navigation timing of ``config`` on a data set; DataError when the rates do not fit."""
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
    return NavTiming(h, N, N * h, f.coning)


@dataclass(frozen=True)
class Intervals:
    """``count`` consecutive navigation intervals out of the kHz stage.

    Interval ``j`` is navigation step ``first + j``, which ends at
    ``t0 + (first + j) T``.
    """

    first: int
    """Navigation step (1-based) of the first interval."""
    increments: NavigationIncrements
    """``phi`` (rad), ``dv_b`` (m/s), ``dp_b`` (m) per interval, shapes (count, 3), body axes
    at the interval's start."""
    regressor: FloatArray
    """Flexure regressors ``Phi_i = integral of f_i w_i dt`` per interval, shape (count, 3),
    (m/s^2) rad."""
    bridged: FloatArray
    """IMU samples of each interval that bridge a gap, shape (count,) (whole numbers)."""
    rectification: FloatArray | None = None
    """Rectification regressors per interval, shape (count, 6), (m/s^2)^2 s: ``Psi_j``,
    the integral of ``f_j^2`` (the accelerometers' ``K2``), then the integral of
    ``f_j f_p`` with ``p`` accelerometer ``j``'s pendulum axis (cross-coupling);
    None: zero."""

    @property
    def count(self) -> int:
        return int(self.regressor.shape[0])

    def regressors(self) -> FloatArray:
        """``Phi`` and the rectification regressors side by side, shape (count, 9), as the
        compiled loop takes them."""
        psi = np.zeros((self.count, 6)) if self.rectification is None else self.rectification
        return np.ascontiguousarray(np.hstack([self.regressor, psi]))


class KhzStage:
    """One pass of the kHz stage over the IMU samples of a :class:`Problem`.

    :meth:`next` hands out consecutive runs of whole navigation intervals,
    compensated with whatever sensor estimates the caller passes (the
    previous-sample terms of the coning and sculling correction carry over
    from one call to the next).
    """

    def __init__(
        self,
        src: DataSource,
        start: int,
        timing: NavTiming,
        lever_arms: FloatArray | None = None,
    ) -> None:
        self.timing = timing
        self.lever_arms = np.zeros((3, 3)) if lever_arms is None else np.asarray(lever_arms)
        """Accelerometer lever arms the kHz stage compensates the size effect with, m,
        row ``j`` the arm of accelerometer ``j`` (the data set's stated sensor model)."""
        self._feed = _Feed(src, start, timing.h)
        self._previous: tuple[FloatArray, FloatArray] | None = None
        self._before: FloatArray | None = None
        self._step = 1

    @property
    def gaps(self) -> int:
        """Gaps in the log after the start."""
        return len(self._feed.gaps)

    @property
    def bridged_samples(self) -> int:
        """Samples bridged so far."""
        return self._feed.filled

    def available_steps(self) -> int:
        """Whole navigation intervals left."""
        return self._feed.available() // self.timing.samples

    def next(self, count: int, estimates: SensorEstimates) -> Intervals:
        """The next ``count`` navigation intervals, compensated with ``estimates``."""
        N = self.timing.samples
        d, u, bridged = self._feed.take(count * N)
        c = compensate(
            d,
            u,
            self.timing.h,
            estimates,
            N,
            self._previous,
            self.timing.coning,
            self.lever_arms,
            self._before,
        )
        self._previous, self._before = c.last, c.before_last
        out = Intervals(
            self._step,
            c.increments,
            c.regressor,
            bridged.reshape(count, N).sum(1),
            c.rectification,
        )
        self._step += count
        return out


def _earth(info: DatasetInfo) -> Wgs84 | FlatEarth:
    return FlatEarth(info.gravity) if info.frame == "flat" else Wgs84()


# --- the aiding schedule ----------------------------------------------------------------------


@dataclass(frozen=True)
class Aiding:
    """One scheduled measurement: its time (s), stream (one of :data:`STREAMS`) and row."""

    t: float
    stream: str
    row: int


def _schedule(
    src: DataSource, config: EskfConfig, t0: float, T: float, steps: int
) -> tuple[dict[int, list[Aiding]], dict[str, int], dict[str, int]]:
    """Measurements by the navigation step at whose end they are applied.

    Also returns, per stream, how many fall outside the navigated span and how
    many the configured outages withhold.
    """
    out: dict[int, list[Aiding]] = {}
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
            out.setdefault(int(k[row]), []).append(Aiding(float(times[row]), name, int(row)))
    return out, skipped, withheld


@dataclass(frozen=True)
class AidingSchedule:
    """The measurements a back end applies, by navigation step."""

    due: dict[int, list[Aiding]]
    """Measurements applied at the end of navigation step ``k``, in stream order."""
    outside_navigated_span: dict[str, int]
    """Per stream, measurements before the start or after the last whole step."""
    withheld_by_outages: dict[str, int]
    """Per stream, measurements inside a configured outage (``aiding.outages_s``)."""

    def at(self, step: int) -> list[Aiding]:
        """The measurements applied at the end of navigation step ``step``."""
        return self.due.get(step, [])

    def all(self) -> Iterator[tuple[int, Aiding]]:
        """Every scheduled measurement with its step, in step order."""
        for k in sorted(self.due):
            for a in self.due[k]:
                yield k, a


@dataclass(frozen=True)
class Observation:
    """One measurement's data, as the data set states it (SI).

    ============== ============================ ============================== ==========
    stream         ``value`` (d,)               ``sigma`` (3,)                 lever arm
    ============== ============================ ============================== ==========
    gnss_position  antenna position, model      NED m                          yes
                   coordinates (3,)
    gnss_velocity  antenna ``v_n``, m/s (3,)    NED m/s                        yes
    attitude       reference ``q_nb`` (4,)      body-axis rotation error, rad  no
    zero_velocity  measured ``v_n`` (zero when  NED m/s                        no
                   the stream has none), m/s
    fixed_position IMU position, model          NED m                          no
                   coordinates (3,)
    ============== ============================ ============================== ==========

    A scalar 1-sigma per row (zero velocity and fixed position allow shape
    (m,) as well as (m, 3)) is given on all three axes.
    """

    stream: str
    t: float
    row: int
    value: FloatArray
    sigma: FloatArray
    lever_arm_b: FloatArray | None = None
    """Antenna position from the IMU in body axes, m (GNSS streams only)."""


def _row_sigma(sigma: FloatArray, row: int) -> FloatArray:
    """Row ``row`` of a 1-sigma array of shape (m,) or (m, 3), as shape (3,)."""
    return np.broadcast_to(np.asarray(sigma[row], dtype=float), (3,)).copy()


def observation(src: DataSource, a: Aiding) -> Observation:
    """The data of one scheduled measurement."""
    name, row = a.stream, a.row
    if name in ("gnss_position", "gnss_velocity"):
        g = src.gnss
        assert g is not None
        if name == "gnss_position":
            return Observation(
                name, a.t, row, g.position[row], g.position_sigma[row], g.lever_arm_b
            )
        assert g.velocity is not None and g.velocity_sigma is not None
        return Observation(name, a.t, row, g.velocity[row], g.velocity_sigma[row], g.lever_arm_b)
    if name == "attitude":
        r = src.attitude_reference
        assert r is not None
        return Observation(name, a.t, row, r.q_nb[row], r.sigma[row])
    if name == "zero_velocity":
        z = src.zero_velocity
        assert z is not None
        v = np.zeros(3) if z.velocity is None else np.asarray(z.velocity[row], dtype=float)
        return Observation(name, a.t, row, v, _row_sigma(z.sigma, row))
    f = src.fixed_position
    assert f is not None
    return Observation(name, a.t, row, f.position[row], _row_sigma(f.sigma, row))


# --- the problem ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Problem:
    """The prepared problem (the module docstring says what each field is)."""

    src: DataSource
    config: EskfConfig
    info: DatasetInfo
    timing: NavTiming
    model: FilterModel
    initial: InitialState
    steps: int
    schedule: AidingSchedule
    epochs: list[int]
    gap_noise: tuple[float, float]
    earth: Wgs84 | FlatEarth = field(repr=False)
    static_noise: StaticNoise | None = None

    @property
    def t0(self) -> float:
        """Start time, s: the end of IMU sample ``initial.index - 1``."""
        return self.initial.t

    def nav_times(self, steps: int | None = None) -> FloatArray:
        """End times of navigation steps 1 ... ``steps`` (default all), s."""
        n = self.steps if steps is None else steps
        return self.t0 + self.timing.T * np.arange(1, n + 1, dtype=np.float64)

    def stage(self) -> KhzStage:
        """A fresh pass of the kHz stage from the start."""
        return KhzStage(
            self.src,
            self.initial.index,
            self.timing,
            self.info.sensor_model.accel.lever_arms() if self.config.filter.size_effect else None,
        )

    def intervals(self, estimates: SensorEstimates, chunk: int = 1000) -> Iterator[Intervals]:
        """Every navigation interval compensated with fixed ``estimates``, ``chunk`` at a time."""
        stage = self.stage()
        done = 0
        while done < self.steps:
            m = min(chunk, self.steps - done)
            yield stage.next(m, estimates)
            done += m

    def observation(self, a: Aiding) -> Observation:
        """The value, 1-sigma and lever arm of a scheduled measurement."""
        return observation(self.src, a)


def prepare(src: DataSource, config: EskfConfig, *, initial: InitialState | None = None) -> Problem:
    """Build the problem once: timing, model, initial state, schedule and epochs.

    Parameters
    ----------
    src : DataSource
    config : EskfConfig
    initial : InitialState, optional
        Start here instead of where ``config.initial`` says (Monte Carlo runs
        draw their initial errors this way).

    Raises
    ------
    DataError
        When the rates do not fit, the initial state cannot be found, or
        fewer IMU samples than one navigation interval follow the start.
    """
    info = src.info
    timing = nav_timing(info, config)
    model = resolve_model(config, info.sensor_model)
    init = initial if initial is not None else initial_state(src, config, timing.h)
    static: StaticNoise | None = None
    if config.noise.static_estimate != "off":
        found = measure_static(src, config, timing.h, init.position)
        if found is not None:
            model, static = apply_static(model, found, config.noise.static_estimate)
    steps = _Feed(src, init.index, timing.h).available() // timing.samples
    if steps < 1:
        raise DataError("fewer IMU samples than one navigation interval after the start")
    due, skipped, withheld = _schedule(src, config, init.t, timing.T, steps)
    every = max(1, round(config.filter.epoch_interval_s / timing.T))
    epochs = sorted(set(due) | set(range(every, steps + 1, every)) | {steps})
    gaps = config.gaps
    return Problem(
        src=src,
        config=config,
        info=info,
        timing=timing,
        model=model,
        initial=init,
        steps=steps,
        schedule=AidingSchedule(due, skipped, withheld),
        epochs=epochs,
        gap_noise=(gaps.rate_sigma_deg_per_s * units.DEG, gaps.accel_sigma_m_per_s2),
        earth=_earth(info),
        static_noise=static,
    )
