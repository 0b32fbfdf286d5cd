"""numba kernels of the shaft–bearing physics: rolling-element contact forces (paper Eq. 2–9) and
the right-hand side of the modal equations. Kept apart so that the bearing API, the integrator
and the tests all run the same compiled code."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

TWO_PI = 2.0 * math.pi

# Defect location codes (DefectGeom[0])
NO_DEFECT, DEFECT_INNER, DEFECT_OUTER = 0, 1, 2


@njit(cache=True, fastmath=False)
def defect_clearance(u: float, half: float, tab_du: float, tab_c: np.ndarray,
                     tab_s: np.ndarray) -> tuple[float, float]:
    """Defect clearance c_d (m) and slope dc_d/ds at arc coordinate u (m) from the defect centre,
    linear interpolation in the tabulated profile; (0, 0) outside [−half, half] (Eq. 8)."""
    if u <= -half or u >= half:
        return 0.0, 0.0
    x = (u + half) / tab_du
    i = int(x)
    n = tab_c.size
    if i >= n - 1:
        i = n - 2
    f = x - i
    return (tab_c[i] + f * (tab_c[i + 1] - tab_c[i]),
            tab_s[i] + f * (tab_s[i + 1] - tab_s[i]))


@njit(cache=True, fastmath=False)
def bearing_contact(w0: float, w1: float, w2: float, theta_rot: float,
                    n_el: int, n_rows: int, cphi: np.ndarray, sphi: np.ndarray,
                    k_b: float, alpha: float, clearance: float, ftf: float, phase: float,
                    dgeom: np.ndarray, tab_c: np.ndarray, tab_s: np.ndarray,
                    loads: np.ndarray, store: bool) -> tuple[float, float, float, float]:
    """Contact force (N) and torque about z (N·m) on the INNER ring of one bearing.

    ``w`` = displacement of the inner ring relative to the outer ring (m); ``theta_rot`` =
    rotation of the rotating ring relative to the fixed one (rad); element j of every row sits
    at θ_j = phase + ftf·θ_rot + 2πj/N (rigid cage, no slip: paper hypothesis 1). The row's
    contact direction is e_r = (cosφ cosθ, cosφ sinθ, sinφ) (first row of P_j, Eq. 2); the
    deflection is δ_j = w·e_r − c − c_d(θ_j) (Eq. 4–5, 8) and the normal load
    Q_j = k_b max(0, δ_j)^α (Eq. 6). Inside a defect the load acts along the raceway normal
    n = (e_r ± ċ e_θ)/√(1 + ċ²) (Eq. 9; + for an inner-ring defect, − for an outer one, ċ the
    slope along the raceway), so the tangential part gives a torque about the axis.

    ``dgeom`` = [where (0 none, 1 inner, 2 outer), θ_d (rad, centre, in the frame of the
    defective ring), rotates (1 if the defective ring is the rotating one), r_line (radius of the
    contact on the defective ring, m), half width (m), table step (m), travel sign (+1 when the
    elements move towards +θ relative to the defective ring)]. ``loads`` (rows·N) receives the
    Q_j when ``store``."""
    where = int(dgeom[0])
    step = TWO_PI / n_el
    cs, ss = math.cos(step), math.sin(step)
    cage = phase + ftf * theta_rot
    c0, s0 = math.cos(cage), math.sin(cage)
    fx = 0.0
    fy = 0.0
    fz = 0.0
    tz = 0.0
    if where != NO_DEFECT:
        th_d = dgeom[1] + (theta_rot if dgeom[2] > 0.5 else 0.0)
        r_line, half, tab_du, travel = dgeom[3], dgeom[4], dgeom[5], dgeom[6]
        # angle of element 0 from the defect centre, wrapped to [−π, π)
        d0 = cage - th_d
        d0 = d0 - TWO_PI * math.floor((d0 + math.pi) / TWO_PI)
        half_ang = half / r_line
    ball = alpha == 1.5
    for r in range(n_rows):
        cp, sp = cphi[r], sphi[r]
        wa = w2 * sp - clearance
        c, s = c0, s0
        if where == NO_DEFECT:
            # healthy bearing: radial contact only (the hot loop of most bearings)
            for j in range(n_el):
                delta = cp * (w0 * c + w1 * s) + wa
                q = 0.0
                if delta > 0.0:
                    q = k_b * delta * math.sqrt(delta) if ball else k_b * delta ** alpha
                    fx -= q * cp * c
                    fy -= q * cp * s
                    fz -= q * sp
                if store:
                    loads[r * n_el + j] = q
                c, s = c * cs - s * ss, s * cs + c * ss
            continue
        for j in range(n_el):
            delta = cp * (w0 * c + w1 * s) + wa
            slope = 0.0
            dj = d0 + j * step
            if dj >= math.pi:
                dj -= TWO_PI
            if -half_ang < dj < half_ang:
                cd, slope = defect_clearance(travel * r_line * dj, half, tab_du, tab_c, tab_s)
                delta -= cd
                slope *= travel
            q = 0.0
            if delta > 0.0:
                q = k_b * delta * math.sqrt(delta) if ball else k_b * delta ** alpha
                if slope != 0.0:
                    if where == DEFECT_OUTER:
                        slope = -slope
                    nrm = q / math.sqrt(1.0 + slope * slope)
                    # −Q n on the inner ring; e_θ = (−sinθ, cosθ, 0)
                    fx -= nrm * (cp * c - slope * s)
                    fy -= nrm * (cp * s + slope * c)
                    fz -= nrm * sp
                    tz -= nrm * slope * r_line
                else:
                    fx -= q * cp * c
                    fy -= q * cp * s
                    fz -= q * sp
            if store:
                loads[r * n_el + j] = q
            c, s = c * cs - s * ss, s * cs + c * ss
    return fx, fy, fz, tz


@njit(cache=True, fastmath=False)
def bearing_tangent(w0: float, w1: float, w2: float, theta_rot: float, n_el: int, n_rows: int,
                    cphi: np.ndarray, sphi: np.ndarray, k_b: float, alpha: float,
                    clearance: float, ftf: float, phase: float) -> np.ndarray:
    """Tangent stiffness −∂F_inner/∂w (3×3, N/m) of a healthy bearing:
    Σ α k_b δ^(α−1) e_r e_rᵀ over the loaded elements."""
    out = np.zeros((3, 3))
    step = TWO_PI / n_el
    cage = phase + ftf * theta_rot
    for r in range(n_rows):
        for j in range(n_el):
            th = cage + j * step
            e = np.array([cphi[r] * math.cos(th), cphi[r] * math.sin(th), sphi[r]])
            delta = e[0] * w0 + e[1] * w1 + e[2] * w2 - clearance
            if delta > 0.0:
                kt = alpha * k_b * delta ** (alpha - 1.0)
                for a in range(3):
                    for b in range(3):
                        out[a, b] += kt * e[a] * e[b]
    return out


# -- modal equations ------------------------------------------------------------------------
#
# State: modal coordinates q (m-vector, mass-normalised) and velocities v. Physical dofs are
# u = u0 + Φ q. With Λ = Φᵀ(K + K_L)Φ (K_L the bearings' tangent stiffness at the static
# equilibrium u0) and D = Φᵀ(C + Ω G)Φ:
#     q̈ = −Λ q − D q̇ + Pᵀ r,   r_b = F_b(u_b, t) − F_b(u0_b, 0) + K_L,b (u_b − u0_b)
# where P stacks, for every bearing b, the rows (x, y, z, θz) of Φ interpolated at the bearing's
# axial position, and F_b is the contact force and torque on the shaft.


@njit(cache=True, fastmath=True)
def _dot_rows(A, x, out, base, sign):
    """out[i] = base[i] + sign·Σ_k A[i, k] x[k] (reassociated sums: SIMD)."""
    n, m = A.shape
    for i in range(n):
        s = 0.0
        for k in range(m):
            s += A[i, k] * x[k]
        out[i] = base[i] + sign * s


@njit(cache=True, fastmath=True)
def _axpy_rows(A, r, out):
    """out[k] += Σ_i A[i, k] r[i], row by row (contiguous, SIMD)."""
    n, m = A.shape
    for i in range(n):
        ri = r[i]
        if ri != 0.0:
            for k in range(m):
                out[k] += A[i, k] * ri


@njit(cache=True, fastmath=False)
def bearing_residual(t, q, P, u0b, F0b, KL, hous, sgn, omega, nel, nrow, cphi, sphi, kb, alpha,
                     clr, ftf, phase, dbear, dgeom, nodef, tabc, tabs, ub, rb, dummy):
    """Bearing displacements ub = u0b + P q and residual forces rb (see the block comment)."""
    _dot_rows(P, q, ub, u0b, 1.0)
    nb = P.shape[0] // 4
    for b in range(nb):
        o = 4 * b
        sg = sgn[b]
        w0 = sg * (ub[o] - hous[b, 0])
        w1 = sg * (ub[o + 1] - hous[b, 1])
        w2 = sg * (ub[o + 2] - hous[b, 2])
        th = omega * t + ub[o + 3]
        g = dgeom if b == dbear else nodef
        fx, fy, fz, tz = bearing_contact(w0, w1, w2, th, nel[b], nrow[b], cphi[b], sphi[b],
                                         kb[b], alpha[b], clr[b], ftf[b], phase[b], g, tabc,
                                         tabs, dummy, False)
        d0 = ub[o] - u0b[o]
        d1 = ub[o + 1] - u0b[o + 1]
        d2 = ub[o + 2] - u0b[o + 2]
        rb[o] = sg * fx - F0b[o] + KL[b, 0, 0] * d0 + KL[b, 0, 1] * d1 + KL[b, 0, 2] * d2
        rb[o + 1] = sg * fy - F0b[o + 1] + KL[b, 1, 0] * d0 + KL[b, 1, 1] * d1 + KL[b, 1, 2] * d2
        rb[o + 2] = sg * fz - F0b[o + 2] + KL[b, 2, 0] * d0 + KL[b, 2, 1] * d1 + KL[b, 2, 2] * d2
        rb[o + 3] = sg * tz - F0b[o + 3]


@njit(cache=True, fastmath=False)
def modal_rhs(t, q, v, acc, lam, Dm, P, u0b, F0b, KL, hous, sgn, omega,
              nel, nrow, cphi, sphi, kb, alpha, clr, ftf, phase,
              dbear, dgeom, nodef, tabc, tabs, ub, rb, dummy):
    """Accelerations ``acc`` of the modal coordinates at time t (s) (see the block comment),
    with a dense damping matrix ``Dm``."""
    bearing_residual(t, q, P, u0b, F0b, KL, hous, sgn, omega, nel, nrow, cphi, sphi, kb, alpha,
                     clr, ftf, phase, dbear, dgeom, nodef, tabc, tabs, ub, rb, dummy)
    for k in range(q.size):
        acc[k] = -lam[k] * q[k]
    _dot_rows(Dm, v, acc, acc, -1.0)
    _axpy_rows(P, rb, acc)


# Dormand–Prince 5(4) coefficients (Hairer, Nørsett & Wanner, Solving ODEs I, table 5.2).
_C = np.array([0.0, 0.2, 0.3, 0.8, 8.0 / 9.0, 1.0, 1.0])
_A = np.zeros((7, 7))
_A[1, 0] = 0.2
_A[2, :2] = [3.0 / 40, 9.0 / 40]
_A[3, :3] = [44.0 / 45, -56.0 / 15, 32.0 / 9]
_A[4, :4] = [19372.0 / 6561, -25360.0 / 2187, 64448.0 / 6561, -212.0 / 729]
_A[5, :5] = [9017.0 / 3168, -355.0 / 33, 46732.0 / 5247, 49.0 / 176, -5103.0 / 18656]
_A[6, :6] = [35.0 / 384, 0.0, 500.0 / 1113, 125.0 / 192, -2187.0 / 6784, 11.0 / 84]
_E = np.array([71.0 / 57600, 0.0, -71.0 / 16695, 71.0 / 1920, -17253.0 / 339200, 22.0 / 525,
               -1.0 / 40])


@njit(cache=True, fastmath=False)
def dopri5(t, t_end, q, v, h, facold, rtol, atol_q, atol_v, hmax,
           out_t0, out_dt, k_next, k_last, Rq, Sv, out,
           lam, Dm, P, u0b, F0b, KL, hous, sgn, omega,
           nel, nrow, cphi, sphi, kb, alpha, clr, ftf, phase, dbear, dgeom, tabc, tabs):
    """Integrate the modal equations from t to t_end (s) with an adaptive Dormand–Prince 5(4)
    pair (PI step control, Hairer's constants), updating q, v in place.

    Output samples k = k_next .. k_last at times out_t0 + k·out_dt that fall in the integrated
    span are written to ``out[k - k_next]`` as [Rq·q, Sv·v] from cubic Hermite interpolation of
    (q, v, a) at the step ends. Returns (t, h, facold, samples written, accepted steps,
    rejected steps, status); status 0 ok, 1 non-finite state, 2 step size underflow."""
    m = q.size
    nb4 = P.shape[0]
    ub = np.zeros(nb4)
    rb = np.zeros(nb4)
    dummy = np.zeros(1)
    nodef = np.zeros(7)
    Kv = np.zeros((7, m))   # stage velocities (= dq/dt slopes)
    Ka = np.zeros((7, m))   # stage accelerations
    qs = np.zeros(m)
    vs = np.zeros(m)
    q1 = np.zeros(m)
    v1 = np.zeros(m)
    a0 = np.zeros(m)
    nq = Rq.shape[0]
    nv = Sv.shape[0]
    n_acc = 0
    n_rej = 0
    written = 0
    k = k_next
    modal_rhs(t, q, v, a0, lam, Dm, P, u0b, F0b, KL, hous, sgn, omega, nel, nrow, cphi, sphi,
              kb, alpha, clr, ftf, phase, dbear, dgeom, nodef, tabc, tabs, ub, rb, dummy)
    beta = 0.04
    expo1 = 0.2 - beta * 0.75
    safe = 0.9
    # write a sample that sits exactly at the start
    while k <= k_last and out_t0 + k * out_dt <= t:
        for i in range(nq):
            s = 0.0
            for j in range(m):
                s += Rq[i, j] * q[j]
            out[k - k_next, i] = s
        for i in range(nv):
            s = 0.0
            for j in range(m):
                s += Sv[i, j] * v[j]
            out[k - k_next, nq + i] = s
        k += 1
        written += 1
    while t < t_end:
        if h > hmax:
            h = hmax
        last = False
        h_try = h
        if t + h >= t_end:
            h = t_end - t
            last = True
        if h < 1e-15 * max(1.0, abs(t)):
            return t, h, facold, written, n_acc, n_rej, 2
        for j in range(m):
            Kv[0, j] = v[j]
            Ka[0, j] = a0[j]
        for st in range(1, 7):
            for j in range(m):
                sq = q[j]
                sv = v[j]
                for r in range(st):
                    a = _A[st, r]
                    if a != 0.0:
                        sq += h * a * Kv[r, j]
                        sv += h * a * Ka[r, j]
                qs[j] = sq
                vs[j] = sv
            for j in range(m):
                Kv[st, j] = vs[j]
            modal_rhs(t + _C[st] * h, qs, vs, Ka[st], lam, Dm, P, u0b, F0b, KL, hous, sgn,
                      omega, nel, nrow, cphi, sphi, kb, alpha, clr, ftf, phase, dbear, dgeom,
                      nodef, tabc, tabs, ub, rb, dummy)
        # stage 7 is the 5th-order solution (FSAL)
        for j in range(m):
            q1[j] = qs[j]
            v1[j] = vs[j]
        err = 0.0
        for j in range(m):
            eq = 0.0
            ev = 0.0
            for r in range(7):
                eq += _E[r] * Kv[r, j]
                ev += _E[r] * Ka[r, j]
            eq *= h
            ev *= h
            sq = atol_q[j] + rtol * max(abs(q[j]), abs(q1[j]))
            sv = atol_v[j] + rtol * max(abs(v[j]), abs(v1[j]))
            err += (eq / sq) ** 2 + (ev / sv) ** 2
        err = math.sqrt(err / (2 * m))
        if not math.isfinite(err):
            if h < 1e-12:
                return t, h, facold, written, n_acc, n_rej, 1
            h *= 0.1
            n_rej += 1
            continue
        fac11 = err ** expo1 if err > 0.0 else 0.0
        if err <= 1.0:
            # accepted: emit output samples in (t, t + h]
            t1 = t_end if last else t + h
            while k <= k_last:
                tk = out_t0 + k * out_dt
                if tk > t1:
                    break
                th = (tk - t) / h
                h00 = (1.0 + 2.0 * th) * (1.0 - th) ** 2
                h10 = th * (1.0 - th) ** 2
                h01 = th * th * (3.0 - 2.0 * th)
                h11 = th * th * (th - 1.0)
                for j in range(m):
                    qs[j] = h00 * q[j] + h * h10 * v[j] + h01 * q1[j] + h * h11 * v1[j]
                    vs[j] = h00 * v[j] + h * h10 * a0[j] + h01 * v1[j] + h * h11 * Ka[6, j]
                for i in range(nq):
                    s = 0.0
                    for j in range(m):
                        s += Rq[i, j] * qs[j]
                    out[k - k_next, i] = s
                for i in range(nv):
                    s = 0.0
                    for j in range(m):
                        s += Sv[i, j] * vs[j]
                    out[k - k_next, nq + i] = s
                k += 1
                written += 1
            for j in range(m):
                q[j] = q1[j]
                v[j] = v1[j]
                a0[j] = Ka[6, j]
            t = t1
            n_acc += 1
            fac = fac11 / facold ** beta
            fac = min(5.0, max(0.2, fac / safe)) if fac > 0.0 else 5.0
            h = h / fac
            if last and h < h_try:
                h = h_try
            facold = max(err, 1e-4)
            for j in range(m):
                if not math.isfinite(q[j]):
                    return t, h, facold, written, n_acc, n_rej, 1
        else:
            h = h / min(5.0, fac11 / safe)
            n_rej += 1
    return t, h, facold, written, n_acc, n_rej, 0


@njit(cache=True, fastmath=False)
def loads_series(t, ub, sign, hous, omega, n_el, n_rows, cphi, sphi, k_b, alpha, clr, ftf, phase,
                 dgeom, tabc, tabs, out):
    """Per-element normal loads (N) of one bearing at each time t[k] for shaft displacements
    ub[k] = (x, y, z, θz) at the bearing (torsion relative to Ω t)."""
    for k in range(t.size):
        bearing_contact(sign * (ub[k, 0] - hous[0]), sign * (ub[k, 1] - hous[1]),
                        sign * (ub[k, 2] - hous[2]), omega * t[k] + ub[k, 3], n_el, n_rows,
                        cphi, sphi, k_b, alpha, clr, ftf, phase, dgeom, tabc, tabs, out[k], True)


@njit(cache=True, fastmath=False)
def _nonlinear(t, q, v, out, Doff, P, u0b, F0b, KL, hous, sgn, omega,
               nel, nrow, cphi, sphi, kb, alpha, clr, ftf, phase, dbear, dgeom, nodef, tabc, tabs,
               ub, rb, dummy):
    """N(t, q, v) = Pᵀ r − D_off v: the part of the modal accelerations that the exponential
    integrator treats explicitly (bearing forces; the damping and gyroscopic couplings between
    modes, D_off, dense: SIMD rows beat sparse gathers at these sizes)."""
    bearing_residual(t, q, P, u0b, F0b, KL, hous, sgn, omega, nel, nrow, cphi, sphi, kb, alpha,
                     clr, ftf, phase, dbear, dgeom, nodef, tabc, tabs, ub, rb, dummy)
    for k in range(q.size):
        out[k] = 0.0
    _dot_rows(Doff, v, out, out, -1.0)
    _axpy_rows(P, rb, out)


@njit(cache=True, fastmath=False)
def _emit(k, k_next, k_last, out, out_t0, out_dt, t0, h, q0, v0, a0, q1, v1, a1, Rq, Sv, qs, vs):
    """Write the output samples with t0 < t_k <= t0 + h (cubic Hermite in q and v)."""
    m = q0.size
    nq = Rq.shape[0]
    nv = Sv.shape[0]
    t1 = t0 + h
    while k <= k_last:
        tk = out_t0 + k * out_dt
        if tk > t1 * (1.0 + 1e-15) + 1e-300:
            break
        th = (tk - t0) / h
        if th < 0.0:
            th = 0.0
        h00 = (1.0 + 2.0 * th) * (1.0 - th) ** 2
        h10 = th * (1.0 - th) ** 2
        h01 = th * th * (3.0 - 2.0 * th)
        h11 = th * th * (th - 1.0)
        for j in range(m):
            qs[j] = h00 * q0[j] + h * h10 * v0[j] + h01 * q1[j] + h * h11 * v1[j]
            vs[j] = h00 * v0[j] + h * h10 * a0[j] + h01 * v1[j] + h * h11 * a1[j]
        for i in range(nq):
            s = 0.0
            for j in range(m):
                s += Rq[i, j] * qs[j]
            out[k - k_next, i] = s
        for i in range(nv):
            s = 0.0
            for j in range(m):
                s += Sv[i, j] * vs[j]
            out[k - k_next, nq + i] = s
        k += 1
    return k


@njit(cache=True, fastmath=False)
def etdrk4(n_step, h, q, v, qp, vp, ap, have_prev, out_t0, out_dt, k_next, k_last, Rq, Sv, out,
           lam, dd, E, E2, Qv, F1, F2, F3,
           Doff, P, u0b, F0b, KL, hous, sgn, omega,
           nel, nrow, cphi, sphi, kb, alpha, clr, ftf, phase, dbear, dgeom, tabc, tabs):
    """Fixed-step exponential Runge–Kutta of order 4 (Cox & Matthews, J. Comput. Phys. 176,
    2002) on the modal equations q̈ = −λ q − d q̇ + N(t, q, q̇): each mode's linear part is
    propagated exactly (2×2 matrices E = e^{Lh}, E2 = e^{Lh/2} and the φ-function vectors Qv,
    F1..F3 precomputed for the step h), so no mode limits the step; N (bearing forces,
    off-diagonal damping) is sampled at 4 stages per step.

    Steps sit on the grid t_n = n h, so results do not depend on how a run is chunked. The
    state (q, v) at step ``n_step`` is updated in place, together with the previous step's
    (qp, vp, ap) used to interpolate the output samples k_next .. k_last (times out_t0 + k·out_dt)
    into ``out``. Returns (n_step, samples written, status); status 1 = non-finite state."""
    m = q.size
    nb4 = P.shape[0]
    ub = np.zeros(nb4)
    rb = np.zeros(nb4)
    dummy = np.zeros(1)
    nodef = np.zeros(7)
    N0 = np.zeros(m)
    Na = np.zeros(m)
    Nb = np.zeros(m)
    Nc = np.zeros(m)
    qa = np.zeros(m)
    va = np.zeros(m)
    qb = np.zeros(m)
    vb = np.zeros(m)
    qc = np.zeros(m)
    vc = np.zeros(m)
    a_cur = np.zeros(m)
    qs = np.zeros(m)
    vs = np.zeros(m)
    k = k_next
    while True:
        t = n_step * h
        _nonlinear(t, q, v, N0, Doff, P, u0b, F0b, KL, hous, sgn,
                   omega, nel, nrow, cphi, sphi, kb, alpha, clr, ftf, phase, dbear, dgeom,
                   nodef, tabc, tabs, ub, rb, dummy)
        for j in range(m):
            a_cur[j] = -lam[j] * q[j] - dd[j] * v[j] + N0[j]
            if not math.isfinite(a_cur[j]):
                return n_step, k - k_next, 1
        if have_prev:
            k = _emit(k, k_next, k_last, out, out_t0, out_dt, t - h, h, qp, vp, ap, q, v, a_cur,
                      Rq, Sv, qs, vs)
        else:
            k = _emit(k, k_next, k_last, out, out_t0, out_dt, t - h, h, q, v, a_cur, q, v,
                      a_cur, Rq, Sv, qs, vs)
        if k > k_last:
            return n_step, k - k_next, 0
        for j in range(m):
            qp[j] = q[j]
            vp[j] = v[j]
            ap[j] = a_cur[j]
        have_prev = True
        # stage a
        for j in range(m):
            qa[j] = E2[j, 0, 0] * q[j] + E2[j, 0, 1] * v[j] + Qv[j, 0] * N0[j]
            va[j] = E2[j, 1, 0] * q[j] + E2[j, 1, 1] * v[j] + Qv[j, 1] * N0[j]
        _nonlinear(t + 0.5 * h, qa, va, Na, Doff, P, u0b, F0b, KL, hous, sgn,
                   omega, nel, nrow, cphi, sphi, kb, alpha, clr, ftf, phase, dbear, dgeom,
                   nodef, tabc, tabs, ub, rb, dummy)
        # stage b
        for j in range(m):
            qb[j] = E2[j, 0, 0] * q[j] + E2[j, 0, 1] * v[j] + Qv[j, 0] * Na[j]
            vb[j] = E2[j, 1, 0] * q[j] + E2[j, 1, 1] * v[j] + Qv[j, 1] * Na[j]
        _nonlinear(t + 0.5 * h, qb, vb, Nb, Doff, P, u0b, F0b, KL, hous, sgn,
                   omega, nel, nrow, cphi, sphi, kb, alpha, clr, ftf, phase, dbear, dgeom,
                   nodef, tabc, tabs, ub, rb, dummy)
        # stage c
        for j in range(m):
            g = 2.0 * Nb[j] - N0[j]
            qc[j] = E2[j, 0, 0] * qa[j] + E2[j, 0, 1] * va[j] + Qv[j, 0] * g
            vc[j] = E2[j, 1, 0] * qa[j] + E2[j, 1, 1] * va[j] + Qv[j, 1] * g
        _nonlinear(t + h, qc, vc, Nc, Doff, P, u0b, F0b, KL, hous, sgn,
                   omega, nel, nrow, cphi, sphi, kb, alpha, clr, ftf, phase, dbear, dgeom,
                   nodef, tabc, tabs, ub, rb, dummy)
        for j in range(m):
            g1 = N0[j]
            g2 = 2.0 * (Na[j] + Nb[j])
            g3 = Nc[j]
            q0_ = q[j]
            v0_ = v[j]
            q[j] = (E[j, 0, 0] * q0_ + E[j, 0, 1] * v0_
                    + F1[j, 0] * g1 + F2[j, 0] * g2 + F3[j, 0] * g3)
            v[j] = (E[j, 1, 0] * q0_ + E[j, 1, 1] * v0_
                    + F1[j, 1] * g1 + F2[j, 1] * g2 + F3[j, 1] * g3)
        n_step += 1
