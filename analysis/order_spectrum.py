"""The Welch PSD of an order-domain signal against order (two-sided for a complex orbit
X + iY: negative orders are backward whirl).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy import fft as sfft

from orbitrig.analysis import kernels
from orbitrig.analysis.errors import SignalError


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


@functools.lru_cache(maxsize=8)
def _periodic_hann(n: int) -> tuple[np.ndarray, float]:
    """The Welch window (the periodic Hann of n points, as scipy's ``get_window("hann", n)``)
    and its sum of squares. Computed here: scipy.signal is not imported, its import would slow
    every command."""
    w = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(n) / n) if n > 1 else np.ones(n)
    w.flags.writeable = False
    return w, float(np.sum(w * w))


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
