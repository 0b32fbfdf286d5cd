"""The Cramér–Rao lower bound of the per-edge signature, from the noise the recording itself shows.

The model is the joint calibration's (docs/explanation/calibration-method.md, "The bound"):
sensor k's synchronous average at order n (n cycles per revolution, common shaft-angle frame) is

    z̄_k(n) = φ_k(n) G(n) + ē_k(n)          (ring orders: not multiples of the pole pairs)
    z̄_k(n) = s_k(n) + ē_k(n)               (multiples of the pole pairs: each sensor's own)

with G(n) the ring's component (common, seen with the phase φ_k(n) = exp(2πi n δ_k/N)), s_k(n)
the sensor's own pattern and ē(n) the average of what is not synchronous: the edge-time
quantisation at the capture clock, the sensors' reading noise and the shaft's non-synchronous
motion (θ0 common to all sensors, the radial motion (X sin θ_k − Y cos θ_k)/R with its fixed
geometric pattern across the sensors). ē(n) is zero-mean complex Gaussian with the K×K
covariance S(n)/M_eff, S(n) the cross-spectral density of that content at order n per
revolution (whatever its structure: the motion's geometric pattern is a part of S) and M_eff the
effective number of averaged revolutions. The Fisher information of G(n) is then
M_eff φᴴ S⁻¹ φ, of s_k(n) M_eff / S_kk(n); the speed fit's nuisance parameters (a spline with
3.3 knots per revolution, not periodic) take no information from the orders ≥ 2 it cannot
follow, and the mean and order 1 are unobservable (excluded). The bound of sensor k's per-edge
RMS error is Parseval's sum of these variances over the orders 2 … N/2.

S(n) is measured on the recording: the cross-power of the record's DFT in the bins beside the
order's own (``NEIGHBOUR_BINS`` each side, :func:`integer_order_density`), which hold the same
non-synchronous content with the same leakage. Its shape across the sensors is pooled over the
neighbouring orders of the same kind whose covariance is alike (``BOUND_BAND`` each side, trace
within ``POOL_SIMILAR``); its size stays the order's own (:func:`band_pool_same`). Content
falling steeply towards an order from one side of its bins is overstated there, and the bound
errs high. θ0 is independent of the radial motion: at the orders where θ0 dominates S, their
measured coupling (chance, from a few bins) is not counted
(:func:`decouple_rotation`).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.fft

from orbitrig.calibration.revolution_average import Revolutions, per_revolution
from orbitrig.calibration.sensor_track import Track
from orbitrig.calibration.spectral import pole_orders

#: orders pooled on each side for the cross-spectral density S(n) of the bound
BOUND_BAND = 2
#: DFT bins on each side of an integer order whose cross-power gives the covariance there
NEIGHBOUR_BINS = 8
#: neighbours pooled into an order's covariance differ from it by at most this factor (trace)
POOL_SIMILAR = 10.0
#: ridge added to S(n) (fraction of its mean diagonal): keeps an exactly singular scatter finite
BOUND_RIDGE = 1e-9
#: an order whose covariance's dominant direction holds more than 1 − this of the power along
#: θ0's (1, …, 1), at least ``THETA0_DOMINANCE`` times the next eigenvalue, has θ0 dominant:
#: its coupling with the radial motion is not counted (:func:`decouple_rotation`)
THETA0_ALIGN = 1e-2
THETA0_DOMINANCE = 10.0


@dataclass(frozen=True)
class SignatureBound:
    """The bound of one recording: per sensor the per-edge RMS (rad) and per order the variance
    (rad², rfft units of one revolution); ``noise_floor_rms_rad`` the part the sensors' white
    noise alone (motion removed perfectly) would leave; ``revolutions_effective`` M_eff."""

    rms_rad: np.ndarray               # (K,)
    order_var: np.ndarray             # (K, n_ord)
    noise_floor_rms_rad: np.ndarray   # (K,)
    revolutions_effective: float


def band_pool_same(x: np.ndarray, use: np.ndarray, band: int,
                   similar: float = POOL_SIMILAR) -> np.ndarray:
    """The covariances ``x`` (n_ord, K, K) pooled over the orders within ±band where ``use``
    holds, for the orders where it holds (others keep their own value): the mean over those
    orders, scaled to the order's own trace. A neighbour whose trace differs from the order's
    own by more than the factor ``similar`` is left out (a strong line or a fluctuation at one
    order must not spread into its quiet neighbours, nor they dilute it). The pooling serves
    the covariance's shape across the sensors; its size stays the order's own, which a mean
    over a resonance (the orbit's vibration) or a leakage skirt would bias: at a peak towards
    the quieter neighbours (at 1500 rpm the 120 Hz vibration sits at order 4.8, and eight runs
    give an error 1.26 times such a bound, 1.08 times the order's own)."""
    n_ord = x.shape[0]
    tr = np.real(np.einsum("nkk->n", x))
    out = x.copy()
    idx = np.flatnonzero(use)
    acc = np.zeros((idx.size,) + x.shape[1:], dtype=x.dtype)
    cnt = np.zeros(idx.size)
    for d in range(-band, band + 1):
        j = idx + d
        ok = (j >= 0) & (j < n_ord)
        jj = np.clip(j, 0, n_ord - 1)
        ok &= use[jj]
        ratio = tr[jj] / np.maximum(tr[idx], 1e-300)
        ok &= (ratio <= similar) & (ratio >= 1.0 / similar)
        acc += np.where(ok[:, None, None], x[jj], 0.0)
        cnt += ok
    mean = acc / np.maximum(cnt, 1)[:, None, None]
    size = tr[idx] / np.maximum(np.real(np.einsum("nkk->n", mean)), 1e-300)
    out[idx] = mean * np.where(cnt > 0, size, 1.0)[:, None, None]
    return out


def decouple_rotation(S: np.ndarray, delta: np.ndarray, N: int,
                      align: float = THETA0_ALIGN, dominance: float = THETA0_DOMINANCE
                      ) -> np.ndarray:
    """The covariances ``S`` (n, K, K, common shaft-angle frame) with the coupling between the
    common rotation θ0 and the radial motion removed where θ0 dominates.

    In the motion's coordinates (θ0 along (1, …, 1); X and Y along sin θ_k and cos θ_k,
    θ_k = 2π δ_k/N from the ring shifts ``delta`` in edges: a common offset or sign leaves that
    span unchanged) the blocks that couple θ0 with X and Y are set to zero at the orders whose
    dominant direction is θ0's (within ``align`` of its power, at least ``dominance`` times the
    next eigenvalue); elsewhere ``S`` is kept. There the offset of the measured direction from
    (1, …, 1) is the misplacement of an estimate from a few bins, not a separation: counted,
    it would make a ring that looks like θ0 (order 3 on sensors at 0/120/240°) seem separable
    from it. Fewer than three sensors, or sensors whose columns are not independent: ``S``
    unchanged."""
    K = S.shape[-1]
    if K < 3 or S.shape[0] == 0:
        return S
    th = 2.0 * np.pi * np.asarray(delta, dtype=np.float64) / N
    A = np.stack([np.ones(K), np.sin(th), np.cos(th)], axis=1).astype(np.complex128)
    if np.linalg.cond(A) > 1e6:
        return S
    lam, vec = np.linalg.eigh(S)
    along = np.abs(np.sum(vec[:, :, -1], axis=1)) ** 2 / K          # |<v, 1/√K>|²
    use = (along > 1.0 - align) & (lam[:, -1] >= dominance * np.maximum(lam[:, -2], 1e-300))
    if not use.any():
        return S
    Ap = np.linalg.pinv(A)
    Sm = Ap @ S[use] @ np.conj(Ap.T)                             # motion coordinates
    C = np.zeros_like(Sm)
    C[:, 0, 1:] = Sm[:, 0, 1:]
    C[:, 1:, 0] = Sm[:, 1:, 0]
    out = S.copy()
    out[use] = S[use] - A @ C @ np.conj(A.T)
    return out


def _bin_offsets(J: int) -> np.ndarray:
    """The bin offsets −J … −1, 1 … J beside an integer order."""
    return np.concatenate([np.arange(-J, 0), np.arange(1, J + 1)])


@functools.lru_cache(maxsize=8)
def _bin_kernel(M: int, J: int) -> np.ndarray:
    """e^{−2πi j m/M} for the bin offsets j and the revolutions m (read-only)."""
    out = np.exp(-2j * np.pi * np.outer(_bin_offsets(J), np.arange(M)) / M)
    out.setflags(write=False)
    return out


@functools.lru_cache(maxsize=8)
def _bin_twiddle(M: int, N: int, J: int) -> np.ndarray:
    """e^{−2πi j i/(MN)} for the bin offsets j and the edges i of a revolution (read-only)."""
    out = np.exp(-2j * np.pi * np.outer(_bin_offsets(J), np.arange(N)) / (M * N))
    out.setflags(write=False)
    return out


def integer_order_density(tracks: Sequence[Track], revs: Revolutions,
                          bins: int = NEIGHBOUR_BINS) -> np.ndarray:
    """Covariance across the sensors of the synchronous averages' non-synchronous part, per order
    (n_ord, K, K) complex, rfft units of one revolution (rad²).

    The average at order n is the record's DFT (the complete common revolutions end to end, each
    with its weight) at bin n·M, divided by the weights' sum. The signature lives only at those
    bins; the ``bins`` bins on each side (n ± j/M orders, j = 1 … ``bins``) hold the same
    non-synchronous content with the same leakage, so their mean cross-power is the covariance
    at the integer order itself — also for motion concentrated between the orders (a line, or a
    speed fluctuation the spline does not follow), which the scatter of single revolutions,
    blurred over ±1 order, overstates."""
    N = tracks[0].src.edges_per_rev
    n_ord = N // 2 + 1
    w = revs.weights[0]
    M = int(w.size)
    R = np.stack([per_revolution(tr.resid, rows, N) for tr, rows in zip(tracks, revs.rows)])
    J = int(max(1, min(bins, M // 4)))
    js = _bin_offsets(J)
    # only the bins n·M + j of the record's DFT (x[m, i] at sample m·N + i):
    # X(nM + j) = Σ_i e^{-2πi n i/N} e^{-2πi j i/(MN)} Σ_m x[m, i] e^{-2πi j m/M}
    E = _bin_kernel(M, J) * w[None, :]                                     # (2J, M)
    # one real matrix product per sensor (the kernel's real and imaginary rows stacked,
    # contiguous so that it goes to BLAS: 4J × M by M × N): (K, 2J, N)
    A = np.matmul(np.ascontiguousarray(np.concatenate([E.real, E.imag])), R)
    Y = A[:, :js.size] + 1j * A[:, js.size:]
    Y *= _bin_twiddle(M, N, J)[None]
    V = scipy.fft.fft(Y, axis=-1, workers=1)[:, :, :n_ord]                # (K, 2J, n_ord)
    # each sensor's revolutions start frac edges into the common frame: a phase per frequency
    # n + j/M, the product of one per order and one per bin offset
    frac = np.asarray(revs.frac, dtype=np.float64)[:, None]
    V *= np.exp(-2j * np.pi * frac * js[None, :] / (M * N))[:, :, None]
    V *= np.exp(-2j * np.pi * frac * np.arange(n_ord)[None, :] / N)[:, None, :]
    Vt = np.ascontiguousarray(V.transpose(2, 0, 1))                       # (n_ord, K, 2J)
    S: np.ndarray = (Vt @ np.conj(Vt).transpose(0, 2, 1)) / js.size / float(w.sum()) ** 2
    return S


def ring_order_mse(S: np.ndarray, phi: np.ndarray, tau2: np.ndarray) -> np.ndarray:
    """Per ring order and sensor, the least mean-square error of the sensor's signature
    φ_k G + s_k (n, K) when the averages are z = φG + s + e: G free, s the sensor-specific part
    (variance τ² each, independent), e of covariance S (n, K, K). It is the error of the best
    linear unbiased predictor L = P + τ²V⁻¹(I − P) (V = S + τ²I, P = φgᴴ, g = V⁻¹φ/φᴴV⁻¹φ):
    τ²(L − I)(L − I)ᴴ + L S Lᴴ, the Bayesian Cramér–Rao bound of this Gaussian model; with
    τ² = 0 it is 1/φᴴS⁻¹φ for every sensor."""
    n, K = phi.shape
    eye = np.eye(K)
    V = S + tau2[:, None, None] * eye
    x = np.linalg.solve(V, np.concatenate([phi[:, :, None], np.broadcast_to(eye, (n, K, K))],
                                          axis=2))
    Viphi, Vi = x[:, :, 0], x[:, :, 1:]
    den = np.real(np.sum(np.conj(phi) * Viphi, axis=1))
    g = Viphi / den[:, None]
    P = phi[:, :, None] * np.conj(g)[:, None, :]
    L = P + tau2[:, None, None] * (Vi @ (eye - P))
    D = L - eye
    mse = tau2[:, None, None] * (D @ np.conj(D.transpose(0, 2, 1))) + L @ S @ np.conj(
        L.transpose(0, 2, 1))
    out: np.ndarray = np.real(np.einsum("nkk->nk", mse))
    return out


def ring_averages(tracks: Sequence[Track], revs: Revolutions) -> np.ndarray:
    """The synchronous averages' spectra (K, n_ord) in the common frame (the signature)."""
    N = tracks[0].src.edges_per_rev
    n_ord = N // 2 + 1
    w = revs.weights[0]
    R = np.stack([per_revolution(tr.resid, rows, N) for tr, rows in zip(tracks, revs.rows)])
    mean = np.einsum("m,kmn->kn", w, R) / float(w.sum())
    ramp = np.exp(-2j * np.pi * np.outer(revs.frac, np.arange(n_ord)) / N)
    z: np.ndarray = scipy.fft.rfft(mean, axis=-1, workers=1) * ramp
    return z


def shift_nuisance_var(S: np.ndarray, phi: np.ndarray, z: np.ndarray, n: np.ndarray,
                       N: int) -> np.ndarray:
    """Per ring order and sensor (n, K), the bound of the sensor's signature when the ring
    shifts δ_1 … δ_K−1 are unknown too (δ_0 = 0: the first sensor's edges are the frame).

    Real parameters: per order the ring G = G_r + iG_i, over all orders the shifts. With the
    averages z ~ CN(φG, S), ∂z/∂G_r = φ, ∂z/∂G_i = iφ, ∂z/∂δ_k = (2πi n/N) φ_k G e_k = d_k,
    the Fisher information is 2 Re[∂ᴴ S⁻¹ ∂]: per order A = 2aI (a = φᴴS⁻¹φ), B (2 × K−1)
    = 2 (Re, Im) φᴴS⁻¹d_k, and C = Σ_n 2 Re dᴴS⁻¹d. The shifts' covariance is the inverse of
    the Schur complement C − Σ_n BᵀB/2a; sensor k's error at order n is
    φ_k (dG + i (2πn/N) G dδ_k), its variance follows from the joint covariance. ``z``: the
    averages (n, K), from which G is taken (Ĝ = φᴴS⁻¹z / a)."""
    nn, K = phi.shape
    m = K - 1
    Sinv_phi = np.linalg.solve(S, phi[:, :, None])[:, :, 0]             # (n, K)
    a = np.real(np.sum(np.conj(phi) * Sinv_phi, axis=1))                 # (n,)
    G = np.sum(np.conj(Sinv_phi) * z, axis=1) / np.maximum(a, 1e-300)    # (n,)
    c = 2.0 * np.pi * n / N
    # d_k = i c φ_k G e_k  (k = 1 … K-1)
    dk = 1j * (c * G)[:, None] * phi[:, 1:]                              # (n, m)
    # φᴴ S⁻¹ d_k = conj(S⁻¹φ)_k d_k (S Hermitian)
    pd = np.conj(Sinv_phi[:, 1:]) * dk                                   # (n, m)
    B = np.stack([2.0 * np.real(pd), 2.0 * np.imag(pd)], axis=1)         # (n, 2, m)
    Sinv = np.linalg.inv(S)
    Cn = 2.0 * np.real(np.conj(dk)[:, :, None] * Sinv[:, 1:, 1:] * dk[:, None, :])   # (n,m,m)
    Ceff = np.sum(Cn, axis=0) - np.einsum("nik,nil->kl", B, B / (2.0 * a)[:, None, None])
    try:
        Sd = np.linalg.inv(Ceff)
    except np.linalg.LinAlgError:
        Sd = np.full((m, m), np.inf)
    Ainv = 1.0 / (2.0 * a)                                               # A⁻¹ = I/(2a)
    AB = B * Ainv[:, None, None]                                         # A⁻¹B (n, 2, m)
    covG = Ainv[:, None, None] * np.eye(2)[None] + np.einsum("nik,kl,njl->nij", AB, Sd, AB)
    covGd = -np.einsum("nik,kl->nil", AB, Sd)                            # (n, 2, m)
    out = np.empty((nn, K))
    trG = covG[:, 0, 0] + covG[:, 1, 1]
    out[:, 0] = trG
    Gr, Gi = np.real(G), np.imag(G)
    for k in range(m):
        out[:, k + 1] = (trG + c ** 2 * np.abs(G) ** 2 * Sd[k, k]
                         + 2.0 * c * (-Gi * covGd[:, 0, k] + Gr * covGd[:, 1, k]))
    res: np.ndarray = np.maximum(out, 0.0)
    return res


def signature_bound(tracks: Sequence[Track], revs: Revolutions, pole_pairs: int,
                    delta: np.ndarray | None, band: int = BOUND_BAND,
                    sensor_specific: np.ndarray | None = None,
                    density: tuple[np.ndarray, np.ndarray] | None = None) -> SignatureBound:
    """The Cramér–Rao bound of every track's per-edge signature (see the module docstring).

    ``delta``: the ring shifts δ_k (edges, common frame, against the first track) of the joint
    model; None (one sensor, or sensors with different edge counts in separate frames) gives
    each sensor's own bound, M_eff/S_kk at every order. ``sensor_specific``: per order
    (n_ord), the variance τ² of what each sensor does not share with the ring at ring orders,
    as the joint estimate measured it (None: the ring exactly common); the bound is then the
    least error of that model (:func:`ring_order_mse`). ``density``: the covariance per order
    already measured and pooled (over ring orders, over the pole-pair multiples), as the joint
    estimate keeps it; None measures it here."""
    N = tracks[0].src.edges_per_rev
    K = len(tracks)
    n_ord = N // 2 + 1
    orders = np.arange(n_ord)
    w = revs.weights[0]
    m_eff = float(w.sum()) ** 2 / float(np.sum(w ** 2))
    pole = pole_orders(n_ord, pole_pairs)
    ring = ~pole
    ring[:2] = False
    own = pole.copy()
    own[:2] = False
    if density is not None:
        S = np.where(ring[:, None, None], density[0], density[1])
    else:
        S = integer_order_density(tracks, revs)
        S = band_pool_same(band_pool_same(S, ring, band), own, band)
    diag = np.real(np.einsum("nkk->nk", S))                       # (n_ord, K)
    var = np.zeros((K, n_ord))
    var[:, 2:] = diag[2:].T
    if delta is not None and K >= 2:
        idx = np.flatnonzero(ring)
        shifts = np.asarray(delta, dtype=np.float64)
        phi = np.exp(2j * np.pi * np.outer(orders[idx], shifts) / N)   # (n, K)
        Sr = decouple_rotation(S[idx], shifts, N)
        scale = np.maximum(np.real(np.einsum("nkk->n", Sr)) / K, 1e-300)
        Sr = Sr + (BOUND_RIDGE * scale)[:, None, None] * np.eye(K)
        if sensor_specific is None:
            var[:, idx] = shift_nuisance_var(Sr, phi, ring_averages(tracks, revs)[:, idx].T,
                                             orders[idx], N).T
        else:
            tau2 = np.asarray(sensor_specific, dtype=np.float64)[idx]
            var[:, idx] = ring_order_mse(Sr, phi, tau2).T
    weight = np.full(n_ord, 2.0)
    weight[:2] = 0.0
    if N % 2 == 0:
        weight[-1] = 1.0
    per_edge = (var @ weight) / N ** 2
    # the white part alone: the lowest tenth of each sensor's density over the orders, flat
    floor = np.quantile(diag[2:], 0.1, axis=0)
    floor_edge = floor * weight.sum() / N ** 2
    if delta is not None and K >= 2:
        # with the ring common, the white noise of K sensors averages (ring orders)
        share = float(np.sum(weight[ring])) / weight.sum()
        floor_edge = floor_edge * (1.0 - share) + share * (1.0 / np.sum(1.0 / floor)) \
            * weight.sum() / N ** 2
    return SignatureBound(rms_rad=np.sqrt(per_edge), order_var=var,
                          noise_floor_rms_rad=np.sqrt(floor_edge),
                          revolutions_effective=float(m_eff))


def white_noise_bound(noise_rad: float, clock_hz: float, speed_rad_s: float, n_sensors: int,
                      edges_per_rev: int, pole_pairs: int, revolutions: float) -> float:
    """The bound (per-edge RMS, rad) when only white noise is not synchronous: the sensors'
    reading noise ``noise_rad`` (RMS per edge) and the edge-time quantisation at ``clock_hz``
    (a tick at ``speed_rad_s`` is uniform: variance (ω/f)²/12), ``revolutions`` averaged; the
    ring orders are common to ``n_sensors`` (their noise averages), the pole-pair multiples
    each sensor's own. The shaft's own motion would add to it: a floor, not a forecast."""
    N = int(edges_per_rev)
    var_edge = noise_rad ** 2 + (speed_rad_s / clock_hz) ** 2 / 12.0
    n_ord = N // 2 + 1
    weight = np.full(n_ord, 2.0)
    weight[:2] = 0.0
    if N % 2 == 0:
        weight[-1] = 1.0
    pole = pole_orders(n_ord, pole_pairs)
    per_order = np.where(pole, 1.0, 1.0 / max(n_sensors, 1)) * N * var_edge / revolutions
    return float(np.sqrt(per_order @ weight) / N)
