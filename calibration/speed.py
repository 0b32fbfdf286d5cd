"""Smooth angle–time fit: the slowly varying rotation θ(t) that the signature rides on.

A least-squares cubic B-spline on uniform knots in time, with a tiny second-difference penalty
on the coefficients (a P-spline) so that knot intervals without edges (a gap in the recording)
stay well posed. The normal equations are banded (bandwidth 4); compiled passes over the
samples, knot interval by knot interval, assemble them (with the extra regressors' blocks) and
they are solved with a banded Cholesky factorisation: O(n) in the number of edges.

Why a spline in time with a few knots per revolution: the signature is periodic in angle at
orders ≥ 1 (cycles per revolution) while inertia keeps speed fluctuations well below one order;
a cubic with knot spacing h follows a fluctuation of frequency f to a relative error of about
(2π f h)⁴/384, and cannot follow the signature's orders above ~1/(2h) at all. The estimation in
:mod:`orbitrig.calibration.signature` fits the spline and the periodic signature together, so
what the spline partly absorbs at low orders is given back to the signature.

Optional extra regressors (``extra``: columns evaluated at the samples, e.g. cos α and sin α of
the nominal angle) are fitted together with the spline, exactly (block elimination of the
banded system); they model what is neither smooth nor part of the estimated signature (the
once-per-revolution component, which the spline can only half follow at a few knots per
revolution and which would otherwise leak into orders 2, 4, 5, … of the average).

:class:`SmoothFitter` holds what does not depend on the fitted values (the factorised normal
equations for given times, knots, weights and regressors), for a backfitting loop that fits
new values at the same samples many times (:mod:`orbitrig.calibration.signature`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from scipy.linalg import cho_solve_banded, cholesky_banded

from orbitrig.calibration.errors import EdgeDataError

#: the sums over samples may be reordered (vectorised): rounding-level differences only
_REASSOC = {"reassoc", "contract"}
#: relative weight of the second-difference penalty (against the mean diagonal of BᵀB)
PENALTY = 1e-7


@dataclass(frozen=True)
class SmoothFit:
    """A fitted smooth curve y(t): cubic B-spline on uniform knots plus a linear trend."""

    t0: float            # time of the first knot (s)
    h: float             # knot spacing (s)
    coef: np.ndarray     # B-spline coefficients
    slope: float         # linear trend removed before the spline fit (units of y per s)
    intercept: float
    extra_coef: np.ndarray | None = None   # coefficients of the extra regressors

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """Values of the fit at times ``t`` (s)."""
        t = np.ascontiguousarray(t, dtype=np.float64)
        return _evaluate(t.ravel(), self.t0, self.h, self.coef, self.slope, self.intercept,
                         False).reshape(t.shape)

    def derivative(self, t: np.ndarray) -> np.ndarray:
        """First derivative dy/dt at ``t`` (units of y per s)."""
        t = np.ascontiguousarray(t, dtype=np.float64)
        return _evaluate(t.ravel(), self.t0, self.h, self.coef, self.slope, self.intercept,
                         True).reshape(t.shape)


# The kernels use the B-splines times 6 (integer coefficients: no division per sample). For
# the fitter's own samples (in time order) each sample's knot interval and position in it are
# found once (:func:`_locate`); the per-fit passes then run interval by interval with that
# interval's sums in scalars, so consecutive samples do not wait on each other's stores.
@numba.njit(cache=True, nogil=True)
def _interval(t: float, t0: float, inv_h: float, n_int: int) -> tuple[int, float]:
    """Knot interval of time t (clipped to the fitted span) and the position s in it (0..1)."""
    u = (t - t0) * inv_h
    j = np.floor(u)
    if j < 0.0:
        j = 0.0
    elif j > n_int - 1:
        j = float(n_int - 1)
    return int(j), u - j


@numba.njit(cache=True, nogil=True)
def _evaluate(t: np.ndarray, t0: float, h: float, coef: np.ndarray, slope: float,
              intercept: float, derivative: bool) -> np.ndarray:
    """Spline plus trend (or their derivative) at every time of t (any order): the 4 non-zero
    uniform cubic B-splines of each sample's interval."""
    n_int = coef.size - 3
    inv_h = 1.0 / h
    out = np.empty(t.size)
    for i in range(t.size):
        j, s = _interval(t[i], t0, inv_h, n_int)
        s2 = s * s
        r = 1.0 - s
        if derivative:
            v = -r * r * coef[j] + (3.0 * s2 - 4.0 * s) * coef[j + 1] \
                + (-3.0 * s2 + 2.0 * s + 1.0) * coef[j + 2] + s2 * coef[j + 3]
            out[i] = 0.5 * v * inv_h + slope
        else:
            s3 = s2 * s
            v = r * r * r * coef[j] + (3.0 * s3 - 6.0 * s2 + 4.0) * coef[j + 1] \
                + (-3.0 * s3 + 3.0 * s2 + 3.0 * s + 1.0) * coef[j + 2] + s3 * coef[j + 3]
            out[i] = v * (1.0 / 6.0) + slope * (t[i] - t0) + intercept
    return out


@numba.njit(cache=True, nogil=True)
def _locate(t: np.ndarray, t0: float, h: float, n_int: int) -> tuple[np.ndarray, np.ndarray]:
    """Position of each sample in its knot interval (s, 0..1) and the first sample of every
    interval (starts, n_int + 1 entries); t in time order."""
    inv_h = 1.0 / h
    s = np.empty(t.size)
    starts = np.empty(n_int + 1, np.int64)
    jp = -1
    for i in range(t.size):
        j, si = _interval(t[i], t0, inv_h, n_int)
        s[i] = si
        while jp < j:
            jp += 1
            starts[jp] = i
    while jp < n_int:
        jp += 1
        starts[jp] = t.size
    return s, starts


@numba.njit(cache=True, nogil=True, inline="always")
def _b6(x: float) -> tuple[float, float, float, float]:
    """6 × the four uniform cubic B-spline values at the fraction x of an interval."""
    x2 = x * x
    x3 = x2 * x
    r = 1.0 - x
    return r * r * r, 3.0 * x3 - 6.0 * x2 + 4.0, -3.0 * x3 + 3.0 * x2 + 3.0 * x + 1.0, x3


@numba.njit(cache=True, nogil=True, fastmath=_REASSOC)
def _bt_sums(s: np.ndarray, starts: np.ndarray, v: np.ndarray, out: np.ndarray, col: int
             ) -> None:
    """out[:, col] += Bᵀv: the basis-weighted sums of v over each knot interval."""
    for j in range(starts.size - 1):
        a0 = a1 = a2 = a3 = 0.0
        for i in range(starts[j], starts[j + 1]):
            b0, b1, b2, b3 = _b6(s[i])
            a0 += v[i] * b0
            a1 += v[i] * b1
            a2 += v[i] * b2
            a3 += v[i] * b3
        out[j, col] += a0 * (1.0 / 6.0)
        out[j + 1, col] += a1 * (1.0 / 6.0)
        out[j + 2, col] += a2 * (1.0 / 6.0)
        out[j + 3, col] += a3 * (1.0 / 6.0)


@numba.njit(cache=True, nogil=True, fastmath=_REASSOC)
def _gram(s: np.ndarray, starts: np.ndarray, w: np.ndarray, X: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The banded BᵀWB (upper form for solveh_banded: ab[3 − d, j + d] = A[j, j + d]),
    BᵀWX (n_coef, q) and XᵀWX (q, q)."""
    n_int = starts.size - 1
    n_coef = n_int + 3
    q = X.shape[0]
    ab = np.zeros((4, n_coef))
    for j in range(n_int):
        # A[j + p, j + r] (r ≥ p) of this interval: a<p><r>
        a00 = a01 = a02 = a03 = a11 = a12 = a13 = a22 = a23 = a33 = 0.0
        for i in range(starts[j], starts[j + 1]):
            b0, b1, b2, b3 = _b6(s[i])
            w0 = w[i] * b0
            w1 = w[i] * b1
            w2 = w[i] * b2
            w3 = w[i] * b3
            a00 += w0 * b0
            a01 += w0 * b1
            a02 += w0 * b2
            a03 += w0 * b3
            a11 += w1 * b1
            a12 += w1 * b2
            a13 += w1 * b3
            a22 += w2 * b2
            a23 += w2 * b3
            a33 += w3 * b3
        ab[3, j] += a00
        ab[2, j + 1] += a01
        ab[1, j + 2] += a02
        ab[0, j + 3] += a03
        ab[3, j + 1] += a11
        ab[2, j + 2] += a12
        ab[1, j + 3] += a13
        ab[3, j + 2] += a22
        ab[2, j + 3] += a23
        ab[3, j + 3] += a33
    for d in range(4):
        for m in range(n_coef):
            ab[d, m] *= 1.0 / 36.0
    btx = np.zeros((n_coef, q))
    xtx = np.zeros((q, q))
    wx = np.empty(s.size)
    for c in range(q):
        for i in range(s.size):
            wx[i] = w[i] * X[c, i]
        _bt_sums(s, starts, wx, btx, c)
        for a in range(c + 1):
            acc = 0.0
            for i in range(s.size):
                acc += w[i] * X[c, i] * X[a, i]
            xtx[a, c] = acc
            xtx[c, a] = acc
    return ab, btx, xtx


@numba.njit(cache=True, nogil=True, fastmath=_REASSOC)
def _fit_sums(t: np.ndarray, s: np.ndarray, starts: np.ndarray, y: np.ndarray, w: np.ndarray,
              X: np.ndarray) -> tuple[float, float, np.ndarray, np.ndarray]:
    """The weighted straight line through (t − t[0], y) (slope, intercept: centred sums keep
    the precision of a long recording), then BᵀW r and XᵀW r of what it leaves, r."""
    t0 = t[0]
    sw = 0.0
    st = 0.0
    sy = 0.0
    for i in range(t.size):
        sw += w[i]
        st += w[i] * (t[i] - t0)
        sy += w[i] * y[i]
    tm = st / sw
    ym = sy / sw
    var = 0.0
    cov = 0.0
    for i in range(t.size):
        d = t[i] - t0 - tm
        var += w[i] * d * d
        cov += w[i] * d * (y[i] - ym)
    slope = cov / var if var > 0.0 else 0.0
    intercept = ym - slope * tm
    q = X.shape[0]
    n_int = starts.size - 1
    rhs = np.zeros((n_int + 3, 1))
    xtr = np.zeros(q)
    wr = np.empty(t.size)
    for i in range(t.size):
        wr[i] = w[i] * (y[i] - (slope * (t[i] - t0) + intercept))
    _bt_sums(s, starts, wr, rhs, 0)
    for c in range(q):
        acc = 0.0
        for i in range(t.size):
            acc += wr[i] * X[c, i]
        xtr[c] = acc
    return slope, intercept, rhs[:, 0].copy(), xtr


@numba.njit(cache=True, nogil=True, fastmath=_REASSOC)
def _residual(t: np.ndarray, s: np.ndarray, starts: np.ndarray, coef: np.ndarray, slope: float,
              intercept: float, base: np.ndarray) -> np.ndarray:
    """(spline + trend)(t) − base at the located samples."""
    t0 = t[0]
    out = np.empty(t.size)
    for j in range(starts.size - 1):
        c0 = coef[j]
        c1 = coef[j + 1]
        c2 = coef[j + 2]
        c3 = coef[j + 3]
        for i in range(starts[j], starts[j + 1]):
            b0, b1, b2, b3 = _b6(s[i])
            v = b0 * c0 + b1 * c1 + b2 * c2 + b3 * c3
            out[i] = v * (1.0 / 6.0) + slope * (t[i] - t0) + intercept - base[i]
    return out


def _add_penalty(ab: np.ndarray) -> None:
    """Second-difference penalty λ·DᵀD (bands 0..2) into the banded matrix, in place; keeps
    empty knot intervals well posed."""
    n_coef = ab.shape[1]
    lam = PENALTY * max(float(ab[3].mean()), 1e-300)
    diag = np.zeros(n_coef)
    off1 = np.zeros(n_coef - 1)
    diag[:-2] += 1.0
    diag[1:-1] += 4.0
    diag[2:] += 1.0
    off1[:-1] -= 2.0
    off1[1:] -= 2.0
    ab[3] += lam * diag
    ab[2, 1:] += lam * off1
    ab[1, 2:] += lam


class SmoothFitter:
    """The least-squares smooth fit at fixed samples (see :func:`fit_smooth`), factorised once:
    :meth:`fit` then costs a few passes over the samples for each new ``y``."""

    def __init__(self, t: np.ndarray, knot_spacing_s: float, weights: np.ndarray | None = None,
                 extra: np.ndarray | None = None) -> None:
        """``t``: sample times (s, increasing); ``knot_spacing_s`` (s); ``weights``: per-sample
        weights or None; ``extra``: (q, n) further regressors or None."""
        t = np.ascontiguousarray(t, dtype=np.float64)
        if t.ndim != 1:
            raise EdgeDataError(f"fit_smooth: t must be 1-D, got shape {t.shape}")
        if t.size < 8:
            raise EdgeDataError(f"fit_smooth: {t.size} samples are too few for a smooth fit "
                                "(need 8)")
        if not knot_spacing_s > 0:
            raise EdgeDataError(f"fit_smooth: knot spacing must be > 0 s, got {knot_spacing_s}")
        w = np.ones(t.size) if weights is None else np.ascontiguousarray(weights, np.float64)
        if w.shape != t.shape:
            raise EdgeDataError(f"fit_smooth: weights have {w.size} samples, t {t.size}")
        if extra is None:
            X = np.zeros((0, t.size))
        else:
            X = np.ascontiguousarray(np.atleast_2d(extra), dtype=np.float64)
            if X.shape[1] != t.size:
                raise EdgeDataError(f"fit_smooth: extra regressors have {X.shape[1]} samples, "
                                    f"t {t.size}")
        # the passes run over the samples in time order (edges come so; anything else is
        # sorted here and the results put back in the caller's order)
        self.order = None
        if bool(np.any(t[1:] < t[:-1])):
            self.order = np.argsort(t, kind="stable")
            t, w, X = t[self.order], w[self.order], np.ascontiguousarray(X[:, self.order])
        self.t, self.w, self.X, self.has_extra = t, w, X, extra is not None
        self.t0 = float(t[0])
        span = float(t[-1] - self.t0)
        self.n_int = max(1, int(round(span / knot_spacing_s)))
        self.h = span / self.n_int if span > 0 else 1.0
        self.s, self.starts = _locate(t, self.t0, self.h, self.n_int)
        ab, btx, xtx = _gram(self.s, self.starts, w, X)
        _add_penalty(ab)
        self.chol = cholesky_banded(ab, check_finite=False)
        if self.has_extra:
            # [A  BᵀX; XᵀB  XᵀX] [a; e] = [Bᵀr; Xᵀr]: eliminate a with the banded factorisation
            self.btx = btx
            self.a_btx = cho_solve_banded((self.chol, False), btx, check_finite=False)
            self.schur = xtx - btx.T @ self.a_btx

    def fit(self, y: np.ndarray) -> SmoothFit:
        """The fit of values ``y`` (any unit) at the fitter's samples."""
        y = np.ascontiguousarray(y, dtype=np.float64)
        if y.shape != self.t.shape:
            raise EdgeDataError(f"fit_smooth: t has {self.t.size} samples, y has {y.size}")
        if self.order is not None:
            y = y[self.order]
        # linear trend first: the spline then fits a small remainder, which keeps its precision
        slope, intercept, rhs, xtr = _fit_sums(self.t, self.s, self.starts, y, self.w, self.X)
        a = cho_solve_banded((self.chol, False), rhs, check_finite=False)
        if not self.has_extra:
            return SmoothFit(t0=self.t0, h=self.h, coef=a, slope=slope, intercept=intercept)
        e = np.linalg.solve(self.schur, xtr - self.btx.T @ a)
        coef = a - self.a_btx @ e
        return SmoothFit(t0=self.t0, h=self.h, coef=coef, slope=slope, intercept=intercept,
                         extra_coef=e)

    def residual(self, fit: SmoothFit, base: np.ndarray) -> np.ndarray:
        """fit(t) − ``base`` at the fitter's samples (for a fit it made), in one pass."""
        base = np.ascontiguousarray(base, dtype=np.float64)
        if self.order is not None:
            base = base[self.order]
        out = _residual(self.t, self.s, self.starts, fit.coef, fit.slope, fit.intercept, base)
        if self.order is not None:
            back = np.empty_like(self.order)
            back[self.order] = np.arange(self.order.size)
            out = out[back]
        return out


def fit_smooth(t: np.ndarray, y: np.ndarray, knot_spacing_s: float,
               weights: np.ndarray | None = None,
               extra: np.ndarray | None = None) -> SmoothFit:
    """Least-squares smooth fit of ``y`` (any unit) against time ``t`` (s, increasing).

    ``knot_spacing_s``: spline knot spacing (s); the fit cannot follow anything faster than
    about one cycle per two knot spacings. ``weights``: optional per-sample weights.
    ``extra``: (q, n) further regressors fitted jointly; calling the result gives the smooth
    part only, their coefficients are in ``extra_coef``."""
    if np.size(t) != np.size(y):
        raise EdgeDataError(f"fit_smooth: t has {np.size(t)} samples, y has {np.size(y)}")
    return SmoothFitter(t, knot_spacing_s, weights, extra).fit(y)
