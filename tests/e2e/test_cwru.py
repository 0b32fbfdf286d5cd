"""The Case Western Reserve University bearing records (real accelerometer measurements, MAT
v5), imported with ``orbitrig import`` and diagnosed with ``orbitrig diagnose --json``: the
inner-race fault is called on IR007, the outer-race fault on OR007@6, nothing on the healthy
baseline (sampled at 48 kHz), and the ball-fault record is diagnosed without error (what it
shows is in docs/explanation/envelope-diagnosis.md)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from orbitrig.host.cli import main

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / ".." / "shared" / "realdata" / "cwru"
RIG = ROOT / "examples" / "cwru-drive-end-rig.toml"

pytestmark = pytest.mark.skipif(not (DATA / "12k_Drive_End_IR007_0_105.mat").is_file(),
                                reason=f"the CWRU bearing records are not in {DATA}")

#: record → (variable of the drive-end signal, sampling rate Hz, nominal rpm)
RECORDS = {
    "12k_Drive_End_IR007_0_105.mat": ("X105_DE_time", 12000, 1797),
    "12k_Drive_End_OR007@6_0_130.mat": ("X130_DE_time", 12000, 1796),
    "normal_0_97.mat": ("X097_DE_time", 48000, 1796),
    "12k_Drive_End_B007_0_118.mat": ("X118_DE_time", 12000, 1796),
}


def diagnose_record(name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> dict:
    var, fs, rpm = RECORDS[name]
    rec = tmp_path / (Path(name).stem.replace("@", "_") + ".h5")
    assert main(["import", str(DATA / name), "--rig", str(RIG), "-o", str(rec), "--fs", str(fs),
                 "--map", f"DE={var}", "--unit", "g", "--speed-rpm", str(rpm), "--json"]) == 0
    imp = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert imp["format"] == "mat" and imp["analog"] == {"DE": imp["analog"]["DE"]}
    assert main(["diagnose", str(rec), "--json"]) == 0
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def faults(doc: dict) -> set[str]:
    return {f["fault"] for f in doc["bearing_faults"]}


def test_inner_race_fault_found(tmp_path, capsys):
    doc = diagnose_record("12k_Drive_End_IR007_0_105.mat", tmp_path, capsys)
    assert faults(doc) == {"inner"}
    f = doc["bearing_faults"][0]
    assert f["channel"] == "DE" and abs(f["order"] / 5.4152 - 1) < 0.01
    assert f["harmonics"] >= 3 and f["snr_db"] > 20
    env = doc["envelope"][0]
    inner = next(e for e in env["evidence"] if e["fault"] == "inner")
    assert inner["sidebands"] >= 2                 # the ±1 shaft-order modulation
    assert env["band_from"] == "kurtogram" and env["speed_source"] == "nominal"
    assert abs(env["speed_hz"] * 60 / 1797 - 1) < 0.01


def test_outer_race_fault_found(tmp_path, capsys):
    doc = diagnose_record("12k_Drive_End_OR007@6_0_130.mat", tmp_path, capsys)
    assert faults(doc) == {"outer"}
    f = doc["bearing_faults"][0]
    assert abs(f["order"] / 3.5848 - 1) < 0.01 and f["harmonics"] >= 3


def test_healthy_baseline_no_fault(tmp_path, capsys):
    doc = diagnose_record("normal_0_97.mat", tmp_path, capsys)
    assert doc["bearing_faults"] == []
    env = doc["envelope"][0]
    assert env["band_hz"][1] <= 0.9 * 24000 + 1      # 48 kHz: the band lies below 21.6 kHz
    assert all(not e["detected"] for e in env["evidence"])


def test_ball_fault_record_reported(tmp_path, capsys):
    doc = diagnose_record("12k_Drive_End_B007_0_118.mat", tmp_path, capsys)
    env = doc["envelope"][0]
    assert [e["fault"] for e in env["evidence"]] == ["inner", "outer", "element", "cage"]
    assert {f["fault"] for f in doc["bearing_faults"]} <= {"inner", "outer", "element", "cage"}


def test_envelope_band_option_and_report(tmp_path, capsys):
    doc = diagnose_record("12k_Drive_End_IR007_0_105.mat", tmp_path, capsys)
    rec = Path(doc["recording"])
    report = tmp_path / "ir.html"
    assert main(["diagnose", str(rec), "--envelope-band", "2500:3500", "--report", str(report),
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    env = out["envelope"][0]
    assert env["band_from"] == "user" and env["band_hz"] == [2500.0, 3500.0]
    assert faults(out) == {"inner"}
    text = report.read_text(encoding="utf-8")
    assert "envelope spectrum of DE" in text and "Side by side" in text


def test_envelope_band_above_nyquist_is_refused(tmp_path, capsys):
    doc = diagnose_record("12k_Drive_End_B007_0_118.mat", tmp_path, capsys)
    assert main(["diagnose", doc["recording"], "--envelope-band", "7000:8000"]) == 2
    err = capsys.readouterr().err
    assert "--envelope-band 7000:8000" in err and "Nyquist" in err
