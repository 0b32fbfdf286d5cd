"""Static equilibrium of the physics model: the shaft's displacement under its static loads
and the bearings' contact forces, and the fixed-ring position at which a test bearing carries
its prescribed load."""

from __future__ import annotations

import numpy as np
from scipy import linalg

from orbitrig.sim.errors import PhysicsConfigError
from orbitrig.sim.physics.site import BearingSite, shaft_force


def static_solve(K: np.ndarray, f: np.ndarray, active: list[BearingSite],
                 rows: dict[int, np.ndarray], reg: np.ndarray | None, source: str,
                 u_init: np.ndarray | None = None) -> np.ndarray:
    """Static displacement u (m, rad) solving K u = f + Σ Rᵀ F_b(R u) by Newton–Levenberg–
    Marquardt: K the stiffness, f the static loads (N), F_b the contact force of each bearing of
    ``active`` through its rows ``rows[id(site)]``; ``reg`` (a unit vector or None) pins a free
    direction. Raises PhysicsConfigError (naming ``source``) when no equilibrium is found."""
    Kr = K.copy()
    kscale = float(np.max(np.diag(K)))
    if reg is not None:
        Kr += 1e-3 * kscale * np.outer(reg, reg)

    def residual(u: np.ndarray) -> np.ndarray:
        r = Kr @ u - f
        for s in active:
            R = rows[id(s)]
            r -= R.T @ shaft_force(s, R @ u)
        return r

    def jacobian(u: np.ndarray) -> np.ndarray:
        J = Kr.copy()
        for s in active:
            R = rows[id(s)]
            J += R.T @ s.bearing.stiffness(s.sign * (R @ u - s.housing), 0.0, s.phase_t0) @ R
        return J

    if u_init is None:
        Kg = Kr.copy()
        for s in active:
            R = rows[id(s)]
            Kg += 5e8 * R.T @ R
        u = linalg.solve(Kg, f, assume_a="sym")
    else:
        u = u_init.copy()
    r = residual(u)
    fscale = max(float(np.abs(f).max()), 1.0)
    mu = 1e-6
    for _ in range(300):
        J = jacobian(u)
        d = np.diag(J).copy()
        d[d <= 0] = kscale * 1e-6
        try:
            du = linalg.solve(J + mu * np.diag(d), -r)
        except linalg.LinAlgError:
            mu = max(mu * 10, 1e-6)
            continue
        u_new = u + du
        r_new = residual(u_new)
        if np.linalg.norm(r_new) < np.linalg.norm(r) or np.abs(r).max() < 1e-9 * fscale:
            u, r = u_new, r_new
            mu = max(mu * 0.1, 1e-12)
            if np.abs(du).max() < 1e-14 and np.abs(r).max() < 1e-7 * fscale:
                return u
        else:
            mu *= 10.0
            if mu > 1e12:
                break
    if np.abs(r).max() < 1e-6 * fscale:
        return u
    raise PhysicsConfigError(f"{source}: no static equilibrium found for the model (largest "
                             f"force residual {np.abs(r).max():.3g} N); check loads, clearances "
                             "and bearing positions")


def solve_housing(s: BearingSite, ub: np.ndarray, source: str) -> np.ndarray:
    """Fixed-ring position (m) at which bearing ``s`` carries its prescribed load on the shaft
    (its displacement there being ``ub``, m); sets ``s.housing``."""
    target = s.prescribed_load
    tn = float(np.linalg.norm(target))
    if tn == 0.0:
        return ub[:3].copy()
    m = s.bearing
    defl = (tn / (m.n_elements * m.k_b)) ** (1.0 / m.exponent)   # first guess
    h = ub[:3] + target / tn * (m.spec.clearance_m + defl)
    mu = 1e-3
    kscale = m.n_elements * m.exponent * m.k_b * defl ** (m.exponent - 1.0)   # N/m

    def err(hh: np.ndarray) -> np.ndarray:
        s.housing = hh
        return shaft_force(s, ub) - target

    e = err(h)
    for _ in range(300):
        Kt = m.stiffness(s.sign * (ub[:3] - h), 0.0, s.phase_t0)
        d = np.maximum(np.diag(Kt), kscale * 1e-3)
        dh = linalg.solve(Kt + mu * np.diag(d), -e)
        e_new = err(h + dh)
        if np.linalg.norm(e_new) < np.linalg.norm(e):
            h, e = h + dh, e_new
            mu = max(mu * 0.1, 1e-12)
            if np.abs(e).max() < 1e-9 * tn:
                s.housing = h
                return h
        else:
            mu *= 10
            if mu > 1e12:
                break
    s.housing = h
    if np.abs(e).max() < 1e-6 * tn:
        return h
    raise PhysicsConfigError(f"{source}: bearing '{s.name}' cannot carry the prescribed load "
                             f"{target.round(1).tolist()} N (residual {np.abs(e).max():.3g} N); "
                             "an axial load needs a contact angle > 0")
