"""Zero-phase FFT filters: the notch of fixed-frequency resonances (time domain, before angular
resampling, paper §4.7), the anti-alias band limit and decimation before angular resampling,
and the band limit of an order-domain signal in orders.

Each transforms the signal less the straight line through its end samples (so the circular
FFT sees no jump at the ends) and adds the line back.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import fft as sfft

from orbitrig.analysis import kernels
from orbitrig.analysis.errors import SignalError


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


def _filter_flat(flat: np.ndarray, first: complex, last: complex, fs_hz: float,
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
    step for those bins)."""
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
    flat: np.ndarray = v - (v[0] + (v[-1] - v[0]) * ramp)
    return flat


def _add_line(out: np.ndarray, first: complex, last: complex, num: int, den: int
              ) -> np.ndarray:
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
        if self.spectrum is None or self.line is None:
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
        notched: np.ndarray = v - sfft.ifft(removed, overwrite_x=True)
        return notched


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
    times: np.ndarray = t[0] + np.arange(keep) * (n / keep) / fs
    return times


def lowpass_orders(values: np.ndarray, samples_per_rev: int, max_order: float) -> np.ndarray:
    """Ideal (FFT) band limit of an order-domain signal to |order| ≤ ``max_order``."""
    v = np.asarray(values)
    n = v.shape[0]
    if not np.iscomplexobj(v):
        spec = sfft.rfft(v, axis=0)
        spec[sfft.rfftfreq(n, d=1.0 / samples_per_rev) > max_order] = 0
        limited: np.ndarray = sfft.irfft(spec, n, axis=0, overwrite_x=True)
        return limited
    return lowpass_dft(sfft.fft(v, axis=0), samples_per_rev, max_order)


def lowpass_dft(spec: np.ndarray, samples_per_rev: int, max_order: float) -> np.ndarray:
    """:func:`lowpass_orders` of the complex signal whose DFT (along axis 0) is ``spec``
    (overwritten)."""
    n = spec.shape[0]
    # the bins above the band form one run in the FFT's order (positive orders rise to the
    # Nyquist order, then the negative ones rise from −Nyquist): zero that run
    f = sfft.fftfreq(n, d=1.0 / samples_per_rev)
    out_of_band = np.flatnonzero(np.abs(f) > max_order)
    if out_of_band.size:
        spec[out_of_band[0]:out_of_band[-1] + 1] = 0
    limited: np.ndarray = sfft.ifft(spec, axis=0, overwrite_x=True)
    return limited
