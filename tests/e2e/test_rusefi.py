"""The rusEFI project's real crank-wheel captures (logic-analyser CSV), imported and calibrated
with the normal commands: every revolution numbered, the gaps, the pitch, the tooth-angle
pattern and its repeatability between the two halves of the capture, and an error bar that
agrees with that repeatability."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from orbitrig.host.cli import main

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / ".." / "shared" / "realdata" / "rusefi_trigger"
EXAMPLES = ROOT / "examples"

pytestmark = pytest.mark.skipif(not (DATA / "4b11-running.csv").is_file(),
                                reason=f"the rusEFI captures are not in {DATA}")


def _import(tmp_path: Path, name: str, rig: str, capsys: pytest.CaptureFixture[str]) -> Path:
    out = tmp_path / (Path(name).stem + ".h5")
    assert main(["import", str(DATA / name), "-o", str(out), "--rig", str(EXAMPLES / rig),
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert doc["format"] == "csv" and doc["edges"]["crank"] > 0
    return out


def _calibrate(rec: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> dict:
    assert main(["calibrate", str(rec), "-o", str(tmp_path / "wheel.json"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    return doc["wheels"]["crank"]


def test_4b11_gaps_pitch_and_tooth_pattern(tmp_path, capsys):
    rec = _import(tmp_path, "4b11-running.csv", "wheel-36-2-1.toml", capsys)
    w = _calibrate(rec, tmp_path, capsys)
    # every edge of every revolution numbered: 30 revolutions of 33 falling edges
    assert w["unnumbered_edges"] == 0 and w["missed_edges"] == 0 and w["extra_edges_dropped"] == 0
    assert w["revolutions"] >= 27 and w["edges_per_rev"] == 33
    assert sorted(w["gap_deg"]) == [pytest.approx(20.0, abs=0.2), pytest.approx(30.0, abs=0.2)]
    assert w["pitch_deg"] == pytest.approx(10.0, abs=0.02)
    # the tooth pattern above order 4: a few thousandths of a degree, repeatable
    assert 0.0005 < w["pattern_rms_deg"] < 0.02
    assert w["split_half_rms_deg"] < w["pattern_rms_deg"]
    assert any("cannot be told from the wheel's geometry" in n for n in w["notes"])


def test_4b11_error_bar_agrees_with_the_halves(tmp_path, capsys):
    from orbitrig.calibration.toothed_wheel import estimate_wheel
    from orbitrig.host.recording import Recording

    rec = _import(tmp_path, "4b11-running.csv", "wheel-36-2-1.toml", capsys)
    with Recording.open(rec) as r:
        t = r.seconds(r.edges("crank").tick)
        enc, mode = r.rig.encoder, r.rig.capture.edge_mode
    h = t.size // 2
    a, b = estimate_wheel("crank", t[:h], enc, mode), estimate_wheel("crank", t[h:], enc, mode)
    diff = float(np.sqrt(np.mean((a.pattern_deg - b.pattern_deg) ** 2)))
    expected = diff / math.sqrt(2)
    for half in (a, b):
        assert expected / 2 <= half.uncertainty_rms_deg <= 2 * expected


def test_noisy_36_2_capture_is_numbered_and_its_glitches_counted(tmp_path, capsys):
    rec = _import(tmp_path, "noisy-trigger-1.csv", "wheel-36-2.toml", capsys)
    w = _calibrate(rec, tmp_path, capsys)
    assert w["edges_per_rev"] == 68 and w["revolutions"] >= 5
    assert w["unnumbered_edges"] == 0 and w["resyncs"] == 0
    # the capture's noise is in its timing (intervals from 0.7x to 1.4x their median), with no
    # transition shorter than a quarter of the local interval: no glitch edge, none dropped
    assert w["glitches_removed"] == 0 and w["extra_edges_dropped"] == 0
    assert w["gap_deg"] == [pytest.approx(25.0, abs=1.0)]


def test_a_glitch_pulse_in_the_real_capture_is_rejected(tmp_path, capsys):
    """Spurious short pulses added to the real 4B11 capture are removed and counted, and the
    gaps come out as without them."""
    src = (DATA / "4b11-running.csv").read_text().splitlines()
    rows = [ln.split(",") for ln in src[1:]]
    extra = []
    for i in (100, 400, 800, 1500):
        t0 = float(rows[i][0])
        c1 = rows[i][2]
        lv = rows[i][1].strip()
        other = "0" if lv == "1" else "1"
        extra += [[f"{t0 + 2e-6:.9f}", f" {other}", c1], [f"{t0 + 4e-6:.9f}", f" {lv}", c1]]
    allrows = sorted(rows + extra, key=lambda r: float(r[0]))
    f = tmp_path / "glitchy.csv"
    f.write_text("\n".join([src[0]] + [",".join(r) for r in allrows]) + "\n")
    out = tmp_path / "glitchy.h5"
    assert main(["import", str(f), "-o", str(out), "--rig", str(EXAMPLES / "wheel-36-2-1.toml"),
                 "--edges", "both", "--json"]) == 0
    capsys.readouterr()
    from orbitrig.calibration.toothed_wheel import number_edges, wheel_pattern
    from orbitrig.host.recording import Recording

    with Recording.open(out) as r:
        t = r.seconds(r.edges("crank").tick)
        enc = r.rig.encoder
    num = number_edges(t, wheel_pattern(enc, "both"))
    assert num.glitches == 8                    # 4 pulses after a real edge: 2 edges each
    assert num.unnumbered == 0 and num.missed == 0 and num.extra == 0
