"""The fast kurtogram: the tree's bands, Gaussian noise at zero kurtosis, and the band of
resonant shocks found in noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from orbitrig.analysis.errors import SignalError
from orbitrig.analysis.kurtogram import fast_kurtogram, tree_rows


def shocks(fs: float, n: int, f_res: float, rate: float, amp: float, noise: float,
           seed: int = 0) -> np.ndarray:
    """Decaying resonances (Q = 20) struck ``rate`` times a second, in white noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    x = noise * rng.standard_normal(n)
    decay = math.pi * f_res / 20
    for t0 in np.arange(0.002, t[-1], 1 / rate):
        k = t >= t0
        tau = t[k] - t0
        x[k] += amp * np.exp(-decay * tau) * np.sin(2 * math.pi * f_res * tau)
    return x


def test_tree_rows():
    rows = tree_rows(3)
    assert [nb for _, nb in rows] == [1, 2, 3, 4, 6, 8]
    assert rows[2][0] == pytest.approx(math.log2(3))


def test_gaussian_noise_has_no_kurtosis():
    x = np.random.default_rng(1).standard_normal(1 << 17)
    k = fast_kurtogram(x, 10_000.0, max_level=4)
    used = np.concatenate([k.kurtosis[r, :nb] for r, nb in enumerate(k.n_bands)])
    assert np.all(np.abs(used) < 0.15)


def test_band_of_the_shocks_is_chosen():
    fs = 20_000.0
    x = shocks(fs, 1 << 16, 6_300.0, 37.0, 1.0, 0.3)
    k = fast_kurtogram(x, fs, max_level=5, min_bandwidth_hz=300.0)
    assert k.band_hz[0] <= 6_300.0 <= k.band_hz[1]
    assert k.kurtosis_max > 2
    assert k.bandwidth_hz >= 300.0
    s = k.summary()
    assert s["low_hz"] == k.band_hz[0] and s["kurtosis"] == k.kurtosis_max


def test_band_limits_and_errors():
    fs = 20_000.0
    x = shocks(fs, 1 << 15, 9_500.0, 37.0, 1.0, 0.3)
    k = fast_kurtogram(x, fs, max_level=4)
    assert k.band_hz[1] <= 0.9 * fs / 2 + 1e-6      # the roll-off near Nyquist is left out
    with pytest.raises(SignalError, match="too short"):
        fast_kurtogram(np.ones(40), fs, max_level=4)
    with pytest.raises(SignalError, match="no band of at least"):
        fast_kurtogram(x, fs, max_level=4, min_bandwidth_hz=20_000.0)
    with pytest.raises(SignalError, match="finite"):
        fast_kurtogram(np.full(4096, np.nan), fs)
