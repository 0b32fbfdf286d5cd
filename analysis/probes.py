"""Orbit from proximity (eddy-current) probes, for comparison with the angle-sensor orbit
(paper §4.2, Fig. 20–25).

Probe j on axis α_j reads the shaft displacement along its axis, d_j = X cos α_j + Y sin α_j
(code → V → m with the rig's ``volts_per_code`` and ``metres_per_volt``); two probes at 90°
give (X, Y) directly, more are combined by least squares. Each probe's constant (gap at rest)
is removed, like the angle sensors' origins.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.ndimage import median_filter

from orbitrig.analysis import kernels
from orbitrig.analysis.errors import LayoutError, SignalError
from orbitrig.analysis.order_spectrum import OrderSpectrum


@dataclass
class ProbeOrbit:
    """(X, Y) (m, about the mean) from the probes at instants ``t`` (s)."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    probes: tuple[str, ...]
    probe_angles_rad: np.ndarray

    @property
    def rate_hz(self) -> float:
        """Sample rate (Hz)."""
        return (self.t.size - 1) / float(self.t[-1] - self.t[0])


def codes_to_metres(codes: np.ndarray, metres_per_code: float) -> np.ndarray:
    """ADC codes (two's complement integers) to displacement (m)."""
    metres: np.ndarray = np.asarray(codes, dtype=float) * float(metres_per_code)
    return metres


def probe_orbit(times: Sequence[np.ndarray], codes: Sequence[np.ndarray],
                probe_angles_rad: Sequence[float], metres_per_code: Sequence[float],
                names: Sequence[str] | None = None) -> ProbeOrbit:
    """Orbit from two or more probes: per probe the sample times (s), ADC codes, axis angle
    (rad) and scale (m per code). Probes sampled at different instants are brought to the first
    probe's instants by linear interpolation (they sample far above the orbit's bandwidth)."""
    al = np.asarray(probe_angles_rad, dtype=float)
    names = tuple(names) if names is not None else tuple(f"p{i}" for i in range(al.size))
    if al.size < 2:
        raise LayoutError(f"a probe orbit needs 2 probes on different axes, got {al.size}; add "
                          "[[probe]] entries to the rig")
    a_mat = np.column_stack([np.cos(al), np.sin(al)])
    if np.linalg.matrix_rank(a_mat, tol=1e-6) < 2:
        raise LayoutError(f"probes {', '.join(names)} share one axis "
                          f"({', '.join(f'{math.degrees(x):.1f}' for x in al)} deg): they cannot "
                          "give an orbit; fix their angle_deg in the rig file")
    if not (len(times) == len(codes) == al.size == len(metres_per_code) == len(names)):
        raise SignalError("probe times, codes, angles and scales must match in number")
    t0 = np.ascontiguousarray(times[0], dtype=float)
    if t0.size < 4:
        raise SignalError(f"probe '{names[0]}': only {t0.size} samples; record longer")
    lo = max(float(np.asarray(t)[0]) for t in times)
    hi = min(float(np.asarray(t)[-1]) for t in times)
    # the first probe's instants inside the span every probe covers: one run of them
    a, b = int(np.searchsorted(t0, lo, side="left")), int(np.searchsorted(t0, hi, side="right"))
    tc = t0[a:b]
    mix = np.linalg.pinv(a_mat)
    x = np.empty(tc.size)
    y = np.empty(tc.size)
    for j, (t, c, s, n) in enumerate(zip(times, codes, metres_per_code, names)):
        t = np.ascontiguousarray(t, dtype=float)
        if t.shape != np.shape(c):
            raise SignalError(f"probe '{n}': {t.size} times but {np.size(c)} codes")
        if t.size > 1 and kernels.step_check(t)[0] >= 0:
            raise SignalError(f"probe '{n}': sample times are not strictly increasing")
        c = np.asarray(c)
        # the core samples every analog channel on the same ticks: no interpolation then
        if j == 0 or (t.size == t0.size and np.array_equal(t, t0)):
            v, scale = np.ascontiguousarray(c[a:b]), float(s)
        else:
            v, scale = np.interp(tc, t, codes_to_metres(c, s)), 1.0
        # each probe's constant (its gap at rest) is removed
        kernels.mix_in(v, scale, kernels.scaled_mean(v, scale), float(mix[0, j]),
                       float(mix[1, j]), x, y, j == 0)
    return ProbeOrbit(t=tc, x=x, y=y, probes=names, probe_angles_rad=al)


#: a probe band is a resonance when the probes' PSD exceeds what they would show without one
#: (the motion the angle sensors see plus the probes' own noise floor) by this factor, over at
#: least RESONANCE_MIN_ORDERS (the excess is a median over one order: Welch scatter alone
#: stays far below it)
RESONANCE_RATIO = 30.0
#: ... and it extends while the excess stays above this factor and within RESONANCE_EDGE_DROP
#: of the band's peak excess (10 dB: a second-order resonance is cut at ±3 half-widths, which
#: leaves ~20 % of its power, spread thinly, and keeps the notch narrow, as the paper's "narrow
#: notch filter": every fault harmonic inside the notch is lost to the probes)
RESONANCE_EDGE_RATIO = 10.0
RESONANCE_EDGE_DROP = 10.0
RESONANCE_MIN_ORDERS = 0.5
#: the probes' noise floor: a running low percentile of their PSD (humps clipped) over this
#: fraction of the searched orders, and at least RESONANCE_BASELINE_ORDERS: far wider than a
#: mount resonance's skirts at any speed, narrow enough to follow the floor's slow fall
RESONANCE_BASELINE_ORDERS = 60.0
RESONANCE_BASELINE_FRACTION = 1.0 / 3.0
RESONANCE_BASELINE_PERCENTILE = 25


def find_resonances(probe_spectrum: OrderSpectrum, angle_spectrum: OrderSpectrum,
                    rev_hz_range: tuple[float, float], margin: float = 0.03,
                    max_order: float | None = None) -> list[tuple[float, float]]:
    """Bands (Hz) where the probes carry a resonance the angle sensors do not see.

    Both spectra are Welch PSDs of the non-synchronous orbits on the same order grid. Without
    a resonance the probes show what the angle sensors show (the shaft's motion: defect
    harmonics, cage sidebands, the bench's modes, all at ratio ≈ 1) above their own noise
    floor (a running low percentile of their PSD over :data:`RESONANCE_BASELINE_FRACTION` of
    the orders); a structural resonance of the probe mount (§4.7, Fig. 19) is a broad hump
    above both, in the probes only. The excess P / (A + floor) is judged on its median over
    one order (a line the angle sensors also see takes a few bins and does not break a band;
    single Welch bins scatter as χ²). Runs of orders whose excess is ≥ :data:`RESONANCE_RATIO`
    over ≥ :data:`RESONANCE_MIN_ORDERS` are flagged, strongest first; each band is the stretch
    around the run's peak where the excess stays ≥ :data:`RESONANCE_EDGE_RATIO` and within
    :data:`RESONANCE_EDGE_DROP` of the peak (a run on the flanks of a hump already taken, where
    its excess stays ≥ :data:`RESONANCE_EDGE_RATIO`, is that resonance, not a second one),
    converted to Hz over the recording's speed range ``rev_hz_range`` (rev/s) with a relative
    ``margin`` on each side; overlapping bands merge. ``max_order`` limits the search (the
    orbits' spectra bend differently near their Nyquist order: interpolation and anti-alias
    filters, not resonances)."""
    o = probe_spectrum.orders
    if angle_spectrum.orders.shape != o.shape or not np.allclose(angle_spectrum.orders, o):
        raise SignalError("probe and angle spectra must share one order grid")
    pos = (o > 0) if max_order is None else (o > 0) & (o <= max_order)
    # fold ± orders: a resonance of a fixed mount is a linear vibration, at both signs
    fold = np.flatnonzero(pos)
    if fold.size < 3:
        return []
    neg = np.searchsorted(o, -o[fold])
    neg = np.clip(neg, 0, o.size - 1)
    pp = np.maximum(probe_spectrum.psd[fold] + probe_spectrum.psd[neg], 1e-300)
    pa = angle_spectrum.psd[fold] + angle_spectrum.psd[neg]
    step = probe_spectrum.resolution
    win = max(3, int(round(max(RESONANCE_BASELINE_ORDERS / step,
                               RESONANCE_BASELINE_FRACTION * pp.size))) | 1)
    logp = np.log(pp)
    expected = pa + np.exp(_noise_floor(logp, win))
    excess = np.exp(median_filter(logp - np.log(expected), size=max(1, int(round(1.0 / step))),
                                  mode="nearest"))
    orders = o[fold]
    hot = excess >= RESONANCE_RATIO
    d = np.diff(np.concatenate([[0], hot.astype(np.int8), [0]]))
    runs = [(int(a), int(b) - 1) for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1))
            if (b - a) * step >= RESONANCE_MIN_ORDERS]
    runs.sort(key=lambda r: -float(excess[r[0]:r[1] + 1].max()))
    claimed = np.zeros(excess.size, dtype=bool)
    bands_o: list[tuple[float, float]] = []
    for i, j in runs:
        if claimed[i:j + 1].any():
            continue
        k = i + int(np.argmax(excess[i:j + 1]))
        a, b = _stretch_above(excess, k, max(RESONANCE_EDGE_RATIO,
                                             float(excess[k]) / RESONANCE_EDGE_DROP))
        ha, hb = _stretch_above(excess, k, RESONANCE_EDGE_RATIO)
        claimed[ha:hb + 1] = True
        bands_o.append((float(orders[a]), float(orders[b])))
    lo_rev, hi_rev = rev_hz_range
    bands = [(lo * lo_rev * (1 - margin), hi * hi_rev * (1 + margin)) for lo, hi in bands_o]
    merged: list[tuple[float, float]] = []
    for lo, hi in sorted(bands):
        if merged and lo <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(hi, merged[-1][1]))
        else:
            merged.append((lo, hi))
    return merged


def _stretch_above(x: np.ndarray, k: int, level: float) -> tuple[int, int]:
    """First and last index of the contiguous stretch around ``k`` where ``x`` ≥ ``level``."""
    below = np.flatnonzero(x < level)
    left = below[below < k]
    right = below[below > k]
    return (int(left[-1]) + 1 if left.size else 0,
            int(right[0]) - 1 if right.size else x.size - 1)


def _noise_floor(logp: np.ndarray, win: int, max_passes: int = 10) -> np.ndarray:
    """The probes' noise floor under a log PSD: the running RESONANCE_BASELINE_PERCENTILE over
    ``win`` bins of the bins that do not stand RESONANCE_EDGE_RATIO above it (a hump would
    lift its own floor), found by repeating until those bins no longer change. Evaluated every
    win/32 bins on every (win/256)-th bin of the window and interpolated (the floor varies
    slowly)."""
    n = logp.size
    half = win // 2
    centres = np.unique(np.append(np.arange(0, n, max(1, win // 32)), n - 1))
    every = max(1, win // 256)          # a percentile of 256 of the window's bins is as good
    hump = np.zeros(n, dtype=bool)
    floor = np.zeros(n)
    for _ in range(max_passes):
        kept = np.pad(np.where(hump, np.inf, logp), half, constant_values=np.inf)
        rows = np.sort(sliding_window_view(kept, 2 * half + 1)[centres, ::every], axis=1)
        count = np.count_nonzero(np.isfinite(rows), axis=1)
        k = np.clip(np.round(RESONANCE_BASELINE_PERCENTILE / 100.0 * (count - 1)), 0, None)
        level = rows[np.arange(centres.size), k.astype(np.intp)]
        floor = np.interp(np.arange(n), centres, np.where(count > 0, level, np.max(logp)))
        again = logp - floor > math.log(RESONANCE_EDGE_RATIO)
        if np.array_equal(again, hump):
            break
        hump = again
    return floor
