"""Eddy-current probes: displacement along the axis, the once-per-revolution pattern, the
structural resonance band (Fig. 19), noise and 16-bit codes (orbitrig.sim.probes)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import welch

from orbitrig.sim.kinematic import KinematicMotion, KinematicParams
from orbitrig.sim.probes import ProbeModel

CLOCK = 80e6
PERIOD = 1600                       # AnalogPeriodTicks: 50 kHz at 80 MHz
MPC = 10.0 / 32768 * 2.5e-4         # the rig file's default metres per code


def _codes(probe: ProbeModel, rpm: float = 500.0, seconds: float = 2.0, **motion) -> np.ndarray:
    km = KinematicMotion(KinematicParams(speed_rad_s=(rpm * math.pi / 30,), **motion))
    n = int(seconds / km.dt) + 3
    m = km.samples(0, n)
    cyc = np.arange(1, int(seconds * CLOCK) // PERIOD) * PERIOD
    return probe.codes(cyc, CLOCK, 0, km.dt, m.theta, m.omega, m.x, m.meta["vx"], m.y,
                       m.meta["vy"])


def _probe(angle_deg: float = 0.0, **kw) -> ProbeModel:
    args = dict(runout_m=(), noise_m=0.0, resonance_rms_m=0.0, seed=11)
    args.update(kw)
    return ProbeModel("p", math.radians(angle_deg), 0, MPC, **args)


def test_probe_spectra_show_the_resonance_band_at_any_speed() -> None:
    peaks = []
    for rpm in (300.0, 500.0):
        c = _codes(_probe(resonance_rms_m=0.5e-6, noise_m=0.05e-6), rpm=rpm)
        f, p = welch(c * MPC, fs=50e3, nperseg=8192)
        band = (f > 380) & (f < 460)
        far = ((f > 150) & (f < 300)) | ((f > 600) & (f < 1200))
        assert p[band].mean() > 30 * p[far].mean()
        peaks.append(f[np.argmax(p * (f > 100))])
        rms = np.sqrt(np.sum(p[(f > 200) & (f < 800)]) * (f[1] - f[0]))
        assert rms == pytest.approx(0.5e-6, rel=0.25)
    # a structural resonance: its frequency does not follow the speed (section 4.7)
    assert peaks[0] == pytest.approx(420, abs=12) and peaks[1] == pytest.approx(420, abs=12)


def test_probes_measure_the_displacement_along_their_axis() -> None:
    kw = dict(offset_x_m=12e-6, offset_y_m=-7e-6)
    cx = _codes(_probe(0.0), seconds=0.05, **kw)
    cy = _codes(_probe(90.0), seconds=0.05, **kw)
    c45 = _codes(_probe(45.0), seconds=0.05, **kw)
    assert np.all(cx == round(12e-6 / MPC)) and np.all(cy == round(-7e-6 / MPC))
    assert np.all(c45 == round((12e-6 - 7e-6) / math.sqrt(2) / MPC))


def test_the_surface_pattern_turns_with_the_shaft_and_probes_see_it_a_quarter_turn_apart() -> None:
    amps = (2e-6, 0.5e-6)
    phases = (0.3, 1.1)
    px = _probe(0.0, runout_m=amps, runout_phase=phases)
    py = _probe(90.0, runout_m=amps, runout_phase=phases)
    rev = 60 / 500.0
    cx = _codes(px, seconds=4 * rev + 1e-3)[: int(4 * rev * 50e3)]
    cy = _codes(py, seconds=4 * rev + 1e-3)[: int(4 * rev * 50e3)]
    X, Y = np.fft.rfft(cx * MPC), np.fft.rfft(cy * MPC)
    n = cx.size
    assert abs(X[4]) * 2 / n == pytest.approx(2e-6, rel=2e-3)   # 4 revolutions: bin 4
    assert abs(X[8]) * 2 / n == pytest.approx(0.5e-6, rel=1e-2)
    # probe at 90° sees the point a quarter turn further on the shaft: phase +90° at 1×
    dphi = np.angle(Y[4] / X[4])
    assert dphi == pytest.approx(math.pi / 2, abs=0.02)


def test_codes_do_not_depend_on_the_chunking_and_clip_to_16_bits() -> None:
    km = KinematicMotion(KinematicParams(vibration_rms_m=0.3e-6))
    m = km.samples(0, 3000)
    cols = (m.theta, m.omega, m.x, m.meta["vx"], m.y, m.meta["vy"])
    cyc = np.arange(1, 14000) * PERIOD
    a = _probe(resonance_rms_m=0.5e-6, noise_m=0.1e-6, runout_m=(2e-6,))
    b = _probe(resonance_rms_m=0.5e-6, noise_m=0.1e-6, runout_m=(2e-6,))
    whole = a.codes(cyc, CLOCK, 0, km.dt, *cols)
    parts = np.concatenate([b.codes(cyc[:5001], CLOCK, 0, km.dt, *cols),
                            b.codes(cyc[5001:], CLOCK, 0, km.dt, *cols)])
    assert np.array_equal(whole, parts) and whole.dtype == np.int16
    big = _codes(_probe(0.0), seconds=0.01, offset_x_m=5e-3)
    assert np.all(big == 32767)


def test_the_probe_bank_gives_each_probes_own_codes() -> None:
    from orbitrig.sim.probes import ProbeBank

    km = KinematicMotion(KinematicParams(vibration_rms_m=0.3e-6, runout_m=3e-6))
    m = km.samples(0, 3000)
    cols = (m.theta, m.omega, m.x, m.meta["vx"], m.y, m.meta["vy"])
    cyc = np.arange(1, 14000) * PERIOD

    def pair() -> list[ProbeModel]:
        return [_probe(0.0, resonance_rms_m=0.5e-6, noise_m=0.1e-6, runout_m=(2e-6, 1e-6),
                       seed=1),
                _probe(90.0, resonance_rms_m=0.4e-6, noise_m=0.2e-6, runout_m=(2e-6,), seed=2)]

    alone = [p.codes(cyc, CLOCK, 0, km.dt, *cols) for p in pair()]
    bank = ProbeBank(pair())
    both = [bank.codes(k, cyc, CLOCK, 0, km.dt, cols) for k in (0, 1)]
    assert all(np.array_equal(a, b) for a, b in zip(alone, both))
