"""Order-domain numerics on synthetic signals: resampling, synchronous averages, notch, fault-order
search, Welch PSD."""

from __future__ import annotations

import numpy as np
import pytest

from orbitrig.analysis.errors import FaultOrderError, SignalError
from orbitrig.analysis.angular_resampling import angular_resample
from orbitrig.analysis.fault_order import cage_order, estimate_fault_order
from orbitrig.analysis.order_filters import lowpass_orders, notch
from orbitrig.analysis.order_spectrum import order_psd
from orbitrig.analysis.synchronous_average import periodic_average, synchronous_average

SPR = 512


def _speed_profile(duration=6.0, rate=20000.0, rev_hz=8.0, fluct=0.05):
    t = np.arange(int(duration * rate)) / rate
    w = 2 * np.pi * rev_hz
    theta = w * t + fluct * w / (2 * np.pi * 0.9) * np.sin(2 * np.pi * 0.9 * t)
    return t, theta


def test_angular_resampling_turns_orders_into_fixed_periods():
    t, theta = _speed_profile()
    sig = np.cos(5 * theta) + 0.5 * np.sin(12.5 * theta)
    o = angular_resample(t, sig, t, theta, SPR)
    assert o.values.size == o.n_revs * SPR and o.n_revs == int((theta[-1] - theta[0]) / 2 / np.pi)
    np.testing.assert_allclose(np.diff(o.theta), 2 * np.pi / SPR, rtol=1e-9)
    expect = np.cos(5 * o.theta) + 0.5 * np.sin(12.5 * o.theta)
    assert np.max(np.abs(o.values - expect)) < 1e-5
    np.testing.assert_allclose(np.interp(o.t, t, theta), o.theta, atol=1e-6)


def test_angular_resampling_handles_reverse_rotation_and_complex_values():
    t, theta = _speed_profile()
    z = np.exp(3j * theta)
    o = angular_resample(t, z, t, -theta, SPR)
    assert o.direction == -1
    np.testing.assert_allclose(o.values, np.exp(-3j * o.theta), atol=1e-5)


def test_angular_resampling_rejects_a_reference_that_turns_back():
    t = np.linspace(0, 1, 1000)
    theta = 40 * np.sin(2 * np.pi * t)
    with pytest.raises(SignalError, match="not monotone"):
        angular_resample(t, t, t, theta, SPR)


def test_synchronous_average_keeps_the_periodic_part_only():
    n_revs = 200
    th = np.arange(n_revs * SPR) * 2 * np.pi / SPR
    periodic = np.cos(th) + 0.3 * np.sin(7 * th + 1)
    other = 0.2 * np.cos(6.654 * th)
    pattern, resid = synchronous_average(periodic + other, SPR)
    np.testing.assert_allclose(pattern, periodic[:SPR], atol=0.2 * 2 / n_revs * 3)
    # the residual keeps the non-synchronous component; the revolution harmonics are gone
    spec = np.abs(np.fft.rfft(resid)) / resid.size
    assert spec[n_revs * 7] < 1e-12 and spec[n_revs] < 1e-12
    assert np.std(resid) == pytest.approx(np.std(other), rel=0.02)
    with pytest.raises(SignalError, match="whole revolutions"):
        synchronous_average(np.zeros(SPR * 3 + 1), SPR)


def test_periodic_average_at_the_cage_period():
    ftf = 6.654 / 11
    n_revs = 120
    th = np.arange(n_revs * SPR) * 2 * np.pi / SPR
    cage = np.exp(20 * (np.cos(11 * ftf * th) - 1)) * (1 + 0.3 * np.cos(ftf * th))
    rng = np.random.default_rng(3)
    noisy = cage + rng.normal(0, 0.3, th.size)
    avg = periodic_average(noisy, SPR / ftf)
    assert avg.n_periods == int(n_revs * ftf)
    assert avg.samples_per_period == int(np.ceil(SPR / ftf))
    # averaging n periods cuts white noise by √n
    err = np.std(avg.on_grid - cage)
    assert err < 2 * 0.3 / np.sqrt(avg.n_periods)
    assert np.std(avg.on_grid - cage) < 0.2 * np.std(noisy - cage)


def test_notch_removes_a_fixed_frequency_band():
    fs = 5000.0
    t = np.arange(20000) / fs
    keep = np.sin(2 * np.pi * 80 * t)
    reson = 2 * np.sin(2 * np.pi * 730 * t)
    out = notch(keep + reson, fs, [(700.0, 760.0)])
    core = slice(2000, -2000)
    assert np.std((out - keep)[core]) < 0.01
    z = notch((keep + reson) * (1 + 1j), fs, [(700.0, 760.0)])
    assert np.std((z.imag - keep)[core]) < 0.01
    with pytest.raises(SignalError, match="Nyquist"):
        notch(keep, fs, [(2000.0, 2600.0)])


def _fault_signal(order=6.61, n_revs=90, noise=0.3, seed=0):
    th = np.arange(n_revs * SPR) * 2 * np.pi / SPR
    pulses = np.exp(25 * (np.cos(order * th) - 1))
    rng = np.random.default_rng(seed)
    d = np.radians(75)
    z = pulses * np.exp(1j * d) + noise * (rng.normal(size=th.size) + 1j * rng.normal(size=th.size))
    return z - z.mean()


@pytest.mark.parametrize("method", ["comb", 10, 1])
def test_fault_order_search_finds_the_order_near_theory(method):
    z = _fault_signal()
    est = estimate_fault_order(z, SPR, theoretical=6.654, method=method)
    tol = 0.01 if method == 1 else 0.002
    assert est.estimated == pytest.approx(6.61, abs=tol)
    assert est.detected
    assert est.slip == pytest.approx(1 - est.estimated / 6.654)


def test_fault_order_search_on_noise_is_not_detected():
    rng = np.random.default_rng(2)
    z = rng.normal(size=90 * SPR) + 1j * rng.normal(size=90 * SPR)
    est = estimate_fault_order(z, SPR, theoretical=6.654)
    assert not est.detected
    assert 1 <= est.peak_ratio < 10


def test_fault_order_search_errors():
    with pytest.raises(FaultOrderError, match="revolutions"):
        estimate_fault_order(np.zeros(2 * SPR), SPR, 6.654)
    with pytest.raises(FaultOrderError, match="half-width"):
        estimate_fault_order(np.zeros(10 * SPR), SPR, 6.654, search_halfwidth=7.0)
    with pytest.raises(FaultOrderError, match="method"):
        estimate_fault_order(np.zeros(10 * SPR), SPR, 6.654, method="best")
    with pytest.raises(FaultOrderError, match="Nyquist"):
        estimate_fault_order(np.zeros(10 * 8), 8, 6.654)


def test_cage_order_of_the_papers_bearing():
    assert cage_order(6.654, 11) == pytest.approx(0.605, abs=1e-3)


def test_order_psd_separates_forward_and_backward_whirl():
    n_revs = 64
    th = np.arange(n_revs * SPR) * 2 * np.pi / SPR
    z = 2.0 * np.exp(3j * th) + 0.5 * np.exp(-7.5j * th)
    spec = order_psd(z, SPR, segment_revs=16)
    assert spec.resolution == pytest.approx(1 / 16)
    hw = 2 * spec.resolution
    assert spec.band_energy(3, hw) == pytest.approx(4.0, rel=0.02)
    assert spec.band_energy(-7.5, hw) == pytest.approx(0.25, rel=0.02)
    assert spec.band_energy(-3, hw) < 1e-10 and spec.band_energy(7.5, hw) < 1e-10
    # Parseval: the PSD integrates to the mean power
    assert spec.psd.sum() * spec.resolution == pytest.approx(np.mean(np.abs(z) ** 2), rel=1e-3)
    assert spec.n_segments == 7


def test_lowpass_orders_is_an_ideal_band_limit():
    th = np.arange(32 * SPR) * 2 * np.pi / SPR
    z = np.cos(10 * th) + np.cos(90 * th)
    np.testing.assert_allclose(lowpass_orders(z, SPR, 50), np.cos(10 * th), atol=1e-9)


def test_anti_alias_keeps_the_band_and_removes_what_would_fold():
    from orbitrig.analysis.order_filters import anti_alias

    fs = 50e3
    t = 0.3 + np.arange(100_000) / fs
    inband = np.sin(2 * np.pi * 300 * t) + 0.2 * t          # a slope as well: no end ringing
    out_t, out = anti_alias(t, inband + 0.5 * np.sin(2 * np.pi * 9000 * t), cutoff_hz=2000.0)
    assert out_t.size < t.size / 8 and out_t[0] == t[0]
    ref = np.sin(2 * np.pi * 300 * out_t) + 0.2 * out_t
    assert np.max(np.abs(out - ref)[50:-50]) < 1e-3
    z_t, z = anti_alias(t, (1 + 1j) * inband, cutoff_hz=2000.0)
    np.testing.assert_allclose(z.imag, out.real - 0, atol=0.6)   # 9 kHz gone from both parts
    assert np.max(np.abs(z.imag - ref)[50:-50]) < 1e-3
