"""The physics model reduced to its lowest linearised modes, laid out for the integration
kernels (:mod:`orbitrig.sim.physics.kernels`), with the tolerances and step sizes the
integrators use."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from orbitrig.sim.physics.beam import RZ
from orbitrig.sim.physics.model import PhysicsModel

#: ETD steps per passage of a defect edge (the shortest event of the motion)
EDGE_STEPS = 6.0


@dataclass
class ReducedModel:
    """The model projected on its ``m`` lowest modes, in the layout the kernels take: modal
    stiffness ``lam`` (rad²/s²) and damping ``D``, the modes ``Phi``, the bearings' rows ``P``,
    the kernel arguments ``args``, absolute tolerances of the modal state, the adaptive
    integrator's largest step ``hmax`` and the fixed integrator's step ``step`` (s)."""

    m: int
    lam: np.ndarray
    D: np.ndarray
    Phi: np.ndarray
    P: np.ndarray
    args: tuple[Any, ...]
    atol_q: np.ndarray
    atol_v: np.ndarray
    hmax: float
    step: float


def reduce(model: PhysicsModel, n_modes: int | None = None) -> ReducedModel:
    """Project the model on its ``n_modes`` lowest linearised modes (default: those up to
    mode_cutoff_hz) and lay out the kernel arguments."""
    m = model.n_modes() if n_modes is None else int(min(max(n_modes, 1), model.Phi.shape[1]))
    Phi = model.Phi[:, :m]
    lam = model.omega[:m] ** 2
    D = Phi.T @ model.C_total @ Phi
    sites = model.contact_sites
    B = len(sites)
    rows = np.vstack([model.rows_at(s.z_m)[[0, 1, 2, RZ]] for s in sites])
    P = np.ascontiguousarray(rows @ Phi)
    u0b = rows @ model.u0
    F0b = np.concatenate([s.static_force for s in sites])
    KL = np.array([s.tangent for s in sites])
    hous = np.array([s.housing for s in sites])
    sgn = np.array([s.sign for s in sites])
    maxrows = max(s.bearing.rows for s in sites)
    nel = np.array([s.bearing.n_elements for s in sites], dtype=np.int64)
    nrow = np.array([s.bearing.rows for s in sites], dtype=np.int64)
    cphi = np.zeros((B, maxrows))
    sphi = np.zeros((B, maxrows))
    for i, s in enumerate(sites):
        ang = s.bearing.contact_angles_rad
        cphi[i, :ang.size] = np.cos(ang)
        sphi[i, :ang.size] = np.sin(ang)
    kb = np.array([s.bearing.k_b for s in sites])
    alpha = np.array([s.bearing.exponent for s in sites])
    clr = np.array([s.bearing.spec.clearance_m for s in sites])
    ftf = np.array([s.bearing.cage_order for s in sites])
    phase = np.array([s.phase for s in sites])
    dsite = model.defect_site
    if dsite is None:
        dbear, (dgeom, tabc, tabs) = -1, sites[0].bearing.defect_args(None)
    else:
        dbear = sites.index(dsite)
        dgeom, tabc, tabs = dsite.bearing.defect_args(dsite.defect)
    args = tuple(np.ascontiguousarray(a) if isinstance(a, np.ndarray) else a for a in (
        lam, D, P, u0b, F0b, KL, hous, sgn, float(model.speed_rad_s), nel, nrow, cphi, sphi, kb,
        alpha, clr, ftf, phase, int(dbear), dgeom, tabc, tabs))
    # tolerances: a modal error maps to a displacement error through the mode's largest
    # translation (or rotation times the encoder radius); velocity errors over 1/ω
    R = model.rig.encoder.radius_m
    trans = np.zeros(model.n_dof, bool)
    for f_ in (0, 1, 2):
        trans[f_:model.beam.n_dof:6] = True
    scale = np.maximum(np.abs(Phi[trans]).max(axis=0), R * np.abs(Phi[~trans]).max(axis=0))
    atol_q = model.params.atol_m / scale
    atol_v = atol_q * model.omega[:m]
    # the adaptive integrator's largest step resolves a defect's edges and width; the fixed
    # ETD step is [physics].step_s, and at least EDGE_STEPS steps per defect edge passage
    hmax = 1e-3
    step = model.params.step_s
    if dsite is not None and dsite.defect is not None:
        d = dsite.defect
        turns_with_defect = d.ring == dsite.bearing.spec.rotating_ring
        cage_rel = abs(dsite.bearing.cage_order - (1.0 if turns_with_defect else 0.0)) \
            * model.speed_rad_s
        v_rel = cage_rel * dsite.bearing.raceway_radius(d.ring)
        hmax = min(hmax, 0.5 * d.edge_m / v_rel, 0.25 * d.width_m / v_rel)
        step = min(step, d.edge_m / v_rel / EDGE_STEPS)
    return ReducedModel(m, lam, D, Phi, P, args, np.ascontiguousarray(atol_q),
                        np.ascontiguousarray(atol_v), hmax, step)
