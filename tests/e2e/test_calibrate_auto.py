"""``orbitrig calibrate --auto`` end to end on the emulator and the simulated drive (virtual CAN
bus), and ``--compare`` of its tables; ``orbitrig calibrate --json`` carries the bound."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from orbitrig.host.cli import main

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "ring44.toml"


def test_auto_two_speeds_then_compare(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cal.json"
    assert main(["calibrate", "--auto", "--scenario", str(EXAMPLE), "--speeds", "400,600",
                 "--target-urad", "0.9", "--max-duration", "15", "-o", str(out),
                 "--store", str(tmp_path / "store"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert [s["target_met"] for s in doc["speeds"]] == [True, True]
    assert all(s["verification"]["passed"] for s in doc["speeds"])
    assert Path(doc["stored"]).is_file() and out.is_file()
    assert main(["calibrate", "--compare", str(tmp_path / "cal.400rpm.json"),
                 str(tmp_path / "cal.600rpm.json")]) == 0
    text = capsys.readouterr().out
    assert "no change beyond the uncertainties" in text
    # one of its recordings through the plain command: the bound beside the uncertainty
    one = tmp_path / "one.json"
    assert main(["calibrate", str(tmp_path / "cal.400rpm.1.h5"), "-o", str(one), "--json"]) == 0
    fig = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    table = json.loads(one.read_text())
    for name, s in fig["sensors"].items():
        assert 0 < s["crlb_rms_rad"] <= 1.5 * s["uncertainty_rms_rad"]
        assert table["sensors"][name]["crlb_rms_rad"] == pytest.approx(s["crlb_rms_rad"])
        assert table["sensors"][name]["uncertainty_rms_rad"] == pytest.approx(
            s["uncertainty_rms_rad"])
        # the estimate is within its uncertainty of the emulator's truth
        assert fig["truth_error_rms_rad"][name] < 2.0 * s["uncertainty_rms_rad"]


def test_auto_refuses_a_moved_sensor(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    moved = tmp_path / "moved.toml"
    moved.write_text(EXAMPLE.read_text().replace("angle_deg = 240.0", "angle_deg = 240.1"))
    rc = main(["calibrate", "--auto", "--scenario", str(EXAMPLE), "--verify-scenario",
               str(moved), "--speeds", "500", "--target-urad", "1.2", "--max-duration", "8",
               "-o", str(tmp_path / "cal.json"), "--store", str(tmp_path / "store")])
    err = capsys.readouterr().err
    assert rc != 0
    assert "the verification at 500 rpm disagrees with the calibration (sensor 's240': " \
           "measured angle moved by +0.1" in err
    assert not (tmp_path / "cal.json").exists()
