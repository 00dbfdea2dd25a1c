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

from flexobs.errors import DataError, FlexobsError
from flexobs.models import units

# The modules behind the API are imported where they are used, so that ``flexobs.load`` or
# ``flexobs scenarios`` costs only what it needs (``benchmarks/bench_startup.py``).
if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

    from flexobs.datasets.data import DatasetInfo
    from flexobs.datasets.h5io import DatasetReader
    from flexobs.estimators.config import EskfConfig
    from flexobs.estimators.state import StateLayout
    from flexobs.experiments.results import ResultFile

__all__ = [
    "Campaign",
    "Dataset",
    "NavErrors",
    "Navigation",
    "Observability",
    "Paper",
    "Result",
    "ScenarioInfo",
    "batch",
    "campaign",
    "configuration",
    "demo",
    "design",
    "drift",
    "drift_campaign",
    "estimate",
    "import_log",
    "import_options",
    "load",
    "methods",
    "montecarlo",
    "observability",
    "paper",
    "paper_inputs",
    "scenario",
    "scenarios",
    "simulate",
]

FloatArray = NDArray[np.float64]
Progress = bool | Callable[[int], object] | None
"""``True``: a progress bar on stderr; a callable: called with the samples done; else none."""

METHODS = ("eskf", "gtsam")


def _table(df: Any) -> Any:
    """A run table with its ``reason`` column as text ("" for a run that has none)."""
    df["reason"] = df["reason"].astype(object).fillna("").astype(str)
    return df


def _write_png(fig: Figure, path: str | os.PathLike[str], dpi: float) -> Path:
    from flexobs.atomic import write_bytes_atomic
    from flexobs.experiments.reports.html import figure_png

    return write_bytes_atomic(path, figure_png(fig, dpi=dpi))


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
    from flexobs.datasets import scenario as sc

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
    warnings : tuple of str
        What :func:`import_log` found suspicious in the logs (units that look wrong,
        gaps), one line each; empty for a simulated or loaded data set.
    import_summary : str
        The one line ``flexobs import`` prints for a data set :func:`import_log` wrote
        (samples, span, rate, GNSS, frame); empty otherwise.
    """

    warnings: tuple[str, ...] = ()
    import_summary: str = ""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        from flexobs.datasets.h5io import open_dataset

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
        from flexobs.datasets.h5io import open_dataset

        return open_dataset(self.path)

    def save(self, path: str | os.PathLike[str]) -> Dataset:
        """Copy the file to ``path`` (atomically) and return the data set there."""
        from flexobs.atomic import atomic_path

        with atomic_path(path) as tmp:
            shutil.copyfile(self.path, tmp)
        return Dataset._written(path, self.info, self.imu_count, self.duration_s)

    def summary(self) -> dict[str, Any]:
        """What ``flexobs info --json`` prints: metadata, IMU span, rate and gaps, streams,
        truth, true flexure (arcsec/g), initial state, flight phases; times in s."""
        from flexobs.experiments.reports.info import summarize

        with self.open() as reader:
            return summarize(reader)

    def describe(self) -> str:
        """The text ``flexobs info`` prints (:meth:`summary` laid out for reading)."""
        from flexobs.experiments.reports.info import format_summary

        return format_summary(self.summary())

    def plot(self, path: str | os.PathLike[str] | None = None, *, dpi: float = 100.0) -> Figure:
        """The quick-look figure (``flexobs plot``): ground track, vibration PSDs, ``f_i w_i``.

        Parameters
        ----------
        path : path, optional
            Also write the figure there as PNG (atomically), at ``dpi`` dots per inch.
        """
        from flexobs.experiments.reports.quicklook import quicklook_figure

        with self.open() as reader:
            fig = quicklook_figure(reader)
        if path is not None:
            _write_png(fig, path, dpi)
        return fig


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
    from flexobs.datasets import scenario as sc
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
    from flexobs.experiments.results import is_result, read_result

    if is_result(path):
        return Result(read_result(path), path=path)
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
    from flexobs.estimators.config import EskfConfig, load_config
    from flexobs.tomlconfig import validate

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
    path : Path or None
        The file it was loaded from or last saved to (None: only in memory).
    """

    def __init__(
        self,
        file: ResultFile,
        *,
        summary: dict[str, Any] | None = None,
        path: str | os.PathLike[str] | None = None,
    ) -> None:
        self.file = file
        self._summary = summary
        self.path = None if path is None else Path(path)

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
    def notes(self) -> list[str]:
        """What the run noticed about the data, one line each (the static-noise check of
        an initial rest: measured noise against the configured; ``flexobs estimate``
        prints them on stderr)."""
        static = self.summary["counts"].get("static_noise")
        if not static:
            return []
        from flexobs.estimators.static_noise import report_line

        return [report_line(static)]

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
        from flexobs.estimators.state import StateLayout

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
            from flexobs.estimators import evaluation as ev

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

    def covariance(self, block: str, other: str | None = None) -> FloatArray:
        """The posterior covariance of one state block at the last epoch, or the
        cross-covariance of two.

        Parameters
        ----------
        block : str
            A name of :attr:`blocks` (``"beta"``, ``"gyro_bias"``, ``"attitude"``, ...).
        other : str, optional
            A second block: the cross-covariance ``E[d_block d_other^T]``.

        Returns
        -------
        ndarray, shape (d, d) or (d, e)
            In the blocks' user units: the ``unit`` column of :attr:`parameters`,
            and deg, m/s and m for the attitude, velocity and position errors. The
            filter's at its last epoch (the smoother's at its last keyframe for a
            smoother result).

        Raises
        ------
        FlexobsError
            No such block, or a result file written without the covariance.
        """
        layout = self._layout()
        try:
            sl = layout.slice(block)
            sl2 = sl if other is None else layout.slice(other)
        except KeyError as exc:
            raise FlexobsError(str(exc.args[0])) from None
        cov = self.file.covariance
        P = cov.get("filtered", {}).get("final", cov.get("smoothed", {}).get("final"))
        if P is None:
            raise FlexobsError("this result file holds no covariance (written by an older flexobs)")
        s = layout.user_scale()
        out: FloatArray = P[sl, sl2] / np.outer(s[sl], s[sl2])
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
        from flexobs.experiments.results import write_result

        write_result(p, self.file)
        self.path = p

    def plot(self, path: str | os.PathLike[str] | None = None, *, dpi: float = 100.0) -> Figure:
        """The result figure of ``flexobs plot``: errors with 3-sigma, beta convergence.

        Parameters
        ----------
        path : path, optional
            Also write the figure there as PNG (atomically), at ``dpi`` dots per inch.
        """
        from flexobs.experiments.reports.result_plots import result_figure

        fig = result_figure(self.file)
        if path is not None:
            _write_png(fig, path, dpi)
        return fig

    def export_csv(self, path: str | os.PathLike[str], *, smoothed: bool = False) -> int:
        """Write the navigation solution as CSV (atomically), as ``flexobs export`` does.

        Columns: ``t_s``; latitude, longitude deg and altitude m (``"wgs84"``) or north,
        east, down m (``"flat"``); north-east-down velocity m/s; roll, pitch, yaw deg; and
        the 1-sigma of the attitude (deg), velocity (m/s) and position (m) errors.

        Parameters
        ----------
        path : path
            The CSV file to write.
        smoothed : bool
            The smoothed solution at the filter epochs instead of the filter's at the
            navigation rate.

        Returns
        -------
        int
            Rows written (one per epoch).

        Raises
        ------
        FlexobsError
            ``smoothed`` for a result that has no smoothed solution.
        """
        import csv
        import io

        from flexobs.atomic import write_text_atomic
        from flexobs.estimators.state import NAV_ERROR, NAV_ERROR_SIZE
        from flexobs.models.rotations import dcm_to_euler, quat_to_dcm

        r = self.file
        if smoothed:
            if r.smoothed is None:
                why = "estimate it with --smooth or smooth=True"
                if not self.ok:  # a run stopped at its first epoch
                    why += f"; this run failed: {self.reason}"
                raise DataError(f"has no smoothed solution ({why})", file=self.path)
            src = r.smoothed
        else:
            src = r.nav
        t, pos, vel, q = src["t"], src["position"], src["velocity_n"], src["q_nb"]
        sig = src["sigma"][:, :NAV_ERROR_SIZE]
        rpy = dcm_to_euler(quat_to_dcm(q)) / units.DEG
        if r.frame == "flat":
            pos_names, pos_cols = ["north_m", "east_m", "down_m"], pos
        else:
            pos_names = ["latitude_deg", "longitude_deg", "altitude_m"]
            pos_cols = np.column_stack([pos[:, 0] / units.DEG, pos[:, 1] / units.DEG, pos[:, 2]])
        header = [
            "t_s",
            *pos_names,
            *("vn_m_per_s", "ve_m_per_s", "vd_m_per_s"),
            *("roll_deg", "pitch_deg", "yaw_deg"),
            *("sigma_attitude_n_deg", "sigma_attitude_e_deg", "sigma_attitude_d_deg"),
            *("sigma_vn_m_per_s", "sigma_ve_m_per_s", "sigma_vd_m_per_s"),
            *("sigma_north_m", "sigma_east_m", "sigma_down_m"),
        ]
        table = np.column_stack(
            [
                t,
                pos_cols,
                vel,
                rpy,
                sig[:, NAV_ERROR["attitude"]] / units.DEG,
                sig[:, NAV_ERROR["velocity"]],
                sig[:, NAV_ERROR["position"]],
            ]
        )
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(header)
        fmt = ["%.6f"] + (["%.10f", "%.10f", "%.4f"] if r.frame != "flat" else ["%.4f"] * 3)
        fmt += ["%.5f"] * 3 + ["%.6f"] * 3 + ["%.3e"] * NAV_ERROR_SIZE
        for row in table:
            w.writerow([f % v for f, v in zip(fmt, row, strict=True)])
        write_text_atomic(path, buf.getvalue())
        return int(t.size)


# --- what a result says about observability ------------------------------------------------


class Observability:
    """Which flexure coefficients, and which combinations of them, a run could learn.

    What :func:`observability` returns; ``flexobs observability`` prints the same report
    (``docs/estimation.md``, "Observability"). The tables are pandas DataFrames to filter
    and sort; :attr:`report` is the ``--json`` object.

    Attributes
    ----------
    report : dict
        The JSON-ready report: ``coefficients``, ``directions``, ``bias_correlation``,
        ``segments`` and, where the result keeps its linearisation, ``linear_system``.
    """

    def __init__(self, report: dict[str, Any], file: ResultFile) -> None:
        self.report = report
        self._file = file

    def __repr__(self) -> str:
        classes = self.coefficients["class"].value_counts().to_dict()
        said = ", ".join(f"{n} {c}" for c, n in sorted(classes.items()))
        return f"Observability({len(self.coefficients)} coefficients: {said})"

    def __str__(self) -> str:
        return self.text()

    @property
    def coefficients(self) -> pd.DataFrame:
        """Per ``beta_ij``: ``prior_sigma``, ``posterior_sigma`` (arcsec/g), their ``ratio``
        and its ``class`` (``observable`` <= 0.3 < ``weak`` <= 0.9 < ``unobservable``)."""
        import pandas as pd

        frame = pd.DataFrame.from_dict(self.report["coefficients"], orient="index")
        frame.index.name = "coefficient"
        return frame

    @property
    def directions(self) -> pd.DataFrame:
        """The eigen-directions of the prior-normalised beta covariance, best learned first:
        ``combination`` (text), ``ratio``, ``class`` and one weight column per ``beta_ij``."""
        import pandas as pd

        rows = [
            {"combination": d["combination"], "ratio": d["ratio"], "class": d["class"]}
            | d["weights"]
            for d in self.report["directions"]
        ]
        frame = pd.DataFrame(rows)
        frame.index.name = "direction"
        return frame

    @property
    def bias_correlation(self) -> pd.DataFrame:
        """Correlation of each ``beta_ij`` (rows) with the gyro biases (columns), last epoch."""
        import pandas as pd

        frame = pd.DataFrame.from_dict(self.report["bias_correlation"], orient="index")
        frame.index.name = "coefficient"
        return frame

    @property
    def segments(self) -> pd.DataFrame:
        """Where the information came from: per flight phase (or equal segment of the run),
        the fraction of each coefficient's prior variance removed there."""
        import pandas as pd

        frame = pd.DataFrame(
            [s["coefficients"] for s in self.report["segments"]],
            index=pd.Index([s["name"] for s in self.report["segments"]], name="segment"),
        )
        return frame

    @property
    def linear_system(self) -> dict[str, Any] | None:
        """The noise-free analysis of the filter's linear system (covariance recursion,
        observability Gramian of beta: rank, condition, per segment), or None."""
        lin: dict[str, Any] | None = self.report.get("linear_system")
        return lin

    def text(self) -> str:
        """The report as ``flexobs observability`` prints it."""
        from flexobs.experiments.reports import observability as rep

        return rep.text(self.report)

    def figures(self) -> dict[str, Figure]:
        """``ratio_vs_time`` (sigma ratio per coefficient against time),
        ``information_per_segment`` and ``directions``, as matplotlib figures."""
        from flexobs.experiments.reports import observability as rep

        return rep.figures(self._file, self.report)

    def save_figures(self, folder: str | os.PathLike[str]) -> list[Path]:
        """Write :meth:`figures` as ``FOLDER/NAME.png`` (each atomically); their paths."""
        from flexobs.experiments.reports import observability as rep

        return rep.write_figures(self._file, self.report, Path(folder))


def observability(result: Result | str | os.PathLike[str], *, segments: int = 6) -> Observability:
    """The observability report of an estimation result (``flexobs observability``).

    Parameters
    ----------
    result : Result or path
        A result of :func:`estimate` (filter or smoother) with the beta states.
    segments : int
        Equal segments of the run to credit the information to when the data set has
        no flight phases.

    Returns
    -------
    Observability

    Raises
    ------
    FlexobsError
        A failed run, a result without beta states or without their covariance.
    """
    from flexobs.experiments.reports import observability as rep

    if isinstance(segments, bool) or not isinstance(segments, int) or segments < 1:
        raise FlexobsError(f"segments must be a whole number of at least 1, not {segments!r}")
    r = result if isinstance(result, Result) else load(result)
    if not isinstance(r, Result):
        raise DataError("a data set, not a flexobs estimation result", file=r.path, field="/@kind")
    where = r.path if r.path is not None else Path("result")
    report = rep.analyse(r.file, where, segment_count=segments)
    return Observability(report, r.file)


# --- scenarios, imported logs, the paper, the demo -----------------------------------------


class ScenarioInfo(NamedTuple):
    """A scenario as :func:`scenario` describes it.

    ``name``; ``description``; ``duration_s`` the mission's length, s; ``toml`` its text
    (a built-in one with its comments: ``flexobs scenarios --show``).
    """

    name: str
    description: str
    duration_s: float
    toml: str


def scenario(name: str | os.PathLike[str]) -> ScenarioInfo:
    """A built-in scenario (or a scenario TOML file), validated, with its TOML text.

    Raises
    ------
    FlexobsError
        No such scenario, or a file with a bad key or value (one line naming it).
    """
    from flexobs.datasets import scenario as sc

    scn, text = sc.load(os.fspath(name))
    if os.fspath(name) in sc.builtin_names():
        text = sc.builtin_text(os.fspath(name))
    return ScenarioInfo(scn.name, scn.description, float(scn.duration_s), text)


def import_options() -> dict[str, dict[str, Any]]:
    """The options :func:`import_log` takes: ``{name: {"default", and "choices" or "max"
    with its "unit"}}`` (``docs/import.md`` explains each)."""
    from dataclasses import fields

    from flexobs.datasets import importer
    from flexobs.models.sensors import ImuErrorSpec

    choices: dict[str, list[str]] = {
        "gyro_unit": list(dict.fromkeys(u for t in importer.GYRO_UNITS.values() for u in t)),
        "accel_unit": list(dict.fromkeys(u for t in importer.ACCEL_UNITS.values() for u in t)),
        "body_frame": ["frd", "flu"],
        "gnss_frame": ["ned", "enu"],
        "imu_grade": list(ImuErrorSpec.PRESETS),
        "increments_after_gap": ["cover", "step"],
    }
    out: dict[str, dict[str, Any]] = {}
    for f in fields(importer.ImportOptions):
        item: dict[str, Any] = {"default": getattr(importer.ImportOptions(), f.name)}
        if f.name in choices:
            item["choices"] = choices[f.name]
        if f.name in importer.MODEL_OPTION_LIMITS:
            high, unit = importer.MODEL_OPTION_LIMITS[f.name]
            item |= {"max": high, "unit": unit}
        out[f.name] = item
    return out


_INITIAL_KEYS = (
    "attitude_deg",
    "velocity",
    "position",
    "attitude_sigma_deg",
    "velocity_sigma",
    "position_sigma",
)


def import_log(
    imu: str | os.PathLike[str],
    path: str | os.PathLike[str],
    *,
    gnss: str | os.PathLike[str] | None = None,
    initial: Mapping[str, Any] | None = None,
    **options: Any,
) -> Dataset:
    """Import a recorded IMU log (and a GNSS log) from CSV into a data set, as ``flexobs
    import`` does (``docs/import.md``).

    Parameters
    ----------
    imu : path
        The IMU log: ``t`` and rates (``wx..az``) or increments (``dthx..dvz``).
    path : path
        The data set to write (HDF5, atomically).
    gnss : path, optional
        The GNSS log.
    initial : mapping, optional
        The stated initial state (the estimators start from it instead of aligning):
        ``attitude_deg`` (roll, pitch, yaw), ``velocity`` (m/s), ``position`` (lat,
        lon deg, h m, or north, east, down m), ``attitude_sigma_deg``,
        ``velocity_sigma``, ``position_sigma``; three numbers each.
    **options
        The import options of :func:`import_options` (``gyro_unit="deg/s"``,
        ``gravity=9.80665``, ``imu_grade="tactical"``, ...), as the command's options.

    Returns
    -------
    Dataset
        Its ``warnings`` hold what looked suspicious (units, gaps), one line each.

    Raises
    ------
    FlexobsError
        An unknown option or a bad value, or a log that cannot be read (file, column,
        line).
    """
    from flexobs.datasets import importer
    from flexobs.datasets.initial_state import InitialStateOptions

    known = import_options()
    for key in options:
        if key not in known:
            raise FlexobsError(f"unknown import option {key!r}; expected one of {', '.join(known)}")
    given = dict(initial or {})
    for key in given:
        if key not in _INITIAL_KEYS:
            raise FlexobsError(
                f"initial: unknown key {key!r}; expected one of {', '.join(_INITIAL_KEYS)}"
            )
    try:
        values: dict[str, Any] = {
            k: tuple(v) if k in ("lever_arm_b", "ignore_columns") else v for k, v in options.items()
        }
        opts = importer.ImportOptions(**values)
        state = (
            InitialStateOptions(**{k: None if v is None else tuple(v) for k, v in given.items()})
            if any(v is not None for v in given.values())
            else None
        )
    except ValueError as exc:
        raise FlexobsError(str(exc)) from None
    out = Path(path)
    for source in (imu, gnss):
        if source is not None and out.resolve() == Path(source).resolve():
            raise FlexobsError(f"{out}: that is an input file")
    summary = importer.import_logs(imu, out, gnss, opts, initial_state=state)
    data = Dataset(out)
    data.warnings = tuple(summary.warnings)
    data.import_summary = summary.line()
    return data


class Paper:
    """The source paper's three flexure results, recomputed (:func:`paper`).

    Each case's drift on its reported axis, deg/hr: the paper's printed figure (where
    the inputs are the paper's), the closed form and the exact-kinematics simulation
    (``docs/paper.md``).
    """

    def __init__(self, rows: list[Any], sim: Any) -> None:
        self._rows = rows
        self._sim = sim

    def __repr__(self) -> str:
        return f"Paper({', '.join(r.case for r in self._rows)})"

    def __str__(self) -> str:
        return self.text()

    @property
    def table(self) -> pd.DataFrame:
        """One row per case: ``axis``, ``paper_deg_per_hr`` (NaN where the inputs differ
        from the paper's), ``formula_deg_per_hr``, ``simulated_deg_per_hr``, ``flagged``
        (the paper's figure differs from its formula by more than 5%), ``note``, and the
        whole drift vectors ``formula_{x,y,z}`` and ``simulated_{x,y,z}`` (body axes)."""
        import pandas as pd

        rows = []
        for r in self._rows:
            row = r.as_json()
            if row["paper_deg_per_hr"] is None:
                row["paper_deg_per_hr"] = np.nan
            row["flagged"] = r.flagged
            row |= {f"formula_{a}": v for a, v in zip("xyz", r.formula_vector, strict=True)}
            row |= {f"simulated_{a}": v for a, v in zip("xyz", r.simulated_vector, strict=True)}
            rows.append(row)
        return pd.DataFrame(rows).set_index("case")

    def to_json(self) -> list[dict[str, Any]]:
        """What ``flexobs paper --json`` prints."""
        return [r.as_json() for r in self._rows]

    def text(self) -> str:
        """The table as ``flexobs paper`` prints it."""
        from flexobs.experiments.studies import paper as study

        return study.format_table(self._rows)

    def figures(self, *, points: int = 13) -> dict[str, Figure]:
        """The figures of the paper report, on the paper's inputs: ``drift_vs_time``,
        ``drift_vs_phase``, ``drift_vs_frequency`` and ``small_angle_validity`` (the
        sweeps with ``points`` values each, simulated with this table's settings)."""
        from flexobs.experiments.reports import paper as rep
        from flexobs.experiments.studies import paper as study

        s = study.run_paper_study(self._sim, points=points)
        return {
            "drift_vs_time": rep.drift_time_figure(s.rows, s.runs),
            "drift_vs_phase": rep.phase_figure(s.phase),
            "drift_vs_frequency": rep.frequency_figure(s.frequency),
            "small_angle_validity": rep.validity_figure(s.validity),
        }


def paper_inputs() -> dict[str, dict[str, Any]]:
    """The cases of :func:`paper` and the inputs each takes.

    Returns
    -------
    dict
        ``{case: {"description": str, "inputs": {name: {"default", "low", "high",
        "unit"} or {"default", "choices"}}}}``, plus ``"simulation"``: the defaults of
        ``samples_per_period`` and ``periods``.
    """
    from dataclasses import fields

    from flexobs.experiments.studies import paper as study

    out: dict[str, dict[str, Any]] = {}
    for cls in study.CASES:
        default = cls()
        inputs: dict[str, Any] = {}
        for f in fields(cls):
            value = getattr(default, f.name)
            if isinstance(value, str):
                inputs[f.name] = {"default": value, "choices": ["x", "y", "z"]}
            else:
                b = cls.bounds[f.name]
                inputs[f.name] = {"default": value, "low": b.low, "high": b.high, "unit": b.unit}
        out[cls.name] = {"description": (cls.__doc__ or "").split("\n")[0], "inputs": inputs}
    sim = study.Simulation()
    out["simulation"] = {
        "samples_per_period": sim.samples_per_period,
        "periods": sim.periods,
    }
    return out


def paper(
    cases: str | list[str] | None = None,
    *,
    inputs: Mapping[str, Mapping[str, Any]] | None = None,
    samples_per_period: int | None = None,
    periods: int | None = None,
) -> Paper:
    """Recompute the source paper's headline flexure drifts, as ``flexobs paper`` does.

    Parameters
    ----------
    cases : str or list of str, optional
        Case names of :func:`paper_inputs` (default: all three).
    inputs : mapping, optional
        ``{case: {input: value}}`` to change (``{"system-level-constant":
        {"accel_axis": "x"}}``); a changed case shows no paper figure.
    samples_per_period, periods : int, optional
        Of the exact simulation (gyro samples per vibration period, a multiple of 4;
        vibration periods simulated).

    Raises
    ------
    FlexobsError
        An unknown case or input, or a value out of its range (field ``CASE.INPUT``).
    """
    from dataclasses import fields

    from flexobs.experiments.studies import paper as study

    wanted = [cases] if isinstance(cases, str) else list(cases or study.CASE_NAMES)
    changes = {k: dict(v) for k, v in (inputs or {}).items()}
    for name in [*wanted, *changes]:
        if name not in study.CASE_NAMES:
            raise FlexobsError(
                f"unknown paper case {name!r}; expected one of {', '.join(study.CASE_NAMES)}"
            )
    default = study.Simulation()
    sim = study.Simulation(
        default.samples_per_period if samples_per_period is None else samples_per_period,
        default.periods if periods is None else periods,
    )
    try:
        sim.check()
    except ValueError as exc:
        raise FlexobsError(str(exc)) from None
    rows = []
    for cls in study.CASES:
        if cls.name not in wanted:
            continue
        given = changes.get(cls.name, {})
        names = {f.name for f in fields(cls)}
        for key in given:
            if key not in names:
                raise DataError(
                    f"unknown input; expected one of {', '.join(sorted(names))}",
                    field=f"{cls.name}.{key}",
                )
        case = cls(**given)
        try:
            case.validate()
        except ValueError as exc:
            key = str(exc).split(" ", 1)[0]
            raise DataError(
                str(exc), field=f"{cls.name}.{key}" if key in names else cls.name
            ) from None
        rows.append(study.evaluate(case, sim))
    return Paper(rows, sim)


def demo(
    folder: str | os.PathLike[str] = "out",
    *,
    quick: bool = False,
    duration_s: float | None = None,
) -> list[Path]:
    """The reports of ``flexobs demo``: the paper reproduction and the flight study.

    Parameters
    ----------
    folder : path
        ``FOLDER/paper`` and ``FOLDER/flight`` receive each an ``index.html`` and its
        figures.
    quick : bool
        Fewer points in the paper's sweeps.
    duration_s : float, optional
        Fly only the first ``duration_s`` seconds of the flight study.

    Returns
    -------
    list of Path
        The two ``index.html`` written.
    """
    from flexobs.experiments.reports.flight import write_flight_report
    from flexobs.experiments.reports.paper import write_paper_report

    if duration_s is not None and not duration_s > 0:
        raise FlexobsError("duration_s must be positive")
    out = Path(folder)
    return [
        write_paper_report(out / "paper", quick=quick),
        write_flight_report(out / "flight", duration=duration_s),
    ]


# --- many runs: Monte Carlo campaigns and batch estimation ----------------------------------


def _whole(name: str, value: Any, least: int) -> None:
    """Refuse ``value`` unless it is an int (not a bool) of at least ``least``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < least:
        raise FlexobsError(f"{name} must be a whole number of at least {least}, not {value!r}")


def _cluster(workers: int | None, scheduler: str | None, timeout_s: float | None) -> Any:
    from flexobs.experiments.montecarlo import Cluster

    if workers is not None and scheduler is not None:
        raise FlexobsError("give workers or scheduler, not both")
    if workers is not None:
        _whole("workers", workers, 1)
    if timeout_s is None:
        return Cluster(workers=workers, scheduler=scheduler)
    if not timeout_s > 0:
        raise FlexobsError(f"timeout_s must be positive, not {timeout_s!r}")
    return Cluster(workers=workers, scheduler=scheduler, timeout_s=timeout_s)


def _with_summary(df: pd.DataFrame, summary: dict[str, Any]) -> pd.DataFrame:
    """The table with ``summary.json`` as ``df.attrs["summary"]``."""
    df.attrs["summary"] = summary
    return df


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
    timeout_s: float | None = None,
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
    timeout_s : float, optional
        Seconds to wait for the scheduler before giving up (default: 10).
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
        reason and every estimated parameter with its error and sigma;
        ``.attrs["summary"]`` holds ``summary.json`` (the statistics per estimator, the
        NEES gate, the counts of completed and failed runs). :func:`campaign` reads a
        campaign folder back with its figures.
    """
    import pandas as pd

    from flexobs.experiments.montecarlo import load_campaign, run_campaign

    cluster = _cluster(workers, scheduler, timeout_s)
    spec_ = load_campaign(os.fspath(spec), runs=runs, seed=seed)
    with _engine_errors():
        summary = run_campaign(
            spec_, Path(folder), cluster, resume=resume, progress=progress, report=report
        )
    return _with_summary(_table(pd.read_csv(Path(folder) / "runs.csv")), summary)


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
    timeout_s: float | None = None,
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
    workers, scheduler, timeout_s, resume, progress
        As :func:`montecarlo`.

    Returns
    -------
    pandas.DataFrame
        ``batch.csv``: one row per data set in the order of the sorted paths, ``file``,
        ``status`` (``ok`` or ``failed``), ``reason``, every parameter with its sigma and the
        RMS residuals. A data set that cannot be read or whose estimate fails is a
        ``failed`` row; the others go on. ``.attrs["summary"]`` holds ``summary.json``
        (counts, failures with their reasons, run times).
    """
    import pandas as pd

    from flexobs.experiments.batch import run_batch

    cluster = _cluster(workers, scheduler, timeout_s)
    items = [paths] if isinstance(paths, str | os.PathLike) else list(paths)
    table = {
        "smooth": smooth,
        "config": None if config is None else str(Path(config).resolve()),
        "set": dict(overrides or {}),
    }
    with _engine_errors():
        summary = run_batch(
            [Path(p) for p in items],
            Path(folder),
            cluster,
            method=method,
            table=table,
            resume=resume,
            progress=progress,
        )
    return _with_summary(_table(pd.read_csv(Path(folder) / "batch.csv")), summary)


class Campaign:
    """A Monte Carlo campaign folder read back (:func:`campaign`): its tables and figures.

    Attributes
    ----------
    folder : Path
    summary : dict
        ``summary.json``: per estimator the NEES and NIS against their bands, each
        parameter's RMSE against the Cramér-Rao bound, the residual drift
        (``docs/montecarlo.md``).
    """

    def __init__(self, folder: Path) -> None:
        from flexobs.experiments.reports import montecarlo as rep

        self.folder = folder
        for name in ("runs.csv", "summary.json"):
            if not (folder / name).is_file():
                raise DataError(f"no {name}: not a finished campaign folder", file=folder)
        self.summary: dict[str, Any] = rep.read_summary(folder / "summary.json")
        self._rows = rep.read_runs(folder / "runs.csv")

    def __repr__(self) -> str:
        s = self.summary
        return (
            f"Campaign({str(self.folder)!r}, {s['runs']} runs, {s['completed']} completed, "
            f"{s['failed']} failed)"
        )

    @property
    def runs(self) -> pd.DataFrame:
        """``runs.csv``: one row per sweep point, run and estimator."""
        import pandas as pd

        return _table(pd.read_csv(self.folder / "runs.csv"))

    @property
    def estimators(self) -> pd.DataFrame:
        """One row per estimator (and sweep point): mean NEES, its states, the fraction of
        epochs in the 95% band and whether the consistency gate passed."""
        import pandas as pd

        rows = [
            {
                "estimator": e["estimator"],
                "point": e.get("point", 0),
                "nees_mean": e["nees"]["mean"],
                "states": e["nees"]["states"],
                "fraction_in_band": e["nees"]["fraction_in_band"],
                "consistent": e["consistent"],
            }
            for e in self.summary["estimators"]
        ]
        return pd.DataFrame(rows)

    def parameters(self, estimator: str) -> pd.DataFrame:
        """Per parameter of one estimator: its RMSE and Cramér-Rao bound (and the rest of
        ``summary.json``'s statistics), in the parameters' user units."""
        import pandas as pd

        for e in self.summary["estimators"]:
            if e["estimator"] == estimator:
                frame = pd.DataFrame.from_dict(e["parameters"], orient="index")
                frame.index.name = "parameter"
                return frame
        names = ", ".join(dict.fromkeys(e["estimator"] for e in self.summary["estimators"]))
        raise FlexobsError(f"no estimator {estimator!r} in this campaign; it has {names}")

    def figures(self) -> dict[str, Figure]:
        """The figures of ``report.html``: ``beta_errors`` (error over sigma per run),
        ``nees`` and ``nis`` against their bands, ``rmse_crlb``, ``drift`` (residual
        attitude drift by estimator)."""
        from flexobs.experiments.reports import montecarlo as rep

        return {
            "beta_errors": rep.beta_error_figure(self._rows),
            "nees": rep.nees_figure(self.summary),
            "nis": rep.nis_figure(self.summary),
            "rmse_crlb": rep.rmse_crlb_figure(self.summary),
            "drift": rep.drift_figure(self._rows),
        }


def campaign(folder: str | os.PathLike[str]) -> Campaign:
    """Read a finished Monte Carlo campaign folder (of :func:`montecarlo`).

    Raises
    ------
    FlexobsError
        A folder without ``runs.csv`` and ``summary.json``.
    """
    return Campaign(Path(folder))


# --- excitation design ------------------------------------------------------------------------


def design(
    axes: list[str] | None = None,
    *,
    config: str | os.PathLike[str] | Mapping[str, Any] | EskfConfig | None = None,
    overrides: Mapping[str, Any] | None = None,
    progress: bool = False,
) -> pd.DataFrame:
    """Sweep what makes the flexure coefficients observable, as ``flexobs design`` does.

    Every profile of the chosen sweep axes is analysed without a noise
    realisation (``docs/design.md``): the filter's covariance recursion on the
    profile's navigation-rate regressors.

    Parameters
    ----------
    axes : list of str, optional
        Sweep axes (default all): ``manoeuvre``, ``switching``, ``mount``, ``modes``,
        ``phase``, ``dwell``, ``dominant-axis``, ``side-mount``, ``calibration``.
    config, overrides : optional
        The filter configuration, as :func:`configuration` takes it (the states and
        priors the analysis assumes).
    progress : bool
        Print each profile's name on stderr as it is analysed.

    Returns
    -------
    pandas.DataFrame
        One row per profile and coefficient (``kind == "coefficient"``) or
        eigen-direction (``kind == "direction"``, ``name`` the combination), with
        columns ``profile``, ``axis``, ``realistic``, ``value`` (the swept value),
        ``minutes``, ``kind``, ``name``, ``ratio`` (posterior over prior sigma) and
        ``class``. ``attrs["findings"]`` holds the findings as sentences,
        ``attrs["best_realistic"]`` and ``attrs["best"]`` the best profiles' names.

    Raises
    ------
    FlexobsError
        An unknown sweep axis or a bad configuration.
    """
    import pandas as pd

    from flexobs.experiments.studies import design as de

    cfg = configuration(config, overrides)

    def report(i: int, n: int, name: str) -> None:
        if progress:
            print(f"[{i + 1}/{n}] {name}", file=sys.stderr)

    try:
        sweep = de.run_sweep(axes, config=cfg, progress=report)
    except ValueError as exc:
        raise FlexobsError(str(exc)) from None
    frame = pd.DataFrame(de.table(sweep))
    frame.attrs["findings"] = list(sweep.findings)
    frame.attrs["best_realistic"] = sweep.best_realistic
    frame.attrs["best"] = sweep.best
    return frame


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
        filter without beta states). ``df.attrs["report"]`` holds the object of
        ``flexobs drift --json`` and ``df.attrs["text"]`` its text.

    Raises
    ------
    FlexobsError
        A data set that cannot be read, a bad configuration, or no window.
    """
    import pandas as pd

    from flexobs.datasets.h5io import open_dataset
    from flexobs.experiments.drift import (
        RUNS,
        analyse_drift,
        drift_json,
        drift_rows,
        drift_text,
        true_beta,
    )

    cfg = configuration(config, overrides)
    path = _data_path(data)
    with open_dataset(path) as src:
        has_truth = true_beta(src.info.truth_parameters) is not None
    runs = RUNS if has_truth else tuple(r for r in RUNS if r != "oracle")
    study = analyse_drift(path, cfg, outages=outages, runs=runs)
    if folder is not None:
        from flexobs.experiments.reports.drift import write_drift_outputs

        write_drift_outputs(study, Path(folder))
    df = pd.DataFrame(drift_rows(study))
    df.attrs["report"] = drift_json(study)
    df.attrs["text"] = drift_text(study)
    return df


def drift_campaign(
    scenario: str | os.PathLike[str],
    folder: str | os.PathLike[str] | None = None,
    *,
    seeds: int,
    seed: int | None = None,
    workers: int | None = None,
    outages: list[tuple[float, float]] | None = None,
    duration_s: float | None = None,
    overrides: Mapping[str, Any] | None = None,
    filters: tuple[str, ...] = ("plain", "flexure", "oracle"),
    progress: bool = False,
) -> pd.DataFrame:
    """The residual drift over many seeds against the predicted spread, as ``flexobs drift
    SCENARIO --seeds N`` reports it (``docs/drift.md``, "Over many seeds").

    Each seed draws its true beta from the filter's prior, simulates the scenario, runs
    the filters on the Monte Carlo engine and records, per free-inertial window, the
    flexure filter's residual ``J (beta_true - beta_hat)`` and its predicted covariance
    ``J P_beta J^T``, and every filter's measured drift.

    Parameters
    ----------
    scenario : str or path
        A built-in scenario name or a scenario file.
    folder : path, optional
        Where each seed's record is committed (``runs/``, ``manifest.json``; a campaign
        interrupted there resumes) and ``drift.json`` is written; default: a temporary
        folder, removed afterwards.
    seeds : int
        Number of seeds (at least 2).
    seed : int, optional
        The campaign seed every run's streams derive from (default: the scenario's).
    workers : int, optional
        Local worker processes (default: one per core).
    outages : list of (start, end), optional
        The free-inertial windows, s; default: the scenario's GNSS outages.
    duration_s : float, optional
        Simulate only the first ``duration_s`` seconds.
    overrides : mapping, optional
        Filter configuration keys (dotted); ``noise.beta_arcsec_per_g`` is also the sigma
        of the true beta's draw.
    filters : tuple of str
        The filters each seed runs: the flexure filter and any of ``plain``, ``oracle``.
    progress : bool
        A progress bar on stderr.

    Returns
    -------
    pandas.DataFrame
        One row per window and navigation axis (N, E, D): ``window``, ``start_s``,
        ``end_s``, ``axis``, ``runs`` (completed seeds), ``observed_sigma_deg_per_hr``
        and ``predicted_sigma_deg_per_hr`` (RMS over the seeds of the residual and of its
        predicted sigma), ``variance_ratio`` (their mean squared ratio) with its two-sided
        99% band ``ratio_low``, ``ratio_high`` and ``in_band``, and the RMS over the
        seeds of each filter's measured drift, ``rms_drift_{filter}_deg_per_hr``, and of
        the uncorrected flexure drift, ``rms_uncorrected_deg_per_hr``.
        ``df.attrs["report"]`` holds the object of ``--json`` (with each window's
        Mahalanobis mean and band, and the failed seeds) and ``df.attrs["text"]`` its text.

    Raises
    ------
    FlexobsError
        An unknown scenario, fewer than 2 seeds, a bad seed, worker count, window,
        duration or configuration key, or a folder that holds another campaign.
    """
    import pandas as pd

    from flexobs.atomic import write_text_atomic
    from flexobs.datasets import scenario as sc
    from flexobs.experiments.drift import (
        campaign_json,
        campaign_rows,
        campaign_text,
        drift_montecarlo,
    )

    _whole("seeds", seeds, 2)
    if workers is not None:
        _whole("workers", workers, 1)
    if seed is not None:
        _whole("seed", seed, 0)
    if duration_s is not None and not duration_s > 0:
        raise FlexobsError(f"duration_s must be positive, not {duration_s!r}")
    scn, _ = sc.load(os.fspath(scenario))
    configuration(None, overrides)  # the keys are checked before any seed runs
    with contextlib.ExitStack() as stack:
        if folder is None:
            where = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="flexobs-drift-")))
        else:
            where = Path(folder)
        with _engine_errors():
            done = drift_montecarlo(
                os.fspath(scenario),
                where,
                runs=seeds,
                seed=scn.seed if seed is None else seed,
                outages=outages,
                duration=duration_s,
                overrides=overrides,
                workers=workers,
                progress=progress,
                filters=filters,
            )
        report = campaign_json(done)
        if folder is not None:
            import json

            write_text_atomic(where / "drift.json", json.dumps(report, indent=2) + "\n")
    df = pd.DataFrame(campaign_rows(done))
    df.attrs["report"] = report
    df.attrs["text"] = campaign_text(done)
    return df
