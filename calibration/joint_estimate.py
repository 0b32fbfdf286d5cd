"""The joint estimator's combination step: all sensors together, order by order.

Each sensor's synchronous average is resampled onto a uniform grid of true angle
(:func:`orbitrig.calibration.uniform_angle.to_uniform`; edge i sits at 2πi/N + c[i]) in a common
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
sensor (best linear unbiased prediction). The per-order K×K algebra is compiled
(:mod:`orbitrig.calibration.joint_kernels`).

The ring shifts also give the direction of rotation and the sensors' measured angles
(:func:`layout_direction`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from orbitrig.calibration.bound import band_pool_same, integer_order_density
from orbitrig.calibration.errors import EstimationError
from orbitrig.calibration.joint_kernels import golden_peak, revolution_scatter, ring_estimators
from orbitrig.calibration.revolution_average import (
    Combined,
    Revolutions,
    common_revolutions,
    per_revolution,
    weighted_mean,
)
from orbitrig.calibration.sensor_track import Track
from orbitrig.calibration.spectral import irfft_rows, pole_orders, remove_low_orders, rfft_rows
from orbitrig.calibration.uniform_angle import (STEP_TOL, eval_near_grid, from_uniform_rows,
                                                to_uniform_at, to_uniform_rows)

TWO_PI = 2.0 * math.pi

#: orders pooled on each side when estimating the cross-sensor covariance of the joint method
COV_BAND = 12
#: Newton steps of the ring shifts' maximum-likelihood refinement in each refining pass
SHIFT_NEWTON_STEPS = 3
#: an order whose non-synchronous variance exceeds this many times the median weighs less in
#: the ring-shift correlation (inversely to its variance)
SHIFT_OUTLIER = 1000.0
#: orders pooled on each side for the covariance of the averages at an integer order (from the
#: record's spectrum beside that order, :func:`orbitrig.calibration.bound.integer_order_density`)
DENSITY_BAND = 2
#: backfit passes that measure that covariance afresh (later ones keep the last): the first
#: pass's residuals (those of the ring shifts) are of a speed fit made without the signature,
#: which takes part of the ring's low orders and leaves their aliases (order n at |n − k·knots
#: per revolution|, e.g. 17 % of order 2 at order 1.3 with 3.3 knots) beside the low orders;
#: the second pass's residuals, fitted with the first estimate, are free of them
DENSITY_PASSES = 2
#: the resampling of a finite difference's neighbours (the order-1 term moved by 1e-5 rad)
#: stops at this step (rad): their difference from the base, ~``eps``, is then known to
#: 1e-6, beyond what the difference's own truncation keeps
VARIANT_TOL = 1e-11
#: ridge added to that covariance (fraction of its mean diagonal)
COV_RIDGE = 1e-3
#: an order whose averages hold, beyond the common ring, this many times the variance of the
#: covariance's dominant direction along it holds a quasi-synchronous line (a speed-fluctuation
#: sinusoid within the record's resolution of the order); the ring shifts' refinement counts it
#: at its measured size
LINE_EXCESS = 30.0
#: a direction across sensors whose share of the scatter exceeds the weakest by this factor is
#: treated as a nuisance of unknown size (a defect's orbit along one direction)
DEFLATE_RATIO = 8.0
#: orders pooled on each side for the size of that nuisance in the averages (its harmonics are
#: narrow lines: little pooling)
NUISANCE_BAND = 2


def band_pool(x: np.ndarray, use: np.ndarray, band: int) -> np.ndarray:
    """Mean of x (leading axis = order) over the orders within ±band where ``use`` is true."""
    m = np.where(use.reshape((-1,) + (1,) * (x.ndim - 1)), x, 0.0)
    cs = np.concatenate([np.zeros((1,) + x.shape[1:], dtype=x.dtype), np.cumsum(m, axis=0)])
    cnt = np.concatenate([[0], np.cumsum(use)])
    idx = np.arange(x.shape[0])
    lo = np.clip(idx - band, 0, x.shape[0])
    hi = np.clip(idx + band + 1, 0, x.shape[0])
    pooled: np.ndarray = (cs[hi] - cs[lo]) / np.maximum(cnt[hi] - cnt[lo], 1).reshape(
        (-1,) + (1,) * (x.ndim - 1))
    return pooled


def ring_shift(za: np.ndarray, zb: np.ndarray, use: np.ndarray, N: int,
               weight: np.ndarray | None = None) -> float:
    """Shift δ (edges, real, 0 ≤ δ < N) with zb(n) ≈ za(n)·exp(2πi n δ/N) on the orders
    ``use``: the peak of the band-limited cross-correlation, refined to a fraction of an edge.
    ``weight`` (per order): the orders' weights, the inverse of their non-synchronous variance
    (a speed fluctuation near an order then cannot pull the shift)."""
    x = np.where(use, zb * np.conj(za) * (1.0 if weight is None else weight), 0.0)
    xc = irfft_rows(np.conj(x), N)             # xc[d] = Re Σ x(n) e^{-2πi n d/N} (up to scale)
    k0 = int(np.argmax(xc))
    # golden-section refinement within ±1 edge of the best lag (48 steps: 2e-10 edges)
    peak = golden_peak(np.ascontiguousarray(x, dtype=np.complex128), N, k0 - 1.0, k0 + 1.0, 48)
    return float(np.mod(peak, N))


def shift_objective(delta: np.ndarray, z: np.ndarray, n: np.ndarray, Vi: np.ndarray,
                    N: int) -> np.ndarray:
    """The generalised least-squares fit of a common ring to the averages ``z`` (n, K) at the
    orders ``n`` with the ring shifts ``delta`` (edges; (P, K): P sets at once):
    Σ_n |φᴴV⁻¹z|² / φᴴV⁻¹φ (the ring profiled out; its maximum is the shifts'
    maximum-likelihood estimate). Returns (P,)."""
    phi = np.exp(2j * np.pi * n[None, :, None] * delta[:, None, :] / N)     # (P, n, K)
    Viphi = (Vi[None] @ phi[..., None])[..., 0]
    num = np.abs(np.sum(np.conj(Viphi) * z[None], axis=2)) ** 2
    den = np.real(np.sum(np.conj(phi) * Viphi, axis=2))
    out: np.ndarray = np.sum(num / np.maximum(den, 1e-300), axis=1)
    return out


def refine_shifts(delta: np.ndarray, z: np.ndarray, n: np.ndarray, Vi: np.ndarray, N: int,
                  steps: int = SHIFT_NEWTON_STEPS, h: float = 1e-3) -> np.ndarray:
    """The ring shifts (the first sensor's fixed at 0) moved to the maximum of
    :func:`shift_objective`, by Newton steps on central differences (``h`` edges, all the
    points of a step in one evaluation); a step that does not improve the fit is not taken."""
    d = np.asarray(delta, dtype=np.float64).copy()
    K = d.size
    if K < 2:
        return d
    m = K - 1
    e = np.eye(K)[1:] * h
    pairs = [(i, j) for i in range(m) for j in range(i + 1, m)]
    for _ in range(steps):
        pts = np.concatenate([d[None], d + e, d - e]
                             + ([np.stack([d + e[i] + e[j] for i, j in pairs])] if pairs
                                else []))
        f = shift_objective(pts, z, n, Vi, N)
        f0, fp, fm = f[0], f[1:1 + m], f[1 + m:1 + 2 * m]
        g = (fp - fm) / (2 * h)
        H = np.diag((fp - 2 * f0 + fm) / h ** 2)
        for q, (i, j) in enumerate(pairs):
            H[i, j] = H[j, i] = (f[1 + 2 * m + q] - fp[i] - fp[j] + f0) / h ** 2
        try:
            step = -np.linalg.solve(H, g)
        except np.linalg.LinAlgError:
            break
        if not np.all(np.isfinite(step)) or np.max(np.abs(step)) > 0.5:
            break
        trial = d.copy()
        trial[1:] += step
        if shift_objective(trial[None], z, n, Vi, N)[0] < f0:
            break
        d = trial
        if np.max(np.abs(step)) < 1e-7:
            break
    return d


def line_term(cov: np.ndarray, z: np.ndarray, phi: np.ndarray, Vi: np.ndarray,
              excess: float = LINE_EXCESS) -> np.ndarray:
    """The quasi-synchronous lines in the averages ``z`` (n, K) at ring orders with phase
    vectors ``phi`` (n, K), as a covariance (n, K, K) to add to ``cov``: at an order where what
    the common ring (fitted by generalised least squares with the inverse covariance ``Vi``)
    leaves along the dominant direction v of ``cov`` exceeds ``excess`` times its variance
    there, that misfit's power p, as p·vvᴴ (zero elsewhere). The bins beside an order, where the
    covariance is measured, see only a line's sidelobes; counted at its size, it cannot pull a
    fit."""
    lam, vec = np.linalg.eigh(cov)
    v = vec[:, :, -1]
    Vphi = (Vi @ phi[:, :, None])[:, :, 0]
    G = np.sum(np.conj(Vphi) * z, axis=1) / np.real(np.sum(np.conj(phi) * Vphi, axis=1))
    p = np.abs(np.sum(np.conj(v) * (z - phi * G[:, None]), axis=1)) ** 2
    p = np.where(p > excess * lam[:, -1], p, 0.0)
    out: np.ndarray = p[:, None, None] * (v[:, :, None] * np.conj(v)[:, None, :])
    return out


def shift_weights(var: np.ndarray, use: np.ndarray) -> np.ndarray:
    """Weights of the orders in the ring-shift correlation: the inverse of their
    non-synchronous variance ``var`` relative to ``SHIFT_OUTLIER`` times its median over the
    orders ``use``, capped at 1: only orders far noisier than the rest (a speed fluctuation at
    that order) weigh less."""
    med = float(np.median(var[use])) if use.any() else 1.0
    w: np.ndarray = np.minimum(1.0, SHIFT_OUTLIER * med / np.maximum(var, 1e-300))
    return w


def combine_joint(tracks: Sequence[Track], revs: Revolutions, pole_pairs: int,
                  stats: dict[str, Any], state: dict[str, Any]) -> Combined:
    """One joint combination of the sensors' residuals (see the module docstring); the joint
    model's checks go into ``stats``. ``state`` carries the ring shifts and the ring's order-1
    position term between backfit iterations: they are refined in the first two and then kept
    (they hardly move)."""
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
    R = np.stack([per_revolution(tr.resid, rows, N) for tr, rows in zip(tracks, revs.rows)])
    mean_rows = np.einsum("m,kmn->kn", w, R) / wsum
    means = remove_low_orders(mean_rows[rows_k, to_own])
    ramp = np.exp(-2j * np.pi * np.outer(revs.frac, orders) / N)      # (K, n_ord)
    undo = np.conj(ramp)
    if "scatter_shape" not in state:
        # mean and covariance of the per-revolution scatter (noise and non-synchronous motion):
        # its shape across the sensors tells a dominant direction (first pass; later passes
        # move the residuals' non-synchronous part too little to change it)
        zbar0, C = revolution_scatter(rfft_rows(R), ramp, w)
        cidx = np.flatnonzero(ring)
        state["scatter_shape"] = np.sum(C[cidx] / np.maximum(np.real(np.einsum(
            "nkk->n", C[cidx])), 1e-300)[:, None, None], axis=0)
    else:
        zbar0 = rfft_rows(mean_rows) * ramp

    def grid_offsets(amp: np.ndarray) -> np.ndarray:
        """Per sensor, rfft of (uniform-grid samples − edge values) in the common frame, for the
        ring's once-per-revolution term ``amp[..., k]`` (own frame) in the edge positions; a
        leading axis of ``amp`` gives several at once, (..., K, n_ord)."""
        once = np.real(amp[..., None] * np.exp(1j * grid))
        target = means + once
        flat = target.reshape(-1, N)
        disp = None
        if "c_own" in state:
            # the edges sit where the signature puts them, not where the averages' whole
            # content would: with the last pass's estimate as their displacement, a
            # non-synchronous line in the averages is resampled, not taken for a position
            # (its order-2 part would put sidebands on the pole-pair orders)
            diff = (means - state["c_own"])[rows_k, to_common]
            common = np.mean(diff, axis=0)[None, :]
            disp = np.broadcast_to(means - common[:, to_own][0] + once,
                                   target.shape).reshape(-1, N)

        def resample(v: np.ndarray, rows: slice, start: np.ndarray | None,
                     tol: float) -> np.ndarray:
            if disp is None:
                return to_uniform_rows(v, 12, start, tol)
            return to_uniform_at(v, disp[rows], 12, start, tol)

        def warm(v: np.ndarray, base: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
            # a solution for nearly the same targets, moved by the change of target (the
            # fixed point is the same; a few steps reach it)
            reps = v.shape[0] // K
            guess: np.ndarray = np.tile(base[1], (reps, 1)) + (v - np.tile(base[0], (reps, 1)))
            return guess

        # the last solution for the K sensors starts the solve (the backfitting moves the
        # targets less each pass); the rows after the first K, a finite difference's
        # neighbours, start from the first K and stop at VARIANT_TOL
        prev = state.get("uniform")
        head = slice(0, K)
        h = resample(flat[head], head, None if prev is None else warm(flat[head], prev),
                     STEP_TOL)
        state["uniform"] = (flat[head], h)
        if flat.shape[0] > K:
            rest = slice(K, None)
            h = np.concatenate([h, resample(flat[rest], rest, warm(flat[rest], (flat[head], h)),
                                            VARIANT_TOL)])
        d = (h - flat).reshape(target.shape)
        offsets: np.ndarray = rfft_rows(d[..., rows_k, to_common]) * ramp
        return offsets

    # covariance of the averages at each integer order, from the record's spectrum beside it
    # (measured on the first pass's residuals, those of the ring shifts, and again on the
    # second's, then kept: once the first estimate is in the speed fit, the bins beside the
    # orders hardly change as the signature converges)
    if state.get("passes", 0) < DENSITY_PASSES or "density" not in state:
        # the first pass's residuals are those the ring shifts were measured on
        dens = state.pop("density_raw", None) if state.get("passes", 0) == 0 else None
        if dens is None:
            dens = integer_order_density(tracks, revs)
        state.pop("density_raw", None)
        state["density"] = (band_pool_same(dens, ring, DENSITY_BAND),
                            band_pool_same(dens, pole, DENSITY_BAND))
    cov, cov_pole = state["density"]
    scale = np.real(np.trace(cov, axis1=1, axis2=2)) / K
    # an order with (nearly) nothing beside it gets the ridge of the typical order
    floor = COV_RIDGE * float(np.median(scale[ring])) + 1e-300
    cov = cov + np.maximum(COV_RIDGE * scale, floor)[:, None, None] * np.eye(K)
    idx = np.flatnonzero(ring)
    cov_r = cov[idx]
    # The non-synchronous motion of a defect pushes the shaft along one direction: its share of
    # every order's scatter is one fixed vector across the sensors. The scatter understates how
    # much of it leaks into the averages near integer orders, so when one direction clearly
    # dominates (over all ring orders, each normalised) it is projected out altogether.
    shape = state["scatter_shape"]
    lam, vec = np.linalg.eigh(shape)
    stats["scatter_eigen_ratio"] = float(lam[-1] / max(lam[0], 1e-300))
    cov_scatter = cov_r
    u = None
    if K >= 3 and lam[-1] > DEFLATE_RATIO * max(lam[0], 1e-300):
        u = vec[:, -1]
        big = 1e6 * np.maximum(np.real(np.einsum("nkk->n", cov_r)), 1e-300)
        cov_r = cov_r + big[:, None, None] * np.outer(u, np.conj(u))[None]
        stats["nuisance_direction"] = np.abs(u).tolist()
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
    dvar = np.real(np.einsum("nkk->nk", cov))
    for _ in range(refine):
        zbar = zbar0 + offsets
        for k in range(1, K):
            delta[k] = ring_shift(zbar[0], zbar[k], ring, N,
                                  shift_weights(dvar[:, 0] + dvar[:, k], ring))
        phi = np.exp(2j * np.pi * np.outer(delta, orders) / N)      # (K, n_ord)
        own1 = np.exp(2j * np.pi * (delta + shifts + revs.frac) / N)
        _, Mproj = metric(phi[:, idx].T)
        # the model at a1 and at a1 + ε, a1 + iε in one batch (finite-difference Jacobian)
        go = grid_offsets(np.stack([a1 * own1, (a1 + eps) * own1, (a1 + 1j * eps) * own1]))
        base = go[0]
        jac = [(go[j] - base) / eps for j in (1, 2)]
        cols = [jc[:, idx].T for jc in jac]
        r0 = (zbar0 + base)[:, idx].T
        Araw = np.array([[quad(ci, Mproj, cj) for cj in cols] for ci in cols])
        brhs = -np.array([quad(ci, Mproj, r0) for ci in cols])
        try:
            step = np.linalg.solve(Araw, brhs)
        except np.linalg.LinAlgError:
            break
        a1 = a1 + step[0] + 1j * step[1]
        # the model at the new a1 to first order, from the same differences (the next pass
        # resamples it exactly): what that leaves out is ~1e-10 rad (measured on the paper
        # bench: 6e-11 rad in the first pass, 2e-11 in the second)
        offsets = base + step[0] * jac[0] + step[1] * jac[1]
    if refine and state["passes"] == 2:
        # (on the second pass's residuals: the first pass's speed fits still hold the signature)
        zr_now = (zbar0 + offsets)[:, idx].T
        if "cross" in state:
            zr_now = zr_now - state["cross"].T
        # (a quasi-synchronous line weighs in the shifts' likelihood as if known to the
        # variance beside its order: counted at its size, it does not pull them)
        lines = line_term(cov_scatter, zr_now, phi[:, idx].T, Vi0)   # φ of these shifts
        stats["line_orders"] = int(np.count_nonzero(np.real(np.einsum("nkk->n", lines))))
        Vi_shift = np.linalg.inv(cov_r + lines) if stats["line_orders"] else Vi0
        delta = refine_shifts(delta, zr_now, orders[idx], Vi_shift, N)
    state["a1"], state["delta"] = a1, delta.copy()
    phi = np.exp(2j * np.pi * np.outer(delta, orders) / N)
    own1 = np.exp(2j * np.pi * (delta + shifts + revs.frac) / N)
    phi_r = np.ascontiguousarray(phi[:, idx].T)
    Viphi, Mproj = metric(phi_r)
    stats["ring_order1_rad"] = float(abs(a1))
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
        sig_u = band_pool(full, ring, NUISANCE_BAND)[idx]
        cov_r = cov_scatter + sig_u[:, None, None] * np.outer(u, np.conj(u))[None]
        stats["nuisance_rms_rad"] = float(np.sqrt(2.0 * np.sum(sig_u)) / N)
    cov_r = np.ascontiguousarray(cov_r)

    def solve(zr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Estimator L per ring order and the sensor-specific variance τ² (per order band) for
        the averages ``zr`` (n, K): τ² from what the common-ring model leaves beyond noise
        (:func:`orbitrig.calibration.joint_kernels.ring_estimators`), refined from its last
        estimate by one step (the first time: TAU_STEPS steps from 0), so that over the
        backfitting's passes it reaches the fixed point of that refinement."""
        last = state.get("tau2")
        if last is not None and last.shape == (idx.size,):
            L, t2 = ring_estimators(cov_r, phi_r, np.ascontiguousarray(zr), idx, ring, COV_BAND,
                                    last, 1)
        else:
            L, t2 = ring_estimators(cov_r, phi_r, np.ascontiguousarray(zr), idx, ring, COV_BAND)
        state["tau2"] = t2
        return L, t2

    def apply(L: np.ndarray, z: np.ndarray) -> np.ndarray:
        """L(n) z(n) per order, z (n, K)."""
        lz: np.ndarray = (L @ z[:, :, None])[:, :, 0]
        return lz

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
        h_own = irfft_rows(spec * undo, N)[rows_k, to_own]
        f = rfft_rows(h_own)
        pole_part = np.where(pole, f, 0.0)
        pole_part[:, :2] = 0.0
        ring_part = irfft_rows(np.where(pole, 0.0, f), N)
        x = eval_near_grid(pole_part, -ring_part, N) - irfft_rows(pole_part, N)
        x_raw = (rfft_rows(x[rows_k, to_common]) * ramp)[:, idx]
        # β: least misfit of the common-ring model for z − β·x (GLS metric of the scatter)
        xr = x_raw.T
        num = quad(xr, Mproj, zr)
        den = quad(xr, Mproj, xr)
        beta = float(np.clip(num / den, -2.0, 2.0)) if den > 0 else 0.0
        cross = beta * x_raw
    state["cross"] = cross
    # the estimators of the last round serve the new term too: L depends on it only through τ²,
    # and at the backfitting's fixed point the term no longer moves
    model = apply(L, zr - cross.T) + cross.T
    stats["cross_term_beta"] = beta
    stats["cross_term_rms_rad"] = float(np.sqrt(2.0 * np.sum(np.abs(cross) ** 2) / K) / N)
    stats["ring_shift_edges"] = delta.tolist()
    # what a purely common ring leaves in the averages (relative): model consistency
    pure = np.sum(np.conj(Viphi) * (zr - cross.T), axis=1) / np.real(
        np.sum(np.conj(phi_r) * Viphi, axis=1))
    stats["ring_model_misfit"] = float(np.sqrt(
        np.sum(np.abs(zr - cross.T - phi_r * pure[:, None]) ** 2)
        / max(np.sum(np.abs(zr) ** 2), 1e-300)))
    stats["sensor_specific_rms_rad"] = float(np.sqrt(np.sum(tau2) * 2.0) / N * K ** 0.5)
    gain = np.real(np.einsum("nkl,nlm,nkm->n", L, cov_r, np.conj(L)))
    stats["joint_variance_ratio"] = float(gain.sum() / max(np.real(
        np.einsum("nkk->n", cov_r)).sum(), 1e-300))
    spec_bar = zbar.copy()
    spec_bar[:, :2] = 0.0
    spec_bar[:, idx] = model.T
    h_common = irfft_rows(spec_bar * undo, N)
    # common position p = (count + shift) mod N -> own edge order; then from the uniform grid
    # back to the edges (with the ring's order-1 term in the positions)
    h_own = h_common[rows_k, to_own] + np.real((a1 * own1)[:, None] * np.exp(1j * grid))
    prev = state.get("edges")
    start = prev[1] + (h_own - prev[0]) if prev is not None else None
    c_raw = from_uniform_rows(h_own, 8, start)
    state["edges"] = (h_own, c_raw)
    c_own = remove_low_orders(c_raw)
    state["c_own"] = c_own

    def uncertainties() -> list[np.ndarray]:
        """Per sensor, the standard error of each edge's estimate: the same linear estimator
        applied to the covariance of the averages at each integer order (ring orders: L V Lᴴ;
        the pole-pair multiples: each sensor's own), summed over the orders (Parseval; the
        noise is stationary, so every edge has the same)."""
        # the covariance measured afresh on the final residuals (the bound uses it too)
        dens = integer_order_density(tracks, revs)
        fin_ring = band_pool_same(dens, ring, DENSITY_BAND)
        fin_pole = band_pool_same(dens, pole, DENSITY_BAND)
        state["density"] = (fin_ring, fin_pole)
        var = np.zeros((K, n_ord))
        var[:, idx] = np.real(np.einsum("nkl,nlm,nkm->kn", L, fin_ring[idx], np.conj(L)))
        own = pole.copy()
        own[:2] = False
        var[:, own] = np.real(np.einsum("nkk->kn", fin_pole[own]))
        weight = np.full(n_ord, 2.0)
        weight[:2] = 0.0
        if N % 2 == 0:
            weight[-1] = 1.0
        per_edge = np.sqrt(var @ weight) / N
        return [np.full(N, per_edge[k]) for k in range(K)]

    return [c_own[k] for k in range(K)], uncertainties


def ring_shifts(tracks: Sequence[Track], window: str, pole_pairs: int
                ) -> tuple[np.ndarray, Revolutions, np.ndarray]:
    """Ring shift δ_k (edges, common frame) of every sensor against the first, from the
    synchronous averages of the current residuals; the revolutions and the covariance of the
    averages per order (:func:`orbitrig.calibration.bound.integer_order_density`) it used."""
    revs = common_revolutions(tracks, window, joint=True)
    N = tracks[0].src.edges_per_rev
    n_ord = N // 2 + 1
    orders = np.arange(n_ord)
    ring = ~pole_orders(n_ord, pole_pairs)
    ring[:2] = False
    w = revs.weights[0]
    z = []
    for k, (tr, rows) in enumerate(zip(tracks, revs.rows)):
        m = weighted_mean(per_revolution(tr.resid, rows, N), w)
        z.append(np.fft.rfft(m) * np.exp(-2j * np.pi * orders * revs.frac[k] / N))
    dens = integer_order_density(tracks, revs)
    dvar = np.real(np.einsum("nkk->nk", dens))
    delta = np.array([0.0] + [ring_shift(z[0], zk, ring, N,
                                         shift_weights(dvar[:, 0] + dvar[:, k], ring))
                              for k, zk in enumerate(z[1:], start=1)])
    return delta, revs, dens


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
        wrapped: np.ndarray = np.abs(np.mod(a + N / 2, N) - N / 2)
        return wrapped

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
