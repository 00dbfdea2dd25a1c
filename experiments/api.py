"""The Python API: what ``import flexobs`` offers scripts and notebooks.

The same operations as the commands, with the same validation: every user mistake (a bad
scenario name or key, a file that cannot be read, an unknown method) raises
:class:`flexobs.FlexobsError` with the one line the command line prints. ``flexobs``
imports this module on first use of one of its names (``docs/api.md``).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
import tempfile
import weakref
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, NamedTuple

import numpy as np
from numpy.typing import NDArray

from flexobs.datasets import scenario as sc
from flexobs.datasets.data import DatasetInfo
from flexobs.datasets.h5io import DatasetReader, open_dataset
from flexobs.errors import DataError, FlexobsError
from flexobs.estimators import evaluation as ev
from flexobs.estimators.config import EskfConfig, load_config
from flexobs.estimators.state import StateLayout
from flexobs.experiments.results import ResultFile, is_result, read_result, write_result
from flexobs.models import units
from flexobs.tomlconfig import validate

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

__all__ = [
    "Dataset",
    "NavErrors",
    "Navigation",
    "Result",
    "batch",
    "configuration",
    "drift",
    "estimate",
    "load",
    "methods",
    "montecarlo",
    "scenarios",
    "simulate",
]

FloatArray = NDArray[np.float64]
Progress = bool | Callable[[int], object] | None
"""``True``: a progress bar on stderr; a callable: called with the samples done; else none."""

METHODS = ("eskf", "gtsam")


def _table(df: Any) -> Any:
    """A run table with its ``reason`` column as text ("" for a run that has none)."""
    df["reason"] = df["reason"].fillna("").astype(str)
    return df


def methods() -> list[str]:
    """The estimation methods this installation serves: ``"eskf"``, and ``"gtsam"`` with its
    factor-graph smoother (``flexobs.estimators.smoother``)."""
    import importlib.util

    have = importlib.util.find_spec("flexobs.estimators.smoother") is not None
    return [m for m in METHODS if m != "gtsam" or have]


@contextlib.contextmanager
def _progress(
    progress: Progress, desc: str
) -> Iterator[tuple[Callable[[int], None], Callable[[int], None]]]:
    """``(on_start(total), update(n))`` for ``progress`` (a bar, a callable or nothing)."""
    bars: list[Any] = []

    def on_start(total: int) -> None:
        if progress is True:
            from tqdm import tqdm

            bars.append(
                tqdm(total=total, unit="sample", unit_scale=True, file=sys.stderr, desc=desc)
            )

    def update(n: int) -> None:
        if bars:
            bars[0].update(n)
        elif callable(progress):
            progress(n)

    try:
        yield on_start, update
    finally:
        for bar in bars:
            bar.close()


# --- scenarios and data sets ----------------------------------------------------------------


def scenarios() -> dict[str, str]:
    """The built-in scenarios: ``{name: description}``, sorted by name.

    Any of the names serves :func:`simulate` (and ``flexobs simulate``);
    ``flexobs scenarios --show NAME`` prints one as TOML to copy and edit.
    """
    return {name: sc.load(name)[0].description for name in sc.builtin_names()}


class Dataset:
    """A flexobs data set file (simulated or imported), as :func:`simulate` and :func:`load` give.

    Attributes
    ----------
    path : Path
        The HDF5 file. A data set simulated with ``path=None`` lives in a temporary folder
        that is removed when the object is garbage-collected; :meth:`save` keeps a copy.
    info : DatasetInfo
        The metadata (frame, IMU rate, sensor model, true parameters, seed, ...).
    imu_count : int
        IMU samples.
    duration_s : float
        Time the IMU samples cover, s.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        with open_dataset(self.path) as reader:
            self.info: DatasetInfo = reader.info
            self.imu_count: int = reader.imu_count
            t = reader.read_imu(0, 1).t
            if t.size:
                end = reader.read_imu(self.imu_count - 1).t[-1]
                self.duration_s: float = float(end - t[0]) + 1.0 / self.info.imu_rate_hz
            else:
                self.duration_s = 0.0

    @classmethod
    def _written(
        cls,
        path: str | os.PathLike[str],
        info: DatasetInfo,
        imu_count: int,
        duration_s: float,
        tempdir: str | None = None,
    ) -> Dataset:
        """A file just written here (no need to read and validate it again)."""
        self = cls.__new__(cls)
        self.path, self.info, self.imu_count = Path(path), info, imu_count
        self.duration_s = float(duration_s)
        if tempdir is not None:
            weakref.finalize(self, shutil.rmtree, tempdir, True)
        return self

    def __repr__(self) -> str:
        name = self.info.scenario_name or "-"
        return (
            f"Dataset({str(self.path)!r}, scenario {name!r}, seed {self.info.seed}, "
            f"{self.duration_s:g} s at {self.info.imu_rate_hz:g} Hz)"
        )

    def __fspath__(self) -> str:
        return os.fspath(self.path)

    @property
    def true_flexure(self) -> dict[str, float]:
        """The true ``beta_ij`` where the data set states them, arcsec/g (simulated data)."""
        return {
            k.removeprefix("flexure_"): float(v) / units.ARCSEC_PER_G
            for k, v in sorted(self.info.truth_parameters.items())
            if k.startswith("flexure_beta_") and isinstance(v, int | float)
        }

    def open(self) -> DatasetReader:
        """The validated file open for reading (a context manager): streams, truth, IMU chunks."""
        return open_dataset(self.path)

    def save(self, path: str | os.PathLike[str]) -> Dataset:
        """Copy the file to ``path`` (atomically) and return the data set there."""
        from flexobs.atomic import atomic_path

        with atomic_path(path) as tmp:
            shutil.copyfile(self.path, tmp)
        return Dataset._written(path, self.info, self.imu_count, self.duration_s)

    def plot(self) -> Figure:
        """The quick-look figure (``flexobs plot``): ground track, vibration PSDs, ``f_i w_i``."""
        from flexobs.experiments.reports.quicklook import quicklook_figure

        with self.open() as reader:
            return quicklook_figure(reader)


def simulate(
    scenario: str | os.PathLike[str],
    *,
    seed: int | None = None,
    duration_s: float | None = None,
    overrides: Mapping[str, Any] | None = None,
    path: str | os.PathLike[str] | None = None,
    progress: Progress = None,
) -> Dataset:
    """Simulate a scenario into a data set, as ``flexobs simulate`` does.

    Parameters
    ----------
    scenario : str or path
        A built-in scenario name (:func:`scenarios`) or a scenario TOML file.
    seed : int, optional
        Root seed of every random stream (default: the scenario's).
    duration_s : float, optional
        Simulate only the first ``duration_s`` seconds of the mission.
    overrides : mapping, optional
        Scenario keys to override, dotted (``{"imu.grade": "tactical"}``), as ``--set``.
    path : path, optional
        The HDF5 file to write (atomically). Default: a temporary file that lives as long
        as the returned object.
    progress : bool or callable, optional
        ``True`` for a progress bar on stderr, or a callable taking the samples done.

    Returns
    -------
    Dataset

    Raises
    ------
    FlexobsError
        A bad scenario, key, value, seed or duration (one line naming it).
    """
    from flexobs.datasets import simulate as sm

    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int | np.integer)):
        raise FlexobsError(f"seed must be a whole number, not {seed!r}")
    if seed is not None and seed < 0:
        raise FlexobsError("seed must not be negative")
    scn, text = sc.load(os.fspath(scenario), dict(overrides or {}))
    try:
        sim = sm.prepare(scn, text, seed=None if seed is None else int(seed), duration=duration_s)
    except ValueError as exc:
        raise DataError(str(exc), field="duration_s") from None
    tempdir = None
    if path is None:
        tempdir = tempfile.mkdtemp(prefix="flexobs-")
        path = Path(tempdir) / f"{scn.name}-{sim.seed}.h5"
    try:
        with _progress(progress, scn.name) as (on_start, update):
            on_start(sim.samples)
            info = sm.run(sim, Path(path), progress=update)
        return Dataset._written(path, info, sim.samples, sim.duration, tempdir)
    except BaseException:
        if tempdir is not None:
            shutil.rmtree(tempdir, ignore_errors=True)
        raise


def load(path: str | os.PathLike[str]) -> Dataset | Result:
    """Open a data set or an estimation result file, whichever ``path`` holds.

    Returns
    -------
    Dataset or Result
        A :class:`Result` for a file of ``flexobs estimate`` (or :meth:`Result.save`),
        a :class:`Dataset` otherwise.

    Raises
    ------
    FlexobsError
        No such file, or a file neither kind of reader accepts (one line naming it).
    """
    if is_result(path):
        return Result(read_result(path))
    return Dataset(path)


# --- estimation -----------------------------------------------------------------------------


def configuration(
    source: str | os.PathLike[str] | Mapping[str, Any] | EskfConfig | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> EskfConfig:
    """A validated filter configuration (``docs/estimation.md`` lists every key).

    Parameters
    ----------
    source : path, mapping or EskfConfig, optional
        A TOML file, the same keys as a nested mapping, or a configuration to start from.
        Default: the defaults (noise from the data set's sensor grade).
    overrides : mapping, optional
        Dotted keys to override (``{"filter.states": ["beta", "gyro_scale_factor"]}``).

    Raises
    ------
    FlexobsError
        An unknown key or a value out of range (one line naming the key).
    """
    over = dict(overrides or {})
    if source is None or isinstance(source, str | os.PathLike):
        return load_config(None if source is None else os.fspath(source), over)
    if isinstance(source, EskfConfig):
        if not over:
            return source
        return validate(EskfConfig, source.model_dump(mode="json"), "configuration", over)
    if isinstance(source, Mapping):
        return validate(EskfConfig, _plain(source), "configuration", over)
    raise FlexobsError(
        f"config must be a TOML file, a mapping or an EskfConfig, not {type(source).__name__}"
    )


def _plain(m: Mapping[str, Any]) -> dict[str, Any]:
    """A nested copy of ``m`` (validation writes the overrides into it)."""
    return {k: _plain(v) if isinstance(v, Mapping) else v for k, v in m.items()}


def _data_path(data: Dataset | str | os.PathLike[str]) -> Path:
    if isinstance(data, Result):
        raise FlexobsError("estimate needs a data set, not an estimation result")
    return Path(os.fspath(data))


def estimate(
    data: Dataset | str | os.PathLike[str],
    method: Literal["eskf", "gtsam"] = "eskf",
    *,
    smooth: bool = False,
    config: str | os.PathLike[str] | Mapping[str, Any] | EskfConfig | None = None,
    overrides: Mapping[str, Any] | None = None,
    progress: Progress = None,
) -> Result:
    """Estimate the navigation solution and the sensor errors of a data set.

    Parameters
    ----------
    data : Dataset or path
        A data set (simulated or imported).
    method : {"eskf", "gtsam"}
        ``"eskf"``: the error-state Kalman filter (``docs/estimation.md``); ``"gtsam"``:
        the GTSAM smoother, where this installation has it.
    smooth : bool
        Also run the RTS smoother (``eskf``).
    config : path, mapping or EskfConfig, optional
        The filter configuration, as :func:`configuration` takes it.
    overrides : mapping, optional
        Dotted configuration keys to override, as ``--set``.
    progress : bool or callable, optional
        ``True`` for a progress bar on stderr, or a callable taking the samples done.

    Returns
    -------
    Result
        Also when the filter's watchdog stopped the run: then ``status`` is ``"failed"``
        and ``reason`` says why.

    Raises
    ------
    FlexobsError
        A bad method, configuration key or value, or a data set that cannot be read.
    """
    if method not in METHODS:
        raise FlexobsError(f"unknown method {method!r}; expected one of {', '.join(METHODS)}")
    if method not in methods():
        raise FlexobsError(f"method {method!r}: this flexobs has no GTSAM smoother; use 'eskf'")
    if method != "eskf" and smooth:
        raise FlexobsError(f"smooth applies to method 'eskf'; the {method} smoother smooths")
    cfg = configuration(config, overrides)
    path = _data_path(data)
    from flexobs.experiments.estimate import estimate as run

    # the runner takes the method where it has more than one
    other: dict[str, Any] = {} if method == "eskf" else {"method": method}
    with _progress(progress, "estimate") as (on_start, update):
        est = run(path, cfg, smooth=smooth, progress=update, on_start=on_start, **other)
    return Result(est.file, summary=est.summary)


class Navigation(NamedTuple):
    """A navigation solution at its times (``docs/conventions.md``).

    ``t`` (m,) s; ``position`` (m, 3) geodetic lat, lon rad, h m (``"wgs84"``) or
    north-east-down m (``"flat"``); ``velocity`` (m, 3) north-east-down m/s; ``q_nb``
    (m, 4) scalar-last quaternions of ``C_nb``; ``sigma`` (m, 9) the 1-sigma of attitude
    (rad), velocity (m/s) and position (m), or None where not stored.
    """

    t: FloatArray
    position: FloatArray
    velocity: FloatArray
    q_nb: FloatArray
    sigma: FloatArray | None


class NavErrors(NamedTuple):
    """Errors against truth, truth minus estimate, at the times truth covers.

    ``t`` (m,) s; ``attitude`` (m, 3) rad about north, east, down; ``velocity`` (m, 3) m/s;
    ``position`` (m, 3) north-east-down m.
    """

    t: FloatArray
    attitude: FloatArray
    velocity: FloatArray
    position: FloatArray


@dataclass(frozen=True)
class _Row:
    name: str
    value: float
    sigma: float
    truth: float
    unit: str


class Result:
    """An estimation result: what :func:`estimate` returns and :func:`load` reads back.

    Attributes
    ----------
    file : ResultFile
        The contents of the result file (``docs/estimation.md``).
    """

    def __init__(self, file: ResultFile, *, summary: dict[str, Any] | None = None) -> None:
        self.file = file
        self._summary = summary

    def __repr__(self) -> str:
        smoothed = " + RTS" if self.smoothed and self.method == "eskf" else ""
        reason = f" ({self.reason})" if self.reason else ""
        n = len(self._rows())
        return f"Result({self.method}{smoothed}, {self.status}{reason}, {n} parameters)"

    # --- what the run says about itself

    @property
    def method(self) -> str:
        return str(self.file.attrs.get("method", "eskf"))

    @property
    def status(self) -> str:
        """``"ok"`` or ``"failed"`` (the watchdog stopped the run; see :attr:`reason`)."""
        return str(self.file.attrs["status"])

    @property
    def reason(self) -> str:
        return str(self.file.attrs.get("reason", ""))

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def smoothed(self) -> bool:
        """Whether the result holds the RTS-smoothed solution (``smooth=True``)."""
        return self.file.smoothed is not None

    @property
    def metrics(self) -> dict[str, Any]:
        """RMS navigation errors against truth and parameter checks (``--json`` ``metrics``)."""
        m: dict[str, Any] = self.file.attrs.get("metrics", {})
        return m

    @property
    def summary(self) -> dict[str, Any]:
        """What ``flexobs estimate --json`` prints, as a dict."""
        if self._summary is not None:
            return self._summary
        a = self.file.attrs
        table: dict[str, dict[str, float | str]] = {}
        for r in self._rows():
            row: dict[str, float | str] = {"value": r.value, "sigma": r.sigma, "unit": r.unit}
            if not np.isnan(r.truth):
                row["true"] = r.truth
            table[r.name] = row
        return {
            "status": self.status,
            "reason": self.reason,
            "method": self.method,
            "smoothed": self.smoothed,
            "states": list(a["state_names"]),
            "initialization": a.get("initialization", ""),
            "parameters": table,
            "metrics": self.metrics,
            "counts": a.get("counts", {}),
        }

    # --- the parameters

    def _layout(self) -> StateLayout:
        names = list(self.file.state_names)
        states = self.file.attrs.get("config", {}).get("filter", {}).get("states", ())
        layout = StateLayout(states)
        if list(layout.names) != names:  # written with blocks in another order
            raise DataError("state names do not match the configuration", field="/@state_names")
        return layout

    def _rows(self) -> list[_Row]:
        layout = self._layout()
        if self.file.smoothed is not None:
            values = self.file.smoothed["params"][0]
            sigmas = self.file.smoothed["sigma"][0, 9:]
        else:
            values = self.file.epochs["params"][-1]
            sigmas = self.file.epochs["sigma"][-1, 9:]
        scale = layout.user_scale()[9:]
        stored = self.file.attrs.get("parameters_true")
        if stored is not None:
            true: FloatArray | None = np.asarray(stored, dtype=float)
        else:
            true = ev.true_parameters(layout, self.file.attrs.get("truth_parameters") or {})
        truth = np.full(scale.shape, np.nan) if true is None else true / scale
        return [
            _Row(n, float(v / s), float(g / s), float(t), u)
            for n, v, g, s, t, u in zip(
                layout.names[9:],
                values,
                sigmas,
                scale,
                truth,
                layout.units()[9:],
                strict=True,
            )
        ]

    @property
    def parameters(self) -> pd.DataFrame:
        """The estimated sensor parameters, flexure coefficients included, in user units.

        Returns
        -------
        pandas.DataFrame
            Indexed by state name (``beta_xy``, ``gyro_bias_x``, ...), columns ``value``,
            ``sigma`` (1-sigma), ``truth`` (NaN where the data set states none), ``unit``.
            Smoothed estimates (at the start) where the result is smoothed, else the
            filter's at its last epoch.
        """
        import pandas as pd

        rows = self._rows()
        frame = pd.DataFrame(
            {
                "value": [r.value for r in rows],
                "sigma": [r.sigma for r in rows],
                "truth": [r.truth for r in rows],
                "unit": [r.unit for r in rows],
            },
            index=pd.Index([r.name for r in rows], name="parameter"),
        )
        return frame

    @property
    def blocks(self) -> list[str]:
        """Names of the state blocks (``attitude``, ..., ``beta``), in state order."""
        return [b.name for b in self._layout().blocks]

    def covariance(self, block: str) -> FloatArray:
        """The filter's posterior covariance of one state block at its last epoch.

        Parameters
        ----------
        block : str
            A name of :attr:`blocks` (``"beta"``, ``"gyro_bias"``, ``"attitude"``, ...).

        Returns
        -------
        ndarray, shape (d, d)
            In the block's user units squared: the ``unit`` column of :attr:`parameters`,
            and deg, m/s and m for the attitude, velocity and position errors.

        Raises
        ------
        FlexobsError
            No such block, or a result file written without the covariance.
        """
        layout = self._layout()
        try:
            sl = layout.slice(block)
        except KeyError as exc:
            raise FlexobsError(str(exc.args[0])) from None
        cov = self.file.covariance
        P = cov.get("filtered", {}).get("final", cov.get("smoothed", {}).get("final"))
        if P is None:
            raise FlexobsError("this result file holds no covariance (written by an older flexobs)")
        s = layout.user_scale()[sl]
        out: FloatArray = P[sl, sl] / np.outer(s, s)
        return out

    # --- the navigation solution

    def navigation(self, *, smoothed: bool | None = None) -> Navigation:
        """The navigation solution: the filter's at the navigation rate, or the smoothed one.

        Parameters
        ----------
        smoothed : bool, optional
            The RTS-smoothed solution at the filter epochs (default: when the result has it).
        """
        if self._use_smoothed(smoothed):
            s = self.file.smoothed
            assert s is not None
            return Navigation(s["t"], s["position"], s["velocity_n"], s["q_nb"], None)
        n = self.file.nav
        return Navigation(n["t"], n["position"], n["velocity_n"], n["q_nb"], n["sigma"])

    def errors(self, *, smoothed: bool | None = None) -> NavErrors | None:
        """The errors against truth of :meth:`navigation`, or None without truth."""
        e = self.file.errors.get("smoothed" if self._use_smoothed(smoothed) else "nav")
        if not e:
            return None
        return NavErrors(e["t"], e["attitude"], e["velocity"], e["position"])

    def _use_smoothed(self, smoothed: bool | None) -> bool:
        if smoothed and self.file.smoothed is None:
            raise FlexobsError("this result is not smoothed; estimate with smooth=True")
        return self.file.smoothed is not None if smoothed is None else smoothed

    # --- output

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the result file (atomically), the same file as ``flexobs estimate -o``."""
        p = Path(path)
        if p.is_dir():
            raise FlexobsError(f"{p}: is a folder; give a result file name")
        write_result(p, self.file)

    def plot(self) -> Figure:
        """The result figure of ``flexobs plot``: errors with 3-sigma, beta convergence."""
        from flexobs.experiments.reports.result_plots import result_figure

        return result_figure(self.file)


# --- many runs: Monte Carlo campaigns and batch estimation ----------------------------------


def _cluster(workers: int | None, scheduler: str | None) -> Any:
    from flexobs.experiments.montecarlo import Cluster

    if workers is not None and scheduler is not None:
        raise FlexobsError("give workers or scheduler, not both")
    if workers is not None and (isinstance(workers, bool) or workers < 1):
        raise FlexobsError(f"workers must be a whole number of at least 1, not {workers!r}")
    return Cluster(workers=workers, scheduler=scheduler)


@contextlib.contextmanager
def _engine_errors() -> Iterator[None]:
    from flexobs.experiments.montecarlo import EngineError

    try:
        yield
    except EngineError as exc:
        raise FlexobsError(str(exc)) from None


def montecarlo(
    spec: str | os.PathLike[str],
    folder: str | os.PathLike[str],
    *,
    runs: int | None = None,
    seed: int | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    progress: bool = False,
    report: bool = True,
) -> pd.DataFrame:
    """Run a Monte Carlo campaign, as ``flexobs montecarlo`` does (``docs/montecarlo.md``).

    Parameters
    ----------
    spec : path
        The campaign specification (TOML).
    folder : path
        Where the runs, ``runs.csv``, ``summary.json`` (and ``report.html``) go.
    runs, seed : int, optional
        Override the specification's number of runs and root seed.
    workers : int, optional
        Local worker processes (default: one per core); or
    scheduler : str, optional
        The address of an existing Dask scheduler.
    resume : bool
        Finish a campaign interrupted in ``folder``: only the missing runs run.
    progress : bool
        A progress bar on stderr.
    report : bool
        Also write ``report.html``.

    Returns
    -------
    pandas.DataFrame
        ``runs.csv``: one row per sweep point, run and estimator, with its seed, status,
        reason and every estimated parameter with its error and sigma.
    """
    import pandas as pd

    from flexobs.experiments.montecarlo import load_campaign, run_campaign

    cluster = _cluster(workers, scheduler)
    campaign = load_campaign(os.fspath(spec), runs=runs, seed=seed)
    with _engine_errors():
        run_campaign(
            campaign, Path(folder), cluster, resume=resume, progress=progress, report=report
        )
    return _table(pd.read_csv(Path(folder) / "runs.csv"))


def batch(
    paths: str | os.PathLike[str] | list[str | os.PathLike[str]],
    folder: str | os.PathLike[str],
    *,
    method: Literal["eskf", "gtsam"] = "eskf",
    smooth: bool = False,
    config: str | os.PathLike[str] | None = None,
    overrides: Mapping[str, Any] | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    progress: bool = False,
) -> pd.DataFrame:
    """Estimate every data set given, as ``flexobs batch`` does (``docs/montecarlo.md``).

    Parameters
    ----------
    paths : path or list of paths
        Data-set files, or folders whose ``*.h5`` files are taken.
    folder : path
        Where ``results/NAME.h5``, ``batch.csv`` and ``summary.json`` go.
    method, smooth, config, overrides
        As :func:`estimate` (``config`` a TOML file).
    workers, scheduler, resume, progress
        As :func:`montecarlo`.

    Returns
    -------
    pandas.DataFrame
        ``batch.csv``: one row per data set in the order of the sorted paths, ``file``,
        ``status`` (``ok`` or ``failed``), ``reason``, every parameter with its sigma and the
        RMS residuals. A data set that cannot be read or whose estimate fails is a
        ``failed`` row; the others go on.
    """
    import pandas as pd

    from flexobs.experiments.batch import run_batch

    cluster = _cluster(workers, scheduler)
    items = [paths] if isinstance(paths, str | os.PathLike) else list(paths)
    table = {
        "smooth": smooth,
        "config": None if config is None else str(Path(config).resolve()),
        "set": dict(overrides or {}),
    }
    with _engine_errors():
        run_batch(
            [Path(p) for p in items],
            Path(folder),
            cluster,
            method=method,
            table=table,
            resume=resume,
            progress=progress,
        )
    return _table(pd.read_csv(Path(folder) / "batch.csv"))


# --- residual attitude drift -------------------------------------------------------------


def drift(
    data: Dataset | str | os.PathLike[str],
    *,
    outages: list[tuple[float, float]] | None = None,
    config: str | os.PathLike[str] | Mapping[str, Any] | EskfConfig | None = None,
    overrides: Mapping[str, Any] | None = None,
    folder: str | os.PathLike[str] | None = None,
) -> pd.DataFrame:
    """The residual attitude drift after flexure correction, as ``flexobs drift`` reports it.

    Runs the plain filter (no flexure states), the flexure filter and, where the data set
    has truth, the oracle (true beta fixed), and measures each free-inertial window
    (``docs/drift.md``).

    Parameters
    ----------
    data : Dataset or path
        A data set (simulated or imported).
    outages : list of (start, end), optional
        The free-inertial windows, s; default: the data set's GNSS outages.
    config, overrides
        The filter configuration every run starts from, as :func:`estimate` takes it.
    folder : path, optional
        Also write ``drift.json``, ``drift.png`` and the three result files there.

    Returns
    -------
    pandas.DataFrame
        One row per window, filter and navigation axis (N, E, D): ``window``,
        ``start_s``, ``end_s``, ``run`` (plain, flexure, oracle), ``axis``,
        ``drift_deg_per_hr`` (its attitude-error rate), ``flexure_deg_per_hr``
        (``(beta_true - beta_hat) Phi``), ``uncorrected_deg_per_hr`` (``beta_true Phi``)
        and ``predicted_sigma_deg_per_hr`` (``sqrt diag Phi P_beta Phi^T``, NaN for a
        filter without beta states).

    Raises
    ------
    FlexobsError
        A data set that cannot be read, a bad configuration, or no window.
    """
    import pandas as pd

    from flexobs.experiments.drift import RUNS, analyse_drift, drift_rows, true_beta

    cfg = configuration(config, overrides)
    path = _data_path(data)
    with open_dataset(path) as src:
        has_truth = true_beta(src.info.truth_parameters) is not None
    runs = RUNS if has_truth else tuple(r for r in RUNS if r != "oracle")
    study = analyse_drift(path, cfg, outages=outages, runs=runs)
    if folder is not None:
        from flexobs.experiments.reports.drift import write_drift_outputs

        write_drift_outputs(study, Path(folder))
    return pd.DataFrame(drift_rows(study))
