"""``orbitrig demo``: the whole chain (emulate, acquire, calibrate, diagnose, report) runs and
orders the healthy and the defective bench correctly."""

from __future__ import annotations

import base64
import json
import re

from orbitrig.host.cli import main


def test_demo_json_report_and_files(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "-o", str(out), "--duration", "4", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert doc["ordered_by_L"] and doc["ordered_by_I"]
    assert doc["fault_detected"] == {"healthy": False, "defect": True}
    d = doc["runs"]["defect"]
    assert abs(d["fault_order_estimated"] - d["truth"]["fault_order"]) < 0.01
    assert abs(d["truth"]["direction_error_deg"]) < 5
    for name in ("healthy", "defect"):
        assert (out / f"{name}.h5").is_file()
        assert doc["acquisition"][name]["dropped_events"] == 0
        assert "calibration.json" in doc["runs"][name]["calibration"]
    assert (out / "calibration.json").is_file()
    html = (out / "report.html").read_text(encoding="utf-8")
    blobs = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', html)
    assert len(blobs) == 8 and all(base64.b64decode(b)[:4] == b"\x89PNG" for b in blobs)
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert pngs == sorted(["healthy-orbit.png", "healthy-projection.png",
                           "healthy-spectrum.png", "defect-orbit.png", "defect-projection.png",
                           "defect-spectrum.png", "harmonics.png", "indicators.png"])
    assert set(doc["timings_s"]) == {"acquire_healthy", "acquire_defect", "calibrate",
                                     "diagnose", "report"}


def test_demo_console_summary(tmp_path, capsys):
    assert main(["demo", "-o", str(tmp_path / "d"), "--duration", "3"]) == 0
    text = capsys.readouterr().out
    assert "summary" in text and "ordered correctly by L and I" in text
    assert "report.html" in text


def test_demo_output_folder_error(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["demo", "-o", str(f / "sub")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot create the output folder" in err[0]
