"""The emulated accelerometer: the housing follows the shaft centre's acceleration, a defect's
shocks come at its fault order and ring the housing mode, the codes do not depend on how the
sample cycles are cut, and a scenario's [[accelerometer]] reaches the recording."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from orbitrig.sim.accelerometer import STANDARD_GRAVITY, AccelerometerModel
from orbitrig.sim.errors import ModelError, ScenarioError
from orbitrig.sim.kinematic import KinematicMotion, KinematicParams
from orbitrig.sim.scenario import Scenario

CLOCK = 80e6
PERIOD = 1600                       # 50 kHz
EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "paper-bench-vibration.toml"


def _motion(rpm: float = 600.0, seconds: float = 1.0, **kw):
    km = KinematicMotion(KinematicParams(speed_rad_s=(rpm * math.pi / 30,), **kw))
    m = km.samples(0, int(seconds / km.dt) + 3)
    return km.dt, (m.theta, m.omega, m.x, m.meta["vx"], m.y, m.meta["vy"])


def test_housing_follows_the_shaft_acceleration():
    dt, cols = _motion(vibration_rms_m=0.0, runout_m=5e-6, ellipse_major_m=0.0,
                       ellipse_minor_m=0.0)
    a = AccelerometerModel("acc", math.radians(90), 0, 1e-5, noise_g=0.0, housing_gain=0.5)
    cyc = np.arange(1, int(0.9 * CLOCK) // PERIOD) * PERIOD
    t = cyc / CLOCK
    got = a.acceleration_g(t, 0, dt, *cols, cyc)
    grid = np.arange(cols[0].size) * dt
    ref = 0.5 * np.interp(t, grid, np.gradient(cols[5], dt)) / STANDARD_GRAVITY  # G·d(vY)/dt
    inner = slice(10, -10)
    assert np.max(np.abs(got[inner] - ref[inner])) < 0.02 * np.max(np.abs(ref))


def test_shocks_at_the_fault_order():
    dt, cols = _motion(rpm=600.0, vibration_rms_m=0.0, runout_m=0.0, ellipse_major_m=0.0,
                       ellipse_minor_m=0.0)
    a = AccelerometerModel("acc", 0.0, 0, 1e-4, fault_order=5.0, shock_g=1.0, noise_g=0.0)
    cyc = np.arange(1, int(0.9 * CLOCK) // PERIOD) * PERIOD
    g = a.acceleration_g(cyc / CLOCK, 0, dt, *cols, cyc)
    # 10 rev/s × 5 shocks a revolution: a ring-down every 20 ms, each above 0.5 g
    env = np.abs(g)
    starts = np.flatnonzero((env[1:] > 0.5) & (np.maximum.accumulate(env)[:-1] >= 0))
    blocks = np.unique((cyc[starts] / CLOCK // 0.02).astype(int))
    assert len(blocks) >= 44 and np.max(env) < 1.4
    spec = np.abs(np.fft.rfft(g))
    f = np.fft.rfftfreq(g.size, PERIOD / CLOCK)
    assert abs(f[int(np.argmax(spec))] - 3500.0) < 200.0      # the housing mode


def test_codes_do_not_depend_on_the_cut():
    dt, cols = _motion(seconds=0.5)
    a = AccelerometerModel("acc", 0.3, 1, 10 / 32768 / 0.1, fault_order=3.2, seed=7)
    cyc = np.arange(1, int(0.4 * CLOCK) // PERIOD) * PERIOD
    whole = a.codes(cyc, CLOCK, 0, dt, *cols)
    parts = np.concatenate([a.codes(c, CLOCK, 0, dt, *cols) for c in np.array_split(cyc, 7)])
    assert whole.dtype == np.int16 and np.array_equal(whole, parts)
    assert a.codes(cyc[:0], CLOCK, 0, dt, *cols).size == 0


def test_model_checks():
    with pytest.raises(ModelError, match="g_per_code"):
        AccelerometerModel("a", 0.0, 0, 0.0)
    with pytest.raises(ModelError, match="resonance_q"):
        AccelerometerModel("a", 0.0, 0, 1e-3, resonance_q=0.2)


def test_scenario_keys_and_models():
    text = EXAMPLE.read_text()
    sc = Scenario.from_text(text, "vib.toml")
    (m,) = sc.accelerometer_models()
    assert m.name == "acc" and m.channel == 2 and m.shock_g == 0.5
    assert m.fault_order == pytest.approx(sc.fault_orders()[0])
    assert sc.core_config().n_analog == 3
    bad = text.replace("shock_g = 0.5", "shock_gs = 0.5")
    with pytest.raises(ScenarioError, match="unknown key 'shock_gs'"):
        Scenario.from_text(bad, "vib.toml")


def test_emulated_recording_has_the_accelerometer(tmp_path):
    from orbitrig.host.acquire import acquire
    from orbitrig.host.recording import Recording
    from orbitrig.host.rio import open_session

    out = tmp_path / "vib.h5"
    with open_session(f"sim:{EXAMPLE}", pace="fast") as board:
        acquire(board, out, duration_s=0.3, quiet=True, overwrite=True)
    with Recording.open(out) as rec:
        assert rec.accelerometers == ["acc"] and "acc" in rec.analog_names
        s = rec.analog("acc")
        assert s.code.size > 10_000
        assert np.median(np.diff(s.tick)) == PERIOD
        assert 0.01 < np.std(s.code * 10 / 32768 / 0.1) < 1.0
