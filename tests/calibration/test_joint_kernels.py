"""The joint method's building blocks against their plain numpy formulations: the compiled
per-order estimators, the revolution scatter, the row-batched resampling, the ring shift,
the FFT-friendly period check and the estimator's reuse of the first speed fit."""

from __future__ import annotations

import numpy as np
import pytest

from orbitrig.calibration.joint_estimate import COV_BAND, band_pool, ring_shift
from orbitrig.calibration.joint_kernels import revolution_scatter, ring_estimators
from orbitrig.calibration.period_check import fft_friendly_length
from orbitrig.calibration.procedure import estimate_from_edges, prepare_sensor
from orbitrig.calibration.sensor_track import nominal_fit
from orbitrig.calibration.signature import estimate, estimate_prefitted
from orbitrig.calibration.uniform_angle import from_uniform, to_uniform
from orbitrig.fpga.words import Edges
from tests.calibration.synth import SynthConfig, generate


def _hpd(rng, n, K, nuisance=0.0):
    B = rng.normal(size=(n, K, K)) + 1j * rng.normal(size=(n, K, K))
    cov = 1e-3 * (B @ np.conj(B).transpose(0, 2, 1) + np.eye(K))
    if nuisance:
        u = rng.normal(size=K) + 1j * rng.normal(size=K)
        u /= np.linalg.norm(u)
        cov = cov + nuisance * np.outer(u, np.conj(u))[None]
    return cov


def _reference_estimators(cov, phi, z, idx, ring):
    """The per-order formulation with numpy's batched inverse and einsum (as it was)."""
    K = phi.shape[1]
    eye = np.eye(K)[None]
    tau2 = np.zeros(idx.size)
    for _ in range(3):
        Vi = np.linalg.inv(cov + tau2[:, None, None] * eye)
        Vp = np.einsum("nkl,nl->nk", Vi, phi)
        g = Vp / np.einsum("nk,nk->n", np.conj(phi), Vp)[:, None]
        A = eye - np.einsum("nk,nl->nkl", phi, np.conj(g))
        r = np.einsum("nkl,nl->nk", A, z)
        got = np.sum(np.abs(r) ** 2, axis=1)
        noise = np.real(np.einsum("nkl,nlm,nkm->n", A, cov, np.conj(A)))
        shp = np.real(np.einsum("nkl,nkl->n", A, np.conj(A)))
        # each order weighted by the inverse square of its estimate's spread
        wgt = 1.0 / (noise / np.maximum(shp, 1e-12) + tau2) ** 2
        full = np.zeros(ring.size)
        wfull = np.zeros(ring.size)
        full[idx] = wgt * (got - noise)
        wfull[idx] = wgt * shp
        # pooled, then kept >= 0 (noise alone leaves no sensor-specific variance)
        tau2 = np.maximum(band_pool(full, ring, COV_BAND)[idx]
                          / band_pool(wfull, ring, COV_BAND)[idx], 0.0)
    Vi = np.linalg.inv(cov + tau2[:, None, None] * eye)
    Vp = np.einsum("nkl,nl->nk", Vi, phi)
    g = Vp / np.einsum("nk,nk->n", np.conj(phi), Vp)[:, None]
    P = np.einsum("nk,nl->nkl", phi, np.conj(g))
    return P + tau2[:, None, None] * np.einsum("nkl,nlm->nkm", Vi, eye - P), tau2


@pytest.mark.parametrize("K, nuisance", [(2, 0.0), (3, 0.0), (3, 1e3), (4, 0.1)])
def test_ring_estimators_equal_the_numpy_formulation(K, nuisance):
    rng = np.random.default_rng(K)
    n_ord = 385
    ring = (np.arange(n_ord) % 48) != 0
    ring[:2] = False
    idx = np.flatnonzero(ring)
    cov = _hpd(rng, idx.size, K, nuisance)
    phi = np.exp(1j * rng.uniform(0, 2 * np.pi, (idx.size, K)))
    # averages: a common ring, sensor-specific parts in one band, noise
    z = phi * (rng.normal(size=(idx.size, 1)) + 1j * rng.normal(size=(idx.size, 1)))
    z[100:140] += 0.3 * (rng.normal(size=(40, K)) + 1j * rng.normal(size=(40, K)))
    z += 0.03 * (rng.normal(size=z.shape) + 1j * rng.normal(size=z.shape))
    L, tau2 = ring_estimators(cov, phi, z, idx, ring, COV_BAND)
    L_ref, tau2_ref = _reference_estimators(cov, phi, z, idx, ring)
    if not nuisance:
        assert np.max(tau2_ref) > 0                  # the sensor-specific band is found
    assert np.allclose(tau2, tau2_ref, rtol=1e-9, atol=0)
    assert np.allclose(L, L_ref, rtol=0, atol=1e-9 * np.max(np.abs(L_ref)))


def test_a_loud_order_lends_no_sensor_specific_variance():
    # one order whose averages hold a non-synchronous line 10⁴ times the noise of the others
    # (its covariance says so), drawn large: the common ring explains every other order, so
    # the pooled sensor-specific variance stays at the noise level, not at the line's
    rng = np.random.default_rng(5)
    K, n_ord = 3, 385
    ring = (np.arange(n_ord) % 48) != 0
    ring[:2] = False
    idx = np.flatnonzero(ring)
    cov = _hpd(rng, idx.size, K)
    phi = np.exp(1j * rng.uniform(0, 2 * np.pi, (idx.size, K)))
    z = phi * (rng.normal(size=(idx.size, 1)) + 1j * rng.normal(size=(idx.size, 1)))
    z += 0.03 * (rng.normal(size=z.shape) + 1j * rng.normal(size=z.shape))
    cov[0] = cov[0] * 1e4
    z[0] += 3.0 * np.sqrt(np.real(np.trace(cov[0])) / K) * np.exp(1j * rng.uniform(0, 6, K))
    _, tau2 = ring_estimators(cov, phi, z, idx, ring, COV_BAND)
    assert tau2[0] < 1e-2 * np.real(np.trace(cov[0])) / K


def test_revolution_scatter_equals_the_weighted_moments():
    rng = np.random.default_rng(1)
    K, M, n = 3, 17, 385
    raw = rng.normal(size=(K, M, n)) + 1j * rng.normal(size=(K, M, n))
    ramp = np.exp(1j * rng.uniform(0, 6, (K, n)))
    w = np.sin(np.pi * (np.arange(M) + 0.5) / M) ** 2
    zbar, C = revolution_scatter(raw, ramp, w)
    Z = raw * ramp[:, None, :]
    zref = np.einsum("m,kmn->kn", w, Z) / w.sum()
    D = Z - zref[:, None, :]
    Cref = np.einsum("m,kmn,lmn->nkl", w, D, np.conj(D)) / w.sum()
    assert np.allclose(zbar, zref, rtol=0, atol=1e-13)
    assert np.allclose(C, Cref, rtol=0, atol=1e-12)


def test_row_batched_resampling_equals_one_row_at_a_time():
    rng = np.random.default_rng(3)
    N = 768
    f = np.zeros((8, N // 2 + 1), complex)
    f[:, 2:200] = (rng.normal(size=(8, 198)) + 1j * rng.normal(size=(8, 198))) * 2e-3
    c = np.fft.irfft(f, N)                           # 8 signatures of ~300 µrad RMS
    h = to_uniform(c)
    for k in range(c.shape[0]):
        assert np.array_equal(h[k], to_uniform(c[k]))
    back = from_uniform(h)
    assert np.max(np.abs(back - c)) < 1e-12          # the inverse, row by row as well
    assert np.array_equal(back[5], from_uniform(h[5]))


def test_resampling_a_large_low_order_displacement():
    # a 3 mrad order-2 term (a speed-fluctuation line in the averages) beside a small high-order
    # signature: |c|·N/2 > 1, where a fixed point on the grid would grow the high orders
    rng = np.random.default_rng(4)
    N = 704
    f = np.zeros(N // 2 + 1, complex)
    f[2] = 3e-3 * N / 2
    f[300:352] = (rng.normal(size=52) + 1j * rng.normal(size=52)) * 1e-6 * N
    c = np.fft.irfft(f, N)
    h = to_uniform(c)
    assert np.all(np.isfinite(h))
    grid = 2 * np.pi * np.arange(N) / N
    # h at the edges' true angles gives back the signature (band-limited evaluation)
    H = np.fft.rfft(h)
    n = np.arange(H.size)
    w = np.where((n == 0) | (n == N // 2), 1.0, 2.0)
    at = np.real(np.exp(1j * np.outer(grid + c, n)) @ (w * H)) / N
    assert np.max(np.abs(at - c)) < 1e-3 * np.max(np.abs(c))
    assert np.max(np.abs(from_uniform(h) - c)) < 1e-3 * np.max(np.abs(c))


def test_ring_shift_finds_a_fractional_shift():
    rng = np.random.default_rng(4)
    N = 768
    n = np.arange(N // 2 + 1)
    use = (n >= 2) & (n % 48 != 0)
    za = (rng.normal(size=n.size) + 1j * rng.normal(size=n.size)) / np.sqrt(1 + n)
    for delta in (0.0, 3.25, 255.9, 511.437):
        zb = za * np.exp(2j * np.pi * n * delta / N)
        assert abs(ring_shift(za, zb, use, N) - delta) < 1e-7


def _friendly(m: int) -> bool:
    for p in (2, 3, 5, 7, 11):
        while m % p == 0:
            m //= p
    return m == 1


def test_fft_friendly_length_is_the_longest_friendly_stretch():
    for n in (3, 10, 1000, 23000, 63997, 64000, 100003):
        m = fft_friendly_length(n)
        assert m <= n and _friendly(m)
        assert not any(_friendly(x) for x in range(m + 1, n + 1))
        assert n - m <= 0.021 * n or n < 1000
    assert fft_friendly_length(64000) == 64000       # already friendly: all of it


def test_the_estimator_reuses_the_period_checks_fit_exactly(rig):
    """The first speed fit of a sensor without gaps is made once (by the period check) and
    handed to the estimator: the estimate is the same as from scratch, bit for bit."""
    cfg = SynthConfig(duration_s=3.0)
    sensors = generate(cfg)
    inputs, prefits = [], []
    for s in sensors:
        se, ec, _ = prepare_sensor(s.name, Edges(s.tick, s.level, s.seq), cfg.start_tick,
                                   cfg.clock_hz, 768, s.angle_rad, 48)
        assert len(ec.runs()) == 1
        inputs.append(se)
        prefits.append(nominal_fit(se.t, se.count, 768))
    a = estimate(inputs, pole_pairs=48)
    b = estimate_prefitted(inputs, prefits, pole_pairs=48)
    c = estimate_from_edges(rig, {s.name: Edges(s.tick, s.level, s.seq) for s in sensors},
                            cfg.start_tick, cfg.clock_hz)
    for name in a.sensors:
        assert np.array_equal(a.sensors[name].corrections, b.sensors[name].corrections)
        assert np.array_equal(a.sensors[name].corrections, c.sensors[name].corrections)
