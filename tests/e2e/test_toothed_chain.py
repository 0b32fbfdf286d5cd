"""An emulated toothed wheel through the normal commands: its edges written as a logic
analyser's CSV export, ``orbitrig import``, ``orbitrig calibrate``: every revolution numbered
through an engine start, the gap and pitch, and the wheel's tooth errors recovered."""

from __future__ import annotations

import json

import numpy as np
import pytest

from orbitrig.calibration.toothed_wheel import LOW_ORDERS
from orbitrig.host.cli import main
from orbitrig.sim.encoder import ToothedWheel

RIG = """
[encoder]
teeth = 60
missing_teeth = [58, 59]
[[sensor]]
name = "crank"
angle_deg = 0
channel = 0
interpolation = 1
[capture]
edge_mode = "rising"
"""


def _capture(path, wheel: ToothedWheel) -> None:
    """Cranking at 200 rpm, the engine catching (to 1800 rpm in 0.4 s), then running."""
    t = np.linspace(0.0, 3.5, 700_001)
    w = (200.0 + 1600.0 / (1.0 + np.exp(-(t - 1.7) / 0.07))) * 2 * np.pi / 60
    theta = np.concatenate(([0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t)))) + 0.1
    te, lv = wheel.edge_times(t, theta, "both")
    step = 1e-7
    tick = np.rint(te / step).astype(np.int64)
    rows = "\n".join(f"{k * step:.7f}, {int(v)}" for k, v in zip(tick, lv))
    path.write_text("Time[s], Channel 0\n0.0000000, 0\n" + rows + "\n")


def test_emulated_wheel_import_and_calibrate(tmp_path, capsys):
    wheel = ToothedWheel.build(60, [58, 59], tooth_error_rms_rad=np.radians(0.02), seed=4)
    src, rig = tmp_path / "start.csv", tmp_path / "rig.toml"
    _capture(src, wheel)
    rig.write_text(RIG)
    rec = tmp_path / "start.h5"
    assert main(["import", str(src), "-o", str(rec), "--rig", str(rig)]) == 0
    assert "0.1 µs per tick" in capsys.readouterr().out
    assert main(["calibrate", str(rec), "-o", str(tmp_path / "w.json"), "--json"]) == 0
    w = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["wheels"]["crank"]
    assert w["unnumbered_edges"] == 0 and w["missed_edges"] == 0 and w["resyncs"] == 0
    assert w["speed_rpm"][0] < 250 and w["speed_rpm"][1] > 1700
    ang, _ = wheel.edge_angles("rising")
    true_gap = np.degrees(ang[0] + 2 * np.pi - ang[-1])
    assert w["gap_deg"] == [pytest.approx(true_gap, abs=0.03)]
    assert w["pitch_deg"] == pytest.approx(6.0, abs=0.005)
    # the tooth errors above order LOW_ORDERS, relative to the first tooth after the gap
    nominal = np.arange(58) * 6.0
    err = np.degrees(ang) - nominal
    err -= err[0]
    a = np.radians(nominal)
    B = np.column_stack([np.ones_like(a)] + [f(k * a) for k in range(1, LOW_ORDERS + 1)
                                             for f in (np.cos, np.sin)])
    high = err - B @ np.linalg.lstsq(B, err, rcond=None)[0]
    got = np.asarray(w["pattern_deg"])
    assert np.sqrt(np.mean((got - high) ** 2)) < 0.3 * np.sqrt(np.mean(high ** 2))
