"""Squared-envelope spectrum, order tracking, speed refinement and the bearing-fault decisions on
synthetic vibration signals with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from orbitrig.analysis.bearing_faults import (EnvelopeSettings, assess, envelope_diagnosis,
                                              fault_orders)
from orbitrig.analysis.envelope import (ShaftAngle, envelope_order_spectrum, refine_speed,
                                        squared_envelope)
from orbitrig.analysis.errors import SignalError
from orbitrig.fpga.rig import Bearing

FS = 20_000.0
CWRU = Bearing("de", n_elements=9, pitch_diameter_m=0.03904, element_diameter_m=0.00794,
               rotating_ring="inner")


def fault_signal(order: float, speed_hz: float, seconds: float, *, modulate: bool = False,
                 amp: float = 1.0, noise: float = 0.5, f_res: float = 4_000.0, seed: int = 0,
                 speed_ramp: float = 0.0) -> tuple[np.ndarray, ShaftAngle]:
    """Shocks at every 1/order of a revolution ringing at f_res (Q = 20), in white noise; the
    speed rises linearly by ``speed_ramp`` (relative) over the record."""
    n = int(seconds * FS)
    t = np.arange(n) / FS
    f_t = speed_hz * (1 + speed_ramp * t / seconds)
    theta = 2 * np.pi * np.cumsum(f_t) / FS
    rng = np.random.default_rng(seed)
    x = noise * rng.standard_normal(n)
    k_max = int(theta[-1] / (2 * np.pi) * order)
    t_k = np.interp(np.arange(1, k_max) * 2 * np.pi / order, theta, t)
    decay = math.pi * f_res / 20
    for tk in t_k:
        i0 = int(math.ceil(tk * FS))
        tau = t[i0:i0 + 200] - tk
        a = amp * (0.5 * (1 + math.cos(float(np.interp(tk, t, theta)))) if modulate else amp)
        x[i0:i0 + 200] += a * np.exp(-decay * tau) * np.sin(2 * math.pi * f_res * tau)
    return x, ShaftAngle(t, theta, "encoder")


def test_squared_envelope_of_an_am_signal():
    t = np.arange(1 << 15) / FS
    x = (1 + 0.5 * np.cos(2 * np.pi * 50 * t)) * np.cos(2 * np.pi * 3_000 * t)
    env = squared_envelope(x, FS, (2_500.0, 3_500.0))
    assert env.rate_hz >= 2 * 1_000
    spec = np.abs(np.fft.rfft(env.values - env.values.mean()))
    f = np.fft.rfftfreq(env.values.size, 1 / env.rate_hz)
    assert f[int(np.argmax(spec))] == pytest.approx(50.0, abs=0.5)
    with pytest.raises(SignalError, match="needs 0 <= low < high"):
        squared_envelope(x, FS, (3_500.0, 2_500.0))


def test_order_tracking_keeps_a_line_sharp_through_a_speed_ramp():
    x, angle = fault_signal(3.3, 20.0, 8.0, speed_ramp=0.3, noise=0.1)
    env = squared_envelope(x, FS, (3_000.0, 5_000.0))
    spec = envelope_order_spectrum(env, angle, 12.0, segment_revs=16)
    peak = spec.orders[int(np.argmax(np.where(spec.orders > 1, spec.psd, 0)))]
    assert peak == pytest.approx(3.3, abs=2 * spec.resolution)
    # the same data read with a constant speed smears the line over the ramp's ±15 %
    flat = envelope_order_spectrum(env, ShaftAngle.constant(angle.mean_speed_hz, 0, 8.0), 12.0,
                                   segment_revs=16)
    assert flat.psd.max() < 0.5 * spec.psd.max()


def test_refine_speed_finds_the_true_speed():
    t = np.arange(int(10 * FS)) / FS
    true = 29.83
    x = sum(np.cos(2 * np.pi * h * true * t + h) / h for h in range(1, 6))
    x = x + 0.3 * np.random.default_rng(2).standard_normal(t.size)
    f, lvl = refine_speed(x, FS, 29.95)
    assert f == pytest.approx(true, rel=2e-4) and lvl > 10
    noise = np.random.default_rng(3).standard_normal(t.size)
    assert refine_speed(noise, FS, 29.95)[0] == 29.95      # nothing stands out: nominal


def test_outer_race_fault_called_alone():
    orders = fault_orders(CWRU)
    x, angle = fault_signal(orders["outer"] * 1.004, 29.9, 8.0, amp=0.8, noise=0.5)
    r = envelope_diagnosis(x, FS, angle, CWRU, "acc")
    assert [e.fault for e in r.faults] == ["outer"]
    out = r.faults[0]
    assert out.order == pytest.approx(orders["outer"] * 1.004, rel=2e-3)
    assert out.harmonics >= 3 and out.snr_db > 15
    assert r.kurtogram is not None and r.band_hz[0] <= 4_000 <= r.band_hz[1]
    assert r.fault_rows() == [{"channel": "acc", "fault": "outer", "order": out.order,
                               "harmonics": out.harmonics, "snr_db": out.snr_db}]
    assert r.summary()["band_from"] == "kurtogram"


def test_inner_race_fault_with_its_sidebands():
    orders = fault_orders(CWRU)
    x, angle = fault_signal(orders["inner"], 29.9, 8.0, modulate=True, amp=1.0, noise=0.4)
    r = envelope_diagnosis(x, FS, angle, CWRU, "acc",
                           settings=EnvelopeSettings(band_hz=(3_000.0, 5_000.0)))
    assert [e.fault for e in r.faults] == ["inner"]
    inner = r.faults[0]
    assert inner.sidebands >= 2 and r.kurtogram is None


def test_noise_alone_calls_nothing():
    for seed in range(3):
        x = np.random.default_rng(10 + seed).standard_normal(int(8 * FS))
        r = envelope_diagnosis(x, FS, ShaftAngle.constant(29.9, 0, 8.0), CWRU, "acc")
        assert r.faults == [] and r.fault_rows() == []


def test_assess_needs_a_spectrum():
    from orbitrig.analysis.order_spectrum import OrderSpectrum

    tiny = OrderSpectrum(np.arange(4.0), np.ones(4), 1.0, 1)
    with pytest.raises(SignalError, match="too few"):
        assess(tiny, fault_orders(CWRU))


def test_shaft_angle_from_pulses():
    pulses = np.arange(0, 2, 1 / 60.0)          # 2 pulses a revolution at 30 rev/s
    a = ShaftAngle.from_pulses(pulses, 2)
    assert a.mean_speed_hz == pytest.approx(30.0) and a.source == "tach"
    with pytest.raises(SignalError, match="increase"):
        ShaftAngle.from_pulses(pulses[::-1], 2)
    with pytest.raises(SignalError, match="fewer than two revolutions"):
        ShaftAngle.from_pulses(pulses[:3], 2)
