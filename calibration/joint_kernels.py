"""Per-order linear algebra of the joint estimate (:mod:`orbitrig.calibration.joint_estimate`),
compiled (numba).

At each ring order n the joint method works with K×K complex matrices (K sensors, a handful):
the covariance of the averages' scatter, its inverse, the projector onto the common ring
phase vector φ(n). Numpy's batched calls would spend most of the time dispatching dozens of
small array operations per order band; :func:`ring_estimators` loops over the orders once
per step and does the K×K algebra in scalars (Gauss–Jordan with partial pivoting for the
inverse: the matrices are Hermitian positive definite, the pivoting keeps it stable when a
nuisance direction is weighted 10⁶ times the noise). One kernel rather than several keeps the
first call's compilation short (it is cached on disk afterwards).
"""

from __future__ import annotations

import math

import numba
import numpy as np

#: steps of the sensor-specific variance estimate (each pools what the common ring leaves)
TAU_STEPS = 3


@numba.njit(cache=True, nogil=True)
def _solve_weights(cov: np.ndarray, tau2: float, phi: np.ndarray, A: np.ndarray,
                   Vi: np.ndarray, g: np.ndarray) -> None:
    """For one order: V = cov + τ²I, Vi = V⁻¹ and g = V⁻¹φ / (φᴴV⁻¹φ) (so Ĝ = gᴴz)."""
    K = phi.size
    for k in range(K):
        for l in range(K):
            A[k, l] = cov[k, l]
            Vi[k, l] = 1.0 if k == l else 0.0
        A[k, k] += tau2
    for col in range(K):
        piv = col
        best = abs(A[col, col])
        for r in range(col + 1, K):
            if abs(A[r, col]) > best:
                best = abs(A[r, col])
                piv = r
        if piv != col:
            for j in range(K):
                tmp = A[col, j]
                A[col, j] = A[piv, j]
                A[piv, j] = tmp
                tmp = Vi[col, j]
                Vi[col, j] = Vi[piv, j]
                Vi[piv, j] = tmp
        d = 1.0 / A[col, col]
        for j in range(K):
            A[col, j] *= d
            Vi[col, j] *= d
        for r in range(K):
            if r != col:
                f = A[r, col]
                for j in range(K):
                    A[r, j] -= f * A[col, j]
                    Vi[r, j] -= f * Vi[col, j]
    den = 0j
    for k in range(K):
        s = 0j
        for l in range(K):
            s += Vi[k, l] * phi[l]
        g[k] = s
        den += np.conj(phi[k]) * s
    for k in range(K):
        g[k] /= den


@numba.njit(cache=True, nogil=True)
def ring_estimators(cov: np.ndarray, phi: np.ndarray, z: np.ndarray, idx: np.ndarray,
                    ring: np.ndarray, band: int, tau2_start: np.ndarray | None = None,
                    steps: int = TAU_STEPS) -> tuple[np.ndarray, np.ndarray]:
    """Linear estimators L(n) (n, K, K) of the sensors' signatures at the ring orders ``idx``
    from their averages ``z`` (n, K), and the sensor-specific variance τ² (n).

    Model per order: z = φ·G + s + ℓ with the ring's G free, sensor-specific parts s of
    variance τ² each and the averages' noise ℓ of covariance ``cov`` (n, K, K). τ² starts at 0
    (or at ``tau2_start``, a last estimate) and is refined ``steps`` times from what the
    common-ring fit leaves beyond noise,
    r = A z with A = I − φgᴴ: (|r|² − Re tr(A cov Aᴴ)) / Σ|A|², pooled over the ring orders
    (``ring``: mask over all orders) within ±``band`` and only then kept ≥ 0 (clipping each
    order first would leave a positive τ² where there is none). Then, with V = cov + τ²I,
    Ĝ = φᴴV⁻¹z / φᴴV⁻¹φ, ŝ = τ²V⁻¹(z − φĜ) and φĜ + ŝ = L z, L = P + τ²V⁻¹(I − P), P = φgᴴ."""
    n, K = phi.shape
    n_ord = ring.size
    A = np.empty((K, K), np.complex128)
    Vi = np.empty((K, K), np.complex128)
    g = np.empty(K, np.complex128)
    P = np.empty((K, K), np.complex128)
    tau2 = np.zeros(n) if tau2_start is None else tau2_start.copy()
    full = np.zeros(n_ord)
    cs = np.zeros(n_ord + 1)
    wfull = np.zeros(n_ord)
    cw = np.zeros(n_ord + 1)
    for _ in range(steps):
        for i in range(n):
            _solve_weights(cov[i], tau2[i], phi[i], A, Vi, g)
            shp = 0.0
            for k in range(K):
                for l in range(K):
                    P[k, l] = (1.0 if k == l else 0.0) - phi[i, k] * np.conj(g[l])
                    shp += P[k, l].real ** 2 + P[k, l].imag ** 2
            got = 0.0
            noise = 0.0
            for k in range(K):
                r = 0j
                for l in range(K):
                    r += P[k, l] * z[i, l]
                got += r.real ** 2 + r.imag ** 2
                for l in range(K):
                    s = 0j
                    for m in range(K):
                        s += cov[i, l, m] * np.conj(P[k, m])
                    noise += (P[k, l] * s).real
            # the order's estimate (got − noise)/shp has a standard deviation ∝ its noise per
            # element plus τ²: weighted by the inverse of its square, an order whose averages
            # hold a strong non-synchronous line cannot lend its scatter to τ²
            sd = noise / max(shp, 1e-12) + tau2[i]
            wgt = 1.0 / max(sd * sd, 1e-300)
            full[idx[i]] = wgt * (got - noise)
            wfull[idx[i]] = wgt * shp
        # weighted mean over the ring orders within ±band (running sums, as numpy's cumsum)
        for j in range(n_ord):
            cs[j + 1] = cs[j] + (full[j] if ring[j] else 0.0)
            cw[j + 1] = cw[j] + (wfull[j] if ring[j] else 0.0)
        for i in range(n):
            lo = max(idx[i] - band, 0)
            hi = min(idx[i] + band + 1, n_ord)
            tau2[i] = max((cs[hi] - cs[lo]) / max(cw[hi] - cw[lo], 1e-300), 0.0)
    L = np.empty((n, K, K), np.complex128)
    for i in range(n):
        _solve_weights(cov[i], tau2[i], phi[i], A, Vi, g)
        for k in range(K):
            for l in range(K):
                P[k, l] = phi[i, k] * np.conj(g[l])
        for k in range(K):
            for m in range(K):
                s = 0j
                for l in range(K):
                    s += Vi[k, l] * ((1.0 if l == m else 0.0) - P[l, m])
                L[i, k, m] = P[k, m] + tau2[i] * s
    return L, tau2


@numba.njit(cache=True, nogil=True)
def revolution_scatter(raw: np.ndarray, ramp: np.ndarray, w: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
    """The weighted mean over revolutions of per-revolution spectra and their scatter.

    ``raw`` (K, M, n): sensor k's spectrum in revolution m; ``ramp`` (K, n): the phase that
    takes sensor k to the common frame (Z = raw·ramp); ``w`` (M): revolution weights. Returns
    z̄ (K, n) = Σ w Z / Σ w and C (n, K, K) = Σ w (Z − z̄)(Z − z̄)ᴴ / Σ w."""
    K, M, n = raw.shape
    wsum = 0.0
    for m in range(M):
        wsum += w[m]
    rbar = np.zeros((K, n), np.complex128)
    for k in range(K):
        for m in range(M):
            for i in range(n):
                rbar[k, i] += w[m] * raw[k, m, i]
        for i in range(n):
            rbar[k, i] /= wsum
    zbar = np.empty((K, n), np.complex128)
    for k in range(K):
        for i in range(n):
            zbar[k, i] = rbar[k, i] * ramp[k, i]
    C = np.zeros((n, K, K), np.complex128)
    acc = np.empty(n, np.complex128)
    for k in range(K):
        for l in range(k, K):
            for i in range(n):
                acc[i] = 0j
            for m in range(M):              # orders innermost: contiguous in memory
                wm = w[m]
                for i in range(n):
                    acc[i] += wm * (raw[k, m, i] - rbar[k, i]) * np.conj(raw[l, m, i] - rbar[l, i])
            for i in range(n):
                v = acc[i] * ramp[k, i] * np.conj(ramp[l, i]) / wsum
                C[i, k, l] = v
                C[i, l, k] = np.conj(v)
    return zbar, C


@numba.njit(cache=True, nogil=True)
def _lag_correlation(x: np.ndarray, N: int, d: float) -> float:
    """Re Σ_n x(n)·exp(−2πi n d/N) (powers of one phasor: no exp per order)."""
    step = complex(math.cos(-2.0 * math.pi * d / N), math.sin(-2.0 * math.pi * d / N))
    p = 1.0 + 0j
    s = 0.0
    for n in range(x.size):
        s += (x[n] * p).real
        p *= step
    return s


@numba.njit(cache=True, nogil=True)
def golden_peak(x: np.ndarray, N: int, lo: float, hi: float, iterations: int) -> float:
    """Golden-section search of the maximum of Re Σ x(n)·exp(−2πi n d/N) over d in [lo, hi]
    (edges); returns the centre of the last bracket."""
    g = (math.sqrt(5.0) - 1.0) / 2.0
    a = hi - g * (hi - lo)
    b = lo + g * (hi - lo)
    fa = _lag_correlation(x, N, a)
    fb = _lag_correlation(x, N, b)
    for _ in range(iterations):
        if fa > fb:
            hi, b, fb = b, a, fa
            a = hi - g * (hi - lo)
            fa = _lag_correlation(x, N, a)
        else:
            lo, a, fa = a, b, fb
            b = lo + g * (hi - lo)
            fb = _lag_correlation(x, N, b)
    return 0.5 * (lo + hi)
