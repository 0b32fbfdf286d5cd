"""The fast kurtogram (J. Antoni, "Fast computation of the kurtogram for the detection of
transient faults", MSSP 21 (2007) 108–124): the spectral kurtosis of a signal over the bands of
a 1/3-binary tree, to choose the band whose envelope shows the shocks of a bearing fault.

Level k of the tree cuts [0, fs/2] into 2^k bands of equal width; the intermediate levels
k + log2(3) − 1 (written 1.6, 2.6, …) into 3·2^(k−1). The kurtosis of band b is that of its
complex envelope c_b (the band shifted to 0 Hz):

    K_b = ⟨|c_b|⁴⟩ / ⟨|c_b|²⟩² − 2

(0 for Gaussian noise, large for a train of short resonant shocks). Antoni computes the c_b with
a tree of quasi-analytic FIR filters and decimations; here every band of a level is an
ideal (FFT-bin) band-pass filter of one spectrum, and the inverse FFTs of a level's bands, each
critically sampled, run as one batched transform: the same bands and the same kurtosis, at the
cost of one FFT of the signal plus about one FFT of half its length per level.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import fft as sfft

from orbitrig.analysis.errors import SignalError

#: the deepest level by default (2^7 = 128 bands; 195 Hz wide at 50 kHz)
DEFAULT_MAX_LEVEL = 7


@dataclass(frozen=True)
class Kurtogram:
    """Spectral kurtosis over the 1/3-binary tree and the band chosen from it.

    ``levels``: one level per row (0, 1, 1.6, 2, 2.6, …); ``n_bands``: bands in each row;
    ``kurtosis``: (rows, max bands) array, row r's first ``n_bands[r]`` entries used (NaN after);
    ``fs``: sampling rate (Hz); ``level``/``band_hz``/``kurtosis_max``: the chosen band (the
    largest kurtosis among the allowed bands) and its value."""

    levels: np.ndarray
    n_bands: np.ndarray
    kurtosis: np.ndarray
    fs: float
    level: float
    band_hz: tuple[float, float]
    kurtosis_max: float
    #: the signal's spectrum the kurtogram was computed from (bins 0 .. n/2 − 1, complex64) and
    #: n, the samples it covers: the envelope of the band chosen reuses it
    spectrum: tuple[np.ndarray, int] | None = field(default=None, repr=False, compare=False)

    @property
    def centre_hz(self) -> float:
        """Centre of the chosen band (Hz)."""
        return 0.5 * (self.band_hz[0] + self.band_hz[1])

    @property
    def bandwidth_hz(self) -> float:
        """Width of the chosen band (Hz)."""
        return self.band_hz[1] - self.band_hz[0]

    def summary(self) -> dict[str, float]:
        """Plain numbers for JSON: the chosen band and its kurtosis."""
        return {"level": round(float(self.level), 3), "low_hz": float(self.band_hz[0]),
                "high_hz": float(self.band_hz[1]), "centre_hz": self.centre_hz,
                "bandwidth_hz": self.bandwidth_hz, "kurtosis": float(self.kurtosis_max)}


def tree_rows(max_level: int) -> list[tuple[float, int]]:
    """(level, bands) of the 1/3-binary tree down to ``max_level``: (0, 1), (1, 2), (1.585, 3),
    (2, 4), (2.585, 6), …, (max_level, 2^max_level)."""
    rows: list[tuple[float, int]] = [(0.0, 1)]
    for k in range(1, max_level + 1):
        rows.append((float(k), 1 << k))
        if k < max_level:
            rows.append((math.log2(3 << (k - 1)), 3 << (k - 1)))
    return rows


def _fast_length(n: int, unit: int) -> int:
    """The largest length ≤ n that is a multiple of ``unit`` and FFT-friendly (5-smooth)."""
    k = n // unit
    while k > 1 and sfft.next_fast_len(k) != k:
        k -= 1
    return k * unit if k >= 1 else 0


def spectral_kurtosis_rows(x: np.ndarray, rows: list[tuple[float, int]]
                           ) -> tuple[np.ndarray, tuple[np.ndarray, int]]:
    """Kurtosis of every band of every row (``rows`` as :func:`tree_rows`), NaN-padded to the
    widest row, and the spectrum it was computed from (as :attr:`Kurtogram.spectrum`); ``x`` is
    truncated to a length every row's band count divides."""
    n_max = max(nb for _, nb in rows)
    unit = 2 * 3 * (1 << max(int(math.log2(n_max)), 1))
    n = _fast_length(x.size, unit)
    if n < unit:
        raise SignalError(f"{x.size} samples: too short for a kurtogram of {n_max} bands "
                          f"(needs {unit})")
    xs = np.asarray(x[:n], dtype=np.float64)
    # single precision: the kurtosis needs no more, and the transforms run twice as fast
    spec = sfft.rfft((xs - xs.mean()).astype(np.float32))[: n // 2]   # Nyquist bin left out
    out = np.full((len(rows), n_max), np.nan)
    for r, (_, nb) in enumerate(rows):
        m = (n // 2) // nb
        c = sfft.ifft(spec[: m * nb].reshape(nb, m), axis=1, overwrite_x=False)
        p = c.real * c.real + c.imag * c.imag
        m2 = p.mean(axis=1, dtype=np.float64)
        m4 = np.einsum("ij,ij->i", p, p, dtype=np.float64) / m
        with np.errstate(invalid="ignore", divide="ignore"):
            out[r, :nb] = np.where(m2 > 0, m4 / (m2 * m2) - 2.0, 0.0)
    return out, (spec, n)


def fast_kurtogram(x: np.ndarray, fs: float, max_level: int = DEFAULT_MAX_LEVEL,
                   min_bandwidth_hz: float = 0.0, max_bandwidth_hz: float | None = None,
                   min_frequency_hz: float = 0.0, max_frequency_hz: float | None = None
                   ) -> Kurtogram:
    """Fast kurtogram of ``x`` sampled at ``fs`` Hz, down to ``max_level`` (2^max_level bands).

    The band chosen is the one of largest kurtosis among the bands at least
    ``min_bandwidth_hz`` wide (the envelope of a narrower band cannot hold the fault's
    harmonics), at most ``max_bandwidth_hz`` wide and starting at or above
    ``min_frequency_hz`` and ending at or below ``max_frequency_hz`` (default 0.9 × fs/2: the
    anti-aliasing filter's roll-off and what it lets through are no place to demodulate; Hz).
    ``SignalError`` if no band qualifies or the signal is too
    short."""
    if not fs > 0:
        raise SignalError(f"sampling rate {fs} Hz: must be > 0")
    if max_level < 1:
        raise SignalError(f"kurtogram max_level {max_level}: must be >= 1")
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 1 or not np.all(np.isfinite(a)):
        raise SignalError("kurtogram: the signal must be one finite 1-D array")
    # rows of bands narrower than allowed are never chosen: not computed
    rows = [r for r in tree_rows(max_level) if fs / 2 / r[1] >= min_bandwidth_hz] or [(0.0, 1)]
    kurt, spectrum = spectral_kurtosis_rows(a, rows)
    top = 0.9 * fs / 2 if max_frequency_hz is None else max_frequency_hz
    best = (-math.inf, 0.0, (0.0, fs / 2))
    for r, (lev, nb) in enumerate(rows):
        bw = fs / 2 / nb
        if bw < min_bandwidth_hz or (max_bandwidth_hz is not None and bw > max_bandwidth_hz):
            continue
        lows = np.arange(nb) * bw
        ok = (lows >= min_frequency_hz - 1e-9 * fs) & (lows + bw <= top + 1e-9 * fs)
        if not ok.any():
            continue
        k = np.where(ok, kurt[r, :nb], -np.inf)
        b = int(np.argmax(k))
        if k[b] > best[0]:
            best = (float(k[b]), lev, (float(lows[b]), float(lows[b] + bw)))
    if not math.isfinite(best[0]):
        raise SignalError(f"kurtogram: no band of at least {min_bandwidth_hz:.0f} Hz above "
                          f"{min_frequency_hz:.0f} Hz and below {top:.0f} Hz at fs = {fs:.0f} Hz")
    return Kurtogram(levels=np.array([lv for lv, _ in rows]),
                     n_bands=np.array([nb for _, nb in rows]), kurtosis=kurt, fs=float(fs),
                     level=best[1], band_hz=best[2], kurtosis_max=best[0], spectrum=spectrum)
