"""Compiled single-pass kernels of the order-domain and indicator steps (numba): each
replaces a chain of whole-array numpy operations (one temporary array per operation) by one
pass over the data, with the same formula per element. Sums accumulate in order, where numpy
sums pairwise: the two differ by rounding only.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def sub_line(v: np.ndarray, out: np.ndarray) -> None:
    """out[i] = v[i] − (v[0] + (v[n−1] − v[0])·i/(n−1)): ``v`` without the straight line
    through its end samples (1-D, real or complex)."""
    n = v.size
    v0 = v[0]
    dv = v[n - 1] - v[0]
    for i in range(n):
        out[i] = v[i] - (v0 + dv * (i / (n - 1)))


@numba.njit(cache=True, nogil=True)
def xy_sub_line(x: np.ndarray, y: np.ndarray, out: np.ndarray) -> None:
    """:func:`sub_line` of x + iy, built from its real and imaginary parts in the same pass."""
    n = x.size
    x0, y0 = x[0], y[0]
    dx, dy = x[n - 1] - x[0], y[n - 1] - y[0]
    for i in range(n):
        r = i / (n - 1)
        out[i] = complex(x[i] - (x0 + dx * r), y[i] - (y0 + dy * r))


@numba.njit(cache=True, nogil=True)
def xy_sub_line_halves(x: np.ndarray, y: np.ndarray, out: np.ndarray) -> None:
    """:func:`xy_sub_line` (n even) with the even samples in out[0], the odd ones in out[1]."""
    n = x.size
    x0, y0 = x[0], y[0]
    dx, dy = x[n - 1] - x[0], y[n - 1] - y[0]
    for j in range(n // 2):
        for p in range(2):
            i = 2 * j + p
            r = i / (n - 1)
            out[p, j] = complex(x[i] - (x0 + dx * r), y[i] - (y0 + dy * r))


@numba.njit(cache=True, nogil=True)
def welch_segments(v: np.ndarray, nper: int, step: int, n_seg: int, win: np.ndarray,
                   out: np.ndarray) -> None:
    """out[s] = (segment s of ``v`` minus its mean) × ``win``; segment s starts at s·step."""
    for s in range(n_seg):
        a = s * step
        mean = v[a] * 0.0
        for k in range(nper):
            mean += v[a + k]
        mean /= nper
        for k in range(nper):
            out[s, k] = (v[a + k] - mean) * win[k]


@numba.njit(cache=True, nogil=True)
def mean_power(spec: np.ndarray, scale: float, out: np.ndarray) -> None:
    """out[k] = scale × mean over rows of |spec[row, k]|²."""
    n_seg, m = spec.shape
    for k in range(m):
        out[k] = 0.0
    for s in range(n_seg):
        for k in range(m):
            c = spec[s, k]
            out[k] += c.real * c.real + c.imag * c.imag
    f = scale / n_seg
    for k in range(m):
        out[k] *= f


@numba.njit(cache=True, nogil=True)
def add_line(out: np.ndarray, first: complex, last: complex, num: int, den: int) -> None:
    """out[j] += first + (last − first)·(j·num/den): the line through the end samples put
    back at the output's instants (num/den: output step over input span, in input samples)."""
    d = last - first
    for j in range(out.size):
        out[j] += first + d * ((j * num) / den)


@numba.njit(cache=True, nogil=True)
def shifted_power(s: np.ndarray, out: np.ndarray) -> None:
    """|s|² in ascending order of frequency (the FFT's bins rolled by N//2, as fftshift)."""
    n = s.size
    h = n // 2
    for q in range(n - h):
        c = s[q]
        out[q + h] = c.real * c.real + c.imag * c.imag
    for q in range(n - h, n):
        c = s[q]
        out[q + h - n] = c.real * c.real + c.imag * c.imag


@numba.njit(cache=True, nogil=True)
def raised_cosine_lowpass(f: np.ndarray, start: float, width: float, out: np.ndarray) -> None:
    """out = 1 − taper((|f| − start)/width): 1 up to ``start``, raised cosine to 0 at
    ``start + width`` (taper: 0 for x ≤ 0, 1 for x ≥ 1, ½ − ½cos(πx) between)."""
    for i in range(f.size):
        x = (abs(f[i]) - start) / width
        if x <= 0:
            out[i] = 1.0
        elif x >= 1:
            out[i] = 0.0
        else:
            out[i] = 1.0 - (0.5 - 0.5 * np.cos(np.pi * x))


@numba.njit(cache=True, nogil=True)
def notch_gain(f: np.ndarray, lo: float, hi: float, w: float, g: np.ndarray) -> None:
    """g *= max(taper((lo − |f|)/w), taper((|f| − hi)/w)): 0 inside [lo, hi], raised-cosine
    edges of width ``w`` outside it (taper as in :func:`raised_cosine_lowpass`)."""
    for i in range(f.size):
        af = abs(f[i])
        a = (lo - af) / w
        b = (af - hi) / w
        ta = 0.0 if a <= 0 else (1.0 if a >= 1 else 0.5 - 0.5 * np.cos(np.pi * a))
        tb = 0.0 if b <= 0 else (1.0 if b >= 1 else 0.5 - 0.5 * np.cos(np.pi * b))
        g[i] *= max(ta, tb)


@numba.njit(cache=True, nogil=True)
def second_moments(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float, float, float]:
    """Means of x and y and the mean products of the centred values: (x̄, ȳ, Sxx, Syy, Sxy)."""
    n = x.size
    mx = 0.0
    my = 0.0
    for i in range(n):
        mx += x[i]
        my += y[i]
    mx /= n
    my /= n
    sxx = 0.0
    syy = 0.0
    sxy = 0.0
    for i in range(n):
        a = x[i] - mx
        b = y[i] - my
        sxx += a * a
        syy += b * b
        sxy += a * b
    return mx, my, sxx / n, syy / n, sxy / n


@numba.njit(cache=True, nogil=True)
def projection_moments(x: np.ndarray, y: np.ndarray, mx: float, my: float, ux: float,
                       uy: float) -> tuple[float, float]:
    """Standard deviation and mean cube of z = (x − x̄)·ux + (y − ȳ)·uy (the centred points
    projected on the unit vector u)."""
    n = x.size
    mz = 0.0
    m3 = 0.0
    for i in range(n):
        z = (x[i] - mx) * ux + (y[i] - my) * uy
        mz += z
        m3 += z * z * z
    mz /= n
    var = 0.0
    for i in range(n):
        z = (x[i] - mx) * ux + (y[i] - my) * uy - mz
        var += z * z
    return np.sqrt(var / n), m3 / n


@numba.njit(cache=True, nogil=True)
def step_check(t: np.ndarray) -> tuple[int, float]:
    """First index i where t[i] ≤ t[i−1] (−1 when t strictly increases) and the largest
    departure of a step from the mean step (t[n−1] − t[0])/(n − 1)."""
    n = t.size
    dt = (t[n - 1] - t[0]) / (n - 1)
    worst = 0.0
    for i in range(1, n):
        d = t[i] - t[i - 1]
        if not d > 0:
            return i, math.inf
        e = abs(d - dt)
        if e > worst:
            worst = e
    return -1, worst


@numba.njit(cache=True, nogil=True)
def scaled_mean(v: np.ndarray, scale: float) -> float:
    """Mean of v·scale (v: ADC codes or displacements)."""
    acc = 0.0
    for i in range(v.size):
        acc += v[i] * scale
    return acc / v.size


@numba.njit(cache=True, nogil=True)
def mix_in(v: np.ndarray, scale: float, mean: float, cx: float, cy: float, x: np.ndarray,
           y: np.ndarray, first: bool) -> None:
    """x (=|+=) cx·d, y (=|+=) cy·d with d = v·scale − mean: one probe's share of the
    least-squares orbit (``first``: the first probe sets x and y)."""
    for i in range(v.size):
        d = v[i] * scale - mean
        if first:
            x[i] = cx * d
            y[i] = cy * d
        else:
            x[i] += cx * d
            y[i] += cy * d


@numba.njit(cache=True, nogil=True)
def join_halves(e: np.ndarray, o: np.ndarray, n: int, lo: int, hi: int, out: np.ndarray) -> None:
    """Bins 0..lo−1 and −hi..−1 of the n-point DFT (n even) from the DFTs ``e`` and ``o`` of
    its even and odd samples (the last radix-2 step, for those bins only): X[k] = E[k] + wᵏ·O[k]
    and X[−m] = E[n/2 − m] + conj(wᵐ)·O[n/2 − m], w = exp(−2πi/n). The twiddles are rotated
    forward from an exact value every 32 bins (rounding stays at the 1e-15 level)."""
    top = max(lo, hi + 1)
    h = n // 2
    step = complex(math.cos(-2.0 * math.pi / n), math.sin(-2.0 * math.pi / n))
    for k0 in range(0, top, 32):
        w = complex(math.cos(-2.0 * math.pi * k0 / n), math.sin(-2.0 * math.pi * k0 / n))
        for k in range(k0, min(k0 + 32, top)):
            if k < lo:
                out[k] = e[k] + w * o[k]
            if 1 <= k <= hi:
                out[lo + hi - k] = e[h - k] + w.conjugate() * o[h - k]
            w = w * step


@numba.njit(cache=True, nogil=True)
def phase_rows(s: np.ndarray, nfft: int, out: np.ndarray) -> None:
    """out[c, t] = s[t]·exp(−2πi·c·t/nfft) for t < s.size, 0 beyond (out: (P, nfft/P)): the
    P decimated-in-frequency inputs of the nfft-point DFT of s zero-padded, whose row-wise
    DFTs are its bins c + P·r. The phases are rotated forward from an exact value every 64
    samples (rounding stays at the 1e-15 level)."""
    p, length = out.shape
    m = s.size
    for c in range(p):
        ang = -2.0 * math.pi * c / nfft
        step = complex(math.cos(ang), math.sin(ang))
        for t0 in range(0, m, 64):
            w = complex(math.cos(ang * t0), math.sin(ang * t0))
            for t in range(t0, min(t0 + 64, m)):
                out[c, t] = s[t] * w
                w *= step
        for t in range(m, length):
            out[c, t] = 0.0


@numba.njit(cache=True, nogil=True)
def interleaved_power(x: np.ndarray, nfft: int, out: np.ndarray) -> None:
    """|bin q|² in ascending order of frequency (rolled by nfft//2, as fftshift) from the rows
    of :func:`phase_rows`' DFTs: bin q = c + P·r is x[c, r]."""
    p, length = x.shape
    h = nfft // 2
    for c in range(p):
        for r in range(length):
            q = c + p * r + h
            if q >= nfft:
                q -= nfft
            v = x[c, r]
            out[q] = v.real * v.real + v.imag * v.imag
