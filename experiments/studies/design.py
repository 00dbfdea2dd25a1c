r"""Excitation design: which flight profiles make the flexure coefficients observable.

A profile is a scenario (:mod:`flexobs.datasets.scenario`). Its observability
is computed without simulating the kHz data and without a noise realisation
(``docs/design.md``):

- the vehicle's smooth motion is taken from the mission at a short navigation
  step (10 Hz by default), its increments by quadrature of the truth
  trajectory without vibration;
- the vibration enters through the means the filter's model takes of it
  (:func:`vibration_moments`): the rectified products ``E[f_i w_i]`` that the
  beta states see, added to the products of the vehicle's own motion
  (``-g psi_dot`` in turns); the block's acceleration covariance, which with the
  vehicle's specific force makes the accelerometers' rectification regressors
  ``E[f_j^2]`` and ``E[f_j f_p]``; and its vibration velocity, which adds to the
  GNSS velocity noise as the filter adds it. For random vibration each comes
  from the base PSD through the isolator's response
  (:func:`flexobs.models.isolator.rectified_products`,
  :func:`flexobs.models.isolator.motion_covariance`), for tones from one period
  of the source's own motion; each process weighted by its power gain in time;
- the filter's own transition and process noise
  (:func:`flexobs.estimators.propagation.propagate_stretch`, the compiled loop
  the ESKF runs) are evaluated along the truth, re-anchored to it at every
  epoch, with the filter model the configuration and the scenario's grade
  give (the grade's default states, 51 for a navigation-grade unit);
- the covariance recursion ``P+ = (I + P- Y)^-1 P-`` takes the information
  ``Y = sum H^T R^-1 H`` of the GNSS position and velocity fixes (the
  filter's measurement models, with the lever arm), none in outages.

What it leaves out: the fluctuation of the regressors about their mean (the
random part of ``f_i w_i`` over one epoch, which adds information a little
and does not change which combinations are learned), the filter's attitude
reset, and aiding other than GNSS. ``tests/test_design.py`` holds the recursion to
the filter's own covariance on a simulated profile.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from flexobs.datasets import scenario as sc
from flexobs.datasets import simulate as sm
from flexobs.datasets.data import SensorModel
from flexobs.datasets.vibration import RandomVibration, Sinusoids
from flexobs.estimators import measurements as meas
from flexobs.estimators import observability as ob
from flexobs.estimators.config import (
    ATTITUDE_SIGMA_DEG,
    POSITION_SIGMA_M,
    VELOCITY_SIGMA_M_PER_S,
    EskfConfig,
    resolve_model,
)
from flexobs.estimators.problem import Intervals
from flexobs.estimators.propagation import noise_vector, propagate_stretch
from flexobs.estimators.state import NAV, NAV_SIZE, StateLayout
from flexobs.models import units
from flexobs.models.earth import FlatEarth, Wgs84
from flexobs.models.isolator import motion_covariance, rectified_products
from flexobs.models.rotations import dcm_to_quat
from flexobs.models.sensors import PENDULUM_AXES
from flexobs.models.strapdown import NavigationIncrements

FloatArray = NDArray[np.float64]

BETA_NAMES: Final = ("beta_xy", "beta_xz", "beta_yx", "beta_yz", "beta_zx", "beta_zy")
_BETA_I: Final = (0, 0, 1, 1, 2, 2)  # acceleration axis of each coefficient
_BETA_J: Final = (1, 2, 0, 2, 0, 1)  # sensing axis

PSD_GRID: Final = np.geomspace(1.0, 5000.0, 6000)
"""Frequencies, Hz, at which the rectified products of random vibration are integrated."""


# --- the linear system of a profile -------------------------------------------------------------


@dataclass(frozen=True)
class ProfileSystem:
    """The noise-free analysis of one profile.

    Attributes
    ----------
    t : ndarray, shape (K,)
        Epoch times, s.
    layout : StateLayout
        The filter's states.
    P0 : ndarray, shape (n, n)
        Initial covariance, SI.
    P_beta : ndarray, shape (K, 6, 6)
        Covariance of ``beta`` after each epoch, (rad/(m/s^2))^2.
    P_final : ndarray, shape (n, n)
        The whole covariance after the last epoch.
    products : ndarray, shape (K, 3)
        Mean rectified products ``f_i w_i`` over each epoch (vehicle motion and
        vibration), (m/s^2)(rad/s).
    phases : dict
        Flight phase name -> list of ``(start, end)`` windows, s.
    Phi, Q, information : ndarray, shape (K, n, n), or None
        The per-epoch transition, process noise and measurement information
        (kept on request, for Gramians and tests).
    outage_drift : list of (float, float, ndarray (3, 3))
        Per GNSS outage that ends within the profile, ``(start, end, S)``: measured from
        the first epoch that starts inside it, the covariance ``S`` of the filter's mean
        attitude-error rate over it (north, east, down, (rad/s)^2), what its own model
        says the free-inertial drift spreads by over realisations (:func:`predicted_leg_drift`).
    outage_beta_drift : list of ndarray (3, 6)
        Per entry of ``outage_drift``, the filter's mean attitude-error rate over the
        outage per unit error of beta at the start (north, east, down, rad/s per
        rad/(m/s^2)): the mean error ``m`` of a filter whose data carry a beta that it
        does not expect, propagated as ``m <- Phi m`` and ``m <- (I + P Y)^-1 m`` at an
        update (its gain's ``I - K H``), from ``m = e_beta``. With beta known (the
        oracle's recursion) it is the uncorrected filter's drift regressor: ``J beta_true``
        is its mean drift on data that are not compensated.
    """

    t: FloatArray
    layout: StateLayout
    P0: FloatArray
    P_beta: FloatArray
    P_final: FloatArray
    products: FloatArray
    phases: dict[str, list[list[float]]]
    Phi: FloatArray | None = None
    Q: FloatArray | None = None
    information: FloatArray | None = None
    outage_drift: list[tuple[float, float, FloatArray]] = field(default_factory=list)
    outage_beta_drift: list[FloatArray] = field(default_factory=list)

    @property
    def beta(self) -> list[int]:
        return [self.layout.index(n) for n in BETA_NAMES]

    def linear_system(self) -> ob.LinearSystem:
        """The kept matrices as an :class:`~flexobs.estimators.observability.LinearSystem`."""
        if self.Phi is None or self.Q is None or self.information is None:
            raise ValueError("the matrices were not kept (keep_matrices=True)")
        return ob.LinearSystem(self.Phi, self.Q, self.information, self.P0)


def _earth_and_start(scn: sc.Scenario) -> tuple[Wgs84 | FlatEarth, FloatArray]:
    e = scn.earth
    if e.model == "wgs84":
        return Wgs84(), np.array(
            [e.start_lat_deg * units.DEG, e.start_lon_deg * units.DEG, e.start_alt_m]
        )
    return FlatEarth(e.gravity_m_per_s2), np.array([0.0, 0.0, -e.start_alt_m])


@dataclass(frozen=True)
class VibrationMoments:
    """The means of the block's vibration that the filter's model takes, at a set of times."""

    products: FloatArray
    """(n, 3): the rectified products ``E[f_i w_i]``, (m/s^2)(rad/s)."""
    acceleration: FloatArray
    """(n, 3, 3): the covariance of the block's acceleration, (m/s^2)^2."""
    velocity: FloatArray
    """(n, 3): the variance of its vibration velocity, (m/s)^2."""


def _tone_moments(source: Sinusoids) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:class:`VibrationMoments` of a set of tones while fully on, from one period of each.

    Tones of different frequencies are uncorrelated over a long stretch, so their
    moments add.
    """
    prod, acc, vel = np.zeros(3), np.zeros((3, 3)), np.zeros(3)
    for f, a, pa, r, pr in zip(
        source.frequency_hz,
        source.accel,
        source.accel_phase,
        source.rotation,
        source.rotation_phase,
        strict=True,
    ):
        one = Sinusoids((f,), (a,), (pa,), (r,), (pr,))
        t = np.arange(256) / (256 * f)
        m = one.motion(t)
        prod += np.mean(m.dp_ddot * m.dphi_dot, axis=0)
        acc += m.dp_ddot.T @ m.dp_ddot / t.size
        vel += np.mean(m.dp_dot**2, axis=0)
    return prod, acc, vel


def vibration_moments(scn: sc.Scenario, t: FloatArray) -> VibrationMoments:
    """The means of the scenario's vibration at times ``t`` (:class:`VibrationMoments`).

    Random processes: from their PSD through the isolator
    (:func:`~flexobs.models.isolator.rectified_products`,
    :func:`~flexobs.models.isolator.motion_covariance`), times each process's power
    gain at ``t``. Tones: their period average, times the power gain of their window.
    Swept sines are not modelled (they are refused).
    """
    if scn.vibration.sweep:
        raise ValueError("the design analysis does not model swept sines")
    prod, acc, vel = np.zeros((t.size, 3)), np.zeros((t.size, 3, 3)), np.zeros((t.size, 3))

    def add(gain2: FloatArray, p: FloatArray, a: FloatArray, v: FloatArray) -> None:
        prod[...] += gain2[:, None] * p
        acc[...] += gain2[:, None, None] * a
        vel[...] += gain2[:, None] * v

    for source in sm.build_vibration(scn, scn.seed):
        if isinstance(source, RandomVibration):
            for psd, level in zip(source.psds, source.levels, strict=True):
                S = psd(PSD_GRID)
                add(
                    level.gain(t) ** 2,
                    rectified_products(source.isolator, PSD_GRID, S),
                    motion_covariance(source.isolator, PSD_GRID, S, 2),
                    np.diag(motion_covariance(source.isolator, PSD_GRID, S, 1)),
                )
        elif isinstance(source, Sinusoids):
            moments = _tone_moments(source)
            if source.window is None:
                add(np.ones(t.size), *moments)
            else:
                from flexobs.datasets.vibration import _window_gain

                add(_window_gain(t, source.window, source.ramp)[0] ** 2, *moments)
    return VibrationMoments(prod, acc, vel)


def _vehicle_kinematics(
    mission: Any, earth: Wgs84 | FlatEarth, start: FloatArray, t: FloatArray
) -> tuple[FloatArray, ...]:
    """Position, velocity, C_nb, body rate, specific force and ``w_in_n`` on a time grid.

    The body is the vehicle (no vibration). The position integrates the
    position rate by the trapezoid rule on the grid, twice (the rate's own
    dependence on latitude and height); it only enters through the Earth-rate
    and gravity terms of the transition, to which metres do not matter.
    """
    veh = mission.state(t)
    v = veh.v_n
    dt = np.diff(t)[:, None]
    p = np.broadcast_to(start, (t.size, 3)).copy()
    for _ in range(2):
        rate = earth.position_rate(p, v)
        p = start + np.concatenate(
            [np.zeros((1, 3)), np.cumsum(0.5 * dt * (rate[1:] + rate[:-1]), axis=0)]
        )
    lat, h = earth.lat_h(p)
    w_ie = earth.earth_rate_n(lat)
    w_en = earth.transport_rate_n(lat, h, v)
    w_in = w_ie + w_en
    f_n = veh.a_n + np.cross(2.0 * w_ie + w_en, v) - earth.gravity_n(lat, h)
    C = veh.C_nv
    w_b = veh.w_nv_v + np.einsum("nji,nj->ni", C, w_in)
    f_b = np.einsum("nji,nj->ni", C, f_n)
    return p, v, C, w_b, f_b, w_in


def _outage(t: float, windows: Sequence[Sequence[float]]) -> bool:
    """Whether ``t`` falls in a GNSS outage (both ends included, as the simulator has it)."""
    return any(a <= t <= b for a, b in windows)


def analyse_profile(
    scn: sc.Scenario,
    *,
    config: EskfConfig | None = None,
    step_hz: float = 10.0,
    epoch_s: float = 1.0,
    keep_matrices: bool = False,
) -> ProfileSystem:
    """The noise-free covariance recursion of a profile (the module docstring says how).

    Parameters
    ----------
    scn : Scenario
        The profile.
    config : EskfConfig, optional
        Filter configuration (default: the defaults, 51 states for navigation grade).
    step_hz : float
        Navigation rate of the linearisation, Hz.
    epoch_s : float
        Filter epoch (and GNSS) interval, s; a multiple of ``1 / step_hz``.
    keep_matrices : bool
        Keep the per-epoch ``Phi``, ``Q`` and information (memory ``3 K n^2`` floats).
    """
    cfg = config or EskfConfig()
    earth, start = _earth_and_start(scn)
    mission = sm.build_mission(scn)
    spec = sm.build_imu_spec(scn)
    model = resolve_model(cfg, SensorModel.from_spec(spec, scn.imu.grade))
    L = model.layout
    n = L.size
    T = 1.0 / step_hz
    per = max(1, round(epoch_s / T))
    K = math.floor(scn.duration_s / (per * T) + 1e-9)
    steps = K * per
    t_grid: FloatArray = (
        0.5 * T * np.arange(2 * steps + 1, dtype=np.float64)
    )  # step ends (even) and midpoints (odd)
    kin = _vehicle_kinematics(mission, earth, start, t_grid)
    pos, vel, C, w_b, f_b, w_in = (np.asarray(x, dtype=np.float64) for x in kin)
    mid = slice(1, None, 2)
    # midpoint rule over a step: the smooth motion's rate changes by far less than 1e-6
    # of itself within 0.1 s, and the products of the vehicle's own f and w with it
    dtheta = T * w_b[mid]
    dv = T * f_b[mid]
    dp = 0.5 * T * dv
    vib = vibration_moments(scn, t_grid)
    reg = T * (f_b[mid] * w_b[mid] + vib.products[mid])
    # the accelerometers' rectification regressors: the means of f_j^2 and f_j f_p
    second = f_b[mid][:, :, None] * f_b[mid][:, None, :] + vib.acceleration[mid]
    axes, pendulum = np.arange(3), np.array(PENDULUM_AXES)
    psi = T * np.concatenate([second[:, axes, axes], second[:, axes, pendulum]], axis=1)
    node = 2 * per * np.arange(K + 1)  # grid index of each epoch
    vibration_var = vib.velocity[node]
    quats = dict(zip(node.tolist(), dcm_to_quat(C[node]), strict=True))
    flat = scn.earth.model == "flat"
    gravity = float(scn.earth.gravity_m_per_s2) if flat else 0.0

    P = np.zeros((n, n))
    sig = np.concatenate(
        [
            np.array(cfg.initial.attitude_sigma_deg or ATTITUDE_SIGMA_DEG) * units.DEG,
            np.array(cfg.initial.velocity_sigma_m_per_s or VELOCITY_SIGMA_M_PER_S),
            np.array(cfg.initial.position_sigma_m or POSITION_SIGMA_M),
        ]
    )
    P[L.navigation, L.navigation] = np.diag(sig**2)
    P[L.sensors, L.sensors] = np.diag(np.square(model.prior_sigma))
    P0 = P.copy()
    noise = noise_vector(model.arw, model.vrw, 1.0 / scn.imu.rate_hz)
    q_sensor = np.asarray(model.random_walk, dtype=float)
    decay = model.decay(T)
    gnss = scn.gnss
    outages = gnss.outages_s if gnss is not None else []
    arm = np.asarray(gnss.lever_arm_m, dtype=float) if gnss is not None else np.zeros(3)
    sp = np.asarray(gnss.position_sigma_m if gnss else (1.0, 1.0, 1.0), dtype=float)
    sv = np.asarray(gnss.velocity_sigma_m_per_s if gnss else (1.0, 1.0, 1.0), dtype=float)
    gnss_every = max(1, round(1.0 / (gnss.rate_hz * epoch_s))) if gnss is not None else 0

    beta = [L.index(b) for b in BETA_NAMES]
    P_beta = np.empty((K, 6, 6))
    keep = (
        (np.empty((K, n, n)), np.empty((K, n, n)), np.empty((K, n, n))) if keep_matrices else None
    )
    eye = np.eye(n)
    nav = np.zeros(NAV_SIZE)
    att = np.arange(n)[L.slice("attitude")]
    drift: list[tuple[float, float, FloatArray]] = []
    beta_drift: list[FloatArray] = []
    G = eye[:, beta].copy()  # mean error per unit beta error at the start, (n, 6)
    G_start = G
    leg: tuple[float, float, float, FloatArray, FloatArray, FloatArray] | None = None
    for k in range(K):
        j = node[k]
        t0 = float(t_grid[j])
        if leg is None:
            # the first epoch that starts inside an outage: from here the error evolves
            # unaided, x_end = M x_start + w, so the attitude change has covariance
            # D P D^T + cov(w)_att with D = M_att - I_att
            for a, b in outages:
                if a <= t0 < b:
                    leg = (float(a), float(b), t0, eye.copy(), np.zeros((n, n)), P.copy())
                    G_start = G.copy()
                    break
        nav[NAV.position] = pos[j]
        nav[NAV.velocity] = vel[j]
        nav[NAV.quaternion] = quats[int(j)]
        nav[NAV.previous_velocity] = vel[j - 2] if k > 0 else vel[j]
        nav[13] = 1.0 if k > 0 else 0.0
        sl = slice(k * per, (k + 1) * per)
        intervals = Intervals(
            k * per + 1,
            NavigationIncrements(dtheta[sl], dv[sl], dp[sl]),
            reg[sl],
            np.zeros(per),
            psi[sl],
        )
        st = propagate_stretch(
            flat=flat,
            gravity=gravity,
            T=T,
            nav=nav,
            intervals=intervals,
            noise=noise,
            q_sensor=q_sensor,
            layout=L,
            P0=P,
            decay=decay,
        )
        P = st.Phi @ P @ st.Phi.T + st.Q
        G = st.Phi @ G
        Y = np.zeros((n, n))
        e = node[k + 1]
        te = t_grid[e]
        if leg is not None:
            a, b, ts, M, Pn, Ps = leg
            M, Pn = st.Phi @ M, st.Phi @ Pn @ st.Phi.T + st.Q
            leg = (a, b, ts, M, Pn, Ps)
            if te >= b - 1e-9:
                D = M[att] - eye[att]
                S = (D @ Ps @ D.T + Pn[np.ix_(att, att)]) / (te - ts) ** 2
                drift.append((a, b, 0.5 * (S + S.T)))
                beta_drift.append(D @ G_start / (te - ts))
                leg = None
        if gnss is not None and (k + 1) % gnss_every == 0 and not _outage(te, outages):
            a_n = (vel[e] - vel[e - 2]) / T
            w_nb = w_b[e] - C[e].T @ w_in[e]
            q = quats[int(e)]
            point = meas.NavPoint(te, pos[e], vel[e], q, a_n, w_nb)
            mp = meas.gnss_position(L, earth, point, te, pos[e], sp, arm)
            Y += mp.H.T @ (mp.H / sp[:, None] ** 2)
            if gnss.velocity:
                # the block's vibration velocity adds to the noise, as in the filter
                sv_k = np.sqrt(sv**2 + vibration_var[k + 1])
                mv = meas.gnss_velocity(L, point, te, vel[e], sv_k, arm)
                Y += mv.H.T @ (mv.H / sv_k[:, None] ** 2)
            # P+ = (I + P Y)^-1 P- and the mean error through the same I - K H
            PG = np.linalg.solve(eye + P @ Y, np.hstack([P, G]))
            P, G = PG[:, :n], PG[:, n:]
        P = 0.5 * (P + P.T)
        P_beta[k] = P[np.ix_(beta, beta)]
        if keep is not None:
            keep[0][k], keep[1][k], keep[2][k] = st.Phi, st.Q, Y
    products = reg.reshape(K, per, 3).sum(axis=1) / (per * T)
    return ProfileSystem(
        t=t_grid[node[1:]],
        layout=L,
        P0=P0,
        P_beta=P_beta,
        P_final=P,
        products=products,
        phases=sm.phase_windows(scn),
        Phi=None if keep is None else keep[0],
        Q=None if keep is None else keep[1],
        information=None if keep is None else keep[2],
        outage_drift=drift,
        outage_beta_drift=beta_drift,
    )


ORACLE_BETA_SIGMA_ARCSEC_PER_G: Final = 1e-6
"""The beta prior of :func:`oracle_config`: a millionth of the default, beta known."""


def oracle_config(config: EskfConfig | None = None) -> EskfConfig:
    """``config`` with beta known (:data:`ORACLE_BETA_SIGMA_ARCSEC_PER_G`): the oracle.

    A filter whose beta prior is negligible does not move beta and learns the other
    states as a filter without beta states on data compensated with the true beta does,
    so its covariance recursion is the oracle's of ``docs/drift.md``.
    """
    data = (config or EskfConfig()).model_dump(mode="python")
    data["noise"]["beta_arcsec_per_g"] = ORACLE_BETA_SIGMA_ARCSEC_PER_G
    return EskfConfig.model_validate(data)


@dataclass(frozen=True)
class LegDrift:
    """The predicted RMS drift over seeds of the three filters on one GNSS outage.

    Each is ``sqrt(E |d|^2)`` of the mean attitude-error rate over the outage (norm of
    north, east, down, rad/s) over noise realisations, the data set's beta fixed at the
    scenario's true one: ``flexure`` ``tr S_f - tr J_f P_b J_f^T + |J_f beta_true|^2``
    (its spread without the part that the beta prior adds, plus the mean that the true
    beta leaves), ``oracle`` ``tr S_o``, ``uncorrected`` (the oracle's filter on data not
    compensated) ``tr S_o + |J_o beta_true|^2``; ``*_prior`` the same with beta drawn
    from the flexure filter's prior ``P_b`` (``tr S_f``, ``tr S_o + tr J_o P_b J_o^T``).
    ``flexure_part`` is ``|J_o beta_true|``, the flexure drift with no correction;
    ``S_flexure`` and ``S_oracle`` are the two filters' ``S``: the covariance of the mean
    attitude-error rate over the outage (:attr:`ProfileSystem.outage_drift`) with beta
    estimated from its prior and with beta known (:func:`oracle_config`); ``tr S`` is the
    mean squared norm of the drift over realisations. ``S_uncorrected`` is
    ``S_o + J_o P_b J_o^T``, the uncorrected run's with beta drawn from the prior: over
    units and noise the three drifts are normal with these covariances (north, east,
    down, (rad/s)^2) when the filters are consistent.
    """

    start: float
    end: float
    flexure: float
    oracle: float
    uncorrected: float
    flexure_prior: float
    uncorrected_prior: float
    flexure_part: float
    S_flexure: FloatArray
    S_oracle: FloatArray
    S_uncorrected: FloatArray

    @property
    def to_oracle(self) -> float:
        return self.flexure / self.oracle

    @property
    def to_uncorrected(self) -> float:
        return self.flexure / self.uncorrected


def true_beta_of(scn: sc.Scenario) -> FloatArray:
    """The scenario's true flexure coefficients, (6,), rad/(m/s^2), in BETA_NAMES order."""
    fl = scn.imu.flexure_arcsec_per_g  # a coefficient the scenario leaves out is zero
    return np.array([float(fl.get(name, 0.0)) for name in BETA_NAMES]) * units.ARCSEC_PER_G


def predicted_leg_drift(
    scn: sc.Scenario, config: EskfConfig | None = None, *, step_hz: float = 10.0
) -> list[LegDrift]:
    """The predicted RMS drift of the flexure filter, the oracle and the uncorrected run.

    From the two filters' covariance recursions (:func:`analyse_profile`, with beta
    estimated and with beta known) and their mean-error propagation
    (:attr:`ProfileSystem.outage_beta_drift`), per GNSS outage (:class:`LegDrift` says
    what each number is).
    """
    flex = analyse_profile(scn, config=config, step_hz=step_hz)
    orac = analyse_profile(scn, config=oracle_config(config), step_hz=step_hz)
    b = true_beta_of(scn)
    Pb = flex.P0[np.ix_(flex.beta, flex.beta)]
    out = []
    for (a, e, S_f), J_f, (_, _, S_o), J_o in zip(
        flex.outage_drift,
        flex.outage_beta_drift,
        orac.outage_drift,
        orac.outage_beta_drift,
        strict=True,
    ):
        noise_f = float(np.trace(S_f) - np.trace(J_f @ Pb @ J_f.T))
        mean_f, mean_o = J_f @ b, J_o @ b
        out.append(
            LegDrift(
                start=a,
                end=e,
                flexure=math.sqrt(noise_f + float(mean_f @ mean_f)),
                oracle=math.sqrt(float(np.trace(S_o))),
                uncorrected=math.sqrt(float(np.trace(S_o) + mean_o @ mean_o)),
                flexure_prior=math.sqrt(float(np.trace(S_f))),
                uncorrected_prior=math.sqrt(float(np.trace(S_o + J_o @ Pb @ J_o.T))),
                flexure_part=float(np.linalg.norm(mean_o)),
                S_flexure=S_f,
                S_oracle=S_o,
                S_uncorrected=S_o + J_o @ Pb @ J_o.T,
            )
        )
    return out


# --- what a profile teaches ---------------------------------------------------------------------


@dataclass(frozen=True)
class Outcome:
    """Posterior over prior sigma of each coefficient and direction of one profile."""

    ratios: FloatArray
    """(6,), in :data:`BETA_NAMES` order."""
    directions: list[ob.Direction]

    @property
    def observable(self) -> int:
        return int(np.count_nonzero(self.ratios <= ob.OBSERVABLE_MAX))


def outcome(ps: ProfileSystem, epoch: int = -1) -> Outcome:
    """Coefficient and direction ratios of a profile after ``epoch`` (default the last)."""
    b = ps.beta
    prior = ps.P0[np.ix_(b, b)]
    P = ps.P_beta[epoch]
    return Outcome(ob.coefficient_ratios(P, prior), ob.directions(ob.normalised(P, prior)))


def phase_products(ps: ProfileSystem) -> dict[str, FloatArray]:
    """Mean rectified products of each flight phase, (3,) (m/s^2)(rad/s)."""
    out = {}
    for name, windows in ps.phases.items():
        inside = np.zeros(ps.t.size, dtype=bool)
        for a, b in windows:
            inside |= (ps.t > a) & (ps.t <= b)
        if inside.any():
            out[name] = ps.products[inside].mean(axis=0)
    return out


def phase_reduction(ps: ProfileSystem) -> dict[str, FloatArray]:
    """Variance of each coefficient removed in each flight phase, in prior units, (6,)."""
    b = ps.beta
    prior = ps.P0[np.ix_(b, b)]
    S = ob.normalised(ps.P_beta, prior)
    out = {}
    for name, windows in ps.phases.items():
        red, _ = ob.window_reduction(
            ps.t, S, [(float(w[0]), float(w[1])) for w in windows], np.eye(6)
        )
        out[name] = red
    return out


def lookalike_residual(ps: ProfileSystem, coefficient: str, lookalikes: Sequence[str]) -> float:
    """How much of a coefficient's error signature other states cannot reproduce.

    The velocity and position errors that a unit error of ``coefficient`` causes
    over the profile without aiding (``x_k = Phi_k x_{k-1}``, the kept
    transitions) are fitted by least squares with those of the ``lookalikes``
    (state names; an attitude name stands for a constant initial tilt); the
    result is the norm of what the fit leaves over the norm of the signature:
    0 when the aiding cannot tell them apart at all.
    """
    if ps.Phi is None:
        raise ValueError("the matrices were not kept (keep_matrices=True)")
    L = ps.layout
    cols = [L.index(coefficient), *(L.index(n) for n in lookalikes)]
    n = L.size
    X = np.zeros((n, len(cols)))
    for c, i in enumerate(cols):
        X[i, c] = 1.0
    rows = []
    for k in range(ps.t.size):
        X = ps.Phi[k] @ X
        rows.append(X[3:9].copy())
    A = np.concatenate(rows)  # (6 K, 1 + m)
    y, M = A[:, 0], A[:, 1:]
    coef, *_ = np.linalg.lstsq(M, y, rcond=None)
    return float(np.linalg.norm(y - M @ coef)) / max(float(np.linalg.norm(y)), 1e-300)


# --- the sweep ----------------------------------------------------------------------------------

CRUISE_PSD: Final = ([10.0, 40.0, 500.0, 2000.0], [0.0004, 0.0015, 0.0015, 0.0004])
CLIMB_PSD: Final = ([10.0, 40.0, 500.0, 2000.0], [0.001, 0.004, 0.004, 0.001])
STANDARD_MOUNT_DEG: Final = (1.1, -0.9, 45.0)
SIDE_MOUNT_DEG: Final = (90.0, 0.0, 45.0)


@dataclass(frozen=True)
class Profile:
    """One profile of the sweep.

    Attributes
    ----------
    name : str
    axis : str
        The sweep axis it belongs to (``manoeuvre``, ``switching``, ``mount``, ...).
    scenario : Scenario
    realistic : bool
        Whether an aircraft with its usual installation can fly it.
    value : float
        The swept value (angle, phase, length in minutes; NaN where none).
    """

    name: str
    axis: str
    scenario: sc.Scenario
    realistic: bool
    value: float = math.nan


def _seg(phase: str, duration: float, **kw: Any) -> dict[str, Any]:
    return {
        "phase": phase,
        "duration_s": duration,
        "speed_m_per_s": 220.0,
        "angle_of_attack_deg": 2.5,
        "airborne": True,
        **kw,
    }


def _random(
    phases: list[str],
    psd: tuple[list[float], list[float]],
    scale: float = 1.0,
    axis_scale: Sequence[float] = (1.0, 1.0, 1.0),
) -> dict[str, Any]:
    return {
        "phases": phases,
        "psd_hz": psd[0],
        "psd_g2_per_hz": [scale * v for v in psd[1]],
        "axis_scale": list(axis_scale),
    }


def _scenario(
    name: str,
    segments: list[dict[str, Any]],
    *,
    random: Iterable[dict[str, Any]] = (),
    sine: Iterable[dict[str, Any]] = (),
    isolator: Mapping[str, Any] | None = None,
) -> sc.Scenario:
    """An airborne profile from cruise at 220 m/s, the flight data sets' unit and GNSS."""
    data: dict[str, Any] = {
        "name": name,
        "description": "excitation-design profile",
        "seed": 3,
        "earth": {
            "model": "wgs84",
            "start_lat_deg": 37.46,
            "start_lon_deg": 126.44,
            "start_alt_m": 6000.0,
        },
        "mission": {
            "initial_heading_deg": 330.0,
            "initial_speed_m_per_s": 220.0,
            "segment": segments,
        },
        "imu": {"rate_hz": 2000.0, "grade": "navigation"},
        "vibration": {
            "isolator": dict(isolator or {}),
            "random": list(random),
            "sine": list(sine),
            "ramp_s": 4.0,
        },
        "gnss": {
            "rate_hz": 1.0,
            "position_sigma_m": [1.5, 1.5, 3.0],
            "velocity": True,
            "velocity_sigma_m_per_s": [0.05, 0.05, 0.1],
            "lever_arm_m": [2.0, 0.0, -1.2],
        },
    }
    present = {seg["phase"] for seg in segments}
    for r in data["vibration"]["random"]:
        r["phases"] = [ph for ph in r["phases"] if ph in present]
    data["vibration"]["random"] = [r for r in data["vibration"]["random"] if r["phases"]]
    return sc.Scenario.model_validate(data)


def _switching(minutes: float = 5.0, cycles: int = 3) -> list[dict[str, Any]]:
    segs = []
    for _ in range(cycles):
        segs += [_seg("on", 60.0 * minutes), _seg("off", 60.0 * minutes)]
    return segs


def _manoeuvres() -> list[tuple[str, list[dict[str, Any]]]]:
    straight = 600.0
    out: list[tuple[str, list[dict[str, Any]]]] = [("straight", [_seg("cruise", 1800.0)])]
    for deg in (90.0, 180.0, 360.0):
        for sign, side in ((1.0, "right"), (-1.0, "left")):
            d = 40.0 * deg / 90.0 + 20.0
            out.append(
                (
                    f"turn {deg:.0f} {side}",
                    [
                        _seg("cruise", straight),
                        _seg("turn", d, heading_change_deg=sign * deg),
                        _seg("cruise", 1800.0 - straight - d),
                    ],
                )
            )
    orbits = [_seg("cruise", 300.0)]
    for sign in (1.0, -1.0, 1.0, -1.0):
        orbits += [_seg("turn", 150.0, heading_change_deg=sign * 360.0), _seg("cruise", 225.0)]
    out.append(("orbits both ways", orbits))
    s_turns = [_seg("cruise", 300.0)]
    for sign in (1.0, -1.0) * 6:
        s_turns += [_seg("turn", 60.0, heading_change_deg=sign * 90.0), _seg("cruise", 60.0)]
    s_turns.append(_seg("cruise", 60.0))
    out.append(("s-turns", s_turns))
    climbs = [_seg("cruise", 300.0)]
    for fp in (3.0, -3.0, 3.0, -3.0):
        climbs += [
            _seg("climb", 200.0, flight_path_deg=fp, speed_m_per_s=200.0),
            _seg("cruise", 175.0, flight_path_deg=0.0),
        ]
    out.append(("step climbs", climbs))
    return out


def _dominant(
    length_min: float, mount: Sequence[float], scale: float = 1.5
) -> tuple[list[dict[str, Any]], list[dict[str, Any]], dict[str, Any]]:
    L = 60.0 * length_min
    segs = [_seg("lead", 300.0)]
    random = [_random(["lead"], CRUISE_PSD)]
    for axis, sc_ in (("x", (4.0, 1.0, 1.0)), ("y", (1.0, 4.0, 1.0)), ("z", (1.0, 1.0, 4.0))):
        segs += [
            _seg(f"dwell-{axis}", 0.5 * L, heading_change_deg=360.0 if axis != "y" else -360.0),
            _seg(f"dwell-{axis}", 0.5 * L),
        ]
        random.append(_random([f"dwell-{axis}"], CLIMB_PSD, scale, sc_))
    return segs, random, {"mounting_deg": list(mount)}


def profiles(axes: Iterable[str] | None = None) -> list[Profile]:
    """The sweep: every profile of the named axes (default all, :data:`AXES`)."""
    chosen = set(AXES if axes is None else axes)
    unknown = chosen - set(AXES)
    if unknown:
        raise ValueError(
            f"unknown sweep axis {sorted(unknown)[0]!r}; expected some of {', '.join(AXES)}"
        )
    out: list[Profile] = []
    cruise = [_random(["cruise", "turn", "climb"], CRUISE_PSD)]
    if "manoeuvre" in chosen:
        for name, segs in _manoeuvres():
            out.append(Profile(name, "manoeuvre", _scenario(name, segs, random=cruise), True))
    if "switching" in chosen:
        for minutes in (2.0, 5.0, 10.0):
            name = f"vibration on/off every {minutes:g} min"
            segs = _switching(minutes, max(1, round(15.0 / minutes)))
            scn = _scenario(name, segs, random=[_random(["on"], CLIMB_PSD)])
            out.append(Profile(name, "switching", scn, False, minutes))
    if "mount" in chosen:
        for deg in (0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 90.0):
            name = f"isolator turned {deg:g} deg about its normal"
            scn = _scenario(
                name,
                _switching(),
                random=[_random(["on"], CLIMB_PSD)],
                isolator={"mounting_deg": [0.0, 0.0, deg]},
            )
            out.append(Profile(name, "mount", scn, False, deg))
    if "modes" in chosen:
        variants: dict[str, dict[str, Any]] = {
            "rocking modes 0.7x": {"rotation_hz": [60.0, 63.0, 70.0]},
            "rocking modes 1.5x": {"rotation_hz": [128.0, 135.0, 150.0]},
            "damping 0.04": {"damping_ratio": 0.04},
            "damping 0.16": {"damping_ratio": 0.16},
            "CG offset 3x": {"cg_offset_m": [0.006, -0.0045, -0.045]},
        }
        for name, iso in variants.items():
            scn = _scenario(
                name,
                _switching(),
                random=[_random(["on"], CLIMB_PSD)],
                isolator={"mounting_deg": list(STANDARD_MOUNT_DEG), **iso},
            )
            out.append(Profile(name, "modes", scn, False))
    if "phase" in chosen:
        for deg in (0.0, 30.0, 60.0, 90.0, 120.0, 150.0, 180.0):
            name = f"tones, linear {deg:g} deg from angular"
            tones = [
                {
                    "frequency_hz": 60.0,
                    "accel_g": [1.0, 1.0, 1.0],
                    "accel_phase_deg": [deg] * 3,
                    "rotation_arcsec": [20.0, 20.0, 20.0],
                    "window_s": [600.0 * i + 60.0, 600.0 * i + 360.0],
                    "ramp_s": 4.0,
                }
                for i in range(3)
            ]
            segs = [_seg("cruise", 1800.0)]
            out.append(Profile(name, "phase", _scenario(name, segs, sine=tones), False, deg))
    if "dwell" in chosen:
        tones = []
        for i, axis in enumerate("xyz"):
            a = [1.0 if c == axis else 0.0 for c in "xyz"]
            tones.append(
                {
                    "frequency_hz": 60.0,
                    "accel_g": a,
                    "accel_phase_deg": [90.0] * 3,
                    "rotation_arcsec": [20.0 * x for x in a],
                    "window_s": [60.0 + 600.0 * i, 540.0 + 600.0 * i],
                    "ramp_s": 4.0,
                }
            )
        name = "single-axis tone dwells x, y, z"
        segs = []
        for sign in (1.0, -1.0, 1.0):
            segs += [
                _seg("cruise", 60.0),
                _seg("cruise", 240.0, heading_change_deg=sign * 360.0),
                _seg("cruise", 300.0),
            ]
        out.append(Profile(name, "dwell", _scenario(name, segs, sine=tones), False))
    if "dominant-axis" in chosen:
        for minutes in (2.5, 5.0, 10.0):
            segs, rnd, iso = _dominant(minutes, STANDARD_MOUNT_DEG)
            name = f"dominant axis x, y, z, {minutes:g} min phases"
            out.append(
                Profile(
                    name,
                    "dominant-axis",
                    _scenario(name, segs, random=rnd, isolator=iso),
                    False,
                    minutes,
                )
            )
    if "side-mount" in chosen:
        for mount in (SIDE_MOUNT_DEG, (0.0, 90.0, 45.0)):
            segs, rnd, iso = _dominant(10.0, mount)
            name = f"side mount {tuple(int(m) for m in mount)}, dominant axis 10 min phases"
            out.append(
                Profile(name, "side-mount", _scenario(name, segs, random=rnd, isolator=iso), False)
            )
    if "calibration" in chosen:
        for name, real in (("flight-calibration", True), ("flight-calibration-side-mount", False)):
            out.append(Profile(name, "calibration", sc.load(name)[0], real))
    return out


AXES: Final = (
    "manoeuvre",
    "switching",
    "mount",
    "modes",
    "phase",
    "dwell",
    "dominant-axis",
    "side-mount",
    "calibration",
)
"""The sweep axes, in the order of the report."""


# --- running the sweep and reading it -----------------------------------------------------------


@dataclass
class Sweep:
    """The analysed profiles and what the design tool concludes from them."""

    profiles: list[Profile]
    systems: list[ProfileSystem]
    outcomes: list[Outcome]
    findings: list[str] = field(default_factory=list)
    best_realistic: str | None = None
    best: str | None = None

    def by_axis(self, axis: str) -> list[tuple[Profile, ProfileSystem, Outcome]]:
        return [
            (p, s, o)
            for p, s, o in zip(self.profiles, self.systems, self.outcomes, strict=True)
            if p.axis == axis
        ]


def _fmt(r: FloatArray) -> str:
    return ", ".join(f"{n[5:]} {x:.2f}" for n, x in zip(BETA_NAMES, r, strict=True))


def run_sweep(
    axes: Iterable[str] | None = None,
    *,
    config: EskfConfig | None = None,
    step_hz: float = 10.0,
    progress: Callable[[int, int, str], None] | None = None,
) -> Sweep:
    """Analyse every profile of the sweep and draw the findings (:func:`findings`)."""
    chosen = profiles(axes)
    systems, outcomes = [], []
    for i, p in enumerate(chosen):
        if progress is not None:
            progress(i, len(chosen), p.name)
        keep = p.axis == "manoeuvre" and p.name == "orbits both ways"
        ps = analyse_profile(p.scenario, config=config, step_hz=step_hz, keep_matrices=keep)
        systems.append(ps)
        outcomes.append(outcome(ps))
    sweep = Sweep(chosen, systems, outcomes)
    sweep.findings = findings(sweep)
    return sweep


def _rank(o: Outcome) -> tuple[int, float]:
    return (o.observable, -float(np.sum(o.ratios)))


def findings(sweep: Sweep) -> list[str]:
    """What the sweep shows, each finding with the numbers that show it and why."""
    out: list[str] = []
    idx = {n: i for i, n in enumerate(BETA_NAMES)}
    man = sweep.by_axis("manoeuvre")
    if man:
        worst = {
            c: max(o.ratios[idx[c]] for _, _, o in man)
            for c in ("beta_xz", "beta_yz", "beta_zx", "beta_zy")
        }
        best = {c: min(o.ratios[idx[c]] for _, _, o in man) for c in worst}
        text = (
            f"Manoeuvres alone ({len(man)} profiles: turns of 90, 180 and 360 deg both ways, "
            "orbits, "
            f"S-turns, step climbs) leave beta_xz at {best['beta_xz']:.2f}-{worst['beta_xz']:.2f}, "
            f"beta_yz at {best['beta_yz']:.2f}-{worst['beta_yz']:.2f} and beta_zx at "
            f"{best['beta_zx']:.2f}-{worst['beta_zx']:.2f} of their prior."
        )
        orbit = next((s for p, s, _ in man if s.Phi is not None), None)
        if orbit is not None:
            res = lookalike_residual(
                orbit,
                "beta_zx",
                ["accel_bias_x", "accel_bias_y", "attitude_n", "attitude_e"],
            )
            text += (
                " In level flight the x-gyro error of a turn is beta_zx f_z w_z "
                "= -g beta_zx psi_dot "
                "for any bank (f_z = -g / cos(bank), w_z = psi_dot cos(bank)); integrated in the "
                "navigation frame it is a tilt that turns with the heading, whose velocity error "
                "is that of a body-x accelerometer bias, plus a constant tilt: fitted by those "
                f"states, the velocity and position signature of beta_zx over the orbits leaves "
                f"{100 * res:.1f}% unexplained, so the aiding cannot tell them apart."
            )
        out.append(text)
    mount = sweep.by_axis("mount")
    if mount:
        rows = []
        for p, s, o in mount:
            pp = phase_products(s).get("on")
            if pp is not None:
                rows.append((p.value, pp, o))
        amp = np.array([abs(pp[0]) for _, pp, _ in rows])
        s2 = np.array([abs(math.sin(2 * math.radians(v))) for v, _, _ in rows])
        fit = float(amp @ s2 / (s2 @ s2))
        dev = float(np.max(np.abs(amp - fit * s2)) / max(fit, 1e-300))
        ratios = [pp[0] / pp[1] for v, pp, _ in rows if abs(math.sin(2 * math.radians(v))) > 0.4]
        xy = ", ".join(f"{v:g} deg {o.ratios[idx['beta_xy']]:.2f}" for v, _, o in rows)
        out.append(
            "Turning the isolator about its own normal keeps Phi_x = -Phi_y: the x/y product "
            f"ratio is {min(ratios):.2f} to {max(ratios):.2f} at every angle away from 0 and "
            "90 deg, "
            f"and only the size changes, as |sin 2 theta| (largest departure from the fit "
            f"{100 * dev:.0f}% of its amplitude; the CG offsets across the normal leave a few "
            "per cent at 0 and 90 deg). The isolator's rocking about its x and y axes, seen in "
            "sensor axes turned by theta, gives f_x w_x = -f_y w_y = (1/2) sin 2 theta (f_1 w_2 + "
            "f_2 w_1). So every flight phase excites the same combination and beta_xy, beta_yx "
            f"reach only what the level changes give (beta_xy by angle: {xy})."
        )
    dom = sweep.by_axis("dominant-axis")
    if dom:
        lengths = np.array([p.value for p, _, _ in dom])
        z_info = []
        for _, _, o in dom:
            r = o.ratios[[idx["beta_xz"], idx["beta_yz"]]]
            z_info.append(float(np.mean(1.0 / r**2 - 1.0)))
        slope = float(np.polyfit(np.log(lengths), np.log(np.maximum(z_info, 1e-12)), 1)[0])
        last = dom[-1]
        ppx = phase_products(last[1])
        ratio_txt = ", ".join(
            f"{k} {v[0] / v[1]:.2f}"
            for k, v in ppx.items()
            if k.startswith("dwell") and abs(v[1]) > 0
        )
        out.append(
            "What breaks the tie is a dominant vibration axis that changes between long phases: "
            f"the x/y product ratio becomes {ratio_txt}, so the x and y products are no longer "
            "one regressor. The z-gyro coefficients are separated from its bias only through the "
            "change between phases, and their information grows with the phase length L about as "
            f"L^{slope:.1f}. With {last[0].value:g}-minute phases: {_fmt(last[2].ratios)}."
        )
    side = sweep.by_axis("side-mount")
    if side:
        best_side = min(side, key=lambda x: float(np.max(x[2].ratios)))
        pz = phase_products(best_side[1])
        share = max(
            abs(v[2]) / max(np.linalg.norm(v), 1e-300)
            for k, v in pz.items()
            if k.startswith("dwell")
        )
        std = dom[-1][2].ratios if dom else None
        out.append(
            "beta_zx and beta_zy move only when the mount puts the isolator's rocking products "
            f"onto sensor z: with the isolator on its side ({best_side[0].name}) the z product "
            f"reaches {100 * share:.0f}% of the products in a dwell phase and the result is "
            f"{_fmt(best_side[2].ratios)}"
            + (
                f", against zx {std[idx['beta_zx']]:.2f} and zy {std[idx['beta_zy']]:.2f} "
                "on the usual mount."
                if std is not None
                else "."
            )
        )
    phase = sweep.by_axis("phase")
    if phase:
        txt = ", ".join(f"{p.value:g} deg {float(np.min(o.ratios)):.2f}" for p, _, o in phase)
        out.append(
            "The phase between linear and angular vibration sets the size of the rectified "
            "product, (1/2) a nu A sin(phase): at 0 and 180 deg nothing rectifies and nothing is "
            f"learned from the tones; the best coefficient's ratio by phase: {txt}. Equal tones "
            "on all axes give equal products, so per gyro only the sum of its two coefficients "
            "is learned: each coefficient then cannot go below 1/sqrt(2) = 0.71 of its prior."
        )
    dwell = sweep.by_axis("dwell")
    if dwell:
        r = dwell[0][2].ratios
        n_obs = int(np.count_nonzero(r <= ob.OBSERVABLE_MAX))
        out.append(
            "Single-axis dwells (tones on one axis at a time, 8 minutes each, in quadrature, an "
            "orbit in each) give each product alone, so each coefficient is learned from its "
            f"own dwell: {_fmt(r)} ({n_obs} of 6 observable); a shaker does this, an aircraft "
            "does not."
        )
    sw = sweep.by_axis("switching")
    if sw:
        p, _, o = min(sw, key=lambda x: float(np.min(x[2].ratios)))
        dirs = "; ".join(
            f"{ob.describe(d.weights, BETA_NAMES)} {d.ratio:.2f}" for d in o.directions[:3]
        )
        out.append(
            "Switching the vibration on and off separates flexure from the gyro biases, but "
            "only along the fixed direction of the products: the best directions with "
            f"{p.name} are {dirs}."
        )
    real = [(p, o) for p, o in zip(sweep.profiles, sweep.outcomes, strict=True) if p.realistic]
    if real:
        bp, bo = max(real, key=lambda x: _rank(x[1]))
        sweep.best_realistic = bp.name
        left = [n for n, x in zip(BETA_NAMES, bo.ratios, strict=True) if x > ob.OBSERVABLE_MAX]
        out.append(
            f"Best profile an aircraft with its usual installation can fly: {bp.name}, "
            f"{bo.observable} of 6 observable ({_fmt(bo.ratios)})"
            + (
                f"; {', '.join(left)} stay above 0.3: they need a dominant vibration axis "
                "that changes and, for the z row, a side-mounted isolator, which an aircraft "
                "does not give."
                if left
                else "."
            )
        )
    if sweep.profiles:
        ap, ao = max(zip(sweep.profiles, sweep.outcomes, strict=True), key=lambda x: _rank(x[1]))
        sweep.best = ap.name
        out.append(f"Best of all: {ap.name}, {ao.observable} of 6 observable ({_fmt(ao.ratios)}).")
    return out


def table(sweep: Sweep) -> list[dict[str, Any]]:
    """One row per profile and coefficient or direction (the rows of ``flexobs.design``)."""
    rows: list[dict[str, Any]] = []
    for p, s, o in zip(sweep.profiles, sweep.systems, sweep.outcomes, strict=True):
        base = {
            "profile": p.name,
            "axis": p.axis,
            "realistic": p.realistic,
            "value": p.value,
            "minutes": float(s.t[-1] / 60.0),
        }
        for n, r in zip(BETA_NAMES, o.ratios, strict=True):
            rows.append(
                {
                    **base,
                    "kind": "coefficient",
                    "name": n,
                    "ratio": float(r),
                    "class": ob.classify(float(r)),
                }
            )
        for d in o.directions:
            rows.append(
                {
                    **base,
                    "kind": "direction",
                    "name": ob.describe(d.weights, BETA_NAMES),
                    "ratio": d.ratio,
                    "class": d.cls,
                }
            )
    return rows


def leg_drift(
    ps: ProfileSystem, window: tuple[float, float], beta_true: Sequence[float]
) -> tuple[FloatArray, FloatArray]:
    """Flexure drift on a free-inertial leg, uncorrected and what the calibration leaves.

    Parameters
    ----------
    ps : ProfileSystem
    window : (float, float)
        The leg, s.
    beta_true : sequence of float, shape (6,)
        The true coefficients, arcsec/g.

    Returns
    -------
    uncorrected : ndarray, shape (3,)
        Mean gyro error over the leg from ``beta_true Phi``, deg/hr.
    residual : ndarray, shape (3,)
        1-sigma of the mean gyro error after correcting with the estimate at the
        leg's start, ``sqrt(diag(A P_beta A^T))`` with ``A`` the leg's mean
        products arranged per gyro, deg/hr.
    """
    inside = (ps.t > window[0]) & (ps.t <= window[1])
    c = ps.products[inside].mean(axis=0)
    A = np.zeros((3, 6))
    for k in range(6):
        A[_BETA_J[k], k] = c[_BETA_I[k]]
    k0 = max(int(np.searchsorted(ps.t, window[0])) - 1, 0)
    b = np.asarray(beta_true, dtype=float) * units.ARCSEC_PER_G
    unc = A @ b / units.DEG_PER_HR
    res = np.sqrt(np.maximum(np.diag(A @ ps.P_beta[k0] @ A.T), 0.0)) / units.DEG_PER_HR
    return unc, res


def scenario_toml(scn: sc.Scenario) -> str:
    """A profile as scenario TOML text, for ``flexobs simulate`` (the confirming runs)."""
    import json

    def value(v: object) -> str:
        return json.dumps(v)

    d = scn.model_dump(exclude_none=True)
    lines = [
        f"name = {value(d['name'])}",
        f"description = {value(d['description'])}",
        f"seed = {d['seed']}",
    ]

    def table(prefix: str, t: dict[str, Any]) -> None:
        simple = {
            k: v
            for k, v in t.items()
            if not isinstance(v, dict)
            and not (isinstance(v, list) and v and isinstance(v[0], dict))
        }
        lines.append(f"[{prefix}]")
        for k, v in simple.items():
            lines.append(f"{k} = {value(v)}")
        for k, v in t.items():
            if isinstance(v, dict):
                table(f"{prefix}.{k}", v)
            elif isinstance(v, list) and v and isinstance(v[0], dict):
                for item in v:
                    lines.append(f"[[{prefix}.{k}]]")
                    for kk, vv in item.items():
                        lines.append(f"{kk} = {value(vv)}")

    for key in ("earth", "mission", "imu", "vibration", "gnss"):
        if key in d:
            table(key, d[key])
    return "\n".join(lines) + "\n"
