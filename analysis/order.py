"""Order-domain processing (paper §4.6–4.7): angular resampling, synchronous averages at the
revolution and at the cage period, notch filtering of fixed-frequency resonances, fault-order
search and the Welch PSD of the complex orbit.

Order = events per revolution of the reference (θ0, or one sensor). An order-domain signal has a
whole number of samples per revolution and a whole number of revolutions, so the synchronous
average over revolutions is a reshape.
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy import fft as sfft
from scipy.interpolate import CubicSpline

from orbitrig.analysis import kernels
from orbitrig.analysis.errors import FaultOrderError, SignalError
from orbitrig.analysis.orbit import resample_signal
from orbitrig.analysis.splines import UniformSpline


@dataclass
class OrderSignal:
    """A signal on a uniform angle grid: ``theta`` (rad, increasing), ``values`` (real or
    complex, same length), ``samples_per_rev``; ``t`` (s) is the time of each grid point;
    ``direction`` is +1 or −1 (sign of the reference's rotation)."""

    theta: np.ndarray
    values: np.ndarray
    samples_per_rev: int
    t: np.ndarray
    direction: int = 1

    @property
    def n_revs(self) -> int:
        """Whole revolutions held."""
        return self.values.shape[0] // self.samples_per_rev

    def with_values(self, values: np.ndarray) -> OrderSignal:
        """Same grid, other values."""
        return OrderSignal(self.theta, values, self.samples_per_rev, self.t, self.direction)


@dataclass
class AngleGrid:
    """Uniform steps of a reference angle: ``theta`` (rad, signed as the reference turns),
    ``t`` (s) the instant of each step, ``samples_per_rev``, ``direction`` (+1/−1)."""

    theta: np.ndarray
    t: np.ndarray
    samples_per_rev: int
    direction: int

    @property
    def n_revs(self) -> int:
        """Whole revolutions held."""
        return self.theta.size // self.samples_per_rev


def angle_grid(t_ref: np.ndarray, theta_ref: np.ndarray, samples_per_rev: int,
               span_s: tuple[float, float] | None = None, theta_start: float | None = None,
               name: str = "reference") -> AngleGrid:
    """Uniform angle grid of a monotone reference θ(t) (either direction) and the instant of
    each step (cubic spline of time against angle).

    ``span_s``: restrict to this time span (s) (e.g. where a signal exists too); the grid starts
    at ``theta_start`` or a whole number of turns after it (default: at the span's start) and
    holds whole revolutions of ``samples_per_rev`` samples."""
    t_ref = np.ascontiguousarray(t_ref, dtype=float)
    th = np.ascontiguousarray(theta_ref, dtype=float)
    if samples_per_rev < 4:
        raise SignalError(f"samples_per_rev must be >= 4, got {samples_per_rev}")
    d = np.diff(th)
    direction = 1 if d.sum() >= 0 else -1
    if direction < 0:
        th = -th
    if not np.all(d * direction > 0):
        i = int(np.flatnonzero(d * direction <= 0)[0])
        raise SignalError(f"{name}: the reference angle is not monotone (it turns back at "
                          f"t = {t_ref[i + 1]:.6f} s); the shaft must keep turning one way")
    lo, hi = float(t_ref[0]), float(t_ref[-1])
    if span_s is not None:
        lo, hi = max(lo, span_s[0]), min(hi, span_s[1])
    if not hi > lo:
        raise SignalError(f"{name}: does not overlap the reference angle in time")
    th_lo = float(np.interp(lo, t_ref, th))
    th_hi = float(np.interp(hi, t_ref, th))
    if theta_start is None:
        start = th_lo
    else:
        # keep the given origin's revolution phase: start a whole number of turns after it
        start = float(theta_start) * direction
        if start < th_lo:
            start += math.ceil((th_lo - start) / (2 * np.pi) - 1e-12) * 2 * np.pi
    n_revs = int(math.floor((th_hi - start) / (2 * np.pi) * (1 - 1e-12)))
    if n_revs < 1:
        raise SignalError(f"{name}: less than one whole revolution "
                          f"({(th_hi - start) / 2 / np.pi:.2f}); record longer")
    grid = start + np.arange(n_revs * samples_per_rev) * (2 * np.pi / samples_per_rev)
    t_grid = np.clip(_invert(t_ref, th, grid), lo, hi)
    return AngleGrid(theta=grid * direction, t=t_grid, samples_per_rev=samples_per_rev,
                     direction=direction)


def _invert(t_ref: np.ndarray, th: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Instants where the increasing θ(t) (samples ``th`` at ``t_ref``) reaches ``targets``.

    On a uniform time base: linear inversion, then two Newton steps on the interpolating cubic
    spline of θ(t) (the spline's own accuracy, a fraction of the cost of building a spline of
    t(θ)); otherwise a cubic spline of t against θ."""
    dt = (t_ref[-1] - t_ref[0]) / (t_ref.size - 1)
    if t_ref.size < 8 or not kernels.step_check(t_ref)[1] <= 1e-6 * dt:
        return CubicSpline(th, t_ref)(targets)
    return UniformSpline(th).invert(t_ref[0], dt, targets, np.interp(targets, th, t_ref), 2)


def resample_on(grid: AngleGrid, t: np.ndarray, values: np.ndarray, method: str = "cubic",
                name: str = "signal") -> OrderSignal:
    """``values`` (sampled at ``t``, s) at the instants of an angle grid."""
    t = np.asarray(t, dtype=float)
    if grid.t[0] < t[0] - 1e-9 or grid.t[-1] > t[-1] + 1e-9:
        raise SignalError(f"{name}: spans {t[0]:.3f}-{t[-1]:.3f} s, the angle grid "
                          f"{grid.t[0]:.3f}-{grid.t[-1]:.3f} s; build the grid over its span")
    v = np.asarray(values)
    out = resample_signal(t, v if np.iscomplexobj(v) else v.astype(float), grid.t, method, name)
    return OrderSignal(theta=grid.theta, values=out, samples_per_rev=grid.samples_per_rev,
                       t=grid.t, direction=grid.direction)


def angular_resample(t: np.ndarray, values: np.ndarray, t_ref: np.ndarray,
                     theta_ref: np.ndarray, samples_per_rev: int, method: str = "cubic",
                     theta_start: float | None = None, name: str = "signal") -> OrderSignal:
    """Resample ``values`` (sampled at ``t``, s) at uniform steps of the reference angle
    ``theta_ref`` (rad, monotone either way) sampled at ``t_ref`` (s): :func:`angle_grid` over
    the span both cover, then :func:`resample_on`. ``values`` may be real, complex, (N,) or
    (N, C); ``method``: cubic, pchip or linear."""
    t = np.asarray(t, dtype=float)
    g = angle_grid(t_ref, theta_ref, samples_per_rev, (float(t[0]), float(t[-1])), theta_start,
                   name)
    return resample_on(g, t, values, method, name)


def synchronous_average(values: np.ndarray, samples_per_rev: int) -> tuple[np.ndarray, np.ndarray]:
    """Average over revolutions (the revolution-periodic part) and the residual.

    ``values``: whole revolutions of ``samples_per_rev`` samples. Returns the pattern of one
    revolution (samples_per_rev,) and ``values`` minus the pattern repeated."""
    v = np.asarray(values)
    n = v.shape[0] // samples_per_rev
    if n < 1 or n * samples_per_rev != v.shape[0]:
        raise SignalError(f"synchronous average needs whole revolutions of {samples_per_rev} "
                          f"samples, got {v.shape[0]} samples")
    whole = v.reshape(n, samples_per_rev, *v.shape[1:])
    pattern = whole.mean(axis=0)
    return pattern, (whole - pattern).reshape(v.shape)


@dataclass
class PeriodicAverage:
    """Synchronous average at a period that is not a whole number of samples.

    ``pattern``: one period resampled on ``samples_per_period`` points (phase 0 to 1, end
    excluded); ``n_periods`` averaged; ``period_samples``: the period in original samples
    (float); ``on_grid``: the pattern repeated on the original samples (computed when first
    asked for)."""

    pattern: np.ndarray
    n_periods: int
    period_samples: float
    samples_per_period: int
    n_samples: int
    _on_grid: np.ndarray | None = field(default=None, repr=False)

    @property
    def on_grid(self) -> np.ndarray:
        """The average repeated over the original samples (periodic cubic spline of the
        pattern at each sample's phase)."""
        if self._on_grid is None:
            m = self.samples_per_period
            closed = np.concatenate([self.pattern, self.pattern[:1]], axis=0)
            periodic = CubicSpline(np.arange(m + 1, dtype=float), closed, axis=0,
                                   bc_type="periodic")
            idx = np.arange(self.n_samples, dtype=float)
            self._on_grid = periodic(np.mod(idx / self.period_samples, 1.0) * m)
        return self._on_grid


def periodic_average(values: np.ndarray, period_samples: float,
                     samples_per_period: int | None = None) -> PeriodicAverage:
    """Synchronous average of a uniformly sampled signal at a period of ``period_samples``
    samples (any positive real): the signal is resampled (cubic spline) on an integer number of
    points per period and averaged over the whole periods."""
    v = np.asarray(values)
    if not period_samples >= 4:
        raise SignalError(f"period must span at least 4 samples, got {period_samples:.3f}")
    n_per = int(math.floor(v.shape[0] / period_samples * (1 - 1e-12)))
    if n_per < 1:
        raise SignalError(f"signal ({v.shape[0]} samples) is shorter than one period "
                          f"({period_samples:.1f} samples); record longer")
    m = samples_per_period or int(math.ceil(period_samples))
    if v.shape[0] < 4:
        raise SignalError(f"periodic average: needs at least 4 samples, got {v.shape[0]}")
    pattern = UniformSpline(v).period_mean(period_samples / m, n_per, m)
    return PeriodicAverage(pattern=pattern, n_periods=n_per, period_samples=float(period_samples),
                           samples_per_period=m, n_samples=int(v.shape[0]))


def _fft_filter(values: np.ndarray, fs_hz: float, gain: Callable[[np.ndarray], np.ndarray],
                keep: int | None = None) -> np.ndarray:
    """Zero-phase filtering by FFT: the straight line through the end samples is removed
    first (so the circular FFT sees no jump at the ends) and added back; ``gain(f)`` multiplies
    the spectrum (f in Hz, signed; it must be even in f: a real signal is filtered through its
    real FFT, which holds f >= 0 only); with ``keep``, only the ``keep`` lowest-frequency bins
    are kept (the gain is evaluated on those only) and transformed back, i.e. the result is
    decimated to ``keep`` samples over the same span."""
    v = np.asarray(values)
    return _filter_flat(_without_line(v), v[0], v[-1], fs_hz, gain, keep,
                        real=not np.iscomplexobj(v))


def _filter_flat(flat: np.ndarray, first, last, fs_hz: float,
                 gain: Callable[[np.ndarray], np.ndarray], keep: int | None,
                 real: bool) -> np.ndarray:
    """:func:`_fft_filter` of the signal whose line-free part is ``flat`` (overwritten) and
    whose end samples are ``first`` and ``last``."""
    n = flat.shape[0]
    if keep is None:
        if real:
            spec = sfft.rfft(flat, axis=0, overwrite_x=True)
            spec *= gain(sfft.rfftfreq(n, d=1.0 / fs_hz))
            out = sfft.irfft(spec, n, axis=0, overwrite_x=True)
        else:
            spec = sfft.fft(flat, axis=0, overwrite_x=True)
            spec *= gain(sfft.fftfreq(n, d=1.0 / fs_hz))
            out = sfft.ifft(spec, axis=0, overwrite_x=True)
        return _add_line(out, first, last, 1, n - 1)
    half = keep // 2
    lo = half + 1                       # bins 0..half
    hi = half - (keep % 2 == 0)         # bins −hi..−1
    if real:
        cut = sfft.rfft(flat, axis=0, overwrite_x=True)[:lo]
        cut *= gain(np.arange(lo) * (fs_hz / n))
        # the Nyquist bin of an even ``keep`` counts once, as in the complex transform
        out = sfft.irfft(cut, keep, axis=0, overwrite_x=True) * (keep / n)
    else:
        cut = _low_bins(flat, lo, hi)
        cut *= gain(np.concatenate([np.arange(lo), np.arange(-hi, 0)]) * (fs_hz / n))
        out = sfft.ifft(cut, axis=0, overwrite_x=True)
        out *= keep / n
    # the line at the decimated instants t0 + j·n/(keep·fs), j = 0..keep−1
    return _add_line(out, first, last, n, keep * (n - 1))


#: a transform this long (or longer) is split in two halves transformed on two threads
SPLIT_FFT_MIN = 1 << 17


def _split_fft(n: int) -> bool:
    """Whether an n-point transform is done as two halves on two threads (see
    :func:`_low_bins_xy`): not where the process may use one CPU only, nor where
    ``OMP_NUM_THREADS=1`` asks numerical libraries for one thread (Dask campaign workers, whose
    parallelism is the workers themselves)."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:          # no affinity call on this platform
        cpus = os.cpu_count() or 1
    return (n % 2 == 0 and n >= SPLIT_FFT_MIN and cpus >= 2
            and os.environ.get("OMP_NUM_THREADS", "").strip() != "1")


def _low_bins(flat: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """Bins 0..lo−1 and −hi..−1 of the DFT of ``flat`` (overwritten), in that order."""
    n = flat.shape[0]
    spec = sfft.fft(flat, axis=0, overwrite_x=True)
    return np.concatenate([spec[:lo], spec[n - hi:]], axis=0) if hi else spec[:lo].copy()


def _low_bins_xy(x: np.ndarray, y: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """:func:`_low_bins` of x + iy less the line through its end samples (x, y real, (N,)).

    A long signal of even length on a machine with two or more CPUs: the DFTs of its even
    and odd samples run on two threads and only the bins wanted are joined (the last radix-2
    step for those bins; measured on the bench's 500 000 probe samples, 2 CPUs: 5.8 ms against
    10.8 ms for one transform, for the same CPU time)."""
    n = x.size
    if _split_fft(n) and lo <= n // 2 and hi < n // 2:
        halves = np.empty((2, n // 2), dtype=np.complex128)
        kernels.xy_sub_line_halves(x, y, halves)
        halves = sfft.fft(halves, axis=-1, workers=2, overwrite_x=True)
        cut = np.empty(lo + hi, dtype=np.complex128)
        kernels.join_halves(halves[0], halves[1], n, lo, hi, cut)
        return cut
    flat = np.empty(n, dtype=np.complex128)
    kernels.xy_sub_line(x, y, flat)
    return _low_bins(flat, lo, hi)


def _without_line(v: np.ndarray) -> np.ndarray:
    """``v`` minus the straight line through its end samples (a new array; along axis 0)."""
    n = v.shape[0]
    if v.ndim == 1 and v.dtype in (np.float64, np.complex128):
        out = np.empty_like(v)
        kernels.sub_line(v, out)
        return out
    ramp = np.arange(n) / (n - 1)
    if v.ndim > 1:
        ramp = ramp.reshape((n,) + (1,) * (v.ndim - 1))
    return v - (v[0] + (v[-1] - v[0]) * ramp)


def _add_line(out: np.ndarray, first, last, num: int, den: int) -> np.ndarray:
    """``out`` plus the line first + (last − first)·j·num/den at its samples j (along axis
    0), in place."""
    if out.ndim == 1 and out.dtype in (np.float64, np.complex128):
        kernels.add_line(out, out.dtype.type(first), out.dtype.type(last), num, den)
        return out
    r = np.arange(out.shape[0]) * num / den
    out += first + (last - first) * r.reshape((r.size,) + (1,) * (out.ndim - 1))
    return out


#: relative width of the raised-cosine edges of the FFT filters (fraction of the band width,
#: at least one bin), which keeps their impulse response short
EDGE_FRACTION = 0.1


def notch(values: np.ndarray, fs_hz: float, bands_hz: Sequence[tuple[float, float]]) -> np.ndarray:
    """Remove fixed-frequency bands (Hz) from a uniformly sampled signal (rate ``fs_hz``):
    zero-phase band-stop by FFT, gain 0 inside each band with raised-cosine edges of
    :data:`EDGE_FRACTION` of its width outside it (positive and negative frequencies alike).

    Applied in the time domain, before angular resampling, because a structural resonance sits
    at a fixed frequency whatever the speed (paper §4.7, Fig. 19)."""
    _check_bands(fs_hz, bands_hz)
    v = np.asarray(values)
    if not bands_hz:
        return v.copy()
    gain = _notch_gain(bands_hz, fs_hz / v.shape[0])
    return _fft_filter(v, fs_hz, (lambda f: gain(f)[:, None]) if v.ndim > 1 else gain)


def _check_bands(fs_hz: float, bands_hz: Sequence[tuple[float, float]]) -> None:
    nyq = fs_hz / 2
    for lo, hi in bands_hz:
        if not 0 < lo < hi < nyq:
            raise SignalError(f"notch band {lo:g}-{hi:g} Hz must lie inside 0-{nyq:g} Hz "
                              f"(the Nyquist frequency of this {fs_hz:g} Hz signal)")


def _notch_gain(bands_hz: Sequence[tuple[float, float]],
                df: float) -> Callable[[np.ndarray], np.ndarray]:
    """Gain of :func:`notch` at frequencies f (Hz) for bins ``df`` apart."""
    def gain(f: np.ndarray) -> np.ndarray:
        g = np.ones(f.size)
        f = np.ascontiguousarray(f, dtype=np.float64)
        for lo, hi in bands_hz:
            kernels.notch_gain(f, float(lo), float(hi), max(EDGE_FRACTION * (hi - lo), df), g)
        return g
    return gain


@dataclass
class BandLimited:
    """:func:`anti_alias_xy`'s result: instants ``t`` (s) and ``values``, and what they were
    made of: ``values`` = the inverse DFT of ``spectrum`` plus the line ``first`` + (``last``
    − ``first``)·j·num/den at sample j (None when the signal was left as it was)."""

    t: np.ndarray
    values: np.ndarray
    spectrum: np.ndarray | None = field(default=None, repr=False)
    line: tuple[complex, complex, int, int] | None = None

    def notch(self, fs_hz: float, bands_hz: Sequence[tuple[float, float]]) -> np.ndarray:
        """:func:`notch` of ``values`` (rate ``fs_hz``), from the spectrum already at hand.

        The notch transforms ``values`` minus the line through its end samples; that is the
        spectrum held plus the DFT of the difference of the two lines (a + b·j, in closed
        form), so one inverse transform of what the bands remove is all it takes:
        notch(v) = v − IDFT((1 − gain)·DFT(v − line))."""
        _check_bands(fs_hz, bands_hz)
        v = self.values
        if not bands_hz:
            return v.copy()
        if self.spectrum is None:
            return notch(v, fs_hz, bands_hz)
        k = v.size
        g = _notch_gain(bands_hz, fs_hz / k)(sfft.fftfreq(k, d=1.0 / fs_hz))
        idx = np.flatnonzero(g != 1.0)
        first, last, num, den = self.line
        a = first - v[0]
        b = (last - first) * num / den - (v[-1] - v[0]) / (k - 1)
        # DFT of a + b·j over j = 0..k−1: bin 0 a·k + b·k(k−1)/2, bin q b·k/(ωᵠ − 1), ω = e^(−2πi/k)
        line = np.empty(idx.size, dtype=np.complex128)
        dc = idx == 0
        line[~dc] = b * k / (np.exp(-2j * np.pi * idx[~dc] / k) - 1.0)
        line[dc] = a * k + b * k * (k - 1) / 2
        removed = np.zeros(k, dtype=np.complex128)
        removed[idx] = (1.0 - g[idx]) * (self.spectrum[idx] + line)
        return v - sfft.ifft(removed, overwrite_x=True)


def anti_alias(t: np.ndarray, values: np.ndarray, cutoff_hz: float) -> tuple[np.ndarray,
                                                                              np.ndarray]:
    """Band-limit a uniformly sampled signal to ``cutoff_hz`` and decimate it, before angular
    resampling, so content above the angle grid's Nyquist order does not fold into the orders
    of interest. By FFT (zero phase, flat to 0.9·cutoff, raised-cosine to zero at the cutoff);
    the output keeps 2.5 samples per cutoff period. Returns the new times (s) and values;
    unchanged when the signal is already that slow."""
    t = np.asarray(t, dtype=float)
    v = np.asarray(values)
    keep, fs = _decimation(t, cutoff_hz)
    if keep is None:
        return t, v
    out = _fft_filter(v, fs, _anti_alias_gain(cutoff_hz), keep)
    return _decimated_times(t, keep, fs), out


def anti_alias_xy(t: np.ndarray, x: np.ndarray, y: np.ndarray, cutoff_hz: float) -> BandLimited:
    """:func:`anti_alias` of x + iy (x, y real, (N,), e.g. a probe orbit in m), without building
    x + iy first; the result keeps its spectrum for a later :meth:`BandLimited.notch`."""
    t = np.asarray(t, dtype=float)
    x = np.ascontiguousarray(x, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    keep, fs = _decimation(t, cutoff_hz)
    if keep is None:
        return BandLimited(t, x + 1j * y)
    n = x.size
    first, last = complex(x[0], y[0]), complex(x[-1], y[-1])
    half = keep // 2
    lo, hi = half + 1, half - (keep % 2 == 0)
    cut = _low_bins_xy(x, y, lo, hi)
    cut *= _anti_alias_gain(cutoff_hz)(
        np.concatenate([np.arange(lo), np.arange(-hi, 0)]) * (fs / n))
    cut *= keep / n                     # the DFT of the decimated signal less its line
    out = _add_line(sfft.ifft(cut), first, last, n, keep * (n - 1))
    return BandLimited(_decimated_times(t, keep, fs), out, cut, (first, last, n, keep * (n - 1)))


def _decimation(t: np.ndarray, cutoff_hz: float) -> tuple[int | None, float]:
    """Samples kept by :func:`anti_alias` (None: leave the signal as it is) and the rate (Hz)."""
    n = t.size
    fs = (n - 1) / float(t[-1] - t[0])
    keep = int(math.ceil(2.5 * cutoff_hz * n / fs))
    if keep >= n or keep < 8:
        return None, fs
    return sfft.next_fast_len(keep), fs


def _anti_alias_gain(cutoff_hz: float) -> Callable[[np.ndarray], np.ndarray]:
    """Gain of :func:`anti_alias`: flat to 0.9·cutoff, raised cosine to zero at the cutoff."""
    def gain(f: np.ndarray) -> np.ndarray:
        g = np.empty(f.size)
        kernels.raised_cosine_lowpass(np.ascontiguousarray(f, dtype=np.float64),
                                      0.9 * cutoff_hz, 0.1 * cutoff_hz, g)
        return g
    return gain


def _decimated_times(t: np.ndarray, keep: int, fs: float) -> np.ndarray:
    """Instants (s) of :func:`anti_alias`'s ``keep`` output samples over the span of ``t``."""
    n = t.size
    return t[0] + np.arange(keep) * (n / keep) / fs


def lowpass_orders(values: np.ndarray, samples_per_rev: int, max_order: float) -> np.ndarray:
    """Ideal (FFT) band limit of an order-domain signal to |order| ≤ ``max_order``."""
    v = np.asarray(values)
    n = v.shape[0]
    if not np.iscomplexobj(v):
        spec = sfft.rfft(v, axis=0)
        spec[sfft.rfftfreq(n, d=1.0 / samples_per_rev) > max_order] = 0
        return sfft.irfft(spec, n, axis=0, overwrite_x=True)
    return _lowpass_dft(sfft.fft(v, axis=0), samples_per_rev, max_order)


def _lowpass_dft(spec: np.ndarray, samples_per_rev: int, max_order: float) -> np.ndarray:
    """:func:`lowpass_orders` of the complex signal whose DFT (along axis 0) is ``spec``
    (overwritten)."""
    n = spec.shape[0]
    # the bins above the band form one run in the FFT's order (positive orders rise to the
    # Nyquist order, then the negative ones rise from −Nyquist): zero that run
    f = sfft.fftfreq(n, d=1.0 / samples_per_rev)
    out_of_band = np.flatnonzero(np.abs(f) > max_order)
    if out_of_band.size:
        spec[out_of_band[0]:out_of_band[-1] + 1] = 0
    return sfft.ifft(spec, axis=0, overwrite_x=True)


# -- fault order ------------------------------------------------------------------------------
#: a fault peak "stands out" when its power is this many times the median of its search band
#: (averaged over harmonics); noise alone reaches 2–6 (measured on synthetic noise, 10 harmonics)
DETECT_RATIO = 10.0


@dataclass
class FaultOrderEstimate:
    """Result of the fault-order search (orders = events per revolution).

    ``estimated`` f̂0; ``theoretical`` f0; ``method`` "comb" (all harmonics at once) or
    "harmonic" (the paper's f̂0 = f̂_k/k); ``harmonics`` used; ``per_harmonic`` rows of
    (k, f̂_k/k, prominence = peak/median power in the search band); ``peak_ratio``: the
    peak's power over the median power of its search band, averaged over the harmonics used
    (≈ 1–5 on noise alone)."""

    theoretical: float
    estimated: float
    search_halfwidth: float
    method: str
    harmonics: tuple[int, ...]
    per_harmonic: list[tuple[int, float, float]] = field(default_factory=list)
    resolution: float = 0.0
    peak_ratio: float = 0.0

    @property
    def detected(self) -> bool:
        """Whether a fault peak stands out (``peak_ratio`` ≥ :data:`DETECT_RATIO`)."""
        return self.peak_ratio >= DETECT_RATIO

    @property
    def slip(self) -> float:
        """Relative shortfall of the estimate from theory: 1 − f̂0/f0."""
        return 1.0 - self.estimated / self.theoretical


def _spectrum(values: np.ndarray, samples_per_rev: int, pad: int, max_order: float,
              dft: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Power spectrum of the Hann-windowed signal on a grid ``pad`` times finer than the DFT's,
    over |order| ≤ ``max_order`` only: the windowed signal's DFT is cut to that band, brought
    back to a short time signal and zero-padded (the same interpolation as padding the whole
    record, at a fraction of the cost).

    The window is the periodic Hann, ½ − ½cos(2πt/n): its DFT has three taps, so the windowed
    signal's DFT is taken from the signal's own (``dft``, computed here when not given; the
    band limit of :func:`lowpass_orders` shares it) as X_k/2 − (X_(k−1) + X_(k+1))/4, the
    mean removed from X_0."""
    v = np.asarray(values)
    n = v.shape[0]
    n_revs = n / samples_per_rev
    if dft is None:
        dft = sfft.fft(v)
    j = min(int(math.ceil(max_order * n_revs)) + 4, (n - 1) // 2)
    m = sfft.next_fast_len(2 * j + 1)
    # bins −j−1..j+1 of the DFT of v − mean(v), then W_k = ½X_k − ¼(X_(k−1) + X_(k+1))
    x = np.concatenate([dft[n - j - 1:], dft[:j + 2]])
    x[j + 1] -= np.sum(v)
    w = 0.5 * x[1:-1] - 0.25 * (x[:-2] + x[2:])
    cut = np.zeros(m, dtype=complex)
    cut[:j + 1] = w[j:]
    cut[m - j:] = w[:j]
    short = sfft.ifft(cut, overwrite_x=True)
    nfft = sfft.next_fast_len(m * pad)
    p = np.empty(nfft)
    # the zero-padded transform as ``rows`` transforms of nfft/rows points, the padding mostly
    # left out (measured: half the time of the one long transform)
    rows = next((r for r in (pad, 8, 4, 2) if 2 <= r and nfft % r == 0 and nfft // r >= m), 0)
    if rows:
        parts = np.empty((rows, nfft // rows), dtype=np.complex128)
        kernels.phase_rows(short, nfft, parts)
        kernels.interleaved_power(sfft.fft(parts, axis=-1, overwrite_x=True), nfft, p)
    else:
        kernels.shifted_power(sfft.fft(short, nfft, overwrite_x=True), p)
    # the bins in ascending order of frequency, as fftshift(fftfreq(nfft, n_revs/m))
    return (np.arange(nfft) - nfft // 2) * (1.0 / (nfft * (n_revs / m))), p


@functools.lru_cache(maxsize=8)
def _periodic_hann(n: int) -> tuple[np.ndarray, float]:
    """The Welch window (the periodic Hann of n points, as scipy's ``get_window("hann", n)``)
    and its sum of squares. Computed here: importing scipy.signal costs every command 0.45 s."""
    w = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(n) / n) if n > 1 else np.ones(n)
    w.flags.writeable = False
    return w, float(np.sum(w * w))


def _power_at(f: np.ndarray, p: np.ndarray, orders: np.ndarray) -> np.ndarray:
    """Power at ± each order (sum of both sides), linear interpolation of the padded spectrum."""
    return np.interp(orders, f, p) + np.interp(-orders, f, p)


def estimate_fault_order(values: np.ndarray, samples_per_rev: int, theoretical: float,
                         search_halfwidth: float | None = None,
                         harmonics: Sequence[int] = range(1, 11),
                         method: str | int = "comb", pad: int = 8) -> FaultOrderEstimate:
    """Find the fault order near ``theoretical`` in a non-synchronous order-domain signal.

    Step 1 of the paper's two-step strategy (§4.6): f̂0 = argmax |X(f)|² in
    [f0 − δ, f0 + δ]. ``method=k`` (an int) follows the paper exactly with the k-th harmonic
    (f̂0 = f̂_k/k, sharper by k); ``"comb"`` (default) maximises the sum over ``harmonics`` of
    the power at ±k·f, each harmonic normalised by the median power of its own search band, so
    every harmonic votes and a noisy one cannot pull the peak. ``search_halfwidth`` δ (orders)
    defaults to 3 % of f0 (slip in rolling bearings is typically 1–2 %). The peak is refined by
    a parabola through the three highest grid points. Complex signals (X + iY) count ± orders."""
    return _estimate_fault_order(values, samples_per_rev, theoretical, search_halfwidth,
                                 harmonics, method, pad, None)


def _estimate_fault_order(values: np.ndarray, samples_per_rev: int, theoretical: float,
                          search_halfwidth: float | None, harmonics: Sequence[int],
                          method: str | int, pad: int,
                          dft: np.ndarray | None) -> FaultOrderEstimate:
    """:func:`estimate_fault_order`, given the DFT of ``values`` when it is already known."""
    v = np.asarray(values)
    n_revs = v.shape[0] / samples_per_rev
    if n_revs < 4:
        raise FaultOrderError(f"only {n_revs:.1f} revolutions: the fault-order search needs at "
                              "least 4; record longer")
    if not theoretical > 0:
        raise FaultOrderError(f"theoretical fault order must be > 0, got {theoretical}")
    delta = 0.03 * theoretical if search_halfwidth is None else float(search_halfwidth)
    if not 0 < delta < theoretical:
        raise FaultOrderError(f"search half-width must be in (0, {theoretical:g}) orders, got {delta}")
    ks = tuple(int(k) for k in ([method] if isinstance(method, int) else harmonics))
    nyq = samples_per_rev / 2
    ks = tuple(k for k in ks if k >= 1 and k * (theoretical + delta) < nyq)
    if not ks:
        raise FaultOrderError(f"no harmonic of the fault order {theoretical:g} lies below the "
                              f"Nyquist order {nyq:g}")
    f, p = _spectrum(v, samples_per_rev, pad, max(ks) * (theoretical + delta) + 1.0, dft)
    df = f[1] - f[0]
    per: list[tuple[int, float, float]] = []
    norms = {}
    # every harmonic's search band in one interpolation, then band by band
    bands = [np.linspace(k * (theoretical - delta), k * (theoretical + delta),
                         max(16, int(2 * k * delta / df) + 1)) for k in ks]
    powers = np.split(_power_at(f, p, np.concatenate(bands)),
                      np.cumsum([b.size for b in bands])[:-1])
    for k, band, pw in zip(ks, bands, powers):
        med = _median(pw) or 1.0
        norms[k] = med
        j = int(np.argmax(pw))
        per.append((k, _refine(band, pw, j) / k, float(pw[j] / med)))
    if isinstance(method, int):
        est = per[0][1]
        ratio = per[0][2]
        used = "harmonic"
    elif method == "comb":
        # candidate spacing: a tenth of the narrowest peak width (1/n_revs/k_max in f0)
        step = 1.0 / n_revs / max(ks) / 10
        cand = np.arange(theoretical - delta, theoretical + delta + step / 2, step)
        score = np.zeros_like(cand)
        comb = _power_at(f, p, np.concatenate([k * cand for k in ks])).reshape(len(ks), -1)
        for i, k in enumerate(ks):
            score += comb[i] / norms[k]
        j = int(np.argmax(score))
        est = _refine(cand, score, j)
        ratio = float(score[j] / len(ks))
        used = "comb"
    else:
        raise FaultOrderError(f"unknown fault-order method '{method}' (comb or a harmonic number)")
    return FaultOrderEstimate(theoretical=float(theoretical), estimated=float(est),
                              search_halfwidth=delta, method=used, harmonics=ks, per_harmonic=per,
                              resolution=1.0 / n_revs / max(ks), peak_ratio=ratio)


def _median(x: np.ndarray) -> float:
    """np.median of a 1-D float array (the two middle values by partition, averaged)."""
    n = x.size
    part = np.partition(x, [(n - 1) // 2, n // 2])
    return float((part[(n - 1) // 2] + part[n // 2]) / 2)


def _refine(x: np.ndarray, y: np.ndarray, j: int) -> float:
    """Vertex of the parabola through (x, y) at j-1, j, j+1 (x at j when j is on the edge)."""
    if j <= 0 or j >= x.size - 1:
        return float(x[j])
    y0, y1, y2 = y[j - 1], y[j], y[j + 1]
    den = y0 - 2 * y1 + y2
    if den >= 0:
        return float(x[j])
    return float(x[j] + 0.5 * (y0 - y2) / den * (x[j + 1] - x[j]))


def cage_order(fault_order: float, n_elements: int) -> float:
    """The cage (FTF) order from the fault order of a defect on the stationary ring:
    FTF = f̂0/N_b (paper §4.6, step 2)."""
    if n_elements < 1:
        raise SignalError(f"n_elements must be >= 1, got {n_elements}")
    return fault_order / n_elements


# -- spectra ----------------------------------------------------------------------------------
@dataclass
class OrderSpectrum:
    """Welch PSD against order: ``orders`` ascending (negative = backward whirl for a complex
    orbit X + iY), ``psd`` in (signal unit)² per order, ``segment_revs`` per Welch segment."""

    orders: np.ndarray
    psd: np.ndarray
    segment_revs: float
    n_segments: int

    @property
    def resolution(self) -> float:
        """Bin spacing (orders)."""
        return float(self.orders[1] - self.orders[0])

    def band_energy(self, order: float, halfwidth: float) -> float:
        """∫ PSD over |o − order| ≤ halfwidth (signal unit², e.g. m²)."""
        # the orders ascend: the test runs on the few bins a bisection leaves (with a bin of
        # margin each side, so the bins selected are the test's own)
        o = self.orders
        lo = max(int(np.searchsorted(o, order - halfwidth - 1e-12)) - 1, 0)
        hi = int(np.searchsorted(o, order + halfwidth + 1e-12, side="right")) + 1
        sel = np.abs(o[lo:hi] - order) <= halfwidth + 1e-12
        return float(self.psd[lo:hi][sel].sum() * self.resolution)


def order_psd(values: np.ndarray, samples_per_rev: int, segment_revs: float = 16,
              overlap: float = 0.5) -> OrderSpectrum:
    """Welch PSD (Hann window) of an order-domain signal against order, two-sided (complex
    signals keep positive and negative orders apart). Segments of ``segment_revs`` revolutions
    (shortened to the record when it is shorter).

    The same estimate as ``scipy.signal.welch`` (periodic Hann window, each segment's mean
    removed, density scaling, mean over segments; ``tests/analysis/test_order.py`` checks the
    equality), computed directly on a strided view of the segments."""
    v = np.asarray(values)
    n = v.shape[0]
    nper = int(min(n, round(segment_revs * samples_per_rev)))
    if nper < 8:
        raise SignalError(f"order PSD: signal too short ({n} samples)")
    nover = int(nper * overlap)
    step = nper - nover
    n_seg = (n - nover) // step
    win, win_ss = _periodic_hann(nper)
    scale = 1.0 / (samples_per_rev * win_ss)
    real = not np.iscomplexobj(v)
    if v.ndim == 1:
        v = np.ascontiguousarray(v, dtype=np.float64 if real else np.complex128)
        seg = np.empty((n_seg, nper), dtype=v.dtype)
        kernels.welch_segments(v, nper, step, n_seg, win, seg)
    else:
        # (segment, ..., sample) without a copy; the copy is the mean-removed segments
        segs = sliding_window_view(v, nper, axis=0)[::step][:n_seg]
        seg = segs - segs.mean(axis=-1, keepdims=True)
        seg *= win
    spec = (sfft.rfft if real else sfft.fft)(seg, axis=-1, overwrite_x=True)
    if v.ndim == 1:
        power = np.empty(spec.shape[-1])
        kernels.mean_power(spec, scale, power)
    else:
        power = np.moveaxis((spec.real * spec.real + spec.imag * spec.imag).mean(axis=0),
                            -1, 0) * scale
    if real:
        # a real signal's power is even in order: the negative bins mirror the positive ones
        power = np.concatenate([power, power[nper - power.shape[0]:0:-1]], axis=0)
    psd = power
    f = sfft.fftfreq(nper, d=1.0 / samples_per_rev)
    return OrderSpectrum(orders=sfft.fftshift(f), psd=sfft.fftshift(psd, axes=0),
                         segment_revs=nper / samples_per_rev, n_segments=int(n_seg))
