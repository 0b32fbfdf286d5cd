"""The compiled spline kernels equal scipy's interpolants to rounding, and the order-domain
steps built on them equal their scipy formulations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal as sps
from scipy.interpolate import CubicSpline
from scipy.ndimage import map_coordinates, spline_filter1d

from orbitrig.analysis.indicators import pca_ellipse
from orbitrig.analysis.orbit import resample_signal, uniform_cubic
from orbitrig.analysis.angular_resampling import _invert
from orbitrig.analysis.order_filters import anti_alias, anti_alias_xy, lowpass_orders, notch
from orbitrig.analysis.order_spectrum import order_psd
from orbitrig.analysis.splines import END_PAD, UniformSpline, not_a_knot

RNG = np.random.default_rng(7)


def _ndimage_cubic(v: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """The formulation UniformSpline replaces: point-reflected ends, ndimage's prefilter and
    evaluation with mirror boundaries."""
    pad = min(END_PAD, v.size - 1)
    ext = np.concatenate([2 * v[0] - v[pad:0:-1], v, 2 * v[-1] - v[-2:-pad - 2:-1]])
    return map_coordinates(spline_filter1d(ext, 3, mode="mirror"), [pos + pad], order=3,
                           mode="mirror", prefilter=False)


@pytest.mark.parametrize("n", [2, 3, 5, 17, 400, 5000])
def test_uniform_spline_equals_ndimage_inside_and_beyond_the_ends(n):
    v = np.cumsum(RNG.standard_normal(n))
    pos = np.concatenate([RNG.uniform(-3 * n - 40, 4 * n + 40, 2000), np.arange(n),
                          [0.0, n - 1.0, -1e-9, n - 1 + 1e-9]])
    got = UniformSpline(v)(pos)
    np.testing.assert_allclose(got, _ndimage_cubic(v, pos), rtol=0, atol=2e-14 * np.abs(v).max())
    # an interpolant: the samples come back
    np.testing.assert_allclose(got[2000:2000 + n], v, rtol=0, atol=2e-14 * np.abs(v).max())


def test_uniform_spline_of_complex_and_multichannel_signals_is_per_channel():
    z = RNG.standard_normal(300) + 1j * RNG.standard_normal(300)
    m = np.column_stack([z.real, 2 * z.imag, -z.real])
    pos = RNG.uniform(0, 299, 500)
    got = uniform_cubic(z, pos)
    assert got.dtype == np.complex128 and got.shape == (500,)
    np.testing.assert_allclose(got.real, _ndimage_cubic(z.real, pos), atol=1e-13)
    np.testing.assert_allclose(got.imag, _ndimage_cubic(z.imag, pos), atol=1e-13)
    gm = uniform_cubic(m, pos)
    assert gm.shape == (500, 3)
    np.testing.assert_allclose(gm[:, 1], 2 * got.imag, atol=1e-13)
    zc = uniform_cubic(np.column_stack([z, 2 * z]), pos)
    np.testing.assert_allclose(zc[:, 1], 2 * got, atol=1e-13)
    assert np.isnan(UniformSpline(z.real)(np.array([np.nan, np.inf]))).all()


def test_invert_matches_newton_on_the_spline():
    t = np.arange(4000) / 1000.0
    th = 50 * t + 0.3 * np.sin(7 * t)                 # increasing angle, varying speed
    targets = np.linspace(th[3], th[-4], 3000)
    got = _invert(t, th, targets)
    # the same two Newton steps written with numpy on the ndimage spline
    dt = t[1] - t[0]
    ref = np.interp(targets, th, t)
    slope = np.diff(th) / dt
    for _ in range(2):
        pos = (ref - t[0]) / dt
        i = np.clip(pos.astype(np.int64), 0, slope.size - 1)
        ref = ref - (_ndimage_cubic(th, pos) - targets) / slope[i]
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-14)
    assert np.max(np.abs(50 * got + 0.3 * np.sin(7 * got) - targets)) < 1e-8


@pytest.mark.parametrize("n", [4, 5, 9, 1000])
def test_not_a_knot_equals_scipy_cubic_spline(n):
    x = np.cumsum(RNG.uniform(0.2, 1.8, n))
    y = np.cumsum(RNG.standard_normal(n))
    xn = np.concatenate([np.sort(RNG.uniform(x[0] - 2, x[-1] + 2, 3000)),
                         RNG.uniform(x[0], x[-1], 300), x])
    np.testing.assert_allclose(not_a_knot(x, y, xn), CubicSpline(x, y)(xn), rtol=0,
                               atol=1e-12 * np.abs(y).max())


def test_resample_signal_on_irregular_instants_uses_the_not_a_knot_spline():
    t = np.cumsum(RNG.uniform(0.5, 1.5, 500))
    v = np.sin(t / 7) + 1j * np.cos(t / 5)
    tn = np.linspace(t[0], t[-1], 700)
    np.testing.assert_allclose(resample_signal(t, v, tn), CubicSpline(t, v)(tn), atol=1e-13)
    m = np.column_stack([v.real, v.imag])
    np.testing.assert_allclose(resample_signal(t, m, tn), CubicSpline(t, m)(tn), atol=1e-13)


@pytest.mark.parametrize("n, spr, complex_", [(20000, 256, True), (20000, 256, False),
                                              (3000, 512, True), (9999, 100, False)])
def test_order_psd_equals_scipy_welch(n, spr, complex_):
    v = RNG.standard_normal(n) + (1j * RNG.standard_normal(n) if complex_ else 0)
    got = order_psd(v, spr, segment_revs=16)
    nper = min(n, 16 * spr)
    f, p = sps.welch(v, fs=spr, window="hann", nperseg=nper, noverlap=nper // 2,
                     detrend="constant", return_onesided=False, scaling="density")
    k = np.argsort(f)
    np.testing.assert_array_equal(got.orders, f[k])
    np.testing.assert_allclose(got.psd, p[k], rtol=1e-12, atol=0)
    # (N, C) signals: per column
    two = order_psd(np.column_stack([v, 3 * v]), spr, segment_revs=16)
    np.testing.assert_allclose(two.psd[:, 1], 9 * p[k], rtol=1e-12)


def _fft_filter_reference(v, fs, gain, keep=None):
    """The complex-FFT formulation of the filters (line removed, gain, line put back)."""
    n = v.shape[0]
    ramp = np.arange(n) / (n - 1)
    spec = np.fft.fft(v - (v[0] + (v[-1] - v[0]) * ramp))
    if keep is None:
        out = np.fft.ifft(spec * gain(np.fft.fftfreq(n, 1 / fs))) + (v[0] + (v[-1] - v[0]) * ramp)
        return out if np.iscomplexobj(v) else out.real
    half = keep // 2
    lo, hi = half + 1, half - (keep % 2 == 0)
    cut = np.concatenate([spec[:lo], spec[n - hi:]])
    cut = cut * gain(np.concatenate([np.arange(lo), np.arange(-hi, 0)]) * (fs / n))
    r = np.arange(keep) * n / (keep * (n - 1))
    out = np.fft.ifft(cut) * (keep / n) + v[0] + (v[-1] - v[0]) * r
    return out if np.iscomplexobj(v) else out.real


def _taper(x):
    inner = 0.5 - 0.5 * np.cos(np.pi * np.clip(x, 0, 1))
    return np.where(x <= 0, 0.0, np.where(x >= 1, 1.0, inner))


@pytest.mark.parametrize("n", [30011, 30000, 30001])
def test_anti_alias_and_notch_equal_the_complex_fft_formulation(n):
    fs = 50e3
    t = np.arange(n) / fs
    x = np.cumsum(RNG.standard_normal(n)) * 1e-9
    y = np.cumsum(RNG.standard_normal(n)) * 1e-9
    cut = 2000.0
    keep = len(anti_alias(t, x, cut)[0])
    ref_gain = lambda f: 1.0 - _taper((np.abs(f) - 0.9 * cut) / (0.1 * cut))  # noqa: E731
    for v in (x, x + 1j * y):
        tt, got = anti_alias(t, v, cut)
        ref = _fft_filter_reference(v, fs, ref_gain, keep)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    limited = anti_alias_xy(t, x, y, cut)
    np.testing.assert_array_equal(limited.t, tt)
    np.testing.assert_allclose(limited.values, anti_alias(t, x + 1j * y, cut)[1], rtol=0,
                               atol=1e-13 * np.abs(limited.values).max())
    bands = [(300.0, 420.0), (900.0, 905.0)]
    df = fs / n

    def notch_gain(f):
        g = np.ones(f.size)
        for lo, hi in bands:
            w = max(0.1 * (hi - lo), df)
            g *= np.maximum(_taper((lo - np.abs(f)) / w), _taper((np.abs(f) - hi) / w))
        return g

    for v in (x, x + 1j * y):
        ref = _fft_filter_reference(v, fs, notch_gain)
        np.testing.assert_allclose(notch(v, fs, bands), ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    # the notch of the band-limited signal from its kept spectrum: the same as transforming it
    fs_dec = (limited.t.size - 1) / (limited.t[-1] - limited.t[0])
    dec_bands = [(300.0, 420.0), (0.5, 3.0)]
    ref = notch(limited.values, fs_dec, dec_bands)
    np.testing.assert_allclose(limited.notch(fs_dec, dec_bands), ref, rtol=0,
                               atol=1e-12 * np.abs(ref).max())
    with pytest.raises(Exception, match="must lie inside"):
        limited.notch(fs_dec, [(300.0, fs_dec)])


def test_lowpass_orders_of_real_and_complex_signals_equals_the_fft_mask():
    v = RNG.standard_normal(4096 + 77) + 1j * RNG.standard_normal(4096 + 77)
    for s in (v, v.real):
        spec = np.fft.fft(s)
        spec[np.abs(np.fft.fftfreq(s.size, 1 / 64)) > 9.3] = 0
        ref = np.fft.ifft(spec)
        ref = ref if np.iscomplexobj(s) else ref.real
        np.testing.assert_allclose(lowpass_orders(s, 64, 9.3), ref, atol=1e-13)


def test_pca_ellipse_equals_the_numpy_formulation():
    a = RNG.standard_normal(5000)
    x, y = 3e-6 * a + 1e-7, 1e-6 * a + 2e-7 * RNG.standard_normal(5000) ** 3
    e = pca_ellipse(x, y)
    xc, yc = x - x.mean(), y - y.mean()
    w, v = np.linalg.eigh(np.cov(np.vstack([xc, yc]), bias=True))
    z = xc * v[0, 1] + yc * v[1, 1]
    skew = np.mean(z ** 3) / np.std(z) ** 3
    assert e.lambda_max == pytest.approx(w[1], rel=1e-12)
    assert e.lambda_min == pytest.approx(w[0], rel=1e-9)
    assert e.skewness == pytest.approx(abs(skew), rel=1e-10)
    # strided views (the parts of a complex orbit) give the same
    zc = x + 1j * y
    assert pca_ellipse(zc.real, zc.imag).lambda_max == pytest.approx(w[1], rel=1e-12)


@pytest.mark.parametrize("omp", [None, "1"])
def test_long_anti_alias_joins_the_half_transforms_to_the_full_one(monkeypatch, omp):
    from orbitrig.analysis.order_filters import SPLIT_FFT_MIN, _split_fft
    n = SPLIT_FFT_MIN + 2
    if omp is None:
        monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    else:
        monkeypatch.setenv("OMP_NUM_THREADS", omp)
        assert not _split_fft(n)        # one thread asked for: one transform
    fs = 50e3
    t = np.arange(n) / fs
    x = np.cumsum(RNG.standard_normal(n)) * 1e-9
    y = np.cumsum(RNG.standard_normal(n)) * 1e-9
    cut = 3000.0
    limited = anti_alias_xy(t, x, y, cut)
    tt, got = limited.t, limited.values
    ref = _fft_filter_reference(x + 1j * y, fs,
                                lambda f: 1.0 - _taper((np.abs(f) - 0.9 * cut) / (0.1 * cut)),
                                tt.size)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def test_probe_orbit_equals_the_least_squares_formulation():
    from orbitrig.analysis.probes import probe_orbit
    n = 5000
    t = np.arange(n) / 50e3
    al = np.radians([0.0, 90.0, 200.0])
    codes = [RNG.integers(-3000, 3000, n).astype(np.int16) for _ in al]
    scale = [7.6e-8, 7.7e-8, 7.5e-8]
    t2 = t + 0.3e-5                                  # a probe sampled at other instants
    po = probe_orbit([t, t, t2], codes, al, scale, ["a", "b", "c"])
    sel = (t >= t2[0]) & (t <= t2[-1])
    d = np.vstack([codes[0][sel] * scale[0], codes[1][sel] * scale[1],
                   np.interp(t[sel], t2, codes[2] * scale[2])])
    d -= d.mean(axis=1, keepdims=True)
    ref = np.linalg.pinv(np.column_stack([np.cos(al), np.sin(al)])) @ d
    np.testing.assert_array_equal(po.t, t[sel])
    np.testing.assert_allclose(po.x, ref[0], rtol=0, atol=1e-18)
    np.testing.assert_allclose(po.y, ref[1], rtol=0, atol=1e-18)


@pytest.mark.parametrize("pad, complex_", [(8, True), (3, True), (1, True), (8, False)])
def test_fault_order_spectrum_equals_its_direct_formulation(pad, complex_):
    from scipy import fft as sfft

    from orbitrig.analysis.fault_order import _spectrum
    n, spr, max_order = 64 * 61, 64, 9.5
    v = RNG.standard_normal(n) + (1j * RNG.standard_normal(n) if complex_ else 0) + 0.3
    f, p = _spectrum(v, spr, pad, max_order)
    # the direct way: window, DFT, cut to the band, back to a short signal, zero-pad
    spec = np.fft.fft((v - v.mean()) * sps.get_window("hann", n))
    j = min(int(np.ceil(max_order * n / spr)) + 4, (n - 1) // 2)
    m = sfft.next_fast_len(2 * j + 1)
    cut = np.zeros(m, dtype=complex)
    cut[:j + 1], cut[m - j:] = spec[:j + 1], spec[n - j:]
    nfft = sfft.next_fast_len(m * pad)
    ref = np.fft.fftshift(np.abs(np.fft.fft(np.fft.ifft(cut), nfft)) ** 2)
    np.testing.assert_allclose(f, np.fft.fftshift(np.fft.fftfreq(nfft, (n / spr) / m)), rtol=1e-12)
    np.testing.assert_allclose(p, ref, rtol=0, atol=1e-12 * ref.max())
