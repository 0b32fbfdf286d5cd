"""The three routes on one emulated recording: the paper's bench with an accelerometer
(examples/paper-bench-vibration.toml) acquired through the host path, then ``orbitrig diagnose``:
the angle sensors, the probes and the accelerometer's envelope all see the inner-ring defect,
the report puts them side by side; the healthy twin calls no bearing fault."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from orbitrig.host.acquire import acquire
from orbitrig.host.cli import main
from orbitrig.host.rio import open_session

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "paper-bench-vibration.toml"


def _healthy(tmp: Path) -> Path:
    text = EXAMPLE.read_text()
    i = text.index("[defect]")
    j = text.find("\n[", i + 1)
    p = tmp / "healthy-vibration.toml"
    p.write_text(text[:i] + (text[j + 1:] if j > 0 else ""))
    return p


@pytest.fixture(scope="module")
def recordings(tmp_path_factory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("vib")
    out = {}
    for name, sc in (("defect", EXAMPLE), ("healthy", _healthy(tmp))):
        rec = tmp / f"{name}.h5"
        with open_session(f"sim:{sc}", pace="fast") as board:
            acquire(board, rec, duration_s=3.0, quiet=True, overwrite=True)
        out[name] = rec
    return out


def _diagnose(rec: Path, capsys, *extra: str) -> dict:
    assert main(["diagnose", str(rec), "--calibration", "none", "--json", *extra]) == 0
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_all_three_routes_see_the_defect(recordings, capsys, tmp_path):
    report = tmp_path / "r.html"
    doc = _diagnose(recordings["defect"], capsys, "--report", str(report))
    assert [f["fault"] for f in doc["bearing_faults"]] == ["inner"]
    f = doc["bearing_faults"][0]
    assert f["channel"] == "acc" and abs(f["order"] / 6.6543 - 1) < 0.005
    env = doc["envelope"][0]
    assert env["speed_source"] == "encoder" and abs(env["speed_hz"] * 60 / 500 - 1) < 0.01
    assert doc["fault_detected"] and "probes" in doc          # the orbit routes see it too
    html = report.read_text(encoding="utf-8")
    assert "Side by side" in html and "envelope, accelerometer acc" in html
    assert "orbit, angle sensors" in html and "orbit, probes" in html


def test_healthy_twin_calls_no_bearing_fault(recordings, capsys):
    doc = _diagnose(recordings["healthy"], capsys)
    assert doc["bearing_faults"] == []
    assert len(doc["envelope"]) == 1


def test_no_envelope_option(recordings, capsys):
    doc = _diagnose(recordings["defect"], capsys, "--no-envelope")
    assert doc["bearing_faults"] == [] and doc["envelope"] == []
