"""Quick-look computations and figure of a data-set file (``flexobs plot``).

The numbers behind each panel come from functions that return arrays, so they
can be tested against closed forms; :func:`quicklook_figure` only draws them on
a :class:`matplotlib.figure.Figure` (no pyplot state).

The IMU is read in chunks (:meth:`DatasetReader.iter_imu`) or in short slices
(:meth:`DatasetReader.read_imu`), never whole, so hours of kHz data fit in a
bounded amount of memory.

Rates and specific forces are the increments over their intervals,
``w = dtheta / dt`` and ``f = dv / dt`` with ``dt = t[k] - t[k-1]``, i.e. the
means over each sample interval, not point samples. The first sample and the
first one after a gap (a step longer than :data:`~flexobs.datasets.h5io.GAP_STEPS`
nominal steps) are taken to cover one nominal step.
"""

from __future__ import annotations

import math
import os
import textwrap
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

import numpy as np
from numpy.typing import NDArray

from flexobs.atomic import write_bytes_atomic
from flexobs.datasets.data import FloatArray
from flexobs.datasets.h5io import CHUNK_ROWS, GAP_STEPS, DatasetReader
from flexobs.errors import DataError
from flexobs.experiments.reports.html import figure_png
from flexobs.models import units

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "PSD_SECONDS",
    "ImuSpan",
    "PhasePsd",
    "RectifiedProducts",
    "Track",
    "ground_track",
    "imu_span",
    "phase_psds",
    "phase_windows",
    "quicklook_figure",
    "quicklook_png",
    "rectified_products_per_second",
    "sample_intervals",
    "write_quicklook",
]

PSD_SECONDS: Final = 60.0
"""Most IMU data, s, that one PSD uses (taken from the middle of its window)."""

PSD_RESOLUTION_HZ: Final = 1.0
"""Frequency resolution of the Welch PSDs (segment length ``rate / resolution``)."""

_MIN_PSD_SAMPLES: Final = 16
"""Fewer IMU samples than this in a window give no PSD."""

_PLOT_POINTS: Final = 5000
"""Tracks are thinned to about this many points for drawing."""

_AXES: Final = ("x", "y", "z")

IntArray = NDArray[np.int64]


# --- small readers --------------------------------------------------------------------------


@dataclass(frozen=True)
class ImuSpan:
    """First and last IMU times and the start of the first interval, s."""

    t_first: float
    t_last: float
    start: float


def imu_span(reader: DatasetReader) -> ImuSpan:
    """The IMU span ``[t[0] - 1 / rate, t[n-1]]`` from two one-sample reads."""
    n = reader.imu_count
    t_first = float(reader.read_imu(0, 1).t[0])
    t_last = float(reader.read_imu(n - 1, n).t[0])
    return ImuSpan(t_first, t_last, t_first - 1.0 / reader.info.imu_rate_hz)


def sample_intervals(t: FloatArray, t_prev: float | None, rate_hz: float) -> FloatArray:
    """Length of each sample interval, s, shape (n,).

    ``t_prev`` is the time of the sample before ``t[0]`` (None at the start of
    the file). Intervals at the start and across gaps are one nominal step.
    """
    step = 1.0 / rate_hz
    prev = np.empty_like(t)
    prev[1:] = t[:-1]
    prev[:1] = t[:1] - step if t_prev is None else t_prev
    dt = t - prev
    dt[dt > GAP_STEPS * step] = step
    return dt


def phase_windows(reader: DatasetReader) -> dict[str, list[tuple[float, float]]]:
    """The flight phases of ``info.phases``, checked: name -> list of ``(start, end)`` in s.

    Raises
    ------
    DataError
        If a phase is not a list of ``[start, end]`` pairs of finite numbers with
        ``end > start`` (naming the file and ``/phases/NAME``).
    """
    out: dict[str, list[tuple[float, float]]] = {}
    phases: Mapping[str, Any] = reader.info.phases
    for name, windows in phases.items():
        field = f"/phases/{name}"
        if not isinstance(windows, list):
            raise DataError(
                f"expected a list of [start, end] pairs, got {windows!r}",
                file=reader.path,
                field=field,
            )
        pairs = []
        for i, w in enumerate(windows):
            ok = (
                isinstance(w, list)
                and len(w) == 2
                and all(isinstance(x, int | float) and not isinstance(x, bool) for x in w)
                and all(math.isfinite(x) for x in w)
                and w[1] > w[0]
            )
            if not ok:
                raise DataError(
                    f"window {w!r} is not [start, end] in s with end > start",
                    file=reader.path,
                    field=field,
                    row=f"index {i}",
                )
            pairs.append((float(w[0]), float(w[1])))
        out[str(name)] = pairs
    return out


def _count_at_or_before(reader: DatasetReader, time: float, span: ImuSpan) -> int:
    """Number of IMU samples with ``t <= time`` (``searchsorted(t, time, "right")``).

    Guesses the index from the nominal rate and checks it with two one-sample
    reads; gaps or rate errors fall back to bisection, so only a few short
    slices are read whatever the file's length.
    """
    n = reader.imu_count
    if time < span.t_first:
        return 0
    if time >= span.t_last:
        return n
    lo, hi = 0, n  # the answer lies in [lo, hi]
    guess = int(np.floor((time - span.t_first) * reader.info.imu_rate_hz)) + 1
    probes = [guess - 4, guess + 4]
    while hi - lo > 64:
        mid = probes.pop(0) if probes else (lo + hi) // 2
        if not lo <= mid < hi:
            continue
        if float(reader.read_imu(mid, mid + 1).t[0]) <= time:
            lo = mid + 1
        else:
            hi = mid
    t = reader.read_imu(lo, hi).t
    return lo + int(np.searchsorted(t, time, side="right"))


def _slice_rates(
    reader: DatasetReader, lo: int, hi: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Times, specific force and rate (means over each interval) of samples ``lo:hi``."""
    chunk = reader.read_imu(lo, hi)
    t_prev = float(reader.read_imu(lo - 1, lo).t[0]) if lo > 0 else None
    dt = sample_intervals(chunk.t, t_prev, reader.info.imu_rate_hz)[:, None]
    return chunk.t, chunk.dv / dt, chunk.dtheta / dt


# --- panel 1: ground track ------------------------------------------------------------------


@dataclass(frozen=True)
class Track:
    """Positions for the ground-track panel.

    Attributes
    ----------
    source : {"truth", "gnss", "none"}
    frame : {"wgs84", "flat"}
    t : ndarray, shape (m,)
        s.
    horizontal : ndarray, shape (m, 2)
        wgs84: longitude, latitude in degrees; flat: east, north in m.
    up : ndarray, shape (m,)
        wgs84: height in m; flat: up (= -down) in m.
    """

    source: str
    frame: str
    t: FloatArray
    horizontal: FloatArray
    up: FloatArray


def ground_track(reader: DatasetReader) -> Track:
    """The trajectory from the truth if present, else the GNSS fixes, else an empty track."""
    frame = reader.info.frame
    truth = reader.truth
    if truth is not None:
        source, t, p = "truth", truth.t, truth.position
    else:
        gnss = reader.gnss
        if gnss is None:
            empty = np.zeros(0)
            return Track("none", frame, empty, np.zeros((0, 2)), empty)
        source, t, p = "gnss", gnss.t, gnss.position
    if frame == "wgs84":
        horizontal = np.column_stack([np.degrees(p[:, 1]), np.degrees(p[:, 0])])
        up = p[:, 2]
    else:
        horizontal = np.column_stack([p[:, 1], p[:, 0]])
        up = -p[:, 2]
    return Track(source, frame, t, horizontal, up)


# --- panel 2: vibration PSD per phase -------------------------------------------------------


@dataclass(frozen=True)
class PhasePsd:
    """Welch PSD of the specific force of one flight phase.

    Attributes
    ----------
    window : (float, float)
        Times, s, of the data used: the middle of the phase's longest window,
        at most ``max_seconds`` long, clipped to the IMU span.
    samples : int
        IMU samples used (0 if the window holds too few for a PSD).
    frequency_hz : ndarray, shape (k,)
    psd_g2_per_hz : ndarray, shape (k, 3)
        One-sided PSD of ``f_x, f_y, f_z`` (mean removed per segment), g^2/Hz.
    """

    window: tuple[float, float]
    samples: int
    frequency_hz: FloatArray
    psd_g2_per_hz: FloatArray


def phase_psds(
    reader: DatasetReader,
    *,
    max_seconds: float = PSD_SECONDS,
    resolution_hz: float = PSD_RESOLUTION_HZ,
) -> dict[str, PhasePsd]:
    """Vibration PSD per flight phase, or of the whole run (key ``"whole run"``) without phases.

    For each phase the longest of its windows is used, at most ``max_seconds``
    from its middle; only that slice of the IMU is read. Samples count as inside
    a window when their end time ``t`` lies in ``(start, end]``. A gap inside a
    window is not filled: the samples either side are joined as if evenly
    spaced at the nominal rate (``flexobs info`` lists the gaps).

    Returns
    -------
    dict
        Phase name -> :class:`PhasePsd`, in the order of ``info.phases``.
    """
    if not max_seconds > 0.0 or not resolution_hz > 0.0:
        raise ValueError(
            f"max_seconds and resolution_hz must be positive, got {max_seconds}, {resolution_hz}"
        )
    span = imu_span(reader)
    rate = reader.info.imu_rate_hz
    windows = {
        name: max(ws, key=lambda w: w[1] - w[0]) for name, ws in phase_windows(reader).items() if ws
    }
    if not windows:
        windows = {"whole run": (span.start, span.t_last)}
    out: dict[str, PhasePsd] = {}
    for name, (start, end) in windows.items():
        start, end = max(start, span.start), min(end, span.t_last)
        if end - start > max_seconds:
            mid = 0.5 * (start + end)
            start, end = mid - 0.5 * max_seconds, mid + 0.5 * max_seconds
        lo = _count_at_or_before(reader, start, span) if end > start else 0
        hi = _count_at_or_before(reader, end, span) if end > start else 0
        if hi - lo < _MIN_PSD_SAMPLES:
            out[name] = PhasePsd((start, end), 0, np.zeros(0), np.zeros((0, 3)))
            continue
        _, f_b, _ = _slice_rates(reader, lo, hi)
        nperseg = min(hi - lo, max(_MIN_PSD_SAMPLES, round(rate / resolution_hz)))
        from scipy import signal

        freq, psd = signal.welch(f_b / units.G0, fs=rate, nperseg=nperseg, axis=0)
        out[name] = PhasePsd((start, end), hi - lo, freq, psd)
    return out


# --- panel 3: rectified products ------------------------------------------------------------


@dataclass(frozen=True)
class RectifiedProducts:
    """Per-second means of the flexure regressor ``f_i * w_i``.

    Attributes
    ----------
    t_start : ndarray, shape (m,)
        Start of each 1-s bin, s; bins begin at the start of the first IMU interval.
    mean : ndarray, shape (m, 3)
        Mean over the bin of ``(dv/dt) * (dtheta/dt)`` per axis, (m/s^2)(rad/s);
        NaN for bins without samples (gaps).
    counts : ndarray of int, shape (m,)
        IMU samples in each bin (by the midpoint of their interval).
    """

    t_start: FloatArray
    mean: FloatArray
    counts: IntArray

    @property
    def mean_g_rad_per_s(self) -> FloatArray:
        """``mean`` in g·rad/s: the drift in deg/hr that 1 arcsec/g of ``beta`` gives."""
        return self.mean / units.G0


def rectified_products_per_second(
    reader: DatasetReader, *, bin_seconds: float = 1.0, chunk_size: int = CHUNK_ROWS
) -> RectifiedProducts:
    r"""Mean of ``f_i w_i`` (componentwise) over consecutive bins, from one chunked pass.

    A sample belongs to the bin holding the midpoint of its nominal interval,
    ``t - 1 / (2 rate)``. These are the regressors of the system-level flexure
    error ``sum_{i != j} beta_ij f_i w_i`` (``docs/conventions.md``).
    """
    if not bin_seconds > 0.0:
        raise ValueError(f"bin_seconds must be positive, got {bin_seconds}")
    span = imu_span(reader)
    rate = reader.info.imu_rate_hz
    half = 0.5 / rate
    m = int(np.floor((span.t_last - half - span.start) / bin_seconds)) + 1
    sums = np.zeros((m, 3))
    counts = np.zeros(m, dtype=np.int64)
    t_prev: float | None = None
    for chunk in reader.iter_imu(chunk_size):
        dt = sample_intervals(chunk.t, t_prev, rate)[:, None]
        t_prev = float(chunk.t[-1])
        product = (chunk.dv / dt) * (chunk.dtheta / dt)
        b = np.floor((chunk.t - half - span.start) / bin_seconds).astype(np.int64)
        np.clip(b, 0, m - 1, out=b)
        first = int(b[0])  # times increase, so this chunk's bins are first..b[-1]
        local = b - first
        width = int(local[-1]) + 1
        counts[first : first + width] += np.bincount(local, minlength=width)
        for j in range(3):
            sums[first : first + width, j] += np.bincount(
                local, weights=product[:, j], minlength=width
            )
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(counts[:, None] > 0, sums / counts[:, None], np.nan)
    t_start = span.start + bin_seconds * np.arange(m, dtype=np.float64)
    return RectifiedProducts(t_start, mean, counts)


# --- the figure -----------------------------------------------------------------------------


def _thin(n: int) -> slice:
    return slice(None, None, max(1, math.ceil(n / _PLOT_POINTS)))


def _message(ax: Any, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, fontsize=10)
    ax.set_xticks([])
    ax.set_yticks([])


def _draw_track(ax_track: Any, ax_up: Any, track: Track) -> None:
    if track.source == "none":
        for ax in (ax_track, ax_up):
            _message(ax, "no truth and no GNSS in this file")
        ax_track.set_title("ground track", fontsize=10)
        ax_up.set_title("altitude", fontsize=10)
        return
    s = _thin(track.t.shape[0])
    h = track.horizontal[s]
    style = "-" if track.source == "truth" else ".-"
    ax_track.plot(h[:, 0], h[:, 1], style, lw=1.0, ms=3, color="C0")
    ax_track.plot(h[:1, 0], h[:1, 1], "o", color="C2", label="start")
    ax_track.plot(h[-1:, 0], h[-1:, 1], "s", color="C3", label="end")
    # matplotlib's own offset rule: whole coordinates for a moving vehicle, an offset for
    # one standing still, whose 14-digit degrees would crowd the axis out of the layout
    ax_track.ticklabel_format(useOffset=True)
    if track.frame == "wgs84":
        ax_track.set_xlabel("longitude [deg]")
        ax_track.set_ylabel("latitude [deg]")
        ax_up.set_ylabel("height [m]")
    else:
        ax_track.set_xlabel("east [m]")
        ax_track.set_ylabel("north [m]")
        ax_track.set_aspect("equal", adjustable="datalim")
        ax_up.set_ylabel("up [m]")
    ax_track.set_title(f"ground track ({track.source})", fontsize=10)
    ax_track.legend(fontsize=8)
    ax_up.plot(track.t[s], track.up[s], style, lw=1.0, ms=3, color="C0")
    ax_up.ticklabel_format(useOffset=False)
    ax_up.set_xlabel("time [s]")
    ax_up.set_title(f"altitude ({track.source})", fontsize=10)
    for ax in (ax_track, ax_up):
        ax.grid(alpha=0.3)


def _draw_psds(axes: Any, psds: dict[str, PhasePsd]) -> None:
    for j, ax in enumerate(axes):
        drawn = False
        for k, (name, p) in enumerate(psds.items()):
            if p.samples == 0:
                continue
            keep = (p.frequency_hz > 0.0) & (p.psd_g2_per_hz[:, j] > 0.0)
            if not keep.any():  # a constant specific force (a clean log at rest)
                continue
            label = f"{name} ({p.window[0]:.6g}-{p.window[1]:.6g} s)"
            ax.loglog(
                p.frequency_hz[keep], p.psd_g2_per_hz[keep, j], lw=0.8, color=f"C{k}", label=label
            )
            drawn = True
        ax.set_title(f"vibration PSD, f_{_AXES[j]}", fontsize=10)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("PSD [g²/Hz]")
        if drawn:
            # clean or simulated data have a rounding floor far below any vibration: show
            # ten decades under the peak
            top = max(float(p.psd_g2_per_hz[:, j].max()) for p in psds.values() if p.samples)
            if top > 0.0:
                ax.set_ylim(bottom=max(ax.get_ylim()[0], top * 1e-10))
            ax.grid(alpha=0.3, which="both")
            if j == 0:
                ax.legend(fontsize=7)
        elif any(p.samples for p in psds.values()):
            _message(ax, "no vibration (PSD zero)")
        else:
            _message(ax, "phase windows too short for a PSD")
    skipped = [n for n, p in psds.items() if p.samples == 0]
    if skipped and any(p.samples for p in psds.values()):
        axes[-1].text(
            0.98,
            0.02,
            # wrapped to stay inside its panel, or the layout gives up
            textwrap.fill("no PSD (too short): " + ", ".join(skipped), 48),
            ha="right",
            va="bottom",
            transform=axes[-1].transAxes,
            fontsize=7,
        )


def _draw_rectified(axes: Any, r: RectifiedProducts) -> None:
    # one panel per axis: f_z w_z carries gravity and would flatten the others on one scale
    y = r.mean_g_rad_per_s
    t = r.t_start + 0.5
    ok = r.counts > 0
    for j, ax in enumerate(axes):
        c = _AXES[j]
        mean = float(np.sum(y[ok, j] * r.counts[ok]) / max(1, int(r.counts.sum())))
        style = ".-" if len(t) < 200 else "-"
        ax.plot(t, y[:, j], style, lw=0.8, ms=3, color=f"C{j}", label=f"run mean {mean:.3g}")
        ax.set_xlabel("time [s]")
        ax.set_ylabel(f"f_{c} w_{c} [g·rad/s]")
        ax.set_title(f"rectified product f_{c} w_{c}, 1-s means", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].annotate(
        "flexure regressors; 1 g·rad/s gives 1 deg/hr of drift per arcsec/g of β",
        xy=(0.0, -0.25),
        xycoords="axes fraction",
        fontsize=8,
        va="top",
    )


def quicklook_figure(reader: DatasetReader, *, psd_seconds: float = PSD_SECONDS) -> Figure:
    """The quick-look figure: ground track and altitude, PSDs per phase, rectified products."""
    track = ground_track(reader)
    psds = phase_psds(reader, max_seconds=psd_seconds)
    rect = rectified_products_per_second(reader)
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 11), layout="constrained")
    grid = fig.add_gridspec(3, 6)
    _draw_track(fig.add_subplot(grid[0, :3]), fig.add_subplot(grid[0, 3:]), track)
    _draw_psds([fig.add_subplot(grid[1, 2 * j : 2 * j + 2]) for j in range(3)], psds)
    _draw_rectified([fig.add_subplot(grid[2, 2 * j : 2 * j + 2]) for j in range(3)], rect)
    info = reader.info
    frame = f"flat, g = {info.gravity:g} m/s²" if info.frame == "flat" else "wgs84"
    name = f" — {info.scenario_name}" if info.scenario_name else ""
    fig.suptitle(
        f"{reader.path.name}{name} ({frame}, {reader.imu_count} IMU samples at "
        f"{info.imu_rate_hz:g} Hz)"
    )
    return fig


def quicklook_png(reader: DatasetReader, *, dpi: float = 100.0) -> bytes:
    """The quick-look figure as PNG bytes."""
    return figure_png(quicklook_figure(reader), dpi=dpi)


def write_quicklook(
    reader: DatasetReader, path: str | os.PathLike[str], *, dpi: float = 100.0
) -> Path:
    """Draw the quick-look figure and write it to ``path`` as PNG, atomically."""
    return write_bytes_atomic(path, quicklook_png(reader, dpi=dpi))
