r"""Vibration of the instrument block as part of the truth motion.

Every source gives the block's displacement ``dp`` from its nominal place in
vehicle axes (m) with two time derivatives, and its small rotation ``dphi``
against the vehicle (rotation vector, rad) with one, so that linear and
angular vibration are one rigid-body motion and the truth simulator can form
exact rates and specific forces from them. Sources add.

* :class:`Sinusoids`: tones per axis, linear (acceleration amplitude) and
  angular (rotation amplitude), each with its own phase.
* :class:`SweptSine`: one linear and angular tone whose frequency sweeps
  linearly or logarithmically.
* :class:`RandomVibration`: broadband base acceleration of a given PSD per
  flight phase, through an :class:`~flexobs.models.isolator.Isolator`, so the
  rocking modes couple linear and angular motion with the phase the dynamics
  give. The motion is a quintic B-spline whose coefficients are white noise
  shaped in the frequency domain (isolator response times the square root of
  the PSD, divided by the B-spline's own ``sinc^6`` response), so it is smooth
  and its derivatives are exact. Noise comes in fixed blocks, each from its
  own :class:`numpy.random.SeedSequence` child, so any time span can be
  generated on its own and chunking never changes the numbers. Levels change
  between flight phases through a smooth crossfade of independent processes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Final, NamedTuple, Protocol

import numpy as np
import scipy.fft
from numpy.typing import ArrayLike, NDArray

from flexobs.models import units
from flexobs.models.isolator import Isolator

FloatArray = NDArray[np.float64]


class BlockMotion(NamedTuple):
    """Vibration of the block at a set of times; shapes (n, 3)."""

    dp: FloatArray
    dp_dot: FloatArray
    dp_ddot: FloatArray
    dphi: FloatArray
    dphi_dot: FloatArray

    @classmethod
    def zeros(cls, n: int) -> BlockMotion:
        z = np.zeros((n, 3))
        return cls(z, z.copy(), z.copy(), z.copy(), z.copy())

    def __add__(self, other: object) -> BlockMotion:
        if not isinstance(other, BlockMotion):
            return NotImplemented
        return BlockMotion(*(a + b for a, b in zip(self, other, strict=True)))


class VibrationSource(Protocol):
    def motion(self, t: FloatArray) -> BlockMotion: ...


def _v3(x: ArrayLike) -> FloatArray:
    return np.broadcast_to(np.asarray(x, dtype=float), (3,)).copy()


@dataclass(frozen=True)
class Sinusoids:
    """Tones at one frequency per entry, in vehicle axes.

    ``f_k = accel_k sin(2 pi freq t + accel_phase_k)`` (the displacement is
    ``-accel / (2 pi freq)^2`` times the same sine) and
    ``dphi_k = rot_k sin(2 pi freq t + rot_phase_k)``. With a ``window`` the
    tones are on between its two times and ramp on and off smoothly over
    ``ramp`` seconds (the ramp's derivatives enter the motion exactly), as a
    shaker dwell would.

    Parameters
    ----------
    frequency_hz : sequence of float
    accel : sequence of array_like (3,)
        Linear acceleration amplitudes, m/s^2.
    accel_phase : sequence of array_like (3,)
        rad.
    rotation : sequence of array_like (3,)
        Rotation amplitudes, rad.
    rotation_phase : sequence of array_like (3,)
        rad.
    window : (float, float), optional
        On from the first time to the second, s.
    ramp : float
        s.
    """

    frequency_hz: tuple[float, ...]
    accel: tuple[FloatArray, ...]
    accel_phase: tuple[FloatArray, ...]
    rotation: tuple[FloatArray, ...]
    rotation_phase: tuple[FloatArray, ...]
    window: tuple[float, float] | None = None
    ramp: float = 1.0

    def motion(self, t: FloatArray) -> BlockMotion:
        out = BlockMotion.zeros(t.shape[0])
        if self.window is not None and t.size:
            on, off = self.window
            if t.max() <= on - 0.5 * self.ramp or t.min() >= off + 0.5 * self.ramp:
                return out  # off: the window's gain and its derivatives are zero there
        for f, a, pa, r, pr in zip(
            self.frequency_hz,
            self.accel,
            self.accel_phase,
            self.rotation,
            self.rotation_phase,
            strict=True,
        ):
            w = units.HZ_TO_RAD_PER_S * f
            xa = w * t[:, None] + pa
            xr = w * t[:, None] + pr
            d = -a / w**2
            out = out + BlockMotion(
                d * np.sin(xa),
                d * w * np.cos(xa),
                a * np.sin(xa),
                r * np.sin(xr),
                r * w * np.cos(xr),
            )
        if self.window is None:
            return out
        g, dg, ddg = _window_gain(t, self.window, self.ramp)
        g, dg, ddg = g[:, None], dg[:, None], ddg[:, None]
        return BlockMotion(
            g * out.dp,
            g * out.dp_dot + dg * out.dp,
            g * out.dp_ddot + 2 * dg * out.dp_dot + ddg * out.dp,
            g * out.dphi,
            g * out.dphi_dot + dg * out.dphi,
        )


def _window_gain(
    t: FloatArray, window: tuple[float, float], ramp: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Smooth on/off gain over ``window`` and its first two derivatives."""
    a, b = window
    up = [p(np.clip((t - a) / ramp + 0.5, 0, 1)) for p in _SMOOTH]
    down = [p(np.clip((t - b) / ramp + 0.5, 0, 1)) for p in _SMOOTH]
    inside_up = ((t - a) / ramp + 0.5 > 0) & ((t - a) / ramp + 0.5 < 1)
    inside_down = ((t - b) / ramp + 0.5 > 0) & ((t - b) / ramp + 0.5 < 1)
    u0, u1, u2 = (
        up[0],
        np.where(inside_up, up[1], 0) / ramp,
        np.where(inside_up, up[2], 0) / ramp**2,
    )
    d0 = 1 - down[0]
    d1 = -np.where(inside_down, down[1], 0) / ramp
    d2 = -np.where(inside_down, down[2], 0) / ramp**2
    return u0 * d0, u1 * d0 + u0 * d1, u2 * d0 + 2 * u1 * d1 + u0 * d2


_SMOOTH: Final = [
    np.polynomial.Polynomial([0, 0, 0, 0, 35, -84, 70, -20]).deriv(k) for k in range(3)
]


@dataclass(frozen=True)
class SweptSine:
    """One tone whose frequency sweeps from ``f0`` to ``f1`` over ``[t0, t1]``.

    Linear sweep: ``f(t) = f0 + (f1 - f0) s``; logarithmic:
    ``f(t) = f0 (f1 / f0)^s`` with ``s = (t - t0)/(t1 - t0)``; the frequency
    holds outside the sweep. The linear acceleration amplitude ``accel`` and
    the rotation amplitude ``rotation`` are held; the displacement amplitude
    follows ``accel / (2 pi f)^2`` exactly (its derivatives included).
    """

    f0: float
    f1: float
    t0: float
    t1: float
    accel: FloatArray
    rotation: FloatArray
    accel_phase: FloatArray = field(default_factory=lambda: np.zeros(3))
    rotation_phase: FloatArray = field(default_factory=lambda: np.zeros(3))
    log: bool = False

    def _phase(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Phase ``Psi(t) = 2 pi int f``, ``f(t)`` and ``f'(t)``."""
        T = self.t1 - self.t0
        s = np.clip((t - self.t0) / T, 0.0, 1.0)
        inside = (t > self.t0) & (t < self.t1)
        if self.log:
            r = np.log(self.f1 / self.f0)
            f = self.f0 * np.exp(r * s)
            cyc = self.f0 * T / r * (np.exp(r * s) - 1.0)
            df = np.where(inside, f * r / T, 0.0)
        else:
            f = self.f0 + (self.f1 - self.f0) * s
            cyc = T * (self.f0 * s + 0.5 * (self.f1 - self.f0) * s * s)
            df = np.where(inside, (self.f1 - self.f0) / T, 0.0)
        before = np.minimum(t - self.t0, 0.0) * self.f0
        after = np.maximum(t - self.t1, 0.0) * self.f1
        return 2 * np.pi * (cyc + before + after), f, df

    def motion(self, t: FloatArray) -> BlockMotion:
        psi, f, df = self._phase(t)
        w = 2 * np.pi * f[:, None]
        dw = 2 * np.pi * df[:, None]
        xa = psi[:, None] + self.accel_phase
        xr = psi[:, None] + self.rotation_phase
        # displacement D sin(x), D = -a / w^2; x' = w
        D = -self.accel / w**2
        dD = 2 * self.accel * dw / w**3
        # second derivative of D with a sweep that is linear in f (log: f' ~ f)
        ddw = np.where(self.log, dw * dw / np.maximum(w, 1e-300), 0.0)
        ddD = -6 * self.accel * dw**2 / w**4 + 2 * self.accel * ddw / w**3
        s, c = np.sin(xa), np.cos(xa)
        dp = D * s
        dp_dot = dD * s + D * w * c
        dp_ddot = ddD * s + 2 * dD * w * c + D * (dw * c - w * w * s)
        return BlockMotion(
            dp, dp_dot, dp_ddot, self.rotation * np.sin(xr), self.rotation * w * np.cos(xr)
        )


@dataclass(frozen=True)
class AccelerationPsd:
    """A one-sided base-acceleration PSD per vehicle axis from breakpoints.

    ``level_g2_per_hz[k]`` at ``frequency_hz[k]``, interpolated linearly in
    log-log (straight lines in dB/octave, as test specifications such as
    RTCA DO-160 curves are drawn) and zero outside the first and last
    breakpoint. ``axis_scale`` scales the PSD per axis.
    """

    frequency_hz: tuple[float, ...]
    level_g2_per_hz: tuple[float, ...]
    axis_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        f = np.asarray(self.frequency_hz, dtype=float)
        v = np.asarray(self.level_g2_per_hz, dtype=float)
        if f.ndim != 1 or f.size < 2 or f.shape != v.shape:
            raise ValueError("a PSD needs at least two breakpoints of frequency and level")
        if np.any(f <= 0) or np.any(np.diff(f) <= 0):
            raise ValueError("PSD frequencies must be positive and increasing")
        if np.any(v <= 0) or not np.all(np.isfinite(v)):
            raise ValueError("PSD levels must be positive and finite")
        if any(s < 0 for s in self.axis_scale):
            raise ValueError("PSD axis scales must not be negative")

    def __call__(self, f: ArrayLike) -> FloatArray:
        """PSD in (m/s^2)^2/Hz, shape (nf, 3)."""
        f = np.asarray(f, dtype=float)
        lf = np.log(np.maximum(f, 1e-300))
        bf = np.log(np.asarray(self.frequency_hz))
        bv = np.log(np.asarray(self.level_g2_per_hz))
        level = np.exp(np.interp(lf, bf, bv)) * units.G0**2
        inside = (f >= self.frequency_hz[0]) & (f <= self.frequency_hz[-1])
        return np.where(inside, level, 0.0)[:, None] * np.asarray(self.axis_scale)

    def rms_g(self) -> FloatArray:
        """RMS acceleration per axis, g, from the breakpoints (trapezoid on a fine grid)."""
        f = np.geomspace(self.frequency_hz[0], self.frequency_hz[-1], 20001)
        return np.sqrt(np.trapezoid(self(f), f, axis=0)) / units.G0


SPLINE_DEGREE: Final = 5
NOISE_BLOCK: Final = (1 << 16) - (1 << 12)
"""Spline coefficients generated from one noise block: with the default 4096-tap
filter one 65536-point FFT per block, 94% of it new output."""
_CACHED_BLOCKS: Final = 16


@dataclass(frozen=True)
class PhaseLevel:
    """When a random-vibration process is on: its gain over time (smooth on and off)."""

    windows: tuple[tuple[float, float], ...]
    """``(start, end)`` times, s, at which the process is fully on."""
    ramp: float = 2.0
    """Crossfade time, s: the gain rises and falls over this span around each window."""

    def gain(self, t: FloatArray) -> FloatArray:
        """Amplitude gain in ``[0, 1]``; power gains of crossfading windows sum to one."""
        g2 = np.zeros_like(t)
        if t.size == 0:
            return g2
        lo, hi = float(t.min()), float(t.max())
        half = 0.5 * self.ramp
        for a, b in self.windows:
            if hi < a - half or lo > b + half:
                continue  # the window does not reach these times
            if lo >= a + half and hi <= b - half:
                return np.ones_like(t)
            up = _smooth01((t - a) / self.ramp + 0.5)
            down = 1.0 - _smooth01((t - b) / self.ramp + 0.5)
            g2 = np.maximum(g2, up * down)
        return np.sqrt(g2)

    def constant_gain(self, lo: float, hi: float) -> float | None:
        """The gain over ``[lo, hi]`` when it is the same throughout (0 or 1), else None."""
        half = 0.5 * self.ramp
        reached = False
        for a, b in self.windows:
            if lo >= a + half and hi <= b - half:
                return 1.0
            reached = reached or not (hi < a - half or lo > b + half)
        return None if reached else 0.0


def _smooth01(x: FloatArray) -> FloatArray:
    x = np.clip(x, 0.0, 1.0)
    return x**4 * (35 - 84 * x + 70 * x**2 - 20 * x**3)


@dataclass(frozen=True)
class RandomVibration:
    """Broadband random vibration through an isolator, one process per flight phase.

    Parameters
    ----------
    psds : sequence of AccelerationPsd
        Base-acceleration PSD of each process.
    levels : sequence of PhaseLevel
        When each process is on.
    isolator : Isolator
    seed : numpy.random.SeedSequence
        Root of the noise blocks.
    knot_rate_hz : float
        Rate of the spline coefficients; at least four times the top PSD frequency.
    filter_taps : int
        Length of the shaping filter (samples at ``knot_rate_hz``).
    """

    psds: tuple[AccelerationPsd, ...]
    levels: tuple[PhaseLevel, ...]
    isolator: Isolator
    seed: np.random.SeedSequence
    knot_rate_hz: float = 8000.0
    filter_taps: int = 4096
    _filters: tuple[tuple[FloatArray, FloatArray], ...] = field(init=False, repr=False)
    _cache: dict[tuple[int, int], FloatArray] = field(
        init=False, repr=False, compare=False, default_factory=dict
    )
    _last_span: list[tuple[int, FloatArray]] = field(
        init=False, repr=False, compare=False, default_factory=list
    )
    _last_noise: dict[int, tuple[int, FloatArray]] = field(
        init=False, repr=False, compare=False, default_factory=dict
    )

    def __post_init__(self) -> None:
        if len(self.psds) != len(self.levels):
            raise ValueError("one level schedule per PSD")
        top = max(p.frequency_hz[-1] for p in self.psds)
        if self.knot_rate_hz < 4 * top:
            raise ValueError(
                f"knot rate {self.knot_rate_hz} Hz is below four times the top PSD "
                f"frequency {top} Hz"
            )
        object.__setattr__(self, "_filters", tuple(self._design(p) for p in self.psds))

    @property
    def _nfft(self) -> int:
        return 1 << int(np.ceil(np.log2(NOISE_BLOCK + self.filter_taps)))

    def _design(self, psd: AccelerationPsd) -> tuple[FloatArray, FloatArray]:
        """The shaping filter's response on the FFT grid: real and imaginary parts, (6, 3, F)."""
        fs = self.knot_rate_hz
        L = self.filter_taps
        f = np.fft.rfftfreq(L, 1.0 / fs)
        H = np.zeros((f.size, 6, 3), dtype=complex)
        pos = f > 0
        spline = np.sinc(f[pos] / fs) ** (SPLINE_DEGREE + 1)
        # unit-variance white noise at rate fs has one-sided PSD 2 / fs
        amp = np.sqrt(psd(f[pos]) * fs / 2.0) / spline[:, None]
        H[pos] = self.isolator.response(f[pos]) * amp[:, None, :]
        # linear-phase FIR of L taps: centre the impulse response and window it
        h = np.fft.irfft(H, n=L, axis=0)
        h = np.roll(h, L // 2, axis=0) * np.hanning(L)[:, None, None]
        H = np.fft.rfft(h, n=self._nfft, axis=0).transpose(1, 2, 0)
        return np.ascontiguousarray(H.real), np.ascontiguousarray(H.imag)

    def _draw_noise(self, process: int, block: int, out: FloatArray) -> None:
        """Fill ``out`` (3, NOISE_BLOCK) with the block's noise, by axis.

        The numbers are those of ``standard_normal((NOISE_BLOCK, 3))`` from the
        block's generator, drawn compiled straight into the transform's layout.
        """
        from flexobs.datasets import _kernels

        # spawn keys are non-negative: interleave the blocks before t = 0
        index = 2 * block if block >= 0 else -2 * block - 1
        ss = np.random.SeedSequence(
            self.seed.entropy, spawn_key=(*self.seed.spawn_key, process, index)
        )
        _kernels.standard_normal_by_axis(np.random.default_rng(ss), out)

    def _history(self, process: int, block: int) -> FloatArray:
        """The last ``filter_taps - 1`` noise values of a block by axis, (3, taps - 1)."""
        # each block's tail is kept when it is drawn: the next block starts from it
        last = self._last_noise.get(process)
        if last is not None and last[0] == block:
            return last[1]
        noise = np.empty((3, NOISE_BLOCK))
        self._draw_noise(process, block, noise)
        return noise[:, NOISE_BLOCK - (self.filter_taps - 1) :]

    def _coefficients(self, process: int, block: int) -> FloatArray:
        """Spline coefficients of one block, (6, NOISE_BLOCK): exact linear convolution.

        A block is made together with the next one (a simulation asks for them
        in turn, and the transform of six rows costs little more than that of
        three); the last few are kept, as a simulation asks for the same span
        for its increments, its truth and its aiding in turn.
        """
        cache: dict[tuple[int, int], FloatArray] = self._cache
        key = (process, block)
        if key not in cache:
            blocks = [block] if (process, block + 1) in cache else [block, block + 1]
            for b, out in zip(blocks, self._convolve(process, blocks), strict=True):
                if len(cache) >= _CACHED_BLOCKS:
                    cache.pop(next(iter(cache)))
                cache[(process, b)] = out
        return cache[key]

    def _convolve(self, process: int, blocks: list[int]) -> list[FloatArray]:
        """Coefficients of consecutive blocks, one (6, NOISE_BLOCK) array each."""
        from flexobs.datasets import _kernels

        L, n = self.filter_taps, self._nfft
        x = np.empty((3 * len(blocks), n))
        for i, b in enumerate(blocks):
            rows = x[3 * i : 3 * i + 3]
            rows[:, : L - 1] = self._history(process, b - 1)
            self._draw_noise(process, b, rows[:, L - 1 : L - 1 + NOISE_BLOCK])
            rows[:, L - 1 + NOISE_BLOCK :] = 0.0
            self._last_noise[process] = (b, rows[:, NOISE_BLOCK : NOISE_BLOCK + L - 1].copy())
        X = scipy.fft.rfft(x, axis=1)
        Y = np.empty((6 * len(blocks), X.shape[1]), dtype=complex)
        H_re, H_im = self._filters[process]
        _kernels.shape_kernel(H_re, H_im, X.view(np.float64), Y.view(np.float64))
        y = scipy.fft.irfft(Y, n=n, axis=1)
        return [y[6 * i : 6 * i + 6, L - 1 : L - 1 + NOISE_BLOCK] for i in range(len(blocks))]

    def spline_coefficients(self, t_min: float, t_max: float) -> tuple[int, FloatArray]:
        """Coefficients covering ``[t_min, t_max]``: first global index and (6, m) values.

        Coefficient ``j`` drives ``[j dt, (j + 6) dt)`` (``dt`` the knot spacing)
        and is centred at ``(j + 3) dt``; rows are ``dp`` then ``dphi``.
        """
        dt = 1.0 / self.knot_rate_hz
        k = SPLINE_DEGREE
        # one coefficient of margin each side: t / dt may round across a knot
        j0 = int(np.floor(t_min / dt)) - k - 1
        j1 = int(np.floor(t_max / dt)) + 1
        last = self._last_span
        if last:
            # the span asked for last: a simulation asks for one chunk's span three times
            c0, c = last[0]
            if c0 <= j0 and j1 < c0 + c.shape[1]:
                return j0, c[:, j0 - c0 : j1 + 1 - c0]
        centre0 = 0.5 * (k + 1)
        lo, hi = (float(j0) + centre0) * dt, (float(j1) + centre0) * dt
        gains: list[tuple[int, FloatArray | None]] = []
        for p, level in enumerate(self.levels):
            constant = level.constant_gain(lo, hi)
            if constant == 1.0:
                gains.append((p, None))
            elif constant is None:
                g = level.gain((np.arange(j0, j1 + 1, dtype=float) + centre0) * dt)
                if np.any(g):
                    gains.append((p, g))
        if len(gains) == 1 and gains[0][1] is None:
            # one process fully on: its coefficients as they are
            coef = np.empty((6, j1 - j0 + 1))
            self._copy_span(gains[0][0], j0, j1, coef, None, add=False)
        else:
            coef = np.zeros((6, j1 - j0 + 1))
            for p, gain in gains:
                self._copy_span(p, j0, j1, coef, gain, add=True)
        self._last_span[:] = [(j0, coef)]
        return j0, coef

    def _copy_span(
        self, process: int, j0: int, j1: int, out: FloatArray, gain: FloatArray | None, add: bool
    ) -> None:
        """Coefficients ``j0 .. j1`` of one process, times ``gain``, into ``out`` (6, m)."""
        for b in range(j0 // NOISE_BLOCK, j1 // NOISE_BLOCK + 1):
            lo = b * NOISE_BLOCK
            a, z = max(lo, j0), min(lo + NOISE_BLOCK, j1 + 1)
            if gain is not None and not np.any(gain[a - j0 : z - j0]):
                continue
            part = self._coefficients(process, b)[:, a - lo : z - lo]
            if gain is not None:
                part = gain[a - j0 : z - j0] * part
            if add:
                out[:, a - j0 : z - j0] += part
            else:
                out[:, a - j0 : z - j0] = part

    def motion(self, t: FloatArray) -> BlockMotion:
        if t.size == 0:
            return BlockMotion.zeros(0)
        from flexobs.datasets import _kernels

        j0, coef = self.spline_coefficients(float(t.min()), float(t.max()))
        out = np.empty((t.shape[0], 3, 6))
        _kernels.spline_kernel(
            np.ascontiguousarray(t, dtype=float),
            1.0 / self.knot_rate_hz,
            j0,
            coef,
            _kernels.BASIS,
            out,
        )
        v, d1, d2 = out[:, 0], out[:, 1], out[:, 2]
        return BlockMotion(v[:, :3], d1[:, :3], d2[:, :3], v[:, 3:], d1[:, 3:])
