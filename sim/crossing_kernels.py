"""numba kernels that find when an angle sensor's output changes: the material angle each
sensor faces at the motion samples (Eq. 11), the continuous-tracking crossings of the
interpolator's switching levels (Newton on the continuous reading, refined by bisection where
needed), and the sampling-mode transitions. The method is described in
:mod:`orbitrig.sim.sensor`."""

from __future__ import annotations

import math

import numba
import numpy as np

from orbitrig.sim.cpu_prefetch import prefetch
from orbitrig.sim.hashed_noise import hashed_normal
from orbitrig.sim.hermite_kernels import U1, hermite, table_at, table_row

TOL_S = 1e-12               # crossing-time tolerance (s); 8e-5 ticks at 80 MHz
_AHEAD = 24                 # grid nodes between a table prefetch and its use


@numba.njit(cache=True, nogil=True, error_model="numpy")
def material_angles(th, om, x, vx, y, vy, geo):
    """α_k = θ0 + θ_k* (Eq. 11 exactly, ring eccentricity included) and dα_k/dt at the motion
    samples, for each sensor (rows of ``geo``, see
    :meth:`orbitrig.sim.sensor.AngleSensor.geometry`); (rad, rad/s) arrays of shape (sensors,
    samples)."""
    ns = geo.shape[0]
    n = th.size
    al = np.empty((ns, n))
    dal = np.empty((ns, n))
    e, eb = geo[0, 4], geo[0, 5]
    for k in range(n):
        X, Y, dX, dY = x[k], y[k], vx[k], vy[k]
        if e != 0.0:
            ang = eb - th[k]
            ca = math.cos(ang)
            sa = math.sin(ang)
            X += e * ca
            Y += e * sa
            dX += e * sa * om[k]
            dY -= e * ca * om[k]
        for r in range(ns):
            ck, sk, thk, R = geo[r, 0], geo[r, 1], geo[r, 2], geo[r, 3]
            xt = X * ck + Y * sk
            yt = Y * ck - X * sk
            dxt = dX * ck + dY * sk
            dyt = dY * ck - dX * sk
            den = R - xt
            z = yt / den
            if abs(z) < 1e-2:          # atan by its series: exact to rounding for |z| < 1e-2
                z2 = z * z
                phi = z * (1.0 - z2 * (1.0 / 3.0 - z2 * (0.2 - z2 * (1.0 / 7.0 - z2 / 9.0))))
            else:
                phi = math.atan2(yt, den)
            al[r, k] = th[k] + thk - phi
            dal[r, k] = om[k] - (den * dyt + yt * dxt) / (den * den + yt * yt)
    return al, dal


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _count(i, f, al, dal, dt, K, tv, td, inv_h):
    """Noise-free count c = K(α + S(α)) and dc/df at fraction f of interval i."""
    p = np.uint64(i)
    q = p + U1
    a, da = hermite(al[p], al[q], dal[p] * dt, dal[q] * dt, f)
    s, ds = table_at(a, tv, td, inv_h)
    return K * (a + s), K * da * (1.0 + ds)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _eval(i, f, fa, fb, na, nb, al, dal, dt, K, tv, td, inv_h):
    c, dc = _count(i, f, al, dal, dt, K, tv, td, inv_h)
    w = (f - fa) / (fb - fa)
    return c + K * (na + (nb - na) * w), dc + K * (nb - na) / (fb - fa)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _grow(a, m):
    b = np.empty(2 * a.size + 16, a.dtype)
    b[:m] = a[:m]
    return b


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _at_node(k, al, dal, dt, K, tv, td, inv_h):
    """Noise-free count and dc/df at grid node k (the motion sample itself)."""
    u = np.uint64(k)
    s, ds = table_at(al[u], tv, td, inv_h)
    return K * (al[u] + s), K * dal[u] * dt * (1.0 + ds)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _sub_point(i, j, n_sub, al, dal, dt, K, tv, td, inv_h):
    """Noise-free count and dc/df at sub-grid point j (0..n_sub) of interval i."""
    if j == 0:
        return _at_node(i, al, dal, dt, K, tv, td, inv_h)
    if j == n_sub:
        return _at_node(i + 1, al, dal, dt, K, tv, td, inv_h)
    return _count(i, j / n_sub, al, dal, dt, K, tv, td, inv_h)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def track(g0, n_int, n_sub, dt, al, dal, K, h2, tv, td, inv_h, s2max, nz, exact, state):
    """Continuous-tracking transitions over the intervals [0, n_int) of this window.

    Sample k of ``al``/``dal`` (material angle and its rate) is grid point g0 + k, at time
    (g0 + k)·dt; ``nz`` holds the reading-noise knots (rad) at the n_int·n_sub + 1 sub-grid
    points; ``s2max`` bounds |S''| (rad⁻¹), for the Newton stopping rule. ``exact`` (bit 0: A
    boundaries, i.e. even states; bit 1: B boundaries) selects the transitions solved to 1e-12 s;
    the others are placed by one Newton step on the cubic through the grid values and slopes
    (error far below 1 µs; :func:`refine` solves them where that is not enough). ``state[0]`` is
    the output state q, updated. Returns (times s, states entered, solved flags)."""
    total = n_int * n_sub
    c0 = np.empty(total + 1)
    d0 = np.empty(total + 1)
    cap = 64 + 4 * n_int
    out_t = np.empty(cap, np.float64)
    out_q = np.empty(cap, np.int64)
    out_x = np.empty(cap, np.bool_)
    if n_sub == 1:                  # the common grid: constant sub-step, divisions by 1 folded
        _sub_points(n_int, 1, al, dal, dt, K, tv, td, inv_h, c0, d0)
    else:
        _sub_points(n_int, n_sub, al, dal, dt, K, tv, td, inv_h, c0, d0)
    m = 0
    G = 0
    while True:
        # the walker writes into fixed arrays and stops before a sub-interval that might not
        # fit; the arrays grow here, outside the hot loop
        if n_sub == 1:
            m, G = _walk_one(G, m, g0, n_int, dt, al, dal, K, h2, tv, td, inv_h, s2max, nz,
                             exact, state, c0, d0, out_t, out_q, out_x)
        else:
            m, G = _walk_many(G, m, g0, n_int, n_sub, dt, al, dal, K, h2, tv, td, inv_h, s2max,
                              nz, exact, state, c0, d0, out_t, out_q, out_x)
        if G >= total:
            break
        out_t = _grow(out_t, m)
        out_q = _grow(out_q, m)
        out_x = _grow(out_x, m)
    return out_t[:m], out_q[:m], out_x[:m]


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _sub_points(n_int, n_sub, al, dal, dt, K, tv, td, inv_h, c0, d0):
    """Noise-free count and dc/df at the n_int·n_sub + 1 sub-grid points (one pass).

    The table rows of node i + _AHEAD are prefetched meanwhile: a step's window sweeps the
    whole table (several revolutions), which does not stay in the caches from one step to
    the next."""
    n = tv.size - 1
    G = 0
    for i in range(n_int):
        if i + _AHEAD <= n_int:
            r = np.uint64(table_row(al[np.uint64(i + _AHEAD)], n, inv_h))
            prefetch(tv, r)
            prefetch(td, r)
        for j in range(n_sub):
            c0[G], d0[G] = _sub_point(i, j, n_sub, al, dal, dt, K, tv, td, inv_h)
            G += 1
    c0[G], d0[G] = _at_node(n_int, al, dal, dt, K, tv, td, inv_h)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _walk_one(G0, m, g0, n_int, dt, al, dal, K, h2, tv, td, inv_h, s2max, nz, exact, state, c0,
              d0, out_t, out_q, out_x):
    return _walk(G0, m, g0, n_int, 1, dt, al, dal, K, h2, tv, td, inv_h, s2max, nz, exact, state,
                 c0, d0, out_t, out_q, out_x)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _walk_many(G0, m, g0, n_int, n_sub, dt, al, dal, K, h2, tv, td, inv_h, s2max, nz, exact,
               state, c0, d0, out_t, out_q, out_x):
    return _walk(G0, m, g0, n_int, n_sub, dt, al, dal, K, h2, tv, td, inv_h, s2max, nz, exact,
                 state, c0, d0, out_t, out_q, out_x)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _walk(G0, m, g0, n_int, n_sub, dt, al, dal, K, h2, tv, td, inv_h, s2max, nz, exact, state,
          c0, d0, out_t, out_q, out_x):
    """The transitions of sub-intervals G0, G0+1, … (see :func:`track`), written from index m;
    stops before a sub-interval whose transitions might not fit. Returns (m, next G)."""
    q = state[0]
    cap = out_t.size
    tol_f = TOL_S / dt
    w = 1.0 / n_sub
    i0 = G0 // n_sub
    G = G0
    na = nz[np.uint64(G)]
    c0a, d0a = c0[np.uint64(G)], d0[np.uint64(G)]
    c_a = c0a + K * na
    for i in range(i0, n_int):
        iu = np.uint64(i)
        for j in range(G - i * n_sub, n_sub):
            fa = j * w
            fb = 1.0 if j == n_sub - 1 else (j + 1) * w
            b = np.uint64(G + 1)
            nb = nz[b]
            c0b, d0b = c0[b], d0[b]
            c_b = c0b + K * nb
            # the state moves towards c_b in one direction: at most |c_b − q| + 1 transitions
            if m + abs(c_b - q) + 3.0 > cap:
                state[0] = q
                return m, G
            G += 1
            slope = K * (nb - na) / w
            dc_a = d0a + slope
            dc_b = d0b + slope
            flo = fa
            while True:
                up = q + 1 + h2
                dn = q - h2
                if c_b >= up:
                    L = up
                    d = 1
                    bnd = q + 1
                elif c_b < dn:
                    L = dn
                    d = -1
                    bnd = q
                else:
                    break
                want = (exact >> (bnd & 1)) & 1
                # first guess: one Newton step on the cubic through the end values and slopes
                s = (L - c_a) / (c_b - c_a) if c_b != c_a else 0.5
                pv, pd = hermite(c_a, c_b, dc_a * w, dc_b * w, s)
                if pd * d > 0:
                    s2 = s - (pv - L) / pd
                    if 0.0 <= s2 <= 1.0:
                        s = s2
                f = fa + s * w
                lo = flo
                hi = fb
                if f <= lo or f >= hi:
                    f = 0.5 * (lo + hi)
                if want:
                    # a bound of |c''| on the interval: slope change plus the table's curvature
                    da = max(abs(dal[iu]), abs(dal[iu + U1])) * dt
                    curv = abs(d0b - d0a) / w + K * s2max * da * da
                    for _ in range(80):
                        c, dc = _eval(i, f, fa, fb, na, nb, al, dal, dt, K, tv, td, inv_h)
                        g = c - L
                        if d * g < 0:
                            lo = f
                        else:
                            hi = f
                        if dc * d > 0:
                            step = g / dc
                            fn = f - step
                            if lo < fn < hi:
                                a = abs(step)
                                f = fn
                                if a < tol_f or curv * a * a < 2.0 * tol_f * abs(dc):
                                    break
                                continue
                        f = 0.5 * (lo + hi)
                        if hi - lo < tol_f:
                            break
                q += d
                out_t[m] = (g0 + i) * dt + f * dt
                out_q[m] = q
                out_x[m] = want != 0
                m += 1
                flo = f
            c0a, d0a, na, c_a = c0b, d0b, nb, c_b      # c_a of the next: this c_b, exactly
    state[0] = q
    return m, G


@numba.njit(cache=True, nogil=True, error_model="numpy")
def close_unsolved(times, solved, gap_s):
    """Indices (ascending) of the transitions not solved exactly (``solved`` False) that lie
    less than ``gap_s`` (s) from their predecessor or successor in ``times``: those whose
    placement the minimum transition distance could turn into a shifted edge."""
    n = times.size
    out = np.empty(n, np.int64)
    m = 0
    for k in range(n):
        if solved[k]:
            continue
        if (k > 0 and times[k] - times[k - 1] < gap_s) or \
                (k + 1 < n and times[k + 1] - times[k] < gap_s):
            out[m] = k
            m += 1
    return out[:m]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def refine(times, states, q_before, g0, n_int, n_sub, dt, al, dal, K, h2, tv, td, inv_h, nz,
           which):
    """Solve the transitions ``which`` (indices into this window's ``times``/``states``, the
    state before the first being ``q_before``) to 1e-12 s by bisection on the reading, inside
    the sub-interval the first placement found."""
    for r in range(which.size):
        k = which[r]
        q = states[k]
        prev = q_before if k == 0 else states[k - 1]
        up = q > prev
        L = q + h2 if up else q + 1 - h2
        u = times[k] / dt - g0
        i = min(max(int(math.floor(u)), 0), n_int - 1)
        j = min(max(int(math.floor((u - i) * n_sub)), 0), n_sub - 1)
        fa = j / n_sub
        fb = 1.0 if j == n_sub - 1 else (j + 1) / n_sub
        G = i * n_sub + j
        na, nb = nz[G], nz[G + 1]
        lo, hi = fa, fb
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            c, _ = _eval(i, mid, fa, fb, na, nb, al, dal, dt, K, tv, td, inv_h)
            if (c < L) == up:
                lo = mid
            else:
                hi = mid
            if (hi - lo) * dt < TOL_S:
                break
        times[k] = (g0 + i) * dt + 0.5 * (lo + hi) * dt


@numba.njit(cache=True, nogil=True, error_model="numpy")
def track_sampled(g0, n_int, dt, al, dal, K, h2, tv, td, inv_h, noise_rad, seed, normals,
                  state, rate, phase, latency):
    """Sampling-mode transitions: the reading is sampled at n/rate + phase (s) for the samples
    inside this window's intervals (white noise per sample); the output moves at the sample
    instant + latency. ``state[0]`` = q, ``state[1]`` = the next sample's index (updated)."""
    q = state[0]
    n = state[1]
    t_end = (g0 + n_int) * dt
    cap = 64 + 4 * n_int
    out_t = np.empty(cap, np.float64)
    out_q = np.empty(cap, np.int64)
    m = 0
    while True:
        ts = n / rate + phase
        if ts >= t_end:
            break
        u = ts / dt - g0
        i = int(math.floor(u))
        if i < 0:
            i = 0
        f = u - i
        c, _ = _count(i, f, al, dal, dt, K, tv, td, inv_h)
        if noise_rad > 0:
            c += K * noise_rad * hashed_normal(seed, n, normals)
        while True:
            if c >= q + 1 + h2:
                q += 1
            elif c < q - h2:
                q -= 1
            else:
                break
            if m >= out_t.size:
                out_t = _grow(out_t, m)
                out_q = _grow(out_q, m)
            out_t[m] = ts + latency
            out_q[m] = q
            m += 1
        n += 1
    state[0] = q
    state[1] = n
    return out_t[:m], out_q[:m]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def count_at(i, f, al, dal, dt, K, tv, td, inv_h):
    """Noise-free count at fraction f of interval i of a window (e.g. the state at arm)."""
    c, _ = _count(i, f, al, dal, dt, K, tv, td, inv_h)
    return c
