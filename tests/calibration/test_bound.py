"""The bound's covariance where the common rotation θ0 dominates: measured on a few bins, its
coupling with the radial motion misplaces θ0's direction, and a ring that looks like θ0 would
seem separable from it (:func:`orbitrig.calibration.bound.decouple_rotation`)."""

from __future__ import annotations

import numpy as np

from orbitrig.calibration.bound import band_pool_same, decouple_rotation

N = 704
K = 3
DELTA = np.array([0.0, N / 3.0, 2.0 * N / 3.0])          # sensors at 0/120/240°
TH = 2.0 * np.pi * DELTA / N
BINS = 16


def sample_covariance(rng: np.random.Generator, common: np.ndarray, orbit: float,
                      noise: float) -> np.ndarray:
    """The cross-power (1, K, K) of BINS bins: unit-variance content along the pattern
    ``common`` across the sensors, radial motion of RMS ``orbit`` (X, Y independent) and white
    noise of RMS ``noise`` per sensor, all complex Gaussian."""
    def cn(*shape: int) -> np.ndarray:
        out: np.ndarray = (rng.normal(size=shape) + 1j * rng.normal(size=shape)) / np.sqrt(2.0)
        return out

    y = (cn(BINS)[:, None] * common[None, :] + orbit * (cn(BINS, 1) * np.sin(TH)
                                                        + cn(BINS, 1) * np.cos(TH))
         + noise * cn(BINS, K))
    S: np.ndarray = (y.T @ np.conj(y) / BINS)[None]
    return S


def ring_variance(S: np.ndarray, phi: np.ndarray) -> float:
    """1 / φᴴS⁻¹φ: the least variance of a ring seen with the phase vector φ."""
    return float(1.0 / np.real(np.conj(phi) @ np.linalg.solve(S[0], phi)))


def test_a_ring_that_looks_like_theta0_keeps_theta0s_variance() -> None:
    # order 3 on 0/120/240°: the ring's phase vector is θ0's; nothing separates them, so the
    # least variance is θ0's (1) plus the noise's share (1e-4/3)
    rng = np.random.default_rng(7)
    phi = np.ones(K, dtype=np.complex128)
    raw, kept = [], []
    for _ in range(200):
        S = sample_covariance(rng, np.ones(K), 1e-2, 1e-2)
        raw.append(ring_variance(S, phi))
        kept.append(ring_variance(decouple_rotation(S, DELTA, N), phi))
    assert abs(np.mean(kept) - 1.0) < 0.05
    # the plain plug-in counts the misplaced direction as information
    assert np.mean(raw) < 0.93


def test_a_ring_apart_from_theta0_is_still_separated_from_it() -> None:
    # order 4 on 0/120/240° (the pattern e^{iθ_k}): θ0 (variance 1) is rejected; what remains is
    # the radial motion and the noise along the ring's direction (≈ 1e-6)
    rng = np.random.default_rng(8)
    phi = np.exp(1j * TH)
    for _ in range(20):
        S = sample_covariance(rng, np.ones(K), 1e-3, 1e-3)
        assert ring_variance(decouple_rotation(S, DELTA, N), phi) < 3e-6


def test_a_dominant_direction_that_is_not_theta0_is_left_alone() -> None:
    # a defect's orbit pulses along one fixed direction: its coupling with θ0 is real
    rng = np.random.default_rng(9)
    S = sample_covariance(rng, np.array([1.0, 0.4, -0.7]), 1e-2, 1e-2)
    assert np.array_equal(decouple_rotation(S, DELTA, N), S)


def test_only_the_span_of_the_sensor_angles_matters() -> None:
    rng = np.random.default_rng(10)
    S = sample_covariance(rng, np.ones(K), 1e-2, 1e-2)
    ref = decouple_rotation(S, DELTA, N)
    assert not np.allclose(ref, S)
    for other in (np.mod(DELTA + 100.0, N), np.mod(-DELTA, N)):
        assert np.allclose(decouple_rotation(S, other, N), ref, rtol=1e-9, atol=1e-12)


def test_two_sensors_or_coincident_ones_are_unchanged() -> None:
    rng = np.random.default_rng(11)
    S = sample_covariance(rng, np.ones(K), 1e-2, 1e-2)
    assert np.array_equal(decouple_rotation(S[:, :2, :2], DELTA[:2], N), S[:, :2, :2])
    assert np.array_equal(decouple_rotation(S, np.array([0.0, 5.0, 5.0]), N), S)


def test_pooling_keeps_each_orders_size_and_averages_the_shape() -> None:
    # a resonance: the size peaks at order 5, the shape (one fixed pattern) is the same at every
    # order but is measured with scatter; pooling averages the scatter, not the peak
    rng = np.random.default_rng(12)
    n_ord = 12
    size = 1.0 / (1.0 + (np.arange(n_ord) - 5.0) ** 2)
    pattern = np.array([1.0, 0.5j, -0.3])
    x = np.empty((n_ord, K, K), dtype=np.complex128)
    for n in range(n_ord):
        p = pattern + 0.05 * (rng.normal(size=K) + 1j * rng.normal(size=K))
        x[n] = size[n] * np.outer(p, np.conj(p)) / np.vdot(p, p).real
    use = np.ones(n_ord, dtype=bool)
    out = band_pool_same(x, use, 2)
    assert np.allclose(np.real(np.einsum("nkk->n", out)), size, rtol=1e-12)
    # the pooled shape is closer to the true pattern than the order's own at most orders
    true = np.outer(pattern, np.conj(pattern)) / np.vdot(pattern, pattern).real

    def off(m: np.ndarray) -> float:
        return float(np.linalg.norm(m / np.trace(m).real - true))

    closer = sum(off(out[n]) < off(x[n]) for n in range(n_ord))
    assert closer >= n_ord - 2
    # a neighbour whose size differs by more than the factor `similar` is not pooled: the peak
    # is twice its neighbours
    alone = band_pool_same(x, use, 2, similar=1.5)
    assert np.allclose(alone[5], x[5]) and not np.allclose(out[5], x[5])
