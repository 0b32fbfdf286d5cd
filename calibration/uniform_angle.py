"""A signature between its edges and the uniform grid of true angle.

Edge i of a sensor sits at the true angle 2πi/N + c[i]; the joint estimator compares sensors
as functions of that angle, so it resamples each average onto the grid 2πi/N
(:func:`to_uniform`) and back (:func:`from_uniform`), by band-limited interpolation evaluated
near the grid with a Taylor series."""

from __future__ import annotations

import functools

import numba
import numpy as np

from orbitrig.calibration.spectral import irfft_rows, rfft_rows

#: Taylor terms of the band-limited evaluation off the grid (|n·δ| ≤ 0.5 → error < 1e-7·|c|)
_TAYLOR_TERMS = 9


@functools.lru_cache(maxsize=8)
def _taylor_multipliers(n_ord: int, terms: int = _TAYLOR_TERMS) -> np.ndarray:
    """(i·n)^m / m! for the Taylor terms m < ``terms`` and orders n (read-only)."""
    n = np.arange(n_ord)
    out = np.empty((terms, n_ord), dtype=np.complex128)
    out[0] = 1.0
    for m in range(1, terms):
        out[m] = out[m - 1] * (1j * n) / m
    out.setflags(write=False)
    return out


@numba.njit(cache=True, nogil=True)
def _horner(derivs: np.ndarray, delta: np.ndarray, slope: bool) -> tuple[np.ndarray, np.ndarray]:
    """Per row r and sample i, the Taylor sum Σ_{m<M} D[m]·δ^m of the terms D = derivs[r, :, i]
    at δ = delta[r, i] (M = T = derivs.shape[1], or T − 1 with ``slope``) and, with ``slope``,
    its derivative in δ, Σ_{m<M} (m + 1)·D[m + 1]·δ^m; by Horner, one sweep over the samples
    per term."""
    R, T, N = derivs.shape
    terms = T - 1 if slope else T
    out = np.empty((R, N))
    der = np.empty((R, N) if slope else (0, N))
    for r in range(R):
        for i in range(N):
            out[r, i] = derivs[r, terms - 1, i]
        if slope:
            for i in range(N):
                der[r, i] = terms * derivs[r, terms, i]
        for m in range(terms - 2, -1, -1):
            for i in range(N):
                out[r, i] = derivs[r, m, i] + delta[r, i] * out[r, i]
            if slope:
                for i in range(N):
                    der[r, i] = (m + 1) * derivs[r, m + 1, i] + delta[r, i] * der[r, i]
    return out, der


def _taylor_sums(spec: np.ndarray, delta: np.ndarray, N: int, slope: bool
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The Taylor terms of ``spec`` (..., n_ord) at the grid, summed at the displacements
    ``delta`` (..., N): the value and, with ``slope``, the derivative (rows flattened)."""
    terms = _TAYLOR_TERMS + (1 if slope else 0)
    derivs = irfft_rows(_taylor_multipliers(spec.shape[-1], terms) * spec[..., None, :], N)
    lead = derivs.shape[:-2]
    d = np.ascontiguousarray(np.broadcast_to(delta, lead + (N,)), dtype=np.float64)
    out, der = _horner(derivs.reshape(-1, terms, N), d.reshape(-1, N), slope)
    return out.reshape(lead + (N,)), der.reshape(lead + (N,)) if slope else der


def eval_near_grid(spec: np.ndarray, delta: np.ndarray, N: int) -> np.ndarray:
    """The band-limited function with rfft ``spec`` at the angles 2πi/N + delta[i] (rad), by
    its Taylor series around each grid point (delta is a small fraction of a grid step).
    Rows: ``spec`` (..., n_ord) and ``delta`` (..., N) with the same leading axes."""
    return _taylor_sums(spec, delta, N, False)[0]


def eval_near_grid_with_slope(spec: np.ndarray, delta: np.ndarray, N: int
                              ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`eval_near_grid` and the function's derivative (per rad) at the same angles, from
    one set of Taylor terms (the derivative's series is the value's, one term further)."""
    return _taylor_sums(spec, delta, N, True)


#: a row of the resampling has converged when its last step is below this (rad)
STEP_TOL = 1e-14

#: rows evaluated together (more spill the working arrays out of the cache)
_ROWS = 6


def _first_order_inverse(r: np.ndarray, d: np.ndarray, N: int) -> np.ndarray:
    """r − d·r′ (r′ the band-limited derivative of the rows r): the inverse, to first order in
    the displacement d, of evaluating at the displaced angles (h ↦ h(2πi/N + d[i]) ≈ h + d·h′).
    As the step of the resampling's fixed point, it leaves an error of order (n·d)² where
    the plain step leaves n·d: measured on the joint estimator's averages, 6 steps reach
    1e-14 rad where 12 plain ones reach 1e-12."""
    dr = irfft_rows(_taylor_multipliers(N // 2 + 1)[1] * rfft_rows(r), N)    # (i·n) r̂
    out: np.ndarray = r - d * dr
    return out


def to_uniform_rows(c: np.ndarray, iterations: int, start: np.ndarray | None = None,
                    tol: float = STEP_TOL) -> np.ndarray:
    """:func:`to_uniform` of every row of c (R, N); each row iterates until its own step is
    below ``tol`` rad, as it would alone. ``start``: a first guess (R, N), e.g. the solution for
    nearly the same c (the fixed point is the same; fewer steps reach it)."""
    if c.shape[0] > _ROWS:
        return np.concatenate([to_uniform_rows(c[i:i + _ROWS], iterations,
                                                None if start is None else start[i:i + _ROWS],
                                                tol)
                               for i in range(0, c.shape[0], _ROWS)])
    N = c.shape[-1]
    h = c.copy() if start is None else start.copy()
    act = np.arange(c.shape[0])
    last = np.full(c.shape[0], np.inf)
    far = np.zeros(c.shape[0], dtype=bool)
    for _ in range(iterations):
        ca = c[act]
        step = _first_order_inverse(ca - eval_near_grid(rfft_rows(h[act]), ca, N), ca, N)
        size = np.max(np.abs(step), axis=-1)
        # the fixed point contracts an error at order n by about (|c|·n)²: a row whose step grows
        # (displaced by more than ~1/n rad: a strong speed-fluctuation line in the averages)
        # is solved in the edges' own domain instead, by Newton's method on the inverse map
        # (x_j = y + c(y), h(x_j) = c(y)), which contracts by the signature's slope
        grows = (size > last[act]) & (size > 1e-12)
        far[act[grows]] = True
        h[act] += np.where(grows[:, None], 0.0, step)
        last[act] = size
        act = act[(size >= tol) & ~grows]
        if not act.size:
            break
    if far.any():
        h[far] = -from_uniform_rows(-c[far], iterations,
                                    None if start is None else -start[far])
    return h


def to_uniform_at(v: np.ndarray, d: np.ndarray, iterations: int,
                  start: np.ndarray | None = None, tol: float = STEP_TOL) -> np.ndarray:
    """Rows (R, N): the band-limited h on the grid 2πj/N with h(2πi/N + d[i]) = v[i], the
    values ``v`` seen at edges displaced by ``d`` (rad; :func:`to_uniform_rows` is the case
    v = d). Fixed point h ← h + P(v − h(2πi/N + d)), P the first-order inverse of the
    displacement (:func:`_first_order_inverse`), contracting by about (|d|·n)² at order n
    (``d`` a signature); each row until its step is below ``tol`` rad. ``start``: a first
    guess."""
    N = v.shape[-1]
    h = v.copy() if start is None else start.copy()
    act = np.arange(v.shape[0])
    for _ in range(iterations):
        da = d[act]
        step = _first_order_inverse(v[act] - eval_near_grid(rfft_rows(h[act]), da, N), da, N)
        h[act] += step
        act = act[np.max(np.abs(step), axis=-1) >= tol]
        if not act.size:
            break
    return h


def to_uniform(c: np.ndarray, iterations: int = 12) -> np.ndarray:
    """Samples on the uniform true-angle grid of a signature observed at its edges.

    Edge i sits at the angle 2πi/N + c[i], where the sensor's reading error takes the value c[i];
    the error as a function of that angle is what the ring shares between sensors, so it is
    resampled at 2πi/N (band-limited interpolation; fixed-point iteration with the
    displacement's first-order inverse as its step, which contracts by the square of the
    signature's slope). ``c`` should hold orders ≥ 2 only: an order-1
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
    c = h.copy() if start is None else start.copy()
    act = np.arange(h.shape[0])
    for _ in range(iterations):
        ca = c[act]
        value, slope = eval_near_grid_with_slope(spec[act], ca, N)
        step = (ca - value) / (1.0 - slope)
        c[act] = ca - step
        act = act[np.max(np.abs(step), axis=-1) >= STEP_TOL]
        if not act.size:
            break
    return c


def from_uniform(h: np.ndarray, iterations: int = 8) -> np.ndarray:
    """Inverse of :func:`to_uniform`: the corrections c with c[i] = h(2πi/N + c[i]) (Newton).
    A 2-D ``h`` is taken as one signature per row."""
    h = np.asarray(h, dtype=np.float64)
    return from_uniform_rows(np.atleast_2d(h), iterations).reshape(h.shape)
