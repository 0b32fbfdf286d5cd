"""Compiled cubic-spline kernels behind the resampling steps (numba).

* :class:`UniformSpline`: the interpolating cubic B-spline of uniformly spaced samples (the
  exact B-spline prefilter, pole √3 − 2, with whole-sample mirror boundaries, and its
  evaluation at fractional indices): the same interpolant as ``scipy.ndimage``'s
  ``spline_filter1d`` + ``map_coordinates(order=3, mode="mirror")``, without its per-call
  set-up, on real or complex samples, and prefiltered once however often it is evaluated.
* :func:`not_a_knot`: the not-a-knot interpolating cubic spline of samples at arbitrary
  increasing instants (the one ``scipy.interpolate.CubicSpline`` builds by default: the same
  tridiagonal system for the slopes, solved by elimination, and the same Hermite pieces),
  evaluated at any instants in one pass.

Both agree with scipy to rounding (``tests/analysis/test_splines.py``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

_SIXTH = 1.0 / 6.0


@numba.njit(cache=True, nogil=True, fastmath={"contract"})
def _prefilter(c: np.ndarray) -> None:
    """Cubic B-spline coefficients of the samples in each column of ``c`` (n, k), in place:
    gain 6, causal then anticausal recursion with the pole √3 − 2, initialised for a signal
    mirrored about its end samples (d c b | a b c d)."""
    n, k = c.shape
    z = math.sqrt(3.0) - 2.0
    gain = (1.0 - z) * (1.0 - 1.0 / z)
    if n == 1:
        for j in range(k):
            c[0, j] *= gain
        return
    # causal initial value: the mirrored signal's infinite sum, in closed form over one period
    z_n1 = z ** (n - 1)
    for j in range(k):
        acc = gain * c[0, j] + z_n1 * (gain * c[n - 1, j])
        zi = z
        for i in range(1, n - 1):
            if zi == 0.0:
                break
            acc += zi * (gain * c[i, j] + z_n1 * (gain * c[n - 1 - i, j]))
            zi *= z
        c[0, j] = acc / (1.0 - z_n1 * z_n1)
    # the recursions carry their last value in a register (a reload from memory would lengthen
    # the dependency chain); a complex signal's two channels run side by side
    if k == 2:
        a, b = c[0, 0], c[0, 1]
        for i in range(1, n):
            a = gain * c[i, 0] + z * a
            b = gain * c[i, 1] + z * b
            c[i, 0], c[i, 1] = a, b
        a = (z * c[n - 2, 0] + a) * z / (z * z - 1.0)
        b = (z * c[n - 2, 1] + b) * z / (z * z - 1.0)
        c[n - 1, 0], c[n - 1, 1] = a, b
        for i in range(n - 2, -1, -1):
            a = z * (a - c[i, 0])
            b = z * (b - c[i, 1])
            c[i, 0], c[i, 1] = a, b
        return
    for j in range(k):
        a = c[0, j]
        for i in range(1, n):
            a = gain * c[i, j] + z * a
            c[i, j] = a
        a = (z * c[n - 2, j] + a) * z / (z * z - 1.0)
        c[n - 1, j] = a
        for i in range(n - 2, -1, -1):
            a = z * (a - c[i, j])
            c[i, j] = a


@numba.njit(cache=True, nogil=True, inline="always")
def _mirror(j: int, n: int) -> int:
    """Index ``j`` folded into 0..n-1 by whole-sample mirroring (period 2n − 2)."""
    if 0 <= j < n:
        return j
    if n == 1:
        return 0
    period = 2 * n - 2
    j = abs(j) % period
    return period - j if j >= n else j


@numba.njit(cache=True, nogil=True, inline="always", fastmath={"contract"})
def _weights(x: float, b: int) -> tuple[float, float, float, float]:
    """The cubic B-spline's weights of the four taps b−1..b+2 at x (b = floor(x))."""
    y = x - b
    z = 1.0 - y
    y2 = y * y
    z2 = z * z
    w0 = z2 * z * _SIXTH
    w1 = (y2 * (y - 2.0) * 3.0 + 4.0) * _SIXTH
    w3 = y2 * y * _SIXTH
    return w0, w1, 1.0 - w0 - w1 - w3, w3


@numba.njit(cache=True, nogil=True, inline="always", fastmath={"contract"})
def _taps(x: float, n: int) -> tuple[float, float, float, float, int, int, int, int]:
    """The four weights and (mirrored) coefficient indices of the spline at the finite
    fractional index x into n coefficients."""
    if x >= 1.0 and x < n - 2.0:                 # all four taps inside
        b = int(x)
        w0, w1, w2, w3 = _weights(x, b)
        return w0, w1, w2, w3, b - 1, b, b + 1, b + 2
    b = int(math.floor(x))
    w0, w1, w2, w3 = _weights(x, b)
    return w0, w1, w2, w3, _mirror(b - 1, n), _mirror(b, n), _mirror(b + 1, n), _mirror(b + 2, n)


@numba.njit(cache=True, nogil=True, fastmath={"contract"})
def _evaluate(coef: np.ndarray, pos: np.ndarray, offset: float, out: np.ndarray) -> None:
    """The cubic B-splines with coefficients in the columns of ``coef`` (n, k) at fractional
    indices ``pos + offset`` into ``out`` (m, k): mirror-extended beyond the ends, NaN where a
    position is not finite."""
    n, k = coef.shape
    for p in range(pos.size):
        x = pos[p] + offset
        if not math.isfinite(x):
            for j in range(k):
                out[p, j] = math.nan
            continue
        w0, w1, w2, w3, i0, i1, i2, i3 = _taps(x, n)
        if k == 1:
            out[p, 0] = w0 * coef[i0, 0] + w1 * coef[i1, 0] + w2 * coef[i2, 0] + w3 * coef[i3, 0]
        elif k == 2:
            out[p, 0] = w0 * coef[i0, 0] + w1 * coef[i1, 0] + w2 * coef[i2, 0] + w3 * coef[i3, 0]
            out[p, 1] = w0 * coef[i0, 1] + w1 * coef[i1, 1] + w2 * coef[i2, 1] + w3 * coef[i3, 1]
        else:
            for j in range(k):
                out[p, j] = (w0 * coef[i0, j] + w1 * coef[i1, j] + w2 * coef[i2, j]
                             + w3 * coef[i3, j])


@numba.njit(cache=True, nogil=True, fastmath={"contract"})
def _newton_steps(coef: np.ndarray, offset: float, th: np.ndarray, t0: float, dt: float,
                  targets: np.ndarray, t: np.ndarray, steps: int) -> None:
    """Refine ``t`` (in place) towards the instants where the spline of the increasing samples
    ``th`` (spacing ``dt`` from ``t0``; coefficients ``coef`` (n, 1)) reaches ``targets``:
    Newton steps with the slope of the samples' interval under the current guess."""
    last = th.size - 2
    n = coef.shape[0]
    inv_dt = 1.0 / dt
    # one step over all instants, then the next: the instants are independent, a step's chain
    # of operations on one instant is long
    for _ in range(steps):
        for j in range(t.size):
            tj = t[j]
            pos = (tj - t0) * inv_dt
            x = pos + offset
            if not math.isfinite(x):
                t[j] = math.nan
                continue
            w0, w1, w2, w3, i0, i1, i2, i3 = _taps(x, n)
            value = w0 * coef[i0, 0] + w1 * coef[i1, 0] + w2 * coef[i2, 0] + w3 * coef[i3, 0]
            i = min(max(int(pos), 0), last)
            t[j] = tj - (value - targets[j]) * dt / (th[i + 1] - th[i])


@numba.njit(cache=True, nogil=True, fastmath={"contract"})
def _period_mean(coef: np.ndarray, offset: float, step: float, n_per: int, m: int,
                 out: np.ndarray) -> None:
    """out[c] = mean over r < n_per of the splines at index (r·m + c)·step (+ offset): the
    average over whole periods of m points spaced ``step`` samples apart."""
    n, k = coef.shape
    out[:] = 0.0
    for r in range(n_per):
        for c in range(m):
            x = (r * m + c) * step + offset
            if not math.isfinite(x):
                for j in range(k):
                    out[c, j] = math.nan
                continue
            w0, w1, w2, w3, i0, i1, i2, i3 = _taps(x, n)
            for j in range(k):
                out[c, j] += (w0 * coef[i0, j] + w1 * coef[i1, j] + w2 * coef[i2, j]
                              + w3 * coef[i3, j])
    for c in range(m):
        for j in range(k):
            out[c, j] /= n_per


#: samples point-reflected past each end before prefiltering (see :class:`UniformSpline`)
END_PAD = 16


class UniformSpline:
    """Interpolating cubic spline of uniformly spaced samples ``values`` ((N,) or (N, C), real
    or complex), evaluated at fractional sample indices (``spline(pos)``).

    A few samples are point-reflected past each end before the prefilter: that keeps value and
    slope continuous there, so the ends are as good as the not-a-knot spline's (plain
    mirroring would put a kink there); beyond the padding the coefficients are mirrored. Every
    real channel (a complex column is two) is filtered and evaluated in the same pass."""

    def __init__(self, values: np.ndarray) -> None:
        v = np.asarray(values)
        self.complex = bool(np.iscomplexobj(v))
        v = np.ascontiguousarray(v, dtype=np.complex128 if self.complex else np.float64)
        n = v.shape[0]
        if n < 2:
            raise ValueError(f"a spline needs at least 2 samples, got {n}")
        self.shape = v.shape
        chans = (v.view(np.float64) if self.complex else v).reshape(n, -1)
        p = self.pad = min(END_PAD, n - 1)
        ext = np.empty((n + 2 * p, chans.shape[1]))
        ext[p:p + n] = chans
        ext[:p] = 2 * chans[0] - chans[p:0:-1]
        ext[p + n:] = 2 * chans[-1] - chans[-2:-p - 2:-1]
        _prefilter(ext)
        self._coef = ext
        self._samples = chans[:, 0] if chans.shape[1] == 1 else None

    def invert(self, t0: float, dt: float, targets: np.ndarray, t_guess: np.ndarray,
               steps: int = 2) -> np.ndarray:
        """Instants (s) where this spline of increasing real samples (the first at ``t0``,
        spacing ``dt``) reaches ``targets``: ``steps`` Newton steps from ``t_guess``, each with
        the slope of the samples' interval under the current guess."""
        if self._samples is None:
            raise ValueError("invert needs a spline of one real signal")
        t = np.array(t_guess, dtype=np.float64)
        _newton_steps(self._coef, float(self.pad), np.ascontiguousarray(self._samples),
                      float(t0), float(dt), np.ascontiguousarray(targets, dtype=np.float64), t,
                      int(steps))
        return t

    def period_mean(self, step: float, n_per: int, m: int) -> np.ndarray:
        """Mean over ``n_per`` periods of the values at indices i·``step``, i = r·m + c
        (r < n_per, c < m): the same as ``self(np.arange(n_per * m) * step)`` reshaped to
        (n_per, m, ...) and averaged over periods, without the n_per·m values."""
        out = np.empty((m, self._coef.shape[1]))
        _period_mean(self._coef, float(self.pad), float(step), int(n_per), int(m), out)
        if self.complex:
            out = out.view(np.complex128)
        return out.reshape((m,) + self.shape[1:])

    def __call__(self, pos: np.ndarray) -> np.ndarray:
        """Values at fractional indices ``pos`` (0 = first sample), shape pos.shape + (C,)."""
        pos = np.asarray(pos, dtype=np.float64)
        flat = np.ascontiguousarray(pos.reshape(-1))
        out = np.empty((flat.size, self._coef.shape[1]))
        _evaluate(self._coef, flat, float(self.pad), out)
        if self.complex:
            out = out.view(np.complex128)
        return out.reshape(pos.shape + self.shape[1:])


@numba.njit(cache=True, nogil=True)
def _not_a_knot_slopes(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Slopes at the knots of the not-a-knot cubic spline through (x, y), n ≥ 4: the
    tridiagonal system of scipy's CubicSpline, solved by forward elimination and back
    substitution (the system is diagonally dominant from its second row on)."""
    n = x.size
    dx = np.empty(n - 1)
    sl = np.empty(n - 1)
    for i in range(n - 1):
        dx[i] = x[i + 1] - x[i]
        sl[i] = (y[i + 1] - y[i]) / dx[i]
    # row i: lower·s[i−1] + diag·s[i] + upper·s[i+1] = b; eliminated downwards as it is built
    inv = np.empty(n)                   # 1 / the eliminated diagonal
    upper = np.empty(n)
    b = np.empty(n)
    d = x[2] - x[0]
    inv[0] = 1.0 / dx[1]
    upper[0] = d
    b[0] = ((dx[0] + 2 * d) * dx[1] * sl[0] + dx[0] * dx[0] * sl[1]) / d
    for i in range(1, n):
        if i < n - 1:
            lower, diag, upper[i] = dx[i], 2 * (dx[i - 1] + dx[i]), dx[i - 1]
            rhs = 3 * (dx[i] * sl[i - 1] + dx[i - 1] * sl[i])
        else:
            d = x[n - 1] - x[n - 3]
            lower, diag, upper[i] = d, dx[n - 3], 0.0
            rhs = (dx[n - 2] * dx[n - 2] * sl[n - 3]
                   + (2 * d + dx[n - 2]) * dx[n - 3] * sl[n - 2]) / d
        w = lower * inv[i - 1]
        inv[i] = 1.0 / (diag - w * upper[i - 1])
        b[i] = rhs - w * b[i - 1]
    s = np.empty(n)
    s[n - 1] = b[n - 1] * inv[n - 1]
    for i in range(n - 2, -1, -1):
        s[i] = (b[i] - upper[i] * s[i + 1]) * inv[i]
    return s


@numba.njit(cache=True, nogil=True)
def _hermite_at(x: np.ndarray, y: np.ndarray, s: np.ndarray, x_new: np.ndarray,
                out: np.ndarray) -> None:
    """The cubic Hermite pieces through (x, y) with slopes s at ``x_new`` (the first and last
    pieces extrapolate; the interval search walks on from the previous point, so sorted
    instants cost one step each)."""
    n = x.size
    k = 0
    for j in range(x_new.size):
        xv = x_new[j]
        if not math.isfinite(xv):
            out[j] = math.nan
            continue
        if xv < x[k]:
            k = max(np.searchsorted(x, xv, side="right") - 1, 0)
        else:
            while k < n - 2 and xv >= x[k + 1]:
                k += 1
        inv_h = 1.0 / (x[k + 1] - x[k])
        slope = (y[k + 1] - y[k]) * inv_h
        t = (s[k] + s[k + 1] - 2 * slope) * inv_h
        u = xv - x[k]
        out[j] = ((t * inv_h * u + ((slope - s[k]) * inv_h - t)) * u + s[k]) * u + y[k]


def not_a_knot(x: np.ndarray, y: np.ndarray, x_new: np.ndarray) -> np.ndarray:
    """The not-a-knot cubic spline through (``x`` strictly increasing, ``y`` real, (N,), N ≥ 4)
    at ``x_new`` (extrapolated by the end pieces beyond the knots)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    if x.ndim != 1 or y.shape != x.shape or x.size < 4:
        raise ValueError(f"not_a_knot needs matching 1-D x and y with >= 4 points, got "
                         f"{x.shape} and {y.shape}")
    xn = np.asarray(x_new, dtype=np.float64)
    flat = np.ascontiguousarray(xn.reshape(-1))
    out = np.empty(flat.size)
    _hermite_at(x, y, _not_a_knot_slopes(x, y), flat, out)
    return out.reshape(xn.shape)
