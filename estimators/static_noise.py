r"""Sensor noise measured on a static stretch of the log, against the stated sensor grade.

A data set's sensor grade is what the importer was told (a preset or data-sheet
figures); the unit in the vehicle may be worse. Where the log holds a stretch
at rest, its IMU output shows the unit's own white noise and a lower bound of
its biases, and the filter uses them where the grade is optimistic
(``noise.static_estimate = "inflate"``, the default: never below the grade),
or in place of the grade (``"replace"``, which may also lower it), or not at
all (``"off"``). ``docs/estimation.md`` describes the keys.

Finding the stretch
-------------------
The log (up to ``noise.static_search_s`` from its start, within one run of
samples free of gaps) is cut into 1-s windows. Summing the increments over a
window averages broadband vibration (engine, road) out; motion does not
average out. A static stretch is a run of windows whose mean specific force
stays within :data:`FORCE_TOLERANCE` and whose mean rate stays within
:data:`RATE_TOLERANCE` of the run's mean, and whose per-sample scatter (noise
and vibration) stays within :data:`ROUGHNESS_RATIO` of the run's; the first
and the last window of a run are dropped (they hold the start and end of the
motion), and of the runs of at least ``noise.static_min_s`` the quietest (the
least scatter of the specific force) is taken. Where GNSS fixes fall in it,
they must stay within three of their sigmas (plus
:data:`GNSS_STATIC_SLACK`) of their mean, or the stretch is not at rest (a
vehicle cruising straight on a smooth road looks static to an IMU).

What is measured
----------------
On a stretch at rest the true rate and specific force are constant (the
Earth's rate and gravity), so the Allan variance of the angle and velocity
sums is that of the sensors alone. At cluster time ``tau`` (overlapping
estimator, IEEE Std 952-1997, annex C) white rate noise of density ``N``
gives ``sigma^2(tau) = N^2 / tau``; vibration (a bounded velocity or angle)
and quantization add ``3 Q^2 / tau^2``. :func:`allan_white_noise` fits both
over cluster times from a quarter to four times :data:`ALLAN_TAU` (1 s):
long enough that vibration above a few Hz has mostly averaged out, short
enough that bias instability of automotive or better units adds less than a
few percent. The three axes' variances are averaged. The fit gives its own
1-sigma: 3.4 % for a minute of white noise, 6.3 % with 3 mm/s of 25 Hz
vibration (``tests/test_static_noise.py`` checks it against the scatter of
200 seeded minutes), and reads low by up to half of it (the non-negative
second term takes up some of the white noise); strong vibration leaves the
white part unresolved, and the sigma says so.

Biases are not separable from the unknown attitude at rest, but two lower
bounds are: the largest axis of the mean rate less the Earth's rate (which
at most makes up that much of any axis), and the difference between the
magnitudes of the mean specific force and gravity (the bias along the
vertical). Where either exceeds three of the grade's prior sigmas, the grade
is optimistic and the filter's prior bias sigma is raised to the bound
(:func:`apply`).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Final

import numba
import numpy as np
from numpy.typing import NDArray

from flexobs.datasets.data import GnssStream
from flexobs.models import units
from flexobs.models.earth import OMEGA_IE, normal_gravity

if TYPE_CHECKING:
    from flexobs.estimators.config import EskfConfig, FilterModel
    from flexobs.estimators.problem import DataSource

FloatArray = NDArray[np.float64]

WINDOW_S: Final = 1.0
"""Length of the windows whose means decide rest, s."""

FORCE_TOLERANCE: Final = 0.05
"""Largest departure of a window's mean specific force from the stretch's, m/s^2 (5 mg).

Car accelerations and braking are tenths of m/s^2 and more; the 1-s mean of
the white noise of even a poor MEMS accelerometer (300 micro-g/sqrt(Hz)) is 3 mg."""

RATE_TOLERANCE: Final = 0.2 * units.DEG
"""Largest departure of a window's mean rate from the stretch's, rad/s (0.2 deg/s).

Turns are degrees per second; the 1-s mean of a poor MEMS gyro's white noise
(2 deg/sqrt(hr)) is 0.03 deg/s."""

ROUGHNESS_RATIO: Final = 1.5
"""Largest ratio between a window's per-sample scatter about its mean and the stretch's.

At rest the scatter is the white noise plus steady vibration (an idling engine) and
stays within a few percent from window to window; a shaker dwell or a road switched
on changes it by far more: the log is then not at the same rest, and the Allan
variance of a vibration that starts and stops is no sensor noise."""

GNSS_STATIC_SLACK: Final = 0.5
"""Added to three GNSS sigmas in the no-motion check of the fixes, m."""

ANALYSIS_MAX_S: Final = 120.0
"""At most this much of the stretch (its start) goes into the Allan fit, s: two minutes
measure a random walk to a few percent, and the cost stays that of two minutes of samples."""

SIGNIFICANCE: Final = 3.0
"""How many of its own sigmas a measured figure must exceed the grade's by to replace it."""

GRAVITY_MODEL_ERROR: Final = 1e-3
"""Departure of the actual gravity from the normal gravity model allowed for, m/s^2 (100 micro-g:
anomalies and deflections of the vertical reach this in mountains)."""

ALLAN_TAU: Final = 1.0
"""Central cluster time of the white-noise estimate, s."""


@dataclass(frozen=True)
class StaticNoise:
    """What a static stretch shows, SI, and what the filter used.

    Attributes
    ----------
    t_start, t_end : float
        The stretch, s.
    arw, vrw : float
        Measured angle and velocity random walk, rad/sqrt(s) and (m/s)/sqrt(s).
    arw_sigma, vrw_sigma : float
        Their 1-sigma.
    gyro_bias_bound, accel_bias_bound : float
        Lower bounds of the largest gyro bias (rad/s) and of the vertical
        accelerometer bias (m/s^2).
    grade : dict
        The grade's figures (same keys, SI).
    used : dict
        The figures the filter runs with (same keys, SI).
    """

    t_start: float
    t_end: float
    arw: float
    arw_sigma: float
    vrw: float
    vrw_sigma: float
    gyro_bias_bound: float
    accel_bias_bound: float
    grade: dict[str, float]
    used: dict[str, float]

    def report(self) -> dict[str, Any]:
        """The estimate in user units, for the result's counts and the command line."""
        scale = {
            "arw": (units.DEG_PER_SQRT_HR, "deg/sqrt(hr)"),
            "vrw": (units.MICRO_G_PER_SQRT_HZ, "micro-g/sqrt(Hz)"),
            "gyro_bias": (units.DEG_PER_HR, "deg/hr"),
            "accel_bias": (units.MICRO_G, "micro-g"),
        }
        measured = {
            "arw": self.arw,
            "vrw": self.vrw,
            "gyro_bias": self.gyro_bias_bound,
            "accel_bias": self.accel_bias_bound,
        }
        out: dict[str, Any] = {"t_start_s": self.t_start, "t_end_s": self.t_end}
        sigma = {"arw": self.arw_sigma, "vrw": self.vrw_sigma}
        for key, (s, unit) in scale.items():
            out[key] = {
                "unit": unit,
                "measured": measured[key] / s,
                **({"sigma": sigma[key] / s} if key in sigma else {}),
                "grade": self.grade[key] / s,
                "used": self.used[key] / s,
            }
        # how many times the grade's bias instability the filter runs with (1: the grade's)
        out["bias_instability_ratio"] = {
            sensor: self.used.get(f"{sensor}_instability_ratio", 1.0)
            for sensor in ("gyro", "accel")
        }
        return out

    def line(self) -> str:
        """One line: the stretch and each figure, measured against the grade."""
        return report_line(self.report())


def report_line(r: dict[str, Any]) -> str:
    """The line of :meth:`StaticNoise.line` from its :meth:`~StaticNoise.report`."""
    parts = []
    for key, name in (
        ("arw", "ARW"),
        ("vrw", "VRW"),
        ("gyro_bias", "gyro bias >="),
        ("accel_bias", "accel bias >="),
    ):
        v = r[key]
        mark = " (used)" if v["used"] != v["grade"] else ""
        parts.append(f"{name} {v['measured']:.3g}{mark} vs grade {v['grade']:.3g} {v['unit']}")
    ratio = r.get("bias_instability_ratio", {})
    raised = [f"{k} x{v:.3g}" for k, v in ratio.items() if v > 1.0]
    if raised:
        parts.append("bias instability " + ", ".join(raised) + " of the grade (used)")
    return f"static stretch {r['t_start_s']:.1f}-{r['t_end_s']:.1f} s: " + ", ".join(parts)


def find_static(
    dtheta: FloatArray, dv: FloatArray, h: float, min_s: float
) -> tuple[int, int] | None:
    """The stretch at rest to measure, as ``(start, stop)`` sample indices, or None.

    :func:`quietest` of :func:`static_runs` (same parameters).
    """
    best = quietest(static_runs(dtheta, dv, h, min_s))
    return None if best is None else (best[0], best[1])


def static_runs(
    dtheta: FloatArray,
    dv: FloatArray,
    h: float,
    min_s: float,
    rate_tolerance: float = RATE_TOLERANCE,
    force_tolerance: float = FORCE_TOLERANCE,
) -> list[tuple[int, int, float]]:
    """Every run of samples at rest of at least ``min_s``, with its scatter.

    Parameters
    ----------
    dtheta, dv : ndarray, shape (n, 3)
        Contiguous IMU increments (no gaps), rad and m/s.
    h : float
        Sample interval, s.
    min_s : float
        Shortest stretch accepted, s.
    rate_tolerance, force_tolerance : float
        rad/s and m/s^2 (:data:`RATE_TOLERANCE`, :data:`FORCE_TOLERANCE`).

    Returns
    -------
    list of (int, int, float)
        ``(start, stop)`` sample indices in whole windows of :data:`WINDOW_S` (the
        runs' end windows dropped) and the mean per-sample scatter of the specific
        force about its window means, m/s^2 (a shaker dwell or a rough road is steady
        too, but louder).
    """
    n1 = max(1, round(WINDOW_S / h))
    m = dtheta.shape[0] // n1
    if m < 3:
        return []
    w, f, rough = _window_statistics(
        np.ascontiguousarray(dtheta[: m * n1], dtype=np.float64),
        np.ascontiguousarray(dv[: m * n1], dtype=np.float64),
        float(h),
        n1,
    )
    found: list[tuple[int, int, float]] = []
    i = 0
    while i < m:
        # grow a run from window i while every window stays near the run's running mean,
        # and its scatter near the run's (a vibration switched on is not the same rest)
        j, sw, sf, sr = i + 1, w[i].copy(), f[i].copy(), rough[i].copy()
        while j < m:
            k = j - i
            mw, mf, mr = sw / k, sf / k, sr / k
            if (
                np.max(np.abs(w[j] - mw)) > rate_tolerance
                or np.max(np.abs(f[j] - mf)) > force_tolerance
                or np.any(rough[j] > ROUGHNESS_RATIO * mr)
                or np.any(rough[j] * ROUGHNESS_RATIO < mr)
            ):
                break
            sw += w[j]
            sf += f[j]
            sr += rough[j]
            j += 1
        a, b = (i + 1 if i > 0 else i), j - 1 if j < m else j
        if (b - a) * n1 * h >= min_s:
            found.append((a, b, float(np.mean(rough[a:b, 1]))))
        i = j
    return [(a * n1, b * n1, q) for a, b, q in found]


@numba.njit(cache=True)
def _window_statistics(
    dtheta: FloatArray, dv: FloatArray, h: float, n1: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Mean rate and specific force of each window of ``n1`` samples, shapes (m, 3), and
    the per-sample scatter of each about its window's mean, rms over the axes, shape
    (m, 2) (compiled).

    The scatter is formed about the mean in a second pass over the window, as the
    two-pass variance of the array form: one pass over the log instead of a dozen
    temporaries of its size.
    """
    m = dtheta.shape[0] // n1
    w = np.zeros((m, 3))
    f = np.zeros((m, 3))
    rough = np.empty((m, 2))
    for i in range(m):
        lo = i * n1
        for k in range(lo, lo + n1):
            for a in range(3):
                w[i, a] += dtheta[k, a] / h
                f[i, a] += dv[k, a] / h
        for a in range(3):
            w[i, a] /= n1
            f[i, a] /= n1
        sw = 0.0
        sf = 0.0
        for k in range(lo, lo + n1):
            for a in range(3):
                x = dtheta[k, a] / h - w[i, a]
                y = dv[k, a] / h - f[i, a]
                sw += x * x
                sf += y * y
        rough[i, 0] = np.sqrt(sw / (3 * n1))
        rough[i, 1] = np.sqrt(sf / (3 * n1))
    return w, f, rough


def quietest(runs: list[tuple[int, int, float]]) -> tuple[int, int, float] | None:
    """Of runs ``(start, stop, scatter)``, the longest of those about as quiet as the quietest.

    "About as quiet": a scatter within :data:`ROUGHNESS_RATIO` of the smallest, so
    an engine idling at two stops is one kind of rest and the longer one is taken,
    while a shaker dwell, however long, is not rest.
    """
    if not runs:
        return None
    least = min(r[2] for r in runs)
    return max((r for r in runs if r[2] <= ROUGHNESS_RATIO * least), key=lambda r: r[1] - r[0])


def allan_variance(x: FloatArray, h: float, m: int) -> float:
    """Overlapping Allan variance of increments ``x`` (n, 3) at ``m`` samples, axes averaged.

    Unit: that of ``x`` squared per s^2 (the variance of the mean rate over ``m h``).
    """
    return _allan_from_sums(np.concatenate([np.zeros((1, 3)), np.cumsum(x, axis=0)]), h, m)


def _allan_from_sums(s: FloatArray, h: float, m: int) -> float:
    """:func:`allan_variance` from the running sums ``s`` (n + 1, 3), starting at zero."""
    d = s[2 * m :] - 2.0 * s[m:-m] + s[: -2 * m]
    tau = m * h
    return float(np.mean(d * d)) / (2.0 * tau * tau)


def _nnls2(A: FloatArray, b: FloatArray) -> FloatArray:
    """Non-negative least squares with two unknowns: ``min |A c - b|, c >= 0``, A (k, 2).

    The unconstrained solution when it is feasible, else the better of the two
    one-unknown fits with the other at zero (the optimum then lies on an edge).
    """
    c, *_ = np.linalg.lstsq(A, b, rcond=None)
    if np.all(c >= 0.0):
        return np.asarray(c, dtype=float)
    best, best_r = np.zeros(2), float(b @ b)
    for j in range(2):
        a = A[:, j]
        cj = max(0.0, float(a @ b) / float(a @ a))
        r = float(np.sum((b - cj * a) ** 2))
        if r < best_r:
            best, best_r = np.eye(2)[j] * cj, r
    return best


def allan_white_noise(x: FloatArray, h: float, tau: float = ALLAN_TAU) -> tuple[float, float]:
    """White-noise density of increments from their Allan variance about ``tau``, and its sigma.

    The Allan variance at the cluster times ``tau / 4 ... 4 tau`` (those that
    leave at least ten clusters) is fitted with the two terms that dominate
    short clusters (IEEE Std 952-1997, annex C):
    ``sigma^2(tau) = N^2 / tau + 3 Q^2 / tau^2``. The second is quantization
    and, on a static log, the bounded velocity or angle of vibration, which a
    filter must not take for a random walk. The fit is linear in
    ``sigma^2 tau^2 = N^2 tau + 3 Q^2``, non-negative, weighted by each
    point's relative uncertainty ``sqrt(2 tau_k / (4.5 T))`` (about
    ``1.5 T / tau_k`` degrees of freedom per axis, three axes) about the fitted
    curve (two passes, so a low point does not pull the fit down).

    Parameters
    ----------
    x : ndarray, shape (n, 3)
        Increments (angle or velocity) over samples of ``h`` seconds.
    h, tau : float
        Sample interval and central cluster time, s.

    Returns
    -------
    N : float
        Unit of ``x`` per sqrt(s).
    sigma : float
        Its 1-sigma from the fit's covariance, same unit. When vibration
        swamps the white part, ``N`` is small against ``sigma``: the data
        cannot show it.
    """
    n = x.shape[0]
    T = n * h
    ms = sorted({max(1, round(tau * f / h)) for f in (0.25, 0.5, 1.0, 2.0, 4.0)})
    ms = [m for m in ms if n // m >= 10] or [max(1, n // 10)]
    taus = np.array([m * h for m in ms])
    sums = np.concatenate([np.zeros((1, 3)), np.cumsum(x, axis=0)])
    y = np.array([_allan_from_sums(sums, h, m) for m in ms]) * taus**2
    A = np.column_stack([taus, np.ones_like(taus)])
    rel = np.sqrt(2.0 * taus / (4.5 * T))
    model = y
    for _ in range(2):
        w = 1.0 / (np.maximum(model, 1e-300) * rel)
        coef = _nnls2(A * w[:, None], y * w)
        model = A @ coef
    Aw = A * w[:, None]
    cov = np.linalg.pinv(Aw.T @ Aw)
    var_n2 = float(cov[0, 0])
    N = math.sqrt(coef[0])
    # sigma of N from that of N^2: the delta method where N stands clear of its noise,
    # else the square root of the sigma of N^2 (where the delta method would blow up)
    s_n2 = math.sqrt(max(var_n2, 0.0))
    sigma = s_n2 / (2.0 * N) if N * N > s_n2 else math.sqrt(s_n2)
    return N, sigma


def _gnss_at_rest(gnss: GnssStream | None, t0: float, t1: float, frame: str) -> bool:
    if gnss is None:
        return True
    k = (gnss.t >= t0) & (gnss.t <= t1)
    if np.count_nonzero(k) < 2:
        return True
    p = gnss.position[k]
    if frame == "wgs84":
        from flexobs.models.earth import Wgs84

        d = Wgs84().offset(np.broadcast_to(p.mean(axis=0), p.shape), p)
    else:
        d = p - p.mean(axis=0)
    limit = 3.0 * gnss.position_sigma[k] + GNSS_STATIC_SLACK
    return bool(np.all(np.abs(d) <= limit))


def measure(
    src: DataSource, config: EskfConfig, h: float, position: FloatArray
) -> StaticNoise | None:
    """Find the quietest static stretch in the first ``noise.static_search_s``; measure it.

    ``position`` is where the filter starts (``(lat, lon, h)`` in rad, rad, m on
    WGS-84), for the normal gravity there.

    Each run of samples between gaps is searched on its own, so a start-up gap
    (or any other) never falls inside the stretch.

    Returns
    -------
    StaticNoise or None
        None when there is no stretch at rest of ``noise.static_min_s``; the
        ``grade`` and ``used`` figures are filled in by :func:`apply`.
    """
    n = config.noise
    end = min(src.imu_count, round(n.static_search_s / h))
    cuts = [0, *sorted(k for k, _, _ in src.gaps if 0 < k < end), end]
    runs: list[tuple[int, int, float]] = []
    for lo, hi in itertools.pairwise(cuts):
        if (hi - lo) * h < n.static_min_s:
            continue
        c = src.read_imu(lo, hi)
        for a, b, q in static_runs(c.dtheta, c.dv, h, n.static_min_s):
            if _gnss_at_rest(src.gnss, float(c.t[a]) - h, float(c.t[b - 1]), src.info.frame):
                runs.append((lo + a, lo + b, q))
    best = quietest(runs)
    if best is None:
        return None
    c = src.read_imu(best[0], best[1])
    d, u = c.dtheta, c.dv
    fit = min(len(c), round(ANALYSIS_MAX_S / h))
    df, uf = d[:fit], u[:fit]
    T = len(c) * h
    w_mean = d.sum(axis=0) / T
    f_mean = np.linalg.norm(u.sum(axis=0) / T)
    # a real log in a flat frame still turns with the Earth: subtracting its rate keeps
    # the bound a lower bound whatever the frame
    if src.info.frame == "flat":
        g = float(src.info.gravity)
    else:
        g = float(normal_gravity(float(position[0]), float(position[2])))
    arw, arw_sigma = allan_white_noise(df, h)
    vrw, vrw_sigma = allan_white_noise(uf, h)
    return StaticNoise(
        t_start=float(c.t[0]) - h,
        t_end=float(c.t[-1]),
        arw=arw,
        arw_sigma=arw_sigma,
        vrw=vrw,
        vrw_sigma=vrw_sigma,
        gyro_bias_bound=max(0.0, float(np.max(np.abs(w_mean))) - OMEGA_IE),
        accel_bias_bound=abs(float(f_mean) - g),
        grade={},
        used={},
    )


def apply(model: FilterModel, found: StaticNoise, mode: str) -> tuple[FilterModel, StaticNoise]:
    """The filter model with the measured noise where ``mode`` says; and the record.

    ``"inflate"`` takes a measured white-noise density where it exceeds the
    grade's by more than :data:`SIGNIFICANCE` of its own 1-sigma (from
    :func:`allan_white_noise`), so that a unit that meets its grade, or a log
    whose vibration hides the white noise, keeps the grade's figures;
    ``"replace"`` takes the measured densities whatever they are. In both a
    bias bound replaces the grade's prior sigma where it exceeds
    :data:`SIGNIFICANCE` of those sigmas (for the accelerometer, plus
    :data:`GRAVITY_MODEL_ERROR`): a grade that says such a bias is
    implausible is optimistic. A lower bound never lowers a prior.

    Where a white-noise density is raised, the unit is shown to be that many
    times worse than its grade, and its in-run bias instability (the
    Gauss-Markov sigma of ``gyro_bias_gm`` / ``accel_bias_gm``, or the random
    walk of a bias block that carries it) is raised by the same ratio: a stretch
    of a minute cannot measure an instability of a 100-s correlation time
    (below the white noise up to the cluster times it resolves), and a unit whose white
    noise is four times its data sheet's keeps the sheet's instability only by
    chance. Kept at the sheet, the filter's bias follows the true one too
    slowly and its position between fixes is several sigmas off
    (``tests/test_vehicle_log.py``). The ratio never lowers an instability.
    """
    L = model.layout
    gs, as_ = L.slice("gyro_bias"), L.slice("accel_bias")
    grade = {
        "arw": model.arw,
        "vrw": model.vrw,
        "gyro_bias": float(model.prior_sigma[gs.start - 9]),
        "accel_bias": float(model.prior_sigma[as_.start - 9]),
    }

    def white(measured: float, sigma: float, stated: float) -> float:
        if mode == "replace" or measured - SIGNIFICANCE * sigma > stated:
            return measured
        return stated

    def bias(bound: float, stated: float, floor: float) -> float:
        return bound if bound > SIGNIFICANCE * stated + floor else stated

    used = {
        "arw": white(found.arw, found.arw_sigma, grade["arw"]),
        "vrw": white(found.vrw, found.vrw_sigma, grade["vrw"]),
        "gyro_bias": bias(found.gyro_bias_bound, grade["gyro_bias"], 0.0),
        "accel_bias": bias(found.accel_bias_bound, grade["accel_bias"], GRAVITY_MODEL_ERROR),
    }
    prior = np.array(model.prior_sigma, dtype=float)
    prior[gs.start - 9 : gs.stop - 9] = used["gyro_bias"]
    prior[as_.start - 9 : as_.stop - 9] = used["accel_bias"]
    walk = np.array(model.random_walk, dtype=float)
    for sensor, key in (("gyro", "arw"), ("accel", "vrw")):
        ratio = max(1.0, used[key] / grade[key]) if grade[key] > 0.0 else 1.0
        grade[f"{sensor}_instability_ratio"] = 1.0
        used[f"{sensor}_instability_ratio"] = ratio
        gm = f"{sensor}_bias_gm"
        # the exact Gauss-Markov block: sigma and driving noise; else the bias block's
        # random walk, which stands for the instability there
        block = L.slice(gm) if L.has(gm) else L.slice(f"{sensor}_bias")
        part = slice(block.start - 9, block.stop - 9)
        if L.has(gm):
            prior[part] *= ratio
        walk[part] *= ratio * ratio
    out = replace(model, arw=used["arw"], vrw=used["vrw"], prior_sigma=prior, random_walk=walk)
    return out, replace(found, grade=grade, used=used)
