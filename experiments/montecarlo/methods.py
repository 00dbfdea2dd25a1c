"""The estimators a campaign (or a batch) can run: one registry entry per method.

A :class:`Method` says how to read its ``[[estimator]]`` options (and apply a
swept key to them), and how to run on one data set, returning an
:class:`Outcome` every method fills the same way: status and reason, the
sensor parameters with sigma and truth, the filter's NEES per epoch and NIS
per aiding stream, RMS errors against truth, and the attitude errors over
time from which the runner takes the drift over free-inertial windows. A new
method is one more entry in :data:`METHODS`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from flexobs.datasets.h5io import open_dataset
from flexobs.errors import DataError
from flexobs.estimators import evaluation as ev
from flexobs.estimators.alignment import InitialState, initial_state
from flexobs.estimators.config import EskfConfig, load_config
from flexobs.experiments.estimate import estimate
from flexobs.experiments.results import ResultFile, write_result
from flexobs.models.earth import FlatEarth, Wgs84
from flexobs.models.rotations import quat_multiply, rotvec_to_quat
from flexobs.tomlconfig import validate

FloatArray = NDArray[np.float64]


@dataclass
class Outcome:
    """What one estimator run gives the campaign (user units in ``parameters``).

    Attributes
    ----------
    status, reason : str
        ``"ok"`` or ``"failed"`` and why.
    parameters : dict
        ``{name: {"value", "sigma", "unit"[, "true"]}}`` of the estimated sensor parameters.
    nees_t, nees : ndarray, shape (K,)
        Epoch times (s) and the normalized estimation error squared of all ``nees_states``
        states against truth (empty without truth).
    nis : dict
        Per aiding stream: ``(nis values (M,), dimension)``, from the prior innovation
        covariance ``H P- H^T + R``.
    metrics : dict
        RMS errors against truth (``rms_position_error_m``, ...).
    residual_rms : dict
        Per aiding stream, the RMS length of the innovations.
    errors_t, attitude_errors : ndarray, shapes (m,), (m, 3)
        Attitude error (rad, truth minus estimate, navigation axes) of the forward solution.
    file : ResultFile, optional
        The full result, written where the campaign asks for it.
    """

    status: str
    reason: str
    parameters: dict[str, dict[str, Any]] = field(default_factory=dict)
    nees_t: FloatArray = field(default_factory=lambda: np.zeros(0))
    nees: FloatArray = field(default_factory=lambda: np.zeros(0))
    nees_states: int = 0
    state_nmse: FloatArray = field(default_factory=lambda: np.zeros(0))
    """Per state, shape (nees_states,): its squared error over its variance, averaged over
    the epochs of the NEES (where an inconsistency sits)."""
    state_names: tuple[str, ...] = ()
    """The names of the NEES states, in the filter's order."""
    state_mean_z: FloatArray = field(default_factory=lambda: np.zeros(0))
    """Per state, shape (nees_states,): its error over its sigma averaged over the epochs (an
    offset the whole run long shows here, a covariance too small or too large does not)."""
    final_z: FloatArray = field(default_factory=lambda: np.zeros(0))
    """Per state, shape (nees_states,): the error over sigma at the last epoch."""
    block_nees: dict[str, FloatArray] = field(default_factory=dict)
    """Per state block (``attitude``, ``beta``, ...), shape (K,): the NEES of that block alone
    against its marginal covariance, at the epochs of ``nees``."""
    block_states: dict[str, tuple[str, ...]] = field(default_factory=dict)
    """The state names of each block of ``block_nees``."""
    beta_z: FloatArray = field(default_factory=lambda: np.zeros(0))
    """Final error of each flexure coefficient over its sigma, shape (6,) (empty without)."""
    nis: dict[str, tuple[FloatArray, int]] = field(default_factory=dict)
    metrics: dict[str, float] = field(default_factory=dict)
    residual_rms: dict[str, float] = field(default_factory=dict)
    """Per aiding stream: RMS of the innovation vector's length (its unit: m, m/s, rad)."""
    errors_t: FloatArray = field(default_factory=lambda: np.zeros(0))
    attitude_errors: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    file: ResultFile | None = None
    outages_s: tuple[tuple[float, float], ...] = ()
    """Windows in which the estimator's configuration withholds all aiding."""


@dataclass(frozen=True)
class Method:
    """One estimation method.

    Attributes
    ----------
    name : str
        What ``method =`` names.
    options : callable
        ``options(table, folder)``: the ``[[estimator]]`` table without ``name`` and
        ``method`` (files relative to ``folder``) as a validated, picklable object; a
        problem raises :class:`DataError` naming the key.
    vary : callable
        ``vary(options, {key: value})``: the options with swept keys applied.
    run : callable
        ``run(options, data, initial_error, result_path)``: estimate on the data-set file
        ``data``; ``initial_error`` (9,) standard normal numbers for a drawn initial error
        (attitude, velocity, position), the same for every estimator of a run.
    covariance_is_bound : bool
        The reported sigma is the method's posterior Cramér-Rao bound (a Kalman filter's or
        smoother's covariance on a linearized model), so the campaign reports it as the CRLB.
    """

    name: str
    options: Callable[[Mapping[str, Any], Path], Any]
    vary: Callable[[Any, Mapping[str, Any]], Any]
    run: Callable[[Any, Path, FloatArray, Path | None], Outcome]
    covariance_is_bound: bool


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class _SmootherTable(_Model):
    initial_error: Literal["drawn", "none"] = "drawn"
    config: str | None = None
    set: dict[str, Any] = Field(default_factory=dict)


class _EskfTable(_SmootherTable):
    smooth: bool = False


class EskfOptions(_Model):
    """The ESKF of a campaign: RTS smoothing, the initial error, the resolved configuration.

    ``initial_error = "drawn"`` starts the filter at the data set's true initial state
    moved by an error drawn from the configured initial 1-sigma (what the filter's initial
    covariance says); ``"none"`` starts where ``config.initial`` says.
    """

    smooth: bool = False
    initial_error: Literal["drawn", "none"] = "drawn"
    config: EskfConfig = EskfConfig()


def _flat(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in data.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _eskf_options(table: Mapping[str, Any], folder: Path) -> EskfOptions:
    return _options(validate(_EskfTable, dict(table), "estimator"), folder)


def _gtsam_options(table: Mapping[str, Any], folder: Path) -> EskfOptions:
    return _options(validate(_SmootherTable, dict(table), "estimator"), folder)


def _options(t: _SmootherTable, folder: Path) -> EskfOptions:
    path = None
    if t.config is not None:
        p = Path(t.config)
        path = str(p if p.is_absolute() else folder / p)
    try:
        config = load_config(path, _flat(t.set))
    except DataError as exc:
        if exc.file == "configuration":  # a --set-style key of the table
            raise DataError(exc.problem, field=f"set.{exc.field}" if exc.field else "set") from None
        raise DataError(str(exc), field="config") from None
    smooth = t.smooth if isinstance(t, _EskfTable) else False
    return EskfOptions(smooth=smooth, initial_error=t.initial_error, config=config)


def _eskf_vary(options: EskfOptions, values: Mapping[str, Any]) -> EskfOptions:
    own = {k: v for k, v in values.items() if k in ("smooth", "initial_error")}
    conf = {k: v for k, v in values.items() if k not in own}
    config = options.config
    if conf:
        config = validate(EskfConfig, options.config.model_dump(mode="json"), "configuration", conf)
    try:
        return EskfOptions(**{**options.model_dump(exclude={"config"}), **own}, config=config)
    except ValueError as exc:
        raise DataError(str(exc).splitlines()[-1]) from None


def perturbed_initial(exact: InitialState, frame: str, z: FloatArray) -> InitialState:
    """The truth moved by an error of ``z`` (9,) standard normals times the stated 1-sigma."""
    d_att = z[0:3] * exact.attitude_sigma
    d_vel = z[3:6] * exact.velocity_sigma
    d_pos = z[6:9] * exact.position_sigma
    earth = FlatEarth() if frame == "flat" else Wgs84()
    # estimate = truth minus error: C_hat = exp(-[dth x]) C
    return dataclasses.replace(
        exact,
        position=earth.displace(exact.position, -d_pos),
        v_n=exact.v_n - d_vel,
        q_nb=quat_multiply(rotvec_to_quat(-d_att), exact.q_nb),
        method="stated",
        description="the true initial state moved by an error drawn from its 1-sigma",
    )


def _run_eskf(
    options: EskfOptions, data: Path, initial_error: FloatArray, result_path: Path | None
) -> Outcome:
    return _run(options, data, initial_error, result_path, "eskf")


def _run_gtsam(
    options: EskfOptions, data: Path, initial_error: FloatArray, result_path: Path | None
) -> Outcome:
    return _run(options, data, initial_error, result_path, "gtsam")


def _run(
    options: EskfOptions,
    data: Path,
    initial_error: FloatArray,
    result_path: Path | None,
    method: str,
) -> Outcome:
    """One estimate; the NEES is of the filter's epochs, or of the smoother's keyframes."""
    config = options.config
    init = None
    if options.initial_error == "drawn":
        with open_dataset(data) as src:
            exact = initial_state(src, config, 1.0 / src.info.imu_rate_hz)
            frame = src.info.frame
        init = perturbed_initial(exact, frame, initial_error)
    est = estimate(data, config, smooth=options.smooth, method=method, initial=init)
    if result_path is not None:
        write_result(result_path, est.file)
    r, s = est.result, est.summary
    out = Outcome(
        status=r.status,
        reason=r.reason,
        parameters=s["parameters"],
        nis={
            k: (v["nis"][np.isfinite(v["nis"])], int(v["residual"].shape[1]))
            for k, v in r.innovations.items()
        },
        metrics=dict(
            s["metrics"].get("smoothed" if options.smooth or method != "eskf" else "filter", {})
        ),
        residual_rms={
            k: float(np.sqrt(np.mean(np.sum(v["residual"] ** 2, axis=1))))
            for k, v in r.innovations.items()
            if v["t"].size
        },
        file=est.file,
        outages_s=tuple((float(a), float(b)) for a, b in config.aiding.outages_s),
    )
    nav = est.file.errors.get("nav")
    if nav is not None:
        out.errors_t, out.attitude_errors = nav["t"], nav["attitude"]
    with open_dataset(data) as src:
        truth, truth_parameters = src.truth, src.info.truth_parameters
    L = r.layout
    if r.ok and truth is not None and r.epoch_t.size:
        # the navigation-rate output starts one step after t0: a smoother's keyframe at t0
        # (step 0) has no sample of it and is left out
        kept = np.flatnonzero(r.epoch_index >= 1)
        idx = r.epoch_index[kept] - 1
        e = ev.errors(
            r.frame, truth, r.epoch_t[kept], r.nav_position[idx], r.nav_v[idx], r.nav_q[idx]
        )
        # bias states against the total bias the truth records at each epoch
        true = ev.true_parameters_at(L, truth_parameters, truth, e["t"])
        if true is None:
            return out
        at = kept[e["index"]]
        err = np.concatenate(
            [e["attitude"], e["velocity"], e["position"], true - r.epoch_params[at]],
            axis=1,
        )
        P = r.P_post[at]
        out.nees_t = e["t"]
        out.nees = ev.nees(err, P)
        out.nees_states = L.size
        out.state_names = L.names
        z = err / np.sqrt(np.diagonal(P, axis1=1, axis2=2))
        out.state_nmse = np.mean(z**2, axis=0)
        out.state_mean_z = np.mean(z, axis=0)
        out.final_z = z[-1]
        out.block_nees = {
            b.name: ev.nees(err[:, L.slice(b.name)], P[:, L.slice(b.name), L.slice(b.name)])
            for b in L.blocks
        }
        out.block_states = {b.name: b.components for b in L.blocks}
        if L.has("beta") and e["t"].size:
            k = L.slice("beta")
            out.beta_z = err[-1, k] / np.sqrt(np.diag(P[-1])[k])
    return out


ESKF = Method(
    name="eskf",
    options=_eskf_options,
    vary=_eskf_vary,
    run=_run_eskf,
    covariance_is_bound=True,
)

GTSAM = Method(
    name="gtsam",
    options=_gtsam_options,
    vary=_eskf_vary,
    run=_run_gtsam,
    covariance_is_bound=True,
)
"""The GTSAM smoother (``smoother.mode`` and its other keys through ``set``)."""

METHODS: dict[str, Method] = {m.name: m for m in (ESKF, GTSAM)}
"""The estimation methods by name."""


def method_named(name: Any) -> Method:
    """The method called ``name``; an unknown one raises a one-line :class:`DataError`."""
    if not isinstance(name, str) or name not in METHODS:
        raise DataError(f"unknown method {name!r}; available: {', '.join(sorted(METHODS))}")
    return METHODS[name]
