r"""What the smoother reads: navigation-rate increments, regressors, aiding, a nominal path.

:func:`prepare` builds a :class:`SmootherInput` from a data source and a
configuration with the filter's own pieces: the gap-bridging feed, the kHz
stage of :func:`~flexobs.estimators.compensation.compensate` (with the *fixed*
starting sensor estimates, so the smoother estimates corrections to them),
the aiding schedule with its outages and the initial state. It also runs the
filter once: its navigation solution is the smoother's initial guess and the
nominal path about which the frame corrections of each keyframe interval are
evaluated (:mod:`flexobs.estimators.smoother.graph`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flexobs.errors import DataError
from flexobs.estimators import eskf
from flexobs.estimators.alignment import InitialState
from flexobs.estimators.compensation import SensorEstimates, compensate
from flexobs.estimators.config import EskfConfig, FilterModel, resolve_model
from flexobs.models.attitude import CONING_ALGORITHMS

FloatArray = NDArray[np.float64]

CHUNK_STEPS = 4096
"""Navigation intervals compensated at a time."""


@dataclass(frozen=True)
class Aiding:
    """One measurement: its time, stream and row in that stream."""

    t: float
    stream: str
    row: int


@dataclass
class SmootherInput:
    """A prepared problem for the smoother (``steps`` navigation intervals of ``T`` s).

    Attributes
    ----------
    t0 : float
        Time of the initial state, s; step ``k`` ends at ``t0 + k T``.
    T, h : float
        Navigation interval and IMU sample interval, s.
    phi, dv_b, dp_b : ndarray, shape (steps, 3)
        Compensated increments per navigation interval (rad, m/s, m), body
        axes at the interval's start, with ``sensors`` applied.
    regressor : ndarray, shape (steps, 3)
        Flexure regressors ``Phi_i`` per interval, (m/s^2) rad.
    gap : ndarray, shape (steps,)
        Bridged IMU samples per interval.
    keyframes : ndarray of int, shape (K,)
        Navigation step index of each keyframe, the first 0.
    aiding : dict
        Measurements by the keyframe (step index) at which they are applied.
    nominal : ndarray, shape (steps + 1, 10)
        Position, velocity, quaternion at each step end (row 0: the initial state).
    nominal_params : ndarray, shape (steps + 1, n - 9)
        The filter's sensor estimates at each step (held between its epochs).
    sensors : SensorEstimates
        The fixed sensor estimates applied to the samples.
    """

    frame: str
    gravity: float
    t0: float
    T: float
    h: float
    phi: FloatArray
    dv_b: FloatArray
    dp_b: FloatArray
    regressor: FloatArray
    gap: FloatArray
    keyframes: NDArray[np.int64]
    aiding: dict[int, list[Aiding]]
    nominal: FloatArray
    nominal_params: FloatArray
    sensors: SensorEstimates
    model: FilterModel
    initial: InitialState
    counts: dict[str, object]

    @property
    def steps(self) -> int:
        return int(self.phi.shape[0])


def prepare(
    src: eskf.DataSource,
    config: EskfConfig,
    initial: InitialState | None = None,
    progress: Callable[[int], None] | None = None,
    filter_run: eskf.EskfResult | None = None,
) -> SmootherInput:
    """The smoother's inputs from a data source (see the module docstring).

    ``filter_run`` is a filter run of the same data, configuration and initial
    state to use instead of running one.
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
    model = resolve_model(config, info.sensor_model)
    init = initial if initial is not None else eskf._initial(src, config, h)
    # the nominal path: one filter run from the same initial state
    nominal_run = (
        filter_run
        if filter_run is not None
        else eskf.run_eskf(src, config, initial=init, progress=progress)
    )
    feed = eskf._Feed(src, init.index, h)
    steps = feed.available() // N
    if steps < 1:
        raise DataError("fewer IMU samples than one navigation interval after the start")
    sensors = init.sensors.copy() if init.sensors is not None else SensorEstimates()
    phi, dv_b, dp_b = (np.empty((steps, 3)) for _ in range(3))
    reg, gap = np.empty((steps, 3)), np.empty(steps)
    previous = None
    done = 0
    while done < steps:
        m = min(CHUNK_STEPS, steps - done)
        d, u, fl = feed.take(m * N)
        c = compensate(d, u, h, sensors, N, previous, f.coning)
        previous = c.last
        sl = slice(done, done + m)
        phi[sl], dv_b[sl], dp_b[sl] = c.increments.phi, c.increments.dv_b, c.increments.dp_b
        reg[sl] = c.regressor
        gap[sl] = fl.reshape(m, N).sum(axis=1)
        done += m
    due, skipped, withheld = eskf._schedule(src, config, init.t, T, steps)
    every = max(1, round(f.epoch_interval_s / T))
    keyframes = np.array(
        sorted({0} | set(due) | set(range(every, steps + 1, every)) | {steps}), dtype=np.int64
    )
    aiding = {k: [Aiding(a.t, a.stream, a.row) for a in v] for k, v in due.items()}
    # nominal at every step end: the filter's solution (it may have stopped early: hold it)
    nominal = np.empty((steps + 1, 10))
    nominal[0, 0:3], nominal[0, 3:6], nominal[0, 6:10] = init.position, init.v_n, init.q_nb
    r = nominal_run
    got = r.nav_t.size
    nominal[1 : got + 1, 0:3] = r.nav_position
    nominal[1 : got + 1, 3:6] = r.nav_v
    nominal[1 : got + 1, 6:10] = r.nav_q
    if got < steps:
        nominal[got + 1 :] = nominal[got]
    ns = model.layout.size - 9
    params = np.zeros((steps + 1, ns))
    params[0] = sensors.vector(model.layout)
    idx = np.minimum(r.epoch_index, steps)
    for k0, k1, p in zip(np.concatenate([[0], idx[:-1]]), idx, r.epoch_params, strict=True):
        params[k0 + 1 : k1 + 1] = p
    if idx.size and idx[-1] < steps:
        params[idx[-1] + 1 :] = r.epoch_params[-1]
    counts: dict[str, object] = {
        "outside_navigated_span": {k: v for k, v in skipped.items() if v},
        "withheld_by_outages": {k: v for k, v in withheld.items() if v},
        "gaps": len(feed.gaps),
        "bridged_samples": feed.filled,
    }
    gravity = float(info.gravity) if info.frame == "flat" else float("nan")
    return SmootherInput(
        frame=info.frame,
        gravity=gravity,
        t0=init.t,
        T=T,
        h=h,
        phi=phi,
        dv_b=dv_b,
        dp_b=dp_b,
        regressor=reg,
        gap=gap,
        keyframes=keyframes,
        aiding=aiding,
        nominal=nominal,
        nominal_params=params,
        sensors=sensors,
        model=model,
        initial=init,
        counts=counts,
    )
