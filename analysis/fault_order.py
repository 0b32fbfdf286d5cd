"""The fault-order search (paper §4.6, step 1: the peak of the non-synchronous residual's
spectrum near the theoretical fault order, over its harmonics) and the cage order (step 2).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import fft as sfft

from orbitrig.analysis import kernels
from orbitrig.analysis.errors import FaultOrderError, SignalError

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
    # left out
    rows = next((r for r in (pad, 8, 4, 2) if 2 <= r and nfft % r == 0 and nfft // r >= m), 0)
    if rows:
        parts = np.empty((rows, nfft // rows), dtype=np.complex128)
        kernels.phase_rows(short, nfft, parts)
        kernels.interleaved_power(sfft.fft(parts, axis=-1, overwrite_x=True), nfft, p)
    else:
        kernels.shifted_power(sfft.fft(short, nfft, overwrite_x=True), p)
    # the bins in ascending order of frequency, as fftshift(fftfreq(nfft, n_revs/m))
    return (np.arange(nfft) - nfft // 2) * (1.0 / (nfft * (n_revs / m))), p


def _power_at(f: np.ndarray, p: np.ndarray, orders: np.ndarray) -> np.ndarray:
    """Power at ± each order (sum of both sides), linear interpolation of the padded spectrum."""
    power: np.ndarray = np.interp(orders, f, p) + np.interp(-orders, f, p)
    return power


def estimate_fault_order(values: np.ndarray, samples_per_rev: int, theoretical: float,
                         search_halfwidth: float | None = None,
                         harmonics: Sequence[int] = range(1, 11),
                         method: str | int = "comb", pad: int = 8,
                         dft: np.ndarray | None = None) -> FaultOrderEstimate:
    """Find the fault order near ``theoretical`` in a non-synchronous order-domain signal.

    Step 1 of the paper's two-step strategy (§4.6): f̂0 = argmax |X(f)|² in
    [f0 − δ, f0 + δ]. ``method=k`` (an int) follows the paper exactly with the k-th harmonic
    (f̂0 = f̂_k/k, sharper by k); ``"comb"`` (default) maximises the sum over ``harmonics`` of
    the power at ±k·f, each harmonic normalised by the median power of its own search band, so
    every harmonic votes and a noisy one cannot pull the peak. ``search_halfwidth`` δ (orders)
    defaults to 3 % of f0 (slip in rolling bearings is typically 1–2 %). The peak is refined by
    a parabola through the three highest grid points. Complex signals (X + iY) count ± orders.
    ``dft``: the DFT of ``values`` when the caller has it already (it is computed here
    otherwise)."""
    v = np.asarray(values)
    n_revs = v.shape[0] / samples_per_rev
    if n_revs < 4:
        raise FaultOrderError(f"only {n_revs:.1f} revolutions: the fault-order search needs at "
                              "least 4; record longer")
    if not theoretical > 0:
        raise FaultOrderError(f"theoretical fault order must be > 0, got {theoretical}")
    delta = 0.03 * theoretical if search_halfwidth is None else float(search_halfwidth)
    if not 0 < delta < theoretical:
        raise FaultOrderError(f"search half-width must be in (0, {theoretical:g}) orders, "
                              f"got {delta}")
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
