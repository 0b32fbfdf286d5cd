"""Squared-envelope spectrum of a vibration signal, order-tracked onto the shaft angle.

The band chosen by the kurtogram (or by the user) is cut out of the signal's spectrum and
shifted to 0 Hz: its complex envelope c(t), sampled at a rate of at least twice the band's width
(so |c|² is not aliased). The squared envelope |c(t)|² carries the rate of the shocks a
localised bearing defect makes (Randall & Antoni, MSSP 25 (2011) 485–520). It is resampled on a
uniform grid of the shaft angle θ (the encoder's, a tachometer's, or θ = 2π·f·t for a nominal
speed f), and its Welch PSD against order (events per revolution) is the envelope spectrum the
fault bands are read from. A speed change then moves no line; a nominal speed is only nominal
(an induction motor slips by a few tenths of a percent with the load), so :func:`refine_speed`
looks for the shaft's own harmonics in the raw spectrum near it.

Units: seconds, hertz, radians; the squared envelope is in (signal unit)².
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import fft as sfft
from scipy import signal as ssig
from scipy.ndimage import median_filter

from orbitrig.analysis.errors import SignalError
from orbitrig.analysis.order_spectrum import OrderSpectrum


@dataclass(frozen=True)
class ShaftAngle:
    """The shaft's unwrapped angle ``theta`` (rad) at times ``t`` (s, ascending) and where it
    comes from: ``"encoder"``, ``"tach"`` or ``"nominal"``."""

    t: np.ndarray
    theta: np.ndarray
    source: str

    @classmethod
    def constant(cls, speed_hz: float, t0: float, t1: float, source: str = "nominal"
                 ) -> ShaftAngle:
        """θ = 2π·speed_hz·(t − t0) over [t0, t1] s."""
        if not speed_hz > 0:
            raise SignalError(f"shaft speed {speed_hz} Hz: must be > 0")
        t = np.array([t0, t1], dtype=np.float64)
        return cls(t, 2 * np.pi * speed_hz * (t - t0), source)

    @classmethod
    def from_pulses(cls, pulse_t: np.ndarray, per_rev: int) -> ShaftAngle:
        """θ from tachometer pulse times (s), ``per_rev`` pulses per revolution, equally
        spaced on the shaft (one pulse = 2π/per_rev rad)."""
        p = np.asarray(pulse_t, dtype=np.float64)
        if per_rev < 1:
            raise SignalError(f"tach pulses per revolution {per_rev}: must be >= 1")
        if p.size < 2 * per_rev + 1:
            raise SignalError(f"tach: {p.size} pulses, fewer than two revolutions "
                              f"({2 * per_rev + 1} needed)")
        if not np.all(np.diff(p) > 0):
            raise SignalError("tach: the pulse times must increase")
        return cls(p, np.arange(p.size) * (2 * np.pi / per_rev), "tach")

    @property
    def mean_speed_hz(self) -> float:
        """Mean speed over the span (revolutions per second)."""
        return float((self.theta[-1] - self.theta[0]) / (2 * np.pi) / (self.t[-1] - self.t[0]))

    def scaled(self, factor: float) -> ShaftAngle:
        """The same angle at ``factor`` times the speed (a refined nominal speed)."""
        return ShaftAngle(self.t, self.theta * factor, self.source)


@dataclass(frozen=True)
class SquaredEnvelope:
    """|c|² of one band (``band_hz``), sampled at ``rate_hz`` from time ``t0`` (s)."""

    values: np.ndarray
    rate_hz: float
    t0: float
    band_hz: tuple[float, float]

    @property
    def t(self) -> np.ndarray:
        """Sample times (s)."""
        return self.t0 + np.arange(self.values.size) / self.rate_hz


def _fast_prefix(n: int) -> int:
    k = n
    while k > 2 and sfft.next_fast_len(k, real=True) != k:
        k -= 1
    return k


def squared_envelope(x: np.ndarray, fs: float, band_hz: tuple[float, float], t0: float = 0.0,
                     spectrum: tuple[np.ndarray, int] | None = None) -> SquaredEnvelope:
    """Squared envelope of ``x`` (sampled at ``fs`` Hz from ``t0`` s) in the band
    ``band_hz`` = (low, high) Hz (ideal band-pass filter, complex envelope sampled at
    ≥ 2 × the band's width). ``spectrum``: the real FFT of ``x``'s first n samples (mean
    removed) and n, when already computed (:attr:`orbitrig.analysis.kurtogram.Kurtogram.
    spectrum`)."""
    a = np.asarray(x, dtype=np.float64)
    lo, hi = float(band_hz[0]), float(band_hz[1])
    if not 0 <= lo < hi <= fs / 2 + 1e-9:
        raise SignalError(f"envelope band {lo:.1f}-{hi:.1f} Hz: needs 0 <= low < high <= "
                          f"fs/2 = {fs / 2:.1f} Hz")
    if spectrum is not None:
        spec, n = spectrum
    else:
        n = _fast_prefix(a.size)
        if n < 16:
            raise SignalError(f"{a.size} samples: too short for an envelope")
        # single precision transforms (twice as fast; the envelope spectrum is read in dB)
        spec = sfft.rfft((a[:n] - a[:n].mean()).astype(np.float32))
    df = fs / n
    i0, i1 = int(math.ceil(lo / df)), min(int(math.floor(hi / df)), spec.size - 1)
    nb = i1 - i0
    if nb < 2:
        raise SignalError(f"envelope band {lo:.1f}-{hi:.1f} Hz: narrower than two bins of "
                          f"{df:.3g} Hz")
    m = sfft.next_fast_len(2 * nb + 2)
    c_spec = np.zeros(m, np.complex64)
    c_spec[:nb] = spec[i0:i1]
    c = sfft.ifft(c_spec).astype(np.complex128) * (2.0 * m / n)
    return SquaredEnvelope(c.real ** 2 + c.imag ** 2, m * fs / n, float(t0), (lo, hi))


def order_track(env: SquaredEnvelope, angle: ShaftAngle, samples_per_rev: int
                ) -> tuple[np.ndarray, float]:
    """The squared envelope on a uniform grid of the shaft angle, ``samples_per_rev`` per
    revolution, over the span both cover; returns (values, revolutions covered)."""
    t = env.t
    lo, hi = max(t[0], angle.t[0]), min(t[-1], angle.t[-1])
    if not hi > lo:
        raise SignalError("order tracking: the shaft angle does not cover the vibration signal")
    theta = np.maximum.accumulate(angle.theta)     # a measured angle may wobble by µrad
    th0, th1 = np.interp([lo, hi], angle.t, theta)
    revs = (th1 - th0) / (2 * np.pi)
    n = int(math.floor(revs * samples_per_rev))
    if n < 2 * samples_per_rev:
        raise SignalError(f"order tracking: {revs:.2f} revolutions, fewer than two")
    grid = th0 + np.arange(n) * (2 * np.pi / samples_per_rev)
    tg = np.interp(grid, theta, angle.t)
    return np.interp(tg, t, env.values), n / samples_per_rev


def envelope_order_spectrum(env: SquaredEnvelope, angle: ShaftAngle, max_order: float,
                            segment_revs: float = 32.0) -> OrderSpectrum:
    """Welch PSD ((signal unit)⁴ per order) of the order-tracked squared envelope, orders
    0..``max_order``, Hann segments of ``segment_revs`` revolutions with half overlap (fewer
    revolutions than two segments: one segment of all of them)."""
    speed = angle.mean_speed_hz
    spr = max(int(math.ceil(2.2 * max_order)), int(math.ceil(env.rate_hz / speed)))
    spr += spr % 2
    vals, revs = order_track(env, angle, spr)
    seg = int(round(min(segment_revs, revs / 2 if revs >= 2 * segment_revs else revs) * spr))
    seg = min(seg, vals.size)
    f, p = ssig.welch(vals, fs=spr, window="hann", nperseg=seg, noverlap=seg // 2,
                      detrend="constant")
    keep = f <= max_order
    n_seg = 1 + max((vals.size - seg) // (seg - seg // 2), 0)
    return OrderSpectrum(orders=f[keep], psd=p[keep], segment_revs=seg / spr, n_segments=n_seg)


def level_db(psd: np.ndarray, width_bins: int) -> np.ndarray:
    """Each bin's level above the running median of ``width_bins`` bins around it (dB)."""
    w = max(3, int(width_bins) | 1)
    base = median_filter(psd, size=w, mode="nearest")
    floor = max(float(np.median(psd)) * 1e-12, np.finfo(float).tiny)
    out: np.ndarray = 10.0 * np.log10(np.maximum(psd, floor) / np.maximum(base, floor))
    return out


def refine_speed(x: np.ndarray, fs: float, nominal_hz: float, rel: float = 0.01,
                 harmonics: int = 6, min_db: float = 6.0) -> tuple[float, float]:
    """The shaft speed (Hz) near ``nominal_hz`` (±``rel``) whose harmonics 1..``harmonics``
    stand out most in the raw spectrum of ``x``; returns (speed, mean level of those harmonics
    above the local median, dB). When no such comb stands out by ``min_db`` on average, the
    nominal speed is returned."""
    a = np.asarray(x, dtype=np.float64)
    n = _fast_prefix(a.size)
    fmax = min((harmonics + 1) * nominal_hz * (1 + rel), fs / 2)
    spec = np.abs(sfft.rfft((a[:n] - a[:n].mean()) * np.hanning(n))) ** 2
    df = fs / n
    k = int(fmax / df) + 2
    spec = spec[:k]
    lvl = level_db(spec, int(0.5 * nominal_hz / df))
    f = np.arange(spec.size) * df
    step = df / (4 * harmonics * nominal_hz)
    factors = np.arange(1 - rel, 1 + rel + step / 2, step)
    h = np.arange(1, harmonics + 1)
    cand = nominal_hz * factors[:, None] * h[None, :]
    ok = cand < f[-1]
    score = np.where(ok, np.interp(cand, f, lvl), 0.0).sum(axis=1) / np.maximum(ok.sum(1), 1)
    b = int(np.argmax(score))
    if score[b] < min_db:
        return nominal_hz, float(score[b])
    return float(nominal_hz * factors[b]), float(score[b])
