"""``orbitrig calibrate`` on a synthetic recording written by the host's recording writer."""

from __future__ import annotations

import json

import pytest

from orbitrig.calibration.table import load
from orbitrig.host.cli import main
from tests.calibration import recording
from tests.calibration.synth import SynthConfig, generate


@pytest.fixture(scope="module")
def rec(tmp_path_factory, rig):
    cfg = SynthConfig(duration_s=3.0, defect_m=2e-6)
    return recording.write(tmp_path_factory.mktemp("rec") / "rec.h5", rig, cfg, generate(cfg))


def test_calibrate_writes_a_table_and_reports_the_truth_error(tmp_path, rig, rec, capsys):
    out = tmp_path / "cal.json"
    png = tmp_path / "cal.png"
    assert main(["calibrate", str(rec), "-o", str(out), "--plot", str(png), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert doc["method"] == "joint" and doc["revolutions"] >= 20
    assert doc["residual_rms_rad"] < 0.5e-6
    assert set(doc["truth_error_rms_rad"]) == {"s0", "s120", "s240"}
    for s in doc["sensors"].values():
        assert s["signature_rms_rad"] > 300e-6 and s["residual_rms_rad"] < s["raw_residual_rms_rad"]
    table = load(out, rig)
    assert table.method == "joint" and len(table.source_sha256) == 64
    assert table.sensors["s0"].corrections.size == 768
    assert png.stat().st_size > 10_000


def test_human_output_single_method(tmp_path, rec, capsys):
    out = tmp_path / "cal.json"
    assert main(["calibrate", str(rec), "-o", str(out), "--method", "single",
                 "--sensors", "s0,s120"]) == 0
    text = capsys.readouterr().out
    assert "single calibration" in text and "truth_err" in text and f"wrote {out}" in text
    assert set(json.loads(out.read_text())["sensors"]) == {"s0", "s120"}


@pytest.mark.parametrize("argv, match", [
    (["--sensors", "nope"], "no sensor 'nope'"),
    (["--method", "joint", "--sensors", "s0"], "the joint method needs at least 2 sensors"),
    (["--knots-per-rev", "9"], "knots_per_rev 9.0"),
])
def test_bad_requests_are_one_line_errors(tmp_path, rec, capsys, argv, match):
    assert main(["calibrate", str(rec), "-o", str(tmp_path / "c.json"), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert match in err and len(err.splitlines()) == 1


def test_a_missing_recording_is_a_one_line_error(tmp_path, capsys):
    assert main(["calibrate", str(tmp_path / "none.h5"), "-o", str(tmp_path / "c.json")]) == 2
    assert "no such file" in capsys.readouterr().err
