"""Encoder pole-signature estimation from a recording at roughly constant speed, no index.

Convention: the correction ``c[j]`` of table edge ``j`` is such that the true angle of that edge
is its nominal angle 2π j/N plus ``c[j]`` (rad). Its mean over a revolution is zero and so is
its once-per-revolution (order 1) component: neither is observable without an external
reference (order 1 is indistinguishable from shaft runout, the mean from the sensor's mounting
angle), so both are left to the orbit (docs/calibration.md).

Model. Sensor k's edge n (numbered with the missing ones, :mod:`orbitrig.calibration.sequence`) sits at
the nominal angle α_n = 2π n/N; the shaft reaches its true angle at time t_n, so

    α_n + c_k[n mod N] = θ_k(t_n) + orbit_k(t_n) + noise,

with θ_k(t) smooth (speed fluctuation, :mod:`orbitrig.calibration.speed`, with its own once-per-rev
regressors) and the orbit term (X sin θ_k − Y cos θ_k)/R (Eq. 11–14). Both estimators alternate
a spline fit of θ_k(t) to α + c and a synchronous average of the residual θ̂_k(t_n) − α_n over
complete revolutions (equal weights by default, a Hann taper on request); this converges to the
joint least-squares fit of spline and periodic signature.

* ``single``: each sensor alone, its correction = its synchronous average (orders ≥ 2).
* ``joint``: all sensors together, order by order, on each sensor's average resampled onto a
  uniform grid of true angle (:func:`to_uniform`; edge i sits at 2πi/N + c[i]) in a common
  shaft-angle frame. The ring is common: at an order n that is not a multiple of the pole-pair
  count, sensor k sees the ring's component G(n) with the phase φ_k(n) = exp(2πi n δ_k / N),
  δ_k the ring shift between sensors (measured, in edges); each sensor's own interpolation
  error and the field distortion live at multiples of the pole-pair order, where every sensor
  keeps its own average. The shaft motion enters each sensor with its own phase: θ0 is common
  to all (column 1), the orbit has columns e^{∓iθ_k}, and a defect's orbit pulses along one
  direction, so its contribution is one fixed vector across the sensors. The per-revolution
  scatter of the averages measures that structure: its covariance Σ(n) (pooled over
  neighbouring orders; a clearly dominant direction is a nuisance sized from the data) gives
  the generalised least-squares estimate Ĝ = φᴴ Σ⁻¹ z̄ / φᴴ Σ⁻¹ φ. Two further terms keep the
  model true: the ring's order-1 term in the edge positions, and the interpolator's error seen
  at the ring-distorted field angle (a predicted term with a fitted coefficient); what the
  common ring still leaves beyond noise is a sensor-specific variance τ², given back to each
  sensor (best linear unbiased prediction).

Revolution origin (no index pulse): table edge 0 of every sensor is the edge at which that
sensor sits over the maximum of the ring's low-order profile (orders 2 … P/2 without the
pole-pair multiples, P pole pairs: pole-pitch errors, fixed to the ring). It is a property of
the ring, so two calibrations of one encoder agree, and all sensors' edge 0 refer to the same
ring point. Applying a table finds it again by pattern matching (:mod:`orbitrig.calibration.angle`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.fft

from orbitrig.calibration.defaults import KNOTS_PER_REV
from orbitrig.calibration.errors import EstimationError
from orbitrig.calibration.orders import golden_peak, revolution_scatter, ring_estimators
from orbitrig.calibration.speed import SmoothFit, SmoothFitter

TWO_PI = 2.0 * math.pi

#: least complete revolutions an estimate needs
MIN_REVOLUTIONS = 4
#: orders pooled on each side when estimating the cross-sensor covariance of the joint method
COV_BAND = 12
#: ridge added to that covariance (fraction of its mean diagonal)
COV_RIDGE = 1e-3
#: a direction across sensors whose share of the scatter exceeds the weakest by this factor is
#: treated as a nuisance of unknown size (a defect's orbit along one direction)
DEFLATE_RATIO = 8.0
#: orders pooled on each side for the size of that nuisance in the averages (its harmonics are
#: narrow lines: little pooling)
NUISANCE_BAND = 2


@dataclass(frozen=True)
class SensorEdges:
    """One sensor's edges as the estimator takes them.

    ``t``: edge times (s since arm); ``count``: edge numbers (int64, missing edges counted,
    :func:`orbitrig.calibration.sequence.count_edges`); ``level``: level after each edge (or None);
    ``angle_rad``: the sensor's angle θ_k from the rig file."""

    name: str
    t: np.ndarray
    count: np.ndarray
    edges_per_rev: int
    angle_rad: float = 0.0
    level: np.ndarray | None = None


@dataclass(frozen=True)
class SensorSignature:
    """The estimated signature of one sensor, in table order (edge 0 = the revolution origin).

    ``corrections``/``uncertainty``: rad per edge; ``origin_count``: edge number (mod N) of the
    recording's edge that is table edge 0; ``level0``: level after table edge 0 in forward
    rotation (None if levels were not given); ``direction``: +1 when the angle increased."""

    name: str
    edges_per_rev: int
    corrections: np.ndarray
    uncertainty: np.ndarray
    origin_count: int
    level0: int | None
    direction: int
    revolutions: int
    raw_rms_rad: float          # per-edge residual of the nominal angle (what was removed)
    residual_rms_rad: float     # per-edge residual after calibration (orbit + noise)
    ring_shift_edges: float = 0.0   # joint: ring shift δ_k against the first sensor (edges)
    measured_angle_deg: float | None = None   # sensor angle from the ring shift (≥ 2 sensors)


@dataclass(frozen=True)
class SignatureEstimate:
    """Result of one estimation: every sensor's signature and the figures of the run."""

    method: str
    sensors: dict[str, SensorSignature]
    speed_rpm: tuple[float, float]
    duration_s: float
    revolutions: int
    iterations: int
    figures: dict = field(default_factory=dict)


# --- helpers --------------------------------------------------------------------------------
def window_weights(x: np.ndarray, kind: str) -> np.ndarray:
    """Weights of the revolutions at relative positions ``x`` in [0, 1] of the recording:
    ``rect`` (equal) or ``hann`` (a taper: far lower leakage of lines away from integer orders,
    at the price of √1.5 more broadband noise; docs/calibration.md "Choices")."""
    if kind == "rect":
        return np.ones_like(x)
    if kind == "hann":
        return np.sin(np.pi * np.clip(x, 0.0, 1.0)) ** 2
    raise EstimationError(f"window '{kind}': use rect or hann")


def pole_orders(n_orders: int, pole_pairs: int) -> np.ndarray:
    """Mask of the orders 0..n_orders-1 that are multiples of the pole-pair count."""
    n = np.arange(n_orders)
    return (n % max(pole_pairs, 1)) == 0


def remove_low_orders(c: np.ndarray) -> np.ndarray:
    """``c`` without its mean and its once-per-revolution component (the unobservable part);
    along the last axis (one signature per row)."""
    c = np.asarray(c, dtype=np.float64)
    f = _rfft(c)
    f[..., :2] = 0.0
    return _irfft(f, c.shape[-1])


@dataclass
class _Track:
    """Working state of one sensor."""

    src: SensorEdges
    t: np.ndarray
    count: np.ndarray
    nominal: np.ndarray
    knot_s: float
    pos: np.ndarray                      # count mod N of every edge
    extra: np.ndarray                    # cos, sin of the nominal angle: the once-per-rev pair
    fitter: SmoothFitter                 # the speed fit at these edges, factorised once
    fit: SmoothFit | None = None
    resid: np.ndarray | None = None
    c: np.ndarray | None = None          # count space (index n mod N), per iteration


def _revolution_period_s(t: np.ndarray, count: np.ndarray, n_per_rev: int) -> float:
    span_t = float(t[-1] - t[0])
    span_n = float(count[-1] - count[0])
    if span_t <= 0 or span_n <= 0:
        raise EstimationError("edges span no time: the recording has no rotation")
    return span_t / span_n * n_per_rev


@dataclass(frozen=True)
class NominalFit:
    """The speed fit of edges' nominal angle (:func:`nominal_fit`): ``fitter`` (the
    :class:`orbitrig.calibration.speed.SmoothFitter` at the edge times, with the once-per-revolution
    pair), its ``fit`` and ``resid`` = fit(t) − nominal angle (rad per edge)."""

    fitter: SmoothFitter
    fit: SmoothFit
    resid: np.ndarray


def nominal_fit(t: np.ndarray, count: np.ndarray, edges_per_rev: int,
                knots_per_rev: float = KNOTS_PER_REV) -> NominalFit:
    """Smooth fit in time (s) of the nominal angle 2π(count − count[0])/N of edges (count
    increasing), with its once-per-revolution term, and what it leaves at each edge: the
    periodic pattern of the sensor plus noise (rad)."""
    t = np.asarray(t, dtype=np.float64)
    count = np.asarray(count, dtype=np.int64)
    N = int(edges_per_rev)
    rel = count - count[0]
    nominal = TWO_PI * rel / N
    period = (t[-1] - t[0]) / max(count[-1] - count[0], 1) * N
    fitter = SmoothFitter(t, period / knots_per_rev, extra=once_per_rev(np.mod(rel, N), N))
    fit = fitter.fit(nominal)
    return NominalFit(fitter, fit, fitter.residual(fit, nominal))


def _track(src: SensorEdges, knots_per_rev: float, prefit: NominalFit | None = None) -> _Track:
    """A sensor's working state after its first speed fit (``prefit``: that fit when the
    caller made it on these very edges, :func:`nominal_fit`)."""
    t = np.asarray(src.t, dtype=np.float64)
    count = np.asarray(src.count, dtype=np.int64)
    if t.shape != count.shape or t.ndim != 1:
        raise EstimationError(f"sensor '{src.name}': t and count must be 1-D arrays of one length")
    N = int(src.edges_per_rev)
    if N < 8:
        raise EstimationError(f"sensor '{src.name}': {N} edges per revolution is too few")
    revs = (count[-1] - count[0]) / N
    if revs < MIN_REVOLUTIONS + 1:
        raise EstimationError(f"sensor '{src.name}': {revs:.1f} revolutions recorded; a signature "
                              f"needs at least {MIN_REVOLUTIONS + 1} (record longer)")
    period = _revolution_period_s(t, count, N)
    c0 = count - count[0]
    nf = prefit if prefit is not None else nominal_fit(t, count, N, knots_per_rev)
    pos = np.mod(c0, N)
    extra = nf.fitter.X if nf.fitter.order is None else once_per_rev(pos, N)
    return _Track(src=src, t=t, count=c0, nominal=TWO_PI * c0 / N,
                  knot_s=period / knots_per_rev, pos=pos, extra=extra, fitter=nf.fitter,
                  fit=nf.fit, resid=nf.resid)


def once_per_rev(pos: np.ndarray, N: int) -> np.ndarray:
    """cos α, sin α of the nominal angle α = 2π·pos/N of edges at positions ``pos`` (count mod
    N) of the revolution, (2, n): looked up in a table of the N angles (exact to the last bit,
    where the cosine of a large unwrapped angle carries its rounding)."""
    a = TWO_PI * np.arange(N) / N
    out = np.empty((2, np.size(pos)))
    np.take(np.cos(a), pos, out=out[0])
    np.take(np.sin(a), pos, out=out[1])
    return out


def _rev_rows(count: np.ndarray, N: int, shift: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Complete revolutions of a sensor: (rev ids, index of each rev's first edge, ok mask).

    Revolution m holds the edges with floor((count + shift)/N) == m; it is complete when it has
    all N edges (then they are consecutive in the arrays)."""
    ic = count + shift
    rev = np.floor_divide(ic, N)
    if rev.size and bool(np.all(rev[1:] >= rev[:-1])):
        # counts in order (the usual case): the revolutions are runs of equal ids
        first = np.flatnonzero(np.concatenate(([True], rev[1:] != rev[:-1])))
        ids, cnt = rev[first], np.diff(np.append(first, rev.size))
    else:
        ids, first, cnt = np.unique(rev, return_index=True, return_counts=True)
    ok = cnt == N
    # complete and starting at position 0 of the revolution
    ok &= np.mod(ic[first], N) == 0
    return ids[ok], first[ok], ok


def _matrix(values: np.ndarray, first: np.ndarray, N: int) -> np.ndarray:
    """Rows of N consecutive values starting at each index of ``first``."""
    if first.size and bool(np.all(np.diff(first) == N)):
        # back-to-back revolutions (no edge missing between them): a view, no copy
        return values[first[0]:first[0] + first.size * N].reshape(first.size, N)
    return values[first[:, None] + np.arange(N)[None, :]]


def _spline_pass(tr: _Track) -> None:
    """Fit θ(t) to nominal + current signature (with the once-per-revolution component as its
    own regressor pair), and refresh the residual θ̂(t_n) − α_n."""
    y = tr.nominal if tr.c is None else tr.nominal + tr.c[tr.pos]
    tr.fit = tr.fitter.fit(y)
    tr.resid = tr.fitter.residual(tr.fit, tr.nominal)


def _speed_range(tracks: Sequence[_Track]) -> tuple[float, float]:
    lo, hi = math.inf, 0.0
    for tr in tracks:
        g = np.linspace(tr.t[0], tr.t[-1], 512)
        rpm = np.abs(tr.fit.derivative(g)) * 60.0 / TWO_PI
        lo, hi = min(lo, float(rpm.min())), max(hi, float(rpm.max()))
    return lo, hi


# --- the combination steps ------------------------------------------------------------------
@dataclass
class _Revs:
    """Complete revolutions shared by the tracks, in a common frame."""

    shifts: list[int]
    frac: np.ndarray            # fractional timing offset of each track (edges)
    rows: list[np.ndarray]      # per track: index of the first edge of each common revolution
    weights: list[np.ndarray]   # per track: weight of each of its revolutions


def _common_revs(tracks: Sequence[_Track], window: str, joint: bool) -> _Revs:
    N = tracks[0].src.edges_per_rev
    shifts, frac = [0], [0.0]
    if joint:
        ref = tracks[0]
        for tr in tracks[1:]:
            # timing offset: sensor 0's smooth count at sensor k's edges minus sensor k's count
            sel = (tr.t >= ref.t[0]) & (tr.t <= ref.t[-1])
            if sel.sum() < N:
                raise EstimationError(f"sensors '{ref.src.name}' and '{tr.src.name}' do not "
                                      "overlap in time by one revolution")
            o = float(np.mean(ref.fit(tr.t[sel]) - tr.fit(tr.t[sel]))) * N / TWO_PI
            s = int(round(o))
            shifts.append(s)
            frac.append(o - s)
    else:
        shifts = [0] * len(tracks)
        frac = [0.0] * len(tracks)
    per = [_rev_rows(tr.count, N, s) for tr, s in zip(tracks, shifts)]
    if joint:
        common = per[0][0]
        for ids, _, _ in per[1:]:
            common = np.intersect1d(common, ids)
        rows = [first[np.isin(ids, common)] for ids, first, _ in per]
    else:
        rows = [first for _, first, _ in per]
    if min(r.size for r in rows) < MIN_REVOLUTIONS:
        raise EstimationError(f"only {min(r.size for r in rows)} complete revolutions (without a "
                              f"missing edge) in the recording; a signature needs "
                              f"{MIN_REVOLUTIONS}: record longer or with fewer gaps")
    if joint:
        # weights over the time span of the revolutions (the same for all sensors)
        tr0 = tracks[0]
        tmid = tr0.t[rows[0] + N // 2]
        x = (tmid - tr0.t[0]) / max(tr0.t[-1] - tr0.t[0], 1e-12)
        w = window_weights(_stretch(x), window)
        return _Revs(shifts, np.asarray(frac), rows, [w] * len(tracks))
    ws = []
    for tr, r in zip(tracks, rows):
        tmid = tr.t[r + N // 2]
        x = (tmid - tr.t[0]) / max(tr.t[-1] - tr.t[0], 1e-12)
        ws.append(window_weights(_stretch(x), window))
    return _Revs(shifts, np.asarray(frac), rows, ws)


def _stretch(x: np.ndarray) -> np.ndarray:
    """Map the revolutions' relative centres so the taper spans exactly the first to the last
    revolution used (its end weights then fall on half a revolution outside them)."""
    if x.size < 2:
        return np.full_like(x, 0.5)
    lo, hi = float(x.min()), float(x.max())
    m = x.size
    return (x - lo) / (hi - lo) * (m - 1) / (m + 1) + 1.0 / (m + 1)


def _weighted_mean(rows: np.ndarray, w: np.ndarray) -> np.ndarray:
    return np.tensordot(w, rows, axes=(0, 0)) / w.sum()


def _weighted_se(per_rev: np.ndarray, mean: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Standard error of a weighted mean over revolutions, from their scatter."""
    m = w.size
    dev = per_rev - mean[None, :]
    var = np.tensordot(w ** 2, dev ** 2, axes=(0, 0)) / w.sum() ** 2
    return np.sqrt(var * m / max(m - 1, 1))


#: what a combination step returns: each track's correction (count space, rad per edge) and
#: a function that gives their uncertainties (only the last backfit iteration's are needed)
_Combined = tuple[list[np.ndarray], Callable[[], list[np.ndarray]]]


def _combine_single(tracks: Sequence[_Track], revs: _Revs) -> _Combined:
    cs, pending = [], []
    for tr, rows, w in zip(tracks, revs.rows, revs.weights):
        N = tr.src.edges_per_rev
        f = _rfft(_matrix(tr.resid, rows, N))
        f[:, :2] = 0.0
        c = _irfft(np.einsum("m,mn->n", w, f) / w.sum(), N)
        cs.append(c)
        pending.append((f, c, w, N))
    return cs, lambda: [_weighted_se(_irfft(f, N), c, w) for f, c, w, N in pending]


def ring_shift(za: np.ndarray, zb: np.ndarray, use: np.ndarray, N: int) -> float:
    """Shift δ (edges, real, 0 ≤ δ < N) with zb(n) ≈ za(n)·exp(2πi n δ/N) on the orders
    ``use``: the peak of the band-limited cross-correlation, refined to a fraction of an edge."""
    x = np.where(use, zb * np.conj(za), 0.0)
    xc = _irfft(np.conj(x), N)             # xc[d] = Re Σ x(n) e^{-2πi n d/N} (up to scale)
    k0 = int(np.argmax(xc))
    # golden-section refinement within ±1 edge of the best lag (48 steps: 2e-10 edges)
    peak = golden_peak(np.ascontiguousarray(x, dtype=np.complex128), N, k0 - 1.0, k0 + 1.0, 48)
    return float(np.mod(peak, N))


#: Taylor terms of the band-limited evaluation off the grid (|n·δ| ≤ 0.5 → error < 1e-7·|c|)
_TAYLOR_TERMS = 9


@functools.lru_cache(maxsize=8)
def _taylor_multipliers(n_ord: int) -> np.ndarray:
    """(i·n)^m / m! for the Taylor terms m and orders n (read-only)."""
    n = np.arange(n_ord)
    out = np.empty((_TAYLOR_TERMS, n_ord), dtype=np.complex128)
    out[0] = 1.0
    for m in range(1, _TAYLOR_TERMS):
        out[m] = out[m - 1] * (1j * n) / m
    out.setflags(write=False)
    return out


def _rfft(x: np.ndarray) -> np.ndarray:
    """rfft along the last axis, one thread (many rows per call: one dispatch for all)."""
    return scipy.fft.rfft(x, axis=-1, workers=1)


def _irfft(f: np.ndarray, n: int) -> np.ndarray:
    """irfft of length n along the last axis, one thread."""
    return scipy.fft.irfft(f, n, axis=-1, workers=1)


def _eval_near_grid(spec: np.ndarray, delta: np.ndarray, N: int) -> np.ndarray:
    """The band-limited function with rfft ``spec`` at the angles 2πi/N + delta[i] (rad), by
    its Taylor series around each grid point (delta is a small fraction of a grid step).
    Rows: ``spec`` (..., n_ord) and ``delta`` (..., N) with the same leading axes."""
    derivs = _irfft(_taylor_multipliers(spec.shape[-1]) * spec[..., None, :], N)
    out = derivs[..., -1, :]
    for m in range(_TAYLOR_TERMS - 2, -1, -1):      # Horner in delta
        out = derivs[..., m, :] + delta * out
    return out


#: rows evaluated together (more spill the working arrays out of the cache: measured 0.026 ms
#: per row and pass up to 6 rows, 0.044 at 9)
_ROWS = 6


def _to_uniform_rows(c: np.ndarray, iterations: int, start: np.ndarray | None = None
                     ) -> np.ndarray:
    """:func:`to_uniform` of every row of c (R, N); each row iterates until its own step is
    below 1e-14 rad, as it would alone. ``start``: a first guess (R, N), e.g. the solution for
    nearly the same c (the fixed point is the same; fewer steps reach it)."""
    if c.shape[0] > _ROWS:
        return np.concatenate([_to_uniform_rows(c[i:i + _ROWS], iterations,
                                                None if start is None else start[i:i + _ROWS])
                               for i in range(0, c.shape[0], _ROWS)])
    N = c.shape[-1]
    h = c.copy() if start is None else start.copy()
    act = np.arange(c.shape[0])
    for _ in range(iterations):
        step = c[act] - _eval_near_grid(_rfft(h[act]), c[act], N)
        h[act] += step
        act = act[np.max(np.abs(step), axis=-1) >= 1e-14]
        if not act.size:
            break
    return h


def to_uniform(c: np.ndarray, iterations: int = 12) -> np.ndarray:
    """Samples on the uniform true-angle grid of a signature observed at its edges.

    Edge i sits at the angle 2πi/N + c[i], where the sensor's reading error takes the value c[i];
    the error as a function of that angle is what the ring shares between sensors, so it is
    resampled at 2πi/N (band-limited interpolation; fixed-point iteration, which contracts by
    the signature's slope, a few per cent). ``c`` should hold orders ≥ 2 only: an order-1
    term (eccentricity, runout) moves every sensor's positions alike in ring coordinates, so
    leaving it out here and in :func:`from_uniform` is a common change of variable. A 2-D
    ``c`` is taken as one signature per row."""
    c = np.asarray(c, dtype=np.float64)
    return _to_uniform_rows(np.atleast_2d(c), iterations).reshape(c.shape)


def _from_uniform_rows(h: np.ndarray, iterations: int, start: np.ndarray | None = None
                       ) -> np.ndarray:
    """:func:`from_uniform` of every row of h (R, N), each row converging on its own
    (``start``: a first guess, as for :func:`_to_uniform_rows`)."""
    if h.shape[0] > _ROWS:
        return np.concatenate([_from_uniform_rows(h[i:i + _ROWS], iterations,
                                                  None if start is None else start[i:i + _ROWS])
                               for i in range(0, h.shape[0], _ROWS)])
    N = h.shape[-1]
    spec = _rfft(h)
    dspec = 1j * np.arange(spec.shape[-1]) * spec
    c = h.copy() if start is None else start.copy()
    act = np.arange(h.shape[0])
    for _ in range(iterations):
        ca = c[act]
        f = ca - _eval_near_grid(spec[act], ca, N)
        step = f / (1.0 - _eval_near_grid(dspec[act], ca, N))
        c[act] = ca - step
        act = act[np.max(np.abs(step), axis=-1) >= 1e-14]
        if not act.size:
            break
    return c


def from_uniform(h: np.ndarray, iterations: int = 8) -> np.ndarray:
    """Inverse of :func:`to_uniform`: the corrections c with c[i] = h(2πi/N + c[i]) (Newton).
    A 2-D ``h`` is taken as one signature per row."""
    h = np.asarray(h, dtype=np.float64)
    return _from_uniform_rows(np.atleast_2d(h), iterations).reshape(h.shape)


def _band_pool(x: np.ndarray, use: np.ndarray, band: int) -> np.ndarray:
    """Mean of x (leading axis = order) over the orders within ±band where ``use`` is true."""
    m = np.where(use.reshape((-1,) + (1,) * (x.ndim - 1)), x, 0.0)
    cs = np.concatenate([np.zeros((1,) + x.shape[1:], dtype=x.dtype), np.cumsum(m, axis=0)])
    cnt = np.concatenate([[0], np.cumsum(use)])
    idx = np.arange(x.shape[0])
    lo = np.clip(idx - band, 0, x.shape[0])
    hi = np.clip(idx + band + 1, 0, x.shape[0])
    return (cs[hi] - cs[lo]) / np.maximum(cnt[hi] - cnt[lo], 1).reshape((-1,) + (1,) * (x.ndim - 1))


def _combine_joint(tracks: Sequence[_Track], revs: _Revs, pole_pairs: int,
                   figures: dict, state: dict) -> _Combined:
    """One joint combination of the sensors' residuals (see the module docstring). ``state``
    carries the ring shifts and the ring's order-1 position term between backfit iterations:
    they are refined in the first two and then kept (they hardly move)."""
    N = tracks[0].src.edges_per_rev
    K = len(tracks)
    w = revs.weights[0]
    wsum = w.sum()
    n_ord = N // 2 + 1
    orders = np.arange(n_ord)
    pole = pole_orders(n_ord, pole_pairs)
    ring = ~pole
    ring[:2] = False
    if ring.sum() < 4:
        raise EstimationError("joint method: the ring has no orders besides the pole-pair "
                              "multiples at this edge count; use --method single")
    grid = TWO_PI * np.arange(N) / N
    shifts = np.asarray(revs.shifts)
    # common position p = (count + shift) mod N of own edge i, and the inverse map
    to_common = np.mod(np.arange(N)[None, :] - shifts[:, None], N)    # np.roll(x, +shift)
    to_own = np.mod(np.arange(N)[None, :] + shifts[:, None], N)       # np.roll(x, -shift)
    rows_k = np.arange(K)[:, None]
    # per-revolution spectra of the residuals in the common (shaft-angle) frame: (K, M, n_ord)
    R = np.stack([_matrix(tr.resid, rows, N) for tr, rows in zip(tracks, revs.rows)])
    raw = _rfft(R)
    means = np.einsum("m,kmn->kn", w, R) / wsum
    means = remove_low_orders(means[rows_k, to_own])
    ramp = np.exp(-2j * np.pi * np.outer(revs.frac, orders) / N)      # (K, n_ord)
    undo = np.conj(ramp)
    # mean and covariance of the per-revolution scatter (noise and non-synchronous motion);
    # the grid offsets below are the same for every revolution, so they do not change it
    zbar0, C = revolution_scatter(raw, ramp, w)

    def grid_offsets(amp: np.ndarray) -> np.ndarray:
        """Per sensor, rfft of (uniform-grid samples − edge values) in the common frame, for the
        ring's once-per-revolution term ``amp[..., k]`` (own frame) in the edge positions; a
        leading axis of ``amp`` gives several at once, (..., K, n_ord)."""
        once = np.real(amp[..., None] * np.exp(1j * grid))
        target = means + once
        flat = target.reshape(-1, N)
        # the last pass resampled nearly the same targets (the backfitting moves them less
        # each pass): its solution, moved by the change of target, starts the iteration
        prev = state.get("uniform")
        start = None
        if prev is not None and prev[0].shape == flat.shape:
            start = prev[1] + (flat - prev[0])
        h = _to_uniform_rows(flat, 12, start)
        if flat.shape[0] == K:
            state["uniform"] = (flat, h)
        d = (h - flat).reshape(target.shape)
        return _rfft(d[..., rows_k, to_common]) * ramp

    m_eff = wsum ** 2 / np.sum(w ** 2)
    cov = _band_pool(C, ring, COV_BAND) / m_eff
    scale = np.real(np.trace(cov, axis1=1, axis2=2)) / K
    cov = cov + (COV_RIDGE * np.maximum(scale, 1e-300))[:, None, None] * np.eye(K)
    idx = np.flatnonzero(ring)
    cov_r = cov[idx]
    # The non-synchronous motion of a defect pushes the shaft along one direction: its share of
    # every order's scatter is one fixed vector across the sensors. The scatter understates how
    # much of it leaks into the averages near integer orders, so when one direction clearly
    # dominates (over all ring orders, each normalised) it is projected out altogether.
    shape = np.sum(C[idx] / np.maximum(np.real(np.einsum("nkk->n", C[idx])), 1e-300)[:, None, None],
                   axis=0)
    lam, vec = np.linalg.eigh(shape)
    figures["scatter_eigen_ratio"] = float(lam[-1] / max(lam[0], 1e-300))
    cov_scatter = cov_r
    u = None
    if K >= 3 and lam[-1] > DEFLATE_RATIO * max(lam[0], 1e-300):
        u = vec[:, -1]
        big = 1e6 * np.maximum(np.real(np.einsum("nkk->n", cov_r)), 1e-300)
        cov_r = cov_r + big[:, None, None] * np.outer(u, np.conj(u))[None]
        figures["nuisance_direction"] = np.abs(u).tolist()
    Vi0 = np.linalg.inv(cov_r)

    def metric(phi_r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """V⁻¹φ and the GLS metric that ignores the common ring, V⁻¹ − V⁻¹φφᴴV⁻¹/φᴴV⁻¹φ."""
        Viphi = (Vi0 @ phi_r[:, :, None])[:, :, 0]
        den = np.real(np.sum(np.conj(phi_r) * Viphi, axis=1))
        return Viphi, Vi0 - (Viphi[:, :, None] * np.conj(Viphi)[:, None, :]) / den[:, None, None]

    def quad(a: np.ndarray, M: np.ndarray, b: np.ndarray) -> float:
        """Re Σ_n a(n)ᴴ M(n) b(n)."""
        return float(np.real(np.sum(np.conj(a) * (M @ b[:, :, None])[:, :, 0])))

    # Ring shifts δ_k (against the first sensor) and the ring's once-per-revolution term a1 in
    # the edge positions, alternately: δ from the averages on the uniform grid, a1 as the least
    # misfit of the common-ring model (linear in its two real parameters, Gauss–Newton).
    a1 = state.get("a1", 0.0 + 0.0j)
    eps = 1e-5
    delta = state.get("delta", np.zeros(K))
    offsets = grid_offsets(a1 * np.exp(2j * np.pi * (delta + shifts + revs.frac) / N)) \
        if "a1" in state else np.zeros_like(zbar0)
    # one Gauss–Newton step in each of the first two passes: the second pass's step, on the
    # refitted residuals, lands where it lands whatever the first pass ended on (measured:
    # two or three steps in the first pass change the corrections by < 1e-10 rad)
    refine = 1 if state.get("passes", 0) < 2 else 0
    state["passes"] = state.get("passes", 0) + 1
    for _ in range(refine):
        zbar = zbar0 + offsets
        for k in range(1, K):
            delta[k] = ring_shift(zbar[0], zbar[k], ring, N)
        phi = np.exp(2j * np.pi * np.outer(delta, orders) / N)      # (K, n_ord)
        own1 = np.exp(2j * np.pi * (delta + shifts + revs.frac) / N)
        _, Mproj = metric(phi[:, idx].T)
        # the model at a1 and at a1 + ε, a1 + iε in one batch (finite-difference Jacobian)
        go = grid_offsets(np.stack([a1 * own1, (a1 + eps) * own1, (a1 + 1j * eps) * own1]))
        base = go[0]
        cols = [((go[j] - base) / eps)[:, idx].T for j in (1, 2)]
        r0 = (zbar0 + base)[:, idx].T
        Araw = np.array([[quad(ci, Mproj, cj) for cj in cols] for ci in cols])
        brhs = -np.array([quad(ci, Mproj, r0) for ci in cols])
        try:
            step = np.linalg.solve(Araw, brhs)
        except np.linalg.LinAlgError:
            break
        a1 = a1 + step[0] + 1j * step[1]
        offsets = grid_offsets(a1 * own1)
    state["a1"], state["delta"] = a1, delta.copy()
    phi = np.exp(2j * np.pi * np.outer(delta, orders) / N)
    own1 = np.exp(2j * np.pi * (delta + shifts + revs.frac) / N)
    phi_r = np.ascontiguousarray(phi[:, idx].T)
    Viphi, Mproj = metric(phi_r)
    figures["ring_order1_rad"] = float(abs(a1))
    zbar = zbar0 + offsets
    if u is not None:
        # how much of the nuisance direction really is in the averages: the part of them along
        # u that the ring (fitted without that direction) does not explain, pooled over orders
        g_inf = Viphi / np.sum(np.conj(phi_r) * Viphi, axis=1)[:, None]
        zr0 = zbar[:, idx].T
        r = zr0 - phi_r * np.sum(np.conj(g_inf) * zr0, axis=1)[:, None]
        ru = np.abs(r @ np.conj(u)) ** 2 - np.real(
            np.sum(np.conj(u)[None, :] * (cov_scatter @ u), axis=1))
        full = np.zeros(n_ord)
        full[idx] = np.maximum(ru, 0.0)
        sig_u = _band_pool(full, ring, NUISANCE_BAND)[idx]
        cov_r = cov_scatter + sig_u[:, None, None] * np.outer(u, np.conj(u))[None]
        figures["nuisance_rms_rad"] = float(np.sqrt(2.0 * np.sum(sig_u)) / N)
    cov_r = np.ascontiguousarray(cov_r)

    def solve(zr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Estimator L per ring order and the sensor-specific variance τ² (per order band) for
        the averages ``zr`` (n, K): τ² from what the common-ring model leaves beyond noise
        (:func:`orbitrig.calibration.orders.ring_estimators`)."""
        return ring_estimators(cov_r, phi_r, np.ascontiguousarray(zr), idx, ring, COV_BAND)

    def apply(L: np.ndarray, z: np.ndarray) -> np.ndarray:
        """L(n) z(n) per order, z (n, K)."""
        return (L @ z[:, :, None])[:, :, 0]

    # The interpolation error of a sensor sees the field angle, which the ring distorts: a part
    # ε_k(α + σ(α)) − ε_k(α) then lies at ring orders and differs between sensors. It is
    # predicted from the estimate itself (the sensor's pole-order part, shifted by its
    # ring-order part) as x_k, and enters the model as β·x_k with β fitted to the averages
    # (1 when the interpolator works on the field angle, 0 when it does not). β and x_k are
    # found alternately: three rounds from nothing in the first pass; later passes start from
    # the last pass's term, which the backfitting hardly moves, and take one (measured: the
    # corrections move by < 1e-10 rad against three rounds from nothing in every pass).
    zr = zbar[:, idx].T
    cross = state.get("cross", np.zeros((K, idx.size), dtype=np.complex128))
    beta = 0.0
    for _ in range(1 if "cross" in state else 3):
        L, tau2 = solve(zr - cross.T)
        model = apply(L, zr - cross.T) + cross.T
        spec = zbar.copy()
        spec[:, :2] = 0.0
        spec[:, idx] = model.T
        h_own = _irfft(spec * undo, N)[rows_k, to_own]
        f = _rfft(h_own)
        pole_part = np.where(pole, f, 0.0)
        pole_part[:, :2] = 0.0
        ring_part = _irfft(np.where(pole, 0.0, f), N)
        x = _eval_near_grid(pole_part, -ring_part, N) - _irfft(pole_part, N)
        x_raw = (_rfft(x[rows_k, to_common]) * ramp)[:, idx]
        # β: least misfit of the common-ring model for z − β·x (GLS metric of the scatter)
        xr = x_raw.T
        num = quad(xr, Mproj, zr)
        den = quad(xr, Mproj, xr)
        beta = float(np.clip(num / den, -2.0, 2.0)) if den > 0 else 0.0
        cross = beta * x_raw
    state["cross"] = cross
    L, tau2 = solve(zr - cross.T)
    model = apply(L, zr - cross.T) + cross.T
    figures["cross_term_beta"] = beta
    figures["cross_term_rms_rad"] = float(np.sqrt(2.0 * np.sum(np.abs(cross) ** 2) / K) / N)
    figures["ring_shift_edges"] = delta.tolist()
    # what a purely common ring leaves in the averages (relative): model consistency
    pure = np.sum(np.conj(Viphi) * (zr - cross.T), axis=1) / np.real(
        np.sum(np.conj(phi_r) * Viphi, axis=1))
    figures["ring_model_misfit"] = float(np.sqrt(
        np.sum(np.abs(zr - cross.T - phi_r * pure[:, None]) ** 2)
        / max(np.sum(np.abs(zr) ** 2), 1e-300)))
    figures["sensor_specific_rms_rad"] = float(np.sqrt(np.sum(tau2) * 2.0) / N * K ** 0.5)
    gain = np.real(np.einsum("nkl,nlm,nkm->n", L, cov_r, np.conj(L)))
    figures["joint_variance_ratio"] = float(gain.sum() / max(np.real(
        np.einsum("nkk->n", cov_r)).sum(), 1e-300))
    spec_bar = zbar.copy()
    spec_bar[:, :2] = 0.0
    spec_bar[:, idx] = model.T
    h_common = _irfft(spec_bar * undo, N)
    # common position p = (count + shift) mod N -> own edge order; then from the uniform grid
    # back to the edges (with the ring's order-1 term in the positions)
    h_own = h_common[rows_k, to_own] + np.real((a1 * own1)[:, None] * np.exp(1j * grid))
    prev = state.get("edges")
    start = prev[1] + (h_own - prev[0]) if prev is not None else None
    c_raw = _from_uniform_rows(h_own, 8, start)
    state["edges"] = (h_own, c_raw)
    c_own = remove_low_orders(c_raw)

    def uncertainties() -> list[np.ndarray]:
        """Per sensor, the standard error of each edge's estimate from the per-revolution
        scatter (the same linear estimator applied to each revolution; the grid offsets and
        the fixed cross term are common to all revolutions and drop out)."""
        dev = raw * ramp[:, None, :] - zbar0[:, None, :]
        dev[:, :, :2] = 0.0
        Dr = np.ascontiguousarray(dev[:, :, idx].transpose(2, 0, 1))     # (n, K, M)
        dev[:, :, idx] = (L @ Dr).transpose(1, 2, 0)
        per_rev_dev = _irfft(dev * undo[:, None, :], N)                   # (K, M, N)
        out = []
        for k in range(K):
            se = _weighted_se(per_rev_dev[k], np.zeros(N), w)
            out.append(se[to_own[k]])
        return out

    return [c_own[k] for k in range(K)], uncertainties


# --- origin, direction, table order ---------------------------------------------------------
def origin_feature(c: np.ndarray, pole_pairs: int) -> np.ndarray:
    """The ring's low-order profile used to fix the revolution origin: orders 2 … P/2 of ``c``
    without the pole-pair multiples (P = pole pairs; at least order 2 and 3)."""
    N = c.size
    f = np.fft.rfft(c)
    keep = np.zeros(f.size, dtype=bool)
    top = max(3, pole_pairs // 2)
    keep[2:min(top, f.size - 1) + 1] = True
    keep &= ~pole_orders(f.size, pole_pairs) | (np.arange(f.size) < 2)
    keep[:2] = False
    return np.fft.irfft(np.where(keep, f, 0.0), N)


def _to_table(c_count: np.ndarray, u_count: np.ndarray, direction: int,
              pole_pairs: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Count-space estimate (nominal increasing with the count) -> table order.

    Returns (corrections, uncertainty, origin_count): table edge j is the edge with
    count ≡ origin_count + direction·j (mod N)."""
    N = c_count.size
    j = np.arange(N)
    src = np.mod(direction * j, N)
    ring = direction * c_count[src]        # physical correction, ring order from the count-0 edge
    ring_u = u_count[src]
    j0 = int(np.argmax(origin_feature(ring, pole_pairs)))
    order = np.mod(j + j0, N)
    origin_count = int(np.mod(direction * j0, N))
    return ring[order], ring_u[order], origin_count


def _level0(src: SensorEdges, origin_count: int, direction: int) -> int | None:
    if src.level is None:
        return None
    lv = np.asarray(src.level).astype(np.int64)
    if lv.size < 2 or np.mean(lv[1:] != lv[:-1]) < 0.9:
        return None
    # level after the edge with count n: lv[0] xor (n mod 2) (levels alternate)
    lvl = int(lv[0] ^ (origin_count & 1))
    # in reverse rotation the same ring edge is crossed the other way
    return lvl if direction > 0 else 1 - lvl


def _ring_shifts(tracks: Sequence[_Track], window: str, pole_pairs: int) -> tuple[np.ndarray, _Revs]:
    """Ring shift δ_k (edges, common frame) of every sensor against the first, from the
    synchronous averages of the current residuals."""
    revs = _common_revs(tracks, window, joint=True)
    N = tracks[0].src.edges_per_rev
    n_ord = N // 2 + 1
    orders = np.arange(n_ord)
    ring = ~pole_orders(n_ord, pole_pairs)
    ring[:2] = False
    w = revs.weights[0]
    z = []
    for k, (tr, rows) in enumerate(zip(tracks, revs.rows)):
        m = _weighted_mean(_matrix(tr.resid, rows, N), w)
        z.append(np.fft.rfft(m) * np.exp(-2j * np.pi * orders * revs.frac[k] / N))
    delta = np.array([0.0] + [ring_shift(z[0], zk, ring, N) for zk in z[1:]])
    return delta, revs


def layout_direction(delta: np.ndarray, angles_rad: Sequence[float],
                     N: int) -> tuple[int | None, list[float]]:
    """Direction of rotation from the ring shifts between sensors and their rig angles.

    With the convention of Eq. 14 (sensor k reads the ring at θ0 + θ_k*), a ring feature reaches
    sensor k a shaft angle θ_k − θ_0 before sensor 0 when θ0 increases, so δ_k ≈ +N(θ_k−θ_0)/2π;
    when θ0 decreases, δ_k ≈ −N(θ_k−θ_0)/2π. Returns (+1, −1 or None when the layout cannot
    tell, e.g. two sensors 180° apart) and the measured sensor angles (deg) for that sign."""
    th = np.asarray(angles_rad, dtype=np.float64)
    nominal = N * (th - th[0]) / TWO_PI

    def dist(a: np.ndarray) -> np.ndarray:
        return np.abs(np.mod(a + N / 2, N) - N / 2)

    e_plus = float(np.sum(dist(delta - nominal)))
    e_minus = float(np.sum(dist(delta + nominal)))
    d: int | None
    if abs(e_plus - e_minus) < 2.0 * max(1, len(delta) - 1):
        d = None
    else:
        d = 1 if e_plus < e_minus else -1
    sign = 1 if d in (None, 1) else -1
    meas = []
    for k in range(len(delta)):
        dev = np.mod(sign * delta[k] - nominal[k] + N / 2, N) - N / 2
        meas.append(float(np.degrees(th[k] + dev * TWO_PI / N)))
    return d, meas


#: a lag counts as a repeat of the per-edge pattern when its agreement is within this fraction
#: of the best lag's (docs/calibration.md "Methods" gives the measured spread)
PERIOD_TOLERANCE = 0.02
#: orders of the expected revolution below which the period check never looks: the mean,
#: order 1 and the speed fit's leftovers, none of which belong to the signature
PERIOD_LOW_ORDER = 1.5


@dataclass(frozen=True)
class PeriodCheck:
    """Where the per-edge pattern repeats (edges).

    ``period``: the data's period, the greatest common divisor of the lags in
    [expected/2, 2·expected] at which the pattern repeats (agreement within
    :data:`PERIOD_TOLERANCE` of the best); ``best``: the lag of best agreement (often 2·period:
    a pattern that repeats every N edges also repeats every 2N); ``rho_best``/``rho_expected``:
    the agreement there and at the expected edges per revolution (see
    :func:`revolution_period`); ``pole_period``: edges per pole pair (0: unknown)."""

    expected: int
    period: int
    best: int
    rho_best: float
    rho_expected: float
    pole_period: int = 0

    @property
    def ok(self) -> bool:
        """True when the data agree with the expected edges per revolution, or cannot tell: a
        ring without pole-pitch errors repeats every pole pair, which verifies no edge count."""
        if self.period == self.expected:
            return True
        return self.pole_period > 0 and self.pole_period % self.period == 0


@functools.lru_cache(maxsize=4)
def _lag_table(n: int, lo: int, hi: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The candidate periods lo..hi, and for each of their multiples j·P (j = 1 .. with a whole
    stretch of overlap in n samples) its period's index and the lag (read-only; the sensors
    of one recording share it)."""
    periods = np.arange(lo, hi + 1)
    multiples = n // periods - 1
    which = np.repeat(np.arange(periods.size), multiples)
    j = np.arange(which.size) - np.repeat(np.cumsum(multiples) - multiples, multiples) + 1
    lags = j * periods[which]
    for a in (periods, which, lags):
        a.setflags(write=False)
    return periods, which, lags


def revolution_period(resid: np.ndarray, expected: int, pole_pairs: int = 0) -> PeriodCheck:
    """The revolution period in edges of one contiguous run's per-edge residual (rad).

    The residual holds the signature and the shaft's motion; the motion can be as large as the
    signature (a defect's orbit on the physics model) and is itself periodic in edges (a
    defect's pulse train repeats every N/f edges at the fault order f: a lag of 7 pulses,
    808 edges at f = 6.654, then looks like a revolution). Two things keep it out:

    * only orders above P/2 (P = ``pole_pairs``; at least :data:`PERIOD_LOW_ORDER`) are
      compared: the ring's pattern is broadband there (the pole-pitch errors' upper
      harmonics, each pole pair's interpolation error), while a bearing's motion lives mostly
      at its fault orders' first harmonics;
    * a lag P's agreement is the mean correlation between all pairs of P-edge stretches (every
      lag jP with a whole stretch of overlap: their products over their energies), not the
      correlation at P alone, in which a line at the fault order weighs cos(2π·0.654) = −0.56
      one revolution apart and −0.36 two apart; over all pairs, motion that does not repeat
      every P edges averages out as 1/revolutions.

    The period is the greatest common divisor of the lags in [expected/2, 2·expected] whose
    agreement is within :data:`PERIOD_TOLERANCE` of the best (a pattern that repeats every N
    edges repeats every 2N too); with ``pole_pairs``, a pattern that repeats every pole pair (a
    ring without pole-pitch errors) verifies nothing and passes."""
    r = np.asarray(resid, dtype=np.float64)
    n = r.size
    hi = min(2 * expected, n // 2)
    lo = max(expected // 2, 2)
    if hi <= lo or hi < expected:
        raise EstimationError(f"{n} edges without a gap are too few to find the revolution "
                              f"period (need {2 * expected})")
    f = _rfft(r)
    low = max(PERIOD_LOW_ORDER, pole_pairs / 2.0)
    f[:min(int(math.ceil(low * n / expected)), f.size - 1)] = 0.0
    r = _irfft(f, n)
    # linear (not circular) autocorrelation: any transform length ≥ 2n − 1
    m = scipy.fft.next_fast_len(2 * n - 1, real=True)
    f = scipy.fft.rfft(r, m, workers=1)
    ac = _irfft(f * np.conj(f), m)[:n]
    e = np.concatenate(([0.0], np.cumsum(r * r)))
    lag = np.arange(n)
    norm = np.sqrt(np.maximum(e[n - lag] * (e[n] - e[lag]), 0.0))   # energies of the overlaps
    periods, which, lags = _lag_table(n, lo, hi)
    rho = np.bincount(which, ac[lags], periods.size) / np.maximum(
        np.bincount(which, norm[lags], periods.size), 1e-300)
    i = int(np.argmax(rho))
    repeats = periods[rho >= rho[i] - PERIOD_TOLERANCE * abs(rho[i])]
    period = int(np.gcd.reduce(repeats))
    pole = expected // pole_pairs if pole_pairs > 0 and expected % pole_pairs == 0 else 0
    return PeriodCheck(expected, period, int(periods[i]), float(rho[i]),
                       float(rho[expected - lo]), pole)


def fft_friendly_length(n: int) -> int:
    """The largest length ≤ n whose prime factors are 2, 3, 5, 7 and 11: an FFT of it is
    several times faster than one of a length with a large prime factor (the longest run of a
    recording has any length). Measured: at most 1.6 % shorter for 10⁴ ≤ n < 10⁵ (0.2 % on
    average), 2.0 % for 10³ ≤ n < 10⁴."""
    for m in range(n, max(n - n // 50 - 64, 1), -1):
        k = m
        for p in (2, 3, 5, 7, 11):
            while k % p == 0:
                k //= p
        if k == 1:
            return m
    return n


# --- public entry points --------------------------------------------------------------------
def _converged(change: float, previous: float, tol_rad: float) -> bool:
    """Whether the backfitting has converged: the last pass moved no correction by ``tol_rad``,
    or what the passes still to come would move it, at the rate of the last two (the
    alternation converges geometrically, each pass by a few per cent of the one before), is
    below it."""
    if change < tol_rad:
        return True
    if not (math.isfinite(previous) and previous > 0):
        return False
    rate = change / previous
    return rate < 0.5 and change * rate / (1.0 - rate) < tol_rad


def check_options(method: str, knots_per_rev: float, window: str) -> None:
    """Refuse an unknown method or window and a speed fit with too many knots (one line)."""
    if method not in ("single", "joint"):
        raise EstimationError(f"method '{method}': use single or joint")
    if not 1.5 <= knots_per_rev <= 4.5:
        raise EstimationError(f"knots_per_rev {knots_per_rev}: use 1.5 to 4.5 (more knots follow "
                              "the signature's low orders and the estimate stops converging)")
    window_weights(np.zeros(1), window)


def estimate(sensors: Sequence[SensorEdges], method: str = "joint", pole_pairs: int = 1,
             direction: int | None = None, knots_per_rev: float = KNOTS_PER_REV, window: str = "rect",
             max_iter: int = 40, tol_rad: float = 1e-10) -> SignatureEstimate:
    """Estimate every sensor's signature (rad per edge, table order) from one recording.

    ``sensors``: each sensor's edge times and numbers (:class:`SensorEdges`); ``method``:
    ``single`` (each sensor alone) or ``joint`` (all sensors together; needs ≥ 2 sensors with
    one edge count); ``pole_pairs``: of the ring (orders that are its multiples are each
    sensor's own in the joint method); ``direction``: +1 if the angle increased during the
    recording, −1 if it decreased (:func:`orbitrig.calibration.angle.detect_direction`);
    ``knots_per_rev``: spline knots per revolution of the speed fit; ``window``: taper of the
    synchronous average over revolutions (``rect``: equal weights, or ``hann``); the
    backfitting stops after ``max_iter`` passes or when the corrections have converged to
    ``tol_rad`` (rad)."""
    return estimate_prefitted(sensors, None, method, pole_pairs, direction, knots_per_rev,
                              window, max_iter, tol_rad)


def estimate_prefitted(sensors: Sequence[SensorEdges], prefits: Sequence[NominalFit | None] | None,
                       method: str = "joint", pole_pairs: int = 1, direction: int | None = None,
                       knots_per_rev: float = KNOTS_PER_REV, window: str = "rect",
                       max_iter: int = 40, tol_rad: float = 1e-10) -> SignatureEstimate:
    """Estimate every sensor's signature (rad per edge, table order) from one recording, as
    :func:`estimate` (the same arguments), with the first speed fit of some sensors already
    made: ``prefits[k]`` is :func:`nominal_fit` of sensor k's very ``t`` and ``count`` with
    these ``knots_per_rev`` (what the period check of the procedure computes), or None."""
    check_options(method, knots_per_rev, window)
    if not sensors:
        raise EstimationError("no sensors to calibrate")
    if direction not in (1, -1, None):
        raise EstimationError(f"direction must be +1 or -1, got {direction}")
    if method == "joint":
        if len(sensors) < 2:
            raise EstimationError("the joint method needs at least 2 sensors; use --method single")
        ns = {s.edges_per_rev for s in sensors}
        if len(ns) != 1:
            raise EstimationError(f"the joint method needs one edge count for all sensors, got "
                                  f"{sorted(ns)}; use --method single")
    names = [s.name for s in sensors]
    if len(set(names)) != len(names):
        raise EstimationError(f"sensor names must be unique, got {names}")
    pre = list(prefits) if prefits is not None else [None] * len(sensors)
    tracks = [_track(s, knots_per_rev, p) for s, p in zip(sensors, pre)]
    figures: dict = {}
    measured: list[float] | None = None
    revs_joint = None
    same_n = len({s.edges_per_rev for s in sensors}) == 1
    if len(tracks) >= 2 and same_n:
        delta, revs_joint = _ring_shifts(tracks, window, pole_pairs)
        found, measured = layout_direction(delta, [s.angle_rad for s in sensors],
                                           sensors[0].edges_per_rev)
        figures["layout_direction"] = found
        if direction is None:
            direction = found if found is not None else 1
        elif found is not None and found != direction:
            figures["direction_conflict"] = True
    if direction is None:
        direction = 1
    # the joint revolutions of the ring-shift step are these (same fits, same window)
    revs = revs_joint if method == "joint" and revs_joint is not None else \
        _common_revs(tracks, window, joint=(method == "joint"))
    it = 0
    cs: list[np.ndarray] = []
    uncertainties: Callable[[], list[np.ndarray]] = list
    joint_state: dict = {}
    previous = math.inf
    for it in range(1, max_iter + 1):
        cs, uncertainties = (_combine_joint(tracks, revs, pole_pairs, figures, joint_state)
                             if method == "joint" else _combine_single(tracks, revs))
        change = 0.0
        for tr, c in zip(tracks, cs):
            if tr.c is not None:
                change = max(change, float(np.max(np.abs(c - tr.c))))
            else:
                change = math.inf
            tr.c = c
        for tr in tracks:
            _spline_pass(tr)
        if _converged(change, previous, tol_rad):
            break
        previous = change
    out = {}
    for tr, c, u in zip(tracks, cs, uncertainties()):
        N = tr.src.edges_per_rev
        raw = tr.resid - float(np.mean(tr.resid))
        # what the model leaves: noise, non-synchronous orbit (runout is in `once`, the fitted
        # once-per-revolution term at each edge)
        once = tr.fit.extra_coef[0] * tr.extra[0] + tr.fit.extra_coef[1] * tr.extra[1]
        after = tr.resid - tr.c[tr.pos] + once
        after -= float(np.mean(after))
        corr, unc, origin_rel = _to_table(c, u, direction, pole_pairs)
        k = names.index(tr.src.name)
        level0 = _level0(tr.src, origin_rel, direction)
        origin = int(np.mod(origin_rel + int(tr.src.count[0]), N))   # in the caller's counts
        shift = figures.get("ring_shift_edges", [0.0] * len(tracks))[k]
        out[tr.src.name] = SensorSignature(
            name=tr.src.name, edges_per_rev=N, corrections=corr, uncertainty=unc,
            origin_count=origin, level0=level0, direction=direction,
            revolutions=int(revs.rows[k].size), raw_rms_rad=float(np.sqrt(np.mean(raw ** 2))),
            residual_rms_rad=float(np.sqrt(np.mean(after ** 2))), ring_shift_edges=float(shift),
            measured_angle_deg=None if measured is None else measured[k])
    lo, hi = _speed_range(tracks)
    t_all = np.concatenate([tr.t for tr in tracks])
    figures["converged"] = bool(it < max_iter)
    return SignatureEstimate(method=method, sensors=out, speed_rpm=(lo, hi),
                             duration_s=float(t_all.max() - t_all.min()),
                             revolutions=int(min(r.size for r in revs.rows)), iterations=it,
                             figures=figures)
