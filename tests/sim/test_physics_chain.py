"""The physics motion through the whole chain: the emulator streams the beam model
(``[motion] model = "beam"``), the host records it, the analysis finds the defect."""

from __future__ import annotations

import json

import pytest

from orbitrig.host.cli import main


def test_beam_motion_recorded_and_diagnosed(tmp_path, examples_dir, capsys):
    text = (examples_dir / "paper-bench.toml").read_text()
    if 'model = "kinematic"' not in text:
        pytest.fail("examples/paper-bench.toml no longer sets [motion] model = \"kinematic\"")
    sc = tmp_path / "beam-bench.toml"
    sc.write_text(text.replace('model = "kinematic"', 'model = "beam"'))
    rec = tmp_path / "rec.h5"
    assert main(["acquire", "--scenario", str(sc), "-o", str(rec), "--duration", "2",
                 "--pace", "fast", "-q", "--json"]) == 0
    capsys.readouterr()
    assert main(["diagnose", str(rec), "--json"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["fault_detected"]
    assert res["fault_order_estimated"] == pytest.approx(6.6543, abs=0.002)
    # the orbit's major axis is the defect's axis (the defect sits at 90°)
    assert abs(((res["direction_deg"] - 90.0) + 90.0) % 180.0 - 90.0) < 15.0
