"""A signature between its edges and the uniform grid of true angle.

Edge i of a sensor sits at the true angle 2πi/N + c[i]; the joint estimator compares sensors
as functions of that angle, so it resamples each average onto the grid 2πi/N
(:func:`to_uniform`) and back (:func:`from_uniform`), by band-limited interpolation evaluated
near the grid with a Taylor series."""

from __future__ import annotations

import functools

import numpy as np

from orbitrig.calibration.spectral import irfft_rows, rfft_rows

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


def eval_near_grid(spec: np.ndarray, delta: np.ndarray, N: int) -> np.ndarray:
    """The band-limited function with rfft ``spec`` at the angles 2πi/N + delta[i] (rad), by
    its Taylor series around each grid point (delta is a small fraction of a grid step).
    Rows: ``spec`` (..., n_ord) and ``delta`` (..., N) with the same leading axes."""
    derivs = irfft_rows(_taylor_multipliers(spec.shape[-1]) * spec[..., None, :], N)
    out = derivs[..., -1, :]
    for m in range(_TAYLOR_TERMS - 2, -1, -1):      # Horner in delta
        out = derivs[..., m, :] + delta * out
    return out


#: rows evaluated together (more spill the working arrays out of the cache)
_ROWS = 6


def to_uniform_rows(c: np.ndarray, iterations: int, start: np.ndarray | None = None
                     ) -> np.ndarray:
    """:func:`to_uniform` of every row of c (R, N); each row iterates until its own step is
    below 1e-14 rad, as it would alone. ``start``: a first guess (R, N), e.g. the solution for
    nearly the same c (the fixed point is the same; fewer steps reach it)."""
    if c.shape[0] > _ROWS:
        return np.concatenate([to_uniform_rows(c[i:i + _ROWS], iterations,
                                                None if start is None else start[i:i + _ROWS])
                               for i in range(0, c.shape[0], _ROWS)])
    N = c.shape[-1]
    h = c.copy() if start is None else start.copy()
    act = np.arange(c.shape[0])
    last = np.full(c.shape[0], np.inf)
    far = np.zeros(c.shape[0], dtype=bool)
    for _ in range(iterations):
        step = c[act] - eval_near_grid(rfft_rows(h[act]), c[act], N)
        size = np.max(np.abs(step), axis=-1)
        # the fixed point contracts an error at order n by |c|·n: a row whose step grows
        # (displaced by more than ~1/n rad: a strong speed-fluctuation line in the averages)
        # is solved in the edges' own domain instead, by Newton's method on the inverse map
        # (x_j = y + c(y), h(x_j) = c(y)), which contracts by the signature's slope
        grows = (size > last[act]) & (size > 1e-12)
        far[act[grows]] = True
        h[act] += np.where(grows[:, None], 0.0, step)
        last[act] = size
        act = act[(size >= 1e-14) & ~grows]
        if not act.size:
            break
    if far.any():
        h[far] = -from_uniform_rows(-c[far], iterations,
                                    None if start is None else -start[far])
    return h


def to_uniform_at(v: np.ndarray, d: np.ndarray, iterations: int,
                  start: np.ndarray | None = None) -> np.ndarray:
    """Rows (R, N): the band-limited h on the grid 2πj/N with h(2πi/N + d[i]) = v[i], the
    values ``v`` seen at edges displaced by ``d`` (rad; :func:`to_uniform_rows` is the case
    v = d). Fixed point h ← h + v − h(2πi/N + d), contracting by |d|·n at order n (``d`` a
    signature); each row until its step is below 1e-14 rad. ``start``: a first guess."""
    N = v.shape[-1]
    h = v.copy() if start is None else start.copy()
    act = np.arange(v.shape[0])
    for _ in range(iterations):
        step = v[act] - eval_near_grid(rfft_rows(h[act]), d[act], N)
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
    return to_uniform_rows(np.atleast_2d(c), iterations).reshape(c.shape)


def from_uniform_rows(h: np.ndarray, iterations: int, start: np.ndarray | None = None
                       ) -> np.ndarray:
    """:func:`from_uniform` of every row of h (R, N), each row converging on its own
    (``start``: a first guess, as for :func:`to_uniform_rows`)."""
    if h.shape[0] > _ROWS:
        return np.concatenate([from_uniform_rows(h[i:i + _ROWS], iterations,
                                                  None if start is None else start[i:i + _ROWS])
                               for i in range(0, h.shape[0], _ROWS)])
    N = h.shape[-1]
    spec = rfft_rows(h)
    dspec = 1j * np.arange(spec.shape[-1]) * spec
    c = h.copy() if start is None else start.copy()
    act = np.arange(h.shape[0])
    for _ in range(iterations):
        ca = c[act]
        f = ca - eval_near_grid(spec[act], ca, N)
        step = f / (1.0 - eval_near_grid(dspec[act], ca, N))
        c[act] = ca - step
        act = act[np.max(np.abs(step), axis=-1) >= 1e-14]
        if not act.size:
            break
    return c


def from_uniform(h: np.ndarray, iterations: int = 8) -> np.ndarray:
    """Inverse of :func:`to_uniform`: the corrections c with c[i] = h(2πi/N + c[i]) (Newton).
    A 2-D ``h`` is taken as one signature per row."""
    h = np.asarray(h, dtype=np.float64)
    return from_uniform_rows(np.atleast_2d(h), iterations).reshape(h.shape)
