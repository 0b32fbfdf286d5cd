"""Cubic Hermite interpolation in numba kernels: on the unit interval, of the shaft motion
between its samples (θ0 with ω, X and Y with their velocities), and of a periodic table of
values and derivatives such as a sensor's static error S(α).

The kernels index arrays with unsigned integers (``U1`` steps), so no negative-index
wrap-around code is compiled."""

from __future__ import annotations

import math

import numba
import numpy as np

U1 = np.uint64(1)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def hermite(p0, p1, m0, m1, f):
    """Cubic Hermite value and d/df on [0, 1] (m0, m1: end slopes per unit f)."""
    f2 = f * f
    f3 = f2 * f
    val = (2 * f3 - 3 * f2 + 1) * p0 + (f3 - 2 * f2 + f) * m0 + (-2 * f3 + 3 * f2) * p1 \
        + (f3 - f2) * m1
    der = (6 * f2 - 6 * f) * (p0 - p1) + (3 * f2 - 4 * f + 1) * m0 + (3 * f2 - 2 * f) * m1
    return val, der


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def hermite_value(p0, p1, m0, m1, f):
    """Cubic Hermite value on [0, 1] (m0, m1: end slopes per unit f)."""
    f2 = f * f
    f3 = f2 * f
    return (2 * f3 - 3 * f2 + 1) * p0 + (f3 - 2 * f2 + f) * m0 + (-2 * f3 + 3 * f2) * p1 \
        + (f3 - f2) * m1


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def motion_value(i, f, th, om, x, vx, y, vy, dt):
    """θ0, X, Y at fraction f of motion interval i (Hermite, values only)."""
    f2 = f * f
    f3 = f2 * f
    h00 = 2 * f3 - 3 * f2 + 1
    h10 = (f3 - 2 * f2 + f) * dt
    h01 = -2 * f3 + 3 * f2
    h11 = (f3 - f2) * dt
    a = np.uint64(i)              # an unsigned index needs no negative-index wrap-around
    b = a + U1
    return (h00 * th[a] + h10 * om[a] + h01 * th[b] + h11 * om[b],
            h00 * x[a] + h10 * vx[a] + h01 * x[b] + h11 * vx[b],
            h00 * y[a] + h10 * vy[a] + h01 * y[b] + h11 * vy[b])


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def motion_at(i, f, th, om, x, vx, y, vy, dt):
    """θ0, X, Y and their d/df at fraction f of motion interval i (Hermite)."""
    a = np.uint64(i)
    b = a + U1
    t0, d0 = hermite(th[a], th[b], om[a] * dt, om[b] * dt, f)
    x0, dx = hermite(x[a], x[b], vx[a] * dt, vx[b] * dt, f)
    y0, dy = hermite(y[a], y[b], vy[a] * dt, vy[b] * dt, f)
    return t0, d0, x0, dx, y0, dy


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def table_at(alpha, tv, td, inv_h):
    """S(α), S'(α) from the periodic table (nodes 0..N, node N = node 0)."""
    n = tv.size - 1
    u = alpha * inv_h
    u -= n * math.floor(u * (1.0 / n))
    i = int(u)                    # >= 0: u is reduced to [0, n] (up to rounding)
    if i >= n:
        i = n - 1
    f = u - i
    h = 1.0 / inv_h
    a = np.uint64(i)
    b = a + U1
    v, d = hermite(tv[a], tv[b], td[a] * h, td[b] * h, f)
    return v, d * inv_h


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def table_row(alpha, n, inv_h):
    """The table row of α (as :func:`table_at` finds it)."""
    u = alpha * inv_h
    u -= n * math.floor(u * (1.0 / n))
    i = int(u)
    return n - 1 if i >= n else i


@numba.njit(cache=True, nogil=True, error_model="numpy")
def table_at_many(alpha, tv, td, inv_h, out_v, out_d):
    for k in range(alpha.size):
        v, d = table_at(alpha[k], tv, td, inv_h)
        out_v[k] = v
        out_d[k] = d
