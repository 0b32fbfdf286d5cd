"""PCA ellipse (Eq. 18, L = √(2λ)), spectral indicator, probe orbit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from orbitrig.analysis.errors import LayoutError, SignalError
from orbitrig.analysis.indicators import pca_ellipse, spectral_indicator
from orbitrig.analysis.order_spectrum import order_psd
from orbitrig.analysis.probes import codes_to_metres, probe_orbit


def test_pca_of_an_ellipse_gives_its_semi_axes_and_direction():
    u = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    a, b, rot = 3e-6, 1e-6, np.radians(35)
    xe, ye = a * np.cos(u), b * np.sin(u)
    x = xe * np.cos(rot) - ye * np.sin(rot) + 5e-6
    y = xe * np.sin(rot) + ye * np.cos(rot) - 2e-6
    e = pca_ellipse(x, y)
    assert e.semi_major_axis_m == pytest.approx(a, rel=1e-9)
    assert e.semi_minor_axis_m == pytest.approx(b, rel=1e-9)
    assert e.lambda_max == pytest.approx(a * a / 2, rel=1e-9)
    assert math.degrees(e.axis_rad) == pytest.approx(35, abs=1e-6)


@pytest.mark.parametrize("deg", [20.0, 200.0, 290.0])
def test_pca_direction_points_where_the_pulses_push(deg):
    th = np.linspace(0, 60 * np.pi, 20000)
    g = 4e-6 * np.exp(20 * (np.cos(6.654 * th) - 1))
    rng = np.random.default_rng(0)
    x = g * math.cos(math.radians(deg)) + rng.normal(0, 1e-7, th.size)
    y = g * math.sin(math.radians(deg)) + rng.normal(0, 1e-7, th.size)
    e = pca_ellipse(x, y)
    assert e.direction_deg == pytest.approx(deg, abs=1.0)
    assert e.skewness > 1


def test_pca_rejects_bad_input():
    with pytest.raises(SignalError):
        pca_ellipse(np.zeros(5), np.zeros(4))


def test_spectral_indicator_from_known_harmonics():
    spr, n_revs, f0 = 512, 96, 6.654
    th = np.arange(n_revs * spr) * 2 * np.pi / spr
    amps = {2: 2e-6, 3: 1e-6, 5: 0.5e-6}
    z = sum(a * np.exp(1j * k * f0 * th) + 0.5 * a * np.exp(-1j * k * f0 * th)
            for k, a in amps.items())
    spec = order_psd(z, spr, segment_revs=16)
    ind = spectral_indicator(spec, f0, harmonics=range(2, 11))
    rows = {k: (sp, sm) for k, sp, sm in ind.harmonics}
    for k, a in amps.items():
        assert rows[k][0] == pytest.approx(a * a, rel=0.03)
        assert rows[k][1] == pytest.approx(a * a / 4, rel=0.03)
    assert rows[4][0] < 1e-20 and rows[10][1] < 1e-20
    expect = sum(math.log1p((a * a + a * a / 4) / 2 / 1e-12) for a in amps.values())
    assert ind.value == pytest.approx(expect, rel=0.03)
    assert len(ind.terms()) == 9
    only_h1 = spectral_indicator(spec, f0, harmonics=[1])
    assert only_h1.value < 1e-6


def test_probe_orbit_recovers_xy_for_any_two_axes():
    t = np.arange(5000) / 50e3
    x = 2e-6 * np.sin(2 * np.pi * 50 * t)
    y = 1e-6 * np.cos(2 * np.pi * 80 * t)
    mpc = 10 / 32768 * 2.5e-4
    for angles in ((0.0, 90.0), (30.0, 150.0), (0.0, 60.0, 200.0)):
        al = np.radians(angles)
        codes = [np.round((x * np.cos(a) + y * np.sin(a) + 1e-4) / mpc) for a in al]
        po = probe_orbit([t] * len(al), codes, al, [mpc] * len(al))
        assert np.max(np.abs(po.x - (x - x.mean()))) < 2 * mpc
        assert np.max(np.abs(po.y - (y - y.mean()))) < 2 * mpc
    assert po.rate_hz == pytest.approx(50e3)
    assert codes_to_metres(np.array([32767]), mpc)[0] == pytest.approx(2.5e-3, rel=1e-4)
    with pytest.raises(LayoutError, match="share one axis"):
        probe_orbit([t, t], [codes[0], codes[1]], np.radians([10.0, 190.0]), [mpc, mpc],
                    names=["px", "py"])
    with pytest.raises(LayoutError, match="2 probes"):
        probe_orbit([t], [codes[0]], [0.0], [mpc])


def test_find_resonances_flags_probe_only_humps():
    from orbitrig.analysis.order_spectrum import OrderSpectrum
    from orbitrig.analysis.probes import find_resonances

    orders = np.arange(-200, 200, 1 / 16)
    rng = np.random.default_rng(4)
    angle = 1e-20 * (1 + 0.2 * rng.random(orders.size))
    probe = 50 * angle.copy()
    for k in (1, 2, 3):              # fault harmonics: in both, probe/angle ratio ≈ 1
        sel = np.abs(np.abs(orders) - k * 6.654) < 0.1
        angle[sel] = probe[sel] = 1e-14
    hump = 1e-15 / (1 + ((np.abs(orders) - 50.4) / 1.7) ** 2)   # 420 Hz at 8.33 rev/s, Q 15
    probe = probe + hump
    bands = find_resonances(OrderSpectrum(orders, probe, 16, 5),
                            OrderSpectrum(orders, angle, 16, 5), (8.2, 8.4))
    assert len(bands) == 1
    lo, hi = bands[0]
    # ±5.6 half-widths (−15 dB below the peak), then the speed range and ±3 %
    assert lo < 420 < hi and 315 < lo and hi < 530
    assert find_resonances(OrderSpectrum(orders, 50 * angle, 16, 5),
                           OrderSpectrum(orders, angle, 16, 5), (8.2, 8.4)) == []


def test_find_resonances_among_strong_shared_lines():
    """The physics model's case: the defect's lines are five decades above the angle sensors'
    floor and their Welch leakage covers a quarter of the orders, where the probes show about
    what the angle sensors show; between them the probes' own floor is 25× the angle sensors'.
    A baseline taken from the probe/angle ratio sits on the lines and makes every stretch of
    probe floor near the hump look resonant; the band must stay the mount resonance's."""
    from orbitrig.analysis.order_spectrum import OrderSpectrum
    from orbitrig.analysis.probes import find_resonances

    orders = np.arange(-200, 200, 1 / 16)
    rng = np.random.default_rng(4)
    a = np.abs(orders)
    lines = sum(1e-11 / k / (1 + ((a - k * 6.654) / 0.15) ** 2) ** 2 for k in range(1, 31))
    assert 0.25 < np.mean(lines > 5e-16) < 0.35
    angle = 2e-17 * rng.exponential(size=a.size) + lines
    probe = (5e-16 * rng.exponential(size=a.size) + 0.5 * lines
             + 1e-13 / (1 + ((a - 50.4) / 1.7) ** 2) * rng.exponential(size=a.size))
    bands = find_resonances(OrderSpectrum(orders, probe, 16, 1),
                            OrderSpectrum(orders, angle, 16, 1), (8.2, 8.4))
    assert len(bands) == 1
    lo, hi = bands[0]
    # 420 Hz, Q 15: ±3 half-widths is 378–462 Hz, then the speed range and ±3 %
    assert 360 < lo < 420 < hi < 490
