r"""What the smoother reads: the prepared problem, increments at fixed estimates, a nominal path.

:func:`prepare` builds a :class:`SmootherInput` over the front end of
:mod:`flexobs.estimators.problem` (the same timing, model, initial state,
kHz stage, aiding schedule and epochs as the filter): one pass of the kHz
stage with the *fixed* starting sensor estimates, so the smoother estimates
corrections to them, and one filter run (:func:`flexobs.estimators.eskf.run`)
over the same problem, whose navigation solution is the smoother's initial
guess and the nominal path about which the frame corrections of each
keyframe interval are evaluated (:mod:`flexobs.estimators.smoother.graph`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flexobs.estimators import eskf, problem
from flexobs.estimators.alignment import InitialState
from flexobs.estimators.compensation import SensorEstimates
from flexobs.estimators.config import EskfConfig, FilterModel
from flexobs.estimators.problem import Aiding, DataSource

FloatArray = NDArray[np.float64]

CHUNK_STEPS = 4096
"""Navigation intervals compensated at a time."""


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
    problem: problem.Problem
    """The prepared problem (its observations give each measurement's data)."""
    rectification: FloatArray | None = None
    """The accelerometers' rectification regressors per interval, shape (steps, 6)
    (:class:`~flexobs.estimators.problem.Intervals`)."""

    @property
    def steps(self) -> int:
        return int(self.phi.shape[0])


def prepare(
    src: DataSource,
    config: EskfConfig,
    initial: InitialState | None = None,
    progress: Callable[[int], None] | None = None,
    filter_run: eskf.EskfResult | None = None,
) -> SmootherInput:
    """The smoother's inputs from a data source (see the module docstring).

    ``filter_run`` is a filter run of the same data, configuration and initial
    state to use instead of running one.
    """
    return from_problem(problem.prepare(src, config, initial=initial), progress, filter_run)


def from_problem(
    prob: problem.Problem,
    progress: Callable[[int], None] | None = None,
    filter_run: eskf.EskfResult | None = None,
) -> SmootherInput:
    """The smoother's inputs over a prepared problem (see the module docstring)."""
    timing, init, model = prob.timing, prob.initial, prob.model
    nominal_run = filter_run if filter_run is not None else eskf.run(prob, progress=progress)
    steps = prob.steps
    sensors = init.sensors.copy() if init.sensors is not None else SensorEstimates()
    phi, dv_b, dp_b = (np.empty((steps, 3)) for _ in range(3))
    reg, gap, rect = np.empty((steps, 3)), np.empty(steps), np.zeros((steps, 6))
    stage = prob.stage()
    done = 0
    while done < steps:
        iv = stage.next(min(CHUNK_STEPS, steps - done), sensors)
        sl = slice(done, done + iv.count)
        inc = iv.increments
        phi[sl], dv_b[sl], dp_b[sl] = inc.phi, inc.dv_b, inc.dp_b
        reg[sl], gap[sl] = iv.regressor, iv.bridged
        if iv.rectification is not None:
            rect[sl] = iv.rectification
        done += iv.count
    keyframes = np.array([0, *prob.epochs], dtype=np.int64)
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
    params = np.zeros((steps + 1, model.layout.size - 9))
    params[0] = sensors.vector(model.layout)
    idx = np.minimum(r.epoch_index, steps)
    for k0, k1, p in zip(np.concatenate([[0], idx[:-1]]), idx, r.epoch_params, strict=True):
        params[k0 + 1 : k1 + 1] = p
    if idx.size and idx[-1] < steps:
        params[idx[-1] + 1 :] = r.epoch_params[-1]
    sched = prob.schedule
    counts: dict[str, object] = {
        "outside_navigated_span": {k: v for k, v in sched.outside_navigated_span.items() if v},
        "withheld_by_outages": {k: v for k, v in sched.withheld_by_outages.items() if v},
        "gaps": stage.gaps,
        "bridged_samples": stage.bridged_samples,
    }
    frame = prob.info.frame
    return SmootherInput(
        frame=frame,
        gravity=float(prob.info.gravity) if frame == "flat" else float("nan"),
        t0=prob.t0,
        T=timing.T,
        h=timing.h,
        phi=phi,
        dv_b=dv_b,
        dp_b=dp_b,
        regressor=reg,
        gap=gap,
        keyframes=keyframes,
        aiding=sched.due,
        nominal=nominal,
        nominal_params=params,
        sensors=sensors,
        model=model,
        initial=init,
        counts=counts,
        problem=prob,
        rectification=rect,
    )
